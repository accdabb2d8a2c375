"""Reference roll-angle shapes of thesis section 4.4 and Appendix A, as pure functions of time.

Every shape is 0 before ``start_s``, is scaled by ``amplitude_rad`` (its peak), and is
clipped to +-``bank_limit_rad``. Times below are measured from ``start_s``.

- ``step``: ``amplitude`` from the start on.
- ``ramp``: rises linearly to ``amplitude`` in ``RAMP_DURATION_S`` = 50 s (slope
  amplitude / 50 s), then holds; the 50 s is the ramp of Appendix A's ``u_complex``.
- ``sine``: ``amplitude sin(SINE_OMEGA_RAD_S t)`` with 1 rad/s (period 6.28 s), the
  ``u = sin(k t)``, ``k = 1`` of section 4.4 / Appendix A.
- ``square``: 0 / ``amplitude`` with period ``SQUARE_PERIOD_S`` = 4 s, high for the first
  2 s of each period: Appendix A's pulses of width h = 2 centred at h/2, h/2 + 2h, ...
- ``complex``: Appendix A's ``u_complex`` (``2 t`` for 50 s, then ``50 sin(t) + 130``
  until 202.5 s, then ``100``), divided by its peak 180 and times ``amplitude``; the
  script's jumps between the pieces (at 50 s: 0.556 -> 0.650 of the peak; at 202.5 s) are
  kept, as the thesis flew them.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ReferenceKind",
    "reference_rad",
    "RAMP_DURATION_S",
    "SINE_OMEGA_RAD_S",
    "SQUARE_PERIOD_S",
    "COMPLEX_RAMP_END_S",
    "COMPLEX_SINE_END_S",
    "COMPLEX_PEAK",
]

RAMP_DURATION_S = 50.0
SINE_OMEGA_RAD_S = 1.0
SQUARE_PERIOD_S = 4.0
COMPLEX_RAMP_END_S = 50.0
COMPLEX_SINE_END_S = 202.5
COMPLEX_PEAK = 180.0
"""Peak of Appendix A's u_complex: 130 + 50."""


class ReferenceKind(str, enum.Enum):
    """Reference shapes (``--reference``)."""

    STEP = "step"
    RAMP = "ramp"
    SINE = "sine"
    SQUARE = "square"
    COMPLEX = "complex"


def _shape(kind: ReferenceKind, tau: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit-peak shape at time ``tau`` >= 0 after the start [s]."""
    if kind is ReferenceKind.STEP:
        return np.ones_like(tau)
    if kind is ReferenceKind.RAMP:
        return np.minimum(tau / RAMP_DURATION_S, 1.0)
    if kind is ReferenceKind.SINE:
        return np.sin(SINE_OMEGA_RAD_S * tau)
    if kind is ReferenceKind.SQUARE:
        return np.where(np.mod(tau, SQUARE_PERIOD_S) < SQUARE_PERIOD_S / 2.0, 1.0, 0.0)
    ramp = 2.0 * tau
    sine = 50.0 * np.sin(tau) + 130.0
    hold = np.full_like(tau, 100.0)
    u = np.where(tau < COMPLEX_RAMP_END_S, ramp, np.where(tau < COMPLEX_SINE_END_S, sine, hold))
    return u / COMPLEX_PEAK


def reference_rad(
    kind: ReferenceKind | str,
    t_s: float | ArrayLike,
    amplitude_rad: float,
    start_s: float = 1.0,
    bank_limit_rad: float = math.radians(45.0),
) -> float | NDArray[np.float64]:
    """Reference roll angle at time ``t_s``.

    Parameters
    ----------
    kind : ReferenceKind or str
        ``"step"``, ``"ramp"``, ``"sine"``, ``"square"`` or ``"complex"``.
    t_s : float or array_like
        Time [s] (the caller's clock, e.g. since engage).
    amplitude_rad : float
        Peak of the shape [rad] (may be negative: the shape is mirrored).
    start_s : float
        The reference is 0 before this time [s].
    bank_limit_rad : float
        Output clipped to +-this [rad], >= 0.

    Returns
    -------
    float or ndarray
        [rad]; a float for a scalar ``t_s``.

    Raises
    ------
    ValueError
        For an unknown kind or a negative bank limit.
    """
    try:
        k = ReferenceKind(kind)
    except ValueError:
        known = ", ".join(x.value for x in ReferenceKind)
        raise ValueError(f"unknown reference {kind!r}; known: {known}") from None
    if not bank_limit_rad >= 0.0:
        raise ValueError(f"bank_limit_rad must be >= 0, got {bank_limit_rad}")
    t = np.asarray(t_s, dtype=float)
    tau = t - float(start_s)
    active = tau >= 0.0
    shape = _shape(k, np.where(active, tau, 0.0))
    r = np.where(active, float(amplitude_rad) * shape, 0.0)
    r = np.clip(r, -bank_limit_rad, bank_limit_rad)
    if r.ndim == 0:
        return float(r)
    return r
