"""Where a campaign's flights run: this process (one worker), a local process pool, or a Dask cluster.

Each executor takes the runs still to fly and yields ``(index, row)`` as flights finish, in any
order; the results are put back in run order by the caller, so the table does not depend on which
worker flew what. Every flight is :func:`tools.campaign.flight.fly_run`, which returns a row for a
failed flight instead of raising.

Interrupts (:class:`Interrupt`, the campaign's SIGINT handler): no executor hands out more flights
than it has workers, so once ``stopping`` is set no flight starts; the running ones finish and
their rows are yielded. Once ``cancelled`` is set the running flights are stopped (this process's
by :func:`tools.campaign.flight.cancel_flights`; a pool's workers are terminated, and their
launchers and flights go with them) and their rows are not yielded: they are not finished.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from protocol.process import die_with_parent
from tools.campaign.flight import Launcher, cancel_flights, fly_run

__all__ = ["run_serial", "run_pool", "run_dask", "connect_dask", "flight_task", "default_workers", "DASK_RETRIES",
           "Interrupt"]

DASK_RETRIES = 2
"""Retries of a flight task that raised on a worker (an infrastructure fault: ``fly_run`` itself
returns failed rows). Tasks of a worker that died are rescheduled by the scheduler on its own
(``distributed.scheduler.allowed-failures``); past that the run becomes a ``lost`` row."""

Job = tuple[int, dict[str, Any]]
_POLL_S = 0.2  # how often a waiting executor looks at the interrupt flags


class Interrupt:
    """Ctrl-C during a campaign: the first stops starting flights, the second cancels the running ones.

    :meth:`handler` is the SIGINT handler (it only sets flags and says what happens; the executors
    act on them within :data:`_POLL_S`). ``running`` is kept by the executor, for the message.
    """

    def __init__(self, log: Callable[[str], None]) -> None:
        self.log = log
        self.count = 0
        self.stopping = threading.Event()
        self.cancelled = threading.Event()
        self.running = 0
        self.on_cancel: list[Callable[[], None]] = []

    def handler(self, _signum: int, _frame: object) -> None:
        self.count += 1
        if self.count == 1:
            self.stopping.set()
            n = self.running
            self.log(f"\ncampaign: interrupted: starting no more flights; letting the {n} running "
                     f"flight{'s' if n != 1 else ''} finish (Ctrl-C again to cancel {'them' if n != 1 else 'it'})")
        else:
            self.stopping.set()
            self.cancelled.set()
            self.log("\ncampaign: interrupted again: cancelling the running flights (they are flown again by --resume)")
            for cb in self.on_cancel:
                cb()

    def install(self) -> Callable[[], None]:
        """Make :meth:`handler` this process's SIGINT handler (main thread only); return the undo."""
        if threading.current_thread() is not threading.main_thread():
            return lambda: None
        previous = signal.signal(signal.SIGINT, self.handler)

        def restore() -> None:
            signal.signal(signal.SIGINT, previous)

        return restore


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _lost_row(index: int, run: dict[str, Any], why: str) -> dict[str, Any]:
    import json

    from tools.campaign.flight import ROW_COLUMNS
    from tools.campaign.spec import RUN_KEYS, run_id

    row: dict[str, Any] = {k: None for k in ROW_COLUMNS}
    row.update({k: run.get(k) for k in (*RUN_KEYS, "draw")}, run_index=index, run_id=run_id(run),
               status="lost", error=why)
    row["params"] = json.dumps(run["params"], sort_keys=True)
    return row


def flight_task(index: int, run: dict[str, Any], out_dir: str, timeout_s: float, launch: str) -> dict[str, Any]:
    """One flight on whatever process runs it (pool or Dask worker): the task function."""
    return fly_run(run, out_dir, index=index, timeout_s=timeout_s, launch=launch)


def run_serial(jobs: list[Job], out_dir: Path, timeout_s: float, launch: str = "fork",
               interrupt: Interrupt | None = None) -> Iterator[Job]:
    """One flight after another in this process (``--workers 1``)."""
    intr = interrupt or Interrupt(lambda _s: None)
    intr.on_cancel.append(cancel_flights)  # the flight's processes, from the signal handler
    try:
        for index, run in jobs:
            if intr.stopping.is_set():
                break
            intr.running = 1
            row = flight_task(index, run, str(out_dir), timeout_s, launch)
            intr.running = 0
            if intr.cancelled.is_set():
                break  # stopped half-way: not a finished flight
            yield index, row
    finally:
        intr.on_cancel.remove(cancel_flights)
        Launcher.close_pair()


