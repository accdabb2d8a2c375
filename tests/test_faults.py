"""Faults with real processes: signals, a dying plant, a restarted plant, a full disk, bad configuration."""

from __future__ import annotations

import json
import signal
import socket
import sys
import time

import pytest
from conftest import free_udp_port
from mcap.reader import NonSeekingReader, make_reader
from procs import companion, plant
from strict_records import validate_strict

from protocol import topics


def _read_indexed(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(c.topic, m) for _s, c, m in reader.iter_messages()]
    return summary, msgs


def _overrides(msgs):
    return [json.loads(m.data) for t, m in msgs if t == "mavlink/tx/RC_CHANNELS_OVERRIDE"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_closes_file_and_releases(tmp_path, sig):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "lockstep", "--duration", "0", "--record", str(rec), "--controller", "pi")
    time.sleep(0.3)
    pl = plant(port, "--clock", "lockstep", "--quiet")
    try:
        comp.wait_line("ENGAGED", 20)
        time.sleep(0.5)
        comp.signal(sig)
        assert comp.wait(20) == 0
    finally:
        pl.stop()
        comp.stop()
    summary, msgs = _read_indexed(rec)
    assert summary is not None  # finished: summary and index written
    ov = _overrides(msgs)
    assert len(ov) > 10 and ov[-1]["chan1_raw"] == 0  # the last thing sent releases the aileron
    assert all(1100 <= o["chan1_raw"] <= 1900 for o in ov[:-1])


def test_plant_killed_companion_fails_safe(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "realtime", "--duration", "0", "--record", str(rec), "--controller", "pi",
                     "--heartbeat-timeout", "2")
    time.sleep(0.3)
    pl = plant(port, "--clock", "realtime", "--quiet")
    try:
        i = comp.wait_line("ENGAGED", 20)
        time.sleep(1.0)
        pl.p.kill()
        t_kill = time.monotonic()
        comp.wait_line(r"failsafe: no ATTITUDE", 5, start=i)
        dt = time.monotonic() - t_kill
        assert dt < 0.5 + 1.0  # --stale-timeout 0.5 s (+ scheduling slack)
        comp.wait_line(r"heartbeat older than 2 s", 5, start=i)
        comp.signal(signal.SIGTERM)
        assert comp.wait(20) == 0
    finally:
        pl.stop()
        comp.stop()
    _summary, msgs = _read_indexed(rec)
    assert _overrides(msgs)[-1]["chan1_raw"] == 0
    events = [json.loads(m.data) for t, m in msgs if t == topics.EVENTS]
    assert any(e["kind"] == "failsafe" for e in events)
    validate_strict(rec)  # the held ticks before the failsafe too: every key declared


def test_plant_restarted_companion_reengages_same_file(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "realtime", "--duration", "0", "--record", str(rec), "--controller", "pi",
                     "--heartbeat-timeout", "1.5")
    time.sleep(0.3)
    pl = plant(port, "--clock", "realtime", "--quiet")
    pl2 = None
    try:
        i = comp.wait_line("ENGAGED", 20)
        time.sleep(1.0)
        pl.p.kill()
        i = comp.wait_line("heartbeat older", 6, start=i)
        pl2 = plant(port, "--clock", "realtime", "--quiet")
        comp.wait_line("FAILSAFE -> CONFIGURING", 10, start=i)
        comp.wait_line("-> ENGAGED", 10, start=i)
        time.sleep(1.0)
        comp.signal(signal.SIGTERM)
        assert comp.wait(20) == 0
    finally:
        pl.stop()
        if pl2:
            pl2.stop()
        comp.stop()
    _summary, msgs = _read_indexed(rec)
    ctl = [(m.log_time, json.loads(m.data)) for t, m in msgs if t == topics.CONTROL]
    gaps = [(b[0] - a[0]) / 1e9 for a, b in zip(ctl, ctl[1:], strict=False)]
    assert max(gaps) > 0.5  # the outage is visible as a gap in the controller records
    n_int = sum(1 for t, m in msgs if t == "mavlink/tx/COMMAND_LONG")
    assert n_int >= 2  # the ATTITUDE interval was asked again of the restarted autopilot


def test_full_disk_keeps_flying(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "lockstep", "--duration", "30", "--record", str(rec), "--controller", "pi",
                     "--record-max-mb", "0.05", "--json")
    time.sleep(0.3)
    pl = plant(port, "--clock", "lockstep", "--quiet")
    try:
        assert comp.wait(60) == 0
        out = json.loads(comp.stdout())
    finally:
        pl.stop()
        comp.stop()
    assert out["reason"] == "duration reached" and out["pilot"]["ticks"] == 1500  # flew all of it
    assert out["recorder"]["error"] and "File too large" in out["recorder"]["error"]
    assert sum("recording failed" in ln for ln in comp.lines) == 1  # reported once
    n = 0
    with open(rec, "rb") as f:
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += 1
        except Exception:
            pass
    assert n > 100  # readable up to the failure


@pytest.mark.parametrize(("args", "needle"), [
    (["--connect", "udp-in:127.0.0.1:1"], "--connect"),
    (["--connect", "udpin:127.0.0.1:99999"], "--connect"),
    (["--rate", "0"], "--rate"),
    (["--rate", "50", "--stale-ticks", "10", "--stale-timeout", "0.1"], "--stale-timeout"),
    (["--param", "nonsense=1"], "nonsense"),
    (["--param", "kp=abc"], "--param"),
    (["--aileron-limit", "-3"], "--aileron-limit"),
    (["--signing-key-file", "/nonexistent/key"], "--signing-key-file"),
    (["--signing-key-env", "ROLLPILOT_NO_SUCH_VAR"], "--signing-key-env"),
    (["--require-signing"], "--require-signing"),
])
def test_bad_configuration_fails_at_startup(args, needle):
    import subprocess

    p = subprocess.run([sys.executable, "-m", "companion.cli", *args], capture_output=True, text=True, timeout=30)
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr and "Traceback" not in p.stderr


def test_port_in_use_names_the_option():
    import subprocess

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        p = subprocess.run([sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}"],
                           capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "--connect" in p.stderr and "in use" in p.stderr


def test_empty_key_file_is_refused(tmp_path):
    import subprocess

    k = tmp_path / "key"
    k.write_text("\n")
    p = subprocess.run([sys.executable, "-m", "companion.cli", "--signing-key-file", str(k)],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "empty" in p.stderr
