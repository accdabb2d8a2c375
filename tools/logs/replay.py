"""``python -m tools replay``: a recorded flight replayed offline through a rebuilt controller, or live to an endpoint.

Offline (:func:`replay_offline`): the controller is rebuilt from the file's ``companion.config``
metadata exactly as the companion builds it (``companion.pilot.Pilot``), reset as the companion
resets it at each engagement (``reset(u0)`` with ``u0`` from the last SERVO_OUTPUT_RAW of the
autopilot before the engagement, else 0), and stepped with the recorded (reference, true roll) of
every tick on which the companion stepped it. Its commands (aileron [rad], and the PWM through the
RC mapping read from the recording's PARAM_VALUE messages) must equal the recorded ones exactly;
the first divergence is reported. ``--param NAME=VALUE`` rebuilds a changed controller instead, to
see where it would have differed.

Live (:func:`replay_live`): the recorded vehicle side (``mavlink/raw/rx``) is re-sent byte for byte
to a pymavlink connection with the original log-time spacing scaled by 1/speed; frames that arrived
in one datagram (one log time) go out in one write.

Served (:func:`serve_live`): the whole recording, every topic, served to Foxglove over its WebSocket
protocol by the companion's own live server (``companion --live``), at the flight's pace / speed.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from companion.config import parse_params
from protocol import ids, topics
from protocol.errors import ConfigError
from protocol.pwm import RcChannelMap
from tools.logs._chunks import iter_raw_messages
from tools.logs._mcapio import open_indexed
from tools.logs._progress import Progress, ProgressFn
from tools.logs.columns import Flight, read_columns
from tools.logs.errors import ChunkError, DamagedFileError, LogInputError
from tools.logs.metrics import mode_changes

__all__ = [
    "COMPARED_COMMANDS",
    "Divergence",
    "Engagement",
    "OfflineResult",
    "LiveResult",
    "rc_map_from_flight",
    "engagements_from_flight",
    "replay_offline",
    "rx_datagrams",
    "replay_live",
    "paced",
    "recorded_messages",
    "ServedResult",
    "serve_live",
    "build_parser",
    "main",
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

    params = dict(cfg["params"])
    params.update(overrides)
    try:
        kind = ControllerKind(cfg["controller"])
    except ValueError as exc:
        raise LogInputError(f"{path}: recorded controller {cfg['controller']!r} is not one this build knows") from exc
    limit = float(cfg["aileron_limit_rad"])
    try:
        spec = ControllerSpec(kind=kind, model=cfg["model"], params=params)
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
    for i in idx:
        # the engagement this tick belongs to is the last one before it: reset when it changes
        k = max(bisect.bisect_left(eng_times, int(lt[i])) - 1, 0)
        if k != eng_i:
            eng_i = k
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
        step = controller.step(r, y)
        u = step.u_rad
        replayed: dict[str, Any] = {
            "aileron_rad": u,
            "aileron_pwm": rc.pwm_from_norm(u / limit),
            "aileron_unsat_rad": step.u_unsat_rad,
            "augmented_rad": step.augmented_rad,
            "error_rad": step.error_rad,
        }
        if modes is not None and str(modes[i]) == "PROTECTED":
            # the envelope released on this tick: the controller stepped, the release went out instead
            replayed["aileron_pwm"] = release_pwm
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


# -- live ---------------------------------------------------------------------------------------
@dataclass
class LiveResult:
    frames: int = 0
    datagrams: int = 0
    bytes: int = 0
    recorded_span_s: float = 0.0
    wall_s: float = 0.0
    speed: float = 1.0
    max_late_us: float = 0.0  # worst lateness of a send against its schedule
    send_errors: int = 0


def rx_datagrams(path: str, progress: ProgressFn | None = None) -> list[tuple[int, bytes, int]]:
    """The recorded rx frames as datagrams: (log_time [ns], bytes, frames), in log-time order.

    Frames with equal log time arrived in one read (the companion stamps a whole datagram once),
    so they are joined back into one datagram.
    """
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise LogInputError(f"{path}: cannot open ({exc.strerror})") from exc
    with f:
        _reader, summary = open_indexed(f, path)
        cids = {cid for cid, ch in summary.channels.items() if ch.topic == topics.RAW_RX}
        frames: list[tuple[int, bytes]] = []
        if cids:
            try:
                frames = [(lt, data) for _cid, lt, _pt, data in iter_raw_messages(f, summary, cids, progress)]
            except (ChunkError, ValueError) as exc:
                raise DamagedFileError(f"{path}: damaged chunk ({exc}); run 'python -m tools recover {path} FIXED.mcap'") from exc
    frames.sort(key=lambda x: x[0])
    out: list[tuple[int, bytes, int]] = []
    for lt, data in frames:
        if out and out[-1][0] == lt:
            t, b, n = out[-1]
            out[-1] = (t, b + data, n + 1)
        else:
            out.append((lt, data, 1))
    return out


def paced(
    log_times_ns: list[int],
    speed: float = 1.0,
    *,
    clock_ns: Callable[[], int] = time.monotonic_ns,
    sleep: Callable[[float], None] = time.sleep,
    spin_s: float = 0.002,
) -> Iterator[tuple[int, int]]:
    """Yield (index, lateness [ns]) of each of ``log_times_ns`` (ascending) when it is due.

    Deadline scheduling on ``clock_ns`` (deadline k = start + (t_k - t_0) / speed, never a relative
    sleep): sleep until ``spin_s`` before each deadline, then spin, so the OS's late wake-ups do not
    become timing error.
    """
    if not speed > 0:
        raise ConfigError("--speed", f"must be > 0, got {speed}")
    if not log_times_ns:
        return
    t0_rec = log_times_ns[0]
    spin_ns = int(spin_s * 1e9)
    start = clock_ns()
    for k, lt in enumerate(log_times_ns):
        deadline = start + int((lt - t0_rec) / speed)
        remaining = deadline - clock_ns()
        if remaining > spin_ns:
            sleep((remaining - spin_ns) / 1e9)
        while clock_ns() < deadline:
            pass
        yield k, clock_ns() - deadline


def replay_live(
    datagrams: list[tuple[int, bytes, int]],
    write: Callable[[bytes], Any],
    speed: float = 1.0,
    *,
    clock_ns: Callable[[], int] = time.monotonic_ns,
    sleep: Callable[[float], None] = time.sleep,
    spin_s: float = 0.002,
    progress: ProgressFn | None = None,
) -> LiveResult:
    """Send ``datagrams`` with ``write`` on their recorded spacing divided by ``speed`` (:func:`paced`)."""
    if not speed > 0:
        raise ConfigError("--speed", f"must be > 0, got {speed}")
    res = LiveResult(speed=speed)
    if not datagrams:
        return res
    res.recorded_span_s = (datagrams[-1][0] - datagrams[0][0]) / 1e9
    start = clock_ns()
    total = len(datagrams)
    for k, late in paced([d[0] for d in datagrams], speed, clock_ns=clock_ns, sleep=sleep, spin_s=spin_s):
        _lt, data, nframes = datagrams[k]
        try:
            write(data)
        except OSError:
            res.send_errors += 1
        res.max_late_us = max(res.max_late_us, late / 1e3)
        res.frames += nframes
        res.datagrams += 1
        res.bytes += len(data)
        if progress is not None and k % 256 == 0:
            progress(k, total)
    res.wall_s = (clock_ns() - start) / 1e9
    if progress is not None:
        progress(total, total)
    return res


# -- served to Foxglove -------------------------------------------------------------------------
@dataclass
class ServedResult:
    url: str = ""
    messages: int = 0
    topics: int = 0
    recorded_span_s: float = 0.0
    wall_s: float = 0.0
    speed: float = 1.0
    max_late_us: float = 0.0
    waited_s: float = 0.0  # for the first viewer
    live: dict[str, Any] = field(default_factory=dict)  # the server's figures (companion.live.LiveStats)


def recorded_messages(path: str, progress: ProgressFn | None = None) -> tuple[list[tuple[str, str, str, str, bytes]], list[tuple[int, str, bytes]]]:
    """Every channel of the file as (topic, message encoding, schema name, schema encoding, schema
    data), and every message as (log time [ns], topic, bytes), in log-time order (file order among equals)."""
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise LogInputError(f"{path}: cannot open ({exc.strerror})") from exc
    with f:
        _reader, summary = open_indexed(f, path)
        channels = []
        topic_of: dict[int, str] = {}
        for cid, ch in sorted(summary.channels.items()):
            sc = summary.schemas.get(ch.schema_id)
            channels.append((ch.topic, ch.message_encoding, sc.name if sc else "", sc.encoding if sc else "",
                             bytes(sc.data) if sc else b""))
            topic_of[cid] = ch.topic
        try:
            msgs = [(lt, topic_of[cid], data) for cid, lt, _pt, data in iter_raw_messages(f, summary, None, progress)]
        except (ChunkError, ValueError) as exc:
            raise DamagedFileError(f"{path}: damaged chunk ({exc}); run 'python -m tools recover {path} FIXED.mcap'") from exc
    msgs.sort(key=lambda m: m[0])  # stable: file order among equal log times
    return channels, msgs


def serve_live(
    path: str,
    host: str,
    port: int,
    speed: float = 1.0,
    *,
    wait_viewer_s: float = 30.0,
    on_ready: Callable[[str], None] | None = None,
    progress: ProgressFn | None = None,
) -> ServedResult:
    """Serve the flight ``path`` over the Foxglove WebSocket protocol at its recorded pace / ``speed``.

    Every channel of the file is advertised as it is recorded (topic, encoding, schema) and every
    message sent at its log time (the clock clients are told follows it), from when the first
    viewer subscribes, or after ``wait_viewer_s`` without one. The server is the companion's own
    (:class:`companion.live.LiveServer`), so a replay looks to Foxglove exactly like the flight did.
    """
    from companion.live import LiveServer

    if not speed > 0:
        raise ConfigError("--speed", f"must be > 0, got {speed}")
    channels, msgs = recorded_messages(path, progress)
    res = ServedResult(speed=speed, messages=len(msgs), topics=len(channels))
    if msgs:
        res.recorded_span_s = (msgs[-1][0] - msgs[0][0]) / 1e9
    with LiveServer(host, port, name=f"rollpilot replay {path.rsplit('/', 1)[-1]}", clock=True) as srv:
        res.url = srv.url
        for topic, enc, sname, senc, sdata in channels:
            srv.channel(topic, enc, sname, senc, sdata)
        if on_ready is not None:
            on_ready(srv.url)
        t0 = time.monotonic()
        while srv.stats.subscriptions == 0 and time.monotonic() - t0 < wait_viewer_s:
            time.sleep(0.02)
        time.sleep(0.2 if srv.stats.subscriptions else 0.0)  # let a viewer subscribe to the rest of its topics
        res.waited_s = time.monotonic() - t0
        start = time.monotonic()
        last_clock = -1
        total = len(msgs)
        for k, late in paced([m[0] for m in msgs], speed):
            lt, topic, data = msgs[k]
            if lt - last_clock >= 50_000_000:  # the viewer's clock, 20 times a (recorded) second
                srv.time(lt)
                last_clock = lt
            srv.log(topic, data, lt)
            res.max_late_us = max(res.max_late_us, late / 1e3)
            if progress is not None and k % 256 == 0:
                progress(k, total)
        res.wall_s = time.monotonic() - start
        if progress is not None:
            progress(total, total)
        time.sleep(0.5)  # what is queued reaches the viewers before the server stops
        res.live = srv.summary()
    return res


def _open_endpoint(connect: str, wait_peer_s: float) -> Any:
    import protocol.mavlink  # noqa: F401  (MAVLINK20 before mavutil)
    from pymavlink import mavutil  # isort: skip  (after protocol.mavlink)

    try:
        conn = mavutil.mavlink_connection(connect, source_system=255, source_component=190, autoreconnect=True)
    except Exception as exc:  # pymavlink raises plain exceptions for bad devices
        raise ConfigError("--to", f"cannot open {connect!r}: {exc}") from exc
    if connect.startswith("udpin:") or connect.startswith("udp:"):
        # a listening UDP socket can only answer: wait for the peer's first datagram
        deadline = time.monotonic() + wait_peer_s
        while getattr(conn, "last_address", None) is None:
            if time.monotonic() > deadline:
                conn.close()
                raise ConfigError("--to", f"{connect}: no peer sent anything within {wait_peer_s:g} s "
                                  "(a udpin endpoint can only send back to a peer that has sent first; use udpout:)")
            conn.recv_msg()
            time.sleep(0.01)
    return conn


# -- command line -------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools replay",
        description="Replay a flight recorded by the companion.\n\n"
        "--offline: rebuild the controller from the file's metadata (controller, model, parameters, rate,\n"
        "  aileron limit), reset it at each engagement as the companion did (from the last SERVO_OUTPUT_RAW),\n"
        "  feed it the recorded reference and true roll of every tick it stepped on, and check that its\n"
        "  commands (aileron rad, and PWM through the recorded RC mapping) equal the recorded ones EXACTLY.\n"
        "  Reports the first divergent tick. --param NAME=VALUE changes the controller to see where it diverges.\n"
        "--to CONNECTION: re-send the recorded vehicle side (rx frames) byte for byte to a live endpoint\n"
        "  (any pymavlink connection string, e.g. udpout:127.0.0.1:14550), original timing / --speed.\n"
        "--live [HOST:]PORT: serve the whole recording to Foxglove (Open connection > Foxglove WebSocket,\n"
        "  ws://127.0.0.1:PORT) as the companion's --live serves a flight, original timing / --speed;\n"
        "  playing starts when the first viewer subscribes (or after --wait-peer). Needs foxglove-sdk.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit status: 0 replayed (offline: every command equal), 1 offline divergence, 2 bad input.",
    )
    p.add_argument("flight", metavar="FLIGHT.mcap")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--offline", action="store_true", help="replay through the rebuilt controller and compare")
    mode.add_argument("--to", metavar="CONNECTION", help="send the recorded rx frames to this pymavlink connection")
    mode.add_argument("--live", metavar="[HOST:]PORT",
                      help="serve the recording to Foxglove over WebSocket (host 127.0.0.1 unless given; port 0: any free)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="offline: override a controller parameter (repeatable), e.g. --param kp=0.3")
    p.add_argument("--no-attitude-check", action="store_true",
                   help="offline: skip checking each tick's roll against the received ATTITUDE stream")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="live: time scale (2 = twice as fast; default 1)")
    p.add_argument("--wait-peer", type=float, default=30.0, metavar="S",
                   help="--to udpin: wait this long for the peer's first datagram; --live: for the first viewer "
                        "to subscribe, then play anyway (default 30 s)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    return p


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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = None if args.quiet else Progress("replay: reading")
    try:
        if args.offline:
            overrides = parse_params(args.param)
            res = replay_offline(args.flight, overrides, check_attitude=not args.no_attitude_check, progress=prog)
            if prog is not None:
                prog.close()
            print(json.dumps(asdict(res) | {"equal": res.equal}, default=str) if args.json else format_offline(res))
            return 0 if res.equal else 1
        if args.param:
            raise ConfigError("--param", "only with --offline")
        if not (args.speed > 0 and math.isfinite(args.speed)):
            raise ConfigError("--speed", f"must be a positive number, got {args.speed}")
        if not (args.wait_peer >= 0 and math.isfinite(args.wait_peer)):
            raise ConfigError("--wait-peer", f"must be a number of seconds >= 0, got {args.wait_peer}")
        if args.live is not None:
            from companion.live import parse_live_address

            host, port = parse_live_address(args.live)

            def ready(url: str) -> None:
                if prog is not None:
                    prog.close()
                print(f"replay: serving {args.flight} on {url} (Foxglove: Open connection > Foxglove WebSocket); "
                      f"playing when a viewer subscribes (at most {args.wait_peer:g} s from now)", file=sys.stderr, flush=True)

            served = serve_live(args.flight, host, port, args.speed, wait_viewer_s=args.wait_peer, on_ready=ready)
            if args.json:
                print(json.dumps(asdict(served)))
            else:
                lv = served.live
                print(f"replay: served {served.messages} messages on {served.topics} topics at {served.url}: "
                      f"{served.recorded_span_s:.3f} s recorded in {served.wall_s:.3f} s at --speed {args.speed:g}, "
                      f"worst lateness {served.max_late_us:.0f} us; {lv.get('clients', 0)} viewer(s), "
                      f"{lv.get('offered', 0)} messages offered to them, {lv.get('overflows', 0)} queue overflows")
            return 0
        grams = rx_datagrams(args.flight, progress=prog)
        if prog is not None:
            prog.close()
        conn = _open_endpoint(args.to, args.wait_peer)
        send = None if args.quiet else Progress(f"replay: sending to {args.to}", unit="datagrams")
        try:
            res_live = replay_live(grams, conn.write, args.speed, progress=send)
        finally:
            conn.close()
            if send is not None:
                send.close()
        if args.json:
            print(json.dumps(asdict(res_live)))
        else:
            print(f"replay: sent {res_live.frames} rx frames in {res_live.datagrams} datagrams ({res_live.bytes} bytes) to {args.to}: "
                  f"{res_live.recorded_span_s:.3f} s recorded in {res_live.wall_s:.3f} s at --speed {args.speed:g}, "
                  f"worst lateness {res_live.max_late_us:.0f} us, {res_live.send_errors} send errors")
        return 0
    except (LogInputError, DamagedFileError, ConfigError) as exc:
        if prog is not None:
            prog.close()
        print(f"replay: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
