"""jaxppo training on a brax task, and brax's own PPO trainer on the same task (a peer).

`measure_brax_task` gives one jaxppo row: the whole process as a user runs it (`jaxppo train
--preset P --env brax:<name> --total-steps N --json`, its summary read from stdout), with the
driver's compile time apart from its steady SPS. `peer_brax_task` runs
`benchmarks/peers/brax_ppo_task.py` (brax's `ppo.train`, same env, steps and hyperparameters)
in the brax peer venv. Both rows have the keys of `COLUMNS`. Needs the `brax` extra.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from jaxppo import envs
from jaxppo.presets import get_preset, resolve

PRESET = "brax-inverted-pendulum"  # its recipe also holds inverted_double_pendulum
COLUMNS = (
    ("system", "system"),
    ("env", "env"),
    ("backend", "pipeline"),
    ("layout", "layout"),
    ("steps", "env steps"),
    ("process_s", "process s"),
    ("train_s", "train s"),
    ("compile_s", "compile s"),
    ("steady_sps", "steady SPS"),
    ("final_return", "training return"),
    ("eval_return", "eval return"),
)


def _layout(preset: str) -> str:
    config = get_preset(preset).config
    return f"{config.num_envs} env x {config.num_steps}"


def measure_brax_task(
    env_id: str = "brax:inverted_pendulum",
    total_steps: int = 2_000_000,
    preset: str = PRESET,
    cache_dir: str | None = None,
    seed: int = 0,
    eval_episodes: int = 64,
    env_kwargs: str = "",
) -> dict:
    """`jaxppo train --preset PRESET --env ENV_ID --total-steps N --json` in a fresh process.

    `cache_dir` is the persistent compile cache (None: off, so `compile_s` is a cold
    compile). `final_return` is the run's mean training return over its last 10% of updates
    (stochastic policy, as the trainer reports it); `eval_return` the deterministic policy's
    mean over `eval_episodes` episodes (`jaxppo eval RUN`, as the peer evaluates; 0: none).
    `env_kwargs` is `--env-kwargs` text, e.g. `"backend=generalized"`.
    """
    # Refuses a bad id, kwarg or a missing brax extra before spawning anything; the pipeline
    # is the one the run records (the preset's unless `env_kwargs` names another).
    overrides = {"env": env_id, **({"env_kwargs": env_kwargs} if env_kwargs else {})}
    config = resolve(preset, None, overrides)[0].validate()
    backend = dict(config.env_kwargs).get("backend")
    proc_env = {**os.environ, "JAXPPO_COMPILE_CACHE": cache_dir or "0"}
    args = ["--preset", preset, "--env", env_id, "--total-steps", str(total_steps)]
    args += ["--seed", str(seed), "--no-progress", "--json"]
    if env_kwargs:
        args += ["--env-kwargs", env_kwargs]
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "jaxppo.cli", "train", *args, "--out", f"{out}/run"],
            capture_output=True,
            text=True,
            env=proc_env,
            check=False,
        )
        process_s = time.perf_counter() - start
        summary = _json_line(proc, "train", args)
        evaluation = None
        if eval_episodes:
            eval_args = [f"{out}/run", "--episodes", str(eval_episodes), "--json"]
            proc = subprocess.run(
                [sys.executable, "-m", "jaxppo.cli", "eval", *eval_args],
                capture_output=True,
                text=True,
                env=proc_env,
                check=False,
            )
            evaluation = _json_line(proc, "eval", eval_args)["across_seeds"]["mean"]
    return {
        "system": "jaxppo",
        "env": env_id,
        "backend": backend,
        "layout": _layout(preset),
        "steps": summary["total_env_steps"],
        "process_s": process_s,
        "train_s": summary["total_s"],
        "compile_s": summary["compile_s"],
        "steady_sps": summary["steady_sps"],
        "final_return": summary["final_return"],
        "eval_return": evaluation,
    }


def _json_line(proc: subprocess.CompletedProcess, command: str, args: list[str]) -> dict:
    """The last JSON line a `jaxppo` command printed; RuntimeError (one line) if it failed."""
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        raise RuntimeError(f"jaxppo {command} {' '.join(args)} failed: {tail[0][:200]}")
    return json.loads(lines[-1])


def peer_brax_task(
    peers_dir: Path,
    env_id: str = "brax:inverted_pendulum",
    total_steps: int = 2_000_000,
    cpus=None,
    timeout_s: float = 1800,
    backend: str | None = None,
) -> dict:
    """brax's PPO trainer on the same task, in `peers_dir/.venvs/brax` (`setup.sh brax`);
    `backend`: the pipeline of jaxppo's row (None: brax's own default).

    Returns its row (keys of `COLUMNS`; brax's trainer reports no training return, so its
    `final_return`, a deterministic evaluation, is the row's `eval_return`), or a row with
    `error` when the venv is missing or the run fails.
    """
    from jaxppo.harness import peers

    name = env_id[len(envs.BRAX_PREFIX) :] if envs.is_brax_id(env_id) else env_id
    args = ("--env", name, "--total-steps", str(total_steps))
    args += ("--backend", backend) if backend else ()
    run = peers.PeerRun("brax", "brax_ppo_task.py", args)
    row = peers.run_peer(peers_dir, run, timeout_s=timeout_s, cpus=cpus)
    if "error" not in row:
        row["eval_return"] = row.pop("final_return")
    return row


def table(rows: list[dict]) -> str:
    """The rows as one Markdown table (errors in place of figures)."""
    from jaxppo.harness.report import table as markdown

    shown = [{**r, "final_return": r.get("final_return", r.get("error"))} for r in rows]
    return markdown(shown, COLUMNS)
