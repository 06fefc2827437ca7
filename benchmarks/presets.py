"""Each preset's promise on every seed: seeds 0-9 trained, each scored over 100 episodes.

For each preset it
- trains seeds 0-9 in one `jaxppo train --preset P --num-seeds 10` process (a seed's bits do
  not depend on how many train beside it: the first timed process below checks seed 0's
  return against it) and, with `--held-out`, seeds 10-19 the same way (the presets were tuned
  on seeds 0-9: these say whether that carried over); a `gym:` env's preset, whose gymnasium
  backend trains one agent per process, trains each seed in a process of its own, two at once;
- scores every seed's deterministic policy with `jaxppo eval RUN --episodes 100`, on
  `gymnasium.make(env)` (`--backend gymnasium`) for an env with a gymnasium twin, on jaxppo's
  env (`--backend jax`) for one without (brax's, gymnax's);
- times the whole `jaxppo train --preset P` process a user runs (one seed; imports and
  compile included) with an empty compilation cache, `--cold` times (median reported), and
  once more warm;
- for an env that gives legal-action masks, counts the illegal actions each seed's policy
  takes in `jaxppo eval RUN --episodes 1000` (over 10,000 steps for Taxi-v4);
- for a gymnasium env with a transition table (`env.unwrapped.P`, the toy-text envs), finds
  the optimal return of each evaluated start by value iteration on that table, so that a
  seed's mean can be read against the best any policy gets from the same starts.

A seed reaches the env's solved line (gymnasium's `reward_threshold`; jaxppo's own for
Pendulum-v1 and brax; the return of gymnax's published PPO checkpoints for gymnax's) with a
margin when its mean is at least one standard error (of its episodes' returns) above it; a
preset holds when every seed does.

    python benchmarks/presets.py --preset cartpole --preset acrobot [--held-out] [--name NAME]

Writes `benchmarks/results/NAME.md`, `NAME.json` and `NAME.png` (default name
`presets_10_seeds`) and prints the table (`--replot` writes the table and figure again from
NAME.json, measuring nothing). With `--add`, the presets measured now replace or
join those NAME.json already holds (each keeps the machine and date it was measured on), so a
long preset can be measured in a run of its own.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from jaxppo import envs
from jaxppo.presets import get_preset
from jaxppo.reference import twins
from jaxppo.system.machine import describe, machine_info

RESULTS = Path(__file__).parent / "results"
SEEDS = 10  # `--seeds` changes it


def timed(cmd: list[str], env: dict) -> tuple[float, str]:
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()}")
    return time.perf_counter() - start, proc.stdout


def eval_backend(env_id: str) -> str:
    """Where a preset's policy is scored: gymnasium, unless the env has no twin there."""
    return "gymnasium" if twins.has_twin(env_id) or envs.is_gym_id(env_id) else "jax"


def score(run_dir: Path, backend: str, episodes: int, env: dict) -> list[dict]:
    """Each seed's deterministic mean return over `episodes` and its standard error (and, for
    a sweep's run, its combination)."""
    cmd = ["jaxppo", "eval", str(run_dir), "--backend", backend, "--json"]
    _, out = timed([*cmd, "--episodes", str(episodes)], env)
    rows = []
    for seed in json.loads(out)["per_seed"]:
        returns = seed["returns"]
        se = statistics.stdev(returns) / math.sqrt(len(returns)) if len(returns) > 1 else 0.0
        rows.append({"seed": seed["seed"], "mean_return": seed["mean_return"],
                     "std_return": seed["std_return"], "se": se, "episodes": len(returns),
                     **({"combination": seed["combination"]} if "combination" in seed
                        else {})})  # fmt: skip
    return rows


