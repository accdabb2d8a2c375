"""The survey of JSBSim's library: which aircraft trim straight and level, flown as ``plantsim`` flies them.

:func:`survey` loads every aircraft, finds its condition, trims, tunes and flies a
:class:`~plantsim.jsbsim_plant.JsbsimPlant` of it (see :mod:`plantsim.jsbsim_aircraft`, whose
cache file :data:`~plantsim.jsbsim_aircraft.CACHE_PATH` holds the result). Apart from that module
because it flies the plant, which is built from that module's setups.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

from plantsim.dynamics import SimulationConfig
from plantsim.jsbsim_aircraft import (
    HIGH_FT,
    LEVEL_BANK_DEG,
    LEVEL_HEIGHT_FT,
    LEVEL_SPEED_KT,
    LOW_FT,
    SPEED_FACTORS,
    AircraftSetup,
    Condition,
    _has,
    engine_count,
    estimated_condition,
    library_names,
    load_fdm,
)
from plantsim.jsbsim_plant import JsbsimPlant
from plantsim.models import JsbsimAircraft
from protocol.errors import ConfigError

__all__ = ["survey", "survey_aircraft"]


def _check_flight(plant_factory: Callable[[], Any], setup: AircraftSetup) -> dict[str, float]:
    """60 s at the trim stick, then 20 s with the stick 0.05 right: the figures the survey judges."""
    p = plant_factory()
    h0, v0 = setup.height_ft, setup.speed_kcas
    dh = dv = bank = 0.0
    for _ in range(3000):
        o = p.step(0.0, 0.0, 0.02)
        dh, dv = max(dh, abs(o.height_ft - h0)), max(dv, abs(o.airspeed_kcas - v0))
        bank = max(bank, abs(math.degrees(o.roll_rad)))
    r0 = math.degrees(p.observation.roll_rad)
    for _ in range(1000):
        o = p.step(0.05 * p.aileron_full_scale_rad, 0.0, 0.02)
    return {"height_error_ft": dh, "speed_error_kt": dv, "bank_deg": bank,
            "roll_response_deg": math.degrees(o.roll_rad) - r0}


def survey_aircraft(name: str, root: str | None = None) -> dict[str, Any]:
    """Find, trim, tune and check one aircraft; a JSON-able record (``status`` "trimmed" or why not)."""
    import jsbsim  # optional extra

    root = root or jsbsim.get_default_root_dir()
    rec: dict[str, Any] = {"name": name, "status": "not trimmed"}
    t0 = time.perf_counter()
    try:
        fdm = load_fdm(name, root)
    except ConfigError as exc:
        rec["reason"] = str(exc.message if hasattr(exc, "message") else exc)
        return rec
    missing = [p for p in ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/left-aileron-pos-rad",
                           "fcs/right-aileron-pos-rad", "inertia/weight-lbs", "metrics/Sw-sqft") if not _has(fdm, p)]
    if missing:
        rec["status"] = "not an aeroplane"
        rec["reason"] = "no " + ", ".join(missing)
        return rec
    n_eng = engine_count(fdm)
    rec["engines"] = n_eng
    if n_eng == 0:
        rec["status"] = "not flown"
        rec["reason"] = "no engine (a glider or a body): no straight and level flight to trim"
        return rec
    est = estimated_condition(fdm)
    rec["estimated"] = asdict(est)
    conds = [Condition(round(est.speed_kcas * f), est.height_ft) for f in SPEED_FACTORS]
    other = HIGH_FT if est.height_ft == LOW_FT else LOW_FT
    conds += [Condition(c.speed_kcas, other) for c in conds]
    tried = []
    for cond in conds:
        if not 20.0 <= cond.speed_kcas <= 1000.0:
            continue
        label = f"{cond.speed_kcas:g} KCAS, {cond.height_ft:g} ft"
        try:
            model = JsbsimAircraft(name, cond)
            plant = JsbsimPlant(SimulationConfig(model=model), seed=0)
        except ConfigError as exc:
            tried.append(f"{label}: {exc}")
            continue
        except Exception as exc:  # noqa: BLE001  JSBSim's own errors on an aircraft it half supports
            tried.append(f"{label}: {type(exc).__name__}: {exc}")
            continue
        setup = plant.setup
        try:
            fig = _check_flight(functools.partial(JsbsimPlant, SimulationConfig(model=model), seed=0), setup)
        except Exception as exc:  # noqa: BLE001
            tried.append(f"{label}: flight failed: {exc}")
            continue
        ok = (fig["height_error_ft"] <= LEVEL_HEIGHT_FT and fig["speed_error_kt"] <= LEVEL_SPEED_KT
              and fig["bank_deg"] <= LEVEL_BANK_DEG and abs(fig["roll_response_deg"]) >= 1.0)
        if not ok:
            tried.append(f"{label}: trimmed, but the level check failed "
                         + ", ".join(f"{k} {v:.3g}" for k, v in fig.items()))
            continue
        rec.update(status="trimmed", condition=asdict(cond), check={k: round(v, 3) for k, v in fig.items()},
                   aileron_full_scale_deg=setup.aileron_full_scale_deg, roll_fcs_patched=setup.patch_roll_fcs)
        break
    rec["tried"] = tried
    rec["seconds"] = round(time.perf_counter() - t0, 2)
    return rec


def survey(names: list[str] | None = None, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Survey ``names`` (default: the whole library); the cache's content."""
    import jsbsim  # optional extra

    out: dict[str, Any] = {"jsbsim_version": jsbsim.__version__, "aircraft": {}}
    for name in names or library_names():
        rec = survey_aircraft(name)
        rec.pop("seconds", None)  # the file is reproducible: no timings in it
        out["aircraft"][name] = rec
        if progress:
            progress(f"{name}: {rec['status']}" + (f" at {rec['condition']['speed_kcas']:g} KCAS, "
                                                  f"{rec['condition']['height_ft']:g} ft" if "condition" in rec else ""))
    return out
