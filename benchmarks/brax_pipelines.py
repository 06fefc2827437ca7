"""Env-only throughput of brax's physics pipelines on this CPU: what jaxppo's per-env default
pipeline (`envs.brax_env.FASTEST_BACKEND`) is chosen from.

For each env and pipeline it times the bench's env-only loop (random actions, auto-reset, a
`lax.scan` of vmapped steps; `bench.env_only`), pinned to one core, compile apart, and
reports steady env steps per second and the compile time. It also records each pipeline's
simulated time per env step (brax's `dt`), since pipelines differ in it.

    python benchmarks/brax_pipelines.py [--num-envs 64] [--num-steps 200]

Writes `benchmarks/results/brax_pipelines.md`, `.json` and `.png`; prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
ENVS = ("inverted_pendulum", "inverted_double_pendulum")


def measure(name: str, backend: str, num_envs: int, num_steps: int, repeats: int = 3) -> dict:
    import jax

    from jaxppo import envs
    from jaxppo.harness import env_only

    env = envs.make(f"brax:{name}", backend=backend)
    run = env_only.jaxppo_env_loop(env, num_envs, num_steps)
    start = time.perf_counter()
    jax.block_until_ready(run(jax.random.key(0)))  # compiles, then runs once
    first = time.perf_counter() - start
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(run(jax.random.key(0)))
        best = min(best, time.perf_counter() - start)
    return {
        "env": name,
        "backend": backend,
        "dt_ms": round(1000 * float(env.brax_env.dt), 3),
        "steps_per_s": num_envs * num_steps / best,
        "compile_s": first - best,  # the first call less a run
        "default": envs.brax_env.FASTEST_BACKEND.get(name) == backend,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--num-steps", type=int, default=200)
    args = parser.parse_args()
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, before JAX starts
    from jaxppo.envs.brax_env import BACKENDS
    from jaxppo.harness.report import bar_chart, table
    from jaxppo.system.machine import describe, machine_info

    machine = machine_info()
    rows = [
        measure(name, backend, args.num_envs, args.num_steps)
        for name in ENVS
        for backend in BACKENDS
    ]
    columns = [
        ("env", "env"),
        ("backend", "pipeline"),
        ("dt_ms", "env step (simulated ms)"),
        ("steps_per_s", "env steps/s"),
        ("compile_s", "compile s"),
        ("default", "jaxppo's default"),
    ]
    text = "\n".join(
        [
            "# brax pipelines: env-only throughput on one core",
            "",
            f"`python benchmarks/brax_pipelines.py --num-envs {args.num_envs} --num-steps "
            f"{args.num_steps}`: random actions, auto-reset, one core; steps/s: the best of 3 "
            "calls after compile; compile: the first call less a run.",
            "",
            f"Machine: {describe(machine)}",
            "",
            table(rows, columns),
            "",
        ]
    )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "brax_pipelines.md").write_text(text)
    record = {"machine": machine, "num_envs": args.num_envs, "rows": rows}
    (RESULTS / "brax_pipelines.json").write_text(json.dumps(record, indent=2) + "\n")
    bar_chart(
        [f"{r['env']} {r['backend']}" for r in rows],
        [r["steps_per_s"] for r in rows],
        RESULTS / "brax_pipelines.png",
        f"brax pipelines, {args.num_envs} envs, one core",
        "env steps / s",
    )
    print(text)


if __name__ == "__main__":
    main()
