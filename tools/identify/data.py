"""A recorded flight as identification data: commanded aileron and roll on one uniform time grid.

The aileron is the one the companion commanded (``companion/control``: ``aileron_deg`` after its
limits, held from the ATTITUDE it answered until the next), about the trim the excitation was flown
around (``terms.trim_deg`` of an excitation record; otherwise the first command). Without controller
records it is the actual surface in SERVO_OUTPUT_RAW (servo 1, RC1_MIN/TRIM/MAX 1100/1500/1900 us,
scaled to the aileron's full-scale deflection), linearly interpolated. The roll is ATTITUDE's (the
true roll angle the autopilot reports), about its value at the start, on the ATTITUDE's own clock
(``time_boot_ms``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tools.logs.columns import Flight

from .fit import IdentificationError

__all__ = ["FlightData", "flight_data", "ATTITUDE_TOPIC", "SERVO_TOPIC", "CONTROL_TOPIC"]

ATTITUDE_TOPIC = "mavlink/rx/ATTITUDE"
SERVO_TOPIC = "mavlink/rx/SERVO_OUTPUT_RAW"
CONTROL_TOPIC = "companion/control"
_RC_MIN, _RC_TRIM, _RC_MAX = 1100.0, 1500.0, 1900.0


@dataclass
class FlightData:
    """Uniformly sampled identification data (``y[k]`` is the roll after ``u[k-1]`` was held)."""

    t_s: NDArray[np.float64]
    u_deg: NDArray[np.float64]
    y_deg: NDArray[np.float64]
    dt_s: float
    aileron_source: str
    trim_deg: float
    roll0_deg: float
    actuator_in_data: bool
    notes: list[str] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)


def _attitude(flight: Flight) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    att = flight.topic(ATTITUDE_TOPIC)
    if att is None or len(att) == 0 or "time_boot_ms" not in att.columns or "roll" not in att.columns:
        raise IdentificationError(f"{flight.path}: no ATTITUDE in the recording ({ATTITUDE_TOPIC})")
    t_ms = np.asarray(att["time_boot_ms"], dtype=float)
    roll = np.degrees(np.asarray(att["roll"], dtype=float))
    # one sample per vehicle time (lockstep resends repeat a time_boot_ms): keep the first
    _, first = np.unique(t_ms, return_index=True)
    return t_ms[first] * 1e-3, roll[first]


def flight_data(flight: Flight, *, aileron_full_scale_deg: float = 21.5, start_s: float | None = None,
                end_s: float | None = None) -> FlightData:
    """The identification data of a flight (see the module docstring).

    Raises
    ------
    IdentificationError
        No ATTITUDE, no aileron record, or too short an overlap.
    """
    t_att, roll = _attitude(flight)
    ctl = flight.topic(CONTROL_TOPIC)
    notes: list[str] = []
    trim = 0.0
    actuator_in_data = False
    if ctl is not None and len(ctl) and "attitude_time_boot_ms" in ctl.columns and "aileron_deg" in ctl.columns:
        tb = np.asarray(ctl["attitude_time_boot_ms"], dtype=float)
        ail = np.asarray(ctl["aileron_deg"], dtype=float)
        mode = ctl.columns.get("mode")
        ok = np.isfinite(tb) & np.isfinite(ail)
        if mode is not None:
            ok &= np.array([m == "ENGAGED" for m in mode])
        if "stepped" in ctl.columns:
            ok &= np.asarray(ctl["stepped"], dtype=bool)
        if not np.any(ok):
            raise IdentificationError(f"{flight.path}: the companion never commanded the aileron (no ENGAGED tick)")
        tb, ail = tb[ok] * 1e-3, ail[ok]
        _, first = np.unique(tb, return_index=True)
        tb, ail = tb[first], ail[first]
        trims = ctl.columns.get("terms.trim_deg")
        if trims is not None and np.any(np.isfinite(np.asarray(trims, dtype=float)[ok])):
            trim = float(np.nanmedian(np.asarray(trims, dtype=float)[ok]))
            src = f"{CONTROL_TOPIC} aileron_deg about the excitation's trim {trim:.3g} deg"
        else:
            trim = float(ail[0])
            src = f"{CONTROL_TOPIC} aileron_deg about its first value {trim:.3g} deg"
            notes.append("no excitation records (terms.trim_deg): the aileron is taken about its first command")
        t0, t1 = float(tb[0]), float(tb[-1])
        u_of = ("hold", tb, ail)
    else:
        servo = flight.topic(SERVO_TOPIC)
        if servo is None or len(servo) == 0 or "servo1_raw" not in servo.columns:
            raise IdentificationError(
                f"{flight.path}: no aileron in the recording (neither {CONTROL_TOPIC} nor {SERVO_TOPIC})")
        ts = np.asarray(servo["time_usec"], dtype=float) * 1e-6
        pwm = np.asarray(servo["servo1_raw"], dtype=float)
        norm = np.where(pwm >= _RC_TRIM, (pwm - _RC_TRIM) / (_RC_MAX - _RC_TRIM), (pwm - _RC_TRIM) / (_RC_TRIM - _RC_MIN))
        ail = norm * aileron_full_scale_deg
        trim = float(ail[0])
        src = (f"{SERVO_TOPIC} servo1_raw (the actual surface, {aileron_full_scale_deg:g} deg full scale, "
               "interpolated) about its first value")
        actuator_in_data = True
        t0, t1 = float(ts[0]), float(ts[-1])
        u_of = ("linear", ts, ail)
        notes.append("aileron from SERVO_OUTPUT_RAW: the surface position, so the fit has no actuator lag in front")
    lo = max(t0, float(t_att[0]), start_s if start_s is not None else -math.inf)
    hi = min(t1, float(t_att[-1]), end_s if end_s is not None else math.inf)
    dt = float(np.median(np.diff(t_att)))
    if not (dt > 0 and hi - lo >= 200 * dt):
        raise IdentificationError(
            f"{flight.path}: aileron and ATTITUDE overlap for {max(hi - lo, 0):.2f} s, too short (200 samples needed)")
    n = int(math.floor((hi - lo) / dt + 1e-9)) + 1
    t = lo + dt * np.arange(n)
    kind, tu, au = u_of
    if kind == "hold":
        idx = np.clip(np.searchsorted(tu, t + 1e-6, side="right") - 1, 0, len(tu) - 1)
        u = au[idx]
    else:
        u = np.interp(t, tu, au)
    y = np.interp(t, t_att, roll)
    gaps = int(np.sum(np.diff(t_att[(t_att >= lo) & (t_att <= hi)]) > 1.5 * dt))
    if gaps:
        notes.append(f"{gaps} gap(s) in ATTITUDE longer than 1.5 samples, interpolated")
    # the roll about its level before the aileron first moves (the mean of up to 1 s there: sensor
    # noise on one sample would otherwise become an offset of the whole record)
    moved = np.nonzero(np.abs(u - trim) > 1e-9)[0]
    quiet = int(moved[0]) if moved.size else n
    roll0 = float(np.mean(y[: max(1, min(quiet, int(round(1.0 / dt))))]))
    return FlightData(t_s=np.asarray(t - lo, dtype=np.float64), u_deg=u - trim, y_deg=y - roll0, dt_s=dt, aileron_source=src, trim_deg=trim,
                      roll0_deg=roll0, actuator_in_data=actuator_in_data, notes=notes,
                      metadata={"config": flight.config})
