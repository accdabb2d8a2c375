"""``python -m tools sitl``: fly the bundled plant with the companion over real UDP, record, plot, summarise.

Two real processes meet on a loopback UDP port, as they would in the field: the companion listens
(udpin) and the plant sends to it (udpout), in lockstep by default so the run is deterministic and
faster than real time.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from companion._fork import Reaped
from tools.errors import ToolError

__all__ = ["main", "SitlError", "check_args", "default_controller", "run_sitl", "format_summary", "free_udp_port", "flight_commands",
           "wait_udp_bound"]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _udp_bound_ports() -> set[int] | None:
    """Local ports of the UDP sockets bound on 127.0.0.1 or any address (Linux), None elsewhere."""
    try:
        with open("/proc/net/udp") as f:
            lines = f.readlines()[1:]
    except OSError:
        return None
    out = set()
    for line in lines:
        local = line.split()[1]  # HEXADDR:HEXPORT
        addr, port = local.split(":")
        if addr in ("0100007F", "00000000"):
            out.add(int(port, 16))
    return out


def wait_udp_bound(port: int, timeout_s: float, alive: Callable[[], bool] = lambda: True) -> bool:
    """Wait until some process listens on UDP ``port`` (True), or ``timeout_s`` passes / ``alive()`` fails.

    Read from /proc/net/udp, not by a probe bind, which could itself make the listener's bind
    fail. Where that table does not exist, waits a fixed 0.3 s.
    """
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and alive():
        ports = _udp_bound_ports()
        if ports is None:
            time.sleep(0.3)
            return True
        if port in ports:
            return True
        time.sleep(0.002)
    return False


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools sitl",
        description="Start plantsim and the companion on a loopback UDP port, fly one reference, "
        "write runs/<timestamp>/flight.mcap, a PNG of reference / true roll / augmented output / "
        "aileron, summary.json, and print step info of the TRUE roll angle (what ATTITUDE says) "
        "beside that of the controller's augmented output, where it has one.",
    )
    from companion.design.models import Model
    from companion.registry import DEFAULT_KIND, ControllerKind, kind_names

    p.add_argument("--controller", default=None, choices=kind_names(),
                   help=f"see 'companion --help' (default {DEFAULT_KIND.value}; for a model file its controller key, else {ControllerKind.PLAN.value}, as the companion)")
    p.add_argument("--model", default=Model.THESIS_ROLL.value, metavar="MODEL",
                   help=f"what the plant flies and the controller is designed for: {', '.join(m.value for m in Model)} "
                   "(default thesis-roll), a PATH.toml model file, or jsbsim:NAME[@KCAS,FT] (a JSBSim aircraft; "
                   "the controller then designed for --design-model)")
    p.add_argument("--design-model", default=None, metavar="MODEL",
                   help="the model the companion designs for, when it is not --model: a built-in or a PATH.toml "
                   "(default: --model; for a JSBSim aircraft, thesis-roll, said in the banner)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="controller parameter (repeatable)")
    p.add_argument("--reference", default="step", choices=["step", "ramp", "sine", "square", "complex"])
    p.add_argument("--reference-file", default=None, metavar="PLAN.csv",
                   help="fly a planned manoeuvre instead (companion --reference-file; time_s,roll_deg)")
    p.add_argument("--preview", type=float, default=None, metavar="S",
                   help="ff-2dof's look-ahead on the reference (companion --preview; default 20 s with a plan)")
    p.add_argument("--amplitude", type=float, default=30.0, metavar="DEG", help="default 30 deg")
    p.add_argument("--duration", type=float, default=120.0, metavar="S", help="seconds flown after engage (default 120, simulated in lockstep)")
    p.add_argument("--clock", default="lockstep", choices=["lockstep", "realtime"], help="default lockstep")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="loop rate (default 50)")
    p.add_argument("--seed", type=int, default=0, help="plant seed (default 0)")
    p.add_argument("--noise-deg", type=float, default=0.0, help="plant ATTITUDE roll noise, 1 sigma (default 0)")
    p.add_argument("--gain-scale", type=float, default=1.0, metavar="K",
                   help="plant gain x K (plantsim --gain-scale; default 1: the nominal model)")
    p.add_argument("--speed-profile", default=None, metavar="T:KCAS,...",
                   help="a JSBSim aircraft's airspeed in flight (plantsim --speed-profile)")
    p.add_argument("--disturbance", action="store_true", help="plant adds the section 4.6 disturbance N(s) = 0.5/(s+4)")
    p.add_argument("--out", default=None, metavar="DIR", help="run directory (default runs/<timestamp>)")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--timeout", type=float, default=600.0, metavar="S", help="kill both processes after S wall seconds (default 600)")
    from tools.cpu import CPU_CHOICES_HELP

    p.add_argument("--cpu", default="auto", metavar="auto|off|N", help=CPU_CHOICES_HELP)
    p.add_argument("--start", default="fork", choices=START_CHOICES,
                   help="how the companion and the plant start: fork (default), each a fork of this process, "
                   "which has imported their code already to check the options (about 0.4 CPU s and 0.3 s of "
                   "wall time less a flight); exec, fresh interpreters running 'python -m companion.cli' and "
                   "'python -m plantsim.cli' with the same options, as by hand. Either way they are two "
                   "processes that meet only on the UDP port. Fork falls back to exec where this process "
                   "has threads or the platform no fork")
    return p


START_CHOICES = ("fork", "exec")


class FlightProcess(Reaped):
    """One flight process started with ``subprocess.Popen`` (exec), reaped with ``wait4``
    (:class:`companion._fork.Reaped`, as a forked one is): :attr:`cpu_s` its CPU seconds, with its
    reaped children's (the companion's writer and solver)."""

    def __init__(self, popen: subprocess.Popen[bytes]) -> None:
        self.popen = popen
        self.pid = popen.pid
        self.name = " ".join(map(str, popen.args)) if isinstance(popen.args, list) else str(popen.args)
        self.stdout = popen.stdout

    def _reaped(self) -> None:
        self.popen.returncode = self.returncode  # Popen must not wait for a pid that is gone


def stop_process(proc: Any, timeout_s: float) -> None:
    """SIGTERM to ``proc`` if it is still running, SIGKILL after ``timeout_s``; reaped either way."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def start_program(cmd: list[str], env: dict[str, str], *, stdout: int, start: str = "fork") -> Any:
    """``python cmd`` (``cmd`` is ``["-m", MODULE, *argv]``, as :func:`flight_commands` gives) as a
    process: with ``start="fork"`` a fork of this process running ``MODULE.main(argv)`` (its imports
    already made here), else, or where this process has threads (a fork is unsafe then), an exec'd
    interpreter. ``stdout`` is ``subprocess.PIPE`` (bytes) or ``subprocess.DEVNULL``; stdin is
    ``/dev/null`` and stderr this process's. Either way the process dies with this one (its CLI
    arms that from :data:`protocol.process.DIE_WITH_PARENT_ENV`, set here: a plant serves until
    told to stop), and a fork is named after its program (``ps -o comm``: ``companion``,
    ``plantsim``). The result has ``poll``, ``wait``, ``send_signal``, ``kill``, ``pid``,
    ``stdout``, ``returncode`` and, once reaped, ``cpu_s``."""
    import importlib

    from companion._fork import ForkedChild, single_threaded
    from protocol.process import DIE_WITH_PARENT_ENV

    if cmd[:1] != ["-m"] or len(cmd) < 2:
        raise ValueError(f"cmd: ['-m', MODULE, *argv], not {cmd!r}")
    env = {**env, DIE_WITH_PARENT_ENV: str(os.getpid())}
    fork = start == "fork" and hasattr(os, "fork")
    if fork:
        module = importlib.import_module(cmd[1])  # before the check: an import could start a thread
    if fork and single_threaded():
        argv = cmd[2:]

        def main() -> int | None:
            sys.argv = [module.__file__ or cmd[1], *argv]  # the program's name in its messages, as with -m
            return module.main(argv)

        return ForkedChild(main, cmd[1], stdin=subprocess.DEVNULL, stdout=stdout, env=env, line_buffered=True,
                           process_name=cmd[1].split(".")[0])
    return FlightProcess(subprocess.Popen([sys.executable, *cmd], stdin=subprocess.DEVNULL, stdout=stdout, env=env))