def _pool_init() -> None:
    import atexit

    # Ctrl-C reaches the whole process group: the parent decides (finish, or terminate us)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()  # a campaign killed outright leaves no worker flying

    def _terminated(_signum: int, _frame: object) -> None:  # the parent cancels: stop our flight, go
        cancel_flights()
        Launcher.kill_pair()
        os._exit(143)

    signal.signal(signal.SIGTERM, _terminated)
    atexit.register(Launcher.close_pair)  # a clean shutdown closes this worker's launchers


def run_pool(jobs: list[Job], out_dir: Path, timeout_s: float, workers: int, launch: str = "fork",
             interrupt: Interrupt | None = None) -> Iterator[Job]:
    """Flights on ``workers`` local processes (``concurrent.futures.ProcessPoolExecutor``).

    The workers are started with ``spawn`` (a fresh interpreter, no threads of ours inherited);
    each starts its own flight launcher on its first flight. At most ``workers`` flights are
    submitted at a time (the executor would otherwise start queued ones after an interrupt).
    """
    intr = interrupt or Interrupt(lambda _s: None)
    ctx = multiprocessing.get_context("spawn")
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_pool_init)
    todo = list(jobs)[::-1]
    running: dict[cf.Future[dict[str, Any]], Job] = {}
    finished = False
    try:
        while todo or running:
            while todo and len(running) < workers and not intr.stopping.is_set():
                i, run = todo.pop()
                running[pool.submit(flight_task, i, run, str(out_dir), timeout_s, launch)] = (i, run)
            intr.running = len(running)
            if not running:
                break
            done, _ = cf.wait(running, timeout=_POLL_S, return_when=cf.FIRST_COMPLETED)
            if intr.cancelled.is_set():
                break
            for fut in done:
                i, run = running.pop(fut)
                try:
                    row = fut.result()
                except Exception as exc:  # a worker process that died (BrokenProcessPool) or raised
                    row = _lost_row(i, run, f"{type(exc).__name__}: {exc}")
                yield i, row
        finished = not running
    finally:
        intr.running = 0
        if not finished:  # cancelled (or the caller gave up): stop the flights where they are
            _terminate_workers(pool)
        pool.shutdown(wait=True, cancel_futures=True)


def _terminate_workers(pool: cf.ProcessPoolExecutor) -> None:
    """SIGTERM every worker (each stops its flight and its launchers), SIGKILL what is left after 5 s."""
    procs = list(getattr(pool, "_processes", {}).values())  # the executor keeps no public list
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(5)
        if p.is_alive():
            p.kill()
            p.join(5)


def connect_dask(address: str, timeout_s: float = 20.0) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` (ImportError without Dask)."""
    from distributed import Client

    return Client(address, timeout=f"{timeout_s:g}s")


def run_dask(jobs: list[Job], out_dir: Path, timeout_s: float, client: Any, launch: str = "fork",
             campaign_key: str = "campaign", interrupt: Interrupt | None = None) -> Iterator[Job]:
    """Flights as tasks on a Dask scheduler (``client``: from :func:`connect_dask`); closes the client.

    The workers must see ``out_dir`` (the same machine, or a shared file system) and have this
    project installed. Each task is one flight; a task whose worker is lost is run again elsewhere.
    At most as many tasks as the cluster has threads are submitted at a time. A cancelled task
    that is already flying cannot be stopped by Dask: its flight ends by itself (or at its timeout).
    """
    from distributed import wait

    intr = interrupt or Interrupt(lambda _s: None)
    running: dict[Any, Job] = {}
    try:
        slots = max(1, sum(client.nthreads().values()))
        todo = list(jobs)[::-1]
        while todo or running:
            while todo and len(running) < slots and not intr.stopping.is_set():
                i, run = todo.pop()
                f = client.submit(flight_task, i, run, str(out_dir), timeout_s, launch,
                                  key=f"rollpilot-flight-{campaign_key}-{i}", pure=False, retries=DASK_RETRIES)
                running[f] = (i, run)
            intr.running = len(running)
            if not running:
                break
            try:
                done, _ = wait(list(running), timeout=_POLL_S, return_when="FIRST_COMPLETED")
            # distributed raises when nothing completed within the timeout: asyncio's TimeoutError,
            # which is the builtin one only from Python 3.11
            except (TimeoutError, asyncio.TimeoutError):
                done = set()
            if intr.cancelled.is_set():
                break
            for fut in done:
                i, run = running.pop(fut)
                try:
                    row = fut.result()
                except Exception as exc:  # KilledWorker after repeated losses, or a task that kept raising
                    row = _lost_row(i, run, f"{type(exc).__name__}: {exc}")
                yield i, row
    finally:
        intr.running = 0
        try:
            if running:
                client.cancel(list(running))
        finally:
            client.close()
