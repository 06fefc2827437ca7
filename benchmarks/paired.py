"""Before/after timing as pairs run in turn: A B A B ..., whole process, median ratio.

This machine's speed drifts by tens of percent within minutes, so two separate runs do not
compare; a pair run back to back does. Each side is a checkout (a commit, checked out into a
temporary git worktree, or `.` for the working tree as it is) plus optional environment
variables, running the same `jaxppo` command line with the compile cache off.

    python benchmarks/paired.py --a 57e2e8e --b . --pairs 3 -- train --preset article
    python benchmarks/paired.py --b-env XLA_FLAGS=--xla_llvm_disable_expensive_passes=true \
        --pairs 3 -- train
    python benchmarks/paired.py --pairs 3 --a-cmd "benchmarks/peers/.venvs/rejax/bin/python \
        benchmarks/peers/rejax_ppo.py --total-steps 1048576" -- train --preset article \
        --total-steps 1048576

Prints one row per pair (wall and CPU seconds of each side, ratio B/A) and the median ratio
with its min-max; writes `benchmarks/results/paired_<name>.json` with the machine's record.
Every run gets a fresh `--out` folder (in a temporary directory) when the command trains, checks
or benchmarks. For `bench`, each run's own figures of jaxppo (steady SPS, process, compile
and wall seconds of every jaxppo row of its JSON) are kept too, and their median B/A is
printed per figure: `-- bench --quick` compares two checkouts' whole benchmark, pair by pair.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from jaxppo.system.machine import describe, machine_info  # noqa: E402

# Runs the checkout's own package whatever is installed: its folder goes first on sys.path.
LAUNCH = (
    "import sys; sys.path.insert(0, sys.argv.pop(1)); "
    "from jaxppo.__main__ import main; sys.exit(main())"
)
LAUNCH_OLD = (  # checkouts from before jaxppo/__main__.py existed
    "import sys; sys.path.insert(0, sys.argv.pop(1)); from jaxppo.cli import main; sys.exit(main())"
)
FINAL_RETURN = re.compile(r"final return (-?[\d.]+|nan)")


@dataclass
class Side:
    label: str  # what the table calls it: the ref (or command), plus its env vars
    checkout: Path
    env: dict[str, str]
    command: list[str] | None = None  # another program instead of jaxppo (a peer)


@dataclass
class Timing:
    wall_s: float
    cpu_s: float  # user + system of the child process and its children
    final_return: str  # as the summary printed it ('' if it printed none)
    figures: dict[str, float] = field(default_factory=dict)  # a bench's jaxppo figures


FIGURES = ("steady_sps", "process_s", "compile_s", "jaxppo_sps", "wall_s")


def bench_figures(out_dir: Path) -> dict[str, float]:
    """`table[i].figure` -> value for jaxppo's rows in the bench JSON written to `out_dir`."""
    figures = {}
    for path in sorted(out_dir.glob("bench_*.json")):
        for table, rows in json.loads(path.read_text()).items():
            if not isinstance(rows, list):
                continue
            for i, row in enumerate(rows):
                if not isinstance(row, dict) or row.get("system", "jaxppo") != "jaxppo":
                    continue
                for name in FIGURES:
                    if isinstance(row.get(name), int | float):
                        figures[f"{table}[{i}].{name}"] = float(row[name])
    return figures


def checkout(ref: str, workdir: Path) -> Path:
    """`.` is the working tree; anything else is checked out (detached) under `workdir`."""
    if ref == ".":
        return REPO
    path = workdir / re.sub(r"[^A-Za-z0-9_.-]", "_", ref)
    if not path.exists():
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", "--quiet", str(path), ref],
            check=True,
        )
    return path


def parse_env(pairs: list[str]) -> dict[str, str]:
    out = {}
    for item in pairs:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"paired.py: --a-env/--b-env takes NAME=VALUE, got {item!r}")
        out[name] = value
    return out


