"""One campaign run: a real lockstep flight (plantsim and the companion as processes on loopback
UDP, recorded to its own MCAP file) and its row of figures.

The command lines are ``tools.sitl``'s (:func:`tools.sitl.flight_commands`), the figures are
``tools.logs.metrics``' step and timing metrics of the recording, so a campaign row and a
``python -m tools sitl`` summary of the same settings agree. The processes are forked by a
:mod:`~tools.campaign._launcher` that has imported both once (``launch="fork"``, the default
on Linux), or started as ``python -m companion.cli`` / ``python -m plantsim.cli``
(``launch="exec"``, as ``tools sitl`` does).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from tools.campaign.spec import RUN_KEYS, run_id

__all__ = ["Launcher", "fly_run", "sitl_namespace", "ROW_COLUMNS", "WALL_CLOCK_COLUMNS", "LAUNCH_MODES"]

LAUNCH_MODES = ("fork", "exec")

# the row, in column order; the run keys (and ``draw``) come first
FIGURE_COLUMNS: tuple[str, ...] = (
    "status",  # ok | failed | timeout | lost
    "reason",  # the companion's own word on how the run ended
    "companion_exit",
    "plant_exit",
    "rise_s",  # true roll, 10-90 % of the step (python-control step_info)
    "settling_s",  # true roll, 2 % band about its own final value; empty (nan) when not settled
    "settled",  # verdict: final within 2 % of the step and inside the band for the last 10 % of the window
    "overshoot_pct",
    "undershoot_pct",
    "final",  # true roll's final value, normalised by the step (1 = tracks)
    "aileron_peak_deg",
    "aileron_saturated_s",
    "track_rms_deg",  # RMS of reference - true roll over the flight after engage
    "ticks",  # controller steps recorded
    "controller_steps",
    "held_ticks",
    "stale_events",
    "latency_p50_us",  # ATTITUDE receipt to override sent (wall clock)
    "latency_p99_us",
    "flight_wall_s",  # request to both processes gone (wall clock)
    "startup_s",  # request to the first controller tick (wall clock)
    "mcap",  # relative to the campaign directory
    "error",  # failed runs: what went wrong and the tails of both logs
)
ROW_COLUMNS: tuple[str, ...] = ("run_index", "run_id", *RUN_KEYS, "draw", *FIGURE_COLUMNS)
WALL_CLOCK_COLUMNS = frozenset({"latency_p50_us", "latency_p99_us", "flight_wall_s", "startup_s", "error",
                                "held_ticks", "stale_events"})
"""Columns that depend on the wall clock (timing, and the plant's re-sends after silence under load):
everything else is the same on any executor."""

_LOG_TAIL_LINES = 12


def sitl_namespace(run: dict[str, Any], timeout_s: float) -> argparse.Namespace:
    """``tools sitl``'s options for ``run`` (lockstep), so its command lines can be reused."""
    from tools.sitl import build_parser

    argv = ["--clock", "lockstep", "--controller", run["controller"], "--model", run["model"],
            "--reference", run["reference"], "--amplitude", f"{run['amplitude_deg']:g}",
            "--duration", f"{run['duration_s']:g}", "--rate", f"{run['rate_hz']:g}",
            "--seed", str(run["seed"]), "--noise-deg", f"{run['noise_deg']:g}",
            "--timeout", f"{timeout_s:g}", "--no-plot"]
    for k, v in run["params"].items():
        argv += ["--param", f"{k}={v:g}"]
    ns = build_parser().parse_args(argv)
    ns.gain_scale, ns.disturbance = run["gain_scale"], run["disturbance"]  # plant options flight_commands passes on
    return ns


def _commands(run: dict[str, Any], port: int, mcap: Path, timeout_s: float) -> tuple[list[str], list[str]]:
    from tools.sitl import flight_commands

    return flight_commands(sitl_namespace(run, timeout_s), port, mcap)


def flight_env() -> dict[str, str]:
    """The flight processes' environment: MAVLink 2, unbuffered output, one BLAS thread (their
    matrices are tiny; a BLAS thread pool per process only competes for the cores)."""
    return dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1",
                OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


class Launcher:
    """A client of one :mod:`~tools.campaign._launcher` process, started on first use.

    One per thread (:meth:`for_thread`): a request is answered before the next goes out.
    """

    _local = threading.local()

    def __init__(self) -> None:
        self._proc: subprocess.Popen | None = None
        self.preload_s: float | None = None

    @classmethod
    def for_thread(cls) -> Launcher:
        la = getattr(cls._local, "launcher", None)
        if la is None:
            la = cls._local.launcher = cls()
        return la

    def _start(self) -> subprocess.Popen:
        env = flight_env()
        proc = subprocess.Popen([sys.executable, "-m", "tools.campaign._launcher"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=None, env=env, text=True, bufsize=1)
        ready = proc.stdout.readline()
        try:
            status = json.loads(ready)
        except ValueError:
            status = {}
        if not status.get("ready"):
            proc.kill()
            raise RuntimeError(f"the flight launcher did not start: {ready!r}")
        self.preload_s = status.get("preload_s")
        return proc

    def request(self, req: dict[str, Any]) -> dict[str, Any]:
        for attempt in (1, 2):  # a launcher that died (killed, out of memory) is started afresh once
            if self._proc is None or self._proc.poll() is not None:
                self._proc = self._start()
            try:
                self._proc.stdin.write(json.dumps(req) + "\n")
                self._proc.stdin.flush()
                line = self._proc.stdout.readline()
                if line:
                    return json.loads(line)
            except (BrokenPipeError, OSError):
                pass
            self.close()
            if attempt == 2:
                raise RuntimeError("the flight launcher died during a flight")
        raise AssertionError("unreachable")

    def close(self) -> None:
        p, self._proc = self._proc, None
        if p is not None and p.poll() is None:
            try:
                p.stdin.close()
                p.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                p.kill()


def _exec_flight(req: dict[str, Any]) -> dict[str, Any]:
    """What the launcher does, with two ``python -m`` processes (``launch="exec"``)."""
    from tools.sitl import wait_udp_bound

    env = flight_env()
    t0 = time.monotonic()
    marks: dict[str, float] = {}
    with open(req["companion_out"], "wb") as out, open(req["companion_log"], "wb") as clog, \
            open(req["plant_log"], "wb") as plog:
        comp = subprocess.Popen([sys.executable, *req["companion"]], stdout=out, stderr=clog,
                                stdin=subprocess.DEVNULL, env=env)
        wait_udp_bound(req["port"], 30.0, alive=lambda: comp.poll() is None)
        marks["bound"] = time.monotonic() - t0
        plant = subprocess.Popen([sys.executable, *req["plant"]], stdout=subprocess.DEVNULL, stderr=plog,
                                 stdin=subprocess.DEVNULL, env=env)
        marks["plant"] = time.monotonic() - t0
        timed_out = False
        try:
            comp.wait(max(0.0, req["timeout_s"] - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            timed_out = True
            comp.terminate()
            try:
                comp.wait(5)
            except subprocess.TimeoutExpired:
                comp.kill()
                comp.wait()
        marks["companion_done"] = time.monotonic() - t0
        plant.terminate()
        try:
            plant.wait(5)
        except subprocess.TimeoutExpired:
            plant.kill()
            plant.wait()
        marks["plant_done"] = time.monotonic() - t0
    return {"companion_exit": comp.returncode, "plant_exit": plant.returncode, "timed_out": timed_out, "t": marks}


def _tail(path: Path, n: int = _LOG_TAIL_LINES) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(lines[-n:])


def _f(d: dict[str, Any] | None, key: str) -> float:
    v = (d or {}).get(key)
    return float(v) if isinstance(v, (int, float)) and math.isfinite(float(v)) else float("nan")


def _figures(mcap: Path, run: dict[str, Any]) -> dict[str, Any]:
    """Step, aileron and tracking figures of the TRUE roll from the recording (deterministic in lockstep)."""
    import numpy as np

    from protocol import topics
    from tools.logs.columns import read_flight
    from tools.logs.metrics import control_arrays, flight_step_metrics

    flight = read_flight(str(mcap), topic_filter=[topics.CONTROL])
    out: dict[str, Any] = {}
    c = control_arrays(flight)
    if not c:
        return out
    out["ticks"] = int(c["t_s"].size)  # controller steps in the recording (held repeats left out)
    r, y = c["reference_rad"].astype(float), c["roll_rad"].astype(float)
    ok = np.isfinite(r) & np.isfinite(y)
    if ok.any():
        out["track_rms_deg"] = float(np.degrees(np.sqrt(np.mean((r[ok] - y[ok]) ** 2))))
    ail = c.get("aileron_deg")
    if ail is not None and ail.size:
        out["aileron_peak_deg"] = float(np.nanmax(np.abs(ail.astype(float))))
        sat = c.get("saturated")
        t = c["t_s"].astype(float)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        out["aileron_saturated_s"] = float(np.sum(sat.astype(bool)) * dt) if sat is not None else float("nan")
    if run["reference"] == "step":
        st = flight_step_metrics(flight)
        tr = st.get("true_roll") or {}
        out.update(rise_s=_f(tr, "rise_time_s"), settling_s=_f(tr, "settling_time_s"),
                   overshoot_pct=_f(tr, "overshoot_pct"), undershoot_pct=_f(tr, "undershoot_pct"),
                   final=_f(tr, "final_value"))
        window = float(c["t_s"][-1] - st["step_time_s"]) if st else float("nan")
        out["settled"] = bool(
            math.isfinite(out["final"]) and abs(out["final"] - 1.0) <= 0.02
            and math.isfinite(out["settling_s"]) and out["settling_s"] <= 0.9 * window
        )
        if not out["settled"]:
            out["settling_s"] = float("nan")  # a step that never settled has no settling time
    return out


def fly_run(run: dict[str, Any], out_dir: str | Path, *, index: int = 0, timeout_s: float = 120.0,
            launch: str = "fork") -> dict[str, Any]:
    """Fly ``run`` (a dict of :data:`~tools.campaign.spec.RUN_KEYS`), return its results row.

    Never raises for a flight that goes wrong: the row says ``status`` and carries the tail of the
    logs in ``error``. The MCAP file and both logs are in ``out_dir/runs/<run_id>.*``.
    """
    import uuid

    out_dir = Path(out_dir)
    rid = run_id(run)
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    final = runs_dir / rid
    # this attempt's own file names, renamed when it ends: the flight of a worker that was lost
    # (and is still finishing) never writes into the file of its retry
    base = runs_dir / f".{rid}.{os.getpid()}-{uuid.uuid4().hex[:6]}"
    mcap = Path(str(base) + ".mcap")
    row: dict[str, Any] = {k: None for k in ROW_COLUMNS}
    row.update({k: run.get(k) for k in (*RUN_KEYS, "draw")}, run_index=index, run_id=rid,
               mcap=str(final.with_suffix(".mcap").relative_to(out_dir)))
    row["params"] = json.dumps(run["params"], sort_keys=True)
    from tools.sitl import free_udp_port

    port = free_udp_port()
    comp_cmd, plant_cmd = _commands(run, port, mcap, timeout_s)
    req = {"companion": comp_cmd, "plant": plant_cmd, "port": port, "timeout_s": timeout_s,
           "companion_out": str(base) + ".companion.json", "companion_log": str(base) + ".companion.log",
           "plant_log": str(base) + ".plant.log"}
    wall0_ns = time.time_ns()
    t0 = time.monotonic()
    try:
        rep = Launcher.for_thread().request(req) if launch == "fork" else _exec_flight(req)
    except Exception as exc:  # the launcher itself failed: the row says so, the campaign goes on
        rep = {"error": f"{type(exc).__name__}: {exc}"}
    row["flight_wall_s"] = time.monotonic() - t0
    row["companion_exit"] = rep.get("companion_exit")
    row["plant_exit"] = rep.get("plant_exit")
    problems: list[str] = []
    if "error" in rep:
        problems.append(rep["error"])
    summary: dict[str, Any] = {}
    try:
        summary = json.loads(Path(req["companion_out"]).read_text() or "{}")
    except (OSError, ValueError):
        pass
    row["reason"] = summary.get("reason")
    pilot = summary.get("pilot") or {}
    for k in ("controller_steps", "held_ticks", "stale_events"):
        row[k] = pilot.get(k)
    lat = (summary.get("timing") or {}).get("latency") or {}
    row["latency_p50_us"], row["latency_p99_us"] = _f(lat, "p50_us"), _f(lat, "p99_us")
    if rep.get("timed_out"):
        problems.append(f"no end within {timeout_s:g} s wall; both processes stopped")
    elif rep.get("companion_exit") not in (0, None):
        problems.append(f"companion exit {rep['companion_exit']}")
    elif summary and summary.get("reason") != "duration reached":
        problems.append(f"the flight ended early: {summary.get('reason')}")
    if not problems:
        try:
            figs = _figures(mcap, run)
        except Exception as exc:  # a damaged recording is this run's failure, not the campaign's
            figs = {}
            problems.append(f"recording unreadable: {exc}")
        row.update(figs)
        if not figs.get("ticks"):
            problems.append("no controller tick recorded")
        else:
            first_tick_ns = _first_control_ns(mcap)
            if first_tick_ns:
                row["startup_s"] = (first_tick_ns - wall0_ns) / 1e9
    for suffix in (".mcap", ".companion.json", ".companion.log", ".plant.log"):
        try:
            os.replace(str(base) + suffix, str(final) + suffix)
        except FileNotFoundError:
            pass
    if problems:
        row["status"] = "timeout" if rep.get("timed_out") else "failed"
        tails = [f"[companion] {_tail(Path(str(final) + '.companion.log'))}",
                 f"[plant] {_tail(Path(str(final) + '.plant.log'))}"]
        row["error"] = "; ".join(problems) + "\n" + "\n".join(t for t in tails if t.strip() not in ("[companion]", "[plant]"))
    else:
        row["status"] = "ok"
    return row


def _first_control_ns(mcap: Path) -> int | None:
    from mcap.reader import make_reader

    from protocol import topics

    with open(mcap, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=[topics.CONTROL]):
            return m.log_time
    return None
