"""Figures from a recorded flight: step info of the true roll and the augmented output, timing."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from protocol import topics
from tools.logs.columns import Flight

__all__ = ["step_metrics", "flight_step_metrics", "timing_metrics", "control_arrays"]


def step_metrics(t_s: np.ndarray, y: np.ndarray, amplitude: float, *, settling_threshold: float = 0.02) -> dict[str, float]:
    """Step info of a response ``y`` to a step of ``amplitude`` applied at ``t_s[0]`` (y(t0) taken as 0).

    The shape figures (rise, settling, overshoot, undershoot, settling min/max) come from
    python-control's ``step_info`` on the normalised response ``y / amplitude`` against its OWN final
    value, as MATLAB's ``stepinfo`` does; ``final_value`` (normalised) and ``steady_state_error``
    say whether that final value is the reference.
    """
    t = np.asarray(t_s, float) - float(t_s[0])
    yn = np.asarray(y, float) / amplitude
    ok = np.isfinite(yn)
    t, yn = t[ok], yn[ok]
    if t.size < 3:
        return {"n": int(t.size)}
    # final value: mean of the last 2 % of the window (integer PWM dithers the last samples)
    tail = max(1, int(0.02 * t.size))
    yfinal = float(np.mean(yn[-tail:]))
    out: dict[str, float] = {"n": int(t.size), "final_value": yfinal, "steady_state_error": 1.0 - yfinal}
    if abs(yfinal) < 1e-9:
        return out
    import control as ct  # imported here: python-control takes ~2 s to import, most log commands never need it

    info = ct.step_info(yn, T=t, yfinal=yfinal, SettlingTimeThreshold=settling_threshold)
    for k_out, k_in in (("rise_time_s", "RiseTime"), ("settling_time_s", "SettlingTime"),
                        ("settling_min", "SettlingMin"), ("settling_max", "SettlingMax"),
                        ("overshoot_pct", "Overshoot"), ("undershoot_pct", "Undershoot"),
                        ("peak", "Peak"), ("peak_time_s", "PeakTime")):
        v = info.get(k_in)
        out[k_out] = float(v) if v is not None and math.isfinite(float(v)) else float("nan")
    return out


def control_arrays(flight: Flight) -> dict[str, np.ndarray]:
    """The controller records as arrays (only ticks where the controller stepped)."""
    ctl = flight.topic(topics.CONTROL)
    if ctl is None or len(ctl) == 0:
        return {}
    stepped = ctl["stepped"].astype(bool) if "stepped" in ctl.columns else np.ones(len(ctl), bool)
    return {k: v[stepped] for k, v in ctl.columns.items()} | {"log_time_ns": ctl.log_time_ns[stepped]}


def flight_step_metrics(flight: Flight) -> dict[str, Any]:
    """Step info of a step flight: from the step's onset to the end, true roll and augmented output."""
    c = control_arrays(flight)
    if not c:
        return {}
    t, r, y = c["t_s"], c["reference_rad"], c["roll_rad"]
    nz = np.nonzero(np.abs(r) > 0)[0]
    if nz.size == 0:
        return {}
    i0 = int(nz[0])
    amplitude = float(r[i0])
    # the response to the step starts with the sample at which the reference changed
    out: dict[str, Any] = {
        "step_time_s": float(t[i0]),
        "amplitude_rad": amplitude,
        "true_roll": step_metrics(t[i0:], y[i0:], amplitude),
    }
    aug = c.get("augmented_rad")
    if aug is not None and np.isfinite(aug[i0:]).any():
        out["augmented"] = step_metrics(t[i0:], aug[i0:], amplitude)
    ail = c.get("aileron_deg")
    if ail is not None:
        out["aileron_max_abs_deg"] = float(np.nanmax(np.abs(ail)))
        sat = c.get("saturated")
        if sat is not None:
            dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
            out["aileron_saturated_s"] = float(np.sum(sat.astype(bool)) * dt)
    return out


def timing_metrics(flight: Flight) -> dict[str, Any]:
    ctl = flight.topic(topics.CONTROL)
    if ctl is None or len(ctl) == 0:
        return {}
    out: dict[str, Any] = {"ticks": len(ctl)}
    for key in ("period_error_ns", "latency_ns"):
        if key in ctl.columns:
            v = ctl[key].astype(float)
            v = np.abs(v[np.isfinite(v)]) if key == "period_error_ns" else v[np.isfinite(v)]
            if v.size:
                out[key.replace("_ns", "")] = {
                    "p50_us": float(np.percentile(v, 50) / 1e3),
                    "p99_us": float(np.percentile(v, 99) / 1e3),
                    "max_us": float(v.max() / 1e3),
                }
    if "missed_deadlines" in ctl.columns:
        out["missed_deadlines"] = int(np.nanmax(ctl["missed_deadlines"]))
    return out
