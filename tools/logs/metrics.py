"""Figures from a recorded flight: step verdicts and step info of the true roll and the augmented output,
engagements, timing."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np

from protocol import topics
from protocol.recording import MODE_EVENT
from tools.logs.columns import Flight, Topic
from tools.logs.stepinfo import step_info

__all__ = [
    "Verdict",
    "SHAPE_KEYS",
    "FIGURES_VALID",
    "Engagement",
    "step_metrics",
    "no_step",
    "DRY_RUN_DETAIL",
    "is_dry_run",
    "format_step",
    "mode_changes",
    "engagements",
    "engagement_breaks",
    "flight_step_metrics",
    "PERIOD_ERROR_BINS_US",
    "percentiles",
    "percentiles_us",
    "timing_summary",
    "control_arrays",
]


class Verdict(str, Enum):
    """What a step response did, judged before any of its figures is quoted."""

    TRACKED = "tracked"  # inside the band around the reference, and stayed there
    OFF_REFERENCE = "settled off the reference"  # flat, but at another value (steady-state error)
    NOT_SETTLED = "did not settle"  # still moving (or outside the band) at the end of the window: the
    # flight, or the next change of the reference, came first; not a steady-state error
    DIVERGED = "diverged"  # the error grew past anything it was before (wrong-sign gain, instability)
    RELEASED_EARLY = "released early"  # the engagement ended before the response settled
    NO_STEP = "no step"  # the window holds no step of the reference
    NOT_FLOWN = "not flown"  # a dry run: nothing was sent, the roll never answered the controller
    TOO_SHORT = "too few samples"


SHAPE_KEYS = ("rise_time_s", "settling_time_s", "settling_min", "settling_max", "overshoot_pct",
              "undershoot_pct", "peak", "peak_time_s")
"""The shape figures of a step; quoted only when the verdict says they mean something."""

FIGURES_VALID = frozenset({Verdict.TRACKED, Verdict.OFF_REFERENCE})
"""Verdicts under which the shape figures are valid (against the reference, or against the response's
own final value for OFF_REFERENCE, as MATLAB's ``stepinfo`` measures them)."""


DRIFT_FRACTION_OF_BAND = 0.25
"""A response still moves when its trend over the last quarter of the window (at least
:data:`DRIFT_MIN_S`) changes it by more than this fraction of the settling band: flat for a second
is not flat enough to call an error steady (a slow integrator creeps for tens of seconds)."""
DRIFT_MIN_S = 2.0


def _drift(t: np.ndarray, yn: np.ndarray) -> tuple[float, float]:
    """(change over the fitted span [of the step], span [s]) of the least-squares line through the
    last quarter of the window (at least :data:`DRIFT_MIN_S`): how much the response still moves."""
    span = max(0.25 * float(t[-1] - t[0]), DRIFT_MIN_S)
    sel = t >= t[-1] - span
    if np.count_nonzero(sel) < 3:
        return 0.0, 0.0
    tt, yy = t[sel], yn[sel]
    slope = float(np.polyfit(tt - tt[0], yy, 1)[0])
    width = float(tt[-1] - tt[0])
    return slope * width, width


def _judge(t: np.ndarray, yn: np.ndarray, yfinal: float, band: float, hold_s: float,
           ended_early: bool, window_end: str, interrupted: bool) -> tuple[Verdict, str]:
    """The verdict on a normalised response ``yn`` (1 = the reference) and a sentence saying why."""
    e = yn - 1.0
    window = float(t[-1] - t[0])
    q = max(1, int(0.75 * t.size))
    late, before = float(np.max(np.abs(e[q:]))), float(np.max(np.abs(e[:q])))
    # Diverged: the error in the last quarter of the window exceeds both the step itself and every
    # error before it (a non-minimum-phase undershoot stays in the first quarters and shrinks).
    # A window cut short by the next change is not long enough to tell: a non-minimum-phase dip
    # still deepening when the reference moves on is no divergence (it did not settle, away from it).
    if late > 1.05 * max(before, 1.0) and not interrupted:
        return Verdict.DIVERGED, (f"the error grew to {late:.2f} of the step by the end ({window:.1f} s after "
                                  f"the step; at most {before:.2f} before), final {yfinal:.3f} of the step")
    outside = np.nonzero(np.abs(e) > band)[0]
    if outside.size == 0 or outside[-1] < t.size - 1:
        since = float(t[outside[-1] + 1]) if outside.size else float(t[0])
        if t[-1] - since >= hold_s:
            return Verdict.TRACKED, (f"within {100 * band:g} % of the reference from {since:.2f} s to the end "
                                     f"({window:.1f} s after the step)")
    if ended_early:
        return Verdict.RELEASED_EARLY, (f"the engagement ended {window:.1f} s after the step, before the response "
                                        f"settled (last value {float(yn[-1]):.3f} of the step)")
    change, span = _drift(t, yn)
    moving = abs(change) > DRIFT_FRACTION_OF_BAND * band
    flat = np.nonzero(np.abs(yn - yfinal) > band)[0]
    if (abs(1.0 - yfinal) > band and not moving and not interrupted
            and (flat.size == 0 or t[-1] - t[min(flat[-1] + 1, t.size - 1)] >= hold_s)):
        way = "" if yfinal > 0 else ", the wrong way"
        return Verdict.OFF_REFERENCE, (f"settled at {yfinal:.4f} of the step{way}: steady-state error "
                                       f"{100 * (1.0 - yfinal):.1f} % of the step (flat: it moved "
                                       f"{100 * abs(change):.2f} % of the step over the last {span:.1f} s)")
    last = float(yn[-1])
    if moving:
        toward = (change > 0) == (last < 1.0)
        how = (f"still moving {'toward' if toward else 'away from'} the reference "
               f"({100 * change / span:+.3f} % of the step per second over the last {span:.1f} s)")
    else:
        how = f"still outside the {100 * band:g} % band"
    gap = f"{100 * abs(1.0 - last):.1f} % {'short of' if last < 1.0 else 'past'} the reference"
    return Verdict.NOT_SETTLED, (f"did not settle {window_end}: {how}; last value {last:.4f} of the step "
                                 f"({gap}) {window:.1f} s after the step")


def _noise_sigma(yn: np.ndarray) -> float:
    """Measurement noise (1 sigma, in units of the step) of a sampled response, from its sample-to-sample
    differences over the second half of the window: robust (median absolute deviation), and for white
    noise on a slow response the differences are the noise times sqrt(2)."""
    d = np.diff(yn[yn.size // 2:])
    if d.size < 10:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def step_metrics(t_s: np.ndarray, y: np.ndarray, amplitude: float, *, settling_threshold: float = 0.02,
                 hold_s: float = 1.0, ended_early: bool = False, window_end: str = "within the flight",
                 interrupted: bool = False) -> dict[str, Any]:
    """Verdict and step info of a response ``y`` to a step of ``amplitude`` applied at ``t_s[0]`` (y(t0) taken as 0).

    The verdict (:class:`Verdict`) comes first: a response is TRACKED when it is inside
    ``settling_threshold`` (of the step) around the reference at the end and has stayed there
    ``hold_s`` [s]; DIVERGED when its error in the last quarter of the window exceeds the step and
    every error before; RELEASED_EARLY when ``ended_early`` (the engagement was cut short) and it
    had not tracked; OFF_REFERENCE when it is flat elsewhere (inside the band around its own final
    value for ``hold_s``, and its trend over the last quarter of the window, at least 2 s, moves it
    by less than a quarter of the band): a steady-state error; else NOT_SETTLED: it did not settle
    within the window, which ``window_end`` names for the sentence ("within the flight", "before
    the next change of the reference"), so a response still creeping toward the reference when the flight ends is
    not reported as an error it would have removed. A window ``interrupted`` by the next change of
    the reference is never judged OFF_REFERENCE (a response can hold still for a while on its way:
    a non-minimum-phase "hold, then go") nor DIVERGED (its dip may still deepen when the next change
    comes). ``verdict_detail`` says why in a sentence.

    The shape figures (:data:`SHAPE_KEYS`: rise, settling, overshoot, undershoot, settling min/max,
    peak) come from python-control's ``step_info`` (as :func:`tools.logs.stepinfo.step_info` computes it) on the normalised response ``y / amplitude``
    against its OWN final value, as MATLAB's ``stepinfo`` does. They are given only when the
    verdict is in :data:`FIGURES_VALID`; otherwise they are None and what ``step_info`` would say
    is kept apart under ``as_if_settled`` (not valid: the window's end is no final value).
    ``final_value`` (normalised: the mean of the last 2 % of the window) and ``steady_state_error``
    are always given. Where the measurement noise (estimated from sample-to-sample differences)
    exceeds a sixth of the band, the response is judged and measured as a centred moving average
    over enough samples to bring it there (``smoothed_samples``; the detail says so).
    """
    t = np.asarray(t_s, float) - float(t_s[0])
    yn = np.asarray(y, float) / amplitude
    ok = np.isfinite(yn)
    t, yn = t[ok], yn[ok]
    if t.size < 3:
        return {"n": int(t.size), "verdict": Verdict.TOO_SHORT.value,
                "verdict_detail": f"{t.size} samples after the step"} | dict.fromkeys(SHAPE_KEYS)
    # final value: mean of the last 2 % of the window (integer PWM dithers the last samples)
    tail = max(1, int(0.02 * t.size))
    yfinal = float(np.mean(yn[-tail:]))
    noise = _noise_sigma(yn)
    band = settling_threshold
    smooth = 1
    if 6.0 * noise > band:
        # a noisy ATTITUDE never stays inside a 2 % band sample by sample: judge (and measure) the
        # response averaged over enough samples to bring the noise to a sixth of the band, and say so
        smooth = min(int(math.ceil((6.0 * noise / band) ** 2)), max(1, t.size // 10))
        ones = np.ones(smooth)
        yn = np.convolve(yn, ones, "same") / np.convolve(np.ones_like(yn), ones, "same")
    verdict, detail = _judge(t, yn, yfinal, band, hold_s, ended_early, window_end, interrupted)
    if smooth > 1:
        detail += (f" (judged on a {smooth}-sample moving average: measurement noise {100 * noise:.2f} % of the "
                   "step, 1 sigma)")
    out: dict[str, Any] = {"n": int(t.size), "verdict": verdict.value, "verdict_detail": detail,
                           "band_pct": 100 * band, "noise_pct": 100 * noise, "smoothed_samples": smooth,
                           "window_s": float(t[-1]), "final_value": yfinal, "steady_state_error": 1.0 - yfinal}
    info: dict[str, float] = dict.fromkeys(SHAPE_KEYS, float("nan"))
    if abs(yfinal) >= 1e-9:
        try:  # python-control's step_info, without its 2 s import (tools.logs.stepinfo)
            raw = step_info(yn, t, yfinal, settling_threshold=band)
        except (IndexError, ValueError):
            # step_info indexes the first crossing of 10 % / 90 % of the final value and fails when a
            # short, runaway response never crosses them: no shape figures, the verdict still stands
            raw = {}
            out["verdict_detail"] += " (no rise in the window: shape figures undefined)"
        for k_out, k_in in (("rise_time_s", "RiseTime"), ("settling_time_s", "SettlingTime"),
                            ("settling_min", "SettlingMin"), ("settling_max", "SettlingMax"),
                            ("overshoot_pct", "Overshoot"), ("undershoot_pct", "Undershoot"),
                            ("peak", "Peak"), ("peak_time_s", "PeakTime")):
            v = raw.get(k_in)
            info[k_out] = float(v) if v is not None and math.isfinite(float(v)) else float("nan")
    if verdict in FIGURES_VALID:
        out.update(info)
        out["figures_against"] = "reference" if verdict is Verdict.TRACKED else "own final value"
    else:
        out.update(dict.fromkeys(SHAPE_KEYS))
        out["as_if_settled"] = info
    return out


def no_step(detail: str = "no step in this segment", verdict: Verdict = Verdict.NO_STEP) -> dict[str, Any]:
    """The step entry of a window without a step of the reference (or, ``Verdict.NOT_FLOWN``, of a
    dry run's step, which the aircraft never answered)."""
    return {"n": 0, "verdict": verdict.value, "verdict_detail": detail} | dict.fromkeys(SHAPE_KEYS)


DRY_RUN_DETAIL = ("a dry run: the companion sent no aileron, so the roll never answered the controller; "
                  "no step figures")


def is_dry_run(c: dict[str, np.ndarray]) -> bool:
    """Whether the control arrays ``c`` are a dry run's (shadow records: nothing was sent)."""
    d = c.get("dry_run")
    return d is not None and bool(np.any(np.asarray(d) == True))  # noqa: E712  (bools, None where absent)


def format_step(m: dict[str, Any] | None) -> str:
    """One line for people: the verdict, then the figures that are valid under it."""
    if not m:
        return "no step info"
    v = m.get("verdict", "")
    fv = m.get("final_value")
    if v == Verdict.TRACKED.value:
        return (f"tracked: rise {_num(m.get('rise_time_s'))} s, settling {_num(m.get('settling_time_s'))} s, "
                f"overshoot {_num(m.get('overshoot_pct'))} %, undershoot {_num(m.get('undershoot_pct'))} %, "
                f"final {_num(fv, '.4f')} of the step" + _smoothed(m))
    if v == Verdict.OFF_REFERENCE.value:
        return (f"{m.get('verdict_detail')}; against that final value: rise {_num(m.get('rise_time_s'))} s, "
                f"settling {_num(m.get('settling_time_s'))} s, undershoot {_num(m.get('undershoot_pct'))} %")
    if v == Verdict.NOT_SETTLED.value:  # the detail starts "did not settle within ..."
        d = str(m.get("verdict_detail", ""))
        d = "DID NOT SETTLE" + d[len(v):] if d.startswith(v) else f"DID NOT SETTLE: {d}"
        return f"{d}; no rise/settling/overshoot figures"
    return f"{v.upper()}: {m.get('verdict_detail', '')}; no rise/settling/overshoot figures"


def _smoothed(m: dict[str, Any]) -> str:
    k = m.get("smoothed_samples") or 1
    return f" ({k}-sample moving average: noise {m.get('noise_pct', 0):.2f} % of the step)" if k > 1 else ""


def _num(v: Any, fmt: str = ".2f") -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{fmt}}"


def control_arrays(flight: Flight) -> dict[str, np.ndarray]:
    """The controller records as arrays (only ticks where the controller stepped)."""
    ctl = flight.topic(topics.CONTROL)
    if ctl is None or len(ctl) == 0:
        return {}
    stepped = ctl["stepped"].astype(bool) if "stepped" in ctl.columns else np.ones(len(ctl), bool)
    return {k: v[stepped] for k, v in ctl.columns.items()} | {"log_time_ns": ctl.log_time_ns[stepped]}


@dataclass(frozen=True)
class Engagement:
    """One engagement: control arrays ``start:stop`` (stepped ticks) and how it ended."""

    index: int
    start: int
    stop: int
    ended_by: str  # "ENGAGED -> FAILSAFE on ATTITUDE_STALE", "... (duration reached)", "end of recording"
    completed: bool  # ended as the run planned it (duration reached), not released early

    def __len__(self) -> int:
        return self.stop - self.start


def mode_changes(flight: Flight) -> list[tuple[int, str, str, str]]:
    """(log time [ns], from, to, event) of every recorded mode change.

    Read from the event's data (:func:`protocol.recording.mode_change`: ``from``, ``event``, ``to``),
    never from its text, which is for people. A recording without that data (one older than the
    data, or not the companion's) has no mode changes here; :func:`engagements` then splits the
    flight by the vehicle's time instead.
    """
    ev = flight.topic(topics.EVENTS)
    if ev is None or "kind" not in ev.columns or "data.to" not in ev.columns:
        return []
    cols = ev.columns
    out: list[tuple[int, str, str, str]] = []
    for i, kind in enumerate(ev["kind"]):
        to = cols["data.to"][i]
        if kind != MODE_EVENT or not isinstance(to, str):
            continue
        frm = cols["data.from"][i] if "data.from" in cols else ""
        evn = cols["data.event"][i] if "data.event" in cols else ""
        out.append((int(ev.log_time_ns[i]), str(frm), str(to), str(evn)))
    return out


def _end_reason(flight: Flight) -> str | None:
    ev = flight.topic(topics.EVENTS)
    if ev is None or "kind" not in ev.columns or "text" not in ev.columns:
        return None
    idx = [i for i, k in enumerate(ev["kind"]) if k == "summary"]
    return str(ev["text"][idx[-1]]) if idx else None


def engagements(flight: Flight, c: dict[str, np.ndarray] | None = None) -> list[Engagement]:
    """The engagements of a flight over its control arrays (:func:`control_arrays`).

    An engagement starts at each recorded mode change into ENGAGED (the first control record at or
    after its log time); without mode events, at a jump in the vehicle's time (``time_boot_ms``) of
    more than ten loop periods. It ends at the next one; its ``ended_by`` is the first mode change
    out of ENGAGED after its last record. It is ``completed`` when that change is the run's stop
    and the run's closing summary says the duration was reached.
    """
    c = control_arrays(flight) if c is None else c
    if not c:
        return []
    lt = np.asarray(c["log_time_ns"], dtype=np.int64)
    n = lt.size
    changes = mode_changes(flight)
    starts = {0}
    into = [t for t, _f, to, _e in changes if to == "ENGAGED"]
    if into:
        starts |= {int(i) for i in np.searchsorted(lt, np.asarray(into, dtype=np.int64), side="left") if 0 < i < n}
    elif "attitude_time_boot_ms" in c and n > 2:
        tb = np.asarray(c["attitude_time_boot_ms"], float)
        d = np.diff(tb)
        med = float(np.nanmedian(d)) if np.isfinite(d).any() else 0.0
        if med > 0:
            starts |= {int(i) + 1 for i in np.nonzero((d > 10 * med) | (d < 0))[0]}
    bounds = sorted(starts) + [n]
    reason = _end_reason(flight)
    out: list[Engagement] = []
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        last = int(lt[b - 1])
        end = next(((f, to, e) for t, f, to, e in changes if t >= last and f == "ENGAGED"), None)
        if end is None:
            ended_by, completed = "end of recording", False
        else:
            ended_by = f"{end[0]} -> {end[1]} on {end[2]}"
            completed = end[1] == "STOPPED" and b == n and reason is not None and "duration" in reason
            if end[1] == "STOPPED" and b == n and reason:
                ended_by += f" ({reason})"
        out.append(Engagement(k, a, b, ended_by, completed))
    return out


def engagement_breaks(c: dict[str, np.ndarray], engs: list[Engagement], keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``c[key]`` for ``keys`` with a NaN row between engagements, so plots break the line there."""
    out: dict[str, np.ndarray] = {}
    for key in keys:
        if key not in c:
            continue
        v = np.asarray(c[key], float)
        parts: list[np.ndarray] = []
        for e in engs:
            if parts:
                parts.append(np.array([np.nan]))
            parts.append(v[e.start:e.stop])
        out[key] = np.concatenate(parts) if parts else v
    return out


def flight_step_metrics(flight: Flight) -> dict[str, Any]:
    """Verdict and step info of a step flight: true roll and augmented output, from the step's onset
    to the end of the engagement in which it happened (a later engagement is another flight)."""
    c = control_arrays(flight)
    if not c:
        return {}
    t, r, y = c["t_s"], c["reference_rad"], c["roll_rad"]
    nz = np.nonzero(np.abs(r) > 0)[0]
    engs = engagements(flight, c)
    if nz.size == 0:
        return {"engagements": len(engs), "true_roll": no_step("the reference never left 0: no step in this flight")}
    if is_dry_run(c):
        return {"engagements": len(engs), "dry_run": True, "true_roll": no_step(DRY_RUN_DETAIL, Verdict.NOT_FLOWN)}
    i0 = int(nz[0])
    eng = next(e for e in engs if e.start <= i0 < e.stop)
    amplitude = float(r[i0])
    sl = slice(i0, eng.stop)
    early = not eng.completed
    # the response to the step starts with the sample at which the reference changed
    out: dict[str, Any] = {
        "step_time_s": float(t[i0]),
        "amplitude_rad": amplitude,
        "engagements": len(engs),
        "engagement": {"index": eng.index, "t_end_s": float(t[eng.stop - 1]), "ended_by": eng.ended_by,
                       "completed": eng.completed},
        "true_roll": step_metrics(t[sl], y[sl], amplitude, ended_early=early),
    }
    aug = c.get("augmented_rad")
    if aug is not None and np.isfinite(aug[sl]).any():
        out["augmented"] = step_metrics(t[sl], aug[sl], amplitude, ended_early=early)
    ail = c.get("aileron_deg")
    if ail is not None:
        out["aileron_max_abs_deg"] = float(np.nanmax(np.abs(ail)))
        sat = c.get("saturated")
        if sat is not None:
            dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
            out["aileron_saturated_s"] = float(np.sum(sat.astype(bool)) * dt)
    return out


PERIOD_ERROR_BINS_US = [0, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, math.inf]
"""Bin edges [us] of the |period error| histogram."""


def percentiles(v: np.ndarray, qs: tuple[float, ...] = (50.0, 99.0)) -> dict[str, float]:
    """``{"p50": ..., "p99": ..., "max": ..., "mean": ..., "n": ...}`` of the finite values of ``v``
    (numpy's linear interpolation): the one percentile routine of the log tools."""
    x = np.asarray(v, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0}
    out: dict[str, float] = {"n": int(x.size)}
    for q, val in zip(qs, np.percentile(x, qs), strict=True):
        out[f"p{q:g}"] = float(val)
    out["max"] = float(x.max())
    out["mean"] = float(x.mean())
    return out


def percentiles_us(v_ns: np.ndarray) -> dict[str, Any]:
    """:func:`percentiles` of times [ns] in microseconds: ``n``, ``p50_us``, ``p99_us``, ``max_us``, ``mean_us``."""
    p = percentiles(v_ns)
    return {"n": p["n"]} | {f"{k}_us": v / 1e3 for k, v in p.items() if k != "n"}


# -- timing -------------------------------------------------------------------------------------
def timing_summary(ctl: Topic, clock: str | None, rate_hz: float | None) -> dict[str, Any]:
    """Loop timing from every control record (held ticks included): the one timing summary of the
    log tools (``tools analyze`` reports it, ``tools sitl`` summarises it).

    ``period_error`` (|tick start - deadline|, histogram over :data:`PERIOD_ERROR_BINS_US`) is
    ``{"n": 0, "not_applicable": why}`` in lockstep, where ticks follow the plant and have no deadline.
    """
    n = len(ctl)
    stepped = ctl["stepped"].astype(bool) if "stepped" in ctl.columns else np.ones(n, bool)
    out: dict[str, Any] = {"ticks": n, "controller_steps": int(stepped.sum()), "held_ticks": int(n - stepped.sum())}
    pe = ctl.columns.get("period_error_ns")
    pe = np.asarray(pe, float) if pe is not None else np.full(n, np.nan)
    fin = np.isfinite(pe)
    if fin.any():
        ape = np.abs(pe[fin])
        counts, _ = np.histogram(ape / 1e3, bins=np.array(PERIOD_ERROR_BINS_US, float))
        out["period_error"] = {
            **percentiles_us(ape),
            "signed_mean_us": float(pe[fin].mean() / 1e3),
            "histogram": {"edges_us": PERIOD_ERROR_BINS_US, "counts": counts.tolist()},
        }
        if rate_hz:
            period_ns = 1e9 / rate_hz
            out["period_error"]["late_over_10pct_of_period"] = int(np.sum(ape > 0.1 * period_ns))
    else:
        why = ("lockstep: ticks follow the plant's ATTITUDE, there are no deadlines"
               if clock == "lockstep" else "no period error recorded")
        out["period_error"] = {"n": 0, "not_applicable": why}
    lat = ctl.columns.get("latency_ns")
    if lat is not None:
        lv = np.asarray(lat, float)[stepped]
        out["latency"] = percentiles_us(lv)
        if np.isfinite(lv).any():
            counts, edges = np.histogram(lv[np.isfinite(lv)] / 1e3, bins=20)
            out["latency"]["histogram"] = {"edges_us": edges.tolist(), "counts": counts.tolist()}
    md = ctl.columns.get("missed_deadlines")
    if md is not None and np.isfinite(md).any():
        out["missed_deadlines"] = int(np.nanmax(md))
    lt = ctl.log_time_ns
    if n > 1:
        out["tick_interval_wall"] = percentiles_us(np.diff(lt).astype(float))
        wall_s = (int(lt[-1]) - int(lt[0])) / 1e9
        out["wall_s"] = wall_s
        if "t_s" in ctl.columns and np.isfinite(ctl["t_s"]).all():
            sim_s = float(ctl["t_s"][-1] - ctl["t_s"][0])
            out["loop_time_s"] = sim_s
            if wall_s > 0:
                out["loop_time_per_wall_s"] = sim_s / wall_s
    return out
