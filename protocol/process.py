"""What a flight process (the companion's or the plant's) sets for itself before numpy is imported.

Importing this module sets it, as :mod:`protocol.mavlink` sets ``MAVLINK20``: ``companion`` and
``plantsim`` import it first. One BLAS thread unless the environment says otherwise: the flight's
matrices are a few states wide, so OpenBLAS's worker threads never take part, and starting their
pool costs about 40 ms of CPU per library that loads OpenBLAS (numpy's and scipy's): 0.25 s of CPU
for the imports of numpy and scipy.linalg against 0.15 s with one thread (measured on a 2-core
machine). The campaign's launcher sets the same for its flights (``tools.campaign.flight.flight_env``).

:func:`exit_with` is how a forked helper or flight process ends (the companion's writer and solver,
the campaign launcher's flights): with its work's status, never back in its parent's code.
"""

import os
import signal
import sys
import traceback
from collections.abc import Callable
from typing import NoReturn

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__all__ = ["exit_with", "FREE_CPUS_ENV", "DIE_WITH_PARENT_ENV", "leave_pinned_cpu", "die_with_parent",
           "die_with_parent_if_asked", "name_process"]

FREE_CPUS_ENV = "ROLLPILOT_FREE_CPUS"
"""Set by ``tools.cpu`` when it starts a lockstep pair on one CPU: the CPUs the pair had before, for
a helper that works beside the pair rather than taking turns with it (plan's solver: see
:func:`leave_pinned_cpu`)."""


def _prctl(option: int, arg: int | bytes) -> bool:
    """Linux's ``prctl(option, arg)`` through libc (ctypes: the standard library has no binding);
    False where there is none (not Linux, no libc)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(option, arg)
    except (OSError, AttributeError):
        return False
    return True


def die_with_parent(sig: int = signal.SIGTERM, parent: int | None = None) -> None:
    """Linux: ``sig`` (SIGTERM) to this process when the thread that started it ends
    (``PR_SET_PDEATHSIG``): a flight's plant, which serves until told to stop, or a forked companion
    never outlives a tool killed outright (a companion that is flying then closes its recording,
    as on any SIGTERM). Nothing elsewhere. With ``parent`` (its pid, known to a fork), a parent already gone
    before the signal was armed is told the same way."""
    if parent is None:
        parent = os.getppid()
    if _prctl(1, sig) and os.getppid() != parent:  # PR_SET_PDEATHSIG; the parent died before it was armed
        os.kill(os.getpid(), sig)


DIE_WITH_PARENT_ENV = "ROLLPILOT_DIE_WITH_PARENT"
"""Set by ``tools sitl`` and a campaign's exec'd flights for the processes they start, to their own
pid: each CLI then arms :func:`die_with_parent` (:func:`die_with_parent_if_asked`), exec'd or
forked alike."""


def die_with_parent_if_asked() -> None:
    """:func:`die_with_parent` when :data:`DIE_WITH_PARENT_ENV` names this process's parent (a
    process started by hand, or by another program, is left alone)."""
    try:
        parent = int(os.environ.get(DIE_WITH_PARENT_ENV, ""))
    except ValueError:
        return
    if parent > 1 and parent == os.getppid():  # not a grandchild's inherited variable
        die_with_parent(parent=parent)


def name_process(name: str) -> None:
    """Linux: this process's name as ``ps -o comm``, ``top`` and ``pkill`` (without ``-f``) show it
    (``PR_SET_NAME``, 15 bytes at most): a fork keeps its parent's command line, and this says which
    program it runs. Nothing elsewhere."""
    _prctl(15, name.encode()[:15] + b"\0")  # PR_SET_NAME


def leave_pinned_cpu() -> None:
    """In a helper process that runs beside its flight (plan's solver, which solves ahead while the
    flight flies on): back to the CPUs the flight had before ``tools.cpu`` pinned it
    (:data:`FREE_CPUS_ENV`), so it is not squeezed onto the pair's one CPU. Nothing without that
    variable, or on a platform without CPU affinity."""
    spec = os.environ.get(FREE_CPUS_ENV)
    if not spec or not hasattr(os, "sched_setaffinity"):
        return
    try:
        cpus = {int(c) for c in spec.split(",") if c.strip()}
        if cpus:
            os.sched_setaffinity(0, cpus)
    except (ValueError, OSError):  # a malformed value, a CPU gone: the helper stays where it is
        pass


def exit_with(work: Callable[[], int | None]) -> NoReturn:
    """In a forked child: run ``work`` and leave with its status, never returning into the parent's
    code nor running its exit handlers (``os._exit``, after flushing stdout and stderr).

    ``sys.exit`` inside ``work`` ends as a fresh interpreter would (its code; a message printed,
    then 1); an exception prints its traceback and ends with 1.
    """
    code = 1
    try:
        try:
            code = int(work() or 0)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if not isinstance(exc.code, (int, type(None))):
                print(exc.code, file=sys.stderr)
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)
