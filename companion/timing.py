"""Fixed-memory timing statistics for a loop that may run for hours: a log-binned histogram.

Each sample lands in one of 40 bins per decade (bin width about 6 %), so the memory is constant
however long the flight; the exact per-tick values are in the recording for ``tools analyze``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Histogram"]

_BINS_PER_DECADE = 40
_DECADES = 11  # 1 ns .. 100 s


class Histogram:
    """Counts of non-negative durations [ns] in log-spaced bins, with exact count, sum and max."""

    def __init__(self) -> None:
        self.counts = np.zeros(_BINS_PER_DECADE * _DECADES + 1, dtype=np.int64)
        self.n = 0
        self.total = 0
        self.max = 0

    def add(self, value_ns: int) -> None:
        v = abs(int(value_ns))
        self.n += 1
        self.total += v
        if v > self.max:
            self.max = v
        i = 0 if v < 1 else min(self.counts.size - 1, 1 + int(math.log10(v) * _BINS_PER_DECADE))
        self.counts[i] += 1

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
