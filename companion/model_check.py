"""The in-flight model check: does the aircraft fly as the designed loop on its model says it should?

A second copy of the controller flies the design model (its transfer function, sampled with a zero
order hold at the loop period) alongside the real loop, from the same reference, starting at each
engagement from the roll and aileron the real loop started from. Its roll is the PREDICTION; the
measured roll (ATTITUDE) minus it is the PREDICTION ERROR, recorded on every control step
(``predicted_roll_rad`` in ``companion/control``). When the error stays beyond
:attr:`ModelCheck.error_limit_rad` (the larger of 3 deg and a quarter of the reference) for
:attr:`ModelCheck.hold_s`, the check reports once per engagement (an event, and a line on stderr):
the aircraft does not follow the model (an identification that missed, a changed airspeed, a
failing surface). It judges and reports; it never releases the channel (the envelope does that).

The same simulation gives the loop's expected settling (:func:`expected_settling_s`): what the
envelope's tracking check scales its time from, so a slow design is not judged by a fast one's clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from companion.control_step import RollController
from companion.design.models import RollModel, roll_model
from protocol.sampling import zoh

__all__ = ["ModelCheck", "expected_settling_s", "step_response", "discrete_model"]

ERROR_FLOOR_RAD = math.radians(3.0)
ERROR_FRACTION = 0.25  # of |reference|
HOLD_S = 5.0
SETTLE_BAND = 0.05
SETTLED_FOR_S = 5.0


def discrete_model(model: Any, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of the model's roll transfer function sampled at ``dt_s`` (zero-order hold): its
    controllable canonical form, sampled by :func:`protocol.sampling.zoh` (numpy only: the flight
    process loads no scipy). ValueError for a model that is not strictly proper."""
    m: RollModel = roll_model(model)
    den = np.trim_zeros(np.asarray(m.den, float), "f")
    num = np.trim_zeros(np.asarray(m.num, float), "f")
    n = den.size - 1
    if n < 1 or num.size > n:
        raise ValueError(f"{m.name}: not strictly proper, no prediction without feed-through")
    a = den[1:] / den[0]
    b = np.concatenate([np.zeros(n - num.size), num / den[0]])
    A = np.zeros((n, n))
    A[0, :] = -a
    A[1:, :-1] = np.eye(n - 1)
    ad, bd = zoh(A, np.eye(n, 1), dt_s)
    return ad, bd[:, 0], b


def step_response(make: Callable[[], RollController], model: Any, dt_s: float, *,
                  amplitude_rad: float = math.radians(20.0), horizon_s: float = 60.0) -> tuple[float, float]:
    """Settling time (5 % band) and peak (a fraction of the step) of the designed loop (a fresh
    controller from ``make``) on ``model`` for a step of ``amplitude_rad``; the settling time is inf
    when it does not settle within ``horizon_s`` (or the state blows up). The simulation stops once
    the roll has been inside the band for :data:`SETTLED_FOR_S`."""
    a, b, c = discrete_model(model, dt_s)
    ctl = make()
    ctl.reset(0.0)
    x = np.zeros(a.shape[0])
    n = int(horizon_s / dt_s)
    calm = int(SETTLED_FOR_S / dt_s)  # this long inside the band: settled (the rest is not simulated)
    last_out = -1
    peak = 0.0
    for k in range(n):
        y = float(c @ x)
        peak = max(peak, y / amplitude_rad)
        if abs(y / amplitude_rad - 1.0) > SETTLE_BAND:
            last_out = k
        elif k - last_out >= calm:
            return float((last_out + 1) * dt_s), peak
        s = ctl.step(amplitude_rad, y, amplitude_rad) if ctl.lead_s > 0.0 else ctl.step(amplitude_rad, y)
        x = a @ x + b * s.u_rad
        if not np.all(np.isfinite(x)):
            return math.inf, math.inf
    return math.inf, peak


def expected_settling_s(make: Callable[[], RollController], model: Any, dt_s: float, *,
                        amplitude_rad: float = math.radians(20.0), horizon_s: float = 60.0) -> float:
    """Settling time (5 % band) of the designed loop (a fresh controller from ``make``) on ``model``
    for a step of ``amplitude_rad``; inf when it does not settle within ``horizon_s``."""
    return step_response(make, model, dt_s, amplitude_rad=amplitude_rad, horizon_s=horizon_s)[0]


class ModelCheck:
    """The prediction of one flight: :meth:`reset` at each engagement, :meth:`step` each control step."""

    def __init__(self, make: Callable[[], RollController], model: Any, dt_s: float, *,
                 hold_s: float = HOLD_S) -> None:
        self._make = make
        self._a, self._b, self._c = discrete_model(model, dt_s)
        # one product a step: [x; u - u0] -> [x'; C x'] (the next prediction with the state)
        n = self._a.shape[0]
        self._n = n
        m = np.zeros((n + 1, n + 1))
        m[:n, :n] = self._a
        m[:n, n] = self._b
        m[n] = self._c @ m[:n]
        self._m = m
        self.hold_s = hold_s
        self._ctl: RollController | None = None
        self.max_abs_error_rad = 0.0
        self.reports = 0
        self.reset(0.0, 0.0)

    def reset(self, roll0_rad: float, u0_rad: float) -> None:
        self._ctl = self._make()
        self._ctl.reset(u0_rad)
        self._z = np.zeros(self._n + 1)
        self._zn = np.zeros(self._n + 1)
        self._y = 0.0  # C x
        self._y0, self._u0 = roll0_rad, u0_rad
        self._since: float | None = None
        self._reported = False
        self.predicted_rad = roll0_rad

    def error_limit_rad(self, r_rad: float) -> float:
        return max(ERROR_FLOOR_RAD, ERROR_FRACTION * abs(r_rad))

    def step(self, t_s: float, r_rad: float, roll_rad: float, r_ahead_rad: float | None = None) -> dict[str, float] | None:
        """One control step at ``t_s``: the prediction for now (:attr:`predicted_rad`) against the
        measured ``roll_rad``; the report's figures the first time the error has held, else None."""
        assert self._ctl is not None
        y = self._y0 + self._y
        self.predicted_rad = y
        s = (self._ctl.step(r_rad, y, r_ahead_rad) if r_ahead_rad is not None and self._ctl.lead_s > 0.0
             else self._ctl.step(r_rad, y))
        z, zn, n = self._z, self._zn, self._n
        z[n] = s.u_rad - self._u0
        np.dot(self._m, z, out=zn)
        vals = zn.tolist()
        if math.isfinite(sum(vals)):
            self._y = vals[n]
            self._z, self._zn = zn, z
        else:  # a controller that returned garbage: the prediction starts again from rest
            z[:] = 0.0
            self._y = 0.0
        if not math.isfinite(roll_rad):
            return None
        err = roll_rad - y
        self.max_abs_error_rad = max(self.max_abs_error_rad, abs(err))
        if abs(err) <= self.error_limit_rad(r_rad):
            self._since = None
            return None
        if self._since is None:
            self._since = t_s
        if self._reported or t_s - self._since < self.hold_s:
            return None
        self._reported = True
        self.reports += 1
        return {"roll_deg": math.degrees(roll_rad), "predicted_deg": math.degrees(y), "error_deg": math.degrees(err),
                "seconds": t_s - self._since, "limit_deg": math.degrees(self.error_limit_rad(r_rad)),
                "reference_deg": math.degrees(r_rad)}
