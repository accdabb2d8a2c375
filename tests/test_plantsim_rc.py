"""plantsim.rc against its rules written out plainly: which overrides are in force.

The oracles are the rules spelled out one channel at a time, fed with random values that are mostly
the sentinels.
"""

from __future__ import annotations

import numpy as np
import pytest

from plantsim.rc import RcOverrides

_SENTINELS = [0, 65535, 65534, 1, 1100, 1500, 1900, 3000]


def _random_values(rng: np.random.Generator) -> list[int]:
    n = int(rng.choice([18, 18, 18, 8, 12, 0]))  # a short sequence too
    return [int(rng.choice(_SENTINELS)) for _ in range(n)]


@pytest.mark.parametrize("timeout_s", [-1.0, 0.0, -0.0, 0.001, 0.05, 3.0])
def test_any_in_force_is_any_channel_in_force(timeout_s: float) -> None:
    rng = np.random.default_rng(5)
    rc = RcOverrides()
    now = 0
    for _ in range(2000):
        if rng.random() < 0.5:
            rc.apply(_random_values(rng), now)
        elif rng.random() < 0.05:
            rc.clear()
        now += int(rng.integers(0, 40_000))
        expected = any(rc.pwm(ch, now, timeout_s) is not None for ch in range(1, 17))
        assert rc.any_in_force(now, timeout_s) is expected
