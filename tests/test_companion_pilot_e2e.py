"""Real processes: the engage switch (plantsim --rc-channel), the heartbeat policy with the plant's GCS
failsafe on, a dry run that sends nothing, and MANUAL_CONTROL flying a step in lockstep.

Oracles: the plant's own behaviour as ArduPlane's (RC_CHANNELS reports the receiver, GCS failsafe
after FS_LONG_TIMEOUT without ground station traffic, RTL = mode 11), its exit line's count of
accepted overrides, and for MANUAL_CONTROL the same flight flown with RC_CHANNELS_OVERRIDE (the y
sent is the exact inverse of ArduPlane's mapping, so the surfaces, and the lockstep flight, are
identical).
"""

from __future__ import annotations

import json
import re
import signal
import socket
import threading
import time

from conftest import free_udp_port
from mcap.reader import make_reader
from procs import companion, plant
from strict_records import validate_strict

from protocol import topics
from protocol.codec import Codec
from protocol.mavlink import dialect as d
from tools.logs.analyze import analyze_flight


def _read(path):
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, json.loads(m.data) if c.message_encoding == "json" else None)
                for _s, c, m in make_reader(f).iter_messages()]


def _modes(msgs):
    return [(lt, dd["data"]) for t, lt, dd in msgs if t == topics.EVENTS and dd["kind"] == "mode"]


def _plant_overrides(pl) -> int:
    return int(re.search(r"overrides (\d+)", "\n".join(pl.lines)).group(1))


def test_engage_switch_engages_and_releases_at_once(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "realtime", "--controller", "pi", "--duration", "0", "--engage-channel", "7",
                     "--record", str(rec))
    time.sleep(0.3)
    pl = plant(port, "--clock", "realtime", "--rc-channel", "7=1900@1.5", "--rc-channel", "7=1100@3.5")
    try:
        w = comp.wait_line("consent: waiting: RC7 at 1500 us, not above 1800", 20)  # said once, then engaged
        i = comp.wait_line("ENGAGED on ENGAGE_OK", 20, start=w)
        comp.wait_line("consent: RC7 at 1100 us", 10, start=i)
        time.sleep(0.5)
        comp.signal(signal.SIGTERM)
        assert comp.wait(20) == 0
    finally:
        comp.stop()
        pl.stop()
    msgs = _read(rec)
    modes = _modes(msgs)
    (t_on, on), = [(lt, m) for lt, m in modes if m["event"] == "ENGAGE_OK"]
    assert on["values"]["engage_pwm"] == 1900 and "RC7 at 1900 us" in on["reason"]
    (t_off, off), = [(lt, m) for lt, m in modes if m["event"] == "CONSENT_LOST"]
    assert off["values"]["source"] == "engage-switch" and off["to"] == "STANDBY"
    rc7 = [(lt, dd["chan7_raw"]) for t, lt, dd in msgs if t == "mavlink/rx/RC_CHANNELS"]
    first_high = next(lt for lt, v in rc7 if v == 1900)
    first_low = next(lt for lt, v in rc7 if v == 1100)
    assert t_on >= first_high  # never engaged before the switch was seen high
    ov = [(lt, dd["chan1_raw"]) for t, lt, dd in msgs if t == "mavlink/tx/RC_CHANNELS_OVERRIDE"]
    release = next(lt for lt, v in ov if v == 0 and lt >= first_low)
    print(f"\nengage switch: released {(release - first_low) / 1e6:.3f} ms after the RC_CHANNELS "
          f"that showed it low; RC_CHANNELS every {(rc7[-1][0] - rc7[0][0]) / 1e6 / (len(rc7) - 1):.1f} ms")
    assert release - first_low < 20e6  # released on that very message (20 ms: a tick at most)
    assert all(v in (0, 65535) for lt, v in ov if lt > release)  # nothing after the release
    rates = [dd for t, lt, dd in msgs if t == "mavlink/tx/COMMAND_LONG" and dd["param1"] == 65]
    assert rates and rates[0]["param2"] == 50000  # RC_CHANNELS asked at 20 Hz


class _Router:
    """A one-socket router between the plant and the companion that also carries a ground station's
    heartbeats to the companion (as mavlink-router does), switched off by the test."""

    def __init__(self, companion_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.port = self.sock.getsockname()[1]
        self.comp = ("127.0.0.1", companion_port)
        self.plant = None
        self.gcs_on = True
        self.codec = Codec(255, 190)  # a ground station on the GCS id, its own component
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
                if addr == self.comp:
                    if self.plant is not None:
                        self.sock.sendto(data, self.plant)
                else:
                    self.plant = addr
                    self.sock.sendto(data, self.comp)
            except (TimeoutError, OSError):
                pass
            now = time.monotonic()
            if self.gcs_on and now >= next_hb:
                next_hb = now + 0.5
                hb = d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)
                self.sock.sendto(self.codec.encode(hb), self.comp)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.sock.close()


