"""The host-level training loop of one process: compile once, run chunks of updates,
record, checkpoint.

Between chunks of updates (one compiled program, input buffers donated) `train_locked`
updates the progress display, appends every agent's rows to `metrics.csv`, then writes the
checkpoint (in that order: see `store.run_folder`), and stops on NaN/inf.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Sequence

import jax
import numpy as np

from jaxppo.analysis import plotting
from jaxppo.errors import EnvFailed, RunFolderError, TrainingDiverged, TrainingInterrupted
from jaxppo.ppo.update import UpdateMetrics
from jaxppo.store import checkpoint, tensorboard
from jaxppo.store.metrics import chunk_rows, rows_to_columns
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.spec import RunSpec
from jaxppo.store.tensorboard import TensorBoardLog
from jaxppo.training.backends import backend_of, resume_hint
from jaxppo.training.clock import RunClock
from jaxppo.training.program import Program, chunk_length
from jaxppo.training.progress import Progress, UpdateLog
from jaxppo.training.result import TrainResult, final_returns, write_outputs
from jaxppo.training.sinks import Bar, Chunk, Lines, RunFiles, Sink, TensorBoard


def compile_program(
    spec: RunSpec, length: int, before_compile: Callable[[], None] | None = None
) -> Program:
    """The run's program for its backend, chunks of at most `length` updates
    (`before_compile`: see `jax_program.compile_pair`)."""
    return backend_of(spec).compile(spec, length, before_compile)


def _import_meanwhile() -> None:
    """Imports what the run needs after compiling (pyplot for curve.png, tensorboardX: most
    of a second together) on a thread, while XLA compiles with the GIL released."""

    def imports():
        plotting.pyplot()
        tensorboard.import_tensorboardx()

    # Not a daemon: the interpreter waits for it at exit. A daemon thread killed mid-import
    # of a C extension (a SIGTERM during compile ends the process early) can crash Python's
    # shutdown with a segmentation fault.
    threading.Thread(target=imports, name="jaxppo-imports", daemon=False).start()


def _first_bad_update(metrics: UpdateMetrics, count: int) -> int | None:
    """Index (within the chunk) of the first update where any seed's loss or parameters
    stopped being finite; metrics leaves are `[S, L]`."""
    losses = np.stack([metrics.policy_loss, metrics.value_loss, metrics.entropy, metrics.approx_kl])
    bad = ~np.all(np.isfinite(losses), axis=(0, 1)) | ~np.all(metrics.params_finite, axis=0)
    idx = np.flatnonzero(bad[:count])
    return int(idx[0]) if idx.size else None


def train_locked(
    folder: RunFolder,
    spec: RunSpec,
    start: float,
    resume: bool,
    progress: bool,
    stop_after: int | None = None,
    on_compiled: Callable[[], None] | None = None,
    before_compile: Callable[[], None] | None = None,
    shard: bool = False,
    clock: RunClock | None = None,
    log_every: int | None = None,
    sinks: Sequence[Sink] = (),
) -> TrainResult:
    """Trains `spec` in this process into `folder`, whose lock the caller holds.

    `on_compiled()` is called once the program is compiled and `before_compile()` once it is
    lowered (the multi-process driver uses them to let one process compile for all); `shard`
    says the folder is one share of a multi-process run (its TensorBoard series name their
    agents) and `clock` the run's clock its `wall_s` follows (else this call's seconds after
    the last row's `wall_s`); `log_every` prints one line every that many updates
    (`progress.UpdateLog`); `sinks` get every chunk after the run's own (`training.sinks`).
    """
    config, members = spec.config, spec.members
    flat_config = spec.to_json()
    num_updates = config.num_updates
    length = chunk_length(num_updates)
    _import_meanwhile()
    try:
        program = compile_program(spec, length, before_compile)
    except EnvFailed as e:  # a gymnasium env's first reset
        raise EnvFailed(f"{e}; {_what_is_kept(folder, 0)}") from None
    if on_compiled is not None:
        on_compiled()
    state = program.state
    if resume and folder.checkpoint_path.exists():
        state, _ = checkpoint.load(folder.checkpoint_path, state, flat_config)
    done_updates = int(np.asarray(state.update_step).reshape(-1)[0])
    # Everything before the first update: tracing and compiling init and the chunk, mostly.
    compile_s = time.perf_counter() - start

    rows = _covered_rows(folder, done_updates, len(members))
    wall_offset = float(rows[-1]["wall_s"]) if rows else 0.0
    batch = config.batch_size * len(members)
    bar = Progress(num_updates * batch, done_updates * batch, enabled=progress)
    files = RunFiles(folder, flat_config, saved=done_updates)
    outputs = [files, *_run_outputs(folder, spec, rows, bar, shard, log_every), *sinks]

    def wall() -> float:  # the new rows' wall_s
        if clock is not None:
            return max(clock.now(), wall_offset)  # never behind the shard's last row
        return wall_offset + time.perf_counter() - start

    run_start = time.perf_counter()
    try:
        state, done_updates, updates_this_call = _run_chunks(
            program, state, done_updates, spec, folder, outputs, rows, wall, stop_after
        )
    except KeyboardInterrupt:
        raise _interrupted(spec, folder, files.saved) from None
    except EnvFailed as e:
        raise EnvFailed(f"{e}; {_what_is_kept(folder, files.saved)}") from None
    finally:
        # Every one is closed even if one's close raises (the first error then propagates).
        with contextlib.ExitStack() as closing:
            closing.callback(program.close)
            for sink in outputs:
                closing.callback(sink.close)
    run_s = time.perf_counter() - run_start

    columns = rows_to_columns(rows, members)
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


def _run_outputs(folder, spec, rows, bar: Progress, shard: bool, log_every) -> list[Sink]:
    """The run's own sinks after its files: TensorBoard, the progress bar and the lines of
    `--log-every`. TensorBoard is written between chunks from the host copies of the rows
    (a small part of a chunk); `rows` are the ones it already holds."""
    members, flat_config = spec.members, spec.to_json()
    tb_log = TensorBoardLog(
        folder.path, members, flat_config, previous_rows=rows, name_agents=shard
    )
    outputs: list[Sink] = [TensorBoard(tb_log), Bar(bar)]
    if log_every:
        outputs.append(Lines(UpdateLog(log_every, spec.config.num_updates, bar)))
    return outputs


def _run_chunks(program, state, done_updates, spec, folder, outputs, rows, wall, stop_after):
    """The chunk loop: runs chunks from `done_updates` until the run's last update (or
    `stop_after` updates), handing each to every sink of `outputs` and appending its rows to
    `rows`; returns `(state, done_updates, updates this call)`. A non-finite chunk saves the
    last good state and raises `TrainingDiverged`."""
    config, members = spec.config, spec.members
    num_updates, length = config.num_updates, chunk_length(config.num_updates)
    batch = config.batch_size * len(members)
    run_start = time.perf_counter()
    updates_this_call = 0
    recent = math.nan  # mean return of the last chunk's finished episodes
    host_state = checkpoint.to_host(state)  # the last good state, kept for a divergence
    while done_updates < num_updates and (stop_after is None or updates_this_call < stop_after):
        count = min(length, num_updates - done_updates)
        state, metrics = program.run(state, count)
        metrics = jax.device_get(metrics)
        bad = _first_bad_update(metrics, count)
        if bad is not None:
            checkpoint.save(folder.checkpoint_path, host_state, spec.to_json(), done_updates)
            raise TrainingDiverged(
                f"non-finite loss or parameters at update {done_updates + bad + 1}; "
                f"kept the last good checkpoint (update {done_updates}) in {folder.path}"
            )
        new_rows = chunk_rows(metrics, members, done_updates + 1, count, wall())
        done_updates += count
        updates_this_call += count
        host_state = checkpoint.to_host(state)
        rows.extend(new_rows)
        recent = _mean_return(metrics, count, recent)
        sps = updates_this_call * batch / (time.perf_counter() - run_start)
        chunk = Chunk(new_rows, host_state, done_updates, num_updates, count * batch, sps, recent)
        for sink in outputs:
            sink.write(chunk)
    return state, done_updates, updates_this_call


def _covered_rows(folder: RunFolder, done_updates: int, agents: int) -> list[dict]:
    """metrics.csv's rows up to the checkpoint's update; rows past it (a kill between the two
    writes) or a torn last line are dropped from the file, atomically."""
    rows, clean = folder.read_metrics(upto_update=done_updates)
    if len(rows) != done_updates * agents:
        raise RunFolderError(
            f"{str(folder.metrics_path)!r} holds {len(rows)} rows up to update "
            f"{done_updates}; the checkpoint covers {done_updates * agents}"
        )
    if not clean:
        folder.rewrite_metrics(rows)
    return rows


def _mean_return(metrics: UpdateMetrics, count: int, previous: float) -> float:
    """The mean return of the episodes the chunk's agents finished (`previous` if none)."""
    returns = np.asarray(metrics.episode_return[:, :count], float)
    finite = returns[np.isfinite(returns)]
    return float(finite.mean()) if finite.size else previous


def _what_is_kept(folder: RunFolder, saved: int) -> str:
    """What a run stopped by its env leaves in its folder."""
    if saved:
        return f"{folder.path} keeps the metrics and the state of its first {saved} updates"
    return f"no update had finished: {folder.path} holds the run's settings only"


def _interrupted(spec: RunSpec, folder: RunFolder, saved: int) -> TrainingInterrupted:
    """What an interrupted run says: the update its checkpoint holds and how to go on."""
    how = resume_hint(spec, folder)
    if saved:
        kept = f"the checkpoint of update {saved} is kept in {folder.path}"
    else:
        kept = f"no update had finished, so a resume of {folder.path} starts from scratch"
    return TrainingInterrupted(
        f"interrupted at update {saved} of {spec.config.num_updates}; {kept} ({how})"
    )
