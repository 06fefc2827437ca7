"""One process's share of a run over processes or hosts: trains share `k` of the run into
`shards/<k>/` with the ordinary single-process driver, resuming what the shard holds.

`python -m jaxppo.training.share RUN --share K --core C --parent PID` is the process the
local launcher (`processes.py`) starts; `train_share` also serves each host of a
`jax.distributed` job.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from jaxppo.errors import RunFolderError, report_errors
from jaxppo.store.files import refuse_link
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.shards import SHARDS, shard_folder
from jaxppo.store.spec import RunSpec
from jaxppo.system import compile_cache, signals, threads
from jaxppo.training.clock import RunClock
from jaxppo.training.local import train_locked
from jaxppo.training.result import TrainResult

COMPILED = "jaxppo-compiled"  # what process 0 prints once its program is compiled (and cached)


def train_share(
    folder: RunFolder,
    spec: RunSpec,
    index: int,
    on_compiled=None,
    clock: RunClock | None = None,
    before_compile=None,
) -> TrainResult:
    """Trains share `index` of `spec` into `shards/<index>` (resuming what it holds); its
    `wall_s` follows the run's `clock` when one is given, else its own."""
    share = spec.shard(index)
    shard = shard_folder(folder, index)
    # Every process checks its own shard (a host of a jax.distributed job has no parent that
    # checked it): a symlinked `shards` or shard would aim its writes elsewhere.
    refuse_link(folder.path / SHARDS)
    refuse_link(shard.path)
    with shard.lock():
        resume = shard.holds_run()
        if resume and shard.read_spec() != share:
            raise RunFolderError(f"{str(shard.path)!r} holds another share of another run")
        if not resume:
            shard.create(share)
        return train_locked(
            shard,
            share,
            time.perf_counter(),
            resume,
            False,
            on_compiled=on_compiled,
            before_compile=before_compile,
            shard=True,
            clock=clock,
        )


def run_local_share(folder: RunFolder, index: int, core: int, clock: RunClock) -> None:
    """One process of `train_local_processes`: trains its share on `core`.

    Every process starts at once. Process 0 compiles and prints `COMPILED` once its program
    is in the persistent cache; the others trace and lower theirs meanwhile, then wait for a
    line on stdin (the launcher's go, once process 0 has compiled) and load the program from
    the cache. An end of stdin instead (process 0 failed) ends them at once, quietly.

    The backend starts on `core` (a one-thread compute pool, as every process has), the
    compile runs on every core the launcher allowed, and then every thread moves to `core`,
    so that the shares compute side by side, one a core.
    """
    threads.start_backend(core)
    compile_cache.enable()

    def wait_for_process_0() -> None:
        if not sys.stdin.readline():
            raise SystemExit(1)  # process 0 failed: the launcher reports it

    def announce() -> None:
        threads.pin_every_thread({core})
        if index == 0:
            print(COMPILED, flush=True)

    train_share(
        folder,
        folder.read_spec(),
        index,
        on_compiled=announce,
        clock=clock,
        before_compile=wait_for_process_0 if index else None,
    )


def main(argv: list[str] | None = None) -> int:
    """`python -m jaxppo.training.share RUN_DIR --share K --core C --parent PID`: one process
    of a local multi-process run (started by `train_local_processes`)."""
    parser = argparse.ArgumentParser(prog="jaxppo-share")
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--share", type=int, required=True)
    parser.add_argument("--core", type=int, required=True)
    parser.add_argument("--parent", type=int, required=True, help="the launcher's pid")
    parser.add_argument(
        "--clock", type=RunClock.parse, required=True, help="the run's clock: OFFSET,STARTED"
    )
    args = parser.parse_args(argv)
    signals.die_with_parent(args.parent)
    # SIGTERM keeps its default (the launcher's stop ends a child at once; its files hold at
    # any instant); a second Ctrl-C waits for the first one's clean-up.
    signals.stop_on_first_signal(signals.inherited_ignored() | {signal.SIGTERM})

    def work() -> int:
        run_local_share(RunFolder(args.run_dir), args.share, args.core, args.clock)
        return 0

    return report_errors(work)


if __name__ == "__main__":
    sys.exit(main())