def train_seeds(preset: str, first: int, run_dir: Path, env: dict) -> tuple[float, list[Path]]:
    """Seeds `first` .. `first + SEEDS - 1` of `preset`: `(wall seconds, the run folders)`, one
    folder for them all, or one per seed (two processes at a time) where the preset's backend
    trains one agent per process."""
    cmd = ["jaxppo", "train", "--preset", *preset.split(), "--no-progress"]
    if get_preset(_name(preset)).config.backend_traits().envs_in_state:
        wall, _ = timed([*cmd, "--seed", str(first), "--num-seeds", str(SEEDS),
                         "--out", str(run_dir)], env)  # fmt: skip
        return wall, [run_dir]
    start, dirs, running = time.perf_counter(), [], []
    for seed in range(first, first + SEEDS):
        dirs.append(run_dir / f"seed-{seed}")
        running.append(subprocess.Popen([*cmd, "--seed", str(seed), "--out", str(dirs[-1])],
                                        env=env, stdout=subprocess.DEVNULL))  # fmt: skip
        if len(running) == 2 or seed == first + SEEDS - 1:
            for proc in running:
                if proc.wait() != 0:
                    raise SystemExit(f"{preset}: a seed's training failed ({proc.args})")
            running = []
    return time.perf_counter() - start, dirs


def optimal_returns(env_id: str, episodes: int) -> list[float] | None:
    """The best return any policy gets from each of `episodes` evaluated starts (reset seeds
    0..episodes-1, as `jaxppo eval` resets them), by value iteration on the env's own
    deterministic transition table `unwrapped.P`; None for an env without one."""
    import gymnasium
    import numpy as np

    if not envs.is_gym_id(env_id):
        return None
    env = gymnasium.make(env_id.removeprefix(envs.GYM_PREFIX))
    table = getattr(env.unwrapped, "P", None)
    if table is None or any(len(o) != 1 for s in table.values() for o in s.values()):
        return None
    value = np.zeros(len(table))
    for _ in range(10_000):  # undiscounted: every episode of these envs ends
        new = np.array([max(r + (0.0 if done else value[n])
                            for ((_, n, r, done),) in moves.values())
                        for _, moves in sorted(table.items())])  # fmt: skip
        if np.array_equal(new, value):
            break
        value = new
    return [float(value[env.reset(seed=i)[0]]) for i in range(episodes)]


def legality(run_dir: Path, env: dict) -> list[dict]:
    """Each seed's `(steps, illegal actions)` over 1,000 deterministic gymnasium episodes."""
    cmd = ["jaxppo", "eval", str(run_dir), "--backend", "gymnasium", "--json", "--episodes", "1000"]
    _, out = timed(cmd, env)
    return [{"seed": s["seed"], "steps": s["steps"], "illegal_actions": s["illegal_actions"]}
            for s in json.loads(out)["per_seed"]]  # fmt: skip


def whole_process(preset: str, run_dir: Path, cache: Path) -> dict:
    """One `jaxppo train --preset P` (seed 0) as a user runs it: wall, compile, steady SPS."""
    env = {**os.environ, "JAXPPO_COMPILE_CACHE": str(cache)}
    cmd = ["jaxppo", "train", "--preset", *preset.split(), "--out", str(run_dir), "--no-progress"]
    wall, out = timed(cmd, env)
    summary = out.strip().splitlines()[-1]
    return {
        "process_s": wall,
        "compile_s": float(re.search(r"compile ([\d.]+) s", summary).group(1)),
        "steady_sps": float(re.search(r"steady ([\d,]+) SPS", summary).group(1).replace(",", "")),
    }


def _name(spec: str) -> str:
    """The preset a `--preset` spec names: its first word (the rest are `jaxppo train` flags,
    e.g. "gymnax-memory-chain --memory none", a variant measured beside the preset)."""
    return spec.split()[0]