class SitlError(ToolError, RuntimeError):
    """The flight did not produce what the summary needs (the companion failed; its stderr says why).

    ``status`` is sitl's exit status for it: 2 when a process refused its input, else 1.
    """

    def __init__(self, message: str, status: int = 1) -> None:
        super().__init__(message)
        self.status = status


def default_controller(args: argparse.Namespace) -> None:
    """Without --controller: what the companion flies on the model when it is given none."""
    from companion.cli import _controller
    from companion.registry import kind_name

    if getattr(args, "design_model", None) is None:
        resolve_models(args)
    if args.controller is None:
        args.controller = kind_name(_controller(None, args.design_model))


def check_args(args: argparse.Namespace) -> list[str]:
    """Refuse what the run cannot do, with the option named (ConfigError); return notes on values a
    limit will change (each says the limit), for the banner and the summary.

    The companion's own rules decide (its configuration and controller are built here as it builds
    them), so sitl refuses exactly what the companion would refuse, before starting anything.
    """
    import math

    from companion.config import CompanionConfig, parse_params
    from companion.controller import build_controller
    from protocol.errors import ConfigError

    default_controller(args)
    for opt, v, lo in (("--duration", args.duration, 0.0), ("--timeout", args.timeout, 0.0)):
        if not (math.isfinite(v) and v > lo):
            raise ConfigError(opt, f"must be a number of seconds > 0, got {v:g}")
    if math.isfinite(args.rate) and args.rate > 1000.0:  # the plant's lockstep step is at least 1 ms
        raise ConfigError("--rate", f"must be at most 1000 Hz (the plant steps at least 1 ms), got {args.rate:g}")
    if not (math.isfinite(args.gain_scale) and args.gain_scale > 0):
        raise ConfigError("--gain-scale", f"must be a positive number (the plant's gain x K), got {args.gain_scale:g}")
    if not (math.isfinite(args.noise_deg) and args.noise_deg >= 0):
        raise ConfigError("--noise-deg", f"must be a number of degrees >= 0, got {args.noise_deg:g}")
    if args.seed < 0:
        raise ConfigError("--seed", f"must be >= 0, got {args.seed}")
    from tools.cpu import parse_cpu_option

    try:
        args.cpu = parse_cpu_option(str(getattr(args, "cpu", "auto")))
    except ValueError as exc:
        raise ConfigError("--cpu", str(exc).split(": ", 1)[-1]) from exc
    params = parse_params(args.param)
    notes: list[str] = []
    resolve_models(args, notes)
    if args.speed_profile:  # checked as the plant checks it
        from plantsim.cli import _speed_profile
        from plantsim.dynamics import SimulationConfig

        SimulationConfig(model=args.model, speed_profile=_speed_profile(args.speed_profile))
    from companion.cli import _controller, _model
    from companion.registry import kind_name

    args.controller = kind_name(_controller(args.controller, args.design_model))
    try:
        cfg = CompanionConfig(rate_hz=args.rate, amplitude_rad=math.radians(args.amplitude), controller=args.controller,
                              model=_model(args.design_model), params=params, reference=args.reference,
                              duration_s=args.duration)
        build_controller(cfg.controller_spec(), cfg.period_s, u_limit_rad=cfg.aileron_limit_rad)
    except ConfigError as exc:
        if exc.option in params:
            raise ConfigError(f"--param {exc.option}", str(exc).split(": ", 1)[-1]) from exc
        raise
    if abs(cfg.amplitude_rad) > cfg.bank_limit_rad:
        notes.append(f"--amplitude {args.amplitude:g} deg is beyond the companion's bank limit "
                     f"{math.degrees(cfg.bank_limit_rad):g} deg: the reference is clipped to "
                     f"{math.copysign(math.degrees(cfg.bank_limit_rad), args.amplitude):g} deg")
    return notes


