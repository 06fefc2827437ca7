"""The host-level training driver: compile once, run chunks of updates, record, checkpoint.

`train(config, hparams, seed)` is what a script calls (and what `jaxppo train` runs). Between
chunks of updates, each one `jit`-compiled scan with its input buffers donated, it updates a
progress bar, appends to `metrics.csv`, writes an atomic checkpoint and checks for NaN/inf.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import math
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.runs import checkpoint
from jaxppo.config import Config, ConfigError, HyperParams, from_dict, to_dict
from jaxppo.reference.rollout import GymnasiumRollout
from jaxppo.runs.plotting import plot_learning_curve
from jaxppo.ppo.rollout import Transition
from jaxppo.ppo.update import (
    TrainState,
    UpdateMetrics,
    acting_stats,
    make_components,
    make_init,
    make_learn,
    make_run_updates,
)

METRIC_COLUMNS = ("update", "env_steps", "wall_s", *UpdateMetrics._fields[1:-1])
TARGET_CHUNKS = 25  # progress/checkpoint granularity: about this many chunks per run


class TrainingDiverged(RuntimeError):
    """Raised when a loss or a parameter became NaN or infinite."""


@dataclasses.dataclass
class TrainResult:
    run_dir: Path
    state: TrainState
    metrics: dict[str, np.ndarray]  # column -> [updates run in this and earlier sessions]
    total_s: float  # wall time of this call, compile included
    compile_s: float
    steady_sps: float  # env steps per second, excluding compilation
    final_return: float  # mean episode return over the last updates (10% of the run)

    def summary(self) -> str:
        steps = int(self.metrics["env_steps"][-1]) if len(self.metrics["env_steps"]) else 0
        return (
            f"trained {steps:,} steps in {self.total_s:.1f} s (compile {self.compile_s:.1f} s, "
            f"steady {self.steady_sps:,.0f} SPS); final return {self.final_return:.1f}; "
            f"run: {self.run_dir}"
        )


def chunk_length(num_updates: int, target_chunks: int = TARGET_CHUNKS) -> int:
    """The largest divisor of `num_updates` that is at most `num_updates / target_chunks`,
    so that every chunk has the same static length (one compile)."""
    limit = max(1, num_updates // target_chunks)
    return max(d for d in range(1, limit + 1) if num_updates % d == 0)


def default_run_dir() -> Path:
    return Path("runs") / datetime.datetime.now().strftime("%Y%m%d-%H%M%S-%f")


def _progress(total: int, initial: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="step",
        unit_scale=True,
        disable=not enabled,
        dynamic_ncols=True,
        desc="train",
    )


def _read_metrics(path: Path, upto_update: int) -> list[dict]:
    if not path.is_file():
        return []
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if int(r["update"]) <= upto_update]
    return rows


def _write_metrics(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=METRIC_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def _append_metrics(path: Path, rows: list[dict]) -> None:
    with path.open("a", newline="") as f:
        csv.DictWriter(f, fieldnames=METRIC_COLUMNS).writerows(rows)


def _first_bad_update(metrics: UpdateMetrics) -> int | None:
    """Index (within the chunk) of the first update with a non-finite loss or parameter."""
    losses = np.stack([metrics.policy_loss, metrics.value_loss, metrics.entropy, metrics.approx_kl])
    bad = ~np.all(np.isfinite(losses), axis=0) | ~np.asarray(metrics.params_finite)
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else None


def _rows(metrics: UpdateMetrics, first_update: int, wall_s: float) -> list[dict]:
    rows = []
    for i in range(len(metrics.env_steps)):
        row = {"update": first_update + i, "wall_s": f"{wall_s:.3f}"}
        for name in METRIC_COLUMNS[3:]:
            row[name] = float(getattr(metrics, name)[i])
        row["env_steps"] = int(metrics.env_steps[i])
        rows.append(row)
    return rows


def _final_return(returns: np.ndarray) -> float:
    finite = returns[np.isfinite(returns)]
    if not finite.size:
        return math.nan
    tail = max(1, len(finite) // 10)
    return float(np.mean(finite[-tail:]))


def train(
    config: Config | None,
    hparams: HyperParams | None = None,
    seed: int = 0,
    out_dir: str | Path | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
) -> TrainResult:
    """Trains one agent, writing `config.json`, `metrics.csv`, `checkpoint.msgpack` and
    `curve.png` into `out_dir` (default `runs/<timestamp>/`).

    Args:
      config, hparams: the run; validated before anything compiles (ignored when resuming).
      seed: PRNG seed of the whole run.
      out_dir: the run folder; with `resume=True`, an existing run to continue.
      resume: continue from the folder's checkpoint; the result equals an uninterrupted run.
      progress: show a progress bar.
      stop_after: stop after this many updates in this call (a time-boxed session); the
        checkpoint lets a later `resume=True` call finish the run.
    """
    start = time.perf_counter()
    run_dir = Path(out_dir) if out_dir is not None else default_run_dir()
    if resume:
        saved = _load_run_config(run_dir)
        config, hparams = from_dict({k: v for k, v in saved.items() if k != "seed"})
        seed = int(saved["seed"])
        flat_config = saved
    else:
        hparams = hparams if hparams is not None else HyperParams()
        config.validate()
        hparams.validate()
        flat_config = {**to_dict(config, hparams), "seed": int(seed)}
        if (run_dir / checkpoint.CHECKPOINT_NAME).exists():
            raise ConfigError(f"out directory {str(run_dir)!r} already holds a run; use --resume")
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(flat_config, indent=2) + "\n")

    if resume and config.env_backend != "jax":
        raise ConfigError(
            "resume needs env_backend='jax' (gymnasium's environments cannot be restored)"
        )
    num_updates = config.num_updates
    length = chunk_length(num_updates)
    state, run_chunk, close = _compile(config, hparams, seed, length)
    if resume:
        state, _ = checkpoint.load(run_dir, state, flat_config)
    # Everything before the first update: tracing and compiling init and the chunk, mostly.
    compile_s = time.perf_counter() - start

    metrics_path = run_dir / "metrics.csv"
    done_updates = int(state.update_step)
    if done_updates % length:
        raise checkpoint.CheckpointError(
            f"checkpoint at update {done_updates} is not on a chunk boundary ({length})"
        )
    rows = _read_metrics(metrics_path, upto_update=done_updates)
    _write_metrics(metrics_path, rows)
    wall_offset = float(rows[-1]["wall_s"]) if rows else 0.0

    bar = _progress(num_updates * config.batch_size, done_updates * config.batch_size, progress)
    run_start = time.perf_counter()
    updates_this_call = 0
    recent_return = math.nan
    try:
        while done_updates < num_updates and (stop_after is None or updates_this_call < stop_after):
            last_good = checkpoint.to_host(state)
            state, metrics = run_chunk(state)
            metrics = jax.device_get(metrics)
            bad = _first_bad_update(metrics)
            if bad is not None:
                checkpoint.save(run_dir, last_good, flat_config)
                raise TrainingDiverged(
                    f"non-finite loss or parameters at update {done_updates + bad + 1}; "
                    f"saved the last good checkpoint (update {done_updates}) in {run_dir}"
                )
            wall = wall_offset + time.perf_counter() - start
            new_rows = _rows(metrics, done_updates + 1, wall)
            done_updates += length
            updates_this_call += length
            checkpoint.save(run_dir, state, flat_config)
            _append_metrics(metrics_path, new_rows)
            rows.extend(new_rows)
            finite = metrics.episode_return[np.isfinite(metrics.episode_return)]
            recent_return = float(finite[-1]) if finite.size else recent_return
            sps = updates_this_call * config.batch_size / (time.perf_counter() - run_start)
            bar.set_postfix_str(f"SPS {sps:,.0f} return {recent_return:.1f}")
            bar.update(length * config.batch_size)
    finally:
        bar.close()
        close()
    run_s = time.perf_counter() - run_start

    columns = {name: np.asarray([float(r[name]) for r in rows]) for name in METRIC_COLUMNS}
    plot_learning_curve(
        columns["env_steps"],
        columns["episode_return"],
        run_dir / "curve.png",
        title=f"{config.env} (seed {seed})",
    )
    return TrainResult(
        run_dir=run_dir,
        state=state,
        metrics=columns,
        total_s=time.perf_counter() - start,
        compile_s=compile_s,
        steady_sps=updates_this_call * config.batch_size / run_s if run_s > 0 else math.nan,
        final_return=_final_return(columns["episode_return"]),
    )


def _compile(config: Config, hparams: HyperParams, seed: int, length: int):
    """Returns `(initial state, run(state) -> (state, metrics [length]), close)`.

    The jax backend compiles `length` updates into one scan (buffers donated), traced from
    the state's shapes alone so that XLA compiles `init` on a second thread meanwhile. The
    gymnasium backend steps gymnasium's vector env from Python and compiles only `learn`.
    """
    init = make_init(config)
    key = jax.random.key(seed)
    if config.env_backend == "jax":
        run = jax.jit(make_run_updates(config), static_argnums=1, donate_argnums=0)
        with ThreadPoolExecutor(max_workers=1) as pool:
            init_compiled = pool.submit(lambda: jax.jit(init).lower(key, hparams).compile())
            run_compiled = run.lower(jax.eval_shape(init, key, hparams), length).compile()
            state = init_compiled.result()(key, hparams)
        return state, run_compiled, lambda: None

    state = jax.jit(init)(key, hparams)
    parts = make_components(config)
    gym = GymnasiumRollout(config.env, config.num_envs, parts.network, seed)
    state = state.replace(env=gym.initial_carry())
    learn = jax.jit(make_learn(config), donate_argnums=0)
    example = _example_transition(config, parts)
    learn = learn.lower(state, example, state.env, state.key).compile()

    def run(state: TrainState) -> tuple[TrainState, UpdateMetrics]:
        rows = []
        for _ in range(length):
            key, rollout_key, epochs_key = jax.random.split(state.key, 3)
            carry, traj = gym.collect(
                rollout_key,
                state.env,
                state.params,
                acting_stats(config, state),
                config.num_steps,
            )
            state, metrics = learn(state.replace(key=key), traj, carry, epochs_key)
            rows.append(metrics)
        return state, jax.tree_util.tree_map(lambda *xs: np.stack(xs), *jax.device_get(rows))

    return state, run, gym.close


def _example_transition(config: Config, parts) -> Transition:
    """Zeros shaped like one rollout, `[T, B, ...]` (to compile `learn` ahead of time)."""
    shape = (config.num_steps, config.num_envs)
    obs = jnp.zeros(shape + parts.env.observation_space.shape, jnp.float32)
    scalar = jnp.zeros(shape, jnp.float32)
    flag = jnp.zeros(shape, bool)
    action = jnp.zeros(shape + parts.env.action_space.shape, jnp.float32)
    return Transition(obs, action, scalar, scalar, scalar, flag, flag, obs, scalar)


def _load_run_config(run_dir: Path) -> dict:
    path = run_dir / "config.json"
    if not path.is_file():
        raise checkpoint.CheckpointError(f"{str(run_dir)!r} is not a run folder (no config.json)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise checkpoint.CheckpointError(f"{str(path)!r} is not valid JSON ({e})") from None
