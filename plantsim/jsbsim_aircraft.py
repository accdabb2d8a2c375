"""Which of JSBSim's aircraft ``--model jsbsim:NAME`` flies, where it is trimmed, and its pilot's hold gains.

Any fixed-wing aeroplane of the installed ``jsbsim`` package's library (optional extra
``rollpilot[jsbsim]``, imported lazily) may be flown. Nothing per aircraft is written by hand except
the F-16's roll-FCS patch (:mod:`plantsim.jsbsim_plant`):

The condition (speed and height)
    From the aircraft's own data: its weight ``W`` (``inertia/weight-lbs``) and wing area ``S``
    (``metrics/Sw-sqft``) give the equivalent airspeed of a cruise lift coefficient
    ``V = sqrt(2 W / (rho0 S CL))`` with :data:`CRUISE_CL`; the height is :data:`LOW_FT` for an
    aircraft slower than :data:`HIGH_ABOVE_KCAS` there, :data:`HIGH_FT` otherwise. When JSBSim's trim
    fails there, the survey tries the speeds :data:`SPEED_FACTORS` times that one (and the other height).
    ``jsbsim:NAME@KCAS,FT`` asks for a condition instead.
Engines
    Started after the initial condition (``propulsion/set-running = -1``), mixture rich on every
    engine that has one, every throttle moved together.
Trim
    JSBSim's own full trim (``simulation/do_simple_trim = 1``), wings level, heading north, level flight.
The pilot's other hand, tuned from the trimmed aircraft
    Two measurements on the trimmed aircraft, each from a fresh trim: the pitch acceleration per unit
    of elevator command (``M``, a 0.2 s elevator pulse), and the speed change per unit of throttle
    (``X``, the trimmed thrust per throttle over the weight). Then: pitch attitude to elevator, a PID
    placing the pitch loop's poles at :data:`PITCH_OMEGA_RAD_S` with damping :data:`PITCH_ZETA`
    (``k_theta = w^2 / M``, ``k_q = 2 zeta w / M``); height to pitch ``k_hd = HEIGHT_RATE_PER_V / V``,
    ``k_h = HEIGHT_OMEGA (1 + V k_hd) / V`` (climb rate is ``V`` times the flight path angle, ``V`` the
    true airspeed in ft/s); speed to throttle, a PI with bandwidth :data:`SPEED_OMEGA_RAD_S` (``k_v = w / X``).
The survey
    :func:`plantsim.jsbsim_survey.survey` loads every aircraft of the library, finds its condition, trims, tunes, and flies it
    60 s wings level with the tuned hold (height within :data:`LEVEL_HEIGHT_FT`, speed within
    :data:`LEVEL_SPEED_KT`, a bank within :data:`LEVEL_BANK_DEG`) and 20 s with the stick moved by 0.05
    (the aircraft must roll). Its result is cached in the JSON file :data:`CACHE_PATH` (the installed
    jsbsim's version is recorded; ``plantsim --list-aircraft --survey`` redoes it: deterministic, the
    same file on every machine with the same jsbsim).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocol.errors import ConfigError

__all__ = ["AircraftSetup", "CACHE_PATH", "Condition", "cached_survey", "load_fdm", "parse_jsbsim_name", "setup_for",
           "trim_fdm", "trimmable"]

CRUISE_CL = 0.35
LOW_FT = 3000.0
HIGH_FT = 10000.0
HIGH_ABOVE_KCAS = 180.0
SPEED_FACTORS = (1.0, 1.25, 1.5, 0.85, 2.0)
PITCH_OMEGA_RAD_S = 1.5
PITCH_ZETA = 0.8
PITCH_KI_RATIO = 0.3  # ki_theta / k_theta [1/s]
HEIGHT_RATE_PER_V = 0.7  # V * k_hd [-]
HEIGHT_OMEGA = 0.05  # [rad/s]
SPEED_OMEGA_RAD_S = 0.25
SPEED_KI_RATIO = 0.08  # ki_v / k_v [1/s]
LEVEL_HEIGHT_FT = 60.0
LEVEL_SPEED_KT = 3.0
LEVEL_BANK_DEG = 3.0
CACHE_PATH = Path(__file__).with_name("jsbsim_aircraft.json")
F16_PATCHED = ("f16",)
"""Aircraft whose roll FCS sits between the stick and the aileron and is switched off (a patched copy)."""

_RHO0 = 0.0023769  # slug/ft^3, sea level
_KT = 1.6878099  # ft/s per kt
_G = 32.174  # ft/s^2
FDM_RATE_HZ = 500


@dataclass(frozen=True)
class Condition:
    speed_kcas: float
    height_ft: float


@dataclass(frozen=True)
class AircraftSetup:
    """One JSBSim aircraft: where it is trimmed, its aileron, and the pilot's pitch/power hold gains."""

    model: str
    speed_kcas: float  # trimmed calibrated airspeed [kt]
    height_ft: float  # trimmed height above sea level [ft]
    aileron_full_scale_deg: float  # surface deflection at full stick [deg]
    k_h: float  # pitch demand per height error [rad/ft]
    k_hd: float  # pitch demand per climb rate [rad/(ft/s)]
    k_theta: float  # elevator (norm) per pitch error [1/rad]
    ki_theta: float  # elevator (norm) per integrated pitch error [1/(rad s)]
    k_q: float  # elevator (norm) per pitch rate [1/(rad/s)]
    k_v: float  # throttle (norm) per airspeed error [1/kt]
    ki_v: float  # throttle (norm) per integrated airspeed error [1/(kt s)]
    patch_roll_fcs: bool = False


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    # JSBSim prints a banner and load messages on the C stdout; plantsim's stdout carries nothing, but a
    # user running it in a terminal (or a test capturing it) should not see them
    try:
        fd = os.dup(1)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(fd, 1)
        os.close(fd)