def resolve_models(args: argparse.Namespace, notes: list[str] | None = None) -> None:
    """Check ``--model`` as the plant reads it (ConfigError naming it) and fill ``args.design_model``:
    the model itself when it is linear (a built-in or a file), thesis-roll for a JSBSim aircraft
    unless given (a note says so)."""
    from plantsim.models import JsbsimAircraft, plant_model
    from protocol.errors import ConfigError

    flown = plant_model(args.model)
    if getattr(args, "design_model", None) is None:
        if isinstance(flown, JsbsimAircraft):
            args.design_model = "thesis-roll"
            if notes is not None:
                notes.append(f"{args.model} has no linear model: the controller is designed for thesis-roll "
                             "(--design-model FILE.toml, e.g. from tools identify, designs for the aircraft)")
        else:
            args.design_model = args.model
    elif str(args.design_model).startswith("jsbsim:"):
        raise ConfigError("--design-model", f"{args.design_model}: a JSBSim aircraft has no linear model to design "
                          "for; identify one (python -m tools identify) and give the file")


def flight_commands(args: argparse.Namespace, port: int, mcap_path: Path | str) -> tuple[list[str], list[str]]:
    """The companion's and the plant's command lines for ``args`` (with ``-m companion.cli`` / ``-m plantsim.cli``)."""
    default_controller(args)
    period = 1.0 / args.rate
    if getattr(args, "design_model", None) is None:
        resolve_models(args)
    if args.controller is None:
        from companion.cli import _controller
        from companion.registry import kind_name

        args.controller = kind_name(_controller(None, args.design_model))
    comp_cmd = [
        "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}",
        "--clock", args.clock, "--rate", f"{args.rate:g}", "--controller", args.controller,
        "--model", args.design_model, "--reference", args.reference, "--amplitude", f"{args.amplitude:g}",
        "--duration", f"{args.duration:g}", "--record", str(mcap_path), "--json", "--connect-timeout", "30",
    ]
    for prm in args.param:
        comp_cmd += ["--param", prm]
    if args.reference_file:
        i = comp_cmd.index("--reference")
        comp_cmd[i:i + 2] = ["--reference-file", str(args.reference_file)]
        args.reference = "plan"
    if args.preview is not None:
        comp_cmd += ["--preview", f"{args.preview:g}"]
    plant_cmd = [
        "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}",
        "--clock", args.clock, "--period", f"{period:g}", "--model", args.model, "--seed", str(args.seed),
        "--quiet",
    ]
    if args.noise_deg:
        plant_cmd += ["--noise-deg", f"{args.noise_deg:g}"]
    if args.gain_scale != 1.0:
        plant_cmd += ["--gain-scale", f"{args.gain_scale:g}"]
    if args.disturbance:
        plant_cmd += ["--disturbance"]
    if getattr(args, "speed_profile", None):
        plant_cmd += ["--speed-profile", args.speed_profile]
    plant_cmd += getattr(args, "plant_extra", [])  # a campaign run's link faults and failsafes
    return comp_cmd, plant_cmd


