"""What the host driver runs: a `Program` (the initial stacked state, one compiled chunk of
updates, a close), built by `jax_program` or `gymnasium_program` for the run's backend."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, NamedTuple

from jaxppo.ppo.update import TrainState, UpdateMetrics

KEPT_PROGRAMS = 8  # compiled programs a backend keeps in memory, least recently used dropped
TARGET_CHUNKS = 25  # progress/checkpoint granularity: about this many chunks per run


class Program(NamedTuple):
    """A run's compiled program, as the host driver uses it."""

    state: TrainState  # initial state, leaves [S, ...] (a leading seed axis)
    run: Callable[[TrainState, int], tuple[TrainState, UpdateMetrics]]  # metrics [S, length]
    close: Callable[[], None]  # releases what the program holds (gymnasium's envs)


def chunk_length(num_updates: int, target_chunks: int = TARGET_CHUNKS) -> int:
    """Updates per compiled chunk: about `num_updates / target_chunks`, at least 1.

    The last chunk of a run may be shorter (the compiled chunk takes its count as a traced
    argument), so any number of updates works, primes included.
    """
    return max(1, -(-num_updates // target_chunks))


class KeptPrograms:
    """Compiled programs kept for the process's life, keyed by what they depend on (the
    static config, shapes, x64), at most `limit` of them, the least recently used dropped."""

    def __init__(self, limit: int = KEPT_PROGRAMS):
        self.limit = limit
        self._kept: OrderedDict[Hashable, Any] = OrderedDict()

    def keys(self) -> list[Hashable]:
        return list(self._kept)

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The program kept under `key`, or `build()`'s, kept from now on."""
        if key in self._kept:
            self._kept.move_to_end(key)
            return self._kept[key]
        program = build()
        self._kept[key] = program
        while len(self._kept) > self.limit:
            self._kept.popitem(last=False)
        return program
