"""One CPU for a lockstep flight's processes: :func:`claim_cpu`.

A lockstep companion and plant take turns: each waits for the other's datagram, so the two never
need two CPUs at once. Left to the scheduler they run on different CPUs, and every hand-over then
wakes a CPU that went idle; on a virtual machine that is the dearest part of a tick. Pinned to one
CPU they hand over on it, and a 120 s flight costs about a quarter less CPU in all (measured by
``python -m tools.bench_baseline``, which flies both ways; docs/design.md, "CPU per flight").

The helper that works beside the pair rather than taking turns with it goes back to the CPUs the
flight had (:meth:`CpuClaim.env`): plan's solver process, which solves ahead while its flight
flies on. The recorder's writer stays on the pair's CPU at nice 10: it catches up in a few long
reads while the pair takes turns (and in their waits), and the flight costs a fifth less CPU in all
than with the writer working at the same time on another CPU of this machine, whose two CPUs slow
each other down when both are busy; a lone flight's wall time grows by about a fifth, a campaign's
pool flies more flights a minute (docs/design.md, "CPU per flight").

Which CPU: a flight claims one with a lock file
(``flock``, released when the claim is closed or its process dies), so two flights of this
machine, pytest's workers' or a campaign's, never share a CPU while another is free; among the
free ones it takes the idlest over the last 30 ms (``/proc/stat``), so other work on the machine
keeps its CPU. With none
free, or one CPU only, or no ``sched_setaffinity`` (not Linux), the flight runs unpinned, as it
always did. Realtime flights are never pinned: their two processes do run at once.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
import weakref
from collections.abc import Iterator

from protocol.process import FREE_CPUS_ENV

__all__ = ["CpuClaim", "claim_cpu", "claim_for", "parse_cpu_option", "supported", "unpinned_env", "IDLE_SAMPLE_S"]

IDLE_SAMPLE_S = 0.03
"""How long a claim watches the free CPUs' idle time to take the idlest [s]."""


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
        # a claim dropped without close() (a thread gone, an exception) still lets its CPU go
        self._finalizer = weakref.finalize(self, os.close, fd) if fd is not None else None

    def env(self) -> dict[str, str]:
        """What to add to a pinned flight's environment: the CPUs it had before, for a helper that
        works beside the pair instead of taking turns with it (plan's solver process:
        :func:`protocol.process.leave_pinned_cpu`). Empty when nothing is pinned."""
        return _free_env(self._free) if self.cpu is not None else {}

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
            pinned = True
        except OSError:  # a CPU gone offline, a container's cpuset changed: fly unpinned
            pinned = False
        try:
            yield
        finally:
            if pinned:
                os.sched_setaffinity(0, before)

    def apply(self, pid: int) -> None:
        """Move process ``pid`` (one of ours: a campaign's launcher) onto the claimed CPU, or back
        onto this thread's CPUs for an empty claim; what it forks from then on inherits that."""
        if not supported():
            return
        try:
            os.sched_setaffinity(pid, {self.cpu} if self.cpu is not None else set(self._free))
        except OSError:  # gone, or the CPU with it: its next flight runs where it is
            pass

    def close(self) -> None:
        self._fd = None
        if self._finalizer is not None:
            self._finalizer()  # os.close: the lock goes with the descriptor (once)

    def __enter__(self) -> CpuClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"CpuClaim(cpu={self.cpu})"


def _idle_ticks() -> dict[int, int]:
    """Each CPU's idle and iowait time so far [clock ticks], from /proc/stat ({} where unreadable)."""
    out: dict[int, int] = {}
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("cpu") and line[3:4].isdigit():
                    parts = line.split()
                    out[int(parts[0][3:])] = int(parts[4]) + int(parts[5])
    except (OSError, ValueError, IndexError):
        return {}
    return out


def _by_idleness(cpus: list[int], sample_s: float = IDLE_SAMPLE_S) -> list[int]:
    """``cpus`` the idlest first over the last ``sample_s`` (other work than flights: a build, a
    browser), the highest numbered first among equals (the first CPU is where interrupts and most
    other work land); in that order alone where /proc/stat says nothing."""
    order = sorted(cpus, reverse=True)
    if len(order) < 2:
        return order
    before = _idle_ticks()
    if not before:
        return order
    time.sleep(sample_s)
    after = _idle_ticks()
    return sorted(order, key=lambda c: -(after.get(c, 0) - before.get(c, 0)))  # stable: ties keep the order


def unpinned_env() -> dict[str, str]:
    """The environment entry of :meth:`CpuClaim.env` for processes that will fork pinned flights
    later (a campaign's launchers): this process's CPUs."""
    return _free_env(sorted(os.sched_getaffinity(0))) if supported() else {}


def _free_env(cpus: list[int]) -> dict[str, str]:
    """``ROLLPILOT_FREE_CPUS`` for ``cpus``; nothing for one CPU (nowhere else to go)."""
    return {FREE_CPUS_ENV: ",".join(map(str, cpus))} if len(cpus) > 1 else {}


def claim_cpu(cpu: int | None = None, idle_sample_s: float = IDLE_SAMPLE_S) -> CpuClaim:
    """Claim a CPU no other flight of this machine holds (the idlest of those free, see
    :func:`_by_idleness`), or ``cpu`` itself when given (held all the same, so others keep off it;
    pinned to it even when another flight holds it: the user asked)."""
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
    held: dict[int, int] = {}  # every free CPU's lock, taken first; the idlest kept, the rest let go
    for c in ([cpu] if cpu is not None else allowed):
        try:
            fd = os.open(os.path.join(d, f"cpu{c}.lock"), os.O_CREAT | os.O_RDWR, 0o600)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        held[c] = fd
    if cpu is not None:
        return CpuClaim(cpu, held.get(cpu))
    if not held:
        return CpuClaim(None, None)
    best = _by_idleness(list(held), idle_sample_s)[0] if idle_sample_s > 0 else max(held)
    for c, fd in held.items():
        if c != best:
            os.close(fd)
    return CpuClaim(best, held[best])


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
