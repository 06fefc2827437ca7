"""Agents over processes: one JAX process per core here, or per host, with `jax.distributed`.

A run's agents (combinations x seeds) split into `processes` equal shares (`RunSpec.shard`).
Process `k` trains share `k` with the ordinary single-process driver into the run folder's
`shards/<k>/` (its own lock, checkpoints and metrics, so each share resumes on its own), then
all processes meet in `jax.distributed`'s runtime: `process_allgather` brings every share's
final state and metrics to process 0, which writes the run folder's merged `metrics.csv`,
`checkpoint.msgpack`, `curve.png` and `summary.json`. JAX's own runtime (its coordination
service and collectives) carries all of it; nothing here speaks to the network itself.

On one machine `train_local_processes` starts the processes itself, each pinned to its own
core, with the coordinator on 127.0.0.1; across machines every host runs
`jaxppo train ... --coordinator HOST:PORT --num-processes P --process-id I` (or lets
`jax.distributed.initialize()` read SLURM's and other cluster managers' environment).
Locally, one process compiles first and the others load its program from the persistent
compilation cache, so spreading a run over the cores does not multiply its compile time;
the processes of a multi-host job compile side by side (each its own devices).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxppo.runs.run_folder import RunFolder, RunFolderError, RunSpec

SHARDS = "shards"
COMPILED = "jaxppo-compiled"  # process 0 has compiled (a line, or a barrier's name)


class Cluster(NamedTuple):
    """Where this process stands in a `jax.distributed` job (None fields: read from the
    environment by `jax.distributed.initialize`, e.g. under SLURM)."""

    coordinator: str | None
    num_processes: int | None
    process_id: int | None


def available_cores() -> list[int]:
    """The cores this process may run on."""
    return sorted(os.sched_getaffinity(0))


# A second process costs its own start-up and its wait for the first one's compile (about 4 s
# on a 2-core machine), so it pays only for work that takes one core twice that: each process
# gets at least this many env steps (all its agents together). Measured: 2 seeds x 41k steps
# took 11.3 s over two processes and 4.2 s in one.
MIN_STEPS_PER_PROCESS = 1_000_000


def _work(spec: RunSpec) -> int:
    """Env steps the run takes, all its agents together."""
    return spec.config.num_updates * spec.config.batch_size * len(spec.members)


def default_processes(spec: RunSpec) -> int:
    """As many processes as cores, at most one per agent and one per `MIN_STEPS_PER_PROCESS`
    steps of work, splitting the agents evenly."""
    most = min(
        len(available_cores()), len(spec.members), max(1, _work(spec) // MIN_STEPS_PER_PROCESS)
    )
    for k in range(most, 0, -1):
        if spec.num_seeds % k == 0 or len(spec.combos) % k == 0:
            return k
    return 1


def describe_processes(spec: RunSpec, processes: int) -> str:
    """The one line a run prints about the processes it chose itself."""
    agents = len(spec.members)
    if processes > 1:
        return f"{processes} processes, one per core, share the {agents} agents"
    cores = len(available_cores())
    if agents > 1 and cores > 1:
        return (
            f"1 process: {_work(spec):,} env steps is too little work to repay a second process's "
            f"start-up (each needs {MIN_STEPS_PER_PROCESS:,}; --processes {cores} to force it)"
        )
    return ""


def shard_folder(folder: RunFolder, index: int) -> RunFolder:
    return RunFolder(folder.path / SHARDS / str(index))


# --- the parent of local processes --------------------------------------------------------------


def train_local_processes(folder: RunFolder, spec: RunSpec, start: float, progress: bool):
    """Trains `spec` in `spec.processes` pinned processes on this machine (the caller holds
    the run folder's lock), merges their shares and returns the merged `TrainResult`.

    Process 0 starts first and says when it has compiled; the others start then and load
    the same program from the persistent compilation cache instead of compiling it again.
    """
    from jaxppo.runs.progress import Progress
    from jaxppo.runs.trainer import TrainingInterrupted

    cores = available_cores()
    env = dict(os.environ)
    own_cache = None
    if env.get("JAXPPO_COMPILE_CACHE", "").lower() in ("0", "off", "false", "no"):
        # The processes share their one compile through a cache, so give them one.
        own_cache = tempfile.TemporaryDirectory(prefix="jaxppo-xla-")
        env["JAXPPO_COMPILE_CACHE"] = own_cache.name
    children: list[subprocess.Popen] = []
    logs = []

    def launch(k: int) -> subprocess.Popen:
        log = tempfile.TemporaryFile(mode="w+")
        logs.append(log)
        cmd = [sys.executable, "-m", "jaxppo.runs.distributed", str(folder.path)]
        cmd += ["--share", str(k), "--core", str(cores[k % len(cores)])]
        child = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=log, text=True)
        children.append(child)
        return child

    steps_per_row = spec.config.batch_size
    total = spec.config.num_updates * steps_per_row * len(spec.members)
    bar = Progress(total, 0, enabled=progress)
    tails = [ShardTail(shard_folder(folder, k)) for k in range(spec.processes)]
    shown = 0  # rows the bar has counted

    def report() -> None:
        nonlocal shown
        for tail in tails:
            tail.poll()
        rows = sum(t.rows for t in tails)
        if rows > shown:
            # Every process's newest chunk: the mean of their mean returns.
            recent = [t.recent_return for t in tails if math.isfinite(t.recent_return)]
            sps = rows * steps_per_row / (time.perf_counter() - start)
            bar.update(
                (rows - shown) * steps_per_row,
                sps=sps,
                episode_return=float(np.mean(recent)) if recent else math.nan,
            )
            shown = rows

    try:
        first = launch(0)
        for line in first.stdout:  # until process 0 has compiled (or ended)
            if line.strip() == COMPILED:
                break
        for k in range(1, spec.processes):
            launch(k)
        while any(c.poll() is None for c in children):
            if any(c.poll() not in (None, 0) for c in children):
                break  # one failed: stop the others rather than merge a partial run
            time.sleep(1.0)
            report()
        report()  # the rows of the last second
    except KeyboardInterrupt:
        # Ctrl-C reached the whole process group; a SIGTERM reached only this process: pass
        # it on. Each process stops at its next chunk boundary and keeps its last checkpoint.
        for c in children:
            if c.poll() is None:
                c.send_signal(signal.SIGTERM)
        for c in children:
            c.wait()
        raise TrainingInterrupted(_interrupted(folder)) from None
    finally:
        bar.close()
        for c in children:
            if c.poll() is None and any(other.poll() for other in children):
                c.terminate()
        for c in children:
            c.wait()
            if c.stdout is not None:
                c.stdout.close()
        messages = [_last_message(log) for log in logs]
        if own_cache is not None:
            own_cache.cleanup()
    codes = [c.returncode for c in children]
    if any(codes) or len(children) < spec.processes:
        k = next((i for i, code in enumerate(codes) if code), 0)
        if codes[k] == 130:
            raise TrainingInterrupted(_interrupted(folder))
        detail = messages[k].removeprefix("jaxppo: ").removeprefix("error: ") or f"exit {codes[k]}"
        raise RunFolderError(f"process {k} of {spec.processes} failed: {detail}")
    return merge_shards(folder, spec, start)


def _interrupted(folder: RunFolder) -> str:
    return (
        f"interrupted; every share's last checkpoint is kept in {folder.path / SHARDS} "
        f"(resume with: jaxppo train --resume {folder.path})"
    )


def _last_message(log) -> str:
    """The last one-line message a process printed (`jaxppo: ...`), for the parent's error."""
    log.seek(0)
    lines = [line for line in log.read().splitlines() if line.startswith("jaxppo:")]
    log.close()
    return lines[-1] if lines else ""


class ShardTail:
    """Follows a shard's metrics.csv as it grows (for the parent's progress line): how many
    rows it holds and the mean return of the episodes its newest chunk finished."""

    def __init__(self, folder: RunFolder):
        self.path = folder.metrics_path
        self.offset = 0  # bytes of whole lines read so far
        self.rows = 0
        self.recent_return = math.nan
        self._column: int | None = None  # episode_return's index, from the header

    def poll(self) -> None:
        try:
            with self.path.open("rb") as f:
                if os.fstat(f.fileno()).st_size < self.offset:  # rewritten on resume: restart
                    self.offset, self.rows, self._column = 0, 0, None
                f.seek(self.offset)
                data = f.read()
        except OSError:
            return
        whole = data[: data.rfind(b"\n") + 1]  # a line still being written waits
        if not whole:
            return
        self.offset += len(whole)
        lines = whole.decode(errors="replace").splitlines()
        if self._column is None:
            self._column = lines.pop(0).split(",").index("episode_return")
        returns = []
        for line in lines:
            fields = line.split(",")
            try:
                returns.append(float(fields[self._column]))
            except (IndexError, ValueError):
                continue
        self.rows += len(lines)
        finite = [r for r in returns if math.isfinite(r)]
        if finite:
            self.recent_return = sum(finite) / len(finite)


def merge_shards(folder: RunFolder, spec: RunSpec, start: float):
    """Writes the run folder's merged metrics, checkpoint, curve and summary from its
    finished shards (all on this machine); returns the merged `TrainResult`."""
    from jaxppo.runs.trainer import metric_columns

    state, update = load_shards(folder, spec)
    rows = []
    summaries = []
    for k in range(spec.processes):
        shard = shard_folder(folder, k)
        shard_rows, _ = shard.read_metrics(upto_update=update)
        # A share of a sweep numbers its combinations from 0: back to the run's numbering.
        local = {
            (m.combo, m.seed): g
            for m, g in zip(spec.shard(k).members, spec.shard_members(k), strict=True)
        }
        for row in shard_rows:
            row["combo"] = local[(row["combo"], row["seed"])].combo
        rows += shard_rows
        summaries.append(shard.read_summary() or {})
    rows.sort(key=lambda r: (r["update"], spec.members.index((r["combo"], r["seed"]))))
    columns = metric_columns(rows, spec.members)
    timings = np.array(
        [
            [s.get("compile_s") or 0.0, s.get("steady_sps") or np.nan, s.get("total_s") or 0.0]
            for s in summaries
        ],
        float,
    )
    return _write_merged(folder, spec, state, rows, columns, timings, update, start)


def _write_merged(folder, spec, state, rows, columns, timings, update, start):
    from jaxppo.runs import checkpoint
    from jaxppo.runs.trainer import TrainResult, final_returns, write_outputs

    folder.rewrite_metrics(rows)
    checkpoint.save(folder.checkpoint_path, state, spec.to_json(), update)
    merged = TrainResult(
        run_dir=folder.path,
        members=spec.members,
        state=state,
        metrics=columns,
        total_s=time.perf_counter() - start,
        compile_s=float(timings[:, 0].max()),
        steady_sps=float(np.nansum(timings[:, 1])),  # the shares ran side by side
        final_returns=final_returns(columns["episode_return"]),
    )
    write_outputs(folder, spec, merged)
    return merged


# --- one process's share ------------------------------------------------------------------------


def train_share(folder: RunFolder, spec: RunSpec, index: int, on_compiled=None):
    """Trains share `index` of `spec` into `shards/<index>` (resuming what it holds)."""
    from jaxppo.runs.trainer import train_locked

    share = spec.shard(index)
    shard = shard_folder(folder, index)
    with shard.lock():
        resume = shard.holds_run()
        if resume and shard.read_spec() != share:
            raise RunFolderError(f"{str(shard.path)!r} holds another share of another run")
        if not resume:
            shard.create(share)
        return train_locked(
            shard, share, time.perf_counter(), resume, False, on_compiled=on_compiled, shard=True
        )


def run_local_share(folder: RunFolder, index: int, core: int) -> None:
    """One process of `train_local_processes`: pinned to `core`, trains its share; process 0
    prints `COMPILED` once its program is compiled (and cached) for the others."""
    os.sched_setaffinity(0, {core})
    from jaxppo.system import compile_cache

    compile_cache.enable()

    def announce() -> None:
        if index == 0:
            print(COMPILED, flush=True)

    train_share(folder, folder.read_spec(), index, on_compiled=announce)


@contextlib.contextmanager
def joined(cluster: Cluster):
    """Joins the `jax.distributed` job for the duration (None fields: from the environment);
    yields `(process index, process count)`."""
    import jax

    jax.distributed.initialize(
        coordinator_address=cluster.coordinator,
        num_processes=cluster.num_processes,
        process_id=cluster.process_id,
    )
    try:
        yield jax.process_index(), jax.process_count()
    finally:
        jax.distributed.shutdown()


def run_distributed(folder: RunFolder, spec: RunSpec):
    """One process of a joined multi-host job (see `joined`): trains its share into
    `shards/<process index>`, then gathers every share to process 0, which writes the merged
    run folder. Returns the merged `TrainResult` on process 0, None elsewhere."""
    import jax

    index, count = jax.process_index(), jax.process_count()
    if count != spec.processes:
        raise RunFolderError(
            f"the run splits over {spec.processes} processes but the job has {count}"
        )
    # Every process compiles for itself, all at once: their devices differ (device ids are
    # global in a job), so one process's cached program would not serve another's.
    start = time.perf_counter()
    result = train_share(folder, spec, index)
    return _gather(folder, spec, result, start)


def _gather(folder: RunFolder, spec: RunSpec, result, start: float):
    """Brings every share's state and metrics to process 0, which writes the merged run."""
    import jax
    from jax.experimental import multihost_utils

    from jaxppo.runs import checkpoint

    def allgather(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        if x.dtype == bool:  # collectives carry numbers
            return np.asarray(multihost_utils.process_allgather(x.astype(np.uint8))).astype(bool)
        return np.asarray(multihost_utils.process_allgather(x))

    names = list(result.metrics)
    metrics = allgather(np.stack([result.metrics[n] for n in names]))  # [K, C, S_k, U]
    leaves, treedef = jax.tree_util.tree_flatten(checkpoint.to_host(result.state))
    gathered = [allgather(leaf) for leaf in leaves]  # [K, S_k, ...]
    timings = allgather(np.array([result.compile_s, result.steady_sps, result.total_s]))
    if jax.process_index() != 0:
        return None
    merged_members = [m for k in range(spec.processes) for m in spec.shard_members(k)]
    order = np.array([merged_members.index(m) for m in spec.members])

    def merge(x: np.ndarray) -> np.ndarray:  # [K, S_k, ...] -> [S, ...] in the spec's order
        return x.reshape(-1, *x.shape[2:])[order]

    columns = {n: merge(metrics[:, i]) for i, n in enumerate(names)}
    if "combo" in columns:  # a share of a sweep numbers its combinations from 0
        combos = np.array([m.combo for m in spec.members], columns["combo"].dtype)
        columns["combo"] = np.broadcast_to(combos[:, None], columns["combo"].shape).copy()
    state = jax.tree_util.tree_unflatten(treedef, [merge(x) for x in gathered])
    update = int(np.asarray(state.update_step).reshape(-1)[0])
    rows = _rows_from_columns(columns, spec)
    return _write_merged(folder, spec, state, rows, columns, timings, update, start)


def _rows_from_columns(columns: dict[str, np.ndarray], spec: RunSpec) -> list[dict]:
    integer = {"combo", "seed", "update", "env_steps"}
    num_updates = columns["update"].shape[1]
    rows = []
    for u in range(num_updates):
        for k in range(len(spec.members)):
            row = {}
            for name, values in columns.items():
                value = values[k, u]
                row[name] = int(value) if name in integer else float(value)
            row["wall_s"] = f"{row['wall_s']:.3f}"
            row["seed"] = spec.members[k].seed  # exact: a float column cannot hold 2^64 - 1
            row["combo"] = spec.members[k].combo  # the run's numbering, not the share's
            rows.append(row)
    return rows


def load_shards(folder: RunFolder, spec: RunSpec):
    """`(stacked state, update)` merged from the shard checkpoints of a multi-process run
    (for a run still training or interrupted, whose merged checkpoint is missing or old)."""
    import jax
    import jax.numpy as jnp

    from jaxppo.runs import checkpoint
    from jaxppo.runs.trainer import state_template

    parts, updates = [], []
    for k in range(spec.processes):
        share, shard = spec.shard(k), shard_folder(folder, k)
        state, payload = checkpoint.load(
            shard.checkpoint_path, state_template(share), share.to_json()
        )
        parts.append(state)
        updates.append(int(payload["update"]))
    if len(set(updates)) != 1:
        raise RunFolderError(
            f"the shards of {str(folder.path)!r} stand at different updates ({updates}); "
            f"finish them with jaxppo train --resume {folder.path}"
        )
    merged_members = [m for k in range(spec.processes) for m in spec.shard_members(k)]
    order = [merged_members.index(m) for m in spec.members]
    state = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[np.asarray(order)], *parts)
    return state, updates[0]


def main(argv: list[str] | None = None) -> int:
    """`python -m jaxppo.runs.distributed RUN_DIR --share K --core C`: one process of a local
    multi-process run (started by `train_local_processes`)."""
    parser = argparse.ArgumentParser(prog="jaxppo-share")
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--share", type=int, required=True)
    parser.add_argument("--core", type=int, required=True)
    args = parser.parse_args(argv)
    from jaxppo.runs.errors import report_errors

    def work() -> int:
        run_local_share(RunFolder(args.run_dir), args.share, args.core)
        return 0

    return report_errors(work)


if __name__ == "__main__":
    sys.exit(main())
