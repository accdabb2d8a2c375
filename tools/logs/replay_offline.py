"""A recorded flight replayed offline through a rebuilt controller (``python -m tools replay --offline``).

The controller is rebuilt from the file's ``companion.config`` metadata exactly as the companion
builds it (``companion.pilot.Pilot``), reset as the companion resets it at each engagement
(``reset(u0)`` with ``u0`` from the last SERVO_OUTPUT_RAW of the autopilot before the engagement,
else 0), and stepped with the recorded (reference, true roll) of every tick on which the companion
stepped it. Its commands (aileron [rad], and the PWM through the RC mapping read from the
recording's PARAM_VALUE messages) must equal the recorded ones exactly; the first divergence is
reported. Overrides of the parameters rebuild a changed controller instead, to see where it would
have differed. No I/O but reading the file: the live sender is :mod:`tools.logs.replay_live`.
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.airspeed import scaled_step
from protocol import ids, topics
from protocol.errors import ConfigError
from protocol.pwm import RcChannelMap
from tools.logs._progress import ProgressFn
from tools.logs.columns import Flight, read_columns
from tools.logs.errors import LogInputError
from tools.logs.metrics import mode_changes

__all__ = [
    "COMPARED_COMMANDS",
    "Divergence",
    "Engagement",
    "OfflineResult",
    "rc_map_from_flight",
    "engagements_from_flight",
    "replay_offline",
    "format_offline",
]

COMPARED_COMMANDS = ("aileron_rad", "aileron_pwm")
"""The recorded commands an offline replay must reproduce exactly (they decide the exit status)."""

_ALSO_COMPARED = ("aileron_unsat_rad", "augmented_rad", "error_rad")
_MAV_AUTOPILOT_INVALID = 8
_MAV_TYPE_GCS = 6


@dataclass(frozen=True)
class Divergence:
    """The first tick at which a replayed value differs from the recorded one."""

    tick: int
    t_s: float
    field: str
    recorded: float | int | None
    replayed: float | int | None
    inputs: dict[str, float]


@dataclass(frozen=True)
class Engagement:
    """One engagement: when it happened [ns, log time], the RC mapping then in force (read in the
    configuration before it) and the aileron the controller was reset to."""

    log_time_ns: int
    u0_rad: float
    servo_pwm: int | None  # the roll channel's SERVO_OUTPUT_RAW value u0 came from, None if none
    roll_channel: int = 1
    rc: RcChannelMap = field(default_factory=RcChannelMap)
    resumed: bool = False  # automatic, after a link failsafe: the controller went on as it stopped, no reset


@dataclass
class OfflineResult:
    controller: str
    model: str
    rate_hz: float
    params: dict[str, float]
    overrides: dict[str, float]
    roll_channel: int
    rc: dict[str, Any]
    engagements: list[Engagement]
    steps: int = 0
    equal: bool = True
    first_divergence: Divergence | None = None
    mismatched_ticks: dict[str, int] = field(default_factory=dict)  # field -> ticks that differ
    first_mismatch: dict[str, Divergence] = field(default_factory=dict)
    describe_matches_metadata: bool | None = None  # rebuilt controller's describe() vs companion.controller
    attitude_checked: int = 0  # control records whose roll was found in the rx ATTITUDE stream
    attitude_mismatches: int = 0
    tick_gaps: int = 0  # tick numbers missing from the control records (a recorder that dropped records)
    first_missing_tick: int | None = None
    diverged_only_after_missing: bool = False  # every command before the first missing tick was equal
    protected_ticks: int = 0  # ticks on which the envelope released: the release went out, not the command
    control_records: int = 0
    messages_read: int = 0


def _target_system(flight: Flight, cfg: dict[str, Any]) -> int | None:
    if cfg.get("target_sysid") is not None:
        return int(cfg["target_sysid"])
    hb = flight.topic(topics.rx_topic("HEARTBEAT"))
    if hb is None or "autopilot" not in hb.columns:
        return None
    for ap, ty, src in zip(hb["autopilot"], hb["type"], hb["_header.srcSystem"], strict=True):
        if int(ap) != _MAV_AUTOPILOT_INVALID and int(ty) != _MAV_TYPE_GCS:
            return int(src)
    return None


def _from_target(topic: Any, sysid: int | None) -> np.ndarray:
    if sysid is None or "_header.srcSystem" not in topic.columns:
        return np.ones(len(topic), bool)
    return np.asarray(topic["_header.srcSystem"]) == sysid


def rc_map_from_flight(flight: Flight, sysid: int | None, before_ns: int | None) -> tuple[int, RcChannelMap, dict[str, float]]:
    """RCMAP_ROLL and the roll channel's RC<n>_MIN/TRIM/MAX/REVERSED from the recorded PARAM_VALUE messages.

    As the companion's handshake does: values from the autopilot, the last one of each name received
    before ``before_ns`` (the end of configuration) wins; integers by truncation.

    Raises
    ------
    LogInputError
        The parameters are not in the recording.
    """
    pv = flight.topic(topics.rx_topic("PARAM_VALUE"))
    if pv is None or "param_id" not in pv.columns:
        raise LogInputError(f"{flight.path}: no PARAM_VALUE messages recorded: the RC mapping (RCMAP_ROLL, RC<n>_MIN/TRIM/MAX) is unknown")
    ok = _from_target(pv, sysid)
    if before_ns is not None:
        ok &= pv.log_time_ns <= before_ns
    params: dict[str, float] = {}
    for use, name, value in zip(ok, pv["param_id"], pv["param_value"], strict=True):
        if use:
            params[str(name).split("\x00", 1)[0]] = float(value)
    if "RCMAP_ROLL" not in params:
        raise LogInputError(f"{flight.path}: RCMAP_ROLL not among the recorded PARAM_VALUE messages")
    ch = int(params["RCMAP_ROLL"])
    need = [f"RC{ch}_{s}" for s in ("MIN", "TRIM", "MAX", "REVERSED")]
    missing = [n for n in need if n not in params]
    if missing:
        raise LogInputError(f"{flight.path}: {', '.join(missing)} not among the recorded PARAM_VALUE messages")
    rc = RcChannelMap(min_pwm=int(params[need[0]]), trim_pwm=int(params[need[1]]), max_pwm=int(params[need[2]]),
                      reversed=bool(int(params[need[3]])))
    return ch, rc, {n: params[n] for n in ["RCMAP_ROLL", *need]}


def engagements_from_flight(flight: Flight, sysid: int | None, limit_rad: float) -> list[Engagement]:
    """Each engagement's time, RC mapping and reset value, as ``companion.pilot.Pilot`` has them.

    The engagement time is the log time of its mode event (data ``to`` ENGAGED), written after the
    pilot handled every frame received before it. The RC mapping is the one read in the last
    configuration before it (the companion configures afresh when an autopilot comes back): the
    PARAM_VALUE messages up to the mode event with data ``event`` CONFIGURED before the engagement. The reset value
    comes from the autopilot's last SERVO_OUTPUT_RAW before the engagement (0 when there is none,
    or the roll channel is above 8). An automatic re-engagement after a link failsafe (its event's
    ``values.automatic``) resumes the controller instead of resetting it. Without mode events, one
    engagement just before the first control record is assumed.

    Raises
    ------
    LogInputError
        The RC parameters are not in the recording.
    """
    changes = mode_changes(flight)
    configured = [t for t, _f, _to, ev in changes if ev == "CONFIGURED"]
    times = [t for t, _f, to, _ev in changes if to == "ENGAGED"]
    if not times:
        ctl = flight.topic(topics.CONTROL)
        if ctl is None or len(ctl) == 0:
            return []
        times = [int(ctl.log_time_ns[0]) - 1]
    so = flight.topic(topics.rx_topic("SERVO_OUTPUT_RAW"))
    automatic = _automatic_engagements(flight)
    out: list[Engagement] = []
    for t in times:
        before = [c for c in configured if c <= t]
        ch, rc, _params = rc_map_from_flight(flight, sysid, before[-1] if before else t)
        key = f"servo{ch}_raw"
        u0, pwm = 0.0, None
        if so is not None and key in so.columns and 1 <= ch <= 8:
            ok = _from_target(so, sysid) & (so.log_time_ns <= t)
            idx = np.nonzero(ok)[0]
            if idx.size:
                pwm = int(so[key][idx[-1]])
                u0 = rc.norm_from_pwm(pwm) * limit_rad
        out.append(Engagement(t, u0, pwm, ch, rc, resumed=t in automatic))
    return out


def _automatic_engagements(flight: Flight) -> set[int]:
    """Log times [ns] of the mode events that engaged automatically after a link failsafe."""
    ev = flight.topic(topics.EVENTS)
    if ev is None or "data.values.automatic" not in ev.columns or "data.to" not in ev.columns:
        return set()
    auto, to = ev.columns["data.values.automatic"], ev.columns["data.to"]
    return {int(ev.log_time_ns[i]) for i in range(len(ev))
            if to[i] == "ENGAGED" and isinstance(auto[i], bool | np.bool_) and bool(auto[i])}


def _same(a: Any, b: Any) -> bool:
    """Exact equality, with None/NaN (not recorded) equal to None/NaN."""
    an = a is None or (isinstance(a, float) and math.isnan(a))
    bn = b is None or (isinstance(b, float) and math.isnan(b))
    if an or bn:
        return an and bn
    return a == b


def _same_tree(a: Any, b: Any) -> bool:
    """:func:`_same` through nested dicts and lists (a description read back from JSON): ``==`` on
    containers would take two NaN read back separately for different values."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_tree(v, b[k]) for k, v in a.items())
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_tree(x, y) for x, y in zip(a, b, strict=True))
    return _same(a, b)


