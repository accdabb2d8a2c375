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

A planned manoeuvre (``companion --reference-file PLAN.csv``) is a :class:`ReferencePlan`:
rows ``time_s,roll_deg`` (time since engage), linear between rows, two rows with the same
time make a step (the second value holds from that time on); before the first row the first
value, after the last the last. :func:`parse_plan` reads the text (no I/O) and names the line
of anything malformed, unsorted or beyond the bank limit.
"""

from __future__ import annotations

import bisect
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.errors import ConfigError

__all__ = [
    "ReferenceKind",
    "reference_rad",
    "ReferencePlan",
    "reference_function",
    "parse_plan",
    "PLAN_HEADER",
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


_SCALAR_SHAPES = frozenset({ReferenceKind.STEP, ReferenceKind.RAMP})


def _scalar_rad(kind: ReferenceKind, t_s: float, amplitude_rad: float, start_s: float, bank_limit_rad: float) -> float:
    """:func:`reference_rad` at one time for the shapes made of plain arithmetic (step, ramp): the
    array path's operations in Python floats, so the same bits (tests/test_references.py checks it;
    a flight asks for one value per tick, and numpy's calls on one number cost ten times the sums)."""
    tau = t_s - start_s
    if not tau >= 0.0:  # before the start, or a NaN time
        return 0.0
    shape = 1.0 if kind is ReferenceKind.STEP else min(tau / RAMP_DURATION_S, 1.0)
    # np.clip's ties and NaN are the built-ins': the value itself on a tie (-0.0 stays), a NaN stays
    return min(max(amplitude_rad * shape, -bank_limit_rad), bank_limit_rad)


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
    if type(t_s) is float and k in _SCALAR_SHAPES:
        return _scalar_rad(k, t_s, float(amplitude_rad), float(start_s), float(bank_limit_rad))
    t = np.asarray(t_s, dtype=float)
    tau = t - float(start_s)
    active = tau >= 0.0
    shape = _shape(k, np.where(active, tau, 0.0))
    r = np.where(active, float(amplitude_rad) * shape, 0.0)
    r = np.clip(r, -bank_limit_rad, bank_limit_rad)
    if r.ndim == 0:
        return float(r)
    return r


PLAN_HEADER = ("time_s", "roll_deg")
"""The header row of a plan file."""


@dataclass(frozen=True)
class ReferencePlan:
    """A planned roll reference: piecewise linear through its rows, steps where two rows share a time.

    Attributes
    ----------
    time_s : tuple of float
        Row times since engage [s], non-decreasing, >= 0; at most two rows share a time.
    roll_rad : tuple of float
        Roll at each row [rad].
    """

    time_s: tuple[float, ...]
    roll_rad: tuple[float, ...]

    def at(self, t_s: float) -> float:
        """The reference at ``t_s`` [s] since engage [rad] (right-continuous at a step)."""
        ts, rs = self.time_s, self.roll_rad
        i = bisect.bisect_right(ts, t_s)
        if i == 0:
            return rs[0]
        if i == len(ts):
            return rs[-1]
        t0, t1 = ts[i - 1], ts[i]
        return rs[i - 1] + (rs[i] - rs[i - 1]) * (t_s - t0) / (t1 - t0)

    @property
    def end_s(self) -> float:
        """Time of the last row [s]."""
        return self.time_s[-1]


def reference_function(kind: ReferenceKind | str, amplitude_rad: float, start_s: float = 1.0,
                       bank_limit_rad: float = math.radians(45.0),
                       plan: ReferencePlan | None = None) -> Callable[[float], float]:
    """The reference at a time since engage [rad] a flight flies: the plan's (``--reference-file``),
    else the shape's (:func:`reference_rad`); the companion's each tick, and a replay's."""
    if plan is not None:
        return plan.at
    k = ReferenceKind(kind)
    return lambda t_s: float(reference_rad(k, t_s, amplitude_rad, start_s=start_s, bank_limit_rad=bank_limit_rad))


def parse_plan(text: str, *, bank_limit_rad: float = math.radians(45.0), option: str = "--reference-file",
               source: str = "plan") -> ReferencePlan:
    """Read a plan's CSV text: header ``time_s,roll_deg``, then one ``time,roll`` row per line.

    Blank lines and lines starting with ``#`` are skipped.

    Raises
    ------
    ConfigError
        Naming ``option``, ``source`` and the line: a wrong header, a row that is not two finite
        numbers, a negative time, a time before the previous row's, a third row at one time,
        a roll beyond ``bank_limit_rad``, or no rows at all.
    """
    def fail(line: int, why: str) -> ConfigError:
        return ConfigError(option, f"{source} line {line}: {why}")

    times: list[float] = []
    rolls: list[float] = []
    header_seen = False
    limit_deg = math.degrees(bank_limit_rad)
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if not header_seen:
            if tuple(cells) != PLAN_HEADER:
                raise fail(n, f"expected the header {','.join(PLAN_HEADER)!r}, got {line!r}")
            header_seen = True
            continue
        if len(cells) != 2:
            raise fail(n, f"expected two values time_s,roll_deg, got {line!r}")
        try:
            t, r = float(cells[0]), float(cells[1])
        except ValueError:
            raise fail(n, f"not a number in {line!r}") from None
        if not (math.isfinite(t) and math.isfinite(r)):
            raise fail(n, f"values must be finite, got {line!r}")
        if t < 0.0:
            raise fail(n, f"time_s must be >= 0 (time since engage), got {t:g}")
        if times and t < times[-1]:
            raise fail(n, f"time_s {t:g} is before the previous row's {times[-1]:g}: rows must be sorted by time")
        if len(times) >= 2 and t == times[-1] == times[-2]:
            raise fail(n, f"a third row at time_s {t:g}: a step is two rows with the same time")
        if abs(r) > limit_deg + 1e-9:
            raise fail(n, f"roll_deg {r:g} is beyond the bank limit +-{limit_deg:g} deg")
        times.append(t)
        rolls.append(math.radians(r))
    if not header_seen:
        raise ConfigError(option, f"{source}: empty; expected the header {','.join(PLAN_HEADER)!r} and rows")
    if not times:
        raise ConfigError(option, f"{source}: no rows after the header")
    return ReferencePlan(tuple(times), tuple(rolls))
