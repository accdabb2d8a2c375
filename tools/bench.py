"""``python -m tools bench``: measured figures, each against a baseline run in the same process.

Not part of ``make test`` (timing is measured here, never asserted in tests).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from typing import Any

import numpy as np

__all__ = ["main"]


def _per_call_us(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def bench_codec(n: int = 20000) -> dict[str, Any]:
    from protocol.codec import Codec
    from protocol.mavlink import dialect as d

    a, b = Codec(1, 1), Codec(255, 191)
    msg = d.MAVLink_attitude_message(1234, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
    raw = a.encode(msg)
    pack_us = _per_call_us(lambda: a.encode(msg), n)
    feed_us = _per_call_us(lambda: b.feed(raw), n)
    mav = d.MAVLink(None)
    mav.robust_parsing = True

    def bytewise():
        for i in range(len(raw)):
            mav.parse_char(raw[i : i + 1])

    byte_us = _per_call_us(bytewise, max(1, n // 10))
    return {"pack_attitude_us": pack_us, "parse_datagram_us": feed_us,
            "baseline_parse_bytewise_us": byte_us, "ratio_bytewise_over_datagram": byte_us / feed_us}


def bench_controller(n: int = 20000) -> dict[str, Any]:
    from companion.controller import ControllerSpec, build_controller
    from companion.design.registry import LINEAR_KINDS

    out: dict[str, Any] = {}
    for kind in LINEAR_KINDS:
        c = build_controller(ControllerSpec(kind=kind), 0.02)
        c.reset(0.0)
        step_us = _per_call_us(lambda c=c: c.step(0.1, 0.05), n)
        d = c.describe()
        A, B, C, D = (np.asarray(d[k], float) for k in ("A", "B", "C", "D"))
        state = {"x": np.zeros(A.shape[0])}
        e = np.full(B.shape[1], 0.05)

        def plain(A=A, B=B, C=C, D=D, e=e, state=state):
            x = state["x"]
            y = C @ x + D @ e
            state["x"] = A @ x + B @ e
            return y

        base_us = _per_call_us(plain, n)
        out[kind.value] = {"order": int(A.shape[0]), "step_us": step_us, "baseline_plain_numpy_us": base_us,
                           "ratio_step_over_plain": step_us / base_us}
    return out


def bench_recorder(ticks: int = 3000, pause_s: float = 0.001) -> dict[str, Any]:
    """Per-tick recording cost on the loop's thread: our pipe to the writer process vs writing in the loop (1 MiB chunks).

    Ticks are paced (``pause_s`` idle between them, as a loop waiting for its deadline is), with the
    loop's GIL switch interval, so the writer thread runs when the loop would be idle.
    """
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(0.0002)
    from mcap.writer import CompressionType, Writer

    from companion.recorder import Recorder
    from protocol.codec import Codec
    from protocol.mavlink import dialect as d

    a, b = Codec(1, 1), Codec(255, 191)
    frames = [b.feed(a.encode(d.MAVLink_attitude_message(i * 20, 0.01, 0, 0, 0, 0, 0)))[0] for i in range(ticks)]
    ov = d.MAVLink_rc_channels_override_message(1, 1, *([1500] + [65535] * 17))
    ov_raw = Codec(255, 191).encode(ov)
    rec_row = {"tick": 0, "t_s": 0.0, "mode": "ENGAGED", "reference_rad": 0.5, "roll_rad": 0.1, "augmented_rad": 0.2,
               "error_rad": 0.4, "terms": {"p": 0.1, "i": 0.2}, "aileron_rad": 0.05, "aileron_deg": 2.8,
               "aileron_pwm": 1530, "stepped": True}
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(os.path.join(tmp, "q.mcap"), drop_when_busy=True)
        costs = []
        for i in range(ticks):
            t0 = time.perf_counter_ns()
            rec.rx(frames[i], time.time_ns())
            rec.tx(ov, ov_raw, time.time_ns())
            rec.control(dict(rec_row, tick=i), time.time_ns(), i)
            rec.commit()  # one write per tick, as the loop does
            costs.append(time.perf_counter_ns() - t0)
            time.sleep(pause_s)
        rec.close()
        dropped = rec.stats.dropped
        from protocol.schema import encode_message_json

        f = open(os.path.join(tmp, "s.mcap"), "wb")
        w = Writer(f, compression=CompressionType.ZSTD)  # default 1 MiB chunks, in the loop thread
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        ch = [w.register_channel(t, "json", sid) for t in ("a", "b", "c")]
        chr_ = [w.register_channel(t, "mavlink", 0) for t in ("ra", "rb")]
        base = []
        for i in range(ticks):
            t0 = time.perf_counter_ns()
            now = time.time_ns()
            w.add_message(chr_[0], now, frames[i].raw, now)
            w.add_message(ch[0], now, encode_message_json(frames[i].msg), now)
            w.add_message(chr_[1], now, ov_raw, now)
            w.add_message(ch[1], now, encode_message_json(ov), now)
            w.add_message(ch[2], now, json.dumps(dict(rec_row, tick=i)).encode(), now)
            base.append(time.perf_counter_ns() - t0)
            time.sleep(pause_s)
        w.finish()
        f.close()
    sys.setswitchinterval(old_switch)
    c, bse = np.array(costs) / 1e3, np.array(base) / 1e3
    return {"queue_per_tick_us": {"p50": float(np.median(c)), "p99": float(np.percentile(c, 99)), "max": float(c.max())},
            "baseline_inline_1MiB_per_tick_us": {"p50": float(np.median(bse)), "p99": float(np.percentile(bse, 99)), "max": float(bse.max())},
            "ratio_worst_inline_over_worst_queue": float(bse.max() / c.max()),
            "ticks": ticks, "pause_between_ticks_s": pause_s, "queue_dropped": dropped}


def bench_sitl(clock: str, rate: float, duration: float, controller: str = "pi-ffc") -> dict[str, Any]:
    from tools.sitl import build_parser, run_sitl

    with tempfile.TemporaryDirectory() as tmp:
        args = build_parser().parse_args(["--clock", clock, "--rate", f"{rate:g}", "--duration", f"{duration:g}",
                                          "--controller", controller, "--no-plot", "--out", tmp])
        s = run_sitl(args, log=lambda m: print(m, file=sys.stderr))
    out = {"clock": clock, "rate_hz": rate, "duration_s": duration, "wall_s": s["wall_time_s"], "timing": s["timing"]}
    if clock == "lockstep":
        out["simulated_s_per_wall_s"] = duration / s["wall_time_s"]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools bench", description=__doc__)
    p.add_argument("--quick", action="store_true", help="shorter runs (for a smoke check)")
    p.add_argument("--only", choices=["codec", "controller", "recorder", "sitl"], action="append", help="run only these (repeatable)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    only = set(a.only or ["codec", "controller", "recorder", "sitl"])
    res: dict[str, Any] = {}
    dur = 5.0 if a.quick else 20.0
    if "codec" in only:
        print("bench: codec ...", file=sys.stderr)
        res["codec"] = bench_codec()
    if "controller" in only:
        print("bench: controller step ...", file=sys.stderr)
        res["controller"] = bench_controller()
    if "recorder" in only:
        print("bench: recorder ...", file=sys.stderr)
        res["recorder"] = bench_recorder()
    if "sitl" in only:
        print("bench: lockstep SITL 60 s ...", file=sys.stderr)
        res["lockstep_60s"] = bench_sitl("lockstep", 50.0, 15.0 if a.quick else 60.0)
        for rate in (50.0, 250.0):
            print(f"bench: realtime SITL {dur:g} s at {rate:g} Hz ...", file=sys.stderr)
            res[f"realtime_{int(rate)}hz"] = bench_sitl("realtime", rate, dur)
    print(json.dumps(res, indent=2, default=lambda o: o if not isinstance(o, float) or math.isfinite(o) else None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
