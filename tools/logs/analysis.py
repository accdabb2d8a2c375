"""What a recorded flight did, per engagement and reference segment, and how the loop ran (compute only).

:func:`analyze_flight` reads a file and returns an :class:`Analysis`: the :class:`FlightReport`
(dataclasses; :meth:`FlightReport.to_dict` is its JSON form) and the :class:`FlightSeries` the
figures are drawn from. Per reference segment (split where the reference changes shape or level,
within each engagement: a failsafe between two is no part of any step): the verdict and step info
of the TRUE roll angle (what ATTITUDE said: the control record's ``roll_rad``) and, where the
controller has one, of its augmented output; tracking error; aileron use and saturation; then loop
timing, message rates, sequence-number losses per link and rejected input. What a file cannot tell
(an imported tlog has no controller records) is listed under ``unknown`` instead of being guessed.
The Markdown lives in ``tools.logs.markdown``, the figures in ``tools.logs._figures``, the command
line in ``tools.logs.analyze``.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from protocol import topics
from tools.logs._frames import parse_header
from tools.logs._mcapio import IMPORT_METADATA, check_indexed
from tools.logs._progress import ProgressFn
from tools.logs._segments import Segment, SegmentKind, segment_reference
from tools.logs.columns import Flight, Topic, read_columns
from tools.logs.legs import Plant, attach_limits, legs_of, plant_from_config, recorded_preview_s
from tools.logs.metrics import (
    DRY_RUN_DETAIL,
    PERIOD_ERROR_BINS_US,
    Engagement,
    Verdict,
    control_arrays,
    engagement_breaks,
    engagements,
    is_dry_run,
    mode_changes,
    no_step,
    step_metrics,
    timing_summary,
)

__all__ = [
    "PERIOD_ERROR_BINS_US",
    "IMPORT_METADATA",
    "SegmentReport",
    "EngagementReport",
    "FileReport",
    "FlightReport",
    "FlightSeries",
    "Analysis",
    "analyze_flight",
    "analyze_columns",
    "segment_report",
    "link_report",
    "rejected_report",
    "recording_report",
    "shadow_report",
]



def _plan_points(cfg: dict[str, Any]) -> dict[str, int]:
    """``{"plan_points": N}``: how many points the flown plan has (``companion --reference-file``); empty
    without a plan."""
    plan = cfg.get("reference_plan")
    return {"plan_points": len(plan.get("time_s") or [])} if isinstance(plan, dict) else {}

def _drop_none(d: dict[str, Any], keep: tuple[str, ...] = ()) -> dict[str, Any]:
    return {k: v for k, v in d.items() if v is not None or k in keep}


@dataclass
class SegmentReport:
    """One reference segment of one engagement: levels [deg], step verdict and info, tracking, aileron."""

    index: int
    kind: str
    start_tick: int
    samples: int
    t_start_s: float
    t_end_s: float
    step: dict[str, Any]
    tracking_true_roll: dict[str, float]
    aileron: dict[str, Any]
    engagement: int | None = None
    level_deg: float | None = None
    from_level_deg: float | None = None
    tracking_augmented: dict[str, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        return _drop_none(asdict(self))


@dataclass
class EngagementReport:
    """One engagement: loop time span [s], controller steps, how it ended."""

    index: int
    t_start_s: float
    t_end_s: float
    controller_steps: int
    ended_by: str
    completed: bool


@dataclass
class FileReport:
    path: str
    messages: int
    topics: int
    start_ns: int
    end_ns: int
    wall_duration_s: float
    source: str  # "companion", "tlog import" or "unknown"
    imported_from: dict[str, str] | None = None


@dataclass
class FlightReport:
    """Everything ``tools analyze`` reports about a flight; :meth:`to_dict` is the JSON form."""

    file: FileReport
    config: dict[str, Any] | None
    unknown: list[str] = field(default_factory=list)
    segments: list[SegmentReport] | None = None
    legs: list[dict[str, Any]] | None = None  # every change of the reference as its own step (tools.logs.legs)
    plant: dict[str, Any] | None = None  # the plant the limits are against, and whether it is known
    engagements: list[EngagementReport] | None = None
    tracking_true_roll: dict[str, float] | None = None
    tracking_augmented: dict[str, float] | None = None
    augmented_note: str | None = None
    aileron: dict[str, Any] | None = None
    true_roll: dict[str, Any] | None = None  # files without controller records: what ATTITUDE said
    override_pwm: dict[str, Any] | None = None
    timing: dict[str, Any] | None = None
    links: list[dict[str, Any]] = field(default_factory=list)
    messages: dict[str, dict[str, Any]] = field(default_factory=dict)
    rejected: dict[str, Any] = field(default_factory=dict)
    recording: dict[str, Any] = field(default_factory=dict)
    events: dict[str, Any] = field(default_factory=dict)
    shadow: dict[str, Any] | None = None  # a dry run: the shadow aileron against the servo

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: absent figures left out (config kept as null), NaN/inf as null."""
        d = _drop_none({k: getattr(self, k) for k in self.__dataclass_fields__}, keep=("config",))
        d["file"] = _drop_none(asdict(self.file))
        if self.segments is not None:
            d["segments"] = [s.to_dict() for s in self.segments]
        if self.engagements is not None:
            d["engagements"] = [asdict(e) for e in self.engagements]
        return _clean(d)


