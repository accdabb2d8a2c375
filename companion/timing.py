"""Fixed-memory timing statistics for a loop that may run for hours: a log-binned histogram.

Each sample lands in one of 40 bins per decade (bin width about 6 %), so the memory is constant
however long the flight; the exact per-tick values are in the recording for ``tools analyze``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Histogram", "PhaseLock"]

_BINS_PER_DECADE = 40
_DECADES = 11  # 1 ns .. 100 s
_LAST_BIN = _BINS_PER_DECADE * _DECADES


class Histogram:
    """Counts of non-negative durations [ns] in log-spaced bins, with exact count, sum and max."""

    def __init__(self) -> None:
        # a list, not an array: a loop adds three samples a tick, and a numpy element's increment
        # costs several times a list's
        self._counts = [0] * (_BINS_PER_DECADE * _DECADES + 1)
        self.n = 0
        self.total = 0
        self.max = 0

    @property
    def counts(self) -> np.ndarray:
        """The count in each bin (a copy)."""
        return np.array(self._counts, dtype=np.int64)

    def add(self, value_ns: int) -> None:
        v = abs(int(value_ns))
        self.n += 1
        self.total += v
        if v > self.max:
            self.max = v
        self._counts[0 if v < 1 else min(_LAST_BIN, 1 + int(math.log10(v) * _BINS_PER_DECADE))] += 1

    def percentile(self, p: float) -> float:
        """The ``p``-th percentile [ns], to the bin's resolution (geometric centre of its bin)."""
        if self.n == 0:
            return math.nan
        rank = p / 100.0 * self.n
        cum = np.cumsum(self.counts)
        i = int(np.searchsorted(cum, max(rank, 1e-12)))
        if i == 0:
            return 0.0
        lo = 10 ** ((i - 1) / _BINS_PER_DECADE)
        hi = 10 ** (i / _BINS_PER_DECADE)
        return min(float(self.max), math.sqrt(lo * hi))

    def summary(self) -> dict[str, float]:
        if self.n == 0:
            return {"n": 0}
        return {
            "n": self.n,
            "p50_us": self.percentile(50) / 1e3,
            "p99_us": self.percentile(99) / 1e3,
            "max_us": self.max / 1e3,
            "mean_us": self.total / self.n / 1e3,
        }


class PhaseLock:
    """Shift a fixed-rate schedule's phase so that each tick comes just after the sample it needs.

    An autopilot streams ATTITUDE on its own clock; a loop at the same rate but an arbitrary phase
    waits up to a whole period for each sample (at 50 Hz: 10 ms of dead time on average). Each tick
    reports how long its sample had waited (``lag_ns``), or None when no new sample had arrived
    (the tick came too early). The returned shift [ns] moves the next deadline: earlier while samples
    wait longer than ``target_ns``, later after a tick that found nothing new. Each shift is at most
    ``max_step`` of a period, so the rate stays the commanded one; the lock only engages while the
    samples arrive about once per tick (a loop faster or slower than the stream keeps its phase).

    Parameters
    ----------
    period_ns
        The loop period [ns].
    target_ns
        How long after a sample's arrival the tick should start [ns] (jitter margin).
    gain
        Fraction of the phase error corrected per tick.
    max_step
        Largest shift per tick, as a fraction of the period.
    """

    def __init__(self, period_ns: int, target_ns: int = 1_000_000, gain: float = 0.2, max_step: float = 0.05,
                 window: int = 50) -> None:
        self.period_ns = int(period_ns)
        self.target_ns = min(int(target_ns), self.period_ns // 4)
        self.gain = gain
        self.max_shift_ns = int(max_step * self.period_ns)
        self.window = window
        self._recent: list[bool] = []
        self.locked = False

    def update(self, lag_ns: int | None) -> int:
        """The shift [ns] to add to the next deadline (negative: earlier)."""
        self._recent.append(lag_ns is not None)
        if len(self._recent) > self.window:
            del self._recent[0]
        fresh = sum(self._recent) / len(self._recent)
        self.locked = len(self._recent) >= self.window // 5 and fresh >= 0.8
        if not self.locked:
            return 0
        if lag_ns is None:
            return self.max_shift_ns  # came before the sample: a little later next time
        err = lag_ns - self.target_ns
        shift = -int(self.gain * err)
        return max(-self.max_shift_ns, min(self.max_shift_ns, shift))
