"""Benchmark (run by hand): analyze and offline-replay throughput against pymavlink reading the same flight as a tlog.

``python -m tools.logs.bench_logs --fly`` flies a 10-minute lockstep ``pi`` flight with ``tools sitl``
(or takes ``--flight FLIGHT.mcap``), exports it as a tlog, then measures, in one run and on the same
flight: ``analyze`` (the report, without figures), ``replay --offline`` (every controller step
compared), and pymavlink's own reading of the tlog (``mavutil.mavlink_connection(tlog)`` and
``recv_msg`` until the end). Figures are messages per second of wall time, the median of
``--repeat`` runs: MCAP messages of the whole file (the JSON and the raw copy of each frame, the
controller records, events) for analyze and replay, frames for the tlog.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

__all__ = ["measure", "bench", "main"]


def measure(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """Median wall time [s] of ``repeat`` calls of ``fn`` and the last result."""
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _pymavlink_read(tlog_path: str) -> int:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(tlog_path)
    n = 0
    while conn.recv_msg() is not None:
        n += 1
    conn.close()
    return n


def bench(flight: str, repeat: int = 3, workdir: str | None = None) -> dict[str, Any]:
    """Measure analyze, offline replay and pymavlink's tlog reading on ``flight``."""
    from tools.logs._mcapio import check_indexed
    from tools.logs.analyze import analyze_flight
    from tools.logs.replay_offline import replay_offline
    from tools.logs.tlog import export_tlog

    summary = check_indexed(flight)
    n_mcap = int(summary.statistics.message_count) if summary.statistics else 0
    work = workdir or tempfile.mkdtemp(prefix="bench-logs-")
    tlog_path = os.path.join(work, "flight.tlog")
    t_export, st = measure(lambda: export_tlog(flight, tlog_path), 1)
    t_analyze, report = measure(lambda: analyze_flight(flight), repeat)
    out: dict[str, Any] = {
        "flight": flight,
        "mcap_messages": n_mcap,
        "mcap_bytes": os.path.getsize(flight),
        "tlog_frames": st.frames,
        "tlog_bytes": os.path.getsize(tlog_path),
        "repeat": repeat,
        "tlog_export": {"s": t_export, "frames_per_s": st.frames / t_export},
        "analyze": {"s": t_analyze, "messages_per_s": n_mcap / t_analyze},
    }
    ctl = report[0].get("timing", {})
    out["ticks"] = ctl.get("ticks")
    try:
        t_replay, res = measure(lambda: replay_offline(flight), repeat)
        out["replay_offline"] = {"s": t_replay, "messages_per_s": n_mcap / t_replay,
                                 "decoded_messages_per_s": res.messages_read / t_replay,
                                 "messages_decoded": res.messages_read, "steps": res.steps,
                                 "steps_per_s": res.steps / t_replay, "equal": res.equal,
                                 "ticks_missing_from_recording": res.tick_gaps}
    except Exception as exc:  # a recording the companion's controllers cannot rebuild (synthetic)
        out["replay_offline"] = {"error": f"{type(exc).__name__}: {exc}"}
    t_pm, n_pm = measure(lambda: _pymavlink_read(tlog_path), repeat)
    out["pymavlink_tlog_read"] = {"s": t_pm, "messages": n_pm, "messages_per_s": n_pm / t_pm}
    return out


def _fly(duration_s: float, out_dir: str) -> str:
    cmd = [sys.executable, "-m", "tools", "sitl", "--controller", "pi", "--duration", f"{duration_s:g}",
           "--no-plot", "--json", "--out", out_dir, "--timeout", "1800"]
    print("bench: flying " + " ".join(cmd[2:]), file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=2000)
    if p.returncode != 0:
        raise SystemExit(f"bench: sitl failed ({p.returncode}): {p.stderr[-2000:]}")
    print(f"bench: flown in {time.perf_counter() - t0:.1f} s wall", file=sys.stderr, flush=True)
    return os.path.join(out_dir, "flight.mcap")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.logs.bench_logs", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--flight", metavar="FLIGHT.mcap", help="a recorded flight")
    src.add_argument("--fly", action="store_true", help="fly a lockstep pi flight with 'tools sitl' first")
    p.add_argument("--duration", type=float, default=600.0, metavar="S", help="--fly: simulated seconds (default 600)")
    p.add_argument("--repeat", type=int, default=3, help="runs per measurement; the median is reported (default 3)")
    p.add_argument("--out", metavar="DIR", default=None, help="where the flight and the tlog go (default: a temporary directory)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = p.parse_args(argv)
    work = args.out or tempfile.mkdtemp(prefix="bench-logs-")
    os.makedirs(work, exist_ok=True)
    flight = args.flight or _fly(args.duration, work)
    r = bench(flight, args.repeat, work)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"flight: {r['flight']} ({r['mcap_messages']} MCAP messages, {r['mcap_bytes'] / 1e6:.1f} MB; "
          f"{r.get('ticks')} ticks; tlog {r['tlog_frames']} frames, {r['tlog_bytes'] / 1e6:.1f} MB)")
    print(f"  analyze            {r['analyze']['s']:7.2f} s  {r['analyze']['messages_per_s']:10.0f} MCAP messages/s")
    ro = r["replay_offline"]
    if "error" in ro:
        print(f"  replay --offline   n/a ({ro['error']})")
    else:
        print(f"  replay --offline   {ro['s']:7.2f} s  {ro['messages_per_s']:10.0f} MCAP messages/s "
              f"({ro['decoded_messages_per_s']:.0f}/s of the {ro['messages_decoded']} it decodes), "
              f"{ro['steps_per_s']:.0f} controller steps/s, every command equal: {ro['equal']}"
              + (f" ({ro['ticks_missing_from_recording']} ticks missing from the recording)"
                 if ro["ticks_missing_from_recording"] else ""))
    pm = r["pymavlink_tlog_read"]
    print(f"  pymavlink tlog     {pm['s']:7.2f} s  {pm['messages_per_s']:10.0f} frames/s ({pm['messages']} messages)")
    print(f"  tlog export        {r['tlog_export']['s']:7.2f} s  {r['tlog_export']['frames_per_s']:10.0f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
