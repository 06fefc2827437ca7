"""The host-level training driver: compile once, run chunks of updates, record, checkpoint.

`train(config, hparams, seed, num_seeds=...)` is what a script calls (and what `jaxppo train`
runs). The seeds train together as one vmapped stack. Between chunks of updates (one compiled
program, input buffers donated) it updates the progress display, appends every seed's rows
to `metrics.csv`, then writes the checkpoint (in that order: see `run_folder`), and stops on
NaN/inf. The run folder is locked for the whole call.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import numpy as np

from jaxppo import envs
from jaxppo.config import Config, ConfigError, HyperParams, stack_hparams
from jaxppo.ppo.seeding import keys_from_seeds
from jaxppo.ppo.update import Program, TrainState, UpdateMetrics, make_init, make_run_chunk
from jaxppo.runs import checkpoint
from jaxppo.runs.plotting import plot_learning_curve
from jaxppo.runs.progress import Progress
from jaxppo.runs.run_folder import (
    Combo,
    Member,
    RunFolder,
    RunFolderError,
    RunSpec,
    fault_point,
)
from jaxppo.runs.stats import mean_interval
from jaxppo.runs.tensorboard import TensorBoardLog

TARGET_CHUNKS = 25  # progress/checkpoint granularity: about this many chunks per run
FINAL_FRACTION = 0.1  # the final return averages the last 10% of a run's updates


class TrainingDiverged(RuntimeError):
    """Raised when a loss or a parameter became NaN or infinite."""


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during training; the message says what was kept and how to go on."""


