"""A synthetic flight recorded with the companion's own Recorder: real frames, known losses, known junk.

For the log tools' unit tests and benchmarks when no plant is at hand. The aircraft is the thesis's
roll model ``G(s)`` (docs/design.md section 3) discretised by zero-order hold, flown by a plain discrete PI
(Kp 0.223, Ki 0.0143) at ``rate_hz``; frames are encoded and parsed by ``protocol.codec`` exactly as on
the wire, so sequence numbers, lengths and the rejected-input path are real. What the generator drops
or injects it also returns, so tests have an exact oracle. This is NOT the companion's controller:
offline replay needs a recording made by the companion itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.recorder import Recorder
from protocol import ids, topics
from protocol.codec import Codec
from protocol.mavlink import dialect as d
from protocol.pwm import RcChannelMap
from protocol.recording import MODE_EVENT, mode_change

__all__ = ["SyntheticFlight", "write_synthetic_flight", "THESIS_NUM", "THESIS_DEN"]

THESIS_NUM = [1.202, -0.3684, -5.064, 1.2685]  # docs/design.md section 3, eq. 4.3.9
THESIS_DEN = [1.0, 1.551, 4.848, 3.25, 0.199]

_PARAMS = {"RCMAP_ROLL": 1.0, "RC1_MIN": 1100.0, "RC1_TRIM": 1500.0, "RC1_MAX": 1900.0, "RC1_REVERSED": 0.0}


@dataclass
class SyntheticFlight:
    """What was written, for the tests' oracles."""

    path: str
    ticks: int
    rx_frames: int = 0  # frames recorded on mavlink/raw/rx
    tx_frames: int = 0
    rx_lost: int = 0  # plant frames encoded (sequence number used) but never recorded
    junk: int = 0  # rejected inputs recorded on mavlink/rejected/rx
    rx_counts: dict[str, int] = field(default_factory=dict)
    tx_counts: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0


