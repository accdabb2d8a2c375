"""Benchmark plantsim as a subprocess over loopback UDP: lockstep speed and realtime ATTITUDE jitter.

``python -m tools.bench_plantsim lockstep``: plantsim ``--clock lockstep --period 0.02 --max-time 60``
against a client that answers every new ATTITUDE with one RC_CHANNELS_OVERRIDE; reports simulated
seconds per wall second (wall time from the first ATTITUDE to the one at 60 s). ``--client pymavlink``
(default) uses ``mavutil`` ``recv_match``/``rc_channels_override_send`` as a typical GCS script does;
``--client codec`` a raw socket and :class:`protocol.Codec`, to show the plant's own cost.

``python -m tools.bench_plantsim realtime``: plantsim ``--clock realtime`` for ``--duration`` seconds;
the receiver blocks in ``recvfrom`` and timestamps each ATTITUDE with ``time.perf_counter``; reports the
arrival period p50/p99/max and the deviation from 20 ms. Receiver wake-up latency is included.

``python -m tools.bench_plantsim tick``: the plant's own CPU per lockstep tick, in this process and
without sockets: the autopilot and its lockstep pacer fed one encoded RC_CHANNELS_OVERRIDE per tick
(and a HEARTBEAT a second) through the plant's codec, what they send encoded back; ``--ticks`` of
them, the median of ``--rounds``. What the system calls cost is left out (about 28 us of a 20 ms
tick on the project's 2-core machine), and so are start-up and the wait loop.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink.mavutil)
from protocol.codec import Codec
from protocol.mavlink import dialect

from pymavlink import mavutil  # isort: skip

__all__ = ["bench_lockstep", "bench_realtime", "bench_tick", "main"]

_ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _plant(port: int, *args: str) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", *args]
    return subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_ENV
    )


def _finish(proc: subprocess.Popen[str]) -> str:
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate(timeout=5)
    return (err or "").strip().splitlines()[-1] if err and err.strip() else ""


def bench_lockstep(
    sim_s: float = 60.0, period_s: float = 0.02, client: str = "pymavlink"
) -> dict[str, Any]:
    """Fly ``sim_s`` simulated seconds in lockstep; return speed and counts."""
    port = _free_udp_port()
    end_ms = int(round(sim_s * 1000))
    n_new = 0
    t0 = t_end = None
    last = None
    if client == "pymavlink":
        conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
        )
        proc = _plant(
            port, "--clock", "lockstep", "--period", f"{period_s:g}", "--max-time", f"{sim_s:g}"
        )
        while True:
            m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=20 if t0 is None else 5)
            if m is None:
                raise RuntimeError("lockstep stalled")
            if t0 is None:
                t0 = time.perf_counter()
            if m.time_boot_ms == last:
                continue
            last = m.time_boot_ms
            n_new += 1
            if last >= end_ms:
                t_end = time.perf_counter()
                break
            pwm = int(1500 + 400 * max(-1.0, min(1.0, -2.0 * m.roll)))
            conn.mav.rc_channels_override_send(1, 1, pwm, *([65535] * 7))
        conn.close()
    elif client == "codec":
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", port))
        sock.settimeout(20)
        codec = Codec(255, 190)
        proc = _plant(
            port, "--clock", "lockstep", "--period", f"{period_s:g}", "--max-time", f"{sim_s:g}"
        )
        peer = None
        while t_end is None:
            data, peer = sock.recvfrom(65536)
            for f in codec.feed(data):
                if not f.ok or f.msg is None or f.name != "ATTITUDE":
                    continue
                if t0 is None:
                    t0 = time.perf_counter()
                    sock.settimeout(5)
                m = f.msg
                if m.time_boot_ms == last:
                    continue
                last = m.time_boot_ms
                n_new += 1
                if last >= end_ms:
                    t_end = time.perf_counter()
                    break
                pwm = int(1500 + 400 * max(-1.0, min(1.0, -2.0 * m.roll)))
                msg = dialect.MAVLink_rc_channels_override_message(1, 1, pwm, *([65535] * 7))
                sock.sendto(codec.encode(msg), peer)
        sock.close()
    else:
        raise ValueError(f"--client: {client!r} is not pymavlink or codec")
    summary = _finish(proc)
    assert t0 is not None and t_end is not None and last is not None
    wall = t_end - t0
    return {
        "mode": "lockstep",
        "client": client,
        "period_s": period_s,
        "sim_s": last / 1000.0,
        "attitudes": n_new,
        "wall_s": round(wall, 4),
        "sim_s_per_wall_s": round((last / 1000.0) / wall, 2),
        "wall_per_step_us": round(wall / max(1, n_new - 1) * 1e6, 1),
        "plant_summary": summary,
    }


def bench_realtime(duration_s: float = 30.0) -> dict[str, Any]:
    """Receive the realtime 50 Hz ATTITUDE stream for ``duration_s``; return period statistics."""
    port = _free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(20)
    codec = Codec(255, 190)
    proc = _plant(port, "--clock", "realtime", "--max-time", f"{duration_s + 1.0:g}")
    arrivals: list[float] = []
    boot: list[int] = []
    try:
        while True:
            data, _ = sock.recvfrom(65536)
            t = time.perf_counter()
            sock.settimeout(5)
            for f in codec.feed(data):
                if f.ok and f.msg is not None and f.name == "ATTITUDE":
                    arrivals.append(t)
                    boot.append(f.msg.time_boot_ms)
            if boot and boot[-1] >= duration_s * 1000:
                break
    finally:
        sock.close()
    summary = _finish(proc)
    a = np.array(arrivals[25:])  # skip the first half second (start-up)
    b = np.array(boot[25:])
    period_ms = np.diff(a) * 1e3
    dev_ms = np.abs(period_ms - 20.0)
    # plant-side lateness: each ATTITUDE carries the simulated time it was sent at, on a 1 ms grid
    late_ms = b - 20 * np.round(b / 20.0)

    def q(x: np.ndarray) -> dict[str, float]:
        return {
            "p50": round(float(np.percentile(x, 50)), 3),
            "p99": round(float(np.percentile(x, 99)), 3),
            "max": round(float(np.max(x)), 3),
        }

    return {
        "mode": "realtime",
        "duration_s": duration_s,
        "attitudes": int(len(a)),
        "rate_hz": round((len(a) - 1) / (a[-1] - a[0]), 3),
        "period_ms": {**q(period_ms), "min": round(float(period_ms.min()), 3)},
        "abs_deviation_from_20ms_ms": q(dev_ms),
        "plant_send_late_ms_on_1ms_grid": q(late_ms),
        "plant_summary": summary,
    }


def bench_tick(ticks: int = 6000, period_s: float = 0.02, rounds: int = 5) -> dict[str, Any]:
    """CPU [us] per lockstep tick of the plant's autopilot, pacer and codec in this process; the
    median of ``rounds`` flights of ``ticks`` ticks (one override each, answering the ATTITUDE)."""
    from plantsim.autopilot import Autopilot, AutopilotConfig
    from plantsim.pacing import LockstepPacer

    period_us = int(round(period_s * 1e6))
    peer = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    heartbeat = bytes(dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(peer))
    per_tick_us = []
    for _ in range(max(1, rounds)):
        ap = Autopilot(AutopilotConfig(seed=0, grid_us=period_us, lockstep=True))
        pacer = LockstepPacer(ap, period_us)
        codec = Codec(1, 1)
        for m in pacer.start(0.0):
            codec.encode(m)
        roll = 0.0
        cpu = 0.0
        for k in range(ticks):
            pwm = int(1500 + 400 * max(-1.0, min(1.0, -2.0 * roll)))
            override = dialect.MAVLink_rc_channels_override_message(1, 1, pwm, *([65535] * 7))
            data = bytes(override.pack(peer))  # the companion's work: not counted
            t0 = time.process_time()
            frames = codec.feed(data)
            if k % int(round(1.0 / period_s)) == 0:
                frames += codec.feed(heartbeat)
            out = pacer.on_frames(frames, k * period_s)
            for m in out:
                codec.encode(m)
            cpu += time.process_time() - t0
            roll = next((m.roll for m in out if m.get_type() == "ATTITUDE"), roll)
        per_tick_us.append(cpu / ticks * 1e6)
    return {
        "mode": "tick",
        "period_s": period_s,
        "ticks": ticks,
        "sim_s": ap.time_s,
        "cpu_us_per_tick": round(float(np.median(per_tick_us)), 1),
        "rounds_us_per_tick": [round(v, 1) for v in per_tick_us],
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tools.bench_plantsim {lockstep,realtime,both,tick} [options]``; prints JSON."""
    p = argparse.ArgumentParser(
        prog="python -m tools.bench_plantsim", description=__doc__.splitlines()[0]
    )
    p.add_argument("what", choices=["lockstep", "realtime", "both", "tick"], nargs="?", default="both")
    p.add_argument(
        "--sim-time", type=float, default=60.0, help="lockstep simulated seconds (default 60)"
    )
    p.add_argument("--period", type=float, default=0.02, help="lockstep period [s] (default 0.02)")
    p.add_argument(
        "--client", choices=["pymavlink", "codec"], default="pymavlink", help="lockstep client"
    )
    p.add_argument(
        "--duration", type=float, default=30.0, help="realtime seconds to measure (default 30)"
    )
    p.add_argument("--repeat", type=int, default=1, help="lockstep repetitions (default 1)")
    p.add_argument("--ticks", type=int, default=6000, help="tick: ticks per round (default 6000)")
    p.add_argument("--rounds", type=int, default=5, help="tick: rounds, the median reported (default 5)")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    if not (math.isfinite(args.sim_time) and args.sim_time > 0):
        p.error("--sim-time must be > 0")
    results = []
    if args.what in ("lockstep", "both"):
        for _ in range(max(1, args.repeat)):
            results.append(bench_lockstep(args.sim_time, args.period, args.client))
    if args.what in ("realtime", "both"):
        results.append(bench_realtime(args.duration))
    if args.what == "tick":
        if args.ticks < 1:
            p.error("--ticks must be >= 1")
        results.append(bench_tick(args.ticks, args.period, args.rounds))
    for r in results:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