@dataclasses.dataclass
class TrainResult:
    """What `train` returns. Per-seed arrays have a leading seed axis `[S]`."""

    run_dir: Path
    members: tuple[Member, ...]  # (combination, seed) of each agent, in stack order
    state: TrainState  # stacked: leaves [S, ...], one per member
    metrics: dict[str, np.ndarray]  # column -> [S, U], every update of this and earlier calls
    total_s: float  # wall time of this call, compile included
    compile_s: float
    steady_sps: float  # env steps per second of all seeds together, compilation excluded
    final_returns: np.ndarray  # [S] mean training return over the last 10% of updates

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(m.seed for m in self.members)

    @property
    def final_return(self) -> float:
        """Mean over seeds of the final return."""
        return float(np.mean(self.final_returns)) if self.final_returns.size else math.nan

    @property
    def final_return_interval(self) -> tuple[float, float] | None:
        """95% t-interval of the mean final return across seeds (None for one seed)."""
        return mean_interval(self.final_returns)

    def seed_state(self, index: int) -> TrainState:
        """The state of the `index`-th seed of the stack."""
        return jax.tree_util.tree_map(lambda x: x[index], self.state)

    @property
    def env_steps(self) -> int:
        """Env steps of one seed so far."""
        steps = self.metrics["env_steps"]
        return int(steps[0, -1]) if steps.size else 0

    def summary(self) -> str:
        n = len(self.members)
        interval = self.final_return_interval
        if n == 1:
            final = f"final return {self.final_return:.1f}"
        else:
            spread = f", 95% CI [{interval[0]:.1f}, {interval[1]:.1f}]" if interval else ""
            final = f"final return {self.final_return:.1f} (mean of {n} agents{spread})"
        seeds = "" if n == 1 else f" x {n} agents"
        return (
            f"trained {self.env_steps:,} steps{seeds} in {self.total_s:.1f} s (compile "
            f"{self.compile_s:.1f} s, steady {self.steady_sps:,.0f} SPS); {final}; "
            f"run: {self.run_dir}"
        )

    def to_json(self) -> dict:
        """The machine-readable summary (also written to the run folder's summary.json)."""
        interval = self.final_return_interval
        return {
            "run_dir": str(self.run_dir),
            "members": [list(m) for m in self.members],
            "seeds": list(self.seeds),
            "env_steps": self.env_steps,
            "total_env_steps": self.env_steps * len(self.members),
            "total_s": self.total_s,
            "compile_s": self.compile_s,
            "steady_sps": _finite_or_none(self.steady_sps),
            "final_return": _finite_or_none(self.final_return),
            "final_return_ci95": list(interval) if interval else None,
            "final_returns": [_finite_or_none(float(r)) for r in self.final_returns],
        }


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def chunk_length(num_updates: int, target_chunks: int = TARGET_CHUNKS) -> int:
    """Updates per compiled chunk: about `num_updates / target_chunks`, at least 1.

    The last chunk of a run may be shorter (the compiled chunk takes its count as a traced
    argument), so any number of updates works, primes included.
    """
    return max(1, -(-num_updates // target_chunks))


def default_run_dir() -> Path:
    return Path("runs") / datetime.datetime.now().strftime("%Y%m%d-%H%M%S-%f")


def over_seeds(config: Config, fn: Callable, stacked: int, shared: int = 0) -> Callable:
    """`fn` over a leading seed axis of its first `stacked` arguments (the `shared` ones after
    them are the same for every seed), as the config's `seed_layout` says: `lax.map` runs one
    seed after another inside the program, the same code for any number of seeds, so a seed's
    results do not depend on its company; `vmap` batches them."""
    if config.seed_layout == "vmap":
        return jax.vmap(fn, in_axes=(0,) * stacked + (None,) * shared)

    def mapped(*args):
        return jax.lax.map(lambda xs: fn(*xs, *args[stacked:]), args[:stacked])

    return mapped


def compile_jax(spec: RunSpec, length: int) -> Program:
    """Compiles init and one chunk of `length` updates, vmapped over the run's seeds.

    The chunk is traced from the state's shapes alone, so that XLA compiles `init` on a
    second thread meanwhile.
    """
    config = spec.config
    keys, hparams = member_inputs(spec)
    init = over_seeds(config, make_init(config), stacked=2)
    chunk = make_run_chunk(config, length)
    run = jax.jit(over_seeds(config, chunk, stacked=1, shared=1), donate_argnums=0)
    with ThreadPoolExecutor(max_workers=1) as pool:
        init_compiled = pool.submit(lambda: jax.jit(init).lower(keys, hparams).compile())
        count = np.int32(length)
        run_compiled = run.lower(jax.eval_shape(init, keys, hparams), count).compile()
        state = init_compiled.result()(keys, hparams)
    return Program(state, lambda s, n: run_compiled(s, np.int32(n)), lambda: None)


def _import_meanwhile() -> None:
    """Imports what the run needs after compiling (pyplot for curve.png, tensorboardX: 1.1 s
    together) on a thread, while XLA compiles with the GIL released."""
    from jaxppo.runs import plotting, tensorboard

    def imports():
        plotting.pyplot()
        tensorboard.import_tensorboardx()

    threading.Thread(target=imports, name="jaxppo-imports", daemon=True).start()


def _compile(spec: RunSpec, length: int) -> Program:
    if spec.config.env_backend == "jax":
        return compile_jax(spec, length)
    from jaxppo.reference.backend import compile_gymnasium

    return compile_gymnasium(spec, length)


def member_inputs(spec: RunSpec) -> tuple[jax.Array, HyperParams]:
    """Keys `[S]` and stacked hyperparameters `[S]` of the run's members, in stack order."""
    members = spec.members
    keys = keys_from_seeds([m.seed for m in members])
    return keys, stack_hparams([spec.member_hparams(m) for m in members])


def state_template(spec: RunSpec) -> TrainState:
    """Shapes and dtypes of the run's stacked state (what its checkpoint holds); no compute."""
    config = spec.config
    keys, hparams = member_inputs(spec)
    template = jax.eval_shape(over_seeds(config, make_init(config), stacked=2), keys, hparams)
    if config.env_backend != "jax":  # gymnasium holds the environments' state itself
        template = template.replace(env=template.env._replace(env_state=()))
    return template


def _first_bad_update(metrics: UpdateMetrics, count: int) -> int | None:
    """Index (within the chunk) of the first update where any seed's loss or parameters
    stopped being finite; metrics leaves are `[S, L]`."""
    losses = np.stack([metrics.policy_loss, metrics.value_loss, metrics.entropy, metrics.approx_kl])
    bad = ~np.all(np.isfinite(losses), axis=(0, 1)) | ~np.all(metrics.params_finite, axis=0)
    idx = np.flatnonzero(bad[:count])
    return int(idx[0]) if idx.size else None


def _rows(
    metrics: UpdateMetrics,
    members: tuple[Member, ...],
    first_update: int,
    count: int,
    wall_s: float,
) -> list[dict]:
    """metrics.csv rows of one chunk, update-major (every member of update u, then u + 1)."""
    columns = RunFolder.metric_columns()[5:]
    rows = []
    for i in range(count):
        for k, (combo, seed) in enumerate(members):
            row = {
                "combo": combo,
                "seed": seed,
                "update": first_update + i,
                "env_steps": int(metrics.env_steps[k, i]),
                "wall_s": f"{wall_s:.3f}",
            }
            row.update({name: float(getattr(metrics, name)[k, i]) for name in columns})
            rows.append(row)
    return rows


def metric_columns(rows: list[dict], members: tuple[Member, ...]) -> dict[str, np.ndarray]:
    """Rows as column arrays `[S, U]`, one row per member (rows update-major, all present)."""
    by_member = {m: [] for m in members}
    for r in rows:
        by_member[Member(r["combo"], r["seed"])].append(r)
    return {
        name: np.asarray([[float(r[name]) for r in by_member[m]] for m in members], float).reshape(
            len(members), -1
        )
        for name in RunFolder.metric_columns()
    }


def final_returns(returns: np.ndarray) -> np.ndarray:
    """`[S]`: each seed's mean training return over the last 10% of its finite updates."""
    out = []
    for row in np.atleast_2d(returns):
        finite = row[np.isfinite(row)]
        tail = max(1, int(len(finite) * FINAL_FRACTION))
        out.append(float(np.mean(finite[-tail:])) if finite.size else math.nan)
    return np.asarray(out)


def train(
    config: Config | None,
    hparams: HyperParams | None = None,
    seed: int = 0,
    out_dir: str | Path | None = None,
    *,
    num_seeds: int = 1,
    sweep: tuple[Combo, ...] = (),
    processes: int | None = None,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
) -> TrainResult:
    """Trains `num_seeds` agents (seeds `seed`, `seed + 1`, ...) of every sweep combination in
    one compile, writing the run folder `out_dir` (default `runs/<timestamp>/`; see
    `run_folder`).

    Args:
      config, hparams: the run; validated before anything compiles (ignored when resuming).
      seed: the first seed, in [0, 2^64); every seed is its own PRNG stream.
      out_dir: the run folder; with `resume=True`, an existing run to continue.
      num_seeds: how many seeds to train as one stack.
      sweep: hyperparameter overrides, one tuple of `(name, value)` pairs per combination;
        every combination trains with every seed.
      processes: how many processes share the agents, one per core (None: as many as the
        cores allow while dividing the agents evenly; 1: this process only).
      resume: continue from the folder's checkpoint; the result equals an uninterrupted run.
      progress: show progress (a bar on a terminal, a line every few seconds otherwise).
      stop_after: stop after about this many updates in this call (whole chunks); the
        checkpoint lets a later `resume=True` call finish the run (one process only).

    Raises:
      ConfigError (and its RunFolderError, CheckpointError): bad input, one line.
      TrainingDiverged: a loss or parameter became non-finite (last good checkpoint kept).
      TrainingInterrupted: Ctrl-C or SIGTERM (the last checkpoint is kept).
    """
    start = time.perf_counter()
    folder = RunFolder(out_dir if out_dir is not None else default_run_dir())
    if resume:
        spec = folder.read_spec()
    else:
        if config is None:
            raise ConfigError("train needs a config (or resume=True with an existing run)")
        hparams = hparams if hparams is not None else HyperParams()
        spec = RunSpec(config, hparams, seed, num_seeds, tuple(sweep)).validate()
        if processes is None:
            from jaxppo.runs.distributed import default_processes, describe_processes

            processes = default_processes(spec)
            choice = describe_processes(spec, processes)
            if progress and choice:
                print(f"jaxppo: {choice}", file=sys.stderr)
        spec = dataclasses.replace(spec, processes=processes).validate()
    check_trainable(spec, resume)
    with folder.lock():
        if not resume:
            folder.create(spec)
        if spec.processes > 1:
            from jaxppo.runs.distributed import train_local_processes

            return train_local_processes(folder, spec, start, progress)
        return train_locked(folder, spec, start, resume, progress, stop_after)


def check_trainable(spec: RunSpec, resume: bool) -> None:
    """What is refused before anything is written or compiled (one line each)."""
    if resume and spec.config.env_backend != "jax":
        raise ConfigError(
            "resume needs env_backend='jax' (gymnasium's environments cannot be restored)"
        )
    if spec.config.env_backend == "gymnasium":
        if envs.is_brax_id(spec.config.env):
            raise ConfigError(
                f"{spec.config.env} has no gymnasium twin; train with env_backend='jax'"
            )
        from jaxppo.reference.gym_env import gymnasium_kwargs

        gymnasium_kwargs(spec.config.env, spec.config.env_kwargs)  # refuses what it cannot say
    from jaxppo.runs.resources import check_training_fits

    check_training_fits(spec.config, len(spec.members))


def train_locked(
    folder: RunFolder,
    spec: RunSpec,
    start: float,
    resume: bool,
    progress: bool,
    stop_after: int | None = None,
    on_compiled: Callable[[], None] | None = None,
    shard: bool = False,
) -> TrainResult:
    """Trains `spec` in this process into `folder`, whose lock the caller holds.

    `on_compiled()` is called once the program is compiled (the multi-process driver uses it
    to let one process compile for all); `shard` says the folder is one share of a
    multi-process run (its TensorBoard series name their agents).
    """
    config, members = spec.config, spec.members
    flat_config = spec.to_json()
    num_updates = config.num_updates
    length = chunk_length(num_updates)
    _import_meanwhile()
    program = _compile(spec, length)
    if on_compiled is not None:
        on_compiled()
    state = program.state
    if resume and folder.checkpoint_path.exists():
        state, _ = checkpoint.load(folder.checkpoint_path, state, flat_config)
    done_updates = int(np.asarray(state.update_step).reshape(-1)[0])
    # Everything before the first update: tracing and compiling init and the chunk, mostly.
    compile_s = time.perf_counter() - start

    rows, clean = folder.read_metrics(upto_update=done_updates)
    if len(rows) != done_updates * len(members):
        raise RunFolderError(
            f"{str(folder.metrics_path)!r} holds {len(rows)} rows up to update "
            f"{done_updates}; the checkpoint covers {done_updates * len(members)}"
        )
    if not clean:  # rows past the checkpoint, or a torn last line: drop them, atomically
        folder.rewrite_metrics(rows)
    wall_offset = float(rows[-1]["wall_s"]) if rows else 0.0
    # Written between chunks from the host copies of the rows: costs ~2 ms a chunk.
    tb_log = TensorBoardLog(
        folder.path, members, flat_config, previous_rows=rows, name_agents=shard
    )

    batch = config.batch_size * len(members)
    bar = Progress(num_updates * batch, done_updates * batch, enabled=progress)
    run_start = time.perf_counter()
    updates_this_call = 0
    recent = math.nan  # mean training return of the last chunk's finished episodes
    try:
        while done_updates < num_updates and (stop_after is None or updates_this_call < stop_after):
            count = min(length, num_updates - done_updates)
            last_good = checkpoint.to_host(state)
            state, metrics = program.run(state, count)
            metrics = jax.device_get(metrics)
            bad = _first_bad_update(metrics, count)
            if bad is not None:
                checkpoint.save(folder.checkpoint_path, last_good, flat_config, done_updates)
                raise TrainingDiverged(
                    f"non-finite loss or parameters at update {done_updates + bad + 1}; "
                    f"kept the last good checkpoint (update {done_updates}) in {folder.path}"
                )
            wall = wall_offset + time.perf_counter() - start
            new_rows = _rows(metrics, members, done_updates + 1, count, wall)
            folder.append_metrics(new_rows)  # rows first: the checkpoint never runs ahead
            fault_point("after-metrics")
            tb_log.write(new_rows)
            done_updates += count
            updates_this_call += count
            checkpoint.save(folder.checkpoint_path, state, flat_config, done_updates)
            rows.extend(new_rows)
            returns = np.asarray(metrics.episode_return[:, :count], float)
            finite = returns[np.isfinite(returns)]
            recent = float(finite.mean()) if finite.size else recent
            sps = updates_this_call * batch / (time.perf_counter() - run_start)
            bar.update(count * batch, sps=sps, episode_return=recent)
    except KeyboardInterrupt:
        resumable = spec.config.env_backend == "jax"
        how = (
            f"resume with: jaxppo train --resume {folder.path}"
            if resumable
            else "gymnasium-backend runs cannot be resumed"
        )
        kept = (
            f"the checkpoint of update {done_updates} is kept in {folder.path}"
            if folder.checkpoint_path.exists()
            else f"no update had finished, so a resume of {folder.path} starts from scratch"
        )
        raise TrainingInterrupted(
            f"interrupted at update {done_updates} of {num_updates}; {kept} ({how})"
        ) from None
    finally:
        bar.close()
        program.close()
        tb_log.close()
    run_s = time.perf_counter() - run_start

    columns = metric_columns(rows, members)
    result = TrainResult(
        run_dir=folder.path,
        members=members,
        state=state,
        metrics=columns,
        total_s=time.perf_counter() - start,
        compile_s=compile_s,
        steady_sps=updates_this_call * batch / run_s if updates_this_call else math.nan,
        final_returns=final_returns(columns["episode_return"]),
    )
    write_outputs(folder, spec, result)
    return result


def write_outputs(folder: RunFolder, spec: RunSpec, result: TrainResult) -> None:
    """curve.png (a band across seeds per combination) and summary.json of a finished call."""
    members, columns = result.members, result.metrics
    curves = {}
    for c, combo in enumerate(spec.combos):
        index = [i for i, m in enumerate(members) if m.combo == c]
        if not index:
            continue
        if combo:
            label = ", ".join(f"{k}={v:g}" for k, v in combo)
        else:
            label = "mean episode return" if len(index) == 1 else f"mean of {len(index)} seeds"
        curves[label] = columns["episode_return"][index]
    plot_learning_curve(
        columns["env_steps"][0] if columns["env_steps"].size else [],
        curves,
        folder.curve_path,
        title=f"{spec.config.env} ({_seed_label(spec.seeds)})",
        solved=envs.make(spec.config.env, **dict(spec.config.env_kwargs)).solved_return,
    )
    folder.write_summary(result.to_json())


def _seed_label(seeds: tuple[int, ...]) -> str:
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"