@dataclass
class FlightSeries:
    """What the figures draw: arrays against ``t_s`` [s] (NaN rows break lines between engagements)."""

    t_s: np.ndarray | None = None
    t_label: str | None = None
    reference_deg: np.ndarray | None = None
    roll_deg: np.ndarray | None = None
    augmented_deg: np.ndarray | None = None
    aileron_deg: np.ndarray | None = None
    saturated: np.ndarray | None = None
    aileron_pwm_t_s: np.ndarray | None = None  # files without controller records: the override sent
    aileron_pwm: np.ndarray | None = None
    bounds_s: list[float] = field(default_factory=list)  # reference segment boundaries
    legs: list[dict[str, Any]] = field(default_factory=list)  # the legs, marked on the roll figure
    engaged_at_s: list[float] = field(default_factory=list)  # re-engagements
    timing_us: dict[str, np.ndarray] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The mapping the figure functions take (``_bounds``, ``_engaged_at``, ``_timing_us`` for the extras)."""
        d = {k: getattr(self, k) for k in ("t_s", "t_label", "reference_deg", "roll_deg", "augmented_deg",
                                           "aileron_deg", "saturated", "aileron_pwm_t_s", "aileron_pwm")}
        d = _drop_none(d)
        d["_bounds"] = self.bounds_s
        d["_engaged_at"] = self.engaged_at_s
        if self.legs:
            d["_legs"] = self.legs
        if self.timing_us:
            d["_timing_us"] = self.timing_us
        return d


@dataclass
class Analysis:
    report: FlightReport
    series: FlightSeries


_FALLBACK_DECODE = [
    topics.rx_topic("ATTITUDE"),
    topics.rx_topic("PARAM_VALUE"),
    topics.rx_topic("SERVO_OUTPUT_RAW"),
    topics.rx_topic("HEARTBEAT"),
    topics.tx_topic("RC_CHANNELS_OVERRIDE"),
]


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


def segment_report(c: dict[str, np.ndarray], seg: Segment, index: int, limit_rad: float | None,
                   engagement: Engagement | None = None, last_of_engagement: bool = False) -> SegmentReport:
    """One segment's figures from the control arrays ``c`` (stepped ticks only).

    A step segment that closes an engagement which did not complete is judged as released early
    when it had not tracked (see :func:`tools.logs.metrics.step_metrics`); any other segment's step
    entry says there is no step in it.
    """
    t = np.asarray(c["t_s"], float)
    sl = slice(seg.start, seg.stop)
    tt = t[sl]
    r = np.asarray(c["reference_rad"], float)[sl]
    y = np.asarray(c["roll_rad"], float)[sl]
    aug_all = c.get("augmented_rad")
    aug = np.asarray(aug_all, float)[sl] if aug_all is not None else None
    has_aug = aug is not None and bool(np.isfinite(aug).any())
    if (seg.kind is SegmentKind.STEP and seg.level_rad is not None and seg.from_level_rad is not None
            and seg.level_rad != seg.from_level_rad):
        amp = float(seg.level_rad - seg.from_level_rad)
        early = last_of_engagement and engagement is not None and not engagement.completed
        end = "within the flight" if last_of_engagement else "before the next change of the reference"
        step: dict[str, Any] = {"amplitude_deg": math.degrees(amp)}
        if is_dry_run(c):
            step["true_roll"] = no_step(DRY_RUN_DETAIL, Verdict.NOT_FLOWN)
        else:
            cut = not last_of_engagement
            step["true_roll"] = step_metrics(tt, y - seg.from_level_rad, amp, ended_early=early, window_end=end,
                                             interrupted=cut)
            if aug is not None and has_aug:
                step["augmented"] = step_metrics(tt, aug - seg.from_level_rad, amp, ended_early=early, window_end=end,
                                                 interrupted=cut)
    else:
        step = {"true_roll": no_step(f"no step in this segment ({seg.kind.value})")}
    return SegmentReport(
        index=index,
        kind=seg.kind.value,
        start_tick=int(c["tick"][seg.start]) if "tick" in c else seg.start,
        samples=len(seg),
        t_start_s=float(tt[0]),
        t_end_s=float(tt[-1]),
        step=step,
        tracking_true_roll=_tracking(r, y),
        aileron=_aileron(c, sl, _dt_s(t), limit_rad),
        engagement=engagement.index if engagement is not None else None,
        level_deg=math.degrees(seg.level_rad) if seg.level_rad is not None else None,
        from_level_deg=math.degrees(seg.from_level_rad) if seg.from_level_rad is not None else None,
        tracking_augmented=_tracking(r, aug) if aug is not None and has_aug else None,
    )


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
    frames_ok = counter("data.link.frames_ok")
    pairs = {
        "ticks": (counter("data.pilot.ticks"), len(ctl) if ctl is not None else 0),
        "attitude": (counter("data.pilot.attitude_rx"), len(att) if att is not None else 0),
        "rx_frames": (None if frames_ok is None else frames_ok + (counter("data.link.unknown_id") or 0),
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
        "engagements": sum(1 for _t, _f, to, _e in mode_changes(flight) if to == "ENGAGED"),
        "failsafes": kinds.count("failsafe"),
    }
    i = _last_summary_event(ev)
    if i is not None:
        out["end_reason"] = texts[i]
    warn = [t for k, t in zip(kinds, texts, strict=True) if k in ("warning", "error")]
    if warn:
        out["warnings"] = warn[:20]
    return out


# -- the report ---------------------------------------------------------------------------------
_SERIES_KEYS = ("t_s", "reference_rad", "roll_rad", "augmented_rad", "aileron_rad", "saturated")


def _series_from_control(c: dict[str, np.ndarray]) -> FlightSeries:
    def deg(k: str) -> np.ndarray | None:
        return np.degrees(np.asarray(c[k], float)) if k in c else None

    return FlightSeries(
        t_s=np.asarray(c["t_s"], float), reference_deg=deg("reference_rad"), roll_deg=deg("roll_rad"),
        augmented_deg=deg("augmented_rad"), aileron_deg=deg("aileron_rad"),
        saturated=np.nan_to_num(np.asarray(c["saturated"], float)).astype(bool) if "saturated" in c else None)


def _without_control(flight: Flight, report: FlightReport) -> FlightSeries:
    """What an imported tlog (or any file without controller records) still says."""
    series = FlightSeries()
    att = flight.topic(topics.rx_topic("ATTITUDE"))
    if att is not None and len(att) and "roll" in att.columns:
        tb = np.asarray(att["time_boot_ms"], float) / 1e3 if "time_boot_ms" in att.columns else (att.log_time_ns - att.log_time_ns[0]) / 1e9
        roll = np.asarray(att["roll"], float)
        series = FlightSeries(t_s=tb - tb[0], roll_deg=np.degrees(roll), t_label="vehicle time since the first ATTITUDE [s]")
        fin = roll[np.isfinite(roll)]
        if fin.size:
            report.true_roll = {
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
    if ov is not None and len(ov) and key in ov.columns and series.t_s is not None and att is not None:
        pwm = np.asarray(ov[key], float)
        active = (pwm > 0) & (pwm < 65534)
        if active.any():
            t0 = att.log_time_ns[0]
            report.override_pwm = {"channel": ch, "frames": int(active.sum()), "min": int(pwm[active].min()),
                                   "max": int(pwm[active].max())}
            series.aileron_pwm_t_s = (ov.log_time_ns[active] - t0) / 1e9
            series.aileron_pwm = pwm[active]
    return series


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


def analyze_columns(flight: Flight, plant: Plant | None = None) -> Analysis:
    """The report of a flight already in columns, and the series the figures are drawn from.

    ``plant`` is the plant that was flown, for each leg's limit; None: not known (the recording
    names only the controller's design model), and no leg is put beside a limit.
    """
    cfg = flight.config
    imported = flight.metadata.get(IMPORT_METADATA)
    n_msgs = sum(len(t) for t in flight.topics.values())
    t_first = min((int(t.log_time_ns[0]) for t in flight.topics.values() if len(t)), default=0)
    t_last = max((int(t.log_time_ns[-1]) for t in flight.topics.values() if len(t)), default=0)
    report = FlightReport(
        file=FileReport(path=flight.path, messages=n_msgs, topics=len(flight.topics), start_ns=t_first, end_ns=t_last,
                        wall_duration_s=(t_last - t_first) / 1e9,
                        source="tlog import" if imported is not None else ("companion" if cfg else "unknown"),
                        imported_from=dict(imported) if imported is not None else None),
        config={k: cfg.get(k) for k in ("controller", "model", "params", "rate_hz", "clock", "reference", "amplitude_rad",
                                        "reference_start_s", "bank_limit_rad", "aileron_limit_rad", "duration_s",
                                        "preview_s", "dry_run")}
        | _plan_points(cfg)
        if cfg else None,
    )
    ctl = flight.topic(topics.CONTROL)
    c = control_arrays(flight)
    limit = cfg.get("aileron_limit_rad") if cfg else None
    bounds: list[float] = []
    if c and "reference_rad" in c and "roll_rad" in c and len(c["t_s"]):
        engs = engagements(flight, c)
        r_all = np.asarray(c["reference_rad"], float)
        report.segments = []
        bounds_eng: list[float] = []
        for e in engs:
            # each engagement on its own: a failsafe between two is no part of any step
            segs = [replace(s, start=s.start + e.start, stop=s.stop + e.start)
                    for s in segment_reference(r_all[e.start:e.stop])]
            for j, sg in enumerate(segs):
                report.segments.append(segment_report(c, sg, len(report.segments), limit, e, j == len(segs) - 1))
            bounds += [float(c["t_s"][sg.start]) for sg in segs[1:]]
            if e.index > 0:
                bounds_eng.append(float(c["t_s"][e.start]))
        report.legs = legs_of(c, engs, recorded_preview_s(cfg))
        pl = plant if plant is not None else plant_from_config(cfg)
        attach_limits(report.legs, pl)
        report.plant = {"model": pl.model, "gain_scale": pl.gain_scale, "known": pl.known} if pl else None
        report.engagements = [EngagementReport(e.index, float(c["t_s"][e.start]), float(c["t_s"][e.stop - 1]), len(e),
                                               e.ended_by, e.completed) for e in engs]
        whole = Segment(SegmentKind.VARYING, 0, len(c["t_s"]))
        report.tracking_true_roll = _tracking(c["reference_rad"], c["roll_rad"])
        aug = c.get("augmented_rad")
        if aug is not None and np.isfinite(np.asarray(aug, float)).any():
            report.tracking_augmented = _tracking(c["reference_rad"], aug)
            report.augmented_note = ("the augmented output is the compensator's own signal (roll + its "
                                     "augmentation), not the aircraft's roll angle")
        report.aileron = _aileron(c, slice(whole.start, whole.stop), _dt_s(np.asarray(c["t_s"], float)), limit)
        series = _series_from_control(engagement_breaks(c, engs, _SERIES_KEYS))
        series.engaged_at_s = bounds_eng
    else:
        report.unknown.append("reference, tracking error and step info: no companion/control records "
                              "(the reference flown is not in the file)")
        report.unknown.append("commanded aileron [rad] and saturation: no controller records")
        series = _without_control(flight, report)
    if ctl is not None and len(ctl):
        report.timing = timing_summary(ctl, cfg.get("clock") if cfg else None, cfg.get("rate_hz") if cfg else None)
    else:
        report.unknown.append("loop timing (period error, missed deadlines, sense-to-send latency): "
                              "no controller records")
    report.links = link_report(flight)
    if not report.links:
        report.unknown.append("sequence-number losses: no raw frames in the file")
    report.messages = _rates(flight)
    report.rejected = rejected_report(flight)
    report.recording = recording_report(flight)
    if imported is not None:
        report.unknown.append("rejected input: a tlog holds only frames, not what a parser refused")
        report.unknown.append("direction of each frame was inferred from its source system "
                              f"(tx: sysids {imported.get('tx_sysids', '?')})")
    if not cfg:
        report.unknown.append("controller and run configuration: no companion.config metadata")
    report.events = _events(flight)
    report.shadow = shadow_report(flight)
    series.bounds_s = bounds
    series.legs = report.legs or []
    if ctl is not None and len(ctl):
        st = ctl["stepped"].astype(bool) if "stepped" in ctl.columns else np.ones(len(ctl), bool)
        if "period_error_ns" in ctl.columns:
            series.timing_us["|period error|"] = np.abs(np.asarray(ctl["period_error_ns"], float)) / 1e3
        if "latency_ns" in ctl.columns:
            series.timing_us["sense-to-send latency"] = np.asarray(ctl["latency_ns"], float)[st] / 1e3
        if len(ctl) > 1:
            series.timing_us["tick interval (wall clock)"] = np.diff(ctl.log_time_ns).astype(float) / 1e3
    return Analysis(report, series)


def analyze_flight(path: str, progress: ProgressFn | None = None, plant: Plant | None = None) -> Analysis:
    """Read and analyse ``path``: the report and the figure series (see :func:`analyze_columns`).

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
    return analyze_columns(flight, plant)