def parse_jsbsim_name(text: str) -> tuple[str, Condition | None]:
    """``NAME`` or ``NAME@KCAS,FT`` (ConfigError naming ``--model`` otherwise)."""
    if "@" not in text:
        return text, None
    name, _, cond = text.partition("@")
    parts = cond.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        kcas, ft = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError("--model", f"jsbsim:{text}: the condition is @KCAS,FT (e.g. jsbsim:c172p@100,3000)") from None
    if not (math.isfinite(kcas) and 20.0 <= kcas <= 1000.0 and math.isfinite(ft) and 0.0 <= ft <= 60000.0):
        raise ConfigError("--model", f"jsbsim:{text}: speed must be 20-1000 KCAS and height 0-60000 ft")
    return name, Condition(kcas, ft)


def library_names(root: str | None = None) -> list[str]:
    """Every aircraft directory of the installed library that holds ``NAME/NAME.xml``."""
    import jsbsim  # optional extra (rollpilot[jsbsim])

    root = root or jsbsim.get_default_root_dir()
    base = os.path.join(root, "aircraft")
    return sorted(d for d in os.listdir(base) if os.path.isfile(os.path.join(base, d, d + ".xml")))


def load_fdm(name: str, root: str, aircraft_root: str | None = None) -> Any:
    """A loaded ``FGFDMExec`` at :data:`FDM_RATE_HZ` (ConfigError when JSBSim cannot load ``name``)."""
    import jsbsim  # optional extra

    with quiet_stdout():
        fdm = jsbsim.FGFDMExec(aircraft_root or root)
        fdm.set_debug_level(0)
        if aircraft_root is not None:
            # the patched aircraft from the temporary tree; engines and systems from the package
            fdm.set_engine_path(os.path.join(root, "engine"))
            fdm.set_systems_path(os.path.join(root, "systems"))
        try:
            ok = fdm.load_model(name)
        except Exception as exc:  # JSBSim raises its own BaseException subclasses on malformed files
            raise ConfigError("--model", f"JSBSim could not load {name!r}: {exc}") from None
    if not ok:
        raise ConfigError("--model", f"JSBSim could not load {name!r}")
    fdm.set_dt(1.0 / FDM_RATE_HZ)
    return fdm


def _has(fdm: Any, name: str) -> bool:
    try:
        fdm[name]
    except KeyError:
        return False
    return True


def engine_count(fdm: Any) -> int:
    return int(fdm.get_propulsion().get_num_engines())


def set_throttle(fdm: Any, value: float) -> None:
    """Every engine's throttle to ``value`` (the pilot moves the levers together)."""
    n = engine_count(fdm)
    for i in range(max(1, n)):
        fdm[f"fcs/throttle-cmd-norm[{i}]"] = value


def trim_fdm(fdm: Any, cond: Condition, throttle: float = 0.7) -> None:
    """Initial condition, engines running, JSBSim's full trim (its TrimFailureError propagates)."""
    fdm["ic/h-sl-ft"] = cond.height_ft
    fdm["ic/vc-kts"] = cond.speed_kcas
    fdm["ic/psi-true-deg"] = 0.0
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/phi-deg"] = 0.0
    with quiet_stdout():
        fdm.run_ic()
        n = engine_count(fdm)
        if n:
            fdm["propulsion/set-running"] = -1
        for i in range(n):
            if _has(fdm, f"fcs/mixture-cmd-norm[{i}]"):
                fdm[f"fcs/mixture-cmd-norm[{i}]"] = 1.0
        set_throttle(fdm, throttle)
        fdm["simulation/do_simple_trim"] = 1


