"""A nonlinear aircraft behind the same wire: JSBSim's c172p and f16, trimmed straight and level.

:class:`JsbsimPlant` has the interface of :class:`~plantsim.dynamics.Simulation` (``reset(seed)``,
``step(aileron_cmd_rad, rudder_cmd_rad, dt_s)``, ``observation``, ``surfaces_rad``,
``aileron_full_scale_rad``, ``model.roll_loop``), so the autopilot (modes, overrides, parameters,
signing, streams, both clocks) is the same as for the linear plants; only the dynamics differ.

The flight model
    The ``jsbsim`` package from PyPI (optional extra ``rollpilot[jsbsim]``) and the aircraft it ships,
    integrated at :data:`FDM_RATE_HZ` (each :meth:`JsbsimPlant.step` runs the whole frames that fall in
    it, so the same commands give the same run). Started at the aircraft's stated speed and height
    (:data:`AIRCRAFT`), wings level, heading north, then trimmed by JSBSim's full trim
    (``simulation/do_simple_trim = 1``); a failed trim is a :class:`~protocol.errors.ConfigError`.
The aileron
    The override's stick position ``n`` in [-1, 1] (the autopilot's ``aileron_cmd_rad`` divided by the
    full-scale deflection) is added to the trimmed ``fcs/aileron-cmd-norm``, as a pilot's stick moves
    about the trim. ATTITUDE's roll, roll rate, pitch, yaw and yaw rate come from the flight model
    (``attitude/phi-rad``, ``velocities/p-rad_sec``, ...); the aileron reported (SERVO_OUTPUT_RAW) is
    the actual surface, ``(left - right) / 2`` of the two aileron positions.
The pilot's other hand
    In MANUAL a real pilot holds pitch and power while the companion flies roll. The plant models that
    as a simple hold, run every frame, that never touches the aileron: height -> pitch attitude
    (``theta_ref = theta_trim + k_h (h_ref - h) - k_hd h'``, limited to +-8 deg about trim), pitch
    attitude -> elevator (PI on the pitch error with pitch-rate damping, about the trimmed elevator),
    airspeed -> throttle (PI about the trimmed throttle). The rudder stays at its trim plus the override's
    rudder channel. Gains per aircraft in :data:`AIRCRAFT`.
The F-16's own roll control
    Its flight control system flies a roll-RATE command; for the companion to fly the aileron, that
    loop is switched off at run time in a patched copy of the aircraft made in a temporary directory
    from the installed package (never a file of this project): a property ``fcs/roll-fcs-on`` is
    declared in the flight control's property list, and the roll channel's command switch takes the
    stick directly when it is 0. The aircraft is trimmed with it on (1) and it is set to 0 after trim.

Sensor noise on the reported roll is seeded (``reset(seed)``), as for the linear plants. JSBSim
silently creates a property that does not exist when written: every name this module writes or reads
is checked to exist after loading, and a missing one is a ConfigError naming it.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from typing import Any

import numpy as np

from plantsim.actuator import RUDDER, ActuatorSpec
from plantsim.dynamics import Observation, SimulationConfig
from plantsim.errors import StepError
from plantsim.jsbsim_aircraft import (
    F16_PATCHED,
    FDM_RATE_HZ,
    AircraftSetup,
    Condition,
    load_fdm,
    set_throttle,
    setup_for,
    trim_fdm,
)
from plantsim.models import JsbsimAircraft, RollLoopGains
from protocol.errors import ConfigError

__all__ = ["AircraftSetup", "AIRCRAFT", "FDM_RATE_HZ", "JsbsimPlant", "JsbsimObservation", "jsbsim_available"]

_FT = 0.3048  # m per ft


class _Aircraft(dict[str, AircraftSetup]):
    """``AIRCRAFT[name]``: the setup of a library aircraft at its surveyed condition (tuned on first use)."""

    def __missing__(self, key: str) -> AircraftSetup:
        plant = JsbsimPlant(SimulationConfig(model=JsbsimAircraft(key)), seed=0)
        self[key] = plant.setup
        return plant.setup


AIRCRAFT: dict[str, AircraftSetup] = _Aircraft()
"""The setups ``--model jsbsim:NAME`` flies at the surveyed condition (:mod:`plantsim.jsbsim_aircraft`)."""

_ROLL_LOOP = {"c172p": RollLoopGains(kp=0.6, ki=0.02, kd=0.25), "f16": RollLoopGains(kp=0.3, ki=0.01, kd=0.1)}
"""The plant's own FBWA roll loop (not the companion's) where one was tuned; others the default."""


_READ = (
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad", "velocities/p-rad_sec",
    "velocities/q-rad_sec", "velocities/r-rad_sec", "velocities/vc-kts", "velocities/h-dot-fps",
    "position/h-sl-ft", "fcs/left-aileron-pos-rad", "fcs/right-aileron-pos-rad",
)  # fmt: skip
_WRITE = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm", "fcs/throttle-cmd-norm")
_PITCH_LIMIT_RAD = math.radians(8.0)


def jsbsim_available() -> bool:
    """Whether the optional ``jsbsim`` package is installed."""
    try:
        import jsbsim  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True, slots=True)
class JsbsimObservation(Observation):
    """:class:`~plantsim.dynamics.Observation` plus the pitch the flight model also has."""

    pitch_rad: float = 0.0
    pitchspeed_rad_s: float = 0.0
    airspeed_kcas: float = 0.0
    height_ft: float = 0.0


@dataclass(frozen=True)
class _ModelInfo:
    name: str
    roll_loop: RollLoopGains


def _patch_f16(src_root: str, dst_root: str) -> None:
    """Copy the F-16 into ``dst_root/aircraft/f16`` with its roll FCS switchable (``fcs/roll-fcs-on``)."""
    src = os.path.join(src_root, "aircraft", "f16")
    dst = os.path.join(dst_root, "aircraft", "f16")
    shutil.copytree(src, dst)
    path = os.path.join(dst, "f16.xml")
    with open(path, encoding="utf-8") as f:
        xml = f.read()
    decl = "<property>fcs/fbw-override</property>"
    if decl not in xml:
        raise ConfigError("--model", "jsbsim:f16: the installed F-16 has no fcs/fbw-override declaration to patch")
    xml = xml.replace(decl, decl + '\n  <property value="1">fcs/roll-fcs-on</property>', 1)
    # the roll channel's command switch: take the stick directly when the roll FCS is off
    pat = re.compile(r'(<switch name="fcs/roll-rate-command-switch">.*?<test)(\s+value="fcs/aileron-cmd-norm">)\s*'
                     r"fcs/fbw-override == 1\s*</test>", re.S)
    xml, n = pat.subn(r'\1 logic="OR"\2\n     fcs/fbw-override == 1\n     fcs/roll-fcs-on == 0\n    </test>', xml)
    if n != 1:
        raise ConfigError("--model", "jsbsim:f16: the installed F-16's roll channel is not the one this patch knows")
    with open(path, "w", encoding="utf-8") as f:
        f.write(xml)


class JsbsimPlant:
    """A JSBSim aircraft as the plant (see the module docstring).

    Parameters
    ----------
    config
        ``config.model`` is a :class:`~plantsim.models.JsbsimAircraft`; ``roll_noise_rad`` applies.
    seed
        Seed of the sensor noise for the first :meth:`reset`.
    """

    def __init__(self, config: SimulationConfig, *, seed: int | None = None) -> None:
        if not isinstance(config.model, JsbsimAircraft):
            raise ConfigError("model", f"not a JSBSim aircraft: {config.model!r}")
        try:
            import jsbsim
        except ImportError:
            raise ConfigError("--model", f"{config.model.label} needs the jsbsim package: pip install "
                              "'rollpilot[jsbsim]'") from None
        if config.disturbance:
            raise ConfigError("--disturbance", "the section 4.6 disturbance is for the linear models only")
        self._jsbsim = jsbsim
        self.config = config
        name, cond = config.model.aircraft, config.model.condition
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._root = jsbsim.get_default_root_dir()
        if name in F16_PATCHED:
            self._tmp = tempfile.TemporaryDirectory(prefix="plantsim-jsbsim-")
            _patch_f16(self._root, self._tmp.name)
        self._name = name
        self._label = config.model.label
        self.setup = setup_for(name, cond, self._trimmed)
        self.model = _ModelInfo(config.model.label, _ROLL_LOOP.get(name, RollLoopGains(kp=0.5, ki=0.02, kd=0.2)))
        full = math.radians(self.setup.aileron_full_scale_deg)
        self.specs: tuple[ActuatorSpec, ActuatorSpec] = (ActuatorSpec(full, math.inf, 0.0), RUDDER)
        self.speed_ref_kcas = self.setup.speed_kcas
        self._rng: np.random.Generator | None = None
        self._fdm: Any = None  # a jsbsim.FGFDMExec once loaded (jsbsim has no type information)
        self.internal_steps = 0
        self.trim: dict[str, float] = {}
        self.observation = self.reset(seed=seed)

    # -- set-up ---------------------------------------------------------------------------------
    def _load(self) -> Any:
        fdm = load_fdm(self._name, self._root, None if self._tmp is None else self._tmp.name)
        names = _READ + _WRITE + (("fcs/roll-fcs-on",) if self._name in F16_PATCHED else ())
        for name in names:
            try:
                fdm[name]
            except KeyError:
                raise ConfigError("--model", f"{self._label}: JSBSim has no property {name}") from None
        return fdm

    def _trimmed(self, cond: Condition) -> Any:
        """A freshly loaded aircraft trimmed at ``cond`` (ConfigError when JSBSim cannot trim it)."""
        fdm = self._load()
        try:
            trim_fdm(fdm, cond)
        except self._jsbsim.TrimFailureError as exc:
            raise ConfigError("--model", f"{self._label}: JSBSim could not trim straight and level "
                              f"at {cond.speed_kcas:g} KCAS, {cond.height_ft:g} ft ({exc})") from None
        return fdm

    # -- Simulation's interface ---------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._frames / FDM_RATE_HZ

    @property
    def aileron_full_scale_rad(self) -> float:
        return self.specs[0].limit_rad

    @property
    def surfaces_rad(self) -> tuple[float, float]:
        return self._aileron_rad, self._rudder_rad

    def reset(self, seed: int | None = None) -> JsbsimObservation:
        """Back to the trimmed straight and level state at t = 0 (the flight model is reloaded)."""
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
        self._fdm = self._trimmed(Condition(self.setup.speed_kcas, self.setup.height_ft))
        if self.setup.patch_roll_fcs:
            self._fdm["fcs/roll-fcs-on"] = 0.0
        fdm = self._fdm
        self.trim = {k: float(fdm[k]) for k in (*_WRITE, "attitude/theta-rad", "position/h-sl-ft", "velocities/vc-kts")}
        self.speed_ref_kcas = self.setup.speed_kcas
        self._frames = 0
        self._ti = 0.0  # pitch integrator [rad s]
        self._vi = 0.0  # speed integrator [kt s]
        self._stick = 0.0
        self._rudder_cmd = 0.0
        self._aileron_rad = self._surface()
        self._rudder_rad = 0.0
        self.internal_steps = 0
        self.observation = self._observe()
        return self.observation

    def step(self, aileron_cmd_rad: float, rudder_cmd_rad: float = 0.0, dt_s: float = 0.02) -> JsbsimObservation:
        """Advance ``dt_s`` [s] (the whole JSBSim frames in it) with the stick held."""
        if not (math.isfinite(aileron_cmd_rad) and math.isfinite(rudder_cmd_rad)):
            raise StepError(f"surface commands must be finite, got {aileron_cmd_rad}, {rudder_cmd_rad}")
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise StepError(f"dt_s must be finite and > 0, got {dt_s}")
        fdm = self._fdm
        full = self.aileron_full_scale_rad
        stick = max(-1.0, min(1.0, aileron_cmd_rad / full))
        rud = max(-1.0, min(1.0, rudder_cmd_rad / RUDDER.limit_rad))
        tr = self.trim
        fdm["fcs/aileron-cmd-norm"] = max(-1.0, min(1.0, tr["fcs/aileron-cmd-norm"] + stick))
        fdm["fcs/rudder-cmd-norm"] = max(-1.0, min(1.0, tr["fcs/rudder-cmd-norm"] + rud))
        target = self._frames + max(0, int(math.floor((self.time_s + dt_s) * FDM_RATE_HZ + 1e-6)) - self._frames)
        h = 1.0 / FDM_RATE_HZ
        while self._frames < target:
            self._hold(fdm, h)
            if not fdm.run():
                raise StepError(f"{self.model.name}: JSBSim stopped at t = {self.time_s:.3f} s")
            self._frames += 1
            self.internal_steps += 1
        self._rudder_rad = rud * RUDDER.limit_rad
        self._aileron_rad = self._surface()
        self.observation = self._observe()
        return self.observation

    # -- internals ------------------------------------------------------------------------------------
    def _hold(self, fdm: Any, h: float) -> None:
        s, tr = self.setup, self.trim
        dh = tr["position/h-sl-ft"] - fdm["position/h-sl-ft"]
        theta_ref = tr["attitude/theta-rad"] + max(
            -_PITCH_LIMIT_RAD, min(_PITCH_LIMIT_RAD, s.k_h * dh - s.k_hd * fdm["velocities/h-dot-fps"]))
        e = theta_ref - fdm["attitude/theta-rad"]
        self._ti = max(-0.5, min(0.5, self._ti + e * h))
        # positive elevator command pitches the nose down: the pitch-up demand enters negated
        elev = tr["fcs/elevator-cmd-norm"] - (s.k_theta * e + s.ki_theta * self._ti - s.k_q * fdm["velocities/q-rad_sec"])
        fdm["fcs/elevator-cmd-norm"] = max(-1.0, min(1.0, elev))
        ev = self.speed_ref_kcas - fdm["velocities/vc-kts"]
        self._vi = max(-200.0, min(200.0, self._vi + ev * h))
        set_throttle(fdm, max(0.0, min(1.0, tr["fcs/throttle-cmd-norm"] + s.k_v * ev + s.ki_v * self._vi)))

    def _surface(self) -> float:
        fdm = self._fdm
        return 0.5 * (float(fdm["fcs/left-aileron-pos-rad"]) - float(fdm["fcs/right-aileron-pos-rad"]))

    def _observe(self) -> JsbsimObservation:
        fdm = self._fdm
        assert self._rng is not None
        roll = float(fdm["attitude/phi-rad"])
        noise = self.config.roll_noise_rad * float(self._rng.standard_normal()) if self.config.roll_noise_rad else 0.0
        psi = float(fdm["attitude/psi-rad"])
        return JsbsimObservation(
            time_s=self.time_s, roll_rad=roll, roll_measured_rad=roll + noise,
            rollspeed_rad_s=float(fdm["velocities/p-rad_sec"]), yaw_rad=math.remainder(psi, 2 * math.pi),
            yawspeed_rad_s=float(fdm["velocities/r-rad_sec"]), aileron_rad=self._aileron_rad,
            rudder_rad=self._rudder_rad, disturbance_rad=0.0, pitch_rad=float(fdm["attitude/theta-rad"]),
            pitchspeed_rad_s=float(fdm["velocities/q-rad_sec"]), airspeed_kcas=float(fdm["velocities/vc-kts"]),
            height_ft=float(fdm["position/h-sl-ft"]),
        )  # fmt: skip

    def __repr__(self) -> str:
        return f"JsbsimPlant({self.model.name!r}, t={self.time_s:.3f} s, roll={math.degrees(self.observation.roll_rad):.3f} deg)"
