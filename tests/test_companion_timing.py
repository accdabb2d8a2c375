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


def _simulate(pl, period, arrival_phase, jitter, ticks, rng, tick_phase0):
    """Samples arrive at k P + arrival_phase + jitter; ticks at deadlines shifted by the lock."""
    from companion.timing import PhaseLock  # noqa: F401

    deadline = tick_phase0
    lags = []
    for k in range(ticks):
        arrivals = np.arange(k - 2, k + 2) * period + arrival_phase + rng.uniform(0, jitter, 4)
        seen = arrivals[arrivals <= deadline]
        newest = seen.max() if seen.size else None
        # the newest sample is new to this tick if it arrived after the previous tick
        lag = int(deadline - newest) if newest is not None and deadline - newest < period else None
        lags.append(lag)
        deadline += period + pl.update(lag)
    return lags


def test_phase_lock_brings_ticks_just_after_arrivals():
    from companion.timing import PhaseLock

    period = 20_000_000
    rng = np.random.default_rng(1)
    pl = PhaseLock(period, target_ns=1_000_000)
    lags = _simulate(pl, period, arrival_phase=3_000_000, jitter=300_000, ticks=400, rng=rng,
                     tick_phase0=period + 15_000_000)  # starts 12 ms after each arrival
    settled = [x for x in lags[-100:] if x is not None]
    assert pl.locked and len(settled) >= 95
    assert 0 <= np.median(settled) < 2_000_000  # from ~12 ms of dead time to about the 1 ms target


def test_phase_lock_stays_out_when_the_stream_is_slower_than_the_loop():
    from companion.timing import PhaseLock

    pl = PhaseLock(4_000_000)
    shifts = [pl.update(1_000_000 if k % 5 == 0 else None) for k in range(200)]  # 250 Hz loop, 50 Hz stream
    assert not pl.locked and all(s == 0 for s in shifts[-100:])