def run_dir(args: argparse.Namespace) -> Path:
    """Create (if need be) and return the run directory (ConfigError naming ``--out`` if it cannot be one)."""
    from protocol.errors import ConfigError

    out_dir = Path(args.out or Path("runs") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S"))
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError("--out", f"{str(out_dir)!r} is a file, not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", f"cannot create the directory {str(out_dir)!r} ({exc.strerror or exc})") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise ConfigError("--out", f"{str(out_dir)!r} is not a directory one can write in")
    return out_dir


def _finish(comp: Any, plant: Any, timeout_s: float, log: Callable[[str], None]) -> str:
    """Wait for the companion (its stdout), stopping it at ``timeout_s`` or as soon as the plant fails
    (both started by :func:`start_program`)."""
    import threading

    chunks: list[bytes] = []
    assert comp.stdout is not None
    reader = threading.Thread(target=lambda: chunks.append(comp.stdout.read()), daemon=True)
    reader.start()
    deadline = time.monotonic() + timeout_s
    while comp.poll() is None:
        if plant.poll() not in (None, 0):  # the plant refused or crashed: nothing will ever fly
            stop_process(comp, 20.0)
            reader.join(timeout=5)
            raise SitlError(f"the plant exited with status {plant.returncode} (its error is above); "
                            "the companion was stopped", status=2 if plant.returncode == 2 else 1)
        if time.monotonic() > deadline:
            stop_process(comp, 20.0)
            log("sitl: timed out; companion stopped")
            break
        time.sleep(0.05)
    reader.join(timeout=20)
    return b"".join(chunks).decode("utf-8", "replace")


def _never_listened(comp: Any) -> None:
    """The companion exited before it listened on the flight's port (it refused its options: its
    error is above), or did not listen within the wait (the caller then stops it): no plant is
    started, and the tool exits with the companion's 2 for a refusal."""
    code = comp.poll()
    if code is None:
        raise SitlError("the companion did not listen on the flight's UDP port within 30 s; it was stopped")
    raise SitlError(f"the companion exited with status {code} before the flight started (its error is above)",
                    status=2 if code == 2 else 1)


def run_sitl(args: argparse.Namespace, log: Callable[[str], None] = print, notes: list[str] | None = None) -> dict[str, Any]:
    default_controller(args)
    out_dir = run_dir(args)
    mcap_path = out_dir / "flight.mcap"
    port = free_udp_port()
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    comp_cmd, plant_cmd = flight_commands(args, port, mcap_path)
    notes = list(notes or [])
    log(f"sitl: {args.controller} on {args.model}, {args.clock}, {args.reference} {args.amplitude:g} deg, "
        f"{args.duration:g} s; UDP 127.0.0.1:{port}; recording {mcap_path}")
    for n in notes:
        log(f"sitl: note: {n}")
    from tools.cpu import claim_for

    claim = claim_for(args.clock, getattr(args, "cpu", "auto"))
    env.update(claim.env())
    env.update(getattr(args, "env_extra", {}))  # a bench's variables for both processes (tools.bench)
    if claim.cpu is not None:
        log(f"sitl: both processes on CPU {claim.cpu} (lockstep: they take turns; --cpu off to leave them to the scheduler)")
    start = getattr(args, "start", "fork")
    t0 = time.monotonic()
    try:
        with claim.pinned():
            comp = start_program(comp_cmd, env, stdout=subprocess.PIPE, start=start)
        started = "exec" if isinstance(comp, FlightProcess) else "fork"
        plant = None
        try:
            # the listener (udpin) must be up before the plant's first datagram (its HEARTBEAT) matters
            if not wait_udp_bound(port, 30.0, alive=lambda: comp.poll() is None):
                _never_listened(comp)
            with claim.pinned():
                plant = start_program(plant_cmd, env, stdout=subprocess.DEVNULL, start=start)
            comp_out = _finish(comp, plant, args.timeout, log)
        except BaseException:  # Ctrl-C, or SIGTERM (main), at any stage: the companion stops (closing its recording once it flies)
            stop_process(comp, 20.0)
            raise
        finally:
            if plant is not None:  # the plant serves until told to stop
                stop_process(plant, 10.0)
    finally:
        claim.close()
    wall = time.monotonic() - t0
    companion_summary = json.loads(comp_out) if comp_out.strip().startswith("{") else {"raw": comp_out}

    from protocol import topics
    from tools.logs.columns import read_columns
    from tools.logs.errors import LogError
    from tools.logs.metrics import flight_step_metrics, timing_summary

    try:  # the reader and the figures of 'tools analyze'
        flight = read_columns(str(mcap_path), decode=[topics.CONTROL, topics.EVENTS])
    except LogError as exc:
        raise SitlError(f"the companion exited with status {comp.returncode} and left no readable recording "
                        f"({exc})") from exc
    summary: dict[str, Any] = {
        "controller": args.controller,
        "model": args.model,
        "design_model": args.design_model,
        "clock": args.clock,
        "reference": args.reference,
        "reference_file": args.reference_file,
        "amplitude_deg": args.amplitude,
        "duration_s": args.duration,
        "plant": {"gain_scale": args.gain_scale, "noise_deg": args.noise_deg, "disturbance": args.disturbance},
        "wall_time_s": wall,
        "cpu": claim.cpu,
        "start": started,
        "cpu_s": _cpu_figures(comp, plant, companion_summary),
        "companion_exit": comp.returncode,
        "mcap": str(mcap_path),
        "notes": notes,
        "step": flight_step_metrics(flight) if args.reference in ("step", "plan") else {},
        "timing": timing_summary(ctl, args.clock, args.rate) if (ctl := flight.topic(topics.CONTROL)) else {},
        "companion": companion_summary,
    }
    st = summary["step"]
    from tools.logs.legs import Plant, flight_legs

    # every change of the reference on its own, each beside its limit on the plant that was flown
    legs = flight_legs(flight, Plant(args.model, args.gain_scale))
    summary["legs"] = legs
    if st.get("step_time_s") is not None:
        first = next((g for g in legs if abs(g["t_change_s"] - st["step_time_s"]) < 1e-6), None)
        if first is not None and first.get("pre_action_undershoot_pct") is not None:
            st["undershoot_whole_flight_pct"] = first["pre_action_undershoot_pct"]
        if first is not None and "limit" in first:
            st["against_limit"] = first["limit"]
    if not args.no_plot:
        from tools.plots import plot_flight

        png = out_dir / "flight.png"
        what = f"plan {Path(args.reference_file).name}" if args.reference_file else f"{args.reference} {args.amplitude:g} deg"
        plot_flight(flight, str(png), title=f"{args.controller} on {args.model}: {what} ({args.clock})", legs=legs)
        summary["plot"] = str(png)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    return summary


def _cpu_figures(comp: Any, plant: Any, companion_summary: dict[str, Any]) -> dict[str, float] | None:
    """CPU seconds of the flight's processes (``wait4``): the plant, the companion with its children
    (the recorder's writer, whose own figure it reports, and plan's solver), and all; None if one of
    the two was not reaped here."""
    if comp.cpu_s is None or plant.cpu_s is None:
        return None
    out = {"plant": plant.cpu_s, "companion_and_writer": comp.cpu_s}
    writer = (companion_summary.get("recorder") or {}).get("writer_cpu_s")
    if isinstance(writer, (int, float)):
        out["writer"] = float(writer)
    out["all"] = plant.cpu_s + comp.cpu_s
    return out


def _fmt_step(name: str, m: dict[str, Any]) -> str:
    from tools.logs.metrics import format_step

    return f"  {name:<16} {format_step(m)}"


def format_summary(s: dict[str, Any]) -> str:
    what = (f"plan {s['reference_file']}" if s.get("reference_file") else f"{s['reference']} {s['amplitude_deg']:g} deg")
    lines = [f"sitl: {s['controller']} on {s['model']}, {what}, "
             f"{s['duration_s']:g} s {s['clock']} in {s['wall_time_s']:.1f} s wall"]
    lines += [f"note: {n}" for n in s.get("notes") or []]
    st = s.get("step") or {}
    legs = s.get("legs") or []
    plan = s.get("reference") == "plan"
    if plan and legs:  # a plan's figures are its legs': the first sample off 0 is no step of the plan's size
        if "aileron_max_abs_deg" in st:
            lines.append(f"aileron max |{st['aileron_max_abs_deg']:.2f}| deg, saturated {st.get('aileron_saturated_s', 0):.2f} s")
        eng = st.get("engagement") or {}
        if st.get("engagements", 1) > 1 or not eng.get("completed", True):
            lines.append(f"engagement {eng.get('index', 0) + 1} of {st.get('engagements', 1)} ended at "
                         f"t = {eng.get('t_end_s', float('nan')):.2f} s by {eng.get('ended_by', '?')}")
    elif st and "step_time_s" not in st:
        lines.append(_fmt_step("TRUE roll", st.get("true_roll") or {}))
    elif st:
        lines.append(f"step at t = {st['step_time_s']:.2f} s after engage (normalised to the step):")
        eng = st.get("engagement") or {}
        if st.get("engagements", 1) > 1 or not eng.get("completed", True):
            lines.append(f"  figures from engagement {eng.get('index', 0) + 1} of {st.get('engagements', 1)}, "
                         f"up to t = {eng.get('t_end_s', float('nan')):.2f} s, ended by {eng.get('ended_by', '?')}")
        lines.append(_fmt_step("TRUE roll", st["true_roll"]))
        if st.get("undershoot_whole_flight_pct"):
            lines.append(f"  TRUE roll wrong-way roll before the step (the preview's pre-action): "
                         f"{st['undershoot_whole_flight_pct']:.2f} % of the step")
        if "against_limit" in st:
            lines.append(f"  TRUE roll against the limit: {st['against_limit']['text']}")
        if "augmented" in st:
            lines.append(_fmt_step("augmented output", st["augmented"]))
            lines.append("  (the augmented output is the compensator's own signal, not the aircraft's roll)")
        if "aileron_max_abs_deg" in st:
            lines.append(f"  aileron max |{st['aileron_max_abs_deg']:.2f}| deg, saturated {st.get('aileron_saturated_s', 0):.2f} s")
    if len(legs) > 1 or (plan and legs):
        from tools.logs.legs import format_legs

        lines.append(f"legs: each change of the {'plan' if plan else 'reference'} on its own ({len(legs)}; TRUE roll, "
                     "figures in units of the leg's size):")
        lines += format_legs(legs)
    tm = s.get("timing") or {}
    if tm:
        lat = tm.get("latency", {})
        pe = tm.get("period_error", {})
        parts = [f"{tm['ticks']} ticks"]
        if lat.get("n"):
            parts.append(f"sense-to-send p50 {lat['p50_us']:.0f} us p99 {lat['p99_us']:.0f} us max {lat['max_us']:.0f} us")
        if pe.get("n"):
            parts.append(f"period error p50 {pe['p50_us']:.0f} us p99 {pe['p99_us']:.0f} us max {pe['max_us']:.0f} us")
        if "missed_deadlines" in tm:
            parts.append(f"missed deadlines {tm['missed_deadlines']}")
        lines.append("loop: " + ", ".join(parts))
    comp = s.get("companion", {})
    rec = comp.get("recorder") or {}
    if rec:
        # lockstep records losslessly: once the writer (on the pair's CPU) is behind, a full pipe
        # holds the companion, and the plant with it, until the writer has caught up
        waits = " (lockstep: a full pipe waits for the writer)" if s.get("clock") == "lockstep" else ""
        lines.append(f"recording: {rec.get('written', 0)} messages, {rec.get('dropped', 0)} dropped, "
                     f"enqueue max {rec.get('enqueue_ns_max', 0) / 1e3:.1f} us{waits}, "
                     f"writer worst {rec.get('write_ns_max', 0) / 1e3:.0f} us")
    cpu = s.get("cpu_s")
    if cpu:
        writer = f", its writer {cpu['writer']:.2f}" if "writer" in cpu else ""
        how = "forked" if s.get("start") == "fork" else "exec'd"
        lines.append(f"CPU: {cpu['all']:.2f} s in all: plant {cpu['plant']:.2f} s, companion {cpu['companion_and_writer']:.2f} s"
                     f"{writer} ({how}"
                     + (f", on CPU {s['cpu']})" if s.get("cpu") is not None else ")"))
    lines.append(f"files: {s['mcap']}" + (f", {s['plot']}" if s.get("plot") else ""))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from protocol.errors import ConfigError

    args = build_parser().parse_args(argv)
    if args.out and any((Path(args.out) / n).exists() for n in ("flight.mcap", "summary.json", "flight.png")):
        print(f"sitl: error: --out: {args.out!r} already holds a flight; choose an empty or new directory",
              file=sys.stderr)
        return 2
    try:
        notes = check_args(args)
        args.out = str(run_dir(args))
    except ConfigError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
    stopped_by: list[int] = []

    def _terminated(signum: int, _frame: object) -> None:
        stopped_by.append(signum)
        raise KeyboardInterrupt  # as Ctrl-C: the flight's processes are stopped, its recording closed

    import threading

    # only the main thread may set a handler; the caller's own is back afterwards (main called in
    # a process that goes on: a test, a notebook)
    previous = signal.signal(signal.SIGTERM, _terminated) if threading.current_thread() is threading.main_thread() else None
    try:
        summary = run_sitl(args, log=lambda m: print(m, file=sys.stderr, flush=True), notes=notes)
    except SitlError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return exc.status
    except KeyboardInterrupt:
        mcap = Path(args.out) / "flight.mcap"
        print(f"sitl: interrupted; what was flown is in {mcap}" if mcap.exists()
              else "sitl: interrupted before the companion recorded anything", file=sys.stderr)
        return 128 + (stopped_by[0] if stopped_by else signal.SIGINT)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print(format_summary(summary))
    ok = summary["companion_exit"] == 0 and (summary.get("timing") or {}).get("ticks", 0) > 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
