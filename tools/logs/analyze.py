"""``python -m tools analyze FLIGHT.mcap``: what a recorded flight did, per reference segment, and how the loop ran.

The report (a JSON-able dict, :func:`analyze_flight`) holds, per reference segment (split where the
reference changes shape or level), step info of the TRUE roll angle (what ATTITUDE said: the control
record's ``roll_rad``) and, where the controller has one, of its augmented output; tracking error;
aileron use and saturation; then loop timing, message rates, sequence-number losses per link and
rejected input. What a file cannot tell (an imported tlog has no controller records) is listed
under ``unknown`` instead of being guessed. Plotting lives in ``tools.logs._figures``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections import Counter
from typing import Any

import numpy as np

from protocol import topics
from tools.logs._frames import parse_header
from tools.logs._mcapio import IMPORT_METADATA, LogInputError, check_indexed
from tools.logs._progress import Progress, ProgressFn
from tools.logs._segments import Segment, SegmentKind, segment_reference
from tools.logs.columns import DamagedFileError, Flight, Topic, read_columns
from tools.logs.metrics import control_arrays, step_metrics

__all__ = [
    "PERIOD_ERROR_BINS_US",
    "IMPORT_METADATA",
    "analyze_flight",
    "analyze_columns",
    "segment_report",
    "link_report",
    "timing_report",
    "rejected_report",
    "recording_report",
    "shadow_report",
    "format_markdown",
    "write_report",
    "build_parser",
    "main",
]

PERIOD_ERROR_BINS_US = [0, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, math.inf]
"""Bin edges [us] of the |period error| histogram in the report."""

_FALLBACK_DECODE = [
    topics.rx_topic("ATTITUDE"),
    topics.rx_topic("PARAM_VALUE"),
    topics.rx_topic("SERVO_OUTPUT_RAW"),
    topics.rx_topic("HEARTBEAT"),
    topics.tx_topic("RC_CHANNELS_OVERRIDE"),
]


# -- small numeric helpers ----------------------------------------------------------------------
def _pcts_us(v_ns: np.ndarray) -> dict[str, Any]:
    v = np.asarray(v_ns, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0}
    return {
        "n": int(v.size),
        "p50_us": float(np.percentile(v, 50) / 1e3),
        "p99_us": float(np.percentile(v, 99) / 1e3),
        "max_us": float(v.max() / 1e3),
        "mean_us": float(v.mean() / 1e3),
    }


def _dt_s(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


def _clean(o: Any) -> Any:
    """JSON-ready: NaN/inf -> None, numpy scalars -> Python, tuples -> lists."""
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return [_clean(v) for v in o.tolist()]
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


# -- segments -----------------------------------------------------------------------------------
def _tracking(r: np.ndarray, y: np.ndarray) -> dict[str, float]:
    e = np.asarray(r, float) - np.asarray(y, float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {}
    return {"rms_deg": float(np.degrees(np.sqrt(np.mean(e**2)))), "max_abs_deg": float(np.degrees(np.max(np.abs(e))))}


def _aileron(c: dict[str, np.ndarray], sl: slice, dt: float, limit_rad: float | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    a = c.get("aileron_rad")
    if a is None:
        return out
    a = np.asarray(a[sl], float)
    fin = a[np.isfinite(a)]
    if fin.size:
        out["max_abs_deg"] = float(np.degrees(np.max(np.abs(fin))))
        out["rms_deg"] = float(np.degrees(np.sqrt(np.mean(fin**2))))
        out["travel_deg"] = float(np.degrees(np.sum(np.abs(np.diff(fin))))) if fin.size > 1 else 0.0
    sat = c.get("saturated")
    if sat is not None:
        s = np.asarray(sat[sl]).astype(bool)
        out["saturated_ticks"] = int(s.sum())
        out["saturated_s"] = float(s.sum() * dt)
        out["saturated_fraction"] = float(s.mean()) if s.size else 0.0
    pwm = c.get("aileron_pwm")
    if pwm is not None and np.isfinite(pwm[sl]).any():
        out["pwm_min"] = int(np.nanmin(pwm[sl]))
        out["pwm_max"] = int(np.nanmax(pwm[sl]))
    if limit_rad:
        out["limit_deg"] = float(math.degrees(limit_rad))
    return out


def segment_report(c: dict[str, np.ndarray], seg: Segment, index: int, limit_rad: float | None) -> dict[str, Any]:
    """One segment's figures from the control arrays ``c`` (stepped ticks only)."""
    t = np.asarray(c["t_s"], float)
    sl = slice(seg.start, seg.stop)
    tt = t[sl]
    r = np.asarray(c["reference_rad"], float)[sl]
    y = np.asarray(c["roll_rad"], float)[sl]
    out: dict[str, Any] = {
        "index": index,
        "kind": seg.kind.value,
        "start_tick": int(c["tick"][seg.start]) if "tick" in c else seg.start,
        "samples": len(seg),
        "t_start_s": float(tt[0]),
        "t_end_s": float(tt[-1]),
    }
    if seg.level_rad is not None:
        out["level_deg"] = math.degrees(seg.level_rad)
    if seg.from_level_rad is not None:
        out["from_level_deg"] = math.degrees(seg.from_level_rad)
    aug_all = c.get("augmented_rad")
    aug = np.asarray(aug_all, float)[sl] if aug_all is not None else None
    has_aug = aug is not None and bool(np.isfinite(aug).any())
    if seg.kind is SegmentKind.STEP and seg.from_level_rad is not None and seg.level_rad != seg.from_level_rad:
        amp = float(seg.level_rad - seg.from_level_rad)
        step: dict[str, Any] = {
            "amplitude_deg": math.degrees(amp),
            "true_roll": step_metrics(tt, y - seg.from_level_rad, amp),
        }
        if has_aug:
            step["augmented"] = step_metrics(tt, aug - seg.from_level_rad, amp)
        out["step"] = step
    out["tracking_true_roll"] = _tracking(r, y)
    if has_aug:
        out["tracking_augmented"] = _tracking(r, aug)
    out["aileron"] = _aileron(c, sl, _dt_s(t), limit_rad)
    return out


