"""The autopilot and the pacers, sans-I/O: messages and times in, messages out (no sockets, no sleeps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plantsim.actuator import AILERON, RUDDER
from plantsim.autopilot import MODE_TRANSITIONS, Autopilot, AutopilotConfig, ModeError
from plantsim.dynamics import SimulationConfig
from plantsim.failsafe import ReceiverWindow, StickChange
from plantsim.pacing import LockstepPacer, RealtimePacer
from protocol.codec import Codec, CodecCounters, Frame
from protocol.errors import ConfigError
from protocol.ids import PlaneMode
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.params import PARAMS, ParamType, gcs_sysid_params

GCS = 255
IGN = 65535


# -- helpers ---------------------------------------------------------------------------------------
def wire(msg: MAVLinkMessage, src: int = GCS, comp: int = 190) -> Frame:
    """``msg`` as the plant would receive it: packed by a peer with ids src/comp, parsed back."""
    mav = dialect.MAVLink(None, srcSystem=src, srcComponent=comp)
    (frame,) = Codec(1, 1).feed(bytes(msg.pack(mav)))
    assert frame.ok
    return frame


def rc(*chans: int, target: tuple[int, int] = (1, 1)) -> MAVLinkMessage:
    """RC_CHANNELS_OVERRIDE with channels 1.. given (1-8 default ignore, 9-18 default 0)."""
    low = list(chans[:8]) + [IGN] * (8 - len(chans[:8]))
    high = list(chans[8:]) + [0] * (10 - len(chans[8:]))
    return dialect.MAVLink_rc_channels_override_message(*target, *low, *high)


def cmd(command: int, *params: float, target: tuple[int, int] = (1, 1)) -> MAVLinkMessage:
    p = list(params) + [0.0] * (7 - len(params))
    return dialect.MAVLink_command_long_message(*target, command, 0, *p)


def param_set(name: str, value: float, target: tuple[int, int] = (1, 1)) -> MAVLinkMessage:
    return dialect.MAVLink_param_set_message(*target, name.encode(), value, ParamType.REAL32)


def send(
    ap: Autopilot,
    msg: MAVLinkMessage,
    src: int = GCS,
    wall_s: float = 0.0,
    *,
    heartbeats: bool = False,
) -> list[MAVLinkMessage]:
    """The replies to ``msg``; without ``heartbeats``, less the HEARTBEATs the plant sends to a new
    peer and on a mode change (tests of those ask for them)."""
    frame = wire(msg, src)
    assert frame.msg is not None
    replies = ap.handle(frame.msg, wall_s).replies
    return replies if heartbeats else [m for m in replies if m.get_type() != "HEARTBEAT"]


def of_type(msgs: list[MAVLinkMessage], name: str) -> list[MAVLinkMessage]:
    return [m for m in msgs if m.get_type() == name]


def settle(ap: Autopilot, seconds: float = 1.0) -> None:
    ap.advance_to(ap.time_us + int(seconds * 1e6), 0.0)


@pytest.fixture
def ap() -> Autopilot:
    a = Autopilot(AutopilotConfig(seed=0))
    a.start(0.0)
    return a


def servo1(ap: Autopilot) -> int:
    return ap.servo_pwm()[0]


# -- RC override rules -----------------------------------------------------------------------------
def test_override_from_gcs_moves_the_aileron(ap: Autopilot) -> None:
    send(ap, rc(1700))
    assert ap.surface_commands_rad[0] == pytest.approx(0.5 * AILERON.limit_rad)  # u * 21.5 deg
    settle(ap, 1.0)
    assert servo1(ap) == 1700
    assert ap.counters.overrides_accepted == 1


@pytest.mark.parametrize(("firmware", "gcs_param"), [("4.6", "SYSID_MYGCS"), ("4.7", "MAV_GCS_SYSID")])
def test_override_sysid_gate_and_gcs_sysid(firmware: str, gcs_param: str) -> None:
    ap = Autopilot(AutopilotConfig(seed=0, firmware=firmware))
    ap.start(0.0)
    send(ap, rc(1700), src=42)
    settle(ap)
    assert servo1(ap) == 1500
    assert ap.counters.overrides_ignored == 1
    replies = send(ap, param_set(gcs_param, 42))
    assert of_type(replies, "PARAM_VALUE")[0].param_value == 42
    send(ap, rc(1800))  # from 255: now ignored
    settle(ap)
    assert servo1(ap) == 1500
    send(ap, rc(1300), src=42)
    settle(ap)
    assert servo1(ap) == 1300


@pytest.mark.parametrize(
    ("target", "accepted"),
    [
        ((1, 1), True),
        ((0, 0), True),
        ((1, 0), True),
        ((0, 7), True),
        ((2, 1), False),
        ((1, 5), False),
    ],
)
def test_override_addressing(ap: Autopilot, target: tuple[int, int], accepted: bool) -> None:
    # ArduPilot's routing: target_system 0 or ours, and then target_component 0 or ours
    send(ap, rc(1700, target=target))
    settle(ap)
    assert (servo1(ap) == 1700) is accepted
    assert ap.counters.not_for_us == (0 if accepted else 1)


def test_channels_1_to_8_ignore_and_release(ap: Autopilot) -> None:
    send(ap, rc(1700))
    settle(ap)
    send(ap, rc(IGN))  # 65535: leave as is
    settle(ap)
    assert servo1(ap) == 1700
    send(ap, rc(0))  # 0: release to the radio (trim, there is no radio)
    settle(ap)
    assert servo1(ap) == 1500


def test_channels_9_to_18_rules(ap: Autopilot) -> None:
    send(ap, param_set("RCMAP_ROLL", 9))
    ch9 = [IGN] * 8
    send(ap, rc(*ch9, 1700))
    settle(ap)
    assert servo1(ap) == 1700
    send(ap, rc(*ch9, 0))  # 0 ignores on 9-18
    settle(ap)
    assert servo1(ap) == 1700
    send(ap, rc(*ch9, IGN))  # 65535 ignores
    settle(ap)
    assert servo1(ap) == 1700
    send(ap, rc(*ch9, 65534))  # 65534 releases
    settle(ap)
    assert servo1(ap) == 1500


def test_channels_17_and_18_have_no_effect(ap: Autopilot) -> None:
    send(ap, rc(*([IGN] * 8), *([0] * 8), 1700, 1700))
    settle(ap)
    assert servo1(ap) == 1500
    assert ap.counters.overrides_accepted == 1


def test_override_timeout_returns_to_trim_exactly_on_time(ap: Autopilot) -> None:
    send(ap, rc(1700))  # at t = 0
    ap.advance_to(2_999_000, 0.0)
    assert ap.surface_commands_rad[0] == pytest.approx(0.5 * AILERON.limit_rad)
    assert servo1(ap) == 1700
    ap.advance_to(3_000_000, 0.0)
    ap.advance_to(3_001_000, 0.0)
    assert ap.surface_commands_rad[0] == 0.0  # RC_OVERRIDE_TIME = 3 s
    settle(ap, 1.0)
    assert servo1(ap) == 1500


def test_override_timeout_refreshed_per_channel(ap: Autopilot) -> None:
    send(ap, rc(1700))
    ap.advance_to(2_000_000, 0.0)
    send(ap, rc(IGN, 1600))  # does not refresh channel 1
    ap.advance_to(3_100_000, 0.0)
    assert ap.surface_commands_rad[0] == 0.0
    send(ap, rc(1700))
    ap.advance_to(5_000_000, 0.0)
    send(ap, rc(1700))  # refreshes
    ap.advance_to(7_500_000, 0.0)
    assert ap.surface_commands_rad[0] > 0.0


@pytest.mark.parametrize(("timeout", "in_force_after_10s"), [(-1.0, True), (0.5, False)])
def test_override_time_parameter(ap: Autopilot, timeout: float, in_force_after_10s: bool) -> None:
    send(ap, param_set("RC_OVERRIDE_TIME", timeout))
    send(ap, rc(1700))
    ap.advance_to(10_000_000, 0.0)
    assert (ap.surface_commands_rad[0] > 0.0) is in_force_after_10s


def test_override_time_zero_disables_overrides(ap: Autopilot) -> None:
    send(ap, param_set("RC_OVERRIDE_TIME", 0.0))
    send(ap, rc(1700))
    settle(ap)
    assert servo1(ap) == 1500


def test_rc1_reversed_and_calibration_are_used(ap: Autopilot) -> None:
    send(ap, param_set("RC1_REVERSED", 1))
    send(ap, rc(1700))
    settle(ap)
    assert servo1(ap) == 1300
    send(ap, param_set("RC1_REVERSED", 0))
    send(ap, param_set("RC1_MAX", 2000))  # 1700 is now u = 200/500 = 0.4
    send(ap, rc(1700))
    settle(ap)
    assert servo1(ap) == 1660


def test_rcmap_roll_moves_the_aileron_to_another_channel(ap: Autopilot) -> None:
    send(ap, param_set("RCMAP_ROLL", 2))
    send(ap, rc(1900, 1300))
    settle(ap)
    assert servo1(ap) == 1300  # channel 2 is roll now


def test_servo1_parameters_map_the_applied_surface(ap: Autopilot) -> None:
    send(ap, param_set("SERVO1_REVERSED", 1))
    send(ap, rc(1700))
    settle(ap)
    assert servo1(ap) == 1300
    send(ap, param_set("SERVO1_REVERSED", 0))
    send(ap, param_set("SERVO1_MAX", 2000))
    settle(ap, 0.1)
    assert servo1(ap) == 1750


def test_nonsense_override_values_are_clipped(ap: Autopilot) -> None:
    send(ap, rc(5000))
    settle(ap)
    assert servo1(ap) == 1900
    send(ap, rc(1))
    settle(ap)
    assert servo1(ap) == 1100


def test_servo_output_reports_the_lagged_surface(ap: Autopilot) -> None:
    send(ap, rc(1900))
    ap.advance_to(ap.time_us + 20_000, 0.0)
    # after 20 ms the 80 deg/s rate limit allows 1.6 deg of 21.5: 1500 + 400 * 1.6 / 21.5 = 1530
    assert servo1(ap) == 1530


# -- parameters -----------------------------------------------------------------------------------
def test_param_read_by_name_and_index_and_list(ap: Autopilot) -> None:
    read = dialect.MAVLink_param_request_read_message(1, 1, b"RC1_TRIM", -1)
    (pv,) = send(ap, read)
    assert (pv.param_id, pv.param_value, pv.param_type) == ("RC1_TRIM", 1500.0, ParamType.INT16)
    assert pv.param_count == len(PARAMS)
    (by_index,) = send(ap, dialect.MAVLink_param_request_read_message(1, 1, b"", pv.param_index))
    assert by_index.param_id == "RC1_TRIM"
    values = send(ap, dialect.MAVLink_param_request_list_message(1, 1))
    assert [v.param_index for v in values] == list(range(len(PARAMS)))
    got = {v.param_id: v.param_value for v in values}
    for name, value in {
        "RCMAP_ROLL": 1,
        "RC1_MIN": 1100,
        "RC1_TRIM": 1500,
        "RC1_MAX": 1900,
        "RC1_REVERSED": 0,
        "RC4_MAX": 1900,
        "SERVO1_TRIM": 1500,
        "MAV_GCS_SYSID": 255,
        "MAV_GCS_SYSID_HI": 0,
        "MAV_SYSID": 1,
        "LIM_ROLL_CD": 4500,
    }.items():
        assert got[name] == value, name
    assert got["RC_OVERRIDE_TIME"] == pytest.approx(3.0)


def test_param_read_unknown_gets_no_reply(ap: Autopilot) -> None:
    assert send(ap, dialect.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1)) == []
    assert send(ap, dialect.MAVLink_param_request_read_message(1, 1, b"", 9999)) == []
    assert send(ap, dialect.MAVLink_param_request_read_message(1, 1, b"\xff\xfe", -1)) == []


def test_param_set_rounds_integers(ap: Autopilot) -> None:
    (pv,) = send(ap, param_set("RC1_MAX", 1950.4))
    assert pv.param_value == 1950.0
    assert ap.params.get("RC1_MAX") == 1950.0


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("RC1_MIN", 1600.0),
        ("RCMAP_ROLL", 0.0),
        ("MAV_GCS_SYSID", 300.0),
        ("RC1_TRIM", math.nan),
        ("RC1_MAX", math.inf),
    ],
)
def test_param_set_refused_answers_current_value(ap: Autopilot, name: str, value: float) -> None:
    before = ap.params.get(name)
    replies = send(ap, param_set(name, value))
    (pv,) = of_type(replies, "PARAM_VALUE")
    assert pv.param_value == before
    assert of_type(replies, "STATUSTEXT")
    assert ap.params.get(name) == before
    assert ap.counters.values_rejected == 1


def test_param_set_unknown(ap: Autopilot) -> None:
    replies = send(ap, param_set("NO_SUCH_PARAM", 1.0))
    assert of_type(replies, "PARAM_VALUE") == []
    assert "unknown parameter" in of_type(replies, "STATUSTEXT")[0].text


# -- parameters as the ticks read them ------------------------------------------------------------
# The autopilot derives what its ticks read (channel maps, RC_OPTIONS bits, RC_OVERRIDE_TIME, the
# ground station ids, LIM_ROLL_CD) once per change of the store. The oracle is each read made
# straight from the store at the moment of reading, as the ticks did before: every answer must be
# the same after every change, however it was made.
def _read_override_pwm(ap: Autopilot, ch: int) -> int | None:
    p = ap.params
    if int(p.get("RC_OPTIONS")) & 2:
        return None
    return ap.rc.pwm(ch, ap.time_us, p.get("RC_OVERRIDE_TIME"))


def _read_receiver_has_frames(ap: Autopilot) -> bool:
    return not int(ap.params.get("RC_OPTIONS")) & 1 and ap.failsafe.receiver_delivers(ap.time_us)


def _read_channel_pwm(ap: Autopilot, ch: int) -> int:
    pwm = _read_override_pwm(ap, ch)
    if pwm is not None:
        return pwm
    return ap.receiver_pwm(ch) if _read_receiver_has_frames(ap) else 0


def _read_rc_norm(ap: Autopilot, ch: int) -> float:
    if ap.failsafe.active:
        return 0.0
    pwm = _read_override_pwm(ap, ch)
    if pwm is None:
        if not ap.config.rc_schedule or not _read_receiver_has_frames(ap):
            return 0.0
        pwm = ap.receiver_pwm(ch)
    return ap.params.rc_map(ch).norm_from_pwm(pwm)


def _read_is_gcs(ap: Autopilot, sysid: int) -> bool:
    lo_name, hi_name = gcs_sysid_params(ap.firmware)
    lo = int(ap.params.get(lo_name))
    if hi_name is None or int(ap.params.get(hi_name)) <= lo:
        return sysid == lo
    return lo <= sysid <= int(ap.params.get(hi_name))


def _assert_reads_agree(ap: Autopilot) -> None:
    p = ap.params
    for ch in range(1, 17):
        assert ap.override_pwm(ch) == _read_override_pwm(ap, ch), ch
        assert ap.channel_pwm(ch) == _read_channel_pwm(ap, ch), ch
        assert ap.rc_norm(ch) == _read_rc_norm(ap, ch), ch
        assert ap.rc_norm(ch) == _read_rc_norm(ap, ch), ch  # the second mapping of a PWM too
    for sysid in (0, 1, 42, 200, 254, 255):
        assert ap.is_gcs(sysid) == _read_is_gcs(ap, sysid), sysid
    assert ap.overrides_ignored() == bool(int(p.get("RC_OPTIONS")) & 2)
    assert ap._receiver_has_frames() == _read_receiver_has_frames(ap)
    assert ap._bank_demand_rad(0.5) == (
        math.radians(0.5 * p.get("LIM_ROLL_CD") / 100.0)
        if ap.mode in (PlaneMode.FBWA, PlaneMode.FBWB)
        else math.radians(p.get("LIM_ROLL_CD") / 100.0 / 3.0)
    )
    roll, yaw = int(p.get("RCMAP_ROLL")), int(p.get("RCMAP_YAW"))
    if ap.mode == PlaneMode.MANUAL:
        assert ap._surface_commands() == (
            _read_rc_norm(ap, roll) * ap.sim.aileron_full_scale_rad,
            _read_rc_norm(ap, yaw) * RUDDER.limit_rad,
        )


_CHANGED = {
    "RCMAP_ROLL": list(range(1, 17)),
    "RCMAP_YAW": list(range(1, 17)),
    "RCMAP_PITCH": [1, 2, 5],
    "RCMAP_THROTTLE": [1, 3, 6],
    "RC_OPTIONS": [0, 1, 2, 3, 6],
    "RC_OVERRIDE_TIME": [-1.0, 0.0, 0.01, 0.05, 0.5, 3.0],
    "LIM_ROLL_CD": [0, 1500, 4500, 9000],
    "RC1_TRIM": [1200, 1500, 1800],
    "RC1_MAX": [1850, 2000],
    "RC1_MIN": [1000, 1300, 1700],  # some refused (MIN < TRIM < MAX)
    "RC2_REVERSED": [0, 1],
    "RC4_REVERSED": [0, 1],
    "THR_FAILSAFE": [0, 1],
}


@pytest.mark.parametrize("firmware", ["4.6", "4.7"])
def test_parameters_are_read_as_from_the_store_after_every_change(firmware: str) -> None:
    gcs_lo, gcs_hi = gcs_sysid_params(firmware)
    changed = dict(_CHANGED, **{gcs_lo: [1, 42, 200, 255]})
    if gcs_hi is not None:
        changed[gcs_hi] = [0, 42, 254, 255]
    names = sorted(changed)
    rng = np.random.default_rng(21)
    ap = Autopilot(
        AutopilotConfig(
            seed=0,
            firmware=firmware,
            rc_schedule=(StickChange(1, 1700, 0.3), StickChange(4, 1300, 0.6)),
            rc_lost=(ReceiverWindow(1.0, 1.5),),
        )
    )
    ap.start(0.0)
    _assert_reads_agree(ap)
    for _ in range(600):
        op = rng.random()
        if op < 0.35:
            name = names[int(rng.integers(len(names)))]
            values = changed[name]
            value = float(values[int(rng.integers(len(values)))])
            if rng.random() < 0.8:
                send(ap, param_set(name, value))  # PARAM_SET (a refused one changes nothing)
            else:
                try:
                    ap.params.set(name, value)  # or the store set directly
                except ConfigError:
                    pass
        elif op < 0.7:
            chans = [int(v) for v in rng.choice([IGN, 0, 900, 1100, 1499, 1500, 1700, 2100], 8)]
            send(ap, rc(*chans), src=int(rng.choice([GCS, 42, 200, 1])))
        elif op < 0.8:
            mode = [0, 5, 6][int(rng.integers(3))]
            send(ap, cmd(176, 1, mode))
        else:
            ap.advance_to(ap.time_us + 1000 * int(rng.integers(1, 200)), 0.0)
        _assert_reads_agree(ap)


def test_a_param_set_takes_effect_for_the_next_frame_of_its_batch() -> None:
    pacer, _ = lockstep()
    ap = pacer.autopilot
    pacer.on_frames([wire(param_set("RC_OPTIONS", 2)), wire(rc(1900))], 0.001)  # ignored at once
    assert pacer.steps == 1 and ap.surface_commands_rad[0] == 0.0 and ap.sim.surfaces_rad[0] == 0.0
    pacer.on_frames([wire(rc(1900)), wire(param_set("RC_OPTIONS", 0))], 0.002)
    assert pacer.steps == 2  # the step flew the trim, the set then lets the stored 1900 in
    assert ap.sim.surfaces_rad[0] == 0.0 and ap.surface_commands_rad[0] == AILERON.limit_rad
    pacer.on_frames([wire(rc(1700)), wire(param_set("RCMAP_ROLL", 2)), wire(rc(IGN, 1300))], 0.003)
    assert ap.surface_commands_rad[0] == pytest.approx(-0.5 * AILERON.limit_rad)  # RC2's 1300
    assert ap.sim.surfaces_rad[0] > 0.0  # the step flew RC1's 1700


# -- commands -------------------------------------------------------------------------------------
def _ack(replies: list[MAVLinkMessage]) -> MAVLinkMessage:
    (a,) = of_type(replies, "COMMAND_ACK")
    return a


def test_set_message_interval(ap: Autopilot) -> None:
    a = _ack(send(ap, cmd(511, 30, 100_000)))
    assert (a.command, a.result, a.target_system) == (511, dialect.MAV_RESULT_ACCEPTED, GCS)
    out = ap.advance_to(ap.time_us + 1_000_000, 0.0)
    n = 0
    for _ in range(50):
        out = ap.advance_to(ap.time_us + 20_000, 0.0)
        n += len(of_type(out, "ATTITUDE"))
    assert n == 10  # 10 Hz over 1 s
    assert _ack(send(ap, cmd(511, 30, -1))).result == dialect.MAV_RESULT_ACCEPTED
    assert all(not of_type(ap.advance_to(ap.time_us + 20_000, 0.0), "ATTITUDE") for _ in range(20))
    assert _ack(send(ap, cmd(511, 30, 0))).result == dialect.MAV_RESULT_ACCEPTED  # default, 50 Hz
    got = [len(of_type(ap.advance_to(ap.time_us + 20_000, 0.0), "ATTITUDE")) for _ in range(10)]
    assert got == [1] * 10


@pytest.mark.parametrize(
    ("params", "result"),
    [
        ((31, 1000), dialect.MAV_RESULT_DENIED),  # not streamed
        ((30, math.nan), dialect.MAV_RESULT_DENIED),
        ((math.inf, 1000), dialect.MAV_RESULT_DENIED),
        ((30, -5), dialect.MAV_RESULT_DENIED),
        ((30.5, 1000), dialect.MAV_RESULT_DENIED),
        ((0, 500_000), dialect.MAV_RESULT_ACCEPTED),  # HEARTBEAT, on the wall clock
    ],
)
def test_set_message_interval_bad_values(
    ap: Autopilot, params: tuple[float, float], result: int
) -> None:
    assert _ack(send(ap, cmd(511, *params))).result == result


def test_unknown_command_is_unsupported(ap: Autopilot) -> None:
    a = _ack(send(ap, cmd(31000)))
    assert (a.command, a.result) == (31000, dialect.MAV_RESULT_UNSUPPORTED)


def test_command_int_and_request_and_get_interval(ap: Autopilot) -> None:
    ci = dialect.MAVLink_command_int_message(1, 1, 0, 511, 0, 0, 36, 50_000, 0, 0, 0, 0, 0)
    assert _ack(send(ap, ci)).result == dialect.MAV_RESULT_ACCEPTED
    replies = send(ap, cmd(510, 36))
    (mi,) = of_type(replies, "MESSAGE_INTERVAL")
    assert (mi.message_id, mi.interval_us) == (36, 50_000)
    replies = send(ap, cmd(512, 2))
    assert _ack(replies).result == dialect.MAV_RESULT_ACCEPTED
    assert of_type(replies, "SYSTEM_TIME")
    assert _ack(send(ap, cmd(512, 147))).result == dialect.MAV_RESULT_DENIED


def test_arm_disarm(ap: Autopilot) -> None:
    assert ap.heartbeat().base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert _ack(send(ap, cmd(400, 0))).result == dialect.MAV_RESULT_ACCEPTED
    assert not ap.heartbeat().base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert _ack(send(ap, cmd(400, 7))).result == dialect.MAV_RESULT_DENIED


# -- modes ----------------------------------------------------------------------------------------
def test_heartbeat_fields(ap: Autopilot) -> None:
    hb = ap.heartbeat()
    assert hb.type == dialect.MAV_TYPE_FIXED_WING
    assert hb.autopilot == dialect.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == PlaneMode.MANUAL
    assert hb.base_mode & dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED


def test_do_set_mode(ap: Autopilot) -> None:
    custom = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert _ack(send(ap, cmd(176, custom, PlaneMode.FBWA))).result == dialect.MAV_RESULT_ACCEPTED
    assert ap.mode == PlaneMode.FBWA and ap.heartbeat().custom_mode == 5
    assert ap.heartbeat().base_mode & dialect.MAV_MODE_FLAG_STABILIZE_ENABLED
    assert _ack(send(ap, cmd(176, custom, PlaneMode.AUTO))).result == dialect.MAV_RESULT_FAILED
    assert _ack(send(ap, cmd(176, custom, 99))).result == dialect.MAV_RESULT_FAILED
    assert (
        _ack(send(ap, cmd(176, dialect.MAV_MODE_MANUAL_ARMED, 0))).result
        == dialect.MAV_RESULT_DENIED
    )
    assert ap.mode == PlaneMode.FBWA
    a = _ack(send(ap, dialect.MAVLink_set_mode_message(1, custom, PlaneMode.MANUAL)))
    assert (a.command, a.result) == (
        11,
        dialect.MAV_RESULT_ACCEPTED,
    )  # ArduPilot acks SET_MODE as 11
    assert ap.mode == PlaneMode.MANUAL


@pytest.mark.parametrize(("src", "dst"), sorted(MODE_TRANSITIONS))
def test_every_mode_transition(src: PlaneMode, dst: PlaneMode) -> None:
    a = Autopilot(AutopilotConfig(seed=0, initial_mode=src))
    a.start(0.0)
    a.set_mode(dst)
    assert a.mode == dst


@pytest.mark.parametrize("mode", [PlaneMode.AUTO, PlaneMode.STABILIZE, 99])
def test_missing_transition_raises_and_keeps_mode(ap: Autopilot, mode: int) -> None:
    with pytest.raises(ModeError):
        ap.set_mode(mode)
    assert ap.mode == PlaneMode.MANUAL


@pytest.mark.parametrize(
    ("model", "t_check", "tol_deg"), [("thesis-roll", 60.0, 0.25), ("f16-lateral", 30.0, 0.25)]
)
def test_fbwa_flies_the_bank_demand(model: str, t_check: float, tol_deg: float) -> None:
    ap = Autopilot(AutopilotConfig(sim=SimulationConfig(model=model), seed=0))
    ap.start(0.0)
    ap.set_mode(PlaneMode.FBWA)
    send(ap, param_set("RC_OVERRIDE_TIME", -1))
    send(ap, rc(1700))  # half stick: 0.5 * LIM_ROLL_CD 4500 cd = 22.5 deg
    ap.advance_to(int(t_check * 1e6), 0.0)
    assert math.degrees(ap.observation.roll_rad) == pytest.approx(22.5, abs=tol_deg)
    send(ap, param_set("LIM_ROLL_CD", 3000))  # now 15 deg
    ap.advance_to(int(2 * t_check * 1e6), 0.0)
    assert math.degrees(ap.observation.roll_rad) == pytest.approx(15.0, abs=tol_deg)


def test_fbwa_engage_is_bumpless(ap: Autopilot) -> None:
    send(ap, rc(1600))
    settle(ap, 0.5)
    before = ap.surface_commands_rad[0]
    ap.set_mode(PlaneMode.FBWA)
    assert ap.surface_commands_rad[0] == pytest.approx(before)
    ap.advance_to(ap.time_us + 20_000, 0.0)
    assert abs(ap.surface_commands_rad[0] - before) < math.radians(1.0)


# -- telemetry and errors --------------------------------------------------------------------------
def test_streams_at_default_rates(ap: Autopilot) -> None:
    out: list[MAVLinkMessage] = []
    for _ in range(100):  # 2 s, as a realtime caller at each ATTITUDE due time
        out += ap.advance_to(ap.time_us + 20_000, 0.0)
    assert len(of_type(out, "ATTITUDE")) == 100
    assert len(of_type(out, "SERVO_OUTPUT_RAW")) == 20
    assert len(of_type(out, "SYS_STATUS")) == 2
    assert len(of_type(out, "SYSTEM_TIME")) == 2
    assert [m.time_boot_ms for m in of_type(out, "ATTITUDE")] == list(range(20, 2001, 20))
    assert out[-1].get_type() == "ATTITUDE"  # ATTITUDE last among those due together


def test_a_late_caller_gets_the_latest_state_once(ap: Autopilot) -> None:
    out = ap.advance_to(1_000_000, 0.0)
    (att,) = of_type(out, "ATTITUDE")
    assert att.time_boot_ms == 1000


def test_heartbeat_on_the_wall_clock(ap: Autopilot) -> None:
    assert of_type(ap.wall_due(0.5), "HEARTBEAT") == []
    assert len(of_type(ap.wall_due(1.0), "HEARTBEAT")) == 1
    assert of_type(ap.wall_due(1.5), "HEARTBEAT") == []
    assert len(of_type(ap.wall_due(2.0), "HEARTBEAT")) == 1
    assert ap.next_wall_deadline() == pytest.approx(3.0)


def test_rejected_input_counted_and_reported() -> None:
    counters = CodecCounters()
    ap = Autopilot(AutopilotConfig(seed=0), link_counters=counters)
    ap.start(0.0)
    counters.bad_data += 3
    counters.bad_crc += 2
    ap.note_rejected(3)
    texts = of_type(ap.wall_due(0.1), "STATUSTEXT")
    assert len(texts) == 1 and "3 bad frames" in texts[0].text
    ap.note_rejected(1)
    assert of_type(ap.wall_due(0.5), "STATUSTEXT") == []  # at most one report a second
    assert len(of_type(ap.wall_due(1.2), "STATUSTEXT")) == 1
    send(ap, cmd(511, math.nan, 0))
    st = ap.sys_status()
    assert st.errors_comm == 3 + 1
    assert st.errors_count1 == 2  # bad CRC
    assert st.errors_count4 == 1  # values refused


def test_statustext_is_rate_limited(ap: Autopilot) -> None:
    texts = [send(ap, param_set("NO_SUCH", 1.0), wall_s=0.0) for _ in range(20)]
    assert sum(len(t) for t in texts) == 5
    assert ap.counters.statustext_dropped == 15


def test_own_frames_looped_back_are_ignored(ap: Autopilot) -> None:
    frame = wire(cmd(31000), src=1, comp=1)
    assert frame.msg is not None
    assert ap.handle(frame.msg, 0.0).replies == []


# -- lockstep pacer -------------------------------------------------------------------------------
def lockstep(period_us: int = 20_000, **kw: object) -> tuple[LockstepPacer, list[MAVLinkMessage]]:
    sim = SimulationConfig(**kw)  # type: ignore[arg-type]
    ap = Autopilot(AutopilotConfig(sim=sim, seed=5, grid_us=period_us, lockstep=True))
    pacer = LockstepPacer(ap, period_us)
    return pacer, pacer.start(0.0)


def att_times(msgs: list[MAVLinkMessage]) -> list[int]:
    return [m.time_boot_ms for m in of_type(msgs, "ATTITUDE")]


def test_lockstep_start_sends_attitude_at_zero_last() -> None:
    pacer, out = lockstep()
    assert [m.get_type() for m in out][0] == "HEARTBEAT"
    assert out[-1].get_type() == "ATTITUDE" and out[-1].time_boot_ms == 0
    assert pacer.autopilot.time_us == 0


def test_lockstep_one_period_per_accepted_override() -> None:
    pacer, _ = lockstep()
    for k in range(1, 11):
        out = pacer.on_frames([wire(rc(1600))], 0.001 * k)
        assert att_times(out) == [20 * k]
        assert out[-1].get_type() == "ATTITUDE"
    assert pacer.steps == 10 and pacer.autopilot.time_us == 200_000


def test_lockstep_later_overrides_in_the_batch_only_update_the_command() -> None:
    pacer, _ = lockstep()
    out = pacer.on_frames([wire(rc(1600)), wire(rc(1900)), wire(rc(1100))], 0.001)
    assert att_times(out) == [20]
    assert pacer.steps == 1
    assert pacer.autopilot.surface_commands_rad[0] == pytest.approx(-AILERON.limit_rad)


def test_lockstep_does_not_step_on_other_input() -> None:
    pacer, _ = lockstep()
    hb = dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    out = pacer.on_frames([wire(hb), wire(rc(1600), src=42), wire(rc(1600, target=(2, 1)))], 0.001)
    assert att_times(out) == [] and pacer.steps == 0
    bad = Frame(b"\xfd\x01", None, "bad crc")
    assert pacer.on_frames([bad], 0.002) == []


def test_lockstep_resends_unchanged_after_silence() -> None:
    pacer, _ = lockstep()
    pacer.on_frames([wire(rc(1600))], 0.0)
    assert pacer.next_deadline() == pytest.approx(0.5)
    assert att_times(pacer.poll(0.49)) == []
    first = of_type(pacer.poll(0.5), "ATTITUDE")
    assert [m.time_boot_ms for m in first] == [20] and pacer.resends == 1
    again = pacer.autopilot.attitude()
    assert (again.roll, again.rollspeed) == (first[0].roll, first[0].rollspeed)
    assert att_times(pacer.poll(0.7)) == []
    assert att_times(pacer.poll(1.0)) == [20]
    assert pacer.steps == 1
    assert att_times(pacer.on_frames([wire(rc(1600))], 1.1)) == [40]


def test_lockstep_next_deadline_is_the_earliest_wall_clock_business() -> None:
    # oracle: the resend 0.5 s after the last ATTITUDE, HEARTBEAT at 1 Hz from the start, a bad
    # frames report at once and then at most once a second
    pacer, _ = lockstep()  # started at wall 0: HEARTBEAT sent, the next at 1.0
    bad = Frame(b"\xfd\x01", None, "bad crc")
    pacer.on_frames([wire(rc(1600))], 0.0)
    assert pacer.next_deadline() == 0.5  # resend
    pacer.on_frames([bad], 0.3)
    assert pacer.next_deadline() == 0.0  # the first report: due at once
    assert of_type(pacer.poll(0.3), "STATUSTEXT")
    assert pacer.next_deadline() == 0.5
    pacer.on_frames([bad], 0.35)
    assert pacer.next_deadline() == 0.5  # the next report not before 1.3
    assert att_times(pacer.poll(0.5)) == [20]
    assert pacer.next_deadline() == 1.0  # HEARTBEAT and the resend at once: the same time
    assert of_type(pacer.poll(1.0), "HEARTBEAT")
    assert pacer.next_deadline() == pytest.approx(1.3)  # report, before the resend (1.5)
    assert of_type(pacer.poll(1.3), "STATUSTEXT")
    assert pacer.next_deadline() == 1.5


def test_lockstep_attitude_disabled_stops_stepping_until_enabled() -> None:
    pacer, _ = lockstep()
    out = pacer.on_frames([wire(cmd(511, 30, -1)), wire(rc(1600))], 0.0)
    assert att_times(out) == [] and pacer.steps == 1  # the step was allowed by ATTITUDE(0)
    assert pacer.on_frames([wire(rc(1600))], 0.01) == [] and pacer.steps == 1
    out = pacer.on_frames([wire(cmd(511, 30, 20_000))], 0.02)
    assert att_times(out) == [20]  # enabled again: the current state goes out at once
    assert att_times(pacer.on_frames([wire(rc(1600))], 0.03)) == [40]


def test_lockstep_other_streams_fall_due_in_simulated_time() -> None:
    pacer, _ = lockstep()
    out: list[MAVLinkMessage] = []
    for k in range(100):  # 2 s
        out += pacer.on_frames([wire(rc(1500))], 0.001 * k)
    assert len(of_type(out, "SERVO_OUTPUT_RAW")) == 20  # 10 Hz
    assert len(of_type(out, "SYS_STATUS")) == 2
    # wall clock: 0.1 s of it has passed, so only the one said at once to the new peer
    assert len(of_type(out, "HEARTBEAT")) == 1


def test_lockstep_period_accounting_for_an_odd_period() -> None:
    pacer, _ = lockstep(12_500)
    times = [att_times(pacer.on_frames([wire(rc(1500))], 0.0))[0] for _ in range(8)]
    assert times == [
        12,
        25,
        38,
        50,
        62,
        75,
        88,
        100,
    ]  # time_boot_ms rounded as protocol.units.ms_from_s
    assert pacer.autopilot.time_us == 100_000
    assert pacer.autopilot.sim.internal_steps == 8 * 13  # 13 internal steps of 0.96 ms


def test_lockstep_max_time() -> None:
    sim = SimulationConfig()
    ap = Autopilot(AutopilotConfig(sim=sim, seed=0, grid_us=20_000, lockstep=True))
    pacer = LockstepPacer(ap, 20_000, max_time_us=100_000)
    pacer.start(0.0)
    for _ in range(5):
        assert not pacer.finished
        pacer.on_frames([wire(rc(1500))], 0.0)
    assert pacer.finished and ap.time_us == 100_000
    pacer.on_frames([wire(rc(1500))], 0.0)
    assert ap.time_us == 100_000


def test_lockstep_determinism_in_the_pure_core() -> None:
    def run() -> list[tuple[int, float, float]]:
        pacer, out = lockstep(roll_noise_rad=0.01, disturbance=True)
        stream = [(m.time_boot_ms, m.roll, m.rollspeed) for m in of_type(out, "ATTITUDE")]
        for _ in range(500):
            roll = stream[-1][1]
            pwm = int(1500 - 2000 * roll)  # a P controller on the measured roll
            out = pacer.on_frames([wire(rc(pwm))], 0.0)
            stream += [(m.time_boot_ms, m.roll, m.rollspeed) for m in of_type(out, "ATTITUDE")]
        return stream

    a, b = run(), run()
    assert len(a) == 501 and a == b


# -- realtime pacer -------------------------------------------------------------------------------
def test_realtime_pacer_follows_the_wall_clock() -> None:
    ap = Autopilot(AutopilotConfig(seed=0))
    pacer = RealtimePacer(ap)
    out = pacer.start(100.0)
    assert att_times(out) == [0]
    assert pacer.next_deadline() == pytest.approx(100.02)
    assert att_times(pacer.poll(100.0199999999)) == [20]  # rounded to the microsecond
    assert att_times(pacer.poll(100.0305)) == []
    assert ap.time_us == 30_000  # floored to the 1 ms grid
    assert att_times(pacer.poll(101.0)) == [1000]  # late: the latest state, once
    assert pacer.next_deadline() == pytest.approx(101.02)


def test_realtime_pacer_applies_overrides_at_the_current_time() -> None:
    ap = Autopilot(AutopilotConfig(seed=0))
    pacer = RealtimePacer(ap, max_time_us=2_000_000)
    pacer.start(0.0)
    pacer.on_frames([wire(rc(1900))], 0.5)
    assert ap.time_us == 500_000
    pacer.poll(1.5)
    assert servo1(ap) == 1900
    pacer.poll(5.0)
    assert pacer.finished and ap.time_us == 2_000_000


# -- hostile values ---------------------------------------------------------------------------------
_INT_RANGES = {
    "uint8_t": (0, 255),
    "int8_t": (-128, 127),
    "uint16_t": (0, 65535),
    "int16_t": (-32768, 32767),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "uint8_t_mavlink_version": (0, 255),
}
_FLOATS = [math.nan, math.inf, -math.inf, 0.0, -1.0, 1e30, -1e-30, 3.0, 511.0, 176.0, 20_000.0]


def _random_message(name: str, rng: np.random.Generator) -> MAVLinkMessage:
    cls = dialect.mavlink_map[getattr(dialect, f"MAVLINK_MSG_ID_{name}")]
    alens = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = []
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if ftype == "char":
            args.append(bytes(rng.integers(0, 256, size=alens[fname], dtype=np.uint8)))
        elif ftype in ("float", "double"):
            args.append(
                _FLOATS[int(rng.integers(len(_FLOATS)))]
                if rng.random() < 0.7
                else float(rng.normal() * 1e4)
            )
        else:
            lo, hi = _INT_RANGES[ftype]
            special = [lo, hi, 0, 1, 65534, 65535, 511, 176, 30, 1500]
            v = (
                special[int(rng.integers(len(special)))]
                if rng.random() < 0.5
                else int(rng.integers(lo, hi, endpoint=True))
            )
            args.append(min(hi, max(lo, v)))
    return cls(*args)


def test_fuzzed_messages_never_raise() -> None:
    rng = np.random.default_rng(11)
    ap = Autopilot(AutopilotConfig(seed=0, sim=SimulationConfig(model="f16-lateral")))
    pacer = LockstepPacer(ap, 20_000)
    pacer.start(0.0)
    names = [
        "RC_CHANNELS_OVERRIDE", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_REQUEST_READ",
        "PARAM_REQUEST_LIST", "PARAM_SET", "HEARTBEAT",
    ]  # fmt: skip
    for k in range(3000):
        msg = _random_message(names[k % len(names)], rng)
        if hasattr(msg, "target_system") and rng.random() < 0.8:
            msg.target_system = 1
        if hasattr(msg, "param_id") and rng.random() < 0.5:
            msg.param_id = PARAMS[int(rng.integers(len(PARAMS)))].name.encode()
        frame = wire(msg, src=GCS if rng.random() < 0.8 else int(rng.integers(1, 255)))
        pacer.on_frames([frame], 0.001 * k)
        pacer.poll(0.001 * k)
    for m in ap.advance_to(ap.time_us + 1_000_000, 10.0) + [
        ap.sys_status(),
        ap.heartbeat(),
        ap.attitude(),
    ]:
        m.pack(dialect.MAVLink(None, 1, 1))  # everything we built is still sendable
    obs = ap.observation
    assert all(math.isfinite(v) for v in (obs.roll_rad, obs.rollspeed_rad_s, obs.yaw_rad))
    assert ap.counters.messages == 3000
    assert ap.counters.values_rejected > 0 and pacer.steps > 0  # the fuzz reached the handlers
