"""The `jax.distributed` side of `jaxppo train`: the job the flags describe, and one process
of it run as a watched child (`training.host_guard`)."""

from __future__ import annotations

import argparse
import json
import signal

from jaxppo.errors import ConfigError, UsageError
from jaxppo.system import signals


def cluster_from_flags(args: argparse.Namespace):
    """The `jax.distributed` job the flags describe (None when training locally)."""
    from jaxppo.training.hosts import Cluster

    given = [args.coordinator, args.num_processes, args.process_id]
    if args.distributed:
        if any(v is not None for v in given):
            raise UsageError(
                "jaxppo train: error: --distributed reads the job from the environment; "
                "drop --coordinator, --num-processes and --process-id"
            )
        return Cluster(None, None, None, *_cluster_timeouts(args))
    if all(v is None for v in given):
        return None
    if any(v is None for v in given):
        raise UsageError(
            "jaxppo train: error: --coordinator, --num-processes and --process-id go together"
        )
    if args.num_processes < 1 or not 0 <= args.process_id < args.num_processes:
        raise ConfigError(
            f"process-id must be in [0, num-processes - 1] and num-processes >= 1; got "
            f"{args.process_id} of {args.num_processes}"
        )
    return Cluster(args.coordinator, args.num_processes, args.process_id, *_cluster_timeouts(args))


def _cluster_timeouts(args: argparse.Namespace) -> tuple[int, int]:
    for name in ("join_timeout", "heartbeat_timeout"):
        if getattr(args, name) < 1:
            flag = name.replace("_", "-")
            raise ConfigError(f"{flag} must be at least 1 second, got {getattr(args, name)}")
    return args.join_timeout, args.heartbeat_timeout


def train_distributed(args, spec, cluster, out) -> int:
    """One process of a `jax.distributed` job (`train.hosts`) training `spec` into `out`
    (`spec` None: resuming the run there); process 0 prints the summary."""
    from jaxppo.store.run_folder import RunFolder
    from jaxppo.training import host_guard
    from jaxppo.training.hosts import train_on_hosts

    if not host_guard.is_child():  # the work runs in a child whose end is one line
        return _watched(args, cluster)
    signals.die_with_parent(host_guard.parent_pid(), signal.SIGKILL)  # killed together
    result = train_on_hosts(RunFolder(out), spec, cluster)
    if result is not None:
        print(json.dumps(result.to_json()) if args.json else result.summary())
    return 0


def _watched(args: argparse.Namespace, cluster) -> int:
    """Runs this process of the job as a watched child (`training.host_guard`)."""
    from jaxppo.training import host_guard

    if cluster.coordinator is not None:
        where = f"process {cluster.process_id} of {cluster.num_processes} of the job at "
        describe = where + cluster.coordinator
    else:
        describe = "this process of the jax.distributed job"
    return host_guard.run_watched(args.argv, describe, cluster.heartbeat_timeout_s)