# -- timing -------------------------------------------------------------------------------------
def timing_report(ctl: Topic, clock: str | None, rate_hz: float | None) -> dict[str, Any]:
    """Loop timing from every control record (held ticks included)."""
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
            **_pcts_us(ape),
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
        out["latency"] = _pcts_us(lv)
        if np.isfinite(lv).any():
            counts, edges = np.histogram(lv[np.isfinite(lv)] / 1e3, bins=20)
            out["latency"]["histogram"] = {"edges_us": edges.tolist(), "counts": counts.tolist()}
    md = ctl.columns.get("missed_deadlines")
    if md is not None and np.isfinite(md).any():
        out["missed_deadlines"] = int(np.nanmax(md))
    lt = ctl.log_time_ns
    if n > 1:
        out["tick_interval_wall"] = _pcts_us(np.diff(lt).astype(float))
        wall_s = (int(lt[-1]) - int(lt[0])) / 1e9
        out["wall_s"] = wall_s
        if "t_s" in ctl.columns and np.isfinite(ctl["t_s"]).all():
            sim_s = float(ctl["t_s"][-1] - ctl["t_s"][0])
            out["loop_time_s"] = sim_s
            if wall_s > 0:
                out["loop_time_per_wall_s"] = sim_s / wall_s
    return out


# -- links --------------------------------------------------------------------------------------
def link_report(flight: Flight) -> list[dict[str, Any]]:
    """Frames, bytes, rates and sequence-number gaps per (direction, sysid, compid) from the raw frames.

    A gap of k in a sender's sequence (mod 256) counts k - 1 lost frames; an equal sequence number
    counts as a duplicate. Frames that could not be framed at all are not here (see rejected input).
    """
    out: list[dict[str, Any]] = []
    for direction, name in (("rx", topics.RAW_RX), ("tx", topics.RAW_TX)):
        tp = flight.topic(name)
        if tp is None or len(tp) == 0:
            continue
        groups: dict[tuple[int, int], list[int]] = {}
        nbytes: dict[tuple[int, int], int] = {}
        unparsed = 0
        for i, raw in enumerate(tp.raw):
            h = parse_header(raw)
            if h is None:
                unparsed += 1
                continue
            key = (h.sysid, h.compid)
            groups.setdefault(key, []).append(i)
            nbytes[key] = nbytes.get(key, 0) + len(raw)
        for (sysid, compid), idx in sorted(groups.items()):
            ii = np.asarray(idx)
            seq = np.array([tp.raw[i][4] if tp.raw[i][0] == 0xFD else tp.raw[i][2] for i in idx], dtype=np.int64)
            d = np.diff(seq) % 256
            lost = int(np.sum(d[d > 1] - 1))
            dups = int(np.sum(d == 0))
            lt = tp.log_time_ns[ii]
            span_s = (int(lt[-1]) - int(lt[0])) / 1e9 if ii.size > 1 else 0.0
            frames = int(ii.size)
            out.append({
                "direction": direction,
                "sysid": sysid,
                "compid": compid,
                "frames": frames,
                "bytes": nbytes[(sysid, compid)],
                "rate_hz": (frames - 1) / span_s if span_s > 0 else None,
                "bytes_per_s": nbytes[(sysid, compid)] / span_s if span_s > 0 else None,
                "lost": lost,
                "duplicates": dups,
                "loss_pct": 100.0 * lost / (frames + lost) if frames + lost else 0.0,
            })
        if unparsed:
            out.append({"direction": direction, "sysid": None, "compid": None, "frames": unparsed,
                        "note": "frames whose header is not MAVLink"})
    return out


