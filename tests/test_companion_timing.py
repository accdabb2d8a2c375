"""The loop's fixed-memory histogram against exact numpy percentiles."""

import numpy as np

from companion.timing import Histogram


def test_histogram_percentiles_within_bin_resolution():
    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.lognormal(11, 1.0, 20000), rng.uniform(0, 50, 500)]).astype(np.int64)
    h = Histogram()
    for x in xs:
        h.add(int(x))
    assert h.n == xs.size and h.max == xs.max() and h.total == xs.sum()
    for p in (50, 90, 99):
        exact = np.percentile(xs, p)
        assert abs(h.percentile(p) - exact) / exact < 0.07  # 40 bins per decade: about 6 % wide
    assert h.summary()["max_us"] == xs.max() / 1e3


def test_histogram_memory_is_fixed_and_negative_values_count_as_magnitude():
    h = Histogram()
    size = h.counts.size
    for v in (-5000, 5000, 0, 10**12):
        h.add(v)
    assert h.counts.size == size and h.n == 4 and h.max == 10**12
    assert Histogram().summary() == {"n": 0}
