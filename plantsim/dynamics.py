"""The pure simulation core: a linear model behind its actuators, stepped by a time argument.

No sockets, no clock: :meth:`Simulation.step` takes the surface commands and ``dt_s`` and returns
an :class:`Observation`. A step is split into equal internal steps of at most
``SimulationConfig.max_internal_step_s`` (1 ms). The linear model is integrated exactly over each
internal step with the actuator output held (see :mod:`plantsim.actuator`), the actuator's rate
limit is applied at each internal step, and whenever the actuators are provably linear for the rest
of a step (no rate limiting from here on, since the lag's step change only shrinks) the remaining
internal steps are taken at once with precomputed powers of the joint plant+actuator transition
matrix. That is the same discrete system, so the result equals stepping one internal step at a time
(to rounding), at a fraction of the cost.

Optional and seeded, both off by default:

- sensor noise: zero-mean Gaussian noise of standard deviation ``roll_noise_rad`` on the measured
  roll (``Observation.roll_measured_rad``, what ATTITUDE reports), one sample per :meth:`step`;
- the section 4.6 output disturbance ``N(s) = 0.5/(s+4)`` [deg], driven by zero-mean Gaussian white
  noise ``w`` of two-sided spectral density ``disturbance_psd_deg2_s`` [deg^2 s] and added to the
  roll angle (true and measured). It is propagated with the exact discrete-time equivalent over each
  :meth:`step`, so its statistics do not depend on the step length: stationary standard deviation
  ``0.5 sqrt(psd / 8)`` [deg] (0.177 deg at the default psd of 1), correlation time 0.25 s.

Noise and disturbance draw from independent streams of one ``numpy`` generator seeded by
:meth:`Simulation.reset`, so the same seed and the same inputs give the same run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from plantsim.actuator import (
    AILERON,
    IDEAL,
    RUDDER,
    ActuatorSpec,
    LagCoefficients,
    actuator_step,
    lag_coefficients,
)
from plantsim.errors import StepError
from plantsim.models import (
    JsbsimAircraft,
    LtiModel,
    ModelFile,
    ModelKind,
    PlantModel,
    lti_model,
    lti_model_from_file,
    model_label,
    plant_model,
)
from protocol.errors import ConfigError
from protocol.sampling import zoh
from protocol.units import deg_from_rad, rad_from_deg

__all__ = [
    "SimulationConfig",
    "Observation",
    "Simulation",
    "DISTURBANCE_POLE",
    "DISTURBANCE_GAIN",
]

DISTURBANCE_POLE = 4.0  # N(s) = 0.5/(s + 4), section 4.6 [1/s]
DISTURBANCE_GAIN = 0.5
_DEG_PER_RAD = 180.0 / math.pi
_MAX_CACHED_STEPS = 4096  # longest run of internal steps whose fast-path matrices are kept
_MAX_PLANS = 256  # step lengths whose split into internal steps is kept


@dataclass(frozen=True)
class SimulationConfig:
    """How the plant is simulated.

    Parameters
    ----------
    model
        Which model: a built-in linear model (:class:`~plantsim.models.ModelKind`), a model file
        (:class:`~protocol.modelfile.ModelFile`, flown behind its own aileron actuator), or a JSBSim
        aircraft (:class:`~plantsim.models.JsbsimAircraft`, flown by :mod:`plantsim.jsbsim_plant`).
    max_internal_step_s
        Longest internal step [s]; each :meth:`Simulation.step` is split into equal steps no longer.
    actuators
        False bypasses the actuators (surface = command, no lag, no limits): for checking the bare
        model against its transfer function.
    roll_noise_rad
        Standard deviation of the sensor noise on the measured roll [rad]; 0 for none.
    disturbance
        Add the section 4.6 output disturbance ``0.5/(s+4)`` driven by white noise.
    disturbance_psd_deg2_s
        Two-sided spectral density of the white noise driving the disturbance [deg^2 s].
    gain_scale
        Multiplies the model's gain (its input matrix): a plant that is not the nominal model.
    speed_profile
        A JSBSim aircraft's airspeed in flight: ``(t_s, kcas)`` pairs, times increasing; from each
        time on, the pilot's speed hold flies that calibrated airspeed (before the first, the
        trimmed one). Empty: the trimmed speed throughout.
    """

    model: PlantModel = ModelKind.THESIS_ROLL
    max_internal_step_s: float = 0.001
    actuators: bool = True
    roll_noise_rad: float = 0.0
    disturbance: bool = False
    disturbance_psd_deg2_s: float = 1.0
    gain_scale: float = 1.0
    speed_profile: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "model", plant_model(self.model))
        last = -math.inf
        for t, v in self.speed_profile:
            if not (math.isfinite(t) and t >= 0.0 and t > last and math.isfinite(v) and 20.0 <= v <= 1000.0):
                raise ConfigError("--speed-profile", f"T:KCAS pairs with times >= 0 increasing and 20-1000 KCAS, "
                                  f"got {t:g}:{v:g}")
            last = t
        if self.speed_profile and type(self.model).__name__ != "JsbsimAircraft":
            raise ConfigError("--speed-profile", "only for a JSBSim aircraft (--model jsbsim:NAME): a linear model "
                              "has no airspeed")
        if not (0.0 < self.max_internal_step_s <= 0.01):
            raise ConfigError(
                "max_internal_step_s", f"must be in (0, 0.01] s, got {self.max_internal_step_s}"
            )
        if not (math.isfinite(self.gain_scale) and self.gain_scale > 0.0):
            raise ConfigError("gain_scale", f"must be finite and > 0, got {self.gain_scale}")
        if not (math.isfinite(self.roll_noise_rad) and self.roll_noise_rad >= 0.0):
            raise ConfigError(
                "roll_noise_rad", f"must be finite and >= 0, got {self.roll_noise_rad}"
            )
        if not (math.isfinite(self.disturbance_psd_deg2_s) and self.disturbance_psd_deg2_s >= 0.0):
            raise ConfigError(
                "disturbance_psd_deg2_s",
                f"must be finite and >= 0, got {self.disturbance_psd_deg2_s}",
            )


@dataclass(frozen=True, slots=True)
class Observation:
    """The plant after a step. Angles [rad], rates [rad/s], time [s].

    ``roll_rad`` is the true roll angle (model output plus disturbance); ``roll_measured_rad`` adds
    the sensor noise and is what ATTITUDE reports. ``rollspeed_rad_s`` is the model's roll rate
    (the derivative of the model roll for thesis-roll, the body rate p for f16-lateral) without the
    disturbance. ``aileron_rad``/``rudder_rad`` are the surfaces' actual positions.
    """

    time_s: float
    roll_rad: float
    roll_measured_rad: float
    rollspeed_rad_s: float
    yaw_rad: float
    yawspeed_rad_s: float
    aileron_rad: float
    rudder_rad: float
    disturbance_rad: float


class _StepData:
    """Everything precomputed for one internal step length ``h``."""

    def __init__(
        self, model: LtiModel, b_rad: NDArray[np.float64], specs: tuple[ActuatorSpec, ...], h: float
    ):
        n, m = model.n_states, b_rad.shape[1]
        self.ad, self.bd = zoh(model.A, b_rad, h)
        self.lags: tuple[LagCoefficients, ...] = tuple(lag_coefficients(s, h) for s in specs)
        decay = np.array([lg.decay for lg in self.lags])
        mean_w = np.array([lg.mean_w for lg in self.lags])
        # joint linear step of z = [x; delta] with command c (valid while no rate limiting):
        #   x'     = Ad x + Bd (mean_w delta + (1 - mean_w) c)
        #   delta' = decay delta + (1 - decay) c
        F = np.zeros((n + m, n + m))
        F[:n, :n] = self.ad
        F[:n, n:] = self.bd * mean_w
        F[n:, n:] = np.diag(decay)
        G = np.zeros((n + m, m))
        G[:n, :] = self.bd * (1.0 - mean_w)
        G[n:, :] = np.diag(1.0 - decay)
        self._f = F
        self._g = G
        # k = 1; each entry is H_k = [F^k | sum_{i<k} F^i G], applied to [z; c] in one product
        self._powers: list[NDArray[np.float64]] = [np.hstack((F, G))]

    def jump(self, k: int) -> NDArray[np.float64]:
        """``H_k = [F^k | sum_{i<k} F^i G]``: ``k`` linear internal steps at once, ``z' = H_k [z; c]``."""
        if k > _MAX_CACHED_STEPS:
            a = self.jump(_MAX_CACHED_STEPS)
            b = self.jump(k - _MAX_CACHED_STEPS)
            nz = a.shape[0]
            fb, gb = b[:, :nz], b[:, nz:]
            return np.hstack((fb @ a[:, :nz], fb @ a[:, nz:] + gb))
        p = self._powers
        nz = self._f.shape[0]
        while len(p) < k:
            h = p[-1]
            p.append(np.hstack((self._f @ h[:, :nz], self._f @ h[:, nz:] + self._g)))
        return p[k - 1]


