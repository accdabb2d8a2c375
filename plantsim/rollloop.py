"""The simple roll loop the plant's FBWA mode flies: PI on bank error plus roll-rate damping.

``aileron = kp e + integral(ki e dt) - kd p`` in degrees, with ``e`` the bank error [deg] and ``p``
the roll rate [deg/s], clipped to the aileron limit. The integrator stops when the output is
saturated in the direction the error pushes (conditional integration), and :meth:`RollLoop.engage`
sets it so the output starts at the current aileron command (bumpless). Gains per model are in
:attr:`plantsim.models.LtiModel.roll_loop`. The interface is SI (rad, rad/s, s).
"""

from __future__ import annotations

import math

from plantsim.models import RollLoopGains

__all__ = ["RollLoop"]

_DEG = 180.0 / math.pi


class RollLoop:
    """Bank-angle controller: :meth:`engage`, then :meth:`update` at the loop rate.

    Parameters
    ----------
    gains
        Loop gains in degrees (:class:`~plantsim.models.RollLoopGains`).
    limit_rad
        Aileron command limit [rad].
    """

    def __init__(self, gains: RollLoopGains, limit_rad: float) -> None:
        self.gains = gains
        self.limit_deg = limit_rad * _DEG
        self.integrator_deg = 0.0
        self.output_rad = 0.0

    def engage(
        self, demand_rad: float, roll_rad: float, rollspeed_rad_s: float, aileron_rad: float
    ) -> None:
        """Start from the current state so the first output equals ``aileron_rad`` (bumpless)."""
        g = self.gains
        e = (demand_rad - roll_rad) * _DEG
        u = aileron_rad * _DEG
        self.integrator_deg = max(
            -self.limit_deg, min(self.limit_deg, u - g.kp * e + g.kd * rollspeed_rad_s * _DEG)
        )
        self.output_rad = aileron_rad

    def update(
        self, demand_rad: float, roll_rad: float, rollspeed_rad_s: float, dt_s: float
    ) -> float:
        """One controller update after ``dt_s`` [s]; return the aileron command [rad]."""
        g = self.gains
        e = (demand_rad - roll_rad) * _DEG
        p = rollspeed_rad_s * _DEG
        lim = self.limit_deg
        u_unsat = g.kp * e + self.integrator_deg - g.kd * p
        push = g.ki * e
        saturated_same_way = (u_unsat >= lim and push > 0.0) or (u_unsat <= -lim and push < 0.0)
        if not saturated_same_way:
            self.integrator_deg = max(-lim, min(lim, self.integrator_deg + push * dt_s))
        u = max(-lim, min(lim, g.kp * e + self.integrator_deg - g.kd * p))
        self.output_rad = u / _DEG
        return self.output_rad