def estimated_condition(fdm: Any) -> Condition:
    """The cruise condition from the aircraft's weight and wing area (see the module docstring)."""
    w, s = float(fdm["inertia/weight-lbs"]), float(fdm["metrics/Sw-sqft"])
    v = math.sqrt(2.0 * w / (_RHO0 * max(s, 1e-6) * CRUISE_CL)) / _KT
    return Condition(round(v), LOW_FT if v < HIGH_ABOVE_KCAS else HIGH_FT)


def _run(fdm: Any, seconds: float, each: Callable[[], None] | None = None) -> None:
    for _ in range(int(round(seconds * FDM_RATE_HZ))):
        if each is not None:
            each()
        if not fdm.run():
            raise RuntimeError("JSBSim stopped")


def tune(make: Callable[[], Any], cond: Condition, *, model: str, patch: bool) -> AircraftSetup:
    """The hold gains from two measurements on the trimmed aircraft ``make()`` returns (see module doc)."""
    fdm = make()
    de0 = float(fdm["fcs/elevator-cmd-norm"])
    q0 = float(fdm["velocities/q-rad_sec"])
    fdm["fcs/elevator-cmd-norm"] = de0 - 0.05  # nose up
    _run(fdm, 0.2)
    m_de = max(0.05, (float(fdm["velocities/q-rad_sec"]) - q0) / (0.2 * 0.05))  # rad/s^2 per norm
    fdm = make()
    w = float(fdm["inertia/weight-lbs"])
    thr = max(0.05, float(fdm["fcs/throttle-cmd-norm[0]"]))
    thrust = abs(float(fdm["forces/fbx-prop-lbs"])) if _has(fdm, "forces/fbx-prop-lbs") else 0.0
    x_t = max(0.5, (thrust / thr) * _G / max(w, 1.0) / _KT)  # kt/s per throttle norm
    vt = max(30.0, float(fdm["velocities/vt-fps"]))
    # the aileron at full stick (the surface's upward limit from trim; direct or through the FCS)
    if patch:
        fdm["fcs/roll-fcs-on"] = 0.0
    a0 = float(fdm["fcs/aileron-cmd-norm"])
    fdm["fcs/aileron-cmd-norm"] = 1.0
    _run(fdm, 0.5)
    full = 0.5 * (float(fdm["fcs/left-aileron-pos-rad"]) - float(fdm["fcs/right-aileron-pos-rad"]))
    fdm["fcs/aileron-cmd-norm"] = a0
    full_deg = abs(math.degrees(full)) if abs(math.degrees(full)) > 1.0 else 20.0
    wp = PITCH_OMEGA_RAD_S
    k_theta = wp * wp / m_de
    k_hd = HEIGHT_RATE_PER_V / vt
    k_v = SPEED_OMEGA_RAD_S / x_t
    return AircraftSetup(model, cond.speed_kcas, cond.height_ft, round(full_deg, 3),
                         k_h=HEIGHT_OMEGA * (1.0 + HEIGHT_RATE_PER_V) / vt, k_hd=k_hd, k_theta=k_theta,
                         ki_theta=PITCH_KI_RATIO * k_theta, k_q=2.0 * PITCH_ZETA * wp / m_de, k_v=k_v,
                         ki_v=SPEED_KI_RATIO * k_v, patch_roll_fcs=patch)


def cached_survey() -> dict[str, Any]:
    """The survey cached beside this module (empty when there is none)."""
    try:
        return json.loads(CACHE_PATH.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"aircraft": {}}


def trimmable() -> list[str]:
    """The aircraft the cached survey trimmed."""
    return sorted(n for n, r in cached_survey()["aircraft"].items() if r.get("status") == "trimmed")


def setup_condition(name: str, cond: Condition | None) -> Condition:
    """The condition asked for, or the surveyed one, or the estimate from the aircraft's data."""
    if cond is not None:
        return cond
    rec = cached_survey()["aircraft"].get(name)
    if rec and rec.get("condition"):
        return Condition(**rec["condition"])
    import jsbsim  # optional extra

    return estimated_condition(load_fdm(name, jsbsim.get_default_root_dir()))


def setup_for(name: str, cond: Condition | None, make: Callable[[Condition], Any]) -> AircraftSetup:
    """The setup of ``name`` at ``cond`` (or its surveyed condition), tuned on ``make(cond)`` trims."""
    c = setup_condition(name, cond)
    return tune(lambda: make(c), c, model=name, patch=name in F16_PATCHED)