class Simulation:
    """The simulated aircraft: ``reset(seed=...)``, then ``step(aileron, rudder, dt_s)``.

    Parameters
    ----------
    config
        What to simulate; the defaults fly thesis-roll with the Table 2.1.2 actuators, no noise.
    seed
        Seed for the first :meth:`reset` (done by the constructor).

    Examples
    --------
    >>> sim = Simulation(SimulationConfig(model="thesis-roll"), seed=1)
    >>> obs = sim.step(aileron_cmd_rad=0.01, dt_s=0.02)
    >>> round(obs.time_s, 6)
    0.02
    """

    def __init__(self, config: SimulationConfig | None = None, *, seed: int | None = None) -> None:
        self.config = config if config is not None else SimulationConfig()
        if isinstance(self.config.model, JsbsimAircraft):
            raise ConfigError("model", "a JSBSim aircraft is flown by plantsim.jsbsim_plant")
        if isinstance(self.config.model, ModelFile):
            self.model = lti_model_from_file(self.config.model)
        else:
            self.model = lti_model(self.config.model)
        n, m_model = self.model.n_states, self.model.n_inputs
        # plant input in rad: B per deg * deg per rad; always two surfaces (aileron, rudder)
        b = np.zeros((n, 2))
        b[:, :m_model] = self.model.B * _DEG_PER_RAD * self.config.gain_scale
        self._b_rad = b
        att_u = np.zeros((4, 2))
        att_u[:, :m_model] = self.model.attitude_u * self.config.gain_scale
        self._att_x = np.array(self.model.attitude_x)
        self._att_u = att_u
        aileron = AILERON
        if self.model.aileron_actuator is not None:
            lag_s, rate_deg_s, limit_deg = self.model.aileron_actuator
            aileron = ActuatorSpec(rad_from_deg(limit_deg), rad_from_deg(rate_deg_s), lag_s)
        self.specs: tuple[ActuatorSpec, ActuatorSpec] = (
            (aileron, RUDDER) if self.config.actuators else (IDEAL, IDEAL)
        )
        self._n = n
        lim = self.specs[0].limit_rad
        self._aileron_full_scale_rad = lim if math.isfinite(lim) else AILERON.limit_rad
        self._step_cache: dict[float, _StepData] = {}
        self._plans: dict[float, tuple[int, _StepData]] = {}  # dt_s -> (internal steps, their data)
        # the noise and disturbance generators, made on first use from the seed the last seeding
        # reset gave: a flight without noise or disturbance never loads numpy.random (30-40 ms of CPU)
        self._rngs: tuple[np.random.Generator, np.random.Generator] | None = None
        self._rng_seed: int | None = None  # None: a fresh unpredictable seed, drawn when they are made
        self._w = np.zeros(n + 4)  # state x, surfaces, then the held commands
        # views of it, valid for good (it is only ever written in place): [x; delta], and delta
        self._z = self._w[: n + 2]
        self._surfaces = self._w[n : n + 2]
        self._surfaces_now = (0.0, 0.0)  # the same as floats, as the last observation read them
        self._att = np.hstack((self._att_x, self._att_u))
        self._t = 0.0
        self._d_deg = 0.0
        self.internal_steps = 0
        self.observation = self.reset(seed=seed)

    # -- state -------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._t

    @property
    def state(self) -> NDArray[np.float64]:
        """A copy of the model state ``x`` (thesis units, see :class:`~plantsim.models.LtiModel`)."""
        return self._w[: self._n].copy()

    @property
    def aileron_full_scale_rad(self) -> float:
        """Aileron deflection at full stick / full PWM travel [rad]: the actuator's limit."""
        return self._aileron_full_scale_rad

    @property
    def surfaces_rad(self) -> tuple[float, float]:
        """Actual (aileron, rudder) deflections [rad]."""
        return float(self._w[self._n]), float(self._w[self._n + 1])

    # -- Gymnasium-style API ---------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> Observation:
        """Back to rest at t = 0 (model state 0, surfaces at 0, disturbance 0).

        A ``seed`` reseeds the noise and disturbance generators; ``None`` keeps them running (a fresh
        unpredictable seed on the very first reset), as Gymnasium's ``reset`` does.
        """
        if seed is not None:  # else running on (or, not made yet, from the seed they had)
            self._rng_seed = seed
            self._rngs = None
        self._w[:] = 0.0
        self._t = 0.0
        self._d_deg = 0.0
        self.internal_steps = 0
        self.observation = self._observe()
        return self.observation

    def step(
        self, aileron_cmd_rad: float, rudder_cmd_rad: float = 0.0, dt_s: float = 0.02
    ) -> Observation:
        """Advance ``dt_s`` [s] with the surface commands [rad] held; return the new observation.

        Commands beyond a surface's limit are clipped to it (the rudder command is ignored by
        thesis-roll's dynamics but still moves the rudder actuator).

        Raises
        ------
        StepError
            If a command is not finite or ``dt_s`` is not a finite positive number.
        """
        if not (math.isfinite(aileron_cmd_rad) and math.isfinite(rudder_cmd_rad)):
            raise StepError(
                f"surface commands must be finite, got {aileron_cmd_rad}, {rudder_cmd_rad}"
            )
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise StepError(f"dt_s must be finite and > 0, got {dt_s}")
        plan = self._plans.get(dt_s)
        if plan is None:
            n_steps = max(1, math.ceil(dt_s / self.config.max_internal_step_s - 1e-9))
            h = dt_s / n_steps
            data = self._step_cache.get(h)
            if data is None:
                data = _StepData(self.model, self._b_rad, self.specs, h)
                self._step_cache[h] = data
            if len(self._plans) >= _MAX_PLANS:
                self._plans.clear()
            plan = self._plans[dt_s] = (n_steps, data)
        n_steps, data = plan
        spec_a, spec_r = self.specs
        ca = spec_a.clip(aileron_cmd_rad)
        cr = spec_r.clip(rudder_cmd_rad)
        lag_a, lag_r = data.lags
        w = self._w  # [x; delta_a; delta_r; c_a; c_r]
        n = self._n
        w[n + 2] = ca
        w[n + 3] = cr
        remaining = n_steps
        da, dr = self._surfaces_now  # w[n], w[n + 1] as floats
        while remaining:
            if (
                abs((da - ca) * (1.0 - lag_a.decay)) <= lag_a.max_step_rad
                and abs((dr - cr) * (1.0 - lag_r.decay)) <= lag_r.max_step_rad
            ):
                self._z[:] = data.jump(remaining) @ w
                remaining = 0  # the new surfaces are read back by _observe
            else:
                da_end, da_mean = actuator_step(lag_a, da, ca)
                dr_end, dr_mean = actuator_step(lag_r, dr, cr)
                w[:n] = data.ad @ w[:n] + data.bd @ np.array((da_mean, dr_mean))
                w[n] = da = da_end
                w[n + 1] = dr = dr_end
                remaining -= 1
        self.internal_steps += n_steps
        self._t += dt_s
        if self.config.disturbance:
            self._step_disturbance(dt_s)
        self.observation = self._observe()
        return self.observation

    # -- internals ---------------------------------------------------------------------------------
    def _generators(self) -> tuple[np.random.Generator, np.random.Generator]:
        g = self._rngs
        if g is None:  # the streams are those the seed's sequence spawns, whenever they are first drawn
            noise_ss, dist_ss = np.random.SeedSequence(self._rng_seed).spawn(2)
            g = self._rngs = (np.random.default_rng(noise_ss), np.random.default_rng(dist_ss))
        return g

    @property
    def _rng_noise(self) -> np.random.Generator:
        return self._generators()[0]

    @property
    def _rng_dist(self) -> np.random.Generator:
        return self._generators()[1]

    def _step_disturbance(self, dt_s: float) -> None:
        assert self._rng_dist is not None
        phi = math.exp(-DISTURBANCE_POLE * dt_s)
        q = self.config.disturbance_psd_deg2_s
        var = (
            DISTURBANCE_GAIN**2
            * q
            * (-math.expm1(-2.0 * DISTURBANCE_POLE * dt_s))
            / (2.0 * DISTURBANCE_POLE)
        )
        self._d_deg = phi * self._d_deg + math.sqrt(var) * float(self._rng_dist.standard_normal())

    def _observe(self) -> Observation:
        roll, rollspeed, yaw, yawspeed = (self._att @ self._z).tolist()
        aileron, rudder = self._surfaces.tolist()
        self._surfaces_now = (aileron, rudder)
        d_rad = rad_from_deg(self._d_deg)
        roll_true = roll + d_rad
        noise = 0.0
        if self.config.roll_noise_rad > 0.0:
            assert self._rng_noise is not None
            noise = self.config.roll_noise_rad * float(self._rng_noise.standard_normal())
        # positional, in the order of the fields (time, roll, measured roll, roll rate, yaw, yaw
        # rate, aileron, rudder, disturbance): a frozen dataclass is quicker made so
        return Observation(
            self._t, roll_true, roll_true + noise, rollspeed, yaw, yawspeed, aileron, rudder, d_rad
        )

    def __repr__(self) -> str:
        return (
            f"Simulation(model={model_label(self.config.model)!r}, t={self._t:.6f} s, "
            f"roll={deg_from_rad(self.observation.roll_rad):.4f} deg)"
        )
