"""A run's agents over the hosts of a `jax.distributed` job.

Every host runs `jaxppo train ... --coordinator HOST:PORT --num-processes P --process-id I`
(or lets `jax.distributed.initialize()` read SLURM's and other cluster managers'
environment). Process `k` trains share `k` into `shards/<k>/` (`share.train_share`), then
`process_allgather` brings every share's final state and metrics to process 0, which writes
the merged run folder. JAX's own runtime (its coordination service and collectives) carries
all of it; nothing here speaks to the network itself. The processes compile side by side
(each its own devices).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import threading
import time
from typing import NamedTuple

import jax
import numpy as np
from jax.experimental import multihost_utils

from jaxppo.errors import EXIT_FAILED, ClusterError, ConfigError, RunFolderError
from jaxppo.store import checkpoint
from jaxppo.store.metrics import columns_to_rows
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.spec import RunSpec
from jaxppo.training.result import TrainResult, write_merged
from jaxppo.training.share import train_share
from jaxppo.training.trainer import check_trainable

JAX_DEADLINE_MARGIN_S = 30  # JAX's own join deadline, past ours (its end is a C++ abort)


class Cluster(NamedTuple):
    """Where this process stands in a `jax.distributed` job (None fields: read from the
    environment by `jax.distributed.initialize`, e.g. under SLURM)."""

    coordinator: str | None
    num_processes: int | None
    process_id: int | None
    join_timeout_s: int = 60  # how long every process waits for the others to join


@contextlib.contextmanager
def joined(cluster: Cluster):
    """Joins the `jax.distributed` job for the duration (None fields: from the environment);
    yields `(process index, process count)`. Process 0 listens on the coordinator's own
    interface only; a job that does not form within `join_timeout_s` is a `ClusterError`."""
    where = f"at {cluster.coordinator} " if cluster.coordinator else ""
    # A job that does not form makes JAX abort the process from C++ (a stack, no exception):
    # a watchdog says so in one line first, and JAX's own deadline is set past it.
    watchdog = threading.Timer(
        cluster.join_timeout_s,
        _give_up,
        (f"could not join the jax.distributed job {where}within {cluster.join_timeout_s} s: "
         "not every process joined (same --coordinator, --num-processes, and a distinct "
         "--process-id on each?)",),
    )  # fmt: skip
    watchdog.daemon = True
    watchdog.start()
    try:
        jax.distributed.initialize(
            coordinator_address=cluster.coordinator,
            num_processes=cluster.num_processes,
            process_id=cluster.process_id,
            initialization_timeout=cluster.join_timeout_s + JAX_DEADLINE_MARGIN_S,
            coordinator_bind_address=cluster.coordinator,
        )
    except (RuntimeError, ValueError) as e:  # JAX's own: no job found, a bad address
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ClusterError(
            f"could not join the jax.distributed job {where}within {cluster.join_timeout_s} s: "
            f"{reason[:300]}"
        ) from None
    finally:
        watchdog.cancel()
    try:
        yield jax.process_index(), jax.process_count()
    finally:
        jax.distributed.shutdown()


def _give_up(message: str) -> None:
    """The watchdog's end: one line, exit 1, before JAX's C++ abort can print its stack."""
    print(f"jaxppo: error: {message}", file=sys.stderr, flush=True)
    os._exit(EXIT_FAILED)


def run_distributed(folder: RunFolder, spec: RunSpec) -> TrainResult | None:
    """One process of a joined multi-host job (see `joined`): trains its share into
    `shards/<process index>`, then gathers every share to process 0, which writes the merged
    run folder. Returns the merged `TrainResult` on process 0, None elsewhere."""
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


def _gather(
    folder: RunFolder, spec: RunSpec, result: TrainResult, start: float
) -> TrainResult | None:
    """Brings every share's state and metrics to process 0, which writes the merged run."""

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
    state = jax.tree_util.tree_unflatten(treedef, [merge(x) for x in gathered])
    return write_merged(folder, spec, state, columns_to_rows(columns, spec.members), timings, start)


def spec_digest(spec: RunSpec) -> np.ndarray:
    """The spec as 8 uint32 words of its SHA-256 (what the processes of a job compare)."""
    text = json.dumps(spec.to_json(), sort_keys=True).encode()
    return np.frombuffer(hashlib.sha256(text).digest(), np.uint32).copy()


def _agree(spec: RunSpec) -> None:
    """Every process of the job must train the same spec: started with different flags,
    they would train their shares differently under one config.json. All refuse alike."""
    digests = np.asarray(multihost_utils.process_allgather(spec_digest(spec)))  # [K, 8]
    differ = [k for k in range(len(digests)) if not np.array_equal(digests[k], digests[0])]
    if differ:
        raise ConfigError(
            f"the processes of the jax.distributed job were started with different settings "
            f"(process {differ[0]} differs from process 0); start every process with the same "
            "flags"
        )


def train_on_hosts(folder: RunFolder, spec: RunSpec, cluster: Cluster) -> TrainResult | None:
    """One process of a `jax.distributed` job training `spec` (its `processes` ignored: the
    job's size decides): its share into `shards/<process id>`; process 0 locks the folder,
    creates or checks it, and returns the merged result (None elsewhere). Started again
    with the same flags, every process resumes its share."""
    with joined(cluster) as (index, count):
        spec = RunSpec(
            spec.config, spec.hparams, spec.seed, spec.num_seeds, spec.sweep, processes=count
        ).validate()
        check_trainable(spec, resume=False)
        _agree(spec)
        if index != 0:
            run_distributed(folder, spec)
            return None
        with folder.lock():
            if not folder.holds_run():
                folder.create(spec)
            elif folder.read_spec() != spec:
                raise ConfigError(
                    f"{str(folder.path)!r} holds another run; a distributed run resumes when "
                    "started again with the same flags"
                )
            return run_distributed(folder, spec)
