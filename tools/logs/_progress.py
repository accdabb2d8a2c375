"""A one-line progress report for long log work, drawn by the command line only (library code never prints)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["ProgressFn", "Progress", "no_progress"]

ProgressFn = Callable[[int, int], None]
"""``progress(done, total)``: called by long-running functions; ``total`` is 0 when unknown."""


def no_progress(done: int, total: int) -> None:  # noqa: ARG001 - the ProgressFn signature
    """A ProgressFn that reports nothing."""


class Progress:
    """Report ``label: 42% (1234/2900 messages)`` on ``stream``, at most every ``interval_s``.

    On a terminal the line is redrawn in place; otherwise a line is written at most every
    ``interval_s * 8`` so logs stay short. Call :meth:`close` to finish the line.

    Parameters
    ----------
    label
        What is being done (``"analyze: reading"``).
    unit
        What is counted (``"messages"``).
    stream
        Where to write (default ``sys.stderr``).
    interval_s
        Shortest time between redraws [s].
    """

    def __init__(self, label: str, unit: str = "messages", stream: TextIO | None = None, interval_s: float = 0.25) -> None:
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s if self.tty else interval_s * 8
        self._last = -1e18
        self._drawn = False
        self._done = 0
        self._total = 0
        self._shown: tuple[int, int] | None = None

    def _line(self) -> str:
        if self._total > 0:
            pct = 100.0 * self._done / self._total
            return f"{self.label}: {pct:3.0f}% ({self._done}/{self._total} {self.unit})"
        return f"{self.label}: {self._done} {self.unit}"

    def __call__(self, done: int, total: int) -> None:
        self._done, self._total = done, total
        now = time.monotonic()
        if now - self._last < self.interval_s:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r" + self._line())
        else:
            self.stream.write(self._line() + "\n")
        self.stream.flush()
        self._drawn = True
        self._shown = (done, total)

    def close(self) -> None:
        """Draw the final state and end the line."""
        if not self._drawn:
            return
        if not self.tty and self._shown == (self._done, self._total):
            self._drawn = False
            return
        if self.tty:
            self.stream.write("\r" + self._line() + "\n")
        else:
            self.stream.write(self._line() + "\n")
        self.stream.flush()
        self._drawn = False
