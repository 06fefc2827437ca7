"""Training throughput of jaxppo's update: compile time, steady SPS, seeds, whole process."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp

from jaxppo.config import Config, HyperParams
from jaxppo.ppo.update import make_init, make_run_updates


def measure(config: Config, hparams: HyperParams, num_seeds: int = 1, updates: int = 8) -> dict:
    """Compiles `updates` PPO updates for `num_seeds` vmapped seeds and runs them twice.

    Returns compile seconds (trace + XLA, of the first call) and the steady aggregate and
    per-seed env steps per second of the second call.
    """
    config = dataclasses.replace(config, total_steps=updates * config.batch_size)
    init = jax.vmap(make_init(config), in_axes=(0, None))
    run = jax.vmap(lambda state: make_run_updates(config)(state, updates))
    keys = jnp.stack([jax.random.key(s) for s in range(num_seeds)])
    start = time.perf_counter()
    init_c = jax.jit(init).lower(keys, hparams).compile()
    state = init_c(keys, hparams)
    run_c = jax.jit(run, donate_argnums=0).lower(state).compile()
    compile_s = time.perf_counter() - start
    state, metrics = jax.block_until_ready(run_c(state))  # first call: warm caches
    start = time.perf_counter()
    state, metrics = jax.block_until_ready(run_c(state))
    elapsed = time.perf_counter() - start
    steps = num_seeds * updates * config.batch_size
    return {
        "num_seeds": num_seeds,
        "num_envs": config.num_envs,
        "num_steps": config.num_steps,
        "compile_s": compile_s,
        "steady_sps": steps / elapsed,
        "per_seed_sps": steps / elapsed / num_seeds,
    }


def measure_processes(
    config: Config, hparams: HyperParams, num_seeds: int, updates: int, processes: int | None = None
) -> dict:
    """`measure` for seeds split over one process per core, each pinned to its core.

    One seed's training loop keeps one core busy and `vmap` alone adds little on a CPU, so
    the second core is the lever for many seeds. The processes compile, wait for each other
    at a barrier, then run their steady part together; aggregate SPS is all their steps over
    the longest of their run times.
    """
    from jaxppo.config import to_dict

    processes = processes or os.cpu_count() or 1
    if num_seeds % processes:
        raise ValueError(f"{num_seeds} seeds do not split over {processes} processes")
    with tempfile.TemporaryDirectory() as barrier:
        spec = {
            "config": to_dict(config, hparams),
            "seeds": num_seeds // processes,
            "updates": updates,
            "barrier": barrier,
            "processes": processes,
        }
        children = [
            subprocess.Popen(
                [sys.executable, "-m", "jaxppo.bench.training", json.dumps({**spec, "core": core})],
                stdout=subprocess.PIPE,
                text=True,
            )
            for core in range(processes)
        ]
        rows = [
            json.loads(child.communicate(timeout=1800)[0].strip().splitlines()[-1])
            for child in children
        ]
    steps = num_seeds * updates * config.batch_size
    elapsed = max(r["elapsed_s"] for r in rows)
    return {
        "num_seeds": num_seeds,
        "processes": processes,
        "compile_s": max(r["compile_s"] for r in rows),
        "steady_sps": steps / elapsed,
        "per_seed_sps": steps / elapsed / num_seeds,
    }


def _child(spec: dict) -> dict:
    """One of `measure_processes`' processes: pin, compile, meet the others, run."""
    from jaxppo.config import from_dict

    os.sched_setaffinity(0, {spec["core"] % (os.cpu_count() or 1)})
    config, hparams = from_dict(spec["config"])
    updates, num_seeds = spec["updates"], spec["seeds"]
    config = dataclasses.replace(config, total_steps=updates * config.batch_size)
    init = jax.vmap(make_init(config), in_axes=(0, None))
    run = jax.jit(jax.vmap(lambda state: make_run_updates(config)(state, updates)))
    keys = jnp.stack([jax.random.key(spec["core"] * 1000 + s) for s in range(num_seeds)])
    start = time.perf_counter()
    state = jax.jit(init)(keys, hparams)
    state, _ = jax.block_until_ready(run(state))
    compile_s = time.perf_counter() - start
    barrier = spec["barrier"]
    open(os.path.join(barrier, f"ready-{spec['core']}"), "w").close()
    while len(os.listdir(barrier)) < spec["processes"]:
        time.sleep(0.01)
    start = time.perf_counter()
    jax.block_until_ready(run(state))
    return {"compile_s": compile_s, "elapsed_s": time.perf_counter() - start}


def whole_process(args: list[str], cache_dir: str | None) -> dict:
    """Runs `jaxppo train ARGS` as a user would and parses its summary line."""
    env = {**os.environ, "JAXPPO_COMPILE_CACHE": cache_dir or "0"}
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "jaxppo.cli",
                "train",
                *args,
                "--out",
                f"{out}/run",
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        )
        wall = time.perf_counter() - start
    summary = proc.stdout.strip().splitlines()[-1]
    number = lambda pattern: float(re.search(pattern, summary).group(1).replace(",", ""))  # noqa: E731
    return {
        "process_s": wall,
        "steps": int(number(r"trained ([\d,]+) steps")),
        "compile_s": number(r"compile ([\d.]+) s"),
        "steady_sps": number(r"steady ([\d,]+) SPS"),
        "final_return": number(r"final return (-?[\d.]+|nan)"),
    }


if __name__ == "__main__":
    print(json.dumps(_child(json.loads(sys.argv[1]))))