def _jsonable_describe(d: dict[str, Any]) -> Any:
    def default(o: Any) -> Any:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError(type(o).__name__)

    return json.loads(json.dumps(d, default=default))


def _attitude_index(flight: Flight, sysid: int | None) -> dict[int, float]:
    att = flight.topic(topics.rx_topic("ATTITUDE"))
    if att is None or "roll" not in att.columns:
        return {}
    ok = _from_target(att, sysid)
    return {int(tb): float(r) for use, tb, r in zip(ok, att["time_boot_ms"], att["roll"], strict=True) if use}


def _reference_fn(cfg: dict[str, Any]) -> Callable[[float], float]:
    """The flight's reference at a time since the engagement [rad], from its recorded configuration
    (its plan, or its shape), by the function the pilot flew it with."""
    from companion.references import ReferencePlan, reference_function

    rp = cfg.get("reference_plan")
    plan = None
    if isinstance(rp, dict):
        try:
            plan = ReferencePlan(tuple(float(v) for v in rp["time_s"]), tuple(float(v) for v in rp["roll_rad"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise LogInputError(f"companion.config's reference_plan is malformed ({exc})") from exc
    return reference_function(str(cfg.get("reference", "step")), float(cfg["amplitude_rad"]),
                              float(cfg.get("reference_start_s", 1.0)), float(cfg["bank_limit_rad"]), plan)


def replay_offline(
    path: str,
    overrides: dict[str, float] | None = None,
    *,
    check_attitude: bool = True,
    progress: ProgressFn | None = None,
) -> OfflineResult:
    """Replay the companion's controller over ``path`` and compare every command with the recording.

    Parameters
    ----------
    path
        A flight recorded by the companion.
    overrides
        Controller parameters to change (``{"kp": 0.3}``); the rest come from the recording.
    check_attitude
        Also check each control record's roll against the received ATTITUDE of the same
        ``time_boot_ms`` (the controller's input is what came over the link).

    Raises
    ------
    LogInputError
        Not a companion recording, or one without what a replay needs (configuration, RC mapping).
    DamagedFileError
        The file was not finished or is corrupt: recover it first.
    ConfigError
        A parameter override the controller does not accept.
    """
    overrides = dict(overrides or {})
    decode = [topics.CONTROL, topics.EVENTS, topics.rx_topic("HEARTBEAT"), topics.rx_topic("SERVO_OUTPUT_RAW"),
              topics.rx_topic("PARAM_VALUE")]
    if check_attitude:
        decode.append(topics.rx_topic("ATTITUDE"))
    flight = read_columns(path, decode=decode, topic_filter=decode, progress=progress)
    cfg = flight.config
    if not cfg:
        raise LogInputError(f"{path}: no companion.config metadata: not a companion recording "
                            "(an imported tlog has no controller to replay)")
    for key in ("controller", "model", "params", "rate_hz", "aileron_limit_rad"):
        if key not in cfg:
            raise LogInputError(f"{path}: companion.config has no {key!r}")
    ctl = flight.topic(topics.CONTROL)
    if ctl is None or len(ctl) == 0:
        raise LogInputError(f"{path}: no companion/control records: nothing to replay")
    try:
        from companion.controller import ControllerKind, ControllerSpec, build_controller
    except ImportError as exc:  # pragma: no cover - depends on the build
        raise LogInputError(f"cannot rebuild controller {cfg['controller']!r}: the companion's controllers are "
                            f"not available in this build ({exc})") from exc

    # the parameters the flight built its controller with (older recordings: the --param overrides)
    params = dict(cfg.get("controller_params", cfg["params"]))
    params.update(overrides)
    try:
        kind = ControllerKind(cfg["controller"])
    except ValueError as exc:
        raise LogInputError(f"{path}: recorded controller {cfg['controller']!r} is not one this build knows") from exc
    limit = float(cfg["aileron_limit_rad"])
    model: Any = cfg["model"]
    if isinstance(cfg.get("model_tf"), dict):  # a model file's transfer function, recorded with the flight
        from companion.design.models import RollModel

        tf = cfg["model_tf"]
        try:
            model = RollModel(str(tf["name"]), tuple(tf["num"]), tuple(tf["den"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise LogInputError(f"{path}: companion.config's model_tf is malformed ({exc})") from exc
    try:
        spec = ControllerSpec(kind=kind, model=model, params=params)
        controller = build_controller(spec, 1 / cfg["rate_hz"], u_limit_rad=limit)
        if hasattr(controller, "synchronous"):
            controller.synchronous = True  # a planning controller: each plan at its start tick, as flown
    except ConfigError as exc:
        if exc.option in overrides:  # a parameter the user gave: name the option it came in
            raise ConfigError(f"--param {exc.option}", str(exc).split(": ", 1)[-1]) from exc
        if exc.option == "model":
            raise LogInputError(f"{path}: recorded model {cfg['model']!r} is not one this build knows") from exc
        raise
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError("--param", f"controller {cfg['controller']} rejects {params}: {exc}") from exc

    sysid = _target_system(flight, cfg)
    engs = engagements_from_flight(flight, sysid, limit)
    first = engs[0].log_time_ns if engs else None
    configured = [t for t, _f, _to, ev in mode_changes(flight) if ev == "CONFIGURED" and (first is None or t <= first)]
    ch, rc, rc_params = rc_map_from_flight(flight, sysid, configured[-1] if configured else first)

    res = OfflineResult(
        controller=cfg["controller"], model=cfg["model"], rate_hz=float(cfg["rate_hz"]), params=params,
        overrides=overrides, roll_channel=ch, rc=rc_params, engagements=engs,
        control_records=len(ctl), messages_read=sum(len(t) for t in flight.topics.values()),
    )
    if not overrides:
        recorded_desc = flight.controller
        if recorded_desc:  # the design (matrices, parameters, method), not the library versions
            mine = {k: v for k, v in _jsonable_describe(controller.describe()).items() if k != "versions"}
            res.describe_matches_metadata = _same_tree(mine, {k: v for k, v in recorded_desc.items() if k != "versions"})

    cols = ctl.columns
    stepped = cols["stepped"].astype(bool) if "stepped" in cols else np.ones(len(ctl), bool)
    idx = np.nonzero(stepped)[0]
    lt = ctl.log_time_ns
    tick = cols["tick"]
    ref, roll, t_s = cols["reference_rad"], cols["roll_rad"], cols["t_s"]
    rec_vals = {k: cols[k] for k in (*COMPARED_COMMANDS, *_ALSO_COMPARED) if k in cols}
    att = _attitude_index(flight, sysid) if check_attitude else {}
    tb = cols.get("attitude_time_boot_ms")
    scale_col = cols.get("airspeed_scale")
    eng_times = [e.log_time_ns for e in engs]
    ticks_seen = np.unique(tick[np.isfinite(tick)])
    if ticks_seen.size:
        res.tick_gaps = int(ticks_seen[-1] - ticks_seen[0] + 1 - ticks_seen.size)
        jumps = np.nonzero(np.diff(ticks_seen) > 1)[0]
        if jumps.size:
            res.first_missing_tick = int(ticks_seen[jumps[0]]) + 1
    modes = cols.get("mode")
    release_pwm = ids.RC_RELEASE if ch <= ids.RC_CHANNELS_LOW else ids.RC_RELEASE_HIGH
    eng_i: int | None = None
    carries = bool(getattr(controller, "spreads_rounding", False))  # the pilot's PWM rounding carry, as flown
    lead = float(getattr(controller, "lead_s", 0.0) or 0.0)
    reads_ahead = bool(getattr(controller, "reads_ahead", False))
    ref_at = _reference_fn(cfg) if lead > 0.0 else None
    carry = 0.0
    for i in idx:
        # the engagement this tick belongs to is the last one before it: reset when it changes
        k = max(bisect.bisect_left(eng_times, int(lt[i])) - 1, 0)
        if k != eng_i:
            eng_i = k
            carry = 0.0  # the pilot drops it at every release, so at every engagement
            if not (engs and engs[k].resumed):
                controller.reset(engs[k].u0_rad if engs else 0.0)
            if engs:
                rc = engs[k].rc
        ti = int(tick[i])
        r, y = float(ref[i]), float(roll[i])
        if att and tb is not None and np.isfinite(tb[i]):
            a = att.get(int(tb[i]))
            if a is not None:
                res.attitude_checked += 1
                if a != y:
                    res.attitude_mismatches += 1
        if ref_at is not None:  # a previewing controller read the reference ahead of each tick, as here
            t_rel = float(t_s[i])  # the tick's time since the engagement, as the pilot took it
            if reads_ahead:
                step = controller.step(r, y, ref_at(t_rel + lead),  # type: ignore[call-arg]
                                       ahead=lambda s, t=t_rel: ref_at(t + s))
            else:
                step = controller.step(r, y, ref_at(t_rel + lead))
        else:
            step = controller.step(r, y)
        if scale_col is not None and np.isfinite(scale_col[i]):  # the airspeed scale the companion applied
            step = scaled_step(step, float(scale_col[i]), limit)
        u = step.u_rad
        if carries:
            pwm, carry = rc.pwm_carrying(u / limit, carry)
        else:
            pwm = rc.pwm_from_norm(u / limit)
        replayed: dict[str, Any] = {
            "aileron_rad": u,
            "aileron_pwm": pwm,
            "aileron_unsat_rad": step.u_unsat_rad,
            "augmented_rad": step.augmented_rad,
            "error_rad": step.error_rad,
        }
        if modes is not None and str(modes[i]) == "PROTECTED":
            # the envelope released on this tick: the controller stepped, the release went out instead
            replayed["aileron_pwm"] = release_pwm
            carry = 0.0
            res.protected_ticks += 1
        for name, col in rec_vals.items():
            rv = col[i]
            rec_v: Any = int(rv) if name == "aileron_pwm" and np.isfinite(rv) else (None if not np.isfinite(rv) else float(rv))
            rep_v = replayed[name]
            rep_v = None if rep_v is None or (isinstance(rep_v, float) and math.isnan(rep_v)) else rep_v
            if not _same(rec_v, rep_v):
                res.mismatched_ticks[name] = res.mismatched_ticks.get(name, 0) + 1
                if name not in res.first_mismatch:
                    res.first_mismatch[name] = Divergence(ti, float(t_s[i]), name, rec_v, rep_v,
                                                          {"reference_rad": r, "roll_rad": y})
        res.steps += 1
    firsts = [res.first_mismatch[k] for k in COMPARED_COMMANDS if k in res.first_mismatch]
    if firsts:
        res.equal = False
        res.first_divergence = min(firsts, key=lambda d: (d.tick, COMPARED_COMMANDS.index(d.field)))
        if res.first_missing_tick is not None and res.first_divergence.tick > res.first_missing_tick:
            res.diverged_only_after_missing = True
    return res


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


def format_offline(r: OfflineResult) -> str:
    """The offline result for people."""
    over = f" with {', '.join(f'{k}={v:g}' for k, v in r.overrides.items())}" if r.overrides else ""
    lines = [f"replay: {r.controller}{over} on {r.model} at {r.rate_hz:g} Hz, RC{r.roll_channel} "
             f"{int(r.rc[f'RC{r.roll_channel}_MIN'])}/{int(r.rc[f'RC{r.roll_channel}_TRIM'])}/{int(r.rc[f'RC{r.roll_channel}_MAX'])}"
             f"{' reversed' if r.rc[f'RC{r.roll_channel}_REVERSED'] else ''}; {len(r.engagements)} engagement(s), "
             f"reset to {', '.join(f'{e.u0_rad:.6g} rad' for e in r.engagements)}; {r.steps} controller steps"]
    if r.equal:
        lines.append("replay: every command equals the recorded one exactly (aileron_rad and aileron_pwm)")
    else:
        d = r.first_divergence
        assert d is not None
        lines.append(f"replay: FIRST DIVERGENCE at tick {d.tick} (t = {d.t_s:.3f} s): {d.field} recorded {_fmt(d.recorded)}, "
                     f"replayed {_fmt(d.replayed)} (reference {d.inputs['reference_rad']!r} rad, roll {d.inputs['roll_rad']!r} rad)")
        for k in COMPARED_COMMANDS:
            if k in r.first_mismatch:
                m = r.first_mismatch[k]
                lines.append(f"replay:   {k}: {r.mismatched_ticks[k]} of {r.steps} ticks differ, first at tick {m.tick}: "
                             f"recorded {_fmt(m.recorded)}, replayed {_fmt(m.replayed)}")
    others = [k for k in _ALSO_COMPARED if k in r.mismatched_ticks]
    if others:
        lines.append("replay: also differ: " + ", ".join(f"{k} on {r.mismatched_ticks[k]} ticks (first tick {r.first_mismatch[k].tick})" for k in others))
    if r.describe_matches_metadata is False:
        lines.append("replay: NOTE the rebuilt controller's matrices differ from the recorded companion.controller metadata "
                     "(a different version of the design code?)")
    if r.attitude_checked:
        lines.append(f"replay: {r.attitude_checked} ticks' roll checked against the received ATTITUDE: {r.attitude_mismatches} differ")
    if r.tick_gaps:
        lines.append(f"replay: WARNING {r.tick_gaps} ticks are missing from the recording (the recorder dropped their "
                     f"control records), the first at tick {r.first_missing_tick}: the controller's state cannot be "
                     "reproduced past it")
        if r.diverged_only_after_missing:
            lines.append(f"replay: every command before tick {r.first_missing_tick} equals the recorded one; the "
                         "divergence comes after the missing ticks, not from the controller")
    return "\n".join(lines)
