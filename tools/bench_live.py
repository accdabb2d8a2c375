"""``python -m tools bench --only live``: what the live view costs a real-time flight.

Real flights (plantsim and the companion over UDP, 50 Hz, real time), each measured from the
companion's own rusage (``os.wait4``: the companion and its recording writer process, which serves
the live view) and from its recording (each tick's period error and latency, missed deadlines):

- ``record``: ``--record`` only (the baseline);
- ``live, no viewer``: ``--record --live``;
- ``live, a viewer``: ``--record --live`` and a viewer subscribed to every topic, reading;
- ``stalled viewer``: ``--record --live``, a viewer that subscribes to every topic and reads nothing
  for ``stall_s`` in the middle of the flight, then vanishes; its figures are given for the windows
  before, during and after the stall.

Needs foxglove-sdk and websockets (``pip install 'rollpilot[live]'``).
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import numpy as np

from protocol import topics

__all__ = ["bench_live"]

_ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ticks(path: str) -> list[dict[str, Any]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [dict(json.loads(m.data), _lt=m.log_time)
                for _s, _c, m in make_reader(f).iter_messages(topics=[topics.CONTROL])]


def _window(ticks: list[dict[str, Any]], lo_ns: int, hi_ns: int) -> dict[str, Any]:
    w = [t for t in ticks if lo_ns <= t["_lt"] < hi_ns]
    if not w:
        return {"ticks": 0}
    lat = np.array([t["latency_ns"] for t in w if t.get("latency_ns") is not None], float) / 1e3
    per = np.array([abs(t["period_error_ns"]) for t in w if t.get("period_error_ns") is not None], float) / 1e3
    missed = int(w[-1].get("missed_deadlines", 0)) - int(w[0].get("missed_deadlines", 0))
    out: dict[str, Any] = {"ticks": len(w), "seconds": (w[-1]["_lt"] - w[0]["_lt"]) / 1e9, "missed_deadlines": missed}
    for name, a in (("latency", lat), ("period_error", per)):
        if a.size:
            out[f"{name}_p50_us"] = float(np.percentile(a, 50))
            out[f"{name}_p99_us"] = float(np.percentile(a, 99))
            out[f"{name}_max_us"] = float(a.max())
    return out


def _flight(duration_s: float, live: bool, viewer: str, stall_s: float, work: str, tag: str) -> dict[str, Any]:
    from tools.live_client import FoxgloveClient, StalledClient

    port = _free_udp_port()
    rec = os.path.join(work, f"{tag}.mcap")
    out_path, err_path = os.path.join(work, f"{tag}.out"), os.path.join(work, f"{tag}.err")
    argv = [sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "realtime",
            "--rate", "50", "--duration", f"{duration_s:g}", "--record", rec, "--json"]
    if live:
        argv += ["--live", "0"]
    with open(out_path, "w") as out, open(err_path, "w") as err:
        comp = subprocess.Popen(argv, stdout=out, stderr=err, env=_ENV)
    url = None
    t_end = time.monotonic() + 30
    while live and url is None and time.monotonic() < t_end:
        with open(err_path) as f:
            m = re.search(r"live view on (ws://\S+)", f.read())
        url = m.group(1) if m else None
        time.sleep(0.05)
    plant = subprocess.Popen([sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}",
                              "--clock", "realtime", "--max-time", f"{duration_s + 60:g}", "--quiet"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_ENV)
    client = None
    stall: dict[str, int] = {}
    stopper: threading.Thread | None = None
    if url is not None and viewer == "reading":
        client = FoxgloveClient(url)
    elif url is not None and viewer == "stalled":
        host, p = url.removeprefix("ws://").rsplit(":", 1)

        def stalled() -> None:
            time.sleep(max(0.0, (duration_s - stall_s) / 2))  # the flight's middle (engagement takes ~1 s)
            c = StalledClient(host, int(p), [topics.CONTROL, topics.RAW_RX, topics.RAW_TX, topics.rx_topic("ATTITUDE"),
                                             topics.tx_topic("RC_CHANNELS_OVERRIDE")])
            stall["start_ns"] = time.time_ns()
            time.sleep(stall_s)
            stall["end_ns"] = time.time_ns()
            c.close()

        stopper = threading.Thread(target=stalled, daemon=True)
        stopper.start()
    _pid, status, ru = os.wait4(comp.pid, 0)
    comp.returncode = os.waitstatus_to_exitcode(status)
    if stopper is not None:
        stopper.join(30)
    if client is not None:
        client.close()
    plant.send_signal(signal.SIGTERM)
    try:
        plant.wait(10)
    except subprocess.TimeoutExpired:
        plant.kill()
        plant.wait()
    with open(out_path) as f:
        text = f.read()
    if not text.strip():
        with open(err_path) as f:
            tail = f.read().splitlines()[-15:]
        raise RuntimeError(f"bench live: {tag}: the companion exited {comp.returncode} without a summary:\n" + "\n".join(tail))
    summary = json.loads(text)
    ticks = _ticks(rec)
    res: dict[str, Any] = {
        "exit": comp.returncode,
        "cpu_s": ru.ru_utime + ru.ru_stime,
        "cpu_user_s": ru.ru_utime, "cpu_sys_s": ru.ru_stime,
        "recorded": summary["recorder"]["written"], "recorder_dropped": summary["recorder"]["dropped"],
        "live": summary["recorder"].get("live"),
        "whole": _window(ticks, 0, 1 << 62),
        "viewer_received": len(client.messages) if client is not None else None,
    }
    if stall:
        s0, s1 = stall["start_ns"], stall["end_ns"]
        span = s1 - s0
        res["stall_windows"] = {"before": _window(ticks, s0 - span, s0), "during": _window(ticks, s0, s1),
                                "after": _window(ticks, s1, s1 + span)}
    return res


def bench_live(duration_s: float = 30.0, stall_s: float = 10.0, repeats: int = 2) -> dict[str, Any]:
    """The figures described in the module docstring; each kind of flight ``repeats`` times, interleaved."""
    kinds = [("record", False, ""), ("live, no viewer", True, ""), ("live, a viewer", True, "reading")]
    out: dict[str, Any] = {"duration_s": duration_s, "flights": {k[0]: [] for k in kinds}}
    with tempfile.TemporaryDirectory() as work:
        for r in range(repeats):
            for k, (name, live, viewer) in enumerate(kinds):
                f = _flight(duration_s, live, viewer, stall_s, work, f"{r}-{k}")
                out["flights"][name].append(f)
                print(f"bench live: {name} #{r + 1}: cpu {f['cpu_s']:.2f} s, latency p99 "
                      f"{f['whole'].get('latency_p99_us', float('nan')):.0f} us, missed {f['whole'].get('missed_deadlines')}",
                      file=sys.stderr, flush=True)
        out["stalled"] = _flight(max(duration_s, 3 * stall_s), True, "stalled", stall_s, work, "stalled")
    cpu = {k: float(np.median([f["cpu_s"] for f in v])) for k, v in out["flights"].items()}
    out["cpu_median_s"] = cpu
    out["cpu_ratio_live_no_viewer"] = cpu["live, no viewer"] / cpu["record"]
    out["cpu_ratio_live_a_viewer"] = cpu["live, a viewer"] / cpu["record"]
    return out
