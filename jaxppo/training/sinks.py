"""What a run's chunk loop hands out, and the sinks that take it.

The loop (`local.train_locked`) runs the compiled chunks and nothing else: after each one it
hands a `Chunk` to every sink in turn. The run's own outputs are sinks (`RunFiles`: metrics.csv
and then the checkpoint, so the checkpoint never runs ahead of the rows; TensorBoard; the
progress bar; `--log-every` lines), and a script passes its own after them with
`jaxppo.train(..., sinks=[...])`: a notebook's live plot, a logger of its own. A sink is any
object with `write(chunk)` and `close()`; `close()` is called once when the loop ends, however
it ends.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

from jaxppo.store import checkpoint
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.tensorboard import TensorBoardLog
from jaxppo.training.progress import Progress, UpdateLog


class Chunk(NamedTuple):
    """One finished chunk of updates, as every sink sees it."""

    rows: list[dict[str, Any]]  # its metrics.csv rows: one per (update, agent), update-major
    state: Any  # the agents' TrainState [S] after it, on the host (PRNG keys as raw data)
    updates: int  # the run's updates done after it
    num_updates: int  # the run's updates in all
    env_steps: int  # all agents' env steps this chunk took
    sps: float  # this call's env steps per second so far, all agents
    recent_return: float  # mean return of the episodes its agents finished (else the last)


class Sink(Protocol):
    def write(self, chunk: Chunk) -> None: ...

    def close(self) -> None: ...


class RunFiles:
    """metrics.csv, then the checkpoint: `saved` is the update the checkpoint on disk holds."""

    def __init__(self, folder: RunFolder, flat_config: dict, saved: int) -> None:
        self.folder, self.flat_config, self.saved = folder, flat_config, saved

    def write(self, chunk: Chunk) -> None:
        self.folder.append_metrics(chunk.rows)  # rows first: the checkpoint never runs ahead
        checkpoint.save(self.folder.checkpoint_path, chunk.state, self.flat_config, chunk.updates)
        self.saved = chunk.updates

    def close(self) -> None:
        pass


class TensorBoard:
    """The run's TensorBoard event files (`store.tensorboard`), from the chunk's rows."""

    def __init__(self, log: TensorBoardLog) -> None:
        self.log = log

    def write(self, chunk: Chunk) -> None:
        self.log.write(chunk.rows)

    def close(self) -> None:
        self.log.close()


class Bar:
    """The progress bar (or, off a terminal, a line every few seconds)."""

    def __init__(self, bar: Progress) -> None:
        self.bar = bar

    def write(self, chunk: Chunk) -> None:
        self.bar.update(chunk.env_steps, sps=chunk.sps, episode_return=chunk.recent_return)

    def close(self) -> None:
        self.bar.close()


class Lines:
    """`--log-every N`: one line every N updates."""

    def __init__(self, lines: UpdateLog) -> None:
        self.lines = lines

    def write(self, chunk: Chunk) -> None:
        self.lines.write(chunk.rows, chunk.sps)

    def close(self) -> None:
        pass
