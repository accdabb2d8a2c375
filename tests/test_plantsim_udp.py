"""plantsim as a real subprocess over real UDP (and TCP) on 127.0.0.1, with a pymavlink peer as the GCS."""

from __future__ import annotations

import math
import os
import queue
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import pytest

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink.mavutil)
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.params import PARAMS, ParamType

from pymavlink import mavutil  # isort: skip
from pymavlink.generator import mavcrc  # isort: skip

from conftest import free_tcp_port, free_udp_port  # noqa: E402

PLANT = [sys.executable, "-m", "plantsim.cli"]
ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
GCS_SYSID = 255
START_TIMEOUT = 20.0  # first HEARTBEAT after spawning (interpreter + numpy/scipy imports)


# -- harness ---------------------------------------------------------------------------------------
class Plant:
    """A plantsim subprocess; stderr lines are collected on a thread."""

    def __init__(self, *args: str) -> None:
        self.args = list(args)
        self.proc = subprocess.Popen(
            [*PLANT, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.stderr: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr.append(line)
            self.lines.put(line)

    def wait_line(self, needle: str, timeout: float = START_TIMEOUT) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            if needle in line:
                return line
        raise AssertionError(f"no line with {needle!r} on stderr; got {self.stderr!r}")

    def finish(self, timeout: float = 10.0) -> int:
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)
            raise
        self._reader.join(timeout=5)
        return rc

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


class Gcs:
    """A pymavlink ground station listening on a UDP port (plantsim sends there with udpout)."""

    def __init__(self, connect: str, sysid: int = GCS_SYSID, **kw: object) -> None:
        self.conn = mavutil.mavlink_connection(
            connect, source_system=sysid, source_component=190, **kw
        )

    def recv(
        self,
        types: str | list[str] | None = None,
        timeout: float = 3.0,
        cond: Callable[[MAVLinkMessage], bool] | None = None,
    ) -> MAVLinkMessage | None:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
            if m is not None and m.get_srcSystem() == 1 and (cond is None or cond(m)):
                return m

    def drain(self) -> None:
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def send_as(self, sysid: int, msg: MAVLinkMessage) -> None:
        """Send ``msg`` framed with another source system id."""
        mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.conn.write(bytes(msg.pack(mav)))

    def override(self, *chans: int, sysid: int = GCS_SYSID) -> None:
        low = list(chans[:8]) + [65535] * (8 - len(chans[:8]))
        high = list(chans[8:]) + [0] * (10 - len(chans[8:]))
        self.send_as(sysid, dialect.MAVLink_rc_channels_override_message(1, 1, *low, *high))

    def command(self, command: int, *params: float) -> MAVLinkMessage | None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        return self.recv("COMMAND_ACK", cond=lambda m: m.command == command)

    def param_set(self, name: str, value: float) -> MAVLinkMessage | None:
        self.conn.mav.param_set_send(1, 1, name.encode(), value, ParamType.REAL32)
        return self.recv("PARAM_VALUE", cond=lambda m: m.param_id == name)

    def servo1_reaches(self, pwm: int, timeout: float = 3.0) -> bool:
        return self.recv("SERVO_OUTPUT_RAW", timeout, lambda m: m.servo1_raw == pwm) is not None

    def close(self) -> None:
        self.conn.close()


@pytest.fixture(scope="module")
def realtime() -> Iterator[tuple[Plant, Gcs]]:
    port = free_udp_port()
    gcs = Gcs(f"udpin:127.0.0.1:{port}")
    plant = Plant("--connect", f"udpout:127.0.0.1:{port}", "--max-time", "300")
    try:
        assert gcs.recv("HEARTBEAT", START_TIMEOUT) is not None
        yield plant, gcs
    finally:
        plant.stop()
        gcs.close()


@pytest.fixture
def rt(realtime: tuple[Plant, Gcs]) -> Iterator[Gcs]:
    """The shared realtime plant, with overrides released and parameters restored after the test."""
    _plant, gcs = realtime
    gcs.drain()
    yield gcs
    for name, value in (
        ("RC_OVERRIDE_TIME", 3.0),
        ("RCMAP_ROLL", 1),
        ("RC1_REVERSED", 0),
        ("MAV_GCS_SYSID", 255),
    ):
        assert gcs.param_set(name, value) is not None
    gcs.override(*([0] * 8), *([65534] * 8))
    gcs.command(176, dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)
    gcs.command(511, 30, 0)
    assert gcs.servo1_reaches(1500)  # the surface is back at trim before the next test looks


def arrival_rate_hz(gcs: Gcs, seconds: float) -> tuple[float, list[int]]:
    times: list[float] = []
    boot: list[int] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = gcs.recv("ATTITUDE", timeout=end - time.monotonic())
        if m is not None:
            times.append(time.monotonic())
            boot.append(m.time_boot_ms)
    assert len(times) > 3
    # the rate is 1 / median arrival period: robust to a rare scheduler stall on a shared box
    # (a stall drops the stale ATTITUDEs, so a mean over a short window would read it as a low rate)
    periods = sorted(b - a for a, b in zip(times, times[1:], strict=False))
    mean_rate = (len(times) - 1) / (times[-1] - times[0])
    median_rate = 1.0 / periods[len(periods) // 2]
    assert mean_rate == pytest.approx(median_rate, rel=0.3)
    return median_rate, boot


# -- realtime plant -------------------------------------------------------------------------------
def test_heartbeat_fields_and_rate(rt: Gcs) -> None:
    beats = []
    for _ in range(2):
        hb = rt.recv("HEARTBEAT", 3.0)
        assert hb is not None
        beats.append((time.monotonic(), hb))
    for _, hb in beats:
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert hb.type == dialect.MAV_TYPE_FIXED_WING
        assert hb.autopilot == dialect.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.custom_mode == 0  # MANUAL
        assert hb.base_mode & dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert hb.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert rt.conn.mavlink20()
    gaps = [b[0] - a[0] for a, b in zip(beats, beats[1:], strict=False)]
    assert all(0.7 < g < 1.5 for g in gaps), gaps  # 1 Hz on the wall clock


def test_attitude_rate_after_set_message_interval(rt: Gcs) -> None:
    ack = rt.command(511, dialect.MAVLINK_MSG_ID_ATTITUDE, 40_000)  # 25 Hz
    assert ack is not None and ack.result == dialect.MAV_RESULT_ACCEPTED
    rt.recv("ATTITUDE", 1.0)
    rate, boot = arrival_rate_hz(rt, 2.0)
    assert rate == pytest.approx(25.0, rel=0.10)
    # simulated time advances 40 ms per ATTITUDE (each carries the state when it is sent)
    steps = sorted(b - a for a, b in zip(boot, boot[1:], strict=False))
    assert steps[len(steps) // 2] == pytest.approx(40, abs=2)
    ack = rt.command(511, dialect.MAVLINK_MSG_ID_ATTITUDE, 0)  # back to the default, 50 Hz
    assert ack is not None and ack.result == dialect.MAV_RESULT_ACCEPTED
    rt.recv("ATTITUDE", 1.0)
    rate, _ = arrival_rate_hz(rt, 2.0)
    assert rate == pytest.approx(50.0, rel=0.10)


def test_attitude_is_si(rt: Gcs) -> None:
    m = rt.recv("ATTITUDE", 2.0)
    assert m is not None and abs(m.roll) < 1.0 and isinstance(m.time_boot_ms, int)


def test_command_acks(rt: Gcs) -> None:
    ack = rt.command(31000)
    assert ack is not None and ack.result == dialect.MAV_RESULT_UNSUPPORTED
    ack = rt.command(511, 147, 100_000)  # BATTERY_STATUS: not streamed
    assert ack is not None and ack.result == dialect.MAV_RESULT_DENIED
    ack = rt.command(511, 30, math.nan)
    assert ack is not None and ack.result == dialect.MAV_RESULT_DENIED


def test_params_read_and_set(rt: Gcs) -> None:
    rt.conn.mav.param_request_read_send(1, 1, b"RC1_TRIM", -1)
    pv = rt.recv("PARAM_VALUE", cond=lambda m: m.param_id == "RC1_TRIM")
    assert pv is not None and pv.param_value == 1500 and pv.param_type == ParamType.INT16
    rt.conn.mav.param_request_read_send(1, 1, b"", 0)
    pv0 = rt.recv("PARAM_VALUE", cond=lambda m: m.param_index == 0)
    assert pv0 is not None and pv0.param_id == PARAMS[0].name
    rt.conn.mav.param_request_list_send(1, 1)
    seen: dict[str, float] = {}
    deadline = time.monotonic() + 5.0
    while len(seen) < len(PARAMS) and time.monotonic() < deadline:
        m = rt.recv("PARAM_VALUE", timeout=deadline - time.monotonic())
        if m is not None:
            seen[m.param_id] = m.param_value
            assert m.param_count == len(PARAMS)
    assert set(seen) == {p.name for p in PARAMS}
    assert seen["RCMAP_ROLL"] == 1 and seen["MAV_GCS_SYSID"] == 255 and seen["LIM_ROLL_CD"] == 4500
    assert seen["RC_OVERRIDE_TIME"] == pytest.approx(3.0)
    # set, and the value is used: RC1_REVERSED flips the aileron
    pv = rt.param_set("RC1_REVERSED", 1)
    assert pv is not None and pv.param_value == 1
    rt.override(1700)
    assert rt.servo1_reaches(1300)
    pv = rt.param_set("RC1_REVERSED", 0)
    rt.override(1700)
    assert rt.servo1_reaches(1700)
    pv = rt.param_set("RC1_MIN", 1700)  # would break MIN < TRIM: refused, current value answered
    assert pv is not None and pv.param_value == 1100


def test_override_sysid_gate_ignore_release(rt: Gcs) -> None:
    rt.override(1800, sysid=42)  # not MAV_GCS_SYSID
    assert rt.recv("SERVO_OUTPUT_RAW", 0.8, lambda m: m.servo1_raw != 1500) is None
    rt.override(1700)
    assert rt.servo1_reaches(1700)
    rt.override(65535, 1600)  # channel 1 ignored
    assert rt.recv("SERVO_OUTPUT_RAW", 0.6, lambda m: m.servo1_raw != 1700) is None
    rt.override(0)  # channel 1 released: back to trim
    assert rt.servo1_reaches(1500)


def test_sysid_mygcs_moves_the_gate(rt: Gcs) -> None:
    assert rt.param_set("MAV_GCS_SYSID", 42) is not None
    rt.override(1700)  # from 255: ignored now
    assert rt.recv("SERVO_OUTPUT_RAW", 0.8, lambda m: m.servo1_raw != 1500) is None
    rt.override(1300, sysid=42)
    assert rt.servo1_reaches(1300)


def test_override_timeout_back_to_trim(rt: Gcs) -> None:
    assert rt.param_set("RC_OVERRIDE_TIME", 0.6) is not None
    t_sent = time.monotonic()
    rt.override(1700)
    assert rt.servo1_reaches(1700, 1.0)
    assert rt.recv("SERVO_OUTPUT_RAW", 2.0, lambda m: m.servo1_raw < 1700) is not None
    assert time.monotonic() - t_sent >= 0.55  # not before RC_OVERRIDE_TIME
    assert rt.servo1_reaches(1500, 2.0)


def test_channels_9_to_18_over_udp(rt: Gcs) -> None:
    assert rt.param_set("RCMAP_ROLL", 9) is not None
    ignore_low = [65535] * 8
    rt.override(*ignore_low, 1700)
    assert rt.servo1_reaches(1700)
    rt.override(*ignore_low, 0)  # 0 ignores on 9-18
    rt.override(*ignore_low, 65535)  # and so does 65535
    assert rt.recv("SERVO_OUTPUT_RAW", 0.6, lambda m: m.servo1_raw != 1700) is None
    rt.override(*ignore_low, 65534)  # release
    assert rt.servo1_reaches(1500)


def test_mode_change(rt: Gcs) -> None:
    custom = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    ack = rt.command(176, custom, 5)
    assert ack is not None and ack.result == dialect.MAV_RESULT_ACCEPTED
    assert rt.recv("HEARTBEAT", 3.0, lambda m: m.custom_mode == 5) is not None
    ack = rt.command(176, custom, 10)  # AUTO: not flown here
    assert ack is not None and ack.result == dialect.MAV_RESULT_FAILED
    rt.conn.mav.set_mode_send(1, custom, 0)
    ack = rt.recv("COMMAND_ACK", cond=lambda m: m.command == dialect.MAVLINK_MSG_ID_SET_MODE)
    assert ack is not None and ack.result == dialect.MAV_RESULT_ACCEPTED
    assert rt.recv("HEARTBEAT", 3.0, lambda m: m.custom_mode == 0) is not None


def _raw_frame(msgid: int, payload: bytes, crc_extra: int = 0) -> bytes:
    hdr = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, GCS_SYSID, 190, msgid & 0xFFFF, msgid >> 16
    )
    crc = mavcrc.x25crc(hdr[1:] + payload)
    crc.accumulate(struct.pack("B", crc_extra))
    return hdr + payload + struct.pack("<H", crc.crc)


def test_junk_is_counted_and_skipped(rt: Gcs) -> None:
    before = rt.recv("SYS_STATUS", 3.0)
    assert before is not None
    mav = dialect.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
    good = bytes(dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav))
    junk = [
        b"\x00\x01garbage",  # bad prefix
        good[:-1] + bytes([good[-1] ^ 0xFF]),  # bad CRC
        good[:9],  # truncated
        _raw_frame(60000, b"\x01\x02\x03"),  # unknown message id
        b"\xfd" + os.urandom(40),
        bytes(
            dialect.MAVLink_command_long_message(
                1, 1, 511, 0, math.inf, math.nan, 0, 0, 0, 0, 0
            ).pack(mav)
        ),
    ]
    for j in junk:
        rt.conn.write(j)
    text = rt.recv("STATUSTEXT", 3.0, lambda m: "bad frames" in m.text)
    assert text is not None
    st = rt.recv("SYS_STATUS", 3.0, lambda m: m.errors_comm >= before.errors_comm + 5)
    assert st is not None and st.errors_count1 >= 1 and st.errors_count2 >= 1
    rt.conn.mav.param_request_read_send(1, 1, b"RC1_MAX", -1)  # still serving
    assert rt.recv("PARAM_VALUE", cond=lambda m: m.param_id == "RC1_MAX") is not None


# -- lockstep -------------------------------------------------------------------------------------
def _lockstep_pair(*extra: str) -> tuple[Plant, Gcs]:
    port = free_udp_port()
    gcs = Gcs(f"udpin:127.0.0.1:{port}")
    plant = Plant("--connect", f"udpout:127.0.0.1:{port}", "--clock", "lockstep", *extra)
    return plant, gcs


def test_lockstep_period_accounting() -> None:
    plant, gcs = _lockstep_pair("--period", "0.02", "--max-time", "100")
    try:
        a0 = gcs.recv("ATTITUDE", START_TIMEOUT)
        assert a0 is not None and a0.time_boot_ms == 0  # the first ATTITUDE, t = 0, at start
        again = gcs.recv("ATTITUDE", 1.5)  # silence: the same ATTITUDE again after 0.5 s
        assert again is not None and again.time_boot_ms == 0 and again.roll == a0.roll
        gcs.override(1500, sysid=42)  # not accepted: no step
        assert gcs.recv("ATTITUDE", 0.3, lambda m: m.time_boot_ms != 0) is None
        servos = []
        for k in range(1, 26):
            gcs.override(1900)
            while True:
                m = gcs.recv(["ATTITUDE", "SERVO_OUTPUT_RAW"], 2.0)
                assert m is not None
                if m.get_type() == "SERVO_OUTPUT_RAW":
                    servos.append(m)
                elif m.time_boot_ms != 20 * (k - 1):
                    break
            assert m.time_boot_ms == 20 * k  # exactly one period per accepted override
        # SERVO_OUTPUT_RAW at 10 Hz of simulated time: every 5th period
        assert [s.time_usec for s in servos] == [100_000, 200_000, 300_000, 400_000, 500_000]
        # after 0.5 s the 80 deg/s aileron has reached 21.5 deg (0.27 s), the lag the rest
        assert servos[-1].servo1_raw == 1900
    finally:
        plant.stop()
        gcs.close()


def _fly_lockstep(
    seed: int, max_time: str, *extra: str
) -> tuple[list[tuple[int, float, float]], float, Plant]:
    plant, gcs = _lockstep_pair("--seed", str(seed), "--max-time", max_time, *extra)
    stream: list[tuple[int, float, float]] = []
    t0 = None
    try:
        last = None
        end_ms = int(float(max_time) * 1000)
        while True:
            m = gcs.recv("ATTITUDE", START_TIMEOUT if t0 is None else 5.0)
            assert m is not None, "lockstep stalled"
            if t0 is None:
                t0 = time.monotonic()
            if m.time_boot_ms == last:
                continue  # a resend; this client answers each new ATTITUDE once
            last = m.time_boot_ms
            stream.append((m.time_boot_ms, m.roll, m.rollspeed))
            if m.time_boot_ms >= end_ms:
                break
            pwm = max(1100, min(1900, int(1500 + 400 * (math.radians(10.0) - m.roll) * 2.0)))
            gcs.override(pwm)
        wall = time.monotonic() - t0
        assert plant.finish(10.0) == 0
    finally:
        plant.stop()
        gcs.close()
    return stream, wall, plant


def test_lockstep_determinism_and_speed() -> None:
    noisy = ("--noise-deg", "0.5", "--disturbance")
    a, wall_a, plant_a = _fly_lockstep(7, "60", *noisy)
    b, wall_b, _ = _fly_lockstep(7, "60", *noisy)
    assert len(a) == 3001 and [t for t, _, _ in a] == list(range(0, 60_001, 20))
    assert a == b  # same seed, same inputs: identical ATTITUDE streams
    assert wall_a < 10.0 and wall_b < 10.0  # 60 simulated s at 50 Hz well under 10 s of wall time
    summary = plant_a.stderr[-1]
    assert "exit (max-time): 3000 steps" in summary and "60.000 s simulated" in summary
    c, _, _ = _fly_lockstep(8, "2", *noisy)
    assert c != a[: len(c)]  # another seed, another run


# -- CLI ------------------------------------------------------------------------------------------
def test_help_explains_every_option() -> None:
    out = subprocess.run([*PLANT, "--help"], capture_output=True, text=True, env=ENV, timeout=30)
    assert out.returncode == 0
    for opt in (
        "--connect",
        "--model",
        "--clock",
        "--period",
        "--seed",
        "--noise-deg",
        "--disturbance",
        "--max-time",
        "--quiet",
        "thesis-roll",
        "f16-lateral",
        "lockstep",
        "realtime",
    ):
        assert opt in out.stdout, opt


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--connect", "bogus"], "--connect"),
        (["--connect", "udpout:127.0.0.1:notaport"], "--connect"),
        (["--connect", "udpout:127.0.0.1:70000"], "--connect"),
        (["--connect", "tcp:127.0.0.1:1"], "--connect"),  # refused
        (["--connect", "/dev/nonexistent-serial"], "--connect"),
        (["--period", "5"], "--period"),
        (["--period", "0"], "--period"),
        (["--noise-deg", "nan"], "--noise-deg"),
        (["--model", "f22"], "--model"),
        (["--max-time", "-1"], "--max-time"),
    ],
)
def test_bad_options_exit_2_with_a_message(args: list[str], needle: str) -> None:
    out = subprocess.run([*PLANT, *args], capture_output=True, text=True, env=ENV, timeout=30)
    assert out.returncode == 2
    assert needle in out.stderr
    assert "Traceback" not in out.stderr