def _rates(flight: Flight) -> dict[str, dict[str, Any]]:
    """Per topic: count, rate on the wall clock (log time) and, for messages that carry the vehicle's
    own time, rate on that clock (in lockstep the two differ by the speed-up)."""
    out: dict[str, dict[str, Any]] = {}
    for name in sorted(flight.topics):
        tp = flight.topics[name]
        n = len(tp)
        span = (int(tp.log_time_ns[-1]) - int(tp.log_time_ns[0])) / 1e9 if n > 1 else 0.0
        row: dict[str, Any] = {"count": n, "rate_hz": (n - 1) / span if span > 0 else None}
        has_vt = tp.publish_time_ns != tp.log_time_ns  # (time_boot_ms 0 is recorded as the log time)
        nv = int(has_vt.sum())
        if name.startswith(topics.RX_PREFIX) and nv > 1 and nv >= 0.9 * n:
            pt = tp.publish_time_ns[has_vt]
            vspan = (int(pt.max()) - int(pt.min())) / 1e9
            row["rate_hz_vehicle_time"] = (nv - 1) / vspan if vspan > 0 else None
        out[name] = row
    return out


# -- rejected input -----------------------------------------------------------------------------
def _last_summary_event(ev: Topic | None) -> int | None:
    if ev is None or "kind" not in ev.columns:
        return None
    idx = [i for i, k in enumerate(ev["kind"]) if k == "summary"]
    return idx[-1] if idx else None


def rejected_report(flight: Flight) -> dict[str, Any]:
    """Rejected and malformed input: the recorded rejects by reason, UNKNOWN_<id> messages, and the
    companion's own link counters from its closing summary event."""
    out: dict[str, Any] = {}
    rej = flight.topic(topics.REJECTED_RX)
    out["recorded"] = len(rej) if rej is not None else 0
    if rej is not None and "reason" in rej.columns:
        out["by_reason"] = dict(Counter(str(x) for x in rej["reason"]))
    unknown = {name[len(topics.RX_PREFIX):]: len(tp) for name, tp in flight.topics.items()
               if name.startswith(topics.RX_PREFIX + "UNKNOWN_")}
    out["unknown_messages"] = unknown
    ev = flight.topic(topics.EVENTS)
    i = _last_summary_event(ev)
    if ev is not None and i is not None:
        link = {k[len("data.link."):]: ev[k][i] for k in ev.columns if k.startswith("data.link.")}
        out["link_counters"] = {k: (int(v) if isinstance(v, (int, float, np.floating)) and np.isfinite(v) else None)
                                for k, v in link.items()}
    else:
        out["link_counters"] = None
    return out


def recording_report(flight: Flight) -> dict[str, Any]:
    """Whether the file holds everything the companion counted: ticks, received and sent frames.

    The companion's closing summary event carries its own counters; the file's counts are compared
    with them. Missing control ticks, or gaps in our own (consecutively numbered) sent frames, can
    only be records the recorder dropped, not link losses.
    """
    out: dict[str, Any] = {}
    ctl = flight.topic(topics.CONTROL)
    if ctl is not None and "tick" in ctl.columns and len(ctl):
        ticks = np.unique(ctl["tick"][np.isfinite(ctl["tick"])])
        out["control_records"] = len(ctl)
        out["ticks_missing_between_records"] = int(ticks[-1] - ticks[0] + 1 - ticks.size) if ticks.size else 0
    ev = flight.topic(topics.EVENTS)
    i = _last_summary_event(ev)

    def counter(key: str) -> int | None:
        if ev is None or i is None or key not in ev.columns:
            return None
        v = ev[key][i]
        return int(v) if isinstance(v, (int, float, np.floating)) and np.isfinite(v) else None

    raw_rx, raw_tx = flight.topic(topics.RAW_RX), flight.topic(topics.RAW_TX)
    att = flight.topic(topics.rx_topic("ATTITUDE"))
    pairs = {
        "ticks": (counter("data.pilot.ticks"), len(ctl) if ctl is not None else 0),
        "attitude": (counter("data.pilot.attitude_rx"), len(att) if att is not None else 0),
        "rx_frames": (None if counter("data.link.frames_ok") is None else
                      counter("data.link.frames_ok") + (counter("data.link.unknown_id") or 0),
                      len(raw_rx) if raw_rx is not None else 0),
        "tx_frames": (counter("data.link.frames_out"), len(raw_tx) if raw_tx is not None else 0),
    }
    missing: dict[str, int] = {}
    for name, (counted, recorded) in pairs.items():
        if counted is None:
            continue
        out[f"{name}_counted_by_companion"] = counted
        out[f"{name}_recorded"] = recorded
        if counted > recorded:
            missing[name] = counted - recorded
    if out.get("ticks_missing_between_records"):
        missing.setdefault("ticks", out["ticks_missing_between_records"])
    out["missing"] = missing
    out["complete"] = not missing if i is not None else None
    return out


def _events(flight: Flight) -> dict[str, Any]:
    ev = flight.topic(topics.EVENTS)
    if ev is None or "kind" not in ev.columns:
        return {}
    kinds = [str(k) for k in ev["kind"]]
    texts = [str(t) for t in ev["text"]] if "text" in ev.columns else [""] * len(kinds)
    out: dict[str, Any] = {
        "by_kind": dict(Counter(kinds)),
        "engagements": sum(1 for k, t in zip(kinds, texts, strict=True) if k == "mode" and t.split(" on ")[0].endswith("-> ENGAGED")),
        "failsafes": kinds.count("failsafe"),
    }
    i = _last_summary_event(ev)
    if i is not None:
        out["end_reason"] = texts[i]
    warn = [t for k, t in zip(kinds, texts, strict=True) if k in ("warning", "error")]
    if warn:
        out["warnings"] = warn[:20]
    return out


