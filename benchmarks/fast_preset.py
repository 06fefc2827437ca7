"""The `fast` preset's promise, end to end: `jaxppo train --seed S` then a gymnasium eval.

For each seed it times the whole `jaxppo train` process (imports and compile included) with
a cold compilation cache, then once more warm for seed 0, and evaluates every run's
deterministic policy on `gymnasium.make("Pendulum-v1")` over 100 episodes.

    python benchmarks/fast_preset.py [--seeds 5] [--preset fast]

Writes `benchmarks/results/<preset>_preset.md` and prints the same table.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import tempfile
import time
from pathlib import Path

from jaxppo.system.machine import describe, machine_info

RESULTS = Path(__file__).parent / "results"


def timed(cmd: list[str], env: dict) -> tuple[float, str]:
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return time.perf_counter() - start, proc.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="jaxppo-preset-"))
    rows = []
    for seed in [*range(args.seeds), 0]:
        warm = bool(rows) and seed == 0
        cache = work / "cache" if warm else work / f"cache-{seed}"  # cold: an empty cache
        env = {**os.environ, "JAXPPO_COMPILE_CACHE": str(work / "cache-0" if warm else cache)}
        run_dir = work / f"run-{seed}{'-warm' if warm else ''}"
        wall, out = timed(
            [
                "jaxppo",
                "train",
                "--preset",
                args.preset,
                "--seed",
                str(seed),
                "--out",
                str(run_dir),
                "--no-progress",
            ],
            env,
        )
        summary = out.strip().splitlines()[-1]
        compile_s = float(re.search(r"compile ([\d.]+) s", summary).group(1))
        sps = float(re.search(r"steady ([\d,]+) SPS", summary).group(1).replace(",", ""))
        _, ev = timed(
            [
                "jaxppo",
                "eval",
                str(run_dir),
                "--backend",
                "gymnasium",
                "--episodes",
                str(args.episodes),
                "--json",
            ],
            env,
        )
        result = json.loads(ev)
        rows.append(
            (
                seed,
                "warm" if warm else "cold",
                wall,
                compile_s,
                sps,
                result["mean_return"],
                result["std_return"],
            )
        )
        print(f"seed {seed} ({rows[-1][1]}): {wall:.1f} s, {result['mean_return']:.1f}", flush=True)

    lines = [
        f"# `jaxppo train --preset {args.preset}`: whole-process time and gymnasium return",
        "",
        "Machine: " + describe(machine_info()),
        "",
        f'Deterministic policy, `gymnasium.make("Pendulum-v1")`, {args.episodes} episodes '
        "(reset seeds 0..99).",
        "",
        "| seed | compile cache | process wall s | compile s | steady SPS | mean return | std |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for seed, cache, wall, comp, sps, mean, std in rows:
        lines.append(
            f"| {seed} | {cache} | {wall:.1f} | {comp:.1f} | {sps:,.0f} | {mean:.1f} | {std:.1f} |"
        )
    cold = [r for r in rows if r[1] == "cold"]
    lines += [
        "",
        f"Worst seed: {min(r[5] for r in cold):.1f}; slowest cold process: "
        f"{max(r[2] for r in cold):.1f} s.",
    ]
    text = "\n".join(lines) + "\n"
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.preset}_preset.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
