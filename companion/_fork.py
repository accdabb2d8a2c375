"""A helper process as a fork of this one: a module's ``main`` over two pipes, with the part of ``subprocess.Popen`` its users need.

The companion's helper processes (the recorder's writer, the plan controller's solver) read their
stdin and write their stdout. Started as ``python -m MODULE`` each costs an interpreter and its
imports (numpy's alone 0.06 CPU s); a fork of the flight process has them already. A fork is safe
only while this process has one thread (:func:`single_threaded`); the callers exec otherwise.
"""

from __future__ import annotations

import gc
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from typing import IO

from protocol.process import exit_with, name_process

__all__ = ["single_threaded", "Reaped", "ForkedChild"]


def single_threaded() -> bool:
    """Whether this process has one thread, counted by the OS where it can (a library's own threads,
    a Rust or C pool that ``threading`` never sees, make a fork unsafe too), else by ``threading``."""
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return threading.active_count() == 1


class Reaped:
    """A child process of this one reaped with ``wait4``: the part of ``subprocess.Popen`` the
    callers use (``poll``, ``wait``, ``send_signal``, ``kill``, ``pid``, ``returncode``), and
    :attr:`cpu_s`, its CPU seconds once reaped (user and system, with those of the children it
    reaped itself). :class:`ForkedChild` and ``tools.sitl.FlightProcess`` (an exec'd one) are two."""

    pid: int
    name: str
    returncode: int | None = None
    cpu_s: float | None = None

    def _reaped(self) -> None:
        """Told once the child has been reaped (``returncode`` set)."""

    def _reap(self, flags: int) -> None:
        try:
            done, status, ru = os.wait4(self.pid, flags)
        except ChildProcessError:  # reaped already, its status lost (an interrupt between the reap and the note)
            self.returncode = -1 if self.returncode is None else self.returncode
            self._reaped()
            return
        if done:
            self.cpu_s = ru.ru_utime + ru.ru_stime
            self.returncode = os.waitstatus_to_exitcode(status)
            self._reaped()

    def poll(self) -> int | None:
        """The exit status if the child has ended (reaped here), else None."""
        if self.returncode is None:
            self._reap(os.WNOHANG)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        t_end = None if timeout is None else time.monotonic() + timeout
        while self.returncode is None:
            if t_end is None:
                self._reap(0)
            elif self.poll() is None:
                if time.monotonic() > t_end:
                    raise subprocess.TimeoutExpired([self.name], timeout or 0.0)
                time.sleep(0.002)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        """``sig`` to the child, unless it has been reaped already (its pid may be another's by now)."""
        if self.returncode is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


_STOPS = {signal.SIGINT, signal.SIGTERM}


class ForkedChild(Reaped):
    """``main()`` run in a fork of this process, its stdin and stdout two pipes to this one.

    In the child: the parent's objects are frozen (``gc.freeze``: never scanned there, so their
    pages stay shared), SIGINT, SIGTERM and SIGHUP are as a fresh interpreter has them, every
    descriptor but the two pipes and stderr is closed, ``sys.stdin`` and ``sys.stdout`` are the
    pipes, and it leaves through :func:`protocol.process.exit_with` (main's return value; 1 and the
    traceback on stderr after an exception), never through this process's exit handlers.

    Parameters
    ----------
    main : callable
        The child's work; returns its exit status.
    name : str
        What :class:`subprocess.TimeoutExpired` names (the module exec'ing would run).
    stdin, stdout : int
        ``subprocess.PIPE`` (the default: a pipe to this process, :attr:`stdin` / :attr:`stdout`)
        or ``subprocess.DEVNULL``.
    env : mapping, optional
        The child's ``os.environ`` in full (as ``Popen``'s ``env``); this process's when None.
    line_buffered : bool
        The child's ``sys.stdout`` and ``sys.stderr`` flushed at every line, as ``PYTHONUNBUFFERED``
        makes them in an exec'd interpreter (a log read while the child runs).
    process_name : str, optional
        The child's name as ``ps -o comm`` and ``top`` show it (:func:`protocol.process.name_process`):
        a fork keeps this process's command line.

    After the child is reaped, :attr:`cpu_s` holds its CPU seconds (:class:`Reaped`).
    """

    def __init__(self, main: Callable[[], int | None], name: str, *, stdin: int = subprocess.PIPE,
                 stdout: int = subprocess.PIPE, env: Mapping[str, str] | None = None,
                 line_buffered: bool = False, process_name: str | None = None) -> None:
        for what, how in (("stdin", stdin), ("stdout", stdout)):
            if how not in (subprocess.PIPE, subprocess.DEVNULL):
                raise ValueError(f"{what}: subprocess.PIPE or subprocess.DEVNULL, not {how!r}")
        self.name = name
        in_r, in_w = os.pipe() if stdin == subprocess.PIPE else (os.open(os.devnull, os.O_RDONLY), -1)
        out_r, out_w = os.pipe() if stdout == subprocess.PIPE else (-1, os.open(os.devnull, os.O_WRONLY))
        sys.stdout.flush()
        sys.stderr.flush()
        # Ctrl-C or SIGTERM held while forking: a handler run in the middle of the fork (in an
        # after-fork hook) has its exception dropped, and the stop would be lost; the parent takes
        # it straight after, the child once its handlers are its own
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOPS)
        pid = -1
        try:
            pid = os.fork()
        finally:
            if pid != 0:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        if pid == 0:  # the child: stdin/stdout are the pipes, nothing else of the parent's kept open

            def child() -> int | None:
                gc.freeze()
                if process_name:
                    name_process(process_name)
                signal.signal(signal.SIGINT, signal.default_int_handler)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                signal.signal(signal.SIGHUP, signal.SIG_DFL)
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
                if env is not None:
                    os.environ.clear()
                    os.environ.update(env)
                os.dup2(in_r, 0)
                os.dup2(out_w, 1)
                os.closerange(3, 1 << 16)
                # the child speaks through sys.stdin/sys.stdout: make them the pipes whatever the
                # parent had put there (a test runner's capture, a wrapped stream)
                sys.stdin = open(0, encoding="utf-8", closefd=False)
                sys.stdout = open(1, "w", encoding="utf-8", closefd=False, buffering=1 if line_buffered else -1)
                if line_buffered:
                    sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", closefd=False, buffering=1)
                return main()

            exit_with(child)
        os.close(in_r)
        os.close(out_w)
        self.pid = pid
        self.stdin: IO[bytes] | None = os.fdopen(in_w, "wb") if in_w >= 0 else None
        self.stdout: IO[bytes] | None = os.fdopen(out_r, "rb") if out_r >= 0 else None

    def communicate(self, timeout: float | None = None) -> tuple[bytes, None]:
        t_end = None if timeout is None else time.monotonic() + timeout
        out = bytearray()
        assert self.stdout is not None, "communicate() reads the child's stdout: start it with stdout=PIPE"
        fd = self.stdout.fileno()
        while True:
            left = None if t_end is None else max(0.0, t_end - time.monotonic())
            r, _, _ = select.select([fd], [], [], left)
            if not r:
                raise subprocess.TimeoutExpired([self.name], timeout or 0.0)
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            out += chunk
        self.stdout.close()
        self.wait(None if t_end is None else max(0.1, t_end - time.monotonic()))
        return bytes(out), None