def shadow_report(flight: Flight) -> dict[str, Any] | None:
    """A dry run's shadow aileron against what the servo actually did (None: not a dry run).

    For each SERVO_OUTPUT_RAW sample, the shadow command is the newest dry-run control record at or
    before it (host receive/send times, ``log_time``); the servo is the aileron's output, taken to be
    SERVO<n> for the roll channel RC<n> the companion configured (recorded in its ``config`` event;
    1 when absent). Error = servo - shadow [us]; degrees use the aileron limit over the channel's
    larger half-span, so they are indicative where MIN/TRIM/MAX are asymmetric.
    """
    ctl = flight.topic(topics.CONTROL)
    if ctl is None or "dry_run" not in ctl.columns or "aileron_pwm" not in ctl.columns:
        return None
    dry = np.asarray(ctl["dry_run"]) == True  # noqa: E712  (a column of bools, None where absent)
    if not dry.any():
        return None
    t_sh = ctl.log_time_ns[dry]
    pwm_sh = np.asarray(ctl["aileron_pwm"], float)[dry]
    ch, rc_min, rc_trim, rc_max = 1, None, None, None
    ev = flight.topic(topics.EVENTS)
    if ev is not None and "data.roll_channel" in ev.columns:
        vals = [(c, lo, tr, hi) for c, lo, tr, hi in zip(ev["data.roll_channel"], ev.columns.get("data.min_pwm", []),
                                                         ev.columns.get("data.trim_pwm", []), ev.columns.get("data.max_pwm", []),
                                                         strict=False)
                if c is not None and np.isfinite(float(c))]
        if vals:
            ch, rc_min, rc_trim, rc_max = (int(float(v)) for v in vals[-1])
    out: dict[str, Any] = {"shadow_ticks": int(dry.sum()), "servo": f"SERVO{ch}", "roll_channel": ch}
    sv = flight.topic(topics.rx_topic("SERVO_OUTPUT_RAW"))
    key = f"servo{ch}_raw"
    if sv is None or key not in sv.columns or not len(sv):
        out["verdict"] = "no SERVO_OUTPUT_RAW in the file: nothing to compare the shadow with"
        return out
    t_sv = sv.log_time_ns
    servo = np.asarray(sv[key], float)
    idx = np.searchsorted(t_sh, t_sv, side="right") - 1
    ok = (idx >= 0) & (t_sv <= t_sh[-1]) & np.isfinite(servo) & (servo > 0)
    if not ok.any():
        out["verdict"] = "no servo sample inside the shadow's time span"
        return out
    shadow = pwm_sh[idx[ok]]
    err = servo[ok] - shadow
    out.update({
        "samples": int(ok.sum()),
        "error_rms_us": float(np.sqrt(np.mean(err**2))),
        "error_max_abs_us": float(np.max(np.abs(err))),
        "error_mean_us": float(np.mean(err)),
        "servo_range_us": [float(servo[ok].min()), float(servo[ok].max())],
        "shadow_range_us": [float(shadow.min()), float(shadow.max())],
    })
    if np.std(shadow) > 0 and np.std(servo[ok]) > 0:
        out["correlation"] = float(np.corrcoef(shadow, servo[ok])[0, 1])
    cfg = flight.config
    limit = cfg.get("aileron_limit_rad") if cfg else None
    if limit and rc_min is not None and rc_max is not None and rc_trim is not None:
        deg_per_us = math.degrees(limit) / max(rc_max - rc_trim, rc_trim - rc_min)
        out["error_rms_deg"] = out["error_rms_us"] * deg_per_us
        out["error_max_abs_deg"] = out["error_max_abs_us"] * deg_per_us
    corr = out.get("correlation")
    if corr is None:
        out["verdict"] = "the shadow or the servo did not move: no correlation to judge"
    elif corr < 0:
        out["verdict"] = f"shadow and servo move in opposite directions (correlation {corr:.2f}): check RCn_REVERSED"
    else:
        out["verdict"] = f"shadow and servo move together (correlation {corr:.2f})"
    return out


# -- the report ---------------------------------------------------------------------------------
def _series_from_control(c: dict[str, np.ndarray]) -> dict[str, Any]:
    s: dict[str, Any] = {"t_s": np.asarray(c["t_s"], float)}
    for k, kd in (("reference_rad", "reference_deg"), ("roll_rad", "roll_deg"), ("augmented_rad", "augmented_deg")):
        if k in c:
            s[kd] = np.degrees(np.asarray(c[k], float))
    if "aileron_rad" in c:
        s["aileron_deg"] = np.degrees(np.asarray(c["aileron_rad"], float))
    if "saturated" in c:
        s["saturated"] = np.asarray(c["saturated"]).astype(bool)
    return s


