"""Progress of a long run: a tqdm bar on a terminal, one plain line every few seconds elsewhere.

A log file, CI or a cluster job's output gets readable lines instead of hundreds of
carriage-return redraws.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Any, TextIO

PLAIN_INTERVAL_S = 5.0


class Progress:
    """Counts env steps towards `total`; `update(n, sps=..., episode_return=...)` per chunk."""

    def __init__(
        self,
        total: int,
        initial: int = 0,
        enabled: bool = True,
        desc: str = "train",
        stream: TextIO | None = None,
        interval_s: float = PLAIN_INTERVAL_S,
    ):
        self.total, self.done, self.desc = total, initial, desc
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.interval_s = interval_s
        self._bar = None
        self._last_line = time.monotonic()
        if enabled and self.stream.isatty():
            from tqdm.auto import tqdm

            self._bar = tqdm(
                total=total,
                initial=initial,
                unit="step",
                unit_scale=True,
                dynamic_ncols=True,
                desc=desc,
                file=self.stream,
            )

    def update(self, steps: int, sps: float, episode_return: float) -> None:
        self.done += steps
        # "recent": the last chunk's episodes, not the summary's final return (README).
        status = f"SPS {sps:,.0f} recent return {episode_return:.1f}"
        if self._bar is not None:
            self._bar.set_postfix_str(status)
            self._bar.update(steps)
            return
        now = time.monotonic()
        if self.enabled and (now - self._last_line >= self.interval_s or self.done >= self.total):
            self._last_line = now
            percent = 100.0 * self.done / self.total if self.total else 100.0
            print(
                f"{self.desc}: {self.done:,}/{self.total:,} steps ({percent:.0f}%), {status}",
                file=self.stream,
                flush=True,
            )

    def write(self, line: str) -> None:
        """Prints one line on the progress stream, above the bar when there is one."""
        if self._bar is not None:
            self._bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


class UpdateLog:
    """`jaxppo train --log-every N`: one plain line every `every` updates, as Stable-Baselines3
    prints its table (and on any stream, a terminal or not)::

        update 40/200 | env steps 163,840 | recent return -812.3 | policy loss 0.0121 |
        value loss 3.41 | entropy 1.38 | SPS 81,234

    (one line). Values are means over the run's agents; `recent return` averages the episodes
    that ended in the updates since the previous line. The rows come a chunk at a time, so
    the lines of a chunk appear together when it ends; SPS is the call's pace so far.
    """

    def __init__(self, every: int, num_updates: int, out: Progress):
        self.every, self.num_updates, self.out = every, num_updates, out
        self._returns: list[float] = []  # the updates' returns since the last line

    def write(self, rows: Sequence[dict[str, Any]], sps: float) -> None:
        """Takes a chunk's metrics.csv rows (numbers, update-major) and prints the line of
        every update among them that is a multiple of `every` (and of the last update)."""
        by_update: dict[int, list[dict[str, Any]]] = {}
        for row in rows:
            by_update.setdefault(int(row["update"]), []).append(row)
        for update, agents in by_update.items():
            self._returns += [float(r["episode_return"]) for r in agents]
            if update % self.every and update != self.num_updates:
                continue
            mean = {k: _mean([float(r[k]) for r in agents]) for k in _LOGGED}
            steps, recent = int(agents[0]["env_steps"]), _mean(self._returns)
            self.out.write(
                f"update {update}/{self.num_updates} | env steps {steps:,} | "
                f"recent return {recent:.1f} | policy loss {mean['policy_loss']:.4g} | "
                f"value loss {mean['value_loss']:.4g} | entropy {mean['entropy']:.4g} | "
                f"SPS {sps:,.0f}"
            )
            self._returns = []


_LOGGED = ("policy_loss", "value_loss", "entropy")
