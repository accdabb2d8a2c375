"""Real subprocesses for end-to-end tests: the plant and the companion, with their stderr watched."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")


class Proc:
    """A child process whose stderr lines are collected as they come."""

    def __init__(self, args: list[str], *, new_session: bool = False, env: dict[str, str] | None = None) -> None:
        self.args = args
        self.p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env=ENV if env is None else {**ENV, **env},
                                  start_new_session=new_session)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._pump, daemon=True)
        self._t.start()

    def _pump(self) -> None:
        for line in self.p.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, pattern: str, timeout_s: float = 20.0, start: int = 0) -> int:
        """Index of the first stderr line (from ``start``) matching ``pattern``; AssertionError on timeout."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for i in range(start, len(self.lines)):
                if rx.search(self.lines[i]):
                    return i
            if self.p.poll() is not None and not self._t.is_alive():
                break
            time.sleep(0.02)
        raise AssertionError(f"no line matching {pattern!r} within {timeout_s} s; stderr:\n" + "\n".join(self.lines[-40:]))

    def signal(self, sig: int) -> None:
        self.p.send_signal(sig)

    def wait(self, timeout_s: float = 30.0) -> int:
        rc = self.p.wait(timeout_s)
        self._t.join(5)
        return rc

    def stdout(self) -> str:
        return self.p.stdout.read() if self.p.stdout else ""

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)


def companion(port: int, *extra: str, connect: str | None = None, new_session: bool = False) -> Proc:
    return Proc([sys.executable, "-m", "companion.cli", "--connect", connect or f"udpin:127.0.0.1:{port}", *extra],
                new_session=new_session)


def plant(port: int, *extra: str, connect: str | None = None) -> Proc:
    return Proc([sys.executable, "-m", "plantsim.cli", "--connect", connect or f"udpout:127.0.0.1:{port}", *extra])
