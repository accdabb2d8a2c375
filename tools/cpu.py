"""One CPU for a lockstep flight's processes: :func:`claim_cpu`.

A lockstep companion and plant take turns: each waits for the other's datagram, so the two never
need two CPUs at once. Left to the scheduler they run on different CPUs, and every hand-over then
wakes a CPU that went idle; on a virtual machine that is the dearest part of a tick. Pinned to one
CPU they hand over on it, and a 120 s flight costs about a quarter less CPU in all (measured by
``python -m tools.bench_baseline``, which flies both ways; docs/design.md, "CPU per flight").

plan's solver process, which solves ahead while its flight flies on, goes back to the CPUs the
flight had (:meth:`CpuClaim.env`); the recorder's writer stays with the pair.

Which CPU: a flight (or a campaign worker's pair of launchers) claims one with a lock file
(``flock``, released when the claim is closed or its process dies), so two flights of this
machine, pytest's workers' or a campaign's, never share a CPU while another is free. With none
free, or one CPU only, or no ``sched_setaffinity`` (not Linux), the flight runs unpinned, as it
always did. Realtime flights are never pinned: their two processes do run at once.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator

from protocol.process import FREE_CPUS_ENV

__all__ = ["CpuClaim", "claim_cpu", "supported"]


def supported() -> bool:
    """Whether this platform can pin a process to a CPU (Linux's ``sched_setaffinity``)."""
    return hasattr(os, "sched_setaffinity") and hasattr(os, "sched_getaffinity")


def _lock_dir() -> str:
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return os.path.join(tempfile.gettempdir(), f"rollpilot-cpus-{uid}")


class CpuClaim:
    """A CPU held for one flight (``cpu``; None: none was free, fly unpinned). Close it when the
    flight is over; :meth:`pinned` starts processes on it."""

    def __init__(self, cpu: int | None, fd: int | None) -> None:
        self.cpu = cpu
        self._fd = fd
        self._free = sorted(os.sched_getaffinity(0)) if supported() else []

    def env(self) -> dict[str, str]:
        """What to add to a pinned flight's environment: the CPUs it had before, for a helper that
        works beside the pair instead of taking turns with it (plan's solver process:
        :func:`protocol.process.leave_pinned_cpu`). Empty when nothing is pinned."""
        if self.cpu is None or len(self._free) < 2:
            return {}
        return {FREE_CPUS_ENV: ",".join(map(str, self._free))}

    @contextlib.contextmanager
    def pinned(self) -> Iterator[None]:
        """This thread runs on the claimed CPU inside the block, so a process it starts there (and
        that process's children) inherits it; the thread's own affinity is restored after."""
        if self.cpu is None:
            yield
            return
        before = os.sched_getaffinity(0)
        try:
            os.sched_setaffinity(0, {self.cpu})
        except OSError:  # a CPU gone offline, a container's cpuset changed: fly unpinned
            yield
            return
        try:
            yield
        finally:
            os.sched_setaffinity(0, before)

    def close(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)  # the lock goes with the descriptor

    def __enter__(self) -> CpuClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"CpuClaim(cpu={self.cpu})"


def claim_cpu(cpu: int | None = None) -> CpuClaim:
    """Claim a CPU no other flight of this machine holds (the highest numbered free one: the first
    is where interrupts and most other work land), or ``cpu`` itself when given (held all the same,
    so others keep off it; pinned to it even when another flight holds it: the user asked)."""
    if not supported():
        return CpuClaim(None, None)
    allowed = sorted(os.sched_getaffinity(0))
    if cpu is None and len(allowed) < 2:
        return CpuClaim(None, None)  # one CPU: the flight is on it anyway
    import fcntl

    try:
        d = _lock_dir()
        os.makedirs(d, mode=0o700, exist_ok=True)
    except OSError:
        return CpuClaim(cpu, None)
    for c in ([cpu] if cpu is not None else reversed(allowed)):
        try:
            fd = os.open(os.path.join(d, f"cpu{c}.lock"), os.O_CREAT | os.O_RDWR, 0o600)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            if cpu is not None:
                return CpuClaim(cpu, None)
            continue
        return CpuClaim(c, fd)
    return CpuClaim(None, None)


CPU_CHOICES_HELP = ("lockstep flights: the CPU their processes share: auto (default: one no other flight of this "
                    "machine holds, else unpinned), off (left to the scheduler), or a CPU number. A lockstep "
                    "pair takes turns, so one CPU is enough, and costs about a quarter less CPU than two")


def parse_cpu_option(value: str) -> str | int:
    """``--cpu``'s value: ``"auto"``, ``"off"`` or a CPU number this process may run on (ValueError else)."""
    v = value.strip().lower()
    if v in ("auto", "off"):
        return v
    try:
        n = int(v)
    except ValueError:
        raise ValueError(f"--cpu {value!r}: auto, off or a CPU number") from None
    if supported() and n not in os.sched_getaffinity(0):
        raise ValueError(f"--cpu {n}: not a CPU this process may run on ({sorted(os.sched_getaffinity(0))})")
    if not supported():
        raise ValueError(f"--cpu {n}: this platform cannot pin a process to a CPU (use auto or off)")
    return n


def claim_for(clock: str, option: str | int = "auto") -> CpuClaim:
    """The claim a flight of ``clock`` flies on: none for realtime or ``off``, else :func:`claim_cpu`."""
    if clock != "lockstep" or option == "off":
        return CpuClaim(None, None)
    return claim_cpu(None if option == "auto" else int(option))
