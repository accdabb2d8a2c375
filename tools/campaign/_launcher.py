"""A flight launcher: a long-lived process that has imported one program (the companion or the plant)
once and forks it as a fresh process for every flight.

Most of a short lockstep flight's wall time used to be start-up: two interpreters importing numpy,
scipy, pymavlink and the controller code. A launcher pays that once; each flight's process is then
an ``os.fork()`` (a few milliseconds) running the program's own ``main(argv)`` with the same options
as ``python -m companion.cli`` / ``python -m plantsim.cli``. There is one launcher per program, so
a forked companion holds only the companion's code and a forked plant only the plant's: the two
meet only on their loopback UDP port, as they do when started by hand.

The launcher is single-threaded (forking a threaded process is unsafe, which is why a pool or Dask
worker does not fork flights itself but talks to launchers it starts with ``subprocess``).

Usage: ``python -m tools.campaign._launcher companion|plant``. Protocol: one JSON request per line
on stdin, one JSON reply per line on stdout; the first line out is ``{"ready": true, ...}``.

- ``{"op": "spawn", "argv": [...], "out": PATH, "log": PATH}`` -> ``{"pid": N}``: fork ``main(argv)``
  with stdout to ``out`` and stderr to ``log``
- ``{"op": "wait", "pid": N, "timeout_s": S}`` -> ``{"exit": CODE or null}`` (null: still running)
- ``{"op": "stop", "pid": N}`` -> ``{"exit": CODE}``: SIGTERM, SIGKILL after 5 s
- ``{"op": "modules"}`` -> ``{"modules": [...]}``: what is loaded here, so in every fork at its start
"""

from __future__ import annotations

import json
import os
import select
import signal
import sys
import time
from typing import NoReturn

from protocol.process import die_with_parent, exit_with

__all__ = ["main", "PROGRAMS"]

# program -> (module whose main(argv) runs, modules to load once so each fork starts warm)
PROGRAMS: dict[str, tuple[str, tuple[str, ...]]] = {
    "companion": ("companion.cli", ("protocol.mavlink", "companion.cli", "companion.controller", "companion.link",
                                    "companion.loop", "companion.recorder", "protocol.signing")),
    "plant": ("plantsim.cli", ("protocol.mavlink", "plantsim.cli", "plantsim.server")),
}


def _child(entry: str, argv: list[str], out_path: str, log_path: str) -> NoReturn:
    """In the forked child: stdio to files, run ``entry``'s ``main(argv)``, exit with its status
    (:func:`protocol.process.exit_with`: the child never returns into the launcher's loop)."""

    def child() -> int | None:
        # a session of its own: Ctrl-C in the campaign's terminal stops the campaign, not a flight
        # halfway (which would end early and look like a short flight); the launcher stops it if needed
        os.setsid()
        die_with_parent()  # a plant in lockstep would wait forever for a launcher that died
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
        return sys.modules[entry].main(argv)

    exit_with(child)


_CPU_S: dict[int, float] = {}  # pid -> the CPU seconds of a child reaped (its own and its reaped children's)


def _wait(pid: int, timeout_s: float) -> int | None:
    """Exit status of ``pid`` within ``timeout_s`` (negative: killed by that signal), None on timeout;
    its CPU seconds go to ``_CPU_S``."""
    t_end = time.monotonic() + timeout_s
    fd = os.pidfd_open(pid) if hasattr(os, "pidfd_open") and timeout_s > 0 else None
    try:
        while True:
            done, status, ru = os.wait4(pid, os.WNOHANG)
            if done:
                _CPU_S[pid] = ru.ru_utime + ru.ru_stime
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
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    code = _wait(pid, 5.0)
    if code is None:
        os.kill(pid, signal.SIGKILL)
        code = _wait(pid, 5.0)
    return -9 if code is None else code


class _Server:
    def __init__(self, entry: str) -> None:
        self.entry = entry

    def handle(self, req: dict) -> dict:
        op = req.get("op")
        if op == "modules":  # what every forked flight process starts with
            return {"modules": sorted(sys.modules)}
        if op == "spawn":
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                _child(self.entry, list(req["argv"]), req["out"], req["log"])
            return {"pid": pid}
        pid = int(req["pid"])  # a child of ours, not yet reaped (the client keeps the status it got)
        if op == "wait":
            code = _wait(pid, float(req.get("timeout_s", 0.0)))
            return {"exit": code, "cpu_s": _CPU_S.pop(pid, None)}
        if op == "stop":
            code = _stop(pid)
            return {"exit": code, "cpu_s": _CPU_S.pop(pid, None)}
        raise ValueError(f"unknown op {op!r}")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) != 1 or argv[0] not in PROGRAMS:
        print(f"usage: python -m tools.campaign._launcher {'|'.join(PROGRAMS)}", file=sys.stderr)
        return 2
    os.environ["MAVLINK20"] = "1"  # before pymavlink is first imported (protocol.mavlink sets it too)
    import importlib

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the process group: the parent decides
    die_with_parent()  # a worker that is terminated takes its launchers (and so their flights) with it
    entry, preload = PROGRAMS[argv[0]]
    t0 = time.monotonic()
    for name in preload:
        importlib.import_module(name)
    server = _Server(entry)
    out = sys.stdout
    out.write(json.dumps({"ready": True, "pid": os.getpid(), "preload_s": time.monotonic() - t0}) + "\n")
    out.flush()
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            reply = server.handle(json.loads(line))
        except Exception as exc:  # a bad request or a fork failure: answer, stay up
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        out.write(json.dumps(reply) + "\n")
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