def _plant(rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    from scipy.signal import cont2discrete, tf2ss

    a, b, c, dd = tf2ss(THESIS_NUM, THESIS_DEN)
    ad, bd, cd, ddd, _ = cont2discrete((a, b, c, dd), 1.0 / rate_hz, method="zoh")
    return ad, bd, cd, ddd


def write_synthetic_flight(
    path: str,
    *,
    duration_s: float = 40.0,
    rate_hz: float = 50.0,
    amplitude_rad: float = math.radians(30.0),
    step_at_s: float = 1.0,
    start_ns: int = 1_700_000_000_000_000_000,
    lose_every: int = 0,
    junk_every: int = 0,
    tick_wall_ns: int | None = None,
    reference: str = "step",
    unrecorded_ticks: frozenset[int] = frozenset(),
) -> SyntheticFlight:
    """Record a lockstep-like PI flight of the thesis roll model to ``path``.

    Parameters
    ----------
    duration_s
        Simulated time after engage [s].
    rate_hz
        Loop rate [Hz].
    amplitude_rad
        Reference step [rad].
    step_at_s
        Reference onset after engage [s].
    start_ns
        Wall-clock time of the first message [ns since the Unix epoch].
    lose_every
        When > 0, every ``lose_every``-th ATTITUDE is encoded (its sequence number spent) but not
        recorded: a known sequence gap on the plant's link.
    junk_every
        When > 0, every ``junk_every``-th tick a junk datagram is fed to the companion's parser
        (recorded as rejected input).
    tick_wall_ns
        Wall-clock spacing of ticks [ns] (default: the loop period, as in real time).
    reference
        ``"step"``, or ``"square"`` (steps of +-amplitude every 10 s after ``step_at_s``).
    unrecorded_ticks
        Ticks whose control record and override are not recorded (a recorder that dropped them);
        the companion's own counters still count them.
    """
    dt = 1.0 / rate_hz
    tick_ns = int(round(1e9 * dt)) if tick_wall_ns is None else tick_wall_ns
    plant_c, comp_c = Codec(ids.AUTOPILOT_SYSID, ids.AUTOPILOT_COMPID), Codec(ids.GCS_SYSID, ids.COMPANION_COMPID)
    rec = Recorder(path)
    out = SyntheticFlight(path, 0, start_ns=start_ns)
    now = [start_ns]
    rc = RcChannelMap()
    limit = math.radians(21.5)
    kp, ki = 0.223, 0.0143

    def rx(msg: Any, *, lose: bool = False) -> None:
        raw = plant_c.encode(msg)
        if lose:
            out.rx_lost += 1
            return
        for fr in comp_c.feed(raw):
            rec.rx(fr, now[0])
            if fr.msg is not None:
                out.rx_frames += 1
                out.rx_counts[fr.name] = out.rx_counts.get(fr.name, 0) + 1

    def tx(msg: Any, *, unrecorded: bool = False) -> None:
        raw = comp_c.encode(msg)
        if unrecorded:
            return
        rec.tx(msg, raw, now[0])
        out.tx_frames += 1
        out.tx_counts[msg.get_type()] = out.tx_counts.get(msg.get_type(), 0) + 1

    def event(kind: str, text: str, data: dict[str, Any] | None = None) -> None:
        rec.event(kind, text, now[0], data)

    config = {
        "connect": "udpin:127.0.0.1:14550", "sysid": 255, "compid": 191, "rate_hz": rate_hz, "clock": "lockstep",
        "controller": "synthetic-pi", "model": "thesis-roll", "params": {"kp": kp, "ki": ki}, "reference": reference,
        "amplitude_rad": amplitude_rad, "reference_start_s": step_at_s, "bank_limit_rad": math.radians(45.0),
        "aileron_limit_rad": limit, "duration_s": duration_s,
    }
    import json

    rec.metadata(topics.CONFIG_METADATA, {"config": json.dumps(config), "mavlink": "2.0", "gcs_sysid": "255"})
    rec.metadata(topics.CONTROLLER_METADATA, {"describe": json.dumps({"kind": "synthetic-pi", "params": {"kp": kp, "ki": ki}, "dt_s": dt})})

    hb_ap = d.MAVLink_heartbeat_message(d.MAV_TYPE_FIXED_WING, d.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 0, d.MAV_STATE_ACTIVE, 3)
    hb_us = d.MAVLink_heartbeat_message(d.MAV_TYPE_ONBOARD_CONTROLLER, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)
    # start-up: heartbeats, interval, parameters
    tx(hb_us)
    rx(hb_ap)
    event(MODE_EVENT, "CONNECTING -> CONFIGURING on HEARTBEAT", mode_change("CONNECTING", "HEARTBEAT", "CONFIGURING"))
    now[0] += 1_000_000
    tx(d.MAVLink_command_long_message(1, 1, ids.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(d.MAVLINK_MSG_ID_ATTITUDE), 1e6 / rate_hz, 0, 0, 0, 0, 0))
    rx(d.MAVLink_command_ack_message(ids.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAV_RESULT_ACCEPTED))
    for i, (name, value) in enumerate(_PARAMS.items()):
        now[0] += 1_000_000
        tx(d.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        rx(d.MAVLink_param_value_message(name.encode(), value, d.MAV_PARAM_TYPE_REAL32, 500, i))
    event("config", "aileron on RC1 1100/1500/1900")
    event(MODE_EVENT, "CONFIGURING -> STANDBY on CONFIGURED", mode_change("CONFIGURING", "CONFIGURED", "STANDBY"))
    now[0] += 1_000_000
    rx(d.MAVLink_servo_output_raw_message(0, 0, 1500, 1500, 1500, 1500, 0, 0, 0, 0))
    now[0] += 1_000_000
    event(MODE_EVENT, "STANDBY -> ENGAGED on ENGAGE_OK", mode_change("STANDBY", "ENGAGE_OK", "ENGAGED"))

    ad, bd, cd, ddd = _plant(rate_hz)
    x = np.zeros((ad.shape[0], 1))
    integ = 0.0
    pwm = 1500
    n_ticks = int(round(duration_s * rate_hz))
    boot_ms0 = 10_000
    for k in range(n_ticks):
        t = k * dt
        boot_ms = boot_ms0 + int(round(k * 1000 * dt))
        y = float((cd @ x)[0, 0] + ddd[0, 0] * (rc.norm_from_pwm(pwm) * limit))
        lose = lose_every > 0 and k % lose_every == lose_every - 1
        if k % int(rate_hz) == 0:
            rx(hb_ap)
            tx(hb_us)
            rx(d.MAVLink_sys_status_message(0, 0, 0, 100, 12000, 100, 90, 0, 0, 0, 0, 0, 0))
        att = d.MAVLink_attitude_message(boot_ms, y, 0.0, 0.0, 0.0, 0.0, 0.0)
        rx(att, lose=lose)
        if junk_every > 0 and k % junk_every == junk_every // 2:
            for fr in comp_c.feed(b"\xfd\x09junkjunk"):
                rec.rx(fr, now[0])
                out.junk += 1
        if lose:  # the companion holds its last command (not stepped)
            rec.control({"tick": k + 1, "t_s": t, "mode": "ENGAGED", "aileron_pwm": pwm, "stepped": False,
                         "stale_ticks": 1, "period_error_ns": None, "latency_ns": None, "missed_deadlines": 0},
                        now[0] + 50_000, boot_ms * 1_000_000)
            tx(_override(pwm))
        else:
            roll = float(np.float32(y))  # what ATTITUDE carries
            if reference == "square" and t >= step_at_s:
                r = amplitude_rad * (1.0 if int((t - step_at_s) // 10.0) % 2 == 0 else -1.0)
            else:
                r = amplitude_rad if t >= step_at_s else 0.0
            e = r - roll
            u_unsat = kp * e + integ
            u = min(limit, max(-limit, u_unsat))
            if u == u_unsat:
                integ += ki * e * dt
            pwm = rc.pwm_from_norm(u / limit)
            record = rec.control if k + 1 not in unrecorded_ticks else (lambda *_a: None)
            record({
                "tick": k + 1, "t_s": t, "mode": "ENGAGED", "reference_rad": r, "roll_rad": roll,
                "augmented_rad": None, "error_rad": e, "terms": {"p": kp * e, "i": integ},
                "aileron_rad": u, "aileron_deg": math.degrees(u), "aileron_unsat_rad": u_unsat,
                "aileron_pwm": pwm, "saturated": u != u_unsat, "attitude_time_boot_ms": boot_ms,
                "stepped": True, "stale_ticks": 0, "period_error_ns": None,
                "latency_ns": 150_000 + (k % 7) * 10_000, "missed_deadlines": 0,
            }, now[0] + 50_000, boot_ms * 1_000_000)
            now[0] += 50_000
            tx(_override(pwm), unrecorded=k + 1 in unrecorded_ticks)
            now[0] -= 50_000
        rx(d.MAVLink_servo_output_raw_message(boot_ms * 1000 % 2**32, 0, pwm, 1500, 1500, 1500, 0, 0, 0, 0))
        u_applied = rc.norm_from_pwm(pwm) * limit
        x = ad @ x + bd * u_applied
        now[0] += tick_ns
    out.ticks = n_ticks
    event(MODE_EVENT, "ENGAGED -> STOPPED on STOP", mode_change("ENGAGED", "STOP", "STOPPED"))
    tx(_override(ids.RC_RELEASE))
    cnt = comp_c.counters.as_dict()
    event("summary", "duration reached", {"pilot": {"ticks": n_ticks}, "link": cnt})
    out.end_ns = now[0]
    rec.close()
    if rec.stats.dropped or rec.stats.error:
        raise RuntimeError(f"synthetic recording failed: {rec.stats}")
    return out


def _override(value: int) -> Any:
    chans = [ids.RC_IGNORE] * ids.RC_CHANNELS_ALL
    chans[0] = value
    return d.MAVLink_rc_channels_override_message(1, 1, *chans)
