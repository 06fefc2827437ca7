"""Training throughput of jaxppo's update: compile time, steady SPS, seeds, whole process."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import queue
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from jaxppo.config import Config, HyperParams
from jaxppo.ppo.update import make_init
from jaxppo.system.machine import available_cores


def _program(config: Config, hparams: HyperParams, num_seeds: int, updates: int, first_seed=0):
    """The driver's own compiled program for `num_seeds` stacked seeds and `updates` updates
    (its `seed_layout` decides map or vmap): `(initial state, run(state) -> state, compile s)`."""
    from jaxppo.ppo.stacking import over_seeds
    from jaxppo.ppo.update import make_run_chunk
    from jaxppo.store.spec import RunSpec, member_inputs

    config = dataclasses.replace(config, total_steps=updates * config.batch_size)
    keys, stacked = member_inputs(RunSpec(config, hparams, first_seed, num_seeds))
    start = time.perf_counter()
    init = jax.jit(over_seeds(config, make_init(config), stacked=2)).lower(keys, stacked).compile()
    state = init(keys, stacked)
    chunk = over_seeds(config, make_run_chunk(config, updates), stacked=1, shared=1)
    count = np.int32(updates)
    run = jax.jit(chunk, donate_argnums=0).lower(state, count).compile()
    return state, lambda s: run(s, count)[0], time.perf_counter() - start


def measure(config: Config, hparams: HyperParams, num_seeds: int = 1, updates: int = 8) -> dict:
    """Compiles `updates` PPO updates for `num_seeds` stacked seeds and runs them twice.

    Returns compile seconds (trace + XLA) and the steady aggregate and per-seed env steps per
    second of the second call.
    """
    state, run, compile_s = _program(config, hparams, num_seeds, updates)
    state = jax.block_until_ready(run(state))  # first call: warm caches
    start = time.perf_counter()
    state = jax.block_until_ready(run(state))
    elapsed = time.perf_counter() - start
    steps = num_seeds * updates * config.batch_size
    return {
        "num_seeds": num_seeds,
        "num_envs": config.num_envs,
        "num_steps": config.num_steps,
        "layout": config.seed_layout,
        "compile_s": compile_s,
        "steady_sps": steps / elapsed,
        "per_seed_sps": steps / elapsed / num_seeds,
    }


def measure_processes(
    config: Config, hparams: HyperParams, num_seeds: int, updates: int, processes: int | None = None
) -> dict:
    """`measure` for seeds split over one process per core, each pinned to its core.

    One seed's training loop keeps one core busy and `vmap` alone adds little on a CPU, so
    the second core is the lever for many seeds. The processes (spawned: each a fresh
    interpreter that imports JAX itself) compile, wait for each other at a barrier, then run
    their steady part together; aggregate SPS is all their steps over the longest of their
    run times.
    """
    from jaxppo.config import to_dict

    processes = processes or len(available_cores())
    if num_seeds % processes:
        raise ValueError(f"{num_seeds} seeds do not split over {processes} processes")
    spec = {
        "config": to_dict(config, hparams),
        "seeds": num_seeds // processes,
        "updates": updates,
    }
    ctx = multiprocessing.get_context("spawn")
    barrier = ctx.Barrier(processes)
    results = ctx.Queue()
    children = [
        ctx.Process(target=_child, args=(spec, core, barrier, results), daemon=True)
        for core in range(processes)
    ]
    for child in children:
        child.start()
    try:
        rows = [_next_row(results, children, deadline=time.monotonic() + 1800) for _ in children]
    except BaseException:
        barrier.abort()  # release any child still waiting for the others
        raise
    finally:
        for child in children:
            child.join(timeout=60)
            if child.is_alive():
                child.terminate()
    steps = num_seeds * updates * config.batch_size
    elapsed = max(r["elapsed_s"] for r in rows)
    return {
        "num_seeds": num_seeds,
        "processes": processes,
        "compile_s": max(r["compile_s"] for r in rows),
        "steady_sps": steps / elapsed,
        "per_seed_sps": steps / elapsed / num_seeds,
    }


def _next_row(results, children, deadline: float) -> dict:
    """The next child's result; raises if a child failed, died or the deadline passed."""
    while True:
        try:
            core, row = results.get(timeout=1.0)
        except queue.Empty:
            dead = [c for c in children if c.exitcode not in (None, 0)]
            if dead:
                raise RuntimeError(
                    f"a benchmark process died (exit status {dead[0].exitcode})"
                ) from None
            if time.monotonic() > deadline:
                raise TimeoutError("benchmark processes did not finish in time") from None
            continue
        if isinstance(row, str):
            raise RuntimeError(f"benchmark process {core} failed: {row}")
        return row


