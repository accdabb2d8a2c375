"""A flight launcher: one long-lived process that has imported the companion and the plant once and
forks both as fresh processes for every flight.

Most of a short lockstep flight's wall time used to be start-up: two interpreters importing numpy,
scipy, pymavlink and the controller code. This process pays that once; each flight is then two
``os.fork()`` calls (a few milliseconds), after which the companion and the plant are separate
processes that meet only on a loopback UDP port, as with ``python -m companion.cli`` and
``python -m plantsim.cli``, with the same ``main(argv)`` and the same options.

The launcher is single-threaded (forking a threaded process is unsafe, which is why a pool or Dask
worker does not fork the flights itself but talks to a launcher it starts with ``subprocess``).

Protocol: one JSON request per line on stdin, one JSON reply per line on stdout; the first line
out is ``{"ready": true, ...}``.

request: ``{"companion": CMD, "plant": CMD, "port": P, "companion_out": PATH,
"companion_log": PATH, "plant_log": PATH, "timeout_s": S}`` (CMD: ``["-m", MODULE, *argv]``, what
would follow ``python``)

reply: ``{"companion_exit": N, "plant_exit": N, "timed_out": BOOL, "t": {...}}`` with wall-clock
marks [s] since the request arrived (``bound``: the companion's socket is listening, ``plant``:
the plant forked, ``companion_done``, ``plant_done``).
"""

from __future__ import annotations

import json
import os
import select
import signal
import sys
import time
import traceback

__all__ = ["main", "PRELOAD"]

# what the flight processes import; loaded here once so that each forked flight starts warm
PRELOAD = (
    "protocol.mavlink",
    "companion.cli",
    "companion.controller",
    "companion.link",
    "companion.loop",
    "companion.recorder",
    "protocol.signing",
    "plantsim.cli",
    "plantsim.server",
)


def _die_with_parent() -> None:
    """Linux: SIGTERM this process when the launcher dies (a plant in lockstep would wait forever)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _child(entry: str, argv: list[str], out_path: str, log_path: str) -> None:
    """In the forked child: stdio to files, run ``entry``'s ``main(argv)``, exit with its status."""
    code = 1
    try:
        # a session of its own: Ctrl-C in the campaign's terminal stops the campaign, not a flight
        # halfway (which would end early and look like a short flight); the launcher stops it if needed
        os.setsid()
        _die_with_parent()
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        out = os.open(out_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(out, 1)
        os.dup2(log, 2)
        for fd in (null, out, log):
            os.close(fd)
        if entry == "companion.cli":
            import companion.recorder

            companion.recorder.WRITER_START = "fork"  # the recorder's writer: a fork of this warm child too
        module = sys.modules[entry]
        try:
            code = module.main(argv)
        except SystemExit as exc:  # argparse errors and sys.exit()
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if not isinstance(exc.code, (int, type(None))):
                print(exc.code, file=sys.stderr)
        code = int(code or 0)
    except BaseException:  # the child must never return into the launcher's loop
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _fork(entry: str, argv: list[str], out_path: str, log_path: str) -> int:
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        _child(entry, argv, out_path, log_path)
    return pid


def _wait(pid: int, timeout_s: float) -> int | None:
    """Exit status of ``pid`` within ``timeout_s`` (negative: killed by that signal), None on timeout."""
    fd = os.pidfd_open(pid) if hasattr(os, "pidfd_open") else None
    try:
        t_end = time.monotonic() + timeout_s
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                return os.waitstatus_to_exitcode(status)
            left = t_end - time.monotonic()
            if left <= 0:
                return None
            if fd is not None:
                select.select([fd], [], [], left)
            else:
                time.sleep(min(left, 0.002))
    finally:
        if fd is not None:
            os.close(fd)


def _stop(pid: int) -> int:
    """SIGTERM, then SIGKILL after 5 s; the exit status."""
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    code = _wait(pid, 5.0)
    if code is None:
        os.kill(pid, signal.SIGKILL)
        code = _wait(pid, 5.0)
    return -9 if code is None else code


def _module_argv(cmd: list[str]) -> tuple[str, list[str]]:
    """``["-m", "companion.cli", *argv]`` -> ``("companion.cli", argv)``, for a preloaded module only."""
    if len(cmd) < 2 or cmd[0] != "-m" or cmd[1] not in PRELOAD:
        raise ValueError(f"not a preloaded 'python -m' command line: {cmd[:2]}")
    return cmd[1], cmd[2:]


def fly(req: dict) -> dict:
    """Fork the companion, wait for its socket, fork the plant, wait for the companion to finish."""
    from tools.sitl import wait_udp_bound

    t0 = time.monotonic()
    marks: dict[str, float] = {}
    timeout_s = float(req.get("timeout_s", 120.0))
    comp = _fork(*_module_argv(req["companion"]), req["companion_out"], req["companion_log"])
    comp_code: int | None = None

    def alive() -> bool:
        nonlocal comp_code
        if comp_code is None:
            done, status = os.waitpid(comp, os.WNOHANG)
            if done:
                comp_code = os.waitstatus_to_exitcode(status)
        return comp_code is None

    wait_udp_bound(int(req["port"]), min(30.0, timeout_s), alive=alive)
    marks["bound"] = time.monotonic() - t0
    plant = _fork(*_module_argv(req["plant"]), os.devnull, req["plant_log"])
    marks["plant"] = time.monotonic() - t0
    timed_out = False
    if comp_code is None:
        comp_code = _wait(comp, max(0.0, timeout_s - (time.monotonic() - t0)))
        if comp_code is None:
            timed_out = True
            comp_code = _stop(comp)
    marks["companion_done"] = time.monotonic() - t0
    plant_code = _stop(plant)
    marks["plant_done"] = time.monotonic() - t0
    return {"companion_exit": comp_code, "plant_exit": plant_code, "timed_out": timed_out, "t": marks}


def main() -> int:
    os.environ["MAVLINK20"] = "1"  # before pymavlink is first imported (protocol.mavlink sets it too)
    import importlib

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the process group: the parent decides
    t0 = time.monotonic()
    for name in PRELOAD:
        importlib.import_module(name)
    out = sys.stdout
    out.write(json.dumps({"ready": True, "pid": os.getpid(), "preload_s": time.monotonic() - t0}) + "\n")
    out.flush()
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            reply = fly(json.loads(line))
        except Exception as exc:  # a bad request or a fork failure: answer, stay up
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        out.write(json.dumps(reply) + "\n")
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