def _without_control(flight: Flight, report: dict[str, Any]) -> dict[str, Any]:
    """What an imported tlog (or any file without controller records) still says."""
    series: dict[str, Any] = {}
    att = flight.topic(topics.rx_topic("ATTITUDE"))
    if att is not None and len(att) and "roll" in att.columns:
        tb = np.asarray(att["time_boot_ms"], float) / 1e3 if "time_boot_ms" in att.columns else (att.log_time_ns - att.log_time_ns[0]) / 1e9
        roll = np.asarray(att["roll"], float)
        series = {"t_s": tb - tb[0], "roll_deg": np.degrees(roll), "t_label": "vehicle time since the first ATTITUDE [s]"}
        fin = roll[np.isfinite(roll)]
        if fin.size:
            report["true_roll"] = {
                "samples": int(roll.size),
                "min_deg": float(np.degrees(fin.min())),
                "max_deg": float(np.degrees(fin.max())),
                "final_deg": float(np.degrees(fin[-1])),
            }
    ov = flight.topic(topics.tx_topic("RC_CHANNELS_OVERRIDE"))
    ch = 1  # the aileron's RC channel: RCMAP_ROLL when the recording holds it
    pv = flight.topic(topics.rx_topic("PARAM_VALUE"))
    if pv is not None and "param_id" in pv.columns:
        vals = [float(v) for n, v in zip(pv["param_id"], pv["param_value"], strict=True) if str(n).rstrip("\x00") == "RCMAP_ROLL"]
        if vals and 1 <= int(vals[-1]) <= 18:
            ch = int(vals[-1])
    key = f"chan{ch}_raw"
    if ov is not None and len(ov) and key in ov.columns and series:
        pwm = np.asarray(ov[key], float)
        active = (pwm > 0) & (pwm < 65534)
        if active.any():
            t0 = att.log_time_ns[0]
            report["override_pwm"] = {"channel": ch, "frames": int(active.sum()), "min": int(pwm[active].min()),
                                      "max": int(pwm[active].max())}
            series["aileron_pwm_t_s"] = (ov.log_time_ns[active] - t0) / 1e9
            series["aileron_pwm"] = pwm[active]
    return series


def analyze_columns(flight: Flight) -> tuple[dict[str, Any], dict[str, Any]]:
    """The report of a flight already in columns, and the series the figures are drawn from."""
    cfg = flight.config
    imported = flight.metadata.get(IMPORT_METADATA)
    n_msgs = sum(len(t) for t in flight.topics.values())
    t_first = min((int(t.log_time_ns[0]) for t in flight.topics.values() if len(t)), default=0)
    t_last = max((int(t.log_time_ns[-1]) for t in flight.topics.values() if len(t)), default=0)
    report: dict[str, Any] = {
        "file": {
            "path": flight.path,
            "messages": n_msgs,
            "topics": len(flight.topics),
            "start_ns": t_first,
            "end_ns": t_last,
            "wall_duration_s": (t_last - t_first) / 1e9,
            "source": "tlog import" if imported is not None else ("companion" if cfg else "unknown"),
        },
        "config": {k: cfg.get(k) for k in ("controller", "model", "params", "rate_hz", "clock", "reference",
                                           "amplitude_rad", "reference_start_s", "aileron_limit_rad", "duration_s")} if cfg else None,
        "unknown": [],
    }
    if imported is not None:
        report["file"]["imported_from"] = dict(imported)
    ctl = flight.topic(topics.CONTROL)
    c = control_arrays(flight)
    limit = cfg.get("aileron_limit_rad") if cfg else None
    series: dict[str, Any] = {}
    bounds: list[float] = []
    if c and "reference_rad" in c and "roll_rad" in c and len(c["t_s"]):
        segs = segment_reference(np.asarray(c["reference_rad"], float))
        report["segments"] = [segment_report(c, s, i, limit) for i, s in enumerate(segs)]
        whole = Segment(SegmentKind.VARYING, 0, len(c["t_s"]))
        report["tracking_true_roll"] = _tracking(c["reference_rad"], c["roll_rad"])
        aug = c.get("augmented_rad")
        if aug is not None and np.isfinite(np.asarray(aug, float)).any():
            report["tracking_augmented"] = _tracking(c["reference_rad"], aug)
            report["augmented_note"] = ("the augmented output is the compensator's own signal (roll + its "
                                        "augmentation), not the aircraft's roll angle")
        report["aileron"] = _aileron(c, slice(whole.start, whole.stop), _dt_s(np.asarray(c["t_s"], float)), limit)
        series = _series_from_control(c)
        bounds = [float(c["t_s"][s.start]) for s in segs[1:]]
    else:
        report["unknown"].append("reference, tracking error and step info: no companion/control records "
                                 "(the reference flown is not in the file)")
        report["unknown"].append("commanded aileron [rad] and saturation: no controller records")
        series = _without_control(flight, report)
    if ctl is not None and len(ctl):
        report["timing"] = timing_report(ctl, cfg.get("clock") if cfg else None, cfg.get("rate_hz") if cfg else None)
    else:
        report["unknown"].append("loop timing (period error, missed deadlines, sense-to-send latency): "
                                 "no controller records")
    report["links"] = link_report(flight)
    if not report["links"]:
        report["unknown"].append("sequence-number losses: no raw frames in the file")
    report["messages"] = _rates(flight)
    report["rejected"] = rejected_report(flight)
    report["recording"] = recording_report(flight)
    if imported is not None:
        report["unknown"].append("rejected input: a tlog holds only frames, not what a parser refused")
        report["unknown"].append("direction of each frame was inferred from its source system "
                                 f"(tx: sysids {imported.get('tx_sysids', '?')})")
    if not cfg:
        report["unknown"].append("controller and run configuration: no companion.config metadata")
    report["events"] = _events(flight)
    shadow = shadow_report(flight)
    if shadow is not None:
        report["shadow"] = shadow
    series["_bounds"] = bounds
    if ctl is not None and len(ctl):
        st = ctl["stepped"].astype(bool) if "stepped" in ctl.columns else np.ones(len(ctl), bool)
        timing_us: dict[str, np.ndarray] = {}
        if "period_error_ns" in ctl.columns:
            timing_us["|period error|"] = np.abs(np.asarray(ctl["period_error_ns"], float)) / 1e3
        if "latency_ns" in ctl.columns:
            timing_us["sense-to-send latency"] = np.asarray(ctl["latency_ns"], float)[st] / 1e3
        if len(ctl) > 1:
            timing_us["tick interval (wall clock)"] = np.diff(ctl.log_time_ns).astype(float) / 1e3
        series["_timing_us"] = timing_us
    return _clean(report), series