def measure(preset: str, episodes: int, cold: int, held_out: bool, work: Path) -> dict:
    config, target = get_preset(_name(preset)).config, get_preset(_name(preset)).target
    slug = re.sub(r"[^\w.-]+", "_", preset)
    line = envs.make(config.env, **dict(config.env_kwargs)).solved_return
    if target is not None:
        own = "none" if line is None else line[1]
        line = (target, f"the preset's own promise ({target:g}; the env's line: {own})")
    backend = eval_backend(config.env)
    # The seeds' runs share one cache: their returns are the point, not their compile.
    env = {**os.environ, "JAXPPO_COMPILE_CACHE": str(work / f"cache-{slug}-seeds")}
    groups = {"tuned": 0, **({"held_out": SEEDS} if held_out else {})}
    seeds, seeds_wall = {}, {}
    masked = envs.make(config.env, **dict(config.env_kwargs)).has_action_mask
    legal = {}
    for group, first in groups.items():
        seeds_wall[group], run_dirs = train_seeds(preset, first, work / f"{slug}-{group}", env)
        seeds[group] = [row for d in run_dirs for row in score(d, backend, episodes, env)]
        if masked:
            legal[group] = [row for d in run_dirs for row in legality(d, env)]
        worst = min(r["mean_return"] for r in seeds[group])
        print(f"{preset} {group} seeds: worst {worst:.1f}", flush=True)
    processes = []
    for k in range(cold):
        row = whole_process(preset, work / f"{slug}-cold-{k}", work / f"cache-{slug}-{k}")
        processes.append({**row, "cache": "cold"})
        print(f"{preset} cold process {k}: {row['process_s']:.1f} s", flush=True)
    warm = whole_process(preset, work / f"{slug}-warm", work / f"cache-{slug}-0")
    processes.append({**warm, "cache": "warm"})
    (alone,) = score(work / f"{slug}-cold-0", backend, episodes, env)
    # The layout guarantee: seed 0 trained alone scores what it scores beside the others.
    # Where it does not hold, that is recorded and shown, not hidden (nor the run lost).
    beside = seeds["tuned"][0]["mean_return"]
    if alone["mean_return"] != beside:
        print(f"{preset}: seed 0 alone scored {alone['mean_return']} but {beside} beside "
              f"{SEEDS - 1} others", flush=True)  # fmt: skip
    result = {
        "seed0_alone": alone["mean_return"],
        "seed0_beside_others": beside,
        "preset": preset,
        "env": config.env,
        "eval_backend": backend,
        "total_steps": config.total_steps,
        "solved": line[0] if line else None,
        "solved_label": line[1] if line else None,
        "seeds": seeds,
        "seeds_process_s": seeds_wall,
        **({"legality": legal} if masked else {}),
        **(
            {"optimal_mean": statistics.mean(best)}
            if (best := optimal_returns(config.env, episodes))
            else {}
        ),  # fmt: skip
        "processes": processes,
        "machine": machine_info(),
    }
    for group, rows in seeds.items():
        result[group] = verdict(rows, result["solved"])
    colds = [p["process_s"] for p in processes if p["cache"] == "cold"]
    result["median_cold_s"] = statistics.median(colds)
    result["slowest_cold_s"] = max(colds)
    result["warm_s"] = warm["process_s"]
    return result


def verdict(rows: list[dict], solved: float | None) -> dict:
    """How many seeds reach the line, and with the margin; the worst and the IQM."""
    from jaxppo.analysis.stats import iqm_interval

    means = [r["mean_return"] for r in rows]
    worst = min(rows, key=lambda r: r["mean_return"])
    reached = margin = None
    if solved is not None:
        reached = sum(r["mean_return"] >= solved for r in rows)
        margin = sum(r["mean_return"] - r["se"] >= solved for r in rows)
    return {"reached": reached, "with_margin": margin, "of": len(rows),
            "worst": worst["mean_return"], "worst_se": worst["se"], "worst_seed": worst["seed"],
            "iqm": iqm_interval(means)[0]}  # fmt: skip


def _seeds_cell(v: dict) -> str:
    if v["reached"] is None:
        return "- (no line)"
    return f"{v['reached']} of {v['of']} ({v['with_margin']} with the margin)"


