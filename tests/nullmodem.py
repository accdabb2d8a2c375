"""A null-modem cable between two serial paths: two pseudo-terminal pairs bridged by a thread.

Each process opens its end by a symlink path (as a udev ``/dev/serial/by-id/...`` link would be);
the test copies bytes between the two pty masters. :meth:`NullModem.pull` takes one end away (its
pty closes and its path disappears: a USB cable pulled), :meth:`NullModem.plug` brings a new device
back under the same path.
"""

from __future__ import annotations

import os
import select
import threading
from pathlib import Path


class _End:
    def __init__(self, link: Path) -> None:
        self.master, self.slave = os.openpty()
        os.set_blocking(self.master, False)
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(os.ttyname(self.slave))
        self.link = link

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class NullModem:
    """Paths ``a`` and ``b`` joined; bytes written to one come out of the other."""

    def __init__(self, a: Path, b: Path) -> None:
        self.paths = (a, b)
        self.ends: list[_End | None] = [_End(a), _End(b)]
        self.bytes = [0, 0]  # copied a->b, b->a
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        # One pass (select, read, write) runs under the lock that pull() takes to close an end: a
        # descriptor closed between this thread's select and its read is soon reused by the process
        # (a subprocess's stderr pipe, blocking), and a read on it would hang the cable for good.
        while not self._stop.is_set():
            with self._lock:
                self._pass()
            if not any(self.ends):
                self._stop.wait(0.01)

    def _pass(self) -> None:
        ends = self.ends
        fds = [e.master for e in ends if e is not None]
        if not fds:
            return
        try:
            r, _, _ = select.select(fds, [], [], 0.01)
        except (OSError, ValueError):
            return
        for i, e in enumerate(ends):
            if e is None or e.master not in r:
                continue
            try:
                data = os.read(e.master, 65536)
            except OSError:
                continue
            other = ends[1 - i]
            if other is None or not data:
                continue  # the other end is unplugged: bytes go nowhere, as on a loose cable
            try:
                os.write(other.master, data)
                self.bytes[i] += len(data)
            except OSError:
                pass

    def pull(self, side: int) -> None:
        """Unplug end ``side`` (0 = a, 1 = b): its pty closes, its path goes."""
        with self._lock:
            e = self.ends[side]
            self.ends[side] = None
            if e is not None:
                e.close()
        if e is not None and e.link.is_symlink():
            e.link.unlink()

    def plug(self, side: int) -> None:
        """Plug a new device in at end ``side``'s path."""
        e = _End(self.paths[side])
        with self._lock:
            self.ends[side] = e

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        with self._lock:
            for e in self.ends:
                if e is not None:
                    e.close()
