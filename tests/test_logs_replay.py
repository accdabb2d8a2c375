"""replay --to: every recorded rx frame reaches a pymavlink listener, byte for byte, in order, on the recorded
timing (within 10 % at --speed 1); the scheduler keeps deadlines on an injected clock; bad input exits 2."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from tools.logs import replay_offline, tlog
from tools.logs._synthetic import write_synthetic_flight
from tools.logs.replay_live import replay_live, rx_datagrams

PY = sys.executable


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    # a real-time-like recording: 3 s at 50 Hz with the original 20 ms spacing between ticks
    path = str(tmp_path_factory.mktemp("rp") / "syn.mcap")
    return write_synthetic_flight(path, duration_s=3.0)


def _listen_while(cmd: list[str], port: int, timeout_s: float) -> tuple[list[tuple[float, bytes]], subprocess.CompletedProcess]:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    got: list[tuple[float, bytes]] = []
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            m = conn.recv_match(blocking=True, timeout=0.2)
            if m is None:
                if p.poll() is not None:
                    break
                continue
            got.append((time.monotonic(), bytes(m.get_msgbuf())))
        out, err = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
        conn.close()
    return got, subprocess.CompletedProcess(cmd, p.returncode, out, err)


@pytest.mark.parametrize("speed", [1.0, 4.0])
def test_live_replay_delivers_every_frame_in_order_on_time(flight, udp_port, speed):
    rec = [(lt, fr) for lt, direction, fr in tlog.mcap_frames(flight.path) if direction == "rx"]
    cmd = [PY, "-m", "tools", "replay", flight.path, "--to", f"udpout:127.0.0.1:{udp_port}", "--speed", f"{speed:g}", "--quiet"]
    got, r = _listen_while(cmd, udp_port, timeout_s=30)
    assert r.returncode == 0, r.stderr
    assert [g[1] for g in got] == [fr for _, fr in rec]  # every frame, byte for byte, in order
    span_rec = (rec[-1][0] - rec[0][0]) / 1e9 / speed
    span_got = got[-1][0] - got[0][0]
    assert span_got == pytest.approx(span_rec, rel=0.10)
    # each frame's arrival, relative to the first, within 10 % of the recorded span of its recorded offset
    worst = max(abs((g[0] - got[0][0]) - (lt - rec[0][0]) / 1e9 / speed) for g, (lt, _) in zip(got, rec, strict=True))
    assert worst <= 0.10 * span_rec, worst


def test_frames_of_one_datagram_go_out_together(flight):
    grams = rx_datagrams(flight.path)
    rec = [(lt, fr) for lt, direction, fr in tlog.mcap_frames(flight.path) if direction == "rx"]
    assert sum(n for _, _, n in grams) == len(rec)
    assert b"".join(b for _, b, _ in grams) == b"".join(fr for _, fr in rec)
    times = [lt for lt, _ in rec]
    assert [t for t, _, _ in grams] == sorted(set(times))  # one datagram per distinct receive time


def test_scheduler_keeps_deadlines_on_an_injected_clock():
    now = [0]
    sent: list[tuple[int, bytes]] = []

    def clock() -> int:
        now[0] += 1_000  # every look at the clock costs 1 us
        return now[0]

    def sleep(s: float) -> None:
        now[0] += int(s * 1e9)

    grams = [(1_000_000_000 + k * 20_000_000, bytes([k]), 1) for k in range(50)]
    res = replay_live(grams, lambda b: sent.append((now[0], b)), speed=2.0, clock_ns=clock, sleep=sleep)
    assert [b for _, b in sent] == [bytes([k]) for k in range(50)]
    start = sent[0][0]
    for k, (t, _) in enumerate(sent):
        assert abs(t - start - k * 10_000_000) <= 20_000  # on its deadline (20 ms / 2), within a few clock reads
    assert res.frames == 50 and res.recorded_span_s == pytest.approx(0.98)
    with pytest.raises(ValueError, match="--speed"):
        replay_live(grams, lambda b: None, speed=0.0)


def test_bad_input_exit_2(flight, tmp_path):
    r = subprocess.run([PY, "-m", "tools", "replay", flight.path, "--offline"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "synthetic-pi" in r.stderr  # not a controller the companion has
    a, b = tmp_path / "a.tlog", tmp_path / "b.mcap"
    tlog.export_tlog(flight.path, str(a))
    tlog.import_tlog(str(a), str(b))
    r = subprocess.run([PY, "-m", "tools", "replay", str(b), "--offline"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "companion.config" in r.stderr
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(open(flight.path, "rb").read()[:5000])
    for mode in (["--offline"], ["--to", "udpout:127.0.0.1:9"]):
        r = subprocess.run([PY, "-m", "tools", "replay", str(cut), *mode], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "recover" in r.stderr
    r = subprocess.run([PY, "-m", "tools", "replay", flight.path, "--to", "udpout:127.0.0.1:9", "--speed", "-1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--speed" in r.stderr
    r = subprocess.run([PY, "-m", "tools", "replay", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "EXACTLY" in r.stdout and "--param" in r.stdout
    assert replay_offline.COMPARED_COMMANDS == ("aileron_rad", "aileron_pwm")