def summary_table(results: list[dict], held_out: bool) -> list[str]:
    extra = " seeds 10–19 reaching it (held out) |" if held_out else ""
    lines = [
        f"| preset | env | steps | solved line | seeds 0–{SEEDS - 1} reaching it | worst seed "
        "(± s.e.) | "
        f"IQM |{extra} median (slowest) cold process s | warm s | measured |",
        "|" + " --- |" * (10 + held_out),
    ]
    for r in results:
        t = r["tuned"]
        solved = "-" if r["solved"] is None else f"{r['solved']:g}"
        worst = f"{t['worst']:.1f} ± {t['worst_se']:.1f} (seed {t['worst_seed']})"
        cells = [r["preset"], r["env"], f"{r['total_steps']:,}", solved, _seeds_cell(t), worst,
                 f"{t['iqm']:.1f}"]  # fmt: skip
        if held_out:
            h = r.get("held_out")
            cells.append(_seeds_cell(h) + f", worst {h['worst']:.1f}" if h else "-")
        cells += [f"{r['median_cold_s']:.1f} ({r['slowest_cold_s']:.1f})", f"{r['warm_s']:.1f}",
                  r["machine"]["date"][:10]]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def preset_table(result: dict) -> list[str]:
    lines = [
        f"## `jaxppo train --preset {result['preset']}` ({result['env']}, "
        f"{result['total_steps']:,} steps)",
        "",
        f"| seed | {result['eval_backend']} mean return | std | s.e. | reaches the line with "
        "the margin |",
        "| --- | --- | --- | --- | --- |",
    ]
    solved = result["solved"]
    for group, rows in result["seeds"].items():
        for r in rows:
            above = solved is not None and r["mean_return"] - r["se"] >= solved
            ok = "-" if solved is None else ("yes" if above else "NO")
            name = f"{r['seed']}" + (" (held out)" if group == "held_out" else "")
            lines.append(f"| {name} | {r['mean_return']:.1f} | {r['std_return']:.1f} | "
                         f"{r['se']:.2f} | {ok} |")  # fmt: skip
    lines += ["", "| whole `jaxppo train` process | wall s | compile s | steady SPS |",
              "| --- | --- | --- | --- |"]  # fmt: skip
    for p in result["processes"]:
        lines.append(f"| {p['cache']} cache | {p['process_s']:.1f} | {p['compile_s']:.1f} | "
                     f"{p['steady_sps']:,.0f} |")  # fmt: skip
    label = result["solved_label"] or "no solved line"
    lines += ["", f"Solved line: {label}."]
    if (
        result.get("seed0_alone", result["seeds"]["tuned"][0]["mean_return"])
        != result["seeds"]["tuned"][0]["mean_return"]
    ):
        lines.append(f"Seed 0 trained alone scored {result['seed0_alone']:.2f}, beside the other "
                     f"seeds {result['seed0_beside_others']:.2f}: the layout guarantee does not "
                     "hold for this preset.")  # fmt: skip
    if "optimal_mean" in result:
        lines.append(f"The optimal policy's mean return from the same starts (value iteration "
                     f"on the env's transition table): {result['optimal_mean']:.2f}.")  # fmt: skip
    for group, rows in result.get("legality", {}).items():
        steps, illegal = sum(r["steps"] for r in rows), sum(r["illegal_actions"] for r in rows)
        lines.append(
            f"Illegal actions ({group} seeds, 1,000 episodes each): {illegal} in "
            f"{steps:,} steps; fewest steps of a seed {min(r['steps'] for r in rows):,}."
        )
    return [*lines, ""]


def header(results: list[dict], episodes: int, cold: int) -> list[str]:
    machines = dict.fromkeys(describe({k: v for k, v in r["machine"].items() if k != "date"})
                             for r in results)  # fmt: skip
    return [
        "Machine: " + " / ".join(machines) + " (each preset's date in the table)",
        "",
        f"Each seed's deterministic policy, `jaxppo eval RUN --backend B --episodes {episodes}` "
        "(B: gymnasium, on gymnasium.make(env) with reset seeds 0..N-1; jax, on jaxppo's env, "
        "for brax's and gymnax's, which gymnasium has no twin of). A seed reaches the line with "
        "the margin when its mean is at least one standard error of its episodes above it. "
        "Whole process: `jaxppo train --preset P` (seed 0) with an empty compilation cache "
        f"(cold; {cold} times unless its own table lists fewer), then once reusing the first's "
        "(warm).",
        "",
    ]


