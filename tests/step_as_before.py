"""The plant's step as it was written before its per-step costs were cut: an oracle for tests.

A step's split into internal steps looked up at every step, the state sliced afresh, the surfaces
read back from the state at every internal step, the observation made by keyword; the same numpy
products, so the floats must be the same as today's step's.
"""

from __future__ import annotations

import math

import numpy as np

from plantsim.actuator import actuator_step
from plantsim.dynamics import Observation, Simulation, _StepData
from protocol.units import rad_from_deg

__all__ = ["StepAsBefore"]


class StepAsBefore(Simulation):
    """:class:`~plantsim.dynamics.Simulation` with :meth:`step` as it was."""

    def step(self, aileron_cmd_rad: float, rudder_cmd_rad: float = 0.0, dt_s: float = 0.02) -> Observation:
        n_steps = max(1, math.ceil(dt_s / self.config.max_internal_step_s - 1e-9))
        h = dt_s / n_steps
        data = self._step_cache.get(h)
        if data is None:
            data = _StepData(self.model, self._b_rad, self.specs, h)
            self._step_cache[h] = data
        spec_a, spec_r = self.specs
        ca = spec_a.clip(aileron_cmd_rad)
        cr = spec_r.clip(rudder_cmd_rad)
        lag_a, lag_r = data.lags
        w = self._w
        n = self._n
        w[n + 2] = ca
        w[n + 3] = cr
        remaining = n_steps
        while remaining:
            da = float(w[n])
            dr = float(w[n + 1])
            if (
                abs((da - ca) * (1.0 - lag_a.decay)) <= lag_a.max_step_rad
                and abs((dr - cr) * (1.0 - lag_r.decay)) <= lag_r.max_step_rad
            ):
                w[: n + 2] = data.jump(remaining) @ w
                remaining = 0
            else:
                da_end, da_mean = actuator_step(lag_a, da, ca)
                dr_end, dr_mean = actuator_step(lag_r, dr, cr)
                w[:n] = data.ad @ w[:n] + data.bd @ np.array((da_mean, dr_mean))
                w[n] = da_end
                w[n + 1] = dr_end
                remaining -= 1
        self.internal_steps += n_steps
        self._t += dt_s
        if self.config.disturbance:
            self._step_disturbance(dt_s)
        self.observation = self._observe_as_before()
        return self.observation

    def _observe_as_before(self) -> Observation:
        n = self._n
        roll, rollspeed, yaw, yawspeed = (self._att @ self._w[: n + 2]).tolist()
        aileron, rudder = self._w[n : n + 2].tolist()
        d_rad = rad_from_deg(self._d_deg)
        roll_true = roll + d_rad
        noise = 0.0
        if self.config.roll_noise_rad > 0.0:
            assert self._rng_noise is not None
            noise = self.config.roll_noise_rad * float(self._rng_noise.standard_normal())
        return Observation(
            time_s=self._t,
            roll_rad=roll_true,
            roll_measured_rad=roll_true + noise,
            rollspeed_rad_s=rollspeed,
            yaw_rad=yaw,
            yawspeed_rad_s=yawspeed,
            aileron_rad=aileron,
            rudder_rad=rudder,
            disturbance_rad=d_rad,
        )
