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
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["main"]


def _per_call_us(fn: Callable[..., object], n: int) -> float:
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
    from companion.registry import LINEAR_KINDS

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
    out["ff-2dof_fir"] = bench_ff2dof_fir(max(2000, n // 4))
    return out


def bench_ff2dof_fir(n: int = 5000) -> dict[str, Any]:
    """ff-2dof's step at fast loops while its FIR is busy (a reference change every 0.5 s): the FIR
    summed per table value (as flown) against the same controller's direct FIR, one term per tap;
    and after one step, its one change summed alone (as flown) against the window's product."""
    from companion.ff2dof import FF2DOFParams, build_ff2dof

    out: dict[str, Any] = {}
    for rate in (250.0, 1000.0):
        per: dict[str, float] = {}
        for name, blocks in (("per_table_value", True), ("baseline_per_tap", False)):
            c = build_ff2dof(FF2DOFParams(), 1.0 / rate)
            c._blocks = c._blocks and blocks
            c._sparse = False  # the window's product on every tick, as a reference that moves often keeps it
            every = int(rate // 2)
            refs = [0.1 * ((i // every) % 5) for i in range(n)]
            t0 = time.perf_counter()
            for r in refs:
                c.step(r, 0.0)
            per[name] = (time.perf_counter() - t0) / n * 1e6
        # a step: one change within the window, summed alone (as flown) against the window's product
        for name, sparse in (("step_sum_of_changes", True), ("step_window_product", False)):
            c = build_ff2dof(FF2DOFParams(), 1.0 / rate)
            c._sparse = sparse
            t0 = time.perf_counter()
            for i in range(n):
                c.step(0.5 if i else 0.0, 0.0)
            per[name] = (time.perf_counter() - t0) / n * 1e6
        out[f"{rate:g}_hz"] = {"taps": build_ff2dof(FF2DOFParams(), 1.0 / rate)._n_taps, "step_us": per["per_table_value"],
                               "baseline_per_tap_step_us": per["baseline_per_tap"],
                               "ratio_baseline_over_step": per["baseline_per_tap"] / per["per_table_value"],
                               "after_a_step_us": per["step_sum_of_changes"],
                               "after_a_step_window_product_us": per["step_window_product"]}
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


def bench_flight_cpu(duration: float = 120.0, rate: float = 50.0, controller: str = "ff-2dof",
                     clock: str = "lockstep", plant_args: tuple[str, ...] = (), cpu: str = "auto",
                     start: str = "fork", env: dict[str, str] | None = None) -> dict[str, Any]:
    """CPU seconds of one recorded flight, per process: plant, companion (its flight process) and writer.

    Flown by ``tools sitl``'s own :func:`tools.sitl.run_sitl` (forks of this process unless
    ``start`` is ``"exec"``; a lockstep pair on one CPU unless ``cpu`` is ``"off"``:
    :mod:`tools.cpu`; ``plant_args`` added to the plant's options; ``env`` added to the flight's
    environment), whose summary gives each
    process's CPU from ``wait4``: the companion's includes its writer (a child it waits for); the
    writer reports its own time at close, and the companion's flight process is the difference.
    """
    from tools.sitl import build_parser, run_sitl

    with tempfile.TemporaryDirectory() as tmp:
        args = build_parser().parse_args(["--clock", clock, "--rate", f"{rate:g}", "--duration", f"{duration:g}",
                                          "--controller", controller, "--no-plot", "--out", tmp, "--cpu", cpu,
                                          "--start", start])
        args.plant_extra = list(plant_args)
        args.env_extra = dict(env or {})
        s = run_sitl(args, log=lambda _m: None)
    if s["cpu_s"] is None:
        raise RuntimeError(f"the {controller} flight's processes were not reaped here (companion exit {s['companion_exit']})")
    summary = s["companion"]
    rec = summary.get("recorder") or {}
    both, plant_s = float(s["cpu_s"]["companion_and_writer"]), float(s["cpu_s"]["plant"])
    writer = rec.get("writer_cpu_s")
    wall, claim_cpu, started = s["wall_time_s"], s["cpu"], s["start"]
    out: dict[str, Any] = {"clock": clock, "rate_hz": rate, "duration_s": duration, "controller": controller,
                           "wall_s": wall, "cpu_s": {"plant": plant_s, "companion_and_writer": both}, "cpu": claim_cpu,
                           "start": started}
    if writer is not None:
        out["cpu_s"].update({"companion": both - writer, "writer": writer})
    out["cpu_s"]["all"] = plant_s + both
    out["cpu_s_per_simulated_s"] = {k: v / duration for k, v in out["cpu_s"].items()}
    out["recorded_messages"] = rec.get("written")
    out["dropped"] = rec.get("dropped")
    out["timing"] = summary.get("timing")
    return out


PREVIOUS_FLIGHT_CPU_S = {"plant": 2.8, "companion_and_writer": 3.8, "all": 6.6}
"""A 120 s lockstep ff-2dof flight before the recording and the plant were made cheaper (issue 21's
figures, measured the same way on this 2-core machine); kept for the table beside today's."""
PREVIOUS_STOP_FLIGHT_CPU_S = {"plant": 1.15, "companion": 1.62, "writer": 0.63, "companion_and_writer": 2.25, "all": 3.41}
"""The same flight after the first round of issue 21 (batched records, per-type JSON, the plant's poll
off, a forked writer), measured the same way at load average 0.2; the README's table then."""
PREVIOUS_ROUND_FLIGHT_CPU_S = {"plant": 0.89, "companion": 1.21, "writer": 0.50, "companion_and_writer": 1.71, "all": 2.60,
                               "plan_all": 3.21}
"""The same flight after the second round (one BLAS thread, no mavutil, a forked writer fed every 50 ms,
cached bytecode), measured the same way at load average 0.7 before the third (the writer's struct
decoding, no scipy in the flight processes, the plant's tick, a forked planner)."""
PREVIOUS_CAMPAIGN_RATIO = 0.88
"""Two campaign workers against one, flights per minute, measured then (14.5 s against 12.7 s)."""


def bench_flight_costs(duration: float = 120.0, rounds: int = 2) -> dict[str, Any]:
    """CPU per simulated second per process of a recorded lockstep flight, today's plant beside the
    plant busy-polling its link as it did by default before (``--lockstep-poll-ms 0.5``), the two
    interleaved so that the machine's load weighs on both alike; the median of ``rounds`` each."""
    from companion._mcap_writer import WRITER_BESIDE_ENV

    runs: dict[str, list[dict[str, Any]]] = {"now": [], "exec": [], "unpinned": [], "plant_polling_0.5ms": [],
                                             "plan_default": [], "start_up_1s": [], "start_up_1s_exec": [],
                                             "writer_beside": []}
    forked: list[float] = []
    for _ in range(rounds):
        runs["now"].append(bench_flight_cpu(duration))
        runs["exec"].append(bench_flight_cpu(duration, start="exec"))  # two fresh interpreters, as before
        runs["start_up_1s_exec"].append(bench_flight_cpu(1.0, start="exec"))
        runs["unpinned"].append(bench_flight_cpu(duration, cpu="off"))  # the two processes left to the scheduler
        forked.append(campaign_flight_cpu(duration))
        runs["start_up_1s"].append(bench_flight_cpu(1.0))  # what does not scale with the flight's length
        runs["plant_polling_0.5ms"].append(bench_flight_cpu(duration, plant_args=("--lockstep-poll-ms", "0.5")))
        # the recorder's writer on the other CPU, beside the pair, as it was before it stayed on theirs
        runs["writer_beside"].append(bench_flight_cpu(duration, env={WRITER_BESIDE_ENV: "1"}))
        # the default controller's flight: plan, whose solver process is a child the companion reaps
        # (its CPU is in the companion's figure)
        runs["plan_default"].append(bench_flight_cpu(duration, controller="plan"))
    out: dict[str, Any] = {"duration_s": duration, "rounds": rounds, "load_average_1min": os.getloadavg()[0]}
    for name, rs in runs.items():
        keys = set.intersection(*(set(r["cpu_s"]) for r in rs))
        med = {k: float(np.median([r["cpu_s"][k] for r in rs])) for k in keys}
        out[name] = {"cpu_s": med, "cpu_s_per_simulated_s": {k: v / duration for k, v in med.items()},
                     "wall_s": float(np.median([r["wall_s"] for r in rs])),
                     "recorded_messages": [r["recorded_messages"] for r in rs], "dropped": [r["dropped"] for r in rs]}
    now, old, free = out["now"]["cpu_s"], out["plant_polling_0.5ms"]["cpu_s"], out["unpinned"]["cpu_s"]
    ex = out["exec"]["cpu_s"]
    xd, xdp = "exec'd", "(exec'd)"
    lines = [f"flight cost bench: {duration:g} s lockstep ff-2dof flights at 50 Hz, recorded; CPU seconds (median of "
             f"{rounds}), per simulated second in brackets; load average {out['load_average_1min']:.1f}",
             f"  {'process':<22}{'now':>16}{xd:>18}{'unpinned':>18}{'plant polling':>18}"
             f"{'start-up':>10}{xdp:>10}{'last round':>18}{'first round':>18}{'before (issue 21)':>20}"]
    st, st_ex = out["start_up_1s"]["cpu_s"], out["start_up_1s_exec"]["cpu_s"]
    for k in ("plant", "companion", "writer", "companion_and_writer", "all"):
        if k not in now:
            continue
        prev = PREVIOUS_FLIGHT_CPU_S.get(k)
        stop = PREVIOUS_STOP_FLIGHT_CPU_S[k]
        last = PREVIOUS_ROUND_FLIGHT_CPU_S[k]
        cols = "".join(f"{d.get(k, math.nan):9.2f} ({d.get(k, math.nan) / duration:.4f})" for d in (ex, free, old))
        lines.append(f"  {k:<22}{now[k]:7.2f} ({now[k] / duration:.4f}){cols}"
                     f"{st.get(k, math.nan):10.2f}{st_ex.get(k, math.nan):10.2f}{last:9.2f} ({last / 120:.4f})"
                     f"{stop:9.2f} ({stop / 120:.4f})" + (f"{prev:11.2f} ({prev / 120:.4f})" if prev else ""))
    ticks = duration * 50.0
    per_tick = {k: (now[k] - st[k]) / (ticks - 50.0) * 1e6 for k in ("plant", "companion", "writer") if k in now and k in st}
    lines.append("  start-up: a 1 s flight's CPU; per 20 ms tick beyond it: "
                 + ", ".join(f"{k} {v:.0f} us" for k, v in per_tick.items()))
    cpus = sorted({r["cpu"] for r in runs["now"] if r.get("cpu") is not None})
    lines.append(f"  now: as tools sitl flies: both processes forks of the tool, on one CPU ({', '.join(map(str, cpus)) or 'none was free: unpinned'}; "
                 "tools.cpu, as campaigns fly lockstep too); exec'd: fresh interpreters on one CPU (--start exec, "
                 "as before); unpinned: forks left to the scheduler (--cpu off); start-up: a 1 s flight")
    lines.append(f"  wall: {out['now']['wall_s']:.1f} s now, {out['unpinned']['wall_s']:.1f} s unpinned, "
                 f"{out['plant_polling_0.5ms']['wall_s']:.1f} s with the plant polling")
    wb = out["writer_beside"]
    lines.append(f"  the writer beside the pair, on another CPU (as before): all {wb['cpu_s']['all']:.2f} (plant "
                 f"{wb['cpu_s']['plant']:.2f}, companion {wb['cpu_s'].get('companion', math.nan):.2f}, writer "
                 f"{wb['cpu_s'].get('writer', math.nan):.2f}), {wb['wall_s']:.1f} s of wall time")
    pl = out["plan_default"]["cpu_s"]
    lines.append(f"  the same flight with plan (the default controller): all {pl['all']:.2f} (plant {pl['plant']:.2f}, "
                 f"companion with its solver process {pl.get('companion', math.nan):.2f}, writer {pl.get('writer', math.nan):.2f}); "
                 f"last round {PREVIOUS_ROUND_FLIGHT_CPU_S['plan_all']:.2f}")
    out["campaign_forked_cpu_s"] = float(np.median(forked))
    lines.append(f"  the same flight forked by a campaign's warm launchers (no interpreter start, no imports): all "
                 f"{out['campaign_forked_cpu_s']:.2f} (the results' cpu_s column)")
    out["per_tick_us"] = per_tick
    print("\n".join(lines), file=sys.stderr)
    out["table"] = lines
    return out


def campaign_flight_cpu(duration: float = 120.0, controller: str = "ff-2dof") -> float:
    """CPU seconds of one recorded lockstep flight as a campaign flies it: forked by the warm
    launchers (their start paid once, before), on one CPU; the row's ``cpu_s``."""
    from tools.campaign.flight import Launcher, fly_run
    from tools.campaign.spec import parse_spec

    run = parse_spec({"duration_s": duration, "controller": controller}).runs()[0]
    with tempfile.TemporaryDirectory() as tmp:
        try:
            Launcher.pair()[0].start()
            Launcher.pair()[1].start()
            row = fly_run(run, tmp, launch="fork", timeout_s=max(120.0, 5.0 * duration))
        finally:
            Launcher.close_pair()
    if row["status"] != "ok" or row.get("cpu_s") is None:
        raise RuntimeError(f"the campaign flight failed: {row.get('status')}: {row.get('error')}")
    return float(row["cpu_s"])


def _campaign_spec(path: str, n: int, duration: float) -> None:
    seeds = list(range((n + 1) // 2))
    with open(path, "w") as f:
        f.write(f"duration_s = {duration:g}\nnoise_deg = 0.05\n[grid]\ncontroller = [\"pi\", \"pi-ffc\"]\nseed = {seeds}\n")


CAMPAIGN_BENCH_FLIGHTS = 40
"""Flights of the campaign bench: a campaign's size (the shipped examples fly 80 and 100), so the
executors' own start (the pool spawns its workers, each starts its launchers: about 2.4 s here)
is paid once in it, as in a campaign, not in every sixth flight as with 12."""


def bench_campaign(n_flights: int = CAMPAIGN_BENCH_FLIGHTS, duration: float = 30.0,
                   startup_flights: int = 4) -> dict[str, Any]:
    """Flights per minute on one worker, the local pool and a local Dask cluster, side by side, and
    what one flight costs end to end: started as two ``python -m`` processes (the campaign's exec
    mode, as ``tools sitl --start exec``; the baseline) against forked by the warm launcher."""
    from tools.campaign.cli import run_campaign
    from tools.campaign.executors import default_workers
    from tools.campaign.flight import Launcher, fly_run
    from tools.campaign.spec import parse_spec

    out: dict[str, Any] = {"duration_s": duration, "cores": default_workers(), "load_average_1min_before": os.getloadavg()[0]}
    run = parse_spec({"duration_s": duration}).runs()[0]
    with tempfile.TemporaryDirectory() as tmp:
        per: dict[str, dict[str, float]] = {}
        for mode in ("exec", "fork"):
            if mode == "fork":
                fly_run(run, tmp, launch="fork")  # the launcher's own start, paid once per worker
            walls, starts = [], []
            for _ in range(startup_flights):
                t0 = time.monotonic()
                row = fly_run(run, tmp, launch=mode)
                walls.append(time.monotonic() - t0)
                starts.append(row["startup_s"] if row["status"] == "ok" else math.nan)
            per[mode] = {"flight_wall_s_median": float(np.median(walls)), "startup_s_median": float(np.nanmedian(starts)),
                         "flight_wall_s_min": float(np.min(walls))}
        Launcher.close_pair()
        out["per_flight"] = per
        out["ratio_exec_over_fork_wall"] = per["exec"]["flight_wall_s_median"] / per["fork"]["flight_wall_s_median"]
        spec = os.path.join(tmp, "bench.toml")
        _campaign_spec(spec, n_flights, duration)
        rates: dict[str, Any] = {}
        quiet = lambda s: None  # noqa: E731
        for name, kw in (("one_worker", {"workers": 1}), ("pool", {"workers": None})):
            print(f"bench: campaign of {n_flights} x {duration:g} s on {name} ...", file=sys.stderr)
            t0 = time.monotonic()
            res = run_campaign(spec, os.path.join(tmp, name), plots=False, log=quiet, **kw)
            wall = time.monotonic() - t0
            rates[name] = {"flights": len(res["flown"]), "wall_s": wall, "flights_per_min": len(res["flown"]) / wall * 60,
                           "failed": sum(r["status"] != "ok" for r in res["rows"]), "workers": res["workers"]}
        try:
            from distributed import LocalCluster
        except ImportError:
            rates["dask_local"] = {"skipped": "dask[distributed] is not installed"}
        else:
            print(f"bench: campaign of {n_flights} x {duration:g} s on a local Dask cluster ...", file=sys.stderr)
            with LocalCluster(n_workers=default_workers(), threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster:
                t0 = time.monotonic()
                res = run_campaign(spec, os.path.join(tmp, "dask"), scheduler=cluster.scheduler_address,
                                   plots=False, log=quiet)
                wall = time.monotonic() - t0
            rates["dask_local"] = {"flights": len(res["flown"]), "wall_s": wall,
                                   "flights_per_min": len(res["flown"]) / wall * 60,
                                   "failed": sum(r["status"] != "ok" for r in res["rows"]), "workers": res["workers"]}
        out["campaign"] = rates
    out["load_average_1min_after"] = os.getloadavg()[0]
    lines = [f"campaign bench: {n_flights} lockstep flights of {duration:g} s, {out['cores']} cores, load average "
             f"{out['load_average_1min_before']:.1f} before / {out['load_average_1min_after']:.1f} after "
             "(wall includes each executor's own start: pool spawn, launchers; the Dask cluster was up before)"]
    for name, r in rates.items():
        if "skipped" in r:
            lines.append(f"  {name:<11} skipped: {r['skipped']}")
        else:
            lines.append(f"  {name:<11} {r['flights_per_min']:6.1f} flights/min  ({r['flights']} in {r['wall_s']:.1f} s, "
                         f"{r['failed']} failed)")
    one, pool = rates["one_worker"], rates["pool"]
    if one.get("flights_per_min") and pool.get("flights_per_min"):
        out["ratio_pool_over_one_worker"] = pool["flights_per_min"] / one["flights_per_min"]
        lines.append(f"  {pool['workers']} against 1: {out['ratio_pool_over_one_worker']:.2f}x the flights per "
                     f"minute (before: {PREVIOUS_CAMPAIGN_RATIO:.2f}x)")
    for mode, p in per.items():
        label = "python -m, exec'd" if mode == "exec" else "forked by the launcher"
        lines.append(f"  one {duration:g} s flight, {label:<26}: {p['flight_wall_s_median']:.2f} s end to end "
                     f"(min {p['flight_wall_s_min']:.2f}), start-up to first tick {p['startup_s_median']:.2f} s")
    print("\n".join(lines), file=sys.stderr)
    out["table"] = lines
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools bench", description=__doc__)
    p.add_argument("--quick", action="store_true", help="shorter runs (for a smoke check)")
    p.add_argument("--only", choices=["codec", "controller", "recorder", "flight", "baseline", "sitl", "campaign", "live"],
                   action="append",
                   help="run only these (repeatable)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    only = set(a.only or ["codec", "controller", "recorder", "flight", "baseline", "sitl", "campaign", "live"])
    res: dict[str, Any] = {}
    dur = 5.0 if a.quick else 60.0  # real-time flights: the deadlines are judged over 60 s
    if "codec" in only:
        print("bench: codec ...", file=sys.stderr)
        res["codec"] = bench_codec()
    if "controller" in only:
        print("bench: controller step ...", file=sys.stderr)
        res["controller"] = bench_controller()
    if "recorder" in only:
        print("bench: recorder ...", file=sys.stderr)
        res["recorder"] = bench_recorder()
    if "flight" in only:
        print("bench: CPU per process of recorded lockstep flights ...", file=sys.stderr)
        res["flight_cpu"] = bench_flight_costs(30.0 if a.quick else 120.0, 1 if a.quick else 2)
    if "baseline" in only:
        from tools.bench_baseline import ISSUE_21_REV, compare, table

        print(f"bench: the flight's CPU against {ISSUE_21_REV}'s, flown beside it ...", file=sys.stderr)
        res["baseline"] = compare(ISSUE_21_REV, ("ff-2dof",), 30.0 if a.quick else 120.0, 1 if a.quick else 2)
        print("\n".join(table(res["baseline"])), file=sys.stderr)
    if "sitl" in only:
        print("bench: lockstep SITL 60 s ...", file=sys.stderr)
        res["lockstep_60s"] = bench_sitl("lockstep", 50.0, 15.0 if a.quick else 60.0)
        for rate in (50.0, 250.0, 1000.0):
            print(f"bench: realtime SITL {dur:g} s at {rate:g} Hz ...", file=sys.stderr)
            res[f"realtime_{int(rate)}hz"] = bench_sitl("realtime", rate, dur)
    if "campaign" in only:
        print("bench: campaign flights/min and per-flight start-up ...", file=sys.stderr)
        res["campaign"] = bench_campaign(6 if a.quick else CAMPAIGN_BENCH_FLIGHTS, 10.0 if a.quick else 30.0,
                                         2 if a.quick else 4)
    if "live" in only:
        from tools.bench_live import bench_live

        print("bench: the live view's cost to real-time flights (and a stalled viewer) ...", file=sys.stderr)
        res["live"] = bench_live(10.0 if a.quick else 30.0, 10.0, 1 if a.quick else 2)
    print(json.dumps(res, indent=2, default=lambda o: o if not isinstance(o, float) or math.isfinite(o) else None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
