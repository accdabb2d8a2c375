"""MANUAL_CONTROL as ArduPlane takes it: y onto the roll channel through the override path, from the
ground station id, addressed to us, with the override timeout; and as lockstep's control message.

Oracle: ``GCS_MAVLINK_Plane::handle_manual_control_axes`` and ``GCS_MAVLINK::manual_override``:
pwm = RCn_MIN + (RCn_MAX - RCn_MIN) (v + 1000) / 2000 for y/x/r (x reversed), (v + 0) / 1000 for z;
INT16_MAX releases the channel; ``handle_manual_control`` needs ``target`` == our system id.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink)
from plantsim.autopilot import Autopilot, AutopilotConfig
from plantsim.pacing import LockstepPacer
from plantsim.rc import manual_control_pwm
from protocol.codec import Codec
from protocol.ids import PlaneMode
from protocol.mavlink import MAVLinkMessage, dialect

from pymavlink import mavutil  # isort: skip

from conftest import free_udp_port  # noqa: E402
from procs import ENV  # noqa: E402

INT16_MAX = 32767


def wire(msg: MAVLinkMessage, src: int = 255, comp: int = 191) -> MAVLinkMessage:
    mav = dialect.MAVLink(None, srcSystem=src, srcComponent=comp)
    (frame,) = Codec(1, 1).feed(bytes(msg.pack(mav)))
    assert frame.ok and frame.msg is not None
    return frame.msg


def mc(y: int, x: int = 0, z: int = 500, r: int = 0, target: int = 1) -> MAVLinkMessage:
    return dialect.MAVLink_manual_control_message(target, x, y, z, r, 0)


@pytest.mark.parametrize(
    ("v", "offset", "scaler", "rev", "pwm"),
    [
        (0, 1000, 2000.0, False, 1500),
        (1000, 1000, 2000.0, False, 1900),
        (-1000, 1000, 2000.0, False, 1100),
        (500, 1000, 2000.0, False, 1700),
        (500, 1000, 2000.0, True, 1300),  # x is reversed
        (333, 1000, 2000.0, False, 1633),  # 1100 + 800 * 1333 / 2000 = 1633.2, truncated
        (500, 0, 1000.0, False, 1500),  # z: 0..1000
        (INT16_MAX, 1000, 2000.0, False, 0),  # released
    ],
)
def test_manual_override_mapping(v: int, offset: int, scaler: float, rev: bool, pwm: int) -> None:
    assert manual_control_pwm(v, offset, scaler, rev, 1100, 1900) == pwm


def plane(**kw: object) -> Autopilot:
    ap = Autopilot(AutopilotConfig(seed=0, **kw))  # type: ignore[arg-type]
    ap.start(0.0)
    return ap


def test_y_drives_the_roll_channel_and_times_out() -> None:
    ap = plane()
    ap.handle(wire(mc(500)), 0.0)
    assert ap.rc.raw(1) == 1700 and ap.rc.raw(3) == 1500
    ap.advance_to(1_000_000, 0.0)
    assert ap.servo_pwm()[0] == 1700
    assert ap.counters.manual_control_accepted == 1
    ap.advance_to(4_000_000, 0.0)  # RC_OVERRIDE_TIME 3 s, the same path as RC_CHANNELS_OVERRIDE
    assert ap.servo_pwm()[0] == 1500


@pytest.mark.parametrize(("src", "target"), [(42, 1), (255, 0), (255, 2)])
def test_only_from_the_gcs_and_for_us(src: int, target: int) -> None:
    ap = plane()
    ap.handle(wire(mc(500, target=target), src=src), 0.0)
    ap.advance_to(1_000_000, 0.0)
    assert ap.servo_pwm()[0] == 1500
    assert ap.counters.overrides_ignored == 1


def test_keeps_rc_failsafe_away_without_receiver() -> None:
    # z = 500 puts the throttle channel at 1500 > THR_FS_VALUE: valid input, as a joystick is
    ap = plane(rc_receiver=False)
    for _ in range(300):
        ap.handle(wire(mc(250)), 0.0)
        ap.advance_to(ap.time_us + 20_000, 0.0)
    assert ap.mode == PlaneMode.MANUAL and not ap.failsafe.rc_failsafe
    assert ap.servo_pwm()[0] == 1600


def test_lockstep_steps_on_manual_control() -> None:
    ap = Autopilot(AutopilotConfig(seed=0, grid_us=20_000, lockstep=True))
    pacer = LockstepPacer(ap, 20_000)
    pacer.start(0.0)
    frame = Codec(1, 1).feed(bytes(mc(500).pack(dialect.MAVLink(None, 255, 191))))
    for k in range(50):
        out = pacer.on_frames(frame, 0.001 * k)
        assert [m.get_type() for m in out][-1] == "ATTITUDE"
    assert pacer.steps == 50 and ap.time_us == 1_000_000


def test_lockstep_step_flown_with_manual_control_by_a_process() -> None:
    """A real plantsim in lockstep, driven only by MANUAL_CONTROL over UDP: a 20 s step."""
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=191)
    p = subprocess.Popen(
        [sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}",
         "--clock", "lockstep", "--max-time", "20", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    try:
        rolls = []
        last_t = -1
        while True:
            m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=10)
            if m is None:
                break
            if m.time_boot_ms == last_t:
                continue  # a resend
            last_t = m.time_boot_ms
            rolls.append((m.time_boot_ms, m.roll))
            y = 0 if m.time_boot_ms < 1000 else 200  # a 4.3 deg aileron step at 1 s
            conn.mav.manual_control_send(1, 0, y, 500, 0, 0)
        rc = p.wait(20)
    finally:
        if p.poll() is None:
            p.terminate()
            p.wait(10)
        conn.close()
    assert rc == 0
    times = [t for t, _ in rolls]
    assert times[:3] == [0, 20, 40] and times[-1] == 20_000  # one step per MANUAL_CONTROL
    assert len(times) == 1001
    before = [r for t, r in rolls if t <= 1000]
    after = [r for t, r in rolls if t >= 15_000]
    assert max(abs(r) for r in before) < 1e-9
    # the aileron step moved the open-loop plant (its response is checked in the dynamics tests)
    assert min(abs(r) for r in after) > 0.01
