"""One clock for a run whose agents train in several processes.

metrics.csv's `wall_s` is seconds since the run started, summed over its training calls. A
shard of a multi-process run would count from its own start (process 0 compiles before the
others start), so the merged metrics would hold one clock per shard and `jaxppo plot --x
time` would draw the shards side by side in time that never ran side by side. The parent
hands each process its `RunClock` instead: every shard then writes the run's own seconds.
"""

from __future__ import annotations

import time
from typing import NamedTuple


class RunClock(NamedTuple):
    """The run's `wall_s` as `offset + (time.time() - started)`: `offset` the seconds its
    earlier training calls took (the largest `wall_s` they wrote), `started` the Unix time
    this call started (the same on every process of one machine)."""

    offset: float
    started: float

    def now(self) -> float:
        """The run's `wall_s` at this instant."""
        return self.offset + time.time() - self.started

    def to_args(self) -> list[str]:
        """The clock as command-line arguments of a share's process (`--clock O,S`)."""
        return ["--clock", f"{self.offset!r},{self.started!r}"]

    @classmethod
    def parse(cls, text: str) -> RunClock:
        offset, started = (float(part) for part in text.split(","))
        return cls(offset, started)


def clock_since(start_perf: float, offset: float) -> RunClock:
    """The clock of a call that started at `time.perf_counter() == start_perf`."""
    return RunClock(offset, time.time() - (time.perf_counter() - start_perf))
