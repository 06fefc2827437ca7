"""What the host driver runs: a `Program` (the initial stacked state, one compiled chunk of
updates, a close), built by `jax_program` or `gymnasium_program` for the run's backend."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from jaxppo.ppo.update import TrainState, UpdateMetrics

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