def _child(spec: dict, core: int, barrier, results) -> None:
    """One of `measure_processes`' processes: pin, compile, meet the others, run, report."""
    allowed = available_cores()
    os.sched_setaffinity(0, {allowed[core % len(allowed)]})  # before JAX starts its threads
    try:
        row = _child_measure(spec, core, barrier)
    except BaseException as e:
        barrier.abort()
        results.put((core, f"{type(e).__name__}: {e}"))
        raise
    results.put((core, row))


def _child_measure(spec: dict, core: int, barrier) -> dict:
    from jaxppo.config import from_dict

    config, hparams = from_dict(spec["config"])
    state, run, _ = _program(config, hparams, spec["seeds"], spec["updates"], core * 1000)
    start = time.perf_counter()
    state = jax.block_until_ready(run(state))
    compile_s = time.perf_counter() - start  # compile plus a first (warming) run
    # Two timed rounds, each started together, the faster kept: a first round can meet the
    # other process's compile or cache write still finishing in the background.
    elapsed = []
    for _ in range(2):
        barrier.wait(timeout=1800)
        start = time.perf_counter()
        state = jax.block_until_ready(run(state))
        elapsed.append(time.perf_counter() - start)
    return {"compile_s": compile_s, "elapsed_s": min(elapsed)}


def whole_process(args: list[str], cache_dir: str | None, run_dir: Path | None = None) -> dict:
    """Runs `jaxppo train ARGS` as a user would; reads the run's `summary.json`.

    `cache_dir` None turns the compile cache off (`JAXPPO_COMPILE_CACHE=0`). The run folder
    is a temporary one, deleted after, unless `run_dir` names where to keep it (for `eval`).
    """
    from jaxppo.store.run_folder import RunFolder

    env = {**os.environ, "JAXPPO_COMPILE_CACHE": cache_dir or "0"}
    with tempfile.TemporaryDirectory() as out:
        folder = RunFolder(run_dir if run_dir is not None else f"{out}/run")
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "jaxppo.cli",
                "train",
                *args,
                "--out",
                str(folder.path),
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        )
        wall = time.perf_counter() - start
        summary = folder.read_summary()
    if summary is None:
        raise RuntimeError(f"jaxppo train {' '.join(args)} wrote no summary.json")
    return {
        "process_s": wall,
        "steps": summary["total_env_steps"],
        "compile_s": summary["compile_s"],
        "train_s": summary["total_s"] - summary["compile_s"],
        "steady_sps": summary["steady_sps"],
        "final_return": summary["final_return"],
    }


def eval_process(run_dir: Path, backend: str = "gymnasium", episodes: int = 100) -> dict:
    """Runs `jaxppo eval RUN_DIR --backend BACKEND --json` (compile cache off) as a user
    would: the policy's deterministic mean return over `episodes` episodes (seeds 0, 1, ...)."""
    env = {**os.environ, "JAXPPO_COMPILE_CACHE": "0"}
    command = [sys.executable, "-m", "jaxppo.cli", "eval", str(run_dir), "--backend", backend,
               "--episodes", str(episodes), "--json"]  # fmt: skip
    start = time.perf_counter()
    proc = subprocess.run(
        command,
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    wall = time.perf_counter() - start
    line = [x for x in proc.stdout.splitlines() if x.startswith("{")][-1]
    report = json.loads(line)
    (first,) = report["per_seed"]  # a bench run trains one seed
    return {
        "eval_mean": first["mean_return"],
        "eval_std": first["std_return"],
        "eval_episodes": first["episodes"],
        "eval_backend": report["backend"],
        "eval_process_s": wall,
    }
