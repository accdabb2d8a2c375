"""``python -m tools.bench_baseline``: a flight's CPU against an earlier commit's, flown beside it.

This 2-core machine's speed drifts by up to 2x within hours, so a figure measured an hour ago is
no baseline. Here each round flies the same 120 s lockstep flight (companion with its recording
writer, and the plant, over loopback UDP) from a ``git worktree`` of the earlier commit and from
this tree, one after the other, and reports their CPU and the ratio. The command lines are the
CLIs' plainest (``--connect``, ``--clock lockstep``, ``--controller``, ``--duration``, ``--record``;
the plant's ``--period 0.02 --seed 0``), which every commit since the first lockstep one accepts.

Each side flies twice a round: left to the scheduler, and with both processes on one CPU
(:mod:`tools.cpu`, how ``tools sitl``, ``tools bench`` and campaigns fly lockstep now; a lockstep
pair takes turns, so one CPU is enough, and a hand-over on it costs less than waking the other).
"as flown" is the earlier commit as its tools flew it (unpinned) against this tree on one CPU.

It also measures the floor under any lockstep flight: two bare Python processes exchanging one
small datagram per tick (select, recvfrom, sendto), the same number of round trips.

Needs the project's git history (a clone has it). Not part of ``make test``.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ISSUE_21_REV", "compare", "exchange_cpu", "flight_cpu", "lean_pair_cpu", "main"]

ISSUE_21_REV = "d3a1863"
"""The code issue 21 measured (6.6 CPU s for a 120 s ff-2dof flight then): the last commit before
its first change (eb14004, the writer's batched records). Its plant busy-polled the link in
lockstep; ff-2dof was the default controller."""


def _pair(answer: Callable[[socket.socket, Any], None], ask: Callable[[socket.socket, Any], float],
          pin: bool = False) -> tuple[float, float, float]:
    """Two processes on two loopback UDP sockets: a fork runs ``answer(its socket, the asker's
    address)``, this one ``ask(its socket, the answerer's address)``; (the asker's CPU seconds, the
    answerer's, what ``ask`` returned). ``pin``: both on one CPU (:mod:`tools.cpu`)."""
    from tools.cpu import CpuClaim, claim_cpu

    with (claim_cpu() if pin else CpuClaim(None, None)) as claim, claim.pinned():
        return _pair_here(answer, ask)


def _pair_here(answer: Callable[[socket.socket, Any], None], ask: Callable[[socket.socket, Any], float],
               ) -> tuple[float, float, float]:
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    pid = os.fork()
    if pid == 0:
        try:
            answer(b, a.getsockname())
        finally:
            os._exit(0)
    t0 = time.process_time()
    result = ask(a, b.getsockname())
    mine = time.process_time() - t0
    _, _, ru = os.wait4(pid, 0)
    a.close()
    b.close()
    return mine, ru.ru_utime + ru.ru_stime, result


def exchange_cpu(n: int = 6000, pin: bool = False) -> dict[str, float]:
    """CPU seconds of each of two processes exchanging ``n`` round trips of a 30-40 byte datagram
    over loopback UDP, each blocking in select, as a lockstep pair does: the floor of a flight."""

    def answer(sock: socket.socket, peer: Any) -> None:
        reply = b"a" * 40
        for _ in range(n):
            select.select([sock], [], [])
            sock.recvfrom(2048)
            sock.sendto(reply, peer)

    def ask(sock: socket.socket, peer: Any) -> float:
        q = b"q" * 30
        for _ in range(n):
            sock.sendto(q, peer)
            select.select([sock], [], [])
            sock.recvfrom(2048)
        return 0.0

    asker, answerer, _ = _pair(answer, ask, pin)
    return {"asker": asker, "answerer": answerer, "round_trips": float(n)}


def lean_pair_cpu(n: int = 6000, pin: bool = False) -> dict[str, float]:
    """CPU seconds of a lockstep pair that does only what a flight must: the answerer decodes an
    RC_CHANNELS_OVERRIDE, steps the plant's dynamics (``plantsim.dynamics.Simulation``) and sends
    an ATTITUDE; the asker decodes it, steps the ``ff-2dof`` controller and sends the override, with
    pymavlink's framing both ways, ``n`` times. No pilot, envelope, model check, autopilot rules,
    other streams or recording: what this architecture costs in Python before any of them."""
    import math

    from companion.controller import ControllerKind, ControllerSpec, build_controller
    from plantsim.dynamics import Simulation, SimulationConfig
    from protocol.codec import Codec
    from protocol.mavlink import dialect

    sim = Simulation(SimulationConfig(), seed=0)
    ctl = build_controller(ControllerSpec(kind=ControllerKind.FF_2DOF), 0.02)
    ctl.reset(0.0)
    limit = sim.aileron_full_scale_rad

    def plant(sock: socket.socket, peer: Any) -> None:
        codec = Codec(1, 1)
        t_ms = 0
        for _ in range(n):
            select.select([sock], [], [])
            (f,) = codec.feed(sock.recvfrom(2048)[0])
            pwm = f.msg.chan1_raw  # type: ignore[union-attr]
            obs = sim.step((pwm - 1500) / 400 * limit, 0.0, 0.02)
            t_ms += 20
            sock.sendto(codec.encode(dialect.MAVLink_attitude_message(
                t_ms, obs.roll_measured_rad, 0.0, 0.0, obs.rollspeed_rad_s, 0.0, 0.0)), peer)

    def companion(sock: socket.socket, peer: Any) -> float:
        codec = Codec(255, 190)
        ref = math.radians(30.0)
        roll = 0.0
        for _ in range(n):
            u = ctl.step(ref, roll).u_rad
            pwm = int(round(1500 + 400 * max(-1.0, min(1.0, u / limit))))
            sock.sendto(codec.encode(dialect.MAVLink_rc_channels_override_message(
                1, 1, pwm, 65535, 65535, 65535, 65535, 65535, 65535, 65535, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)), peer)
            select.select([sock], [], [])
            (f,) = codec.feed(sock.recvfrom(2048)[0])
            roll = float(f.msg.roll)  # type: ignore[union-attr]
        return roll

    mine, theirs, roll = _pair(plant, companion, pin)
    return {"companion": mine, "plant": theirs, "round_trips": float(n), "final_roll_rad": roll}


def flight_cpu(tree: Path, controller: str = "ff-2dof", duration: float = 120.0,
               python: str = sys.executable, pin: bool = False) -> dict[str, float]:
    """CPU seconds of one recorded lockstep flight of the code in ``tree``, by ``wait4`` on each
    process (the companion's figure includes its writer and any solver process it reaps). ``pin``:
    both processes on one CPU (:mod:`tools.cpu`, as ``tools sitl`` flies today), whatever the
    code in ``tree`` would do itself."""
    from tools.cpu import CpuClaim, claim_cpu
    from tools.sitl import free_udp_port, wait_udp_bound

    port = free_udp_port()
    with tempfile.TemporaryDirectory() as tmp, (claim_cpu() if pin else CpuClaim(None, None)) as claim, \
            claim.pinned():
        env = dict(os.environ, MAVLINK20="1", PYTHONPATH=str(tree), **claim.env())
        rec = os.path.join(tmp, "flight.mcap")
        comp = subprocess.Popen(
            [python, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "lockstep",
             "--controller", controller, "--duration", f"{duration:g}", "--record", rec],
            cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if not wait_udp_bound(port, 30.0, alive=lambda: comp.poll() is None):  # before the plant's first datagram
            if comp.poll() is None:
                comp.kill()
            raise RuntimeError(f"{tree}: the {controller} flight failed (companion exit {comp.wait()}, "
                               "its link never bound)")
        plant = subprocess.Popen(
            [python, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", "--clock", "lockstep",
             "--period", "0.02", "--seed", "0", "--quiet"],
            cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        t0 = time.monotonic()
        _, status, ru_c = os.wait4(comp.pid, 0)
        comp.returncode = os.waitstatus_to_exitcode(status)
        wall = time.monotonic() - t0
        os.kill(plant.pid, signal.SIGTERM)  # the plant serves until told to stop
        _, _, ru_p = os.wait4(plant.pid, 0)
        plant.returncode = 0
        size = os.path.getsize(rec) if os.path.exists(rec) else 0
    if comp.returncode != 0 or size == 0:
        raise RuntimeError(f"{tree}: the {controller} flight failed (companion exit {comp.returncode}, "
                           f"recording {size} bytes)")
    c, p = ru_c.ru_utime + ru_c.ru_stime, ru_p.ru_utime + ru_p.ru_stime
    return {"all": c + p, "companion_and_writer": c, "plant": p, "wall_s": wall, "recording_bytes": float(size),
            "cpu": -1.0 if claim.cpu is None else float(claim.cpu)}


def sitl_cpu(controller: str = "ff-2dof", duration: float = 120.0) -> dict[str, float]:
    """CPU seconds of one recorded lockstep flight as ``python -m tools sitl`` flies it from this tree
    today (its processes forks of the tool, on one CPU), by ``wait4`` on each (the summary's
    ``cpu_s``); the tool's own process (options, summary) apart."""
    import json

    here = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([sys.executable, "-m", "tools", "sitl", "--controller", controller, "--duration", f"{duration:g}",
                            "--no-plot", "--json", "--out", os.path.join(tmp, "run")],
                           cwd=here, capture_output=True, text=True, timeout=600)
    if p.returncode != 0 or not p.stdout.strip().startswith("{"):
        raise RuntimeError(f"tools sitl: the {controller} flight failed (exit {p.returncode}): {p.stderr[-500:]}")
    s = json.loads(p.stdout)
    cpu = s.get("cpu_s") or {}
    return {"all": cpu["all"], "companion_and_writer": cpu["companion_and_writer"], "plant": cpu["plant"],
            "wall_s": s["wall_time_s"], "forked": float(s.get("start") == "fork"),
            "cpu": -1.0 if s.get("cpu") is None else float(s["cpu"])}


def _compile(tree: Path) -> None:
    """Each flight process would otherwise compile the tree's modules again where bytecode is not
    written (PYTHONDONTWRITEBYTECODE): compiled once, as make installs ours."""
    subprocess.run([sys.executable, "-m", "compileall", "-q", "companion", "plantsim", "protocol", "tools"],
                   cwd=tree, check=True, stdout=subprocess.DEVNULL)


def _worktree(rev: str, where: str) -> Path:
    root = Path(__file__).resolve().parent.parent
    subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", "--quiet", where, rev], check=True)
    _compile(Path(where))
    return Path(where)


def compare(rev: str = ISSUE_21_REV, controllers: tuple[str, ...] = ("ff-2dof",), duration: float = 120.0,
            rounds: int = 2, progress: bool = True, pinned: bool = True) -> dict[str, Any]:
    """Each round: the flight of ``rev`` and this tree's, one after the other, per controller; with
    ``pinned`` each also with both processes on one CPU (:mod:`tools.cpu`), as ``tools sitl``, the
    bench and campaigns fly lockstep today."""
    here = Path(__file__).resolve().parent.parent
    _compile(here)
    sides = [("baseline", "baseline", False), ("now", "now", False)]
    if pinned:
        sides += [("baseline_pinned", "baseline", True), ("now_pinned", "now", True)]
    out: dict[str, Any] = {"rev": rev, "duration_s": duration, "rounds": rounds,
                           "load_average_1min_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        old = _worktree(rev, os.path.join(tmp, "baseline"))
        try:
            for ctl in controllers:
                runs: dict[str, list[dict[str, float]]] = {name: [] for name, _t, _p in sides}
                try:
                    for k in range(rounds):
                        for name, tree, pin in ((n, old if t == "baseline" else here, p) for n, t, p in sides):
                            if progress:
                                print(f"bench-baseline: {ctl} round {k + 1}/{rounds}: {name} ...", file=sys.stderr)
                            runs[name].append(flight_cpu(tree, ctl, duration, pin=pin))
                        if pinned:  # this tree as its tools sitl flies it: forks of the tool, on one CPU
                            if progress:
                                print(f"bench-baseline: {ctl} round {k + 1}/{rounds}: now_sitl ...", file=sys.stderr)
                            runs.setdefault("now_sitl", []).append(sitl_cpu(ctl, duration))
                except RuntimeError as exc:  # a controller the earlier commit did not have: said, skipped
                    out[ctl] = {"error": str(exc)}
                    print(f"bench-baseline: {exc}; {ctl} skipped", file=sys.stderr)
                    continue
                out[ctl] = {name: {key: float(np.median([r[key] for r in rs])) for key in rs[0]} | {"runs": rs}
                            for name, rs in runs.items()}
                out[ctl]["ratio_all"] = out[ctl]["baseline"]["all"] / out[ctl]["now"]["all"]
                if "now_sitl" in out[ctl]:  # as each is flown by its tools sitl: then exec'd unpinned, now forked on one CPU
                    out[ctl]["ratio_as_flown"] = out[ctl]["baseline"]["all"] / out[ctl]["now_sitl"]["all"]
        finally:
            subprocess.run(["git", "-C", str(here), "worktree", "remove", "--force", str(old)], check=False)
    out["exchange"] = exchange_cpu(int(duration * 50))
    out["lean_pair"] = lean_pair_cpu(int(duration * 50))
    if pinned:
        out["exchange_pinned"] = exchange_cpu(int(duration * 50), pin=True)
        out["lean_pair_pinned"] = lean_pair_cpu(int(duration * 50), pin=True)
    out["load_average_1min_after"] = os.getloadavg()[0]
    return out


def table(res: dict[str, Any]) -> list[str]:
    n = int(res["exchange"]["round_trips"])
    lines = [f"{res['duration_s']:g} s lockstep flights at 50 Hz, recorded, CPU seconds (median of {res['rounds']} "
             f"interleaved rounds); load average {res['load_average_1min_before']:.1f} before, "
             f"{res['load_average_1min_after']:.1f} after",
             f"  {'':<34}{'unpinned':^28}{'one CPU (tools.cpu)':^28}",
             f"  {'controller':<12}{'process':<22}{res['rev']:>10}{'now':>10}{'ratio':>8}"
             f"{res['rev']:>10}{'now':>10}{'ratio':>8}{'vs one CPU':>12}"]
    for ctl, r in res.items():
        if not isinstance(r, dict) or ("baseline" not in r and "error" not in r):
            continue
        if "error" in r:
            lines.append(f"  {ctl:<12}not flown: {r['error']}")
            continue
        pin = "now_pinned" in r
        for key in ("plant", "companion_and_writer", "all"):
            b, w = r["baseline"][key], r["now"][key]
            row = f"  {ctl:<12}{key:<22}{b:10.2f}{w:10.2f}{b / w:7.2f}x"
            if pin:
                bp, wp = r["baseline_pinned"][key], r["now_pinned"][key]
                row += f"{bp:10.2f}{wp:10.2f}{bp / wp:7.2f}x{b / wp:9.2f}x"
            lines.append(row)
    for ctl, r in res.items():
        if isinstance(r, dict) and "now_sitl" in r:
            ns = r["now_sitl"]
            lines.append(f"  {ctl:<12}{'as tools sitl flies':<22}{'':>20}{ns['all']:>46.2f}{r['ratio_as_flown']:9.2f}x"
                         f"   (plant {ns['plant']:.2f}, companion and writer {ns['companion_and_writer']:.2f})")
    lines.append(f"  vs one CPU: {res['rev']} unpinned against this tree exec'd on one CPU")
    lines.append(f"  as flown: {res['rev']} unpinned, exec'd (as its tools sitl flew it), against this tree as its "
                 "tools sitl flies it: forks of the tool, on one CPU")
    ex = res["exchange"]
    lines.append(f"  floor: two bare Python processes exchanging {n} datagrams each way (select, recvfrom, "
                 f"sendto): {ex['asker']:.2f} and {ex['answerer']:.2f} CPU s")
    exp = res.get("exchange_pinned")
    if exp:
        lines.append(f"         on one CPU: {exp['asker']:.2f} and {exp['answerer']:.2f} CPU s")
    lean = res.get("lean_pair")
    if lean:
        lines.append(f"  lean pair: the same exchange framed by pymavlink, the plant's dynamics and ff-2dof's step, "
                     f"nothing else: plant {lean['plant']:.2f}, companion {lean['companion']:.2f}, "
                     f"all {lean['plant'] + lean['companion']:.2f} CPU s")
    lp = res.get("lean_pair_pinned")
    if lp:
        lines.append(f"             on one CPU: plant {lp['plant']:.2f}, companion {lp['companion']:.2f}, "
                     f"all {lp['plant'] + lp['companion']:.2f} CPU s")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench_baseline", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rev", default=ISSUE_21_REV,
                   help=f"the earlier commit (default {ISSUE_21_REV}, the code issue 21 measured)")
    p.add_argument("--controller", action="append", default=None, metavar="KIND",
                   help="controller to fly (repeatable; default ff-2dof, the default when issue 21 was filed)")
    p.add_argument("--duration", type=float, default=120.0, metavar="S", help="simulated seconds (default 120)")
    p.add_argument("--rounds", type=int, default=2, help="interleaved rounds (default 2); the median is reported")
    p.add_argument("--json", action="store_true", help="print the figures as JSON too")
    p.add_argument("--unpinned-only", action="store_true",
                   help="fly each side unpinned only (default: unpinned and on one CPU, four flights a round)")
    a = p.parse_args(argv)
    if a.rounds < 1 or not a.duration > 0:
        p.error("--rounds must be >= 1 and --duration > 0")
    try:
        res = compare(a.rev, tuple(a.controller or ["ff-2dof"]), a.duration, a.rounds, pinned=not a.unpinned_only)
    except subprocess.CalledProcessError as exc:
        print(f"bench-baseline: error: {exc}", file=sys.stderr)
        return 1
    print("\n".join(table(res)))
    if a.json:
        import json

        print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