def analyze_flight(path: str, progress: ProgressFn | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read and analyse ``path``; return the report and the figure series (see :func:`analyze_columns`).

    Raises
    ------
    LogInputError
        Not a readable MCAP file.
    DamagedFileError
        The file was not finished (no summary) or a chunk is corrupt: run ``recover`` first.
    """
    summary = check_indexed(path)
    present = {ch.topic for ch in summary.channels.values()}
    decode = [topics.CONTROL, topics.EVENTS, topics.REJECTED_RX, topics.rx_topic("SERVO_OUTPUT_RAW")]
    if topics.CONTROL not in present:
        decode += _FALLBACK_DECODE
    flight = read_columns(path, decode=decode, progress=progress)
    return analyze_columns(flight)


# -- output -------------------------------------------------------------------------------------
def _f(v: Any, fmt: str = ".2f", unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:{fmt}}{unit}"


def _step_cells(m: dict[str, Any] | None) -> str:
    if not m or m.get("rise_time_s") is None:
        fv = (m or {}).get("final_value")
        return f"n/a | n/a | n/a | n/a | {_f(fv, '.4f')}"
    return (f"{_f(m.get('rise_time_s'))} | {_f(m.get('settling_time_s'))} | {_f(m.get('overshoot_pct'))} | "
            f"{_f(m.get('undershoot_pct'))} | {_f(m.get('final_value'), '.4f')}")


def format_markdown(report: dict[str, Any], figures: list[str] | None = None) -> str:
    """A short Markdown summary of ``report``."""
    f = report["file"]
    cfg = report.get("config") or {}
    L: list[str] = [f"# Flight analysis: {os.path.basename(f['path'])}", ""]
    if cfg:
        amp = cfg.get("amplitude_rad")
        L.append(f"{cfg.get('controller')} on {cfg.get('model')}, {cfg.get('clock')} at {_f(cfg.get('rate_hz'), 'g')} Hz, "
                 f"reference {cfg.get('reference')} {_f(math.degrees(amp) if amp is not None else None, 'g')} deg; "
                 f"{f['messages']} messages over {f['wall_duration_s']:.1f} s wall ({f['source']}).")
    else:
        L.append(f"{f['messages']} messages over {f['wall_duration_s']:.1f} s wall ({f['source']}).")
    L.append("")
    segs = report.get("segments")
    if segs:
        L += ["## Reference segments (TRUE roll = what ATTITUDE said)", "",
              "| # | kind | t [s] | level [deg] | signal | rise [s] | settling [s] | overshoot [%] | undershoot [%] | final (of step) | RMS error [deg] | max error [deg] | aileron max [deg] | saturated [s] |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for s in segs:
            lvl = _f(s.get("level_deg"), ".2f") if "level_deg" in s else "-"
            if "from_level_deg" in s:
                lvl = f"{_f(s['from_level_deg'], '.2f')} -> {lvl}"
            ail = s.get("aileron", {})
            base = f"| {s['index']} | {s['kind']} | {s['t_start_s']:.2f}-{s['t_end_s']:.2f} | {lvl} |"
            tr = s.get("tracking_true_roll", {})
            st = s.get("step") or {}
            L.append(f"{base} true roll | {_step_cells(st.get('true_roll')) if st else 'n/a | n/a | n/a | n/a | n/a'} | "
                     f"{_f(tr.get('rms_deg'))} | {_f(tr.get('max_abs_deg'))} | {_f(ail.get('max_abs_deg'))} | {_f(ail.get('saturated_s'))} |")
            if "tracking_augmented" in s:
                ta = s["tracking_augmented"]
                L.append(f"| | | | | augmented | {_step_cells(st.get('augmented')) if st else 'n/a | n/a | n/a | n/a | n/a'} | "
                         f"{_f(ta.get('rms_deg'))} | {_f(ta.get('max_abs_deg'))} | | |")
        L.append("")
        if report.get("augmented_note"):
            L += [f"Note: {report['augmented_note']}.", ""]
    if report.get("true_roll"):
        tr = report["true_roll"]
        L += [f"True roll (ATTITUDE): {tr['samples']} samples, {tr['min_deg']:.2f} .. {tr['max_deg']:.2f} deg, "
              f"final {tr['final_deg']:.2f} deg.", ""]
    a = report.get("aileron")
    if a:
        L += [f"Aileron: max |{_f(a.get('max_abs_deg'))}| deg (limit {_f(a.get('limit_deg'))}), RMS {_f(a.get('rms_deg'))} deg, "
              f"travel {_f(a.get('travel_deg'), '.1f')} deg, saturated {_f(a.get('saturated_s'))} s "
              f"({_f(100 * a['saturated_fraction'] if a.get('saturated_fraction') is not None else None, '.1f')} %), "
              f"PWM {a.get('pwm_min', 'n/a')}..{a.get('pwm_max', 'n/a')}.", ""]
    tm = report.get("timing")
    if tm:
        L += ["## Loop timing", ""]
        L.append(f"- {tm['ticks']} ticks, {tm['controller_steps']} controller steps, {tm['held_ticks']} held")
        pe = tm.get("period_error", {})
        if pe.get("n"):
            L.append(f"- |period error| p50 {pe['p50_us']:.1f} us, p99 {pe['p99_us']:.1f} us, max {pe['max_us']:.1f} us")
            h = pe["histogram"]
            cells = ", ".join(f"{h['edges_us'][i]}-{h['edges_us'][i + 1] if h['edges_us'][i + 1] is not None else 'inf'}: {n}"
                              for i, n in enumerate(h["counts"]) if n)
            L.append(f"- period error histogram [us]: {cells}")
        else:
            L.append(f"- period error: {pe.get('not_applicable', 'n/a')}")
        if "missed_deadlines" in tm:
            L.append(f"- missed deadlines: {tm['missed_deadlines']}")
        lat = tm.get("latency", {})
        if lat.get("n"):
            L.append(f"- sense-to-send latency p50 {lat['p50_us']:.1f} us, p99 {lat['p99_us']:.1f} us, max {lat['max_us']:.1f} us")
        if tm.get("loop_time_per_wall_s"):
            L.append(f"- {tm['loop_time_s']:.1f} s of loop time in {tm['wall_s']:.2f} s wall ({tm['loop_time_per_wall_s']:.1f}x)")
        L.append("")
    links = report.get("links") or []
    if links:
        L += ["## Links (from the raw frames; gaps = sequence numbers never seen: lost on the link, or not recorded)", "",
              "| dir | sysid | compid | frames | rate [Hz] | gaps | duplicates | gaps [%] |",
              "|---|---|---|---|---|---|---|---|"]
        for k in links:
            L.append(f"| {k['direction']} | {k.get('sysid')} | {k.get('compid')} | {k['frames']} | {_f(k.get('rate_hz'), '.1f')} | "
                     f"{k.get('lost', 'n/a')} | {k.get('duplicates', 'n/a')} | {_f(k.get('loss_pct'), '.3f')} |")
        L.append("")
    msgs = report.get("messages") or {}
    mav = {k: v for k, v in msgs.items() if k.startswith(("mavlink/rx/", "mavlink/tx/")) and not k.startswith("mavlink/raw/")}
    if mav:
        L += ["## Messages", "", "| topic | count | rate [Hz] (wall clock) | rate [Hz] (vehicle time) |", "|---|---|---|---|"]
        for k, v in mav.items():
            L.append(f"| `{k}` | {v['count']} | {_f(v.get('rate_hz'), '.2f')} | {_f(v.get('rate_hz_vehicle_time'), '.2f')} |")
        L.append("")
    rj = report.get("rejected") or {}
    L += ["## Rejected input", ""]
    L.append(f"- recorded rejects: {rj.get('recorded', 0)}" + (f" by reason {rj['by_reason']}" if rj.get("by_reason") else ""))
    if rj.get("unknown_messages"):
        L.append(f"- unknown message ids: {rj['unknown_messages']}")
    if rj.get("link_counters"):
        lc = rj["link_counters"]
        L.append("- companion's link counters: " + ", ".join(f"{k} {v}" for k, v in lc.items()
                                                              if k in ("frames_ok", "rejected", "bad_data", "bad_crc", "bad_signature", "unknown_id", "partial_dropped")))
    L.append("")
    rc = report.get("recording") or {}
    if rc.get("complete") is True:
        L += ["Recording: complete (every tick, frame and ATTITUDE the companion counted is in the file).", ""]
    elif rc.get("complete") is False:
        parts = [f"{v} {k.replace('_', ' ')}" for k, v in rc["missing"].items()]
        L += [f"Recording: INCOMPLETE, missing {', '.join(parts)} that the companion counted (the recorder dropped "
              "them; gaps in our own sent frames' sequence numbers are such drops, not link losses).", ""]
    sh = report.get("shadow")
    if sh:
        L += ["## Dry run: shadow aileron against the servo", ""]
        L.append(f"- {sh['shadow_ticks']} shadow ticks (nothing was sent); compared with {sh['servo']} "
                 f"(roll channel RC{sh['roll_channel']}) at {sh.get('samples', 0)} servo samples")
        if sh.get("samples"):
            L.append(f"- servo - shadow: RMS {_f(sh['error_rms_us'], '.1f')} us ({_f(sh.get('error_rms_deg'))} deg), "
                     f"max |{_f(sh['error_max_abs_us'], '.0f')}| us ({_f(sh.get('error_max_abs_deg'))} deg), "
                     f"mean {_f(sh['error_mean_us'], '.1f')} us")
            L.append(f"- servo {sh['servo_range_us'][0]:.0f}..{sh['servo_range_us'][1]:.0f} us, shadow "
                     f"{sh['shadow_range_us'][0]:.0f}..{sh['shadow_range_us'][1]:.0f} us")
        L += [f"- verdict: {sh['verdict']}", ""]
    ev = report.get("events") or {}
    if ev:
        L += [f"Events: {ev.get('by_kind')}; engagements {ev.get('engagements')}, failsafes {ev.get('failsafes')}"
              + (f"; ended: {ev['end_reason']}" if ev.get("end_reason") else "") + ".", ""]
    if report.get("unknown"):
        L += ["## Not known from this file", ""] + [f"- {u}" for u in report["unknown"]] + [""]
    if figures:
        L += ["## Figures", ""] + [f"![{os.path.basename(p)}]({os.path.basename(p)})" for p in figures] + [""]
    return "\n".join(L)


def write_report(report: dict[str, Any], series: dict[str, Any], out_dir: str) -> list[str]:
    """Write roll.png, aileron.png, timing.png, analysis.json and summary.md into ``out_dir``; return the paths."""
    from tools.logs import _figures

    os.makedirs(out_dir, exist_ok=True)
    figs: list[str] = []
    cfg = report.get("config") or {}
    title = f"{cfg.get('controller', '?')} on {cfg.get('model', '?')}" if cfg else os.path.basename(report["file"]["path"])
    bounds = series.get("_bounds", [])
    if "t_s" in series:
        figs.append(_figures.plot_roll(os.path.join(out_dir, "roll.png"), series, bounds, title))
        if "aileron_deg" in series:
            figs.append(_figures.plot_aileron(os.path.join(out_dir, "aileron.png"), series,
                                              (report.get("aileron") or {}).get("limit_deg"), bounds, title))
        elif "aileron_pwm" in series:
            s2 = {"t_s": series["aileron_pwm_t_s"], "aileron_pwm": series["aileron_pwm"], "t_label": series.get("t_label", ""),
                  "pwm_label": "aileron PWM sent (RC_CHANNELS_OVERRIDE)"}
            figs.append(_figures.plot_aileron(os.path.join(out_dir, "aileron.png"), s2, None, [], title))
    if series.get("_timing_us"):
        p = _figures.plot_timing(os.path.join(out_dir, "timing.png"), series["_timing_us"], title)
        if p:
            figs.append(p)
    jpath = os.path.join(out_dir, "analysis.json")
    with open(jpath, "w") as fh:
        json.dump(report, fh, indent=2, allow_nan=False)
    mpath = os.path.join(out_dir, "summary.md")
    with open(mpath, "w") as fh:
        fh.write(format_markdown(report, figs))
    return [*figs, jpath, mpath]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools analyze",
        description="Analyse a recorded flight (MCAP from the companion, or a tlog imported with 'tools tlog import'). "
        "Per reference segment (split where the reference changes shape or level): step info of the TRUE roll "
        "angle (ATTITUDE) and, where the controller has one, of its augmented output; tracking error RMS/max; "
        "aileron use and saturation time. Then loop timing (period error histogram, p50/p99/max, missed "
        "deadlines, sense-to-send latency), message rates, sequence-number losses per link (sysid, compid) "
        "from the raw frames, and rejected or malformed input. Prints a Markdown summary (or JSON with --json).",
        epilog="A file whose writer was killed has no index: analyze refuses it; run 'python -m tools recover "
        "CRASHED.mcap FIXED.mcap' first. Exit status: 0 done, 2 unreadable or damaged input.",
    )
    p.add_argument("flight", metavar="FLIGHT.mcap", help="the recorded flight")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="also write roll.png, aileron.png, timing.png, analysis.json and summary.md into DIR")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = None if args.quiet else Progress("analyze: reading")
    try:
        report, series = analyze_flight(args.flight, progress=prog)
    except (LogInputError, DamagedFileError) as exc:
        if prog is not None:
            prog.close()
        print(f"analyze: error: {exc}", file=sys.stderr)
        return 2
    if prog is not None:
        prog.close()
    files: list[str] = []
    if args.out:
        try:
            files = write_report(report, series, args.out)
        except OSError as exc:
            print(f"analyze: error: --out {args.out}: {exc.strerror or exc}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(format_markdown(report, [p for p in files if p.endswith(".png")]))
        if files:
            print("files: " + ", ".join(files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
