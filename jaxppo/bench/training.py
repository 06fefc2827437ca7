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
from jaxppo.update import make_init, make_run_updates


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


def measure_sharded(config: Config, hparams: HyperParams, num_seeds: int, updates: int) -> dict:
    """`measure` for seeds sharded over one CPU device per core (`jaxppo.multiseed`).

    Runs in a subprocess: the device count is fixed when JAX starts.
    """
    from jaxppo.config import to_dict
    from jaxppo.multiseed import cpu_device_flags

    env = {**os.environ, "XLA_FLAGS": cpu_device_flags()}
    spec = json.dumps({"config": to_dict(config, hparams), "seeds": num_seeds, "updates": updates})
    proc = subprocess.run(
        [sys.executable, "-m", "jaxppo.bench.training", spec],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _measure_sharded_here(spec: dict) -> dict:
    from jaxppo.config import from_dict
    from jaxppo.multiseed import make_train_seeds, seed_keys

    config, hparams = from_dict(spec["config"])
    updates, num_seeds = spec["updates"], spec["seeds"]
    config = dataclasses.replace(config, total_steps=updates * config.batch_size)
    train = make_train_seeds(config)
    keys = seed_keys(num_seeds)
    start = time.perf_counter()
    jax.block_until_ready(train(keys, hparams))
    first = time.perf_counter() - start
    start = time.perf_counter()
    jax.block_until_ready(train(keys, hparams))
    elapsed = time.perf_counter() - start
    steps = num_seeds * updates * config.batch_size
    return {
        "num_seeds": num_seeds,
        "devices": len(jax.local_devices()),
        "compile_s": first - elapsed,
        "steady_sps": steps / elapsed,
        "per_seed_sps": steps / elapsed / num_seeds,
    }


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
    print(json.dumps(_measure_sharded_here(json.loads(sys.argv[1]))))
