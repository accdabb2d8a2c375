"""Step-response characteristics of a recorded response: python-control's ``step_info`` for a time
series, without importing python-control.

Written by hand because ``import control`` costs about 2 CPU s (it loads scipy.signal, scipy.stats
and matplotlib.pyplot), more than a whole recorded 120 s flight, and every ``tools sitl`` summary,
campaign row and ``tools analyze`` needs only the few array operations below. They are those of
python-control 0.10's ``step_info`` for one response given as data (``sysdata`` an array, ``T``
and ``yfinal`` given), operation for operation, so the figures are the same floats:
``tests/test_stepinfo.py`` compares the two over steps, ramps, non-minimum-phase dips, noise,
negative and never-settling responses. The definitions are MATLAB's ``stepinfo``: rise from 10 %
to 90 % of the final value (first crossings), settling at the first sample after the last one
outside the band around the final value, overshoot and undershoot in % of it, the peak of
``|y|``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["step_info"]


def step_info(yout: ArrayLike, t: ArrayLike, yfinal: float, settling_threshold: float = 0.02,
              rise_limits: tuple[float, float] = (0.1, 0.9)) -> dict[str, float]:
    """``control.step_info(yout, T=t, yfinal=yfinal, SettlingTimeThreshold=settling_threshold,
    RiseTimeLimits=rise_limits)`` for one response ``yout`` sampled at ``t``, with a non-zero
    finite ``yfinal``: the same keys (``RiseTime``, ``SettlingTime``, ``SettlingMin``,
    ``SettlingMax``, ``Overshoot``, ``Undershoot``, ``Peak``, ``PeakTime``, ``SteadyStateValue``)
    and values.

    Raises ``IndexError`` where the response never reaches one of the rise limits, as
    python-control does; ``ValueError`` for a ``t`` of another length, or a zero or non-finite
    ``yfinal`` (python-control then takes the last sample for a zero one, and gives NaN figures for
    a non-finite one: the caller decides what to pass).
    """
    y = np.array(yout, dtype=float).reshape(-1)
    T = np.squeeze(np.asarray(t))
    if T.shape != y.shape:
        raise ValueError(f"step_info: t has {T.size} samples, the response {y.size}")
    inf = float(yfinal)
    if inf == 0.0 or not np.isfinite(inf):
        raise ValueError(f"step_info: yfinal must be finite and non-zero, not {yfinal!r}")
    sgn = np.sign(inf)
    lo = np.nonzero(sgn * (y - rise_limits[0] * inf) >= 0)[0][0]
    hi = np.nonzero(sgn * (y - rise_limits[1] * inf) >= 0)[0][0]
    rise = T[hi] - T[lo]
    outside = np.nonzero(np.abs(y / inf - 1) >= settling_threshold)[0]
    settled = 0 if outside.size == 0 else outside[-1] + 1
    settling = T[settled] if settled < len(T) else np.nan
    settling_min = min(y[hi:].min(), inf)
    settling_max = max(y[hi:].max(), inf)
    dy_os = np.abs((sgn * y).max()) - np.abs(inf)
    overshoot = np.abs(100.0 * dy_os / inf) if dy_os > 0 else 0
    y_us = y[(sgn * y).argmin()]
    undershoot = (-100.0 * y_us / inf) if (sgn * y_us) < 0 else 0
    peak_index = np.abs(y).argmax()
    return {
        "RiseTime": float(rise),
        "SettlingTime": float(settling),
        "SettlingMin": float(settling_min),
        "SettlingMax": float(settling_max),
        "Overshoot": float(overshoot),
        "Undershoot": float(undershoot),
        "Peak": float(np.abs(y[peak_index])),
        "PeakTime": float(T[peak_index]),
        "SteadyStateValue": float(inf),
    }
