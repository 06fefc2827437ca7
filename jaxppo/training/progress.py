"""Progress of a long run: a tqdm bar on a terminal, one plain line every few seconds elsewhere.

A log file, CI or a cluster job's output gets readable lines instead of hundreds of
carriage-return redraws.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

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

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