def test_port_in_use_exits_2() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        out = subprocess.run(
            [*PLANT, "--connect", f"udpin:127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            env=ENV,
            timeout=30,
        )
    assert out.returncode == 2
    assert "already in use" in out.stderr and "--connect" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize(
    ("clock", "sig"),
    [("realtime", signal.SIGTERM), ("realtime", signal.SIGINT), ("lockstep", signal.SIGTERM)],
)
def test_signals_exit_cleanly(clock: str, sig: signal.Signals) -> None:
    port = free_udp_port()
    plant = Plant("--connect", f"udpout:127.0.0.1:{port}", "--clock", clock)
    try:
        ready = plant.wait_line(f"plantsim: thesis-roll, {clock}")
        assert f"udpout:127.0.0.1:{port}" in ready
        plant.proc.send_signal(sig)
        assert plant.finish(10.0) == 0
        assert "exit (stopped)" in plant.stderr[-1]
    finally:
        plant.stop()


def test_quiet_prints_nothing() -> None:
    port = free_udp_port()
    out = subprocess.run(
        [*PLANT, "--connect", f"udpout:127.0.0.1:{port}", "--quiet", "--max-time", "0.2"],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=30,
    )
    assert out.returncode == 0 and out.stderr == ""


def test_udpin_and_f16_lateral() -> None:
    port = free_udp_port()
    plant = Plant("--connect", f"udpin:127.0.0.1:{port}", "--model", "f16-lateral")
    gcs = Gcs(f"udpout:127.0.0.1:{port}")
    try:
        plant.wait_line("plantsim: f16-lateral")
        hb = None
        deadline = time.monotonic() + 10.0
        while hb is None and time.monotonic() < deadline:
            gcs.conn.mav.heartbeat_send(
                dialect.MAV_TYPE_GCS, dialect.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
            hb = gcs.recv("HEARTBEAT", 0.3)
        assert hb is not None
        gcs.override(1900)
        assert gcs.servo1_reaches(1900)
        # positive aileron rolls this airframe left (phi/aileron DC gain < 0)
        assert gcs.recv("ATTITUDE", 3.0, lambda m: m.roll < math.radians(-1.0)) is not None
    finally:
        plant.stop()
        gcs.close()


def test_tcpin_serves_successive_clients() -> None:
    port = free_tcp_port()
    plant = Plant("--connect", f"tcpin:127.0.0.1:{port}")
    try:
        plant.wait_line("plantsim: thesis-roll")
        for _ in range(2):
            gcs = Gcs(f"tcp:127.0.0.1:{port}", retries=20, reconnect_delay=0.1)
            try:
                gcs.conn.mav.param_request_read_send(1, 1, b"RC1_MAX", -1)
                assert gcs.recv("PARAM_VALUE", 3.0, lambda m: m.param_id == "RC1_MAX") is not None
                assert gcs.recv("ATTITUDE", 3.0) is not None
            finally:
                gcs.close()
            time.sleep(0.2)  # let the plant see the client go before the next one connects
    finally:
        plant.stop()
