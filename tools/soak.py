"""``python -m tools soak``: a long realtime flight, reporting deadlines, period error, memory and log size.

Not part of ``make test``; ``make soak`` runs it (default 30 min at 100 Hz). The plant and the
companion fly on the wall clock over loopback UDP, the companion's resident memory is sampled as it
goes, and the figures come from the companion's own summary and the recorded file.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tools._outputs import add_overwrite, refusal
from tools.sitl import free_udp_port

__all__ = ["main", "run_soak"]


def _rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def run_soak(minutes: float, rate_hz: float, out_dir: str, reference: str = "sine",
             log: Callable[[str], None] = print) -> dict[str, Any]:
    port = free_udp_port()
    rec = os.path.join(out_dir, "soak.mcap")
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    duration = minutes * 60.0
    comp = subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "realtime",
         "--rate", f"{rate_hz:g}", "--reference", reference, "--amplitude", "20", "--duration", f"{duration:g}",
         "--record", rec, "--json", "--quiet", "--connect-timeout", "30"],
        stdout=subprocess.PIPE, text=True, env=env)
    time.sleep(0.3)
    plant = subprocess.Popen([sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}",
                              "--clock", "realtime", "--quiet"], env=env)
    t0 = time.monotonic()
    samples: list[tuple[float, int]] = []
    try:
        while comp.poll() is None:
            rss = _rss_kib(comp.pid)
            el = time.monotonic() - t0
            if rss is not None:
                samples.append((el, rss))
            size = os.path.getsize(rec) if os.path.exists(rec) else 0
            log(f"soak: {el / 60:5.1f}/{minutes:g} min, companion RSS {rss or 0} KiB, log {size / 1e6:.1f} MB")
            time.sleep(min(10.0, max(1.0, duration / 60)))
        out = comp.stdout.read() if comp.stdout else ""
    finally:
        for p in (comp, plant):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
    summary = json.loads(out) if out.strip().startswith("{") else {}
    timing = summary.get("timing", {})
    warm = [r for t, r in samples if t >= min(60.0, duration / 4)]
    return {
        "minutes": minutes,
        "rate_hz": rate_hz,
        "ticks": summary.get("pilot", {}).get("ticks"),
        "missed_deadlines": timing.get("missed_deadlines"),
        "period_error": timing.get("period_error"),
        "latency": timing.get("latency"),
        "rss_kib_first_after_warmup": warm[0] if warm else None,
        "rss_kib_last": warm[-1] if warm else None,
        "rss_growth_kib": (warm[-1] - warm[0]) if len(warm) > 1 else None,
        "log_bytes": os.path.getsize(rec) if os.path.exists(rec) else 0,
        "recorder": summary.get("recorder"),
        "exit_reason": summary.get("reason"),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools soak", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=30.0, help="flight length (default 30)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="loop rate (default 100)")
    p.add_argument("--reference", default="sine", choices=["step", "ramp", "sine", "square", "complex"])
    p.add_argument("--out", default=None, metavar="DIR", help="keep soak.mcap here (default: a temporary directory)")
    add_overwrite(p)
    a = p.parse_args(argv)
    if not (math.isfinite(a.minutes) and a.minutes > 0):
        p.error(f"--minutes: must be a number > 0, got {a.minutes:g}")
    if not (math.isfinite(a.rate) and 1 <= a.rate <= 2000):
        p.error(f"--rate: must be within 1..2000 Hz, got {a.rate:g}")
    if a.out and os.path.exists(a.out) and not os.path.isdir(a.out):
        p.error(f"--out {a.out}: is a file, not a directory")
    if a.out and (refused := refusal("--out", [os.path.join(a.out, "soak.mcap")], a.overwrite)) is not None:
        p.error(refused)
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        Path(a.out, "soak.mcap").unlink(missing_ok=True)  # refused above unless --overwrite
        res = run_soak(a.minutes, a.rate, a.out, a.reference, log)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            res = run_soak(a.minutes, a.rate, tmp, a.reference, log)
    print(json.dumps(res, indent=2))
    return 0 if res.get("exit_reason") == "duration reached" else 1


if __name__ == "__main__":
    sys.exit(main())
