"""Control-surface actuators of Table 2.1.2: first-order lag, rate limit and deflection limit.

One internal step of length ``h`` [s] takes the surface from ``delta`` toward the (clipped) command
``c``: the exact lag step ``c + (delta - c) exp(-h / tau)``, its change limited to ``rate_max h``.
The plant holds the step's mean deflection over the step (zero-order hold of the actuator output,
with the hold value taken as the exact average of the actuator trajectory over the step, which
keeps the hold error second order in ``h``). All angles in [rad], times in [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.errors import ConfigError
from protocol.units import rad_from_deg

__all__ = [
    "ActuatorSpec",
    "AILERON",
    "ELEVATOR",
    "RUDDER",
    "IDEAL",
    "LagCoefficients",
    "lag_coefficients",
    "actuator_step",
]


@dataclass(frozen=True)
class ActuatorSpec:
    """One actuator: deflection limit [rad], rate limit [rad/s], lag time constant [s].

    ``tau_s == 0`` with infinite limits is the ideal surface (:data:`IDEAL`), used to bypass the
    actuator.
    """

    limit_rad: float
    rate_limit_rad_s: float
    tau_s: float

    def __post_init__(self) -> None:
        if not self.limit_rad > 0.0:
            raise ConfigError("actuator limit", f"must be > 0, got {self.limit_rad}")
        if not self.rate_limit_rad_s > 0.0:
            raise ConfigError("actuator rate limit", f"must be > 0, got {self.rate_limit_rad_s}")
        if not (self.tau_s >= 0.0 and math.isfinite(self.tau_s)):
            raise ConfigError(
                "actuator time constant", f"must be finite and >= 0, got {self.tau_s}"
            )

    def clip(self, command_rad: float) -> float:
        """``command_rad`` limited to the deflection range (NaN becomes 0)."""
        if command_rad != command_rad:  # NaN
            return 0.0
        return min(self.limit_rad, max(-self.limit_rad, command_rad))


#: Table 2.1.2: ailerons +-21.5 deg, 80 deg/s, 0.0495 s lag.
AILERON = ActuatorSpec(rad_from_deg(21.5), rad_from_deg(80.0), 0.0495)
#: Table 2.1.2: elevator +-25 deg, 60 deg/s, 0.0495 s lag (not flown by these lateral models).
ELEVATOR = ActuatorSpec(rad_from_deg(25.0), rad_from_deg(60.0), 0.0495)
#: Table 2.1.2: rudder +-30 deg, 120 deg/s, 0.0495 s lag.
RUDDER = ActuatorSpec(rad_from_deg(30.0), rad_from_deg(120.0), 0.0495)
#: No lag, no rate limit, no deflection limit: the surface is the command.
IDEAL = ActuatorSpec(math.inf, math.inf, 0.0)


@dataclass(frozen=True)
class LagCoefficients:
    """Per-step constants of the lag for step ``h``: ``decay = exp(-h/tau)``, mean weight ``mean_w``.

    Over one step from ``delta`` with command ``c`` (no rate limiting): end position
    ``c + (delta - c) decay`` and mean position ``c + (delta - c) mean_w``.
    """

    h_s: float
    decay: float
    mean_w: float
    max_step_rad: float


def lag_coefficients(spec: ActuatorSpec, h_s: float) -> LagCoefficients:
    """The :class:`LagCoefficients` of ``spec`` for an internal step of ``h_s`` [s]."""
    if spec.tau_s == 0.0:
        return LagCoefficients(h_s, 0.0, 0.0, spec.rate_limit_rad_s * h_s)
    x = h_s / spec.tau_s
    decay = math.exp(-x)
    mean_w = -math.expm1(-x) / x  # (1 - exp(-x)) / x, the mean of exp(-t/tau) over the step
    return LagCoefficients(h_s, decay, mean_w, spec.rate_limit_rad_s * h_s)


def actuator_step(
    lag: LagCoefficients, position_rad: float, command_rad: float
) -> tuple[float, float]:
    """One internal step of one actuator: ``(end position, mean position over the step)`` [rad].

    ``command_rad`` must already be clipped to the deflection limit (:meth:`ActuatorSpec.clip`).
    """
    err = position_rad - command_rad
    change = -err * (1.0 - lag.decay)
    if abs(change) <= lag.max_step_rad:
        return command_rad + err * lag.decay, command_rad + err * lag.mean_w
    change = math.copysign(lag.max_step_rad, change)
    end = position_rad + change
    return end, 0.5 * (position_rad + end)
