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
import errno
import hashlib
import json
import os
import socket
import sys
import threading
import time
from typing import NamedTuple

import jax
import numpy as np
from jax.experimental import multihost_utils

from jaxppo.errors import EXIT_FAILED, ClusterError, ConfigError, RunFolderError, first_line
from jaxppo.store import checkpoint
from jaxppo.store.metrics import columns_to_rows
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.spec import RunSpec
from jaxppo.system import threads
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
    heartbeat_timeout_s: int = 30  # how long a silent process may go before the job stops


@contextlib.contextmanager
def joined(cluster: Cluster):
    """Joins the `jax.distributed` job for the duration (None fields: from the environment);
    yields `(process index, process count)`. Process 0 listens on the coordinator's own
    interface only; a job that does not form within `join_timeout_s` is a `ClusterError`."""
    where = f"at {cluster.coordinator} " if cluster.coordinator else ""
    if cluster.coordinator and cluster.process_id == 0:
        check_port_free(cluster.coordinator)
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
        with threads.pinned_to_one_core():  # the job's backend gets one compute thread
            jax.distributed.initialize(
                coordinator_address=cluster.coordinator,
                num_processes=cluster.num_processes,
                process_id=cluster.process_id,
                initialization_timeout=cluster.join_timeout_s + JAX_DEADLINE_MARGIN_S,
                # A lost process ends the job after this long (JAX's default: 100 s), from C++:
                # `host_guard` turns that end into one line.
                heartbeat_timeout_seconds=cluster.heartbeat_timeout_s,
                coordinator_bind_address=cluster.coordinator,
            )
            jax.devices()
    except (RuntimeError, ValueError) as e:  # JAX's own: no job found, a bad address
        reason = first_line(e, type(e).__name__)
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


def check_port_free(address: str) -> None:
    """Refuses, in one line, a coordinator address process 0 cannot listen on: a port in use
    (another job's coordinator, whose processes JAX's runtime would otherwise reach and
    crash) or a host that is not this machine's. JAX's own bind does not fail cleanly (its
    server shares ports), so a plain socket tries first: bound, then closed, never used."""
    host, _, port = address.rpartition(":")
    host = host.strip("[]")
    try:
        found = socket.getaddrinfo(host, int(port), type=socket.SOCK_STREAM)
        family, kind, proto, _, where = found[0]
        with socket.socket(family, kind, proto) as probe:
            # A port left in TIME_WAIT by an earlier job is free to listen on.
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(where)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise ClusterError(
                f"port {port} of {host} is in use (another job's coordinator?): process 0 "
                f"cannot listen at {address}; give this job a free --coordinator port"
            ) from None
        raise ClusterError(
            f"process 0 cannot listen at {address} ({e.strerror or e}): --coordinator names "
            "process 0's own host and a free port"
        ) from None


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


def train_on_hosts(folder: RunFolder, spec: RunSpec | None, cluster: Cluster) -> TrainResult | None:
    """One process of a `jax.distributed` job training `spec` (its `processes` ignored: the
    job's size decides): its share into `shards/<process id>`; process 0 locks the folder,
    creates or checks it, and returns the merged result (None elsewhere). Started again
    with the same flags, every process resumes its share. `spec` None: resume the run in
    `folder` (`train --resume RUN` with cluster flags), whose spec process 0 reads and
    passes to every process."""
    with joined(cluster) as (index, count):
        if spec is None:
            spec = _resumed_spec(folder, index, count)
        spec = RunSpec(
            spec.config, spec.hparams, spec.seed, spec.num_seeds, spec.sweep, processes=count
        ).validate()
        check_trainable(spec, resume=False, hosts=True)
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


def _resumed_spec(folder: RunFolder, index: int, count: int) -> RunSpec:
    """The spec of the run to resume, read by process 0 (the others may not see its
    config.json: another host's disk) and sent to every process over the job's own
    collectives; a run that cannot be resumed is refused by every process alike."""
    payload = b""
    if index == 0:
        try:
            spec = folder.read_spec()
            if spec.processes != count:
                raise ConfigError(
                    f"{str(folder.path)!r} was trained over {spec.processes} processes; resume "
                    f"it with --num-processes {spec.processes} (a run cannot change how its "
                    "agents split)"
                )
            payload = json.dumps({"spec": spec.to_json()}).encode()
        except ConfigError as e:
            payload = json.dumps({"error": str(e)}).encode()
    size = int(multihost_utils.broadcast_one_to_all(np.int32(len(payload))))
    data = np.frombuffer(payload, np.uint8) if index == 0 else np.zeros(size, np.uint8)
    received = json.loads(bytes(np.asarray(multihost_utils.broadcast_one_to_all(data))))
    if "error" in received:
        raise ConfigError(received["error"])
    return RunSpec.from_json(received["spec"], "process 0's config.json")
