"""A gymnasium env stepped in Python: jaxppo's gymnasium backend against SB3 and SBX.

All three train `LunarLander-v3` (gymnasium's box2d extra) with rl-zoo's tuned PPO recipe
for it (16 envs x 1024 steps, 64-sample minibatches, 4 epochs, gamma 0.999, lambda 0.98,
entropy 0.01, lr 3e-4, clip 0.2, separate 64-64 tanh actor and critic; jaxppo's flags say
the same) for the same number of steps, each as one whole process (imports, set-up and
compile included), then play 100 deterministic episodes of gymnasium's env (reset seeds
0..99): jaxppo's as a second process, `jaxppo eval RUN` (gymnasium, the default for a
`gym:` run), the peers' inside theirs (`--eval`). Every env step is Python: this measures
how much of a Python-stepped run is the learner.

    bash benchmarks/peers/setup.sh sb3 sbx
    python benchmarks/gym_backend.py [--total-steps 131072]

Writes `benchmarks/results/gym_backend.md`, `.json` and `.png`, and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from jaxppo.harness import report
from jaxppo.harness.peers import PeerRun, find_peers_dir, run_peer
from jaxppo.system.machine import describe, machine_info

RESULTS = Path(__file__).parent / "results"
ENV = "LunarLander-v3"
RECIPE = [
    "--preset", "article",
    "--num-envs", "16", "--num-steps", "1024", "--minibatch-size", "64", "--num-epochs", "4",
    "--gamma", "0.999", "--gae-lambda", "0.98", "--ent-coef", "0.01", "--lr", "3e-4",
    "--shared-backbone", "false",
]  # fmt: skip


def _jaxppo(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "JAXPPO_COMPILE_CACHE": "0"}  # a cold start, as the peers have
    command = [sys.executable, "-m", "jaxppo", *args]
    return subprocess.run(command, capture_output=True, text=True, env=env, check=True)


def jaxppo_row(total_steps: int, work: Path) -> dict:
    run = work / "jaxppo-lunar"
    start = time.perf_counter()
    train = ["train", "--env", f"gym:{ENV}", *RECIPE, "--total-steps", str(total_steps)]
    summary = json.loads(_jaxppo(*train, "--json", "--no-progress", "--out", str(run)).stdout)
    process_s = time.perf_counter() - start
    start = time.perf_counter()
    evaluation = json.loads(_jaxppo("eval", str(run), "--json").stdout)["per_seed"][0]
    return {
        "system": "jaxppo (gymnasium backend)",
        "steps": summary["env_steps"],
        "process_s": process_s,
        "compile_s": summary["compile_s"],
        "steady_sps": summary["steady_sps"],
        "eval_mean": evaluation["mean_return"],
        "eval_std": evaluation["std_return"],
        "eval_s": time.perf_counter() - start,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--total-steps", type=int, default=131_072)
    args = parser.parse_args()
    info = machine_info()
    work = Path(tempfile.mkdtemp(prefix="jaxppo-gym-backend-"))
    rows = [jaxppo_row(args.total_steps, work)]
    peers = find_peers_dir()
    steps = ("--env", ENV, "--total-steps", str(args.total_steps), "--eval")
    for name, label in (("sb3", "Stable-Baselines3 PPO (1 thread)"), ("sbx", "SBX PPO")):
        row = run_peer(peers, PeerRun(name, f"{name}_ppo.py", steps))
        if "error" not in row:  # its evaluation ran inside its process; jaxppo's in another
            row["with_eval_s"] = row["process_s"]
            row["process_s"] -= row["eval_s"]
        rows.append({**row, "system": row.get("system", label)})
    ok = [r for r in rows if "error" not in r]
    base = rows[0]["process_s"]
    for r in ok:
        r["process_vs_jaxppo"] = r["process_s"] / base
    columns = [
        ("system", "system"),
        ("steps", "env steps"),
        ("process_s", "whole process s"),
        ("process_vs_jaxppo", "x jaxppo's"),
        ("compile_s", "set-up / compile s"),
        ("steady_sps", "steady SPS"),
        ("eval_mean", "gymnasium return (100 episodes)"),
        ("eval_std", "std"),
    ]
    errors = [f"{r['system']}: {r['error']}" for r in rows if "error" in r]
    lines = [
        f"# {ENV} stepped in Python: jaxppo's gymnasium backend, SB3 and SBX",
        "",
        f"Machine: {describe(info)}. Written by `python benchmarks/gym_backend.py "
        f"--total-steps {args.total_steps}`.",
        "",
        "rl-zoo's PPO recipe for LunarLander on every side (16 envs x 1024, 64-sample "
        "minibatches, 4 epochs, gamma 0.999, lambda 0.98, entropy 0.01); whole processes, "
        "cold, the evaluation left out (the peers run theirs inside their process: its "
        "seconds are taken off); the return is of 100 deterministic gymnasium episodes after "
        "training (a short run: this is a speed table, not a learning result).",
        "",
        report.table(ok, columns),
        "",
        *([f"Not run: {'; '.join(errors)}", ""] if errors else []),
        "![whole process](gym_backend.png)",
        "",
    ]
    report.write_result_files(
        RESULTS,
        "gym_backend",
        lines,
        {"machine": info, "env": ENV, "total_steps": args.total_steps, "rows": rows},
        ([r["system"] for r in ok], [r["process_s"] for r in ok]),
        f"{ENV}, {args.total_steps:,} steps, whole process",
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
