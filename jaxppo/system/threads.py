"""One compute thread in every process the command line trains in: numerics that do not
depend on how many cores a process may use, and a compiler that still uses them all.

XLA:CPU sizes its intra-op thread pool from the cores a process sees when its backend
starts, and splits large contractions over that pool's threads (a weight gradient summed
over a 4096-sample minibatch is cut along the samples), which changes the order of the sums:
the same seed gave different parameters unpinned and under `taskset -c 0`. Every share of a
multi-process run is pinned to one core, so every other process starts its backend while
pinned to one of its cores: its pool has one thread, a one-core process's numerics, whatever
`taskset` or a launcher allowed.

Affinity is a thread's own on Linux, and the threads the backend starts inherit the pinned
one. Once the backend exists, every thread of the process gets the allowed cores back: the
pool keeps the one thread it was sized with (the numerics), while XLA's compiler, which
spreads a program's kernels over as many threads as its own thread may use when it
compiles, codegens on every allowed core again. The compiled program is the same either way
(tests/training/test_affinity.py compares the bits).

A backend that is already running keeps its pool: pinning then changes nothing, so these
are safe to call twice.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator


@contextlib.contextmanager
def pinned_to_one_core(core: int | None = None) -> Iterator[None]:
    """Runs the body on `core` (default: the lowest of this process's allowed cores), then
    gives every thread of the process (those the body started included) all the allowed
    cores back. Start JAX's backend inside (`jax.devices()`, or `jax.distributed.initialize`
    followed by `jax.devices()`)."""
    if not hasattr(os, "sched_setaffinity"):  # macOS: no affinity to read or set
        yield
        return
    allowed = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(allowed) if core is None else core})
    try:
        yield
    finally:
        os.sched_setaffinity(0, allowed)
        pin_every_thread(allowed)


def pin_every_thread(cores: set[int]) -> None:
    """Gives each of this process's threads the affinity `cores` (Linux's per-thread
    affinity, by thread id; threads started later inherit their starter's); a thread that
    ended meanwhile is skipped."""
    if not hasattr(os, "sched_setaffinity"):
        return
    try:
        thread_ids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # no /proc: the threads keep the cores they had
        return
    for tid in thread_ids:
        with contextlib.suppress(OSError):  # ended since the listing, or not ours to set
            os.sched_setaffinity(tid, cores)


def start_backend(core: int | None = None) -> None:
    """Creates JAX's CPU backend with a one-thread compute pool, its thread started on
    `core` (default: the lowest allowed); a no-op once the backend exists."""
    import jax

    with pinned_to_one_core(core):
        jax.devices()
