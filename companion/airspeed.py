"""Airspeed scaling of the roll loop, as ArduPilot's ``SCALING_SPEED / airspeed``.

An aileron's roll rate grows with airspeed (its moment with the dynamic pressure, the roll damping
that balances it with the airspeed), so a loop designed at one speed is too hot faster and sluggish
slower. A model file may say at what airspeed it holds (``airspeed_m_s``, which ``tools identify``
writes from the excitation flight's VFR_HUD); the companion then multiplies the controller's aileron
by ``reference / measured`` (VFR_HUD airspeed), limited to :data:`SCALE_RANGE`, and clips it to the
aileron limit again. The scale of each step is recorded (``airspeed_scale``), so an offline replay
applies the same one.
"""

from __future__ import annotations

import math
from dataclasses import replace

from companion.control_step import ControlStep

__all__ = ["SCALE_RANGE", "MIN_AIRSPEED_M_S", "airspeed_scale", "scaled_step"]

SCALE_RANGE = (0.5, 2.0)
"""ArduPilot's speed scaler limits (twice the gain at half the reference speed, at most)."""
MIN_AIRSPEED_M_S = 3.0
"""Below this a reported airspeed is no measurement (on the ground, a blocked pitot): not used."""


def airspeed_scale(reference_m_s: float | None, measured_m_s: float | None) -> float:
    """``reference / measured`` within :data:`SCALE_RANGE`; 1 without a reference or a measurement."""
    if reference_m_s is None or measured_m_s is None or not math.isfinite(measured_m_s):
        return 1.0
    if measured_m_s < MIN_AIRSPEED_M_S:
        return 1.0
    lo, hi = SCALE_RANGE
    return min(hi, max(lo, reference_m_s / measured_m_s))


def scaled_step(step: ControlStep, scale: float, limit_rad: float) -> ControlStep:
    """``step`` with its aileron multiplied by ``scale`` and clipped to +-``limit_rad`` again."""
    if scale == 1.0:
        return step
    u = min(limit_rad, max(-limit_rad, step.u_rad * scale))
    terms = dict(step.terms)
    if "saturated" in terms:
        terms["saturated"] = 1.0 if u != step.u_unsat_rad * scale else 0.0
    return replace(step, u_rad=u, u_unsat_rad=step.u_unsat_rad * scale, terms=terms)