GROUPS = (("tuned", "tab:blue", "tuned seeds"), ("held_out", "tab:orange", "held-out seeds"))


def plot(results: list[dict], path: Path) -> None:
    """One panel per preset (five to a row): each seed's deterministic mean return (± s.e.)
    and the solved line; held-out seeds in a second colour. One legend above the panels, so
    that no point is hidden under it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(5, len(results))
    rows = -(-len(results) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows + 0.5), dpi=120,
                             squeeze=False)  # fmt: skip
    for ax, r in zip(axes.flat, results, strict=False):
        for group, color, label in GROUPS:
            rows_ = r["seeds"].get(group, [])
            ax.errorbar([x["seed"] for x in rows_], [x["mean_return"] for x in rows_],
                        yerr=[x["se"] for x in rows_], fmt="o", ms=3, color=color, capsize=2,
                        label=label)  # fmt: skip
        if r["solved"] is not None:
            ax.axhline(r["solved"], color="grey", ls="--", lw=1, label="solved line")
        ax.set_title(f"{r['env']} ({r['preset']})", fontsize=8)
        ax.set_xlabel("seed")
    for ax in axes.flat[len(results) :]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("deterministic mean return ± s.e.", fontsize=8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.4 / (3.0 * rows + 0.5)))
    fig.savefig(path)
    plt.close(fig)


def write(results: list[dict], name: str, episodes: int, cold: int) -> str:
    """NAME.md, NAME.json and NAME.png from `results`; returns the Markdown."""
    held_out = any("held_out" in r for r in results)
    lines = [
        f"# Presets on seeds 0–{SEEDS - 1}: deterministic return of every seed, whole-process time",
        "",
        *header(results, episodes, cold),
        *summary_table(results, held_out),
        f"![each seed's deterministic return]({name}.png)",
        "",
    ]
    for result in results:
        lines += preset_table(result)
    RESULTS.mkdir(exist_ok=True)
    text = "\n".join(lines)
    (RESULTS / f"{name}.md").write_text(text)
    payload = {"episodes": episodes, "cold": cold, "seeds": SEEDS, "presets": results}
    (RESULTS / f"{name}.json").write_text(json.dumps(payload, indent=1) + "\n")
    plot(results, RESULTS / f"{name}.png")
    return text


def main() -> None:
    global SEEDS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", action="append", default=[], help="repeat for several")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--cold", type=int, default=3, help="cold whole processes per preset")
    parser.add_argument("--held-out", action="store_true", help="also seeds 10-19")
    parser.add_argument("--name", default="presets_10_seeds", help="results/NAME.*")
    parser.add_argument("--seeds", type=int, default=SEEDS, help="seeds per group")
    parser.add_argument("--add", action="store_true", help="keep NAME.json's other presets")
    parser.add_argument(
        "--replot", action="store_true", help="measure nothing: NAME.md, .png from NAME.json"
    )
    args = parser.parse_args()
    SEEDS = args.seeds
    saved = RESULTS / f"{args.name}.json"
    if args.replot:
        SEEDS = json.loads(saved.read_text()).get("seeds", SEEDS)
        data = json.loads(saved.read_text())
        print(write(data["presets"], args.name, data["episodes"], data.get("cold", args.cold)))
        return
    if not args.preset:
        parser.error("name at least one --preset (or --replot)")

    work = Path(tempfile.mkdtemp(prefix="jaxppo-presets-"))
    results = [measure(p, args.episodes, args.cold, args.held_out, work) for p in args.preset]
    if args.add and saved.is_file():
        kept = json.loads(saved.read_text())["presets"]
        now = {r["preset"]: r for r in results}
        results = [now.pop(r["preset"], r) for r in kept] + list(now.values())
    print(write(results, args.name, args.episodes, args.cold))


if __name__ == "__main__":
    main()