def test_heartbeat_policy_lets_the_gcs_failsafe_act(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    router = _Router(port)
    comp = companion(port, "--clock", "realtime", "--controller", "pi", "--duration", "0", "--gcs-timeout", "1",
                     "--record", str(rec))
    time.sleep(0.3)
    # no ground station inside the plant: only a GCS id's traffic on the wire counts (the companion's)
    pl = plant(0, "--clock", "realtime", "--no-gcs", "--param", "FS_GCS_ENABL=1", "--param", "FS_LONG_TIMEOUT=2",
               connect=f"udpout:127.0.0.1:{router.port}")
    try:
        # either may come first: the ground station's first heartbeat races the handshake
        i = max(comp.wait_line("ground station seen", 20), comp.wait_line("ENGAGED on ENGAGE_OK", 20))
        time.sleep(1.0)
        router.gcs_on = False  # the ground station is lost
        t_lost = time.monotonic()
        j = comp.wait_line("consent: no ground station heartbeat", 5, start=i)
        t_release = time.monotonic()
        comp.wait_line(r"autopilot: mode 0 -> 11", 8, start=j)  # the plant's GCS failsafe: RTL
        t_rtl = time.monotonic()
        comp.signal(signal.SIGTERM)
        assert comp.wait(20) == 0
    finally:
        comp.stop()
        pl.stop()
        router.close()
    print(f"\nground station lost: released after {t_release - t_lost:.2f} s (--gcs-timeout 1), the plant's GCS "
          f"failsafe (FS_LONG_TIMEOUT 2) after {t_rtl - t_lost:.2f} s")
    msgs = _read(rec)
    assert not any(t == "mavlink/tx/HEARTBEAT" for t, _lt, _d in msgs)  # the companion never sends one
    modes = [dd["custom_mode"] for t, _lt, dd in msgs if t == "mavlink/rx/HEARTBEAT" and dd["type"] == d.MAV_TYPE_FIXED_WING]
    assert 11 in modes  # RTL: the autopilot saw the ground station gone
    assert 1.5 < t_rtl - t_release < 5.0  # FS_LONG_TIMEOUT after our last override, not hidden


def test_dry_run_sends_nothing_and_records_every_tick(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "realtime", "--controller", "pi", "--duration", "3", "--dry-run",
                     "--amplitude", "10", "--record", str(rec), "--json")
    time.sleep(0.3)
    pl = plant(port, "--clock", "realtime", "--rc-channel", "1=1540@0.5")  # the pilot flies a little roll
    try:
        assert comp.wait(30) == 0, "\n".join(comp.lines)
        summary = json.loads(comp.stdout())
        pl.stop()
    finally:
        comp.stop()
        pl.stop()
    assert _plant_overrides(pl) == 0  # nothing reached the aircraft
    msgs = _read(rec)
    assert not any(t in ("mavlink/tx/RC_CHANNELS_OVERRIDE", "mavlink/tx/MANUAL_CONTROL") for t, _lt, _d in msgs)
    ctl = [dd for t, _lt, dd in msgs if t == topics.CONTROL]
    assert ctl and all(c["dry_run"] for c in ctl)
    assert "dry_run" in validate_strict(rec)[topics.CONTROL]  # every key declared
    assert [c["tick"] for c in ctl] == list(range(1, len(ctl) + 1))  # every tick, none missing
    assert len(ctl) == summary["pilot"]["ticks"] >= 0.9 * 3 * 50
    assert summary["pilot"]["dry_run_withheld"] >= len(ctl)
    report, _series = analyze_flight(str(rec))
    sh = report["shadow"]
    print(f"\ndry run: {sh['shadow_ticks']} shadow ticks, {sh['samples']} servo samples, servo - shadow RMS "
          f"{sh['error_rms_us']:.1f} us; {sh['verdict']}")
    assert sh["shadow_ticks"] == len(ctl) and sh["samples"] >= 20 and sh["servo"] == "SERVO1"
    assert sh["servo_range_us"][1] == 1540  # the servo followed the pilot, not the shadow


def _lockstep(tmp_path, name, output):
    port = free_udp_port()
    rec = tmp_path / f"{name}.mcap"
    comp = companion(port, "--clock", "lockstep", "--controller", "pi", "--duration", "20", "--output", output,
                     "--record", str(rec), "--json")
    time.sleep(0.3)
    pl = plant(port, "--clock", "lockstep", "--seed", "3", "--quiet")
    try:
        assert comp.wait(60) == 0, "\n".join(comp.lines)
        summary = json.loads(comp.stdout())
    finally:
        comp.stop()
        pl.stop()
    return summary, _read(rec)


def test_manual_control_flies_the_same_step_in_lockstep(tmp_path):
    s_mc, mc = _lockstep(tmp_path, "mc", "manual-control")
    s_rc, rc = _lockstep(tmp_path, "rc", "rc-override")
    tx_mc = [dd for t, _lt, dd in mc if t == "mavlink/tx/MANUAL_CONTROL"]
    assert not any(t == "mavlink/tx/RC_CHANNELS_OVERRIDE" for t, _lt, _d in mc)
    assert len(tx_mc) == s_mc["pilot"]["ticks"] + 1 == 1001  # one per tick and the release
    assert tx_mc[-1]["y"] == 32767 and all(m["x"] == m["z"] == m["r"] == 32767 for m in tx_mc)
    # one roll per simulated instant: the plant's re-sends of a sample (after half a second of
    # silence while the companion configures, a wall-clock matter) repeat it, they are not the flight
    roll_mc = list({dd["time_boot_ms"]: dd["roll"] for t, _lt, dd in mc if t == "mavlink/rx/ATTITUDE"}.values())
    roll_rc = list({dd["time_boot_ms"]: dd["roll"] for t, _lt, dd in rc if t == "mavlink/rx/ATTITUDE"}.values())
    n = min(len(roll_mc), len(roll_rc))
    assert n > 990 and roll_mc[:n] == roll_rc[:n]  # the same surfaces, so the same flight, to the bit
    final_deg = roll_mc[n - 1] * 57.29577951308232
    print(f"\nMANUAL_CONTROL step in lockstep: true roll {final_deg:.2f} deg at 20 s (30 deg step at 1 s)")
    assert 24.0 < final_deg < 33.0  # the PI's step (settling 17.6 s, thesis Table 3.2.1) is close to 30 deg
