"""One campaign run: a real lockstep flight (plantsim and the companion as processes on loopback
UDP, recorded to its own MCAP file) and its row of figures.

The command lines are ``tools.sitl``'s (:func:`tools.sitl.flight_commands`), the figures are
``tools.logs.metrics``' step and timing metrics of the recording, so a campaign row and a
``python -m tools sitl`` summary of the same settings agree. The processes are forked by two
:mod:`~tools.campaign._launcher` processes that have imported the companion and the plant once
(``launch="fork"``, the default), or started as ``python -m companion.cli`` / ``python -m plantsim.cli``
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

from protocol.process import DIE_WITH_PARENT_ENV
from tools.campaign.spec import RUN_KEYS, run_id
from tools.cpu import CpuClaim, claim_cpu, unpinned_env

__all__ = ["Launcher", "fly_run", "sitl_namespace", "plant_fault_options", "ROW_COLUMNS", "WALL_CLOCK_COLUMNS", "LAUNCH_MODES",
           "cancel_flights"]

LAUNCH_MODES = ("fork", "exec")

# the row, in column order; the run keys (and ``draw``) come first
FIGURE_COLUMNS: tuple[str, ...] = (
    "status",  # ok | failed | timeout | lost
    "reason",  # the companion's own word on how the run ended
    "companion_exit",
    "plant_exit",
    "rise_s",  # true roll, 10-90 % of the step (python-control step_info); rise, overshoot and
    # undershoot are empty when the verdict gives none, or the final value is not within 10 % of the step
    "settling_s",  # true roll, 2 % band; empty (nan) unless the verdict is "tracked"
    "verdict",  # tools.logs.metrics' verdict on the true roll's step: tracked, did not settle, ...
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
    "cpu_s",  # CPU seconds of the flight's processes: companion (with its writer and solver) and plant
    "startup_s",  # request to the first controller tick (wall clock)
    "mcap",  # relative to the campaign directory
    "error",  # failed runs: what went wrong and the tails of both logs
)
ROW_COLUMNS: tuple[str, ...] = ("run_index", "run_id", *RUN_KEYS, "draw", *FIGURE_COLUMNS)
WALL_CLOCK_COLUMNS = frozenset({"latency_p50_us", "latency_p99_us", "flight_wall_s", "cpu_s", "startup_s", "error",
                                "held_ticks", "stale_events"})
"""Columns that depend on the wall clock (timing, and the plant's re-sends after silence under load):
everything else is the same on any executor."""

_LOG_TAIL_LINES = 12

_ACTIVE: set[int] = set()  # pids of this process's flights (forked by its launchers, or exec'd) now flying


def cancel_flights() -> None:
    """SIGTERM every flight process this process started and that is still flying (safe in a signal
    handler: the flight's own wait then returns, and its plant is stopped as usual)."""
    import signal

    for pid in list(_ACTIVE):
        try:
            os.kill(pid, signal.SIGTERM)
        except (ProcessLookupError, PermissionError):
            _ACTIVE.discard(pid)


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
    ns.plant_extra = plant_fault_options(run)
    return ns


_LINK_OPTIONS = {"link_loss": "--link-loss", "link_delay_ms": "--link-delay-ms", "link_jitter_ms": "--link-jitter-ms",
                 "link_duplicate": "--link-duplicate", "link_corrupt": "--link-corrupt"}


def plant_fault_options(run: dict[str, Any]) -> list[str]:
    """The plant's options for ``run``'s link faults and RC failsafe (none at their defaults)."""
    out: list[str] = []
    for key, option in _LINK_OPTIONS.items():
        if run.get(key, 0.0):
            out += [option, f"{run[key]:g}"]
    if run.get("rc_lost_s", 0.0) > 0.0:
        start = run.get("rc_lost_at_s", 0.0)
        out += ["--rc-lost", f"{start:g}:{start + run['rc_lost_s']:g}"]
    return out


def _commands(run: dict[str, Any], port: int, mcap: Path, timeout_s: float) -> tuple[list[str], list[str]]:
    from tools.sitl import flight_commands

    return flight_commands(sitl_namespace(run, timeout_s), port, mcap)


def flight_env() -> dict[str, str]:
    """The flight processes' environment: MAVLink 2, unbuffered output, one BLAS thread (their
    matrices are tiny; a BLAS thread pool per process only competes for the cores)."""
    return dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1",
                OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


class Launcher:
    """A client of one :mod:`~tools.campaign._launcher` process (``program``: companion or plant),
    started on first use; :meth:`pair` gives this thread's pair (a request is answered before the
    next goes out, so each thread has its own)."""

    _local = threading.local()

    def __init__(self, program: str) -> None:
        self.program = program
        self._proc: subprocess.Popen | None = None
        self.preload_s: float | None = None

    @classmethod
    def pair(cls) -> tuple[Launcher, Launcher]:
        p = getattr(cls._local, "pair", None)
        if p is None:
            p = cls._local.pair = (cls("companion"), cls("plant"))
        return p

    @classmethod
    def close_pair(cls) -> None:
        p = getattr(cls._local, "pair", None)
        if p is not None:
            for la in p:
                la.close()

    @classmethod
    def kill_pair(cls) -> None:
        """Kill this thread's launchers at once (their flights die with them); for a worker told to stop."""
        p = getattr(cls._local, "pair", None)
        if p is not None:
            for la in p:
                proc, la._proc = la._proc, None
                if proc is not None and proc.poll() is None:
                    proc.kill()
                    proc.wait()

    def start(self) -> None:
        """Start the launcher process now (else on the first request)."""
        if self._proc is not None and self._proc.poll() is None:
            return
        # a session of its own: the terminal's Ctrl-C is the campaign's to handle (it dies with us)
        proc = subprocess.Popen([sys.executable, "-m", "tools.campaign._launcher", self.program],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None,
                                env={**flight_env(), **unpinned_env()},
                                text=True, bufsize=1, start_new_session=True)
        assert proc.stdin is not None and proc.stdout is not None  # both are pipes
        ready = proc.stdout.readline()
        try:
            status = json.loads(ready)
        except ValueError:
            status = {}
        if not status.get("ready"):
            proc.kill()
            raise RuntimeError(f"the {self.program} launcher did not start: {ready!r}")
        self.preload_s = status.get("preload_s")
        self._proc = proc

    def call(self, **req: Any) -> dict[str, Any]:
        self.start()
        proc = self._proc
        assert proc is not None and proc.stdin is not None and proc.stdout is not None  # start() made it
        try:
            proc.stdin.write(json.dumps(req) + "\n")
            proc.stdin.flush()
            line = proc.stdout.readline()
        except OSError:
            line = ""
        if not line:
            self.close()
            raise RuntimeError(f"the {self.program} launcher died")
        rep = json.loads(line)
        if "error" in rep:
            raise RuntimeError(f"{self.program} launcher: {rep['error']}")
        return rep

    def pin(self, claim: CpuClaim) -> None:
        """The flights this launcher forks from now on run on ``claim``'s CPU (on this process's CPUs
        for an empty claim); the launcher itself too (it idles while they fly)."""
        if self._proc is not None:
            claim.apply(self._proc.pid)

    def close(self) -> None:
        p, self._proc = self._proc, None
        if p is not None and p.poll() is None:
            try:
                if p.stdin is not None:
                    p.stdin.close()
                p.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                p.kill()
                p.wait()


def _fork_flight(req: dict[str, Any]) -> dict[str, Any]:
    """The companion forked by its launcher, the plant by its own once the companion listens."""
    comp_l, plant_l = Launcher.pair()
    comp_l.start()
    plant_l.start()
    # this flight's CPU, held while it flies (a lockstep pair takes turns: tools.cpu); the launchers
    # fork it there. No watching for the idlest: a campaign's workers keep every CPU busy anyway
    claim = claim_cpu(idle_sample_s=0.0)
    try:
        comp_l.pin(claim)
        plant_l.pin(claim)
        return _fork_flight_on(req, comp_l, plant_l)
    finally:
        claim.close()


def _fork_flight_on(req: dict[str, Any], comp_l: Launcher, plant_l: Launcher) -> dict[str, Any]:
    from tools.sitl import wait_udp_bound

    t0 = time.monotonic()
    marks: dict[str, float] = {}
    comp = comp_l.call(op="spawn", argv=req["companion"][2:], out=req["companion_out"], log=req["companion_log"])["pid"]
    _ACTIVE.add(comp)
    comp_exit: list[int] = []
    cpu: dict[str, float | None] = {"companion": None, "plant": None}

    last_check = [0.0]

    def alive() -> bool:  # asked every 2 ms while waiting for the socket; the launcher every 20 ms
        now = time.monotonic()
        if not comp_exit and now - last_check[0] >= 0.02:
            last_check[0] = now
            got = comp_l.call(op="wait", pid=comp, timeout_s=0.0)
            code = got["exit"]
            if code is not None:
                comp_exit.append(code)
                cpu["companion"] = got.get("cpu_s")
        return not comp_exit

    plant: int | None = None
    plant_exit: int | None = None
    try:
        wait_udp_bound(req["port"], min(30.0, req["timeout_s"]), alive=alive)
        marks["bound"] = time.monotonic() - t0
        plant = plant_l.call(op="spawn", argv=req["plant"][2:], out=os.devnull, log=req["plant_log"])["pid"]
        _ACTIVE.add(plant)
        marks["plant"] = time.monotonic() - t0
        timed_out = False
        if not comp_exit:
            left = max(0.0, req["timeout_s"] - (time.monotonic() - t0))
            got = comp_l.call(op="wait", pid=comp, timeout_s=left)
            if got["exit"] is None:
                timed_out = True
                got = comp_l.call(op="stop", pid=comp)
            comp_exit.append(got["exit"])
            cpu["companion"] = got.get("cpu_s")
        marks["companion_done"] = time.monotonic() - t0
    finally:
        if plant is not None:  # whatever happened to the companion, the plant is stopped
            got = plant_l.call(op="stop", pid=plant)
            plant_exit = got["exit"]
            cpu["plant"] = got.get("cpu_s")
        if not comp_exit:  # failed half-way (a launcher died): leave no companion behind either
            try:
                comp_l.call(op="stop", pid=comp)
            except RuntimeError:
                pass
        _ACTIVE.discard(comp)
        if plant is not None:
            _ACTIVE.discard(plant)
    marks["plant_done"] = time.monotonic() - t0
    both = (cpu["companion"] + cpu["plant"]) if cpu["companion"] is not None and cpu["plant"] is not None else None
    return {"companion_exit": comp_exit[0], "plant_exit": plant_exit, "timed_out": timed_out, "t": marks,
            "cpu_s": both}


def _exec_flight(req: dict[str, Any]) -> dict[str, Any]:
    """What the launcher does, with two ``python -m`` processes (``launch="exec"``), on this
    flight's CPU (:mod:`tools.cpu`)."""
    claim = claim_cpu(idle_sample_s=0.0)
    try:
        return _exec_flight_on(req, claim)
    finally:
        claim.close()


def _exec_flight_on(req: dict[str, Any], claim: CpuClaim) -> dict[str, Any]:
    from tools.sitl import wait_udp_bound

    # both die with this process (protocol.process.die_with_parent_if_asked): a worker or campaign
    # killed outright leaves no plant waiting for ever for its lockstep peer
    env = {**flight_env(), **claim.env(), DIE_WITH_PARENT_ENV: str(os.getpid())}
    t0 = time.monotonic()
    marks: dict[str, float] = {}
    with open(req["companion_out"], "wb") as out, open(req["companion_log"], "wb") as clog, \
            open(req["plant_log"], "wb") as plog:
        # sessions of their own, as the launcher's forks: Ctrl-C is the campaign's (see cancel_flights);
        # both on this thread's CPU, as the launchers' flights are
        pinned = claim.pinned
        with pinned():
            comp = subprocess.Popen([sys.executable, *req["companion"]], stdout=out, stderr=clog,
                                    stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        _ACTIVE.add(comp.pid)
        plant = None
        try:
            wait_udp_bound(req["port"], 30.0, alive=lambda: comp.poll() is None)
        except BaseException:
            comp.kill()
            comp.wait()
            _ACTIVE.discard(comp.pid)
            raise
        marks["bound"] = time.monotonic() - t0
        with pinned():
            plant = subprocess.Popen([sys.executable, *req["plant"]], stdout=subprocess.DEVNULL, stderr=plog,
                                     stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        _ACTIVE.add(plant.pid)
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
        _ACTIVE.discard(comp.pid)
        _ACTIVE.discard(plant.pid)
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

    flight = read_flight(str(mcap), topic_filter=[topics.CONTROL, topics.EVENTS])  # events: engagements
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
        # the verdict is tools.logs.metrics' (tracked, settled off the reference, did not settle,
        # diverged, ...): its shape figures come only when it says they mean something
        out["verdict"] = tr.get("verdict")
        if out["verdict"] != "tracked":
            out["settling_s"] = float("nan")  # settling to the reference: none without tracking
        if not (math.isfinite(out["final"]) and abs(out["final"] - 1.0) <= 0.1):
            # relative to the response's own final value (as MATLAB's stepinfo), the shape figures
            # of a roll that does not follow the step (pi-ffc-thesis ends at 0.2 % of it) describe
            # another response: they are left out, `verdict` and `final` say what it did
            for k in ("rise_s", "overshoot_pct", "undershoot_pct"):
                out[k] = float("nan")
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
    req: dict[str, Any] = {"companion": comp_cmd, "plant": plant_cmd, "port": port, "timeout_s": timeout_s,
           "companion_out": str(base) + ".companion.json", "companion_log": str(base) + ".companion.log",
           "plant_log": str(base) + ".plant.log"}
    wall0_ns = time.time_ns()
    t0 = time.monotonic()
    try:
        rep = _fork_flight(req) if launch == "fork" else _exec_flight(req)
    except Exception as exc:  # the launcher itself failed: the row says so, the campaign goes on
        rep = {"error": f"{type(exc).__name__}: {exc}"}
    row["flight_wall_s"] = time.monotonic() - t0
    row["cpu_s"] = rep.get("cpu_s")  # forked flights (the launcher reaps them with wait4); None when exec'd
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