def run_once(side: Side, command: list[str], out_dir: Path) -> Timing:
    launch = LAUNCH if (side.checkout / "jaxppo" / "__main__.py").exists() else LAUNCH_OLD
    argv = list(command)
    if argv and argv[0] in ("train", "sweep", "bench", "check") and "--out" not in argv:
        argv += ["--out", str(out_dir)]
    argv = [sys.executable, "-c", launch, str(side.checkout), *argv]
    if side.command is not None:
        argv = side.command
    env = {**os.environ, "JAXPPO_COMPILE_CACHE": "0", **side.env}
    if side.command is None:  # the processes a command starts import the same checkout
        env["PYTHONPATH"] = os.pathsep.join(
            filter(None, [str(side.checkout), env.get("PYTHONPATH")])
        )
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(
        argv,
        env=env,
        cwd=REPO if side.command is not None else out_dir.parent,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"paired.py: {side.label} failed:\n{done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    found = FINAL_RETURN.findall(done.stdout + done.stderr)
    figures = bench_figures(out_dir) if command[:1] == ["bench"] else {}
    return Timing(wall, cpu, found[-1] if found else "", figures)


def summarise(ratios: list[float]) -> str:
    return f"{statistics.median(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--a", default=".", help="the baseline: a git ref, or . (working tree)")
    parser.add_argument("--b", default=".", help="the candidate: a git ref, or .")
    parser.add_argument(
        "--a-cmd",
        help="run this command line as A instead of jaxppo (a peer, e.g. "
        "'benchmarks/peers/.venvs/rejax/bin/python benchmarks/peers/rejax_ppo.py ...')",
    )
    parser.add_argument("--a-env", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("--b-env", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--name", default="", help="results/paired_<name>.json (default: none)")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- jaxppo arguments")
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("give the jaxppo command after --, e.g. -- train --preset article")

    with tempfile.TemporaryDirectory(prefix="jaxppo-paired-") as tmp:
        workdir = Path(tmp)
        sides = []
        for ref, env in ((args.a, args.a_env), (args.b, args.b_env)):
            env = parse_env(env)
            label = " ".join([ref, *(f"{k}={v}" for k, v in env.items())])
            sides.append(Side(label, checkout(ref, workdir), env))
        if args.a_cmd:
            sides[0].command = shlex.split(args.a_cmd)
            sides[0].label = args.a_cmd
        try:
            rows = []
            print(f"A: {sides[0].label}\nB: {sides[1].label}\ncommand: jaxppo {' '.join(command)}")
            print(
                "| pair | A wall s | B wall s | B/A wall | A CPU s | B CPU s | B/A CPU "
                "| returns A, B |"
            )
            print("|---:|---:|---:|---:|---:|---:|---:|---|")
            for i in range(args.pairs):
                a, b = (run_once(s, command, workdir / f"run-{i}-{k}") for k, s in enumerate(sides))
                rows.append((a, b))
                print(
                    f"| {i + 1} | {a.wall_s:.2f} | {b.wall_s:.2f} | {b.wall_s / a.wall_s:.3f} | "
                    f"{a.cpu_s:.2f} | {b.cpu_s:.2f} | {b.cpu_s / a.cpu_s:.3f} | "
                    f"{a.final_return or '-'}, {b.final_return or '-'} |",
                    flush=True,
                )
        finally:
            for side in sides:
                if side.checkout != REPO:
                    remove = ["worktree", "remove", "--force", str(side.checkout)]
                    subprocess.run(["git", "-C", str(REPO), *remove], check=False)
    wall = [b.wall_s / a.wall_s for a, b in rows]
    cpu = [b.cpu_s / a.cpu_s for a, b in rows]
    info = machine_info()
    print(f"median B/A wall {summarise(wall)}; CPU {summarise(cpu)}")
    shared = sorted(set.intersection(*(set(t.figures) for pair in rows for t in pair)))
    figure_ratios = {
        name: statistics.median(b.figures[name] / a.figures[name] for a, b in rows)
        for name in shared
        if all(a.figures[name] for a, _ in rows)
    }
    for name, ratio in figure_ratios.items():
        print(f"  {name}: median B/A {ratio:.3f}")
    print(f"machine: {describe(info)}")
    if args.name:
        out = REPO / "benchmarks" / "results" / f"paired_{args.name}.json"
        record = {
            "command": ["jaxppo", *command],
            "a": asdict(sides[0]) | {"checkout": args.a if not args.a_cmd else None},
            "b": asdict(sides[1]) | {"checkout": args.b},
            "pairs": [{"a": asdict(a), "b": asdict(b)} for a, b in rows],
            "median_wall_ratio": statistics.median(wall),
            "median_cpu_ratio": statistics.median(cpu),
            "median_figure_ratios": figure_ratios,
            "machine": info,
        }
        out.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {out.relative_to(REPO)}")


if __name__ == "__main__":
    main()
