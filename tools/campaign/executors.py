"""Where a campaign's flights run: this process (one worker), a local process pool, or a Dask cluster.

Each executor takes the runs still to fly and yields ``(index, row)`` as flights finish, in any
order; the results are put back in run order by the caller, so the table does not depend on which
worker flew what. Every flight is :func:`tools.campaign.flight.fly_run`, which returns a row for a
failed flight instead of raising.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tools.campaign.flight import Launcher, fly_run

__all__ = ["run_serial", "run_pool", "run_dask", "connect_dask", "flight_task", "default_workers", "DASK_RETRIES"]

DASK_RETRIES = 2
"""Retries of a flight task that raised on a worker (an infrastructure fault: ``fly_run`` itself
returns failed rows). Tasks of a worker that died are rescheduled by the scheduler on its own
(``distributed.scheduler.allowed-failures``); past that the run becomes a ``lost`` row."""

Job = tuple[int, dict[str, Any]]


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


def run_serial(jobs: list[Job], out_dir: Path, timeout_s: float, launch: str = "fork") -> Iterator[Job]:
    """One flight after another in this process (``--workers 1``)."""
    try:
        for index, run in jobs:
            yield index, flight_task(index, run, str(out_dir), timeout_s, launch)
    finally:
        Launcher.close_pair()


def _pool_init() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent cancels, the workers finish their flight


def run_pool(jobs: list[Job], out_dir: Path, timeout_s: float, workers: int, launch: str = "fork") -> Iterator[Job]:
    """Flights on ``workers`` local processes (``concurrent.futures.ProcessPoolExecutor``).

    The workers are started with ``spawn`` (a fresh interpreter, no threads of ours inherited);
    each starts its own flight launcher on its first flight.
    """
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_pool_init) as pool:
        futs = {pool.submit(flight_task, i, run, str(out_dir), timeout_s, launch): (i, run) for i, run in jobs}
        try:
            for fut in cf.as_completed(futs):
                i, run = futs[fut]
                try:
                    yield i, fut.result()
                except Exception as exc:  # a worker process that died (BrokenProcessPool) or raised
                    yield i, _lost_row(i, run, f"{type(exc).__name__}: {exc}")
        finally:
            for f in futs:
                f.cancel()


def connect_dask(address: str, timeout_s: float = 20.0) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` (ImportError without Dask)."""
    from distributed import Client

    return Client(address, timeout=f"{timeout_s:g}s")


def run_dask(jobs: list[Job], out_dir: Path, timeout_s: float, client: Any, launch: str = "fork",
             campaign_key: str = "campaign") -> Iterator[Job]:
    """Flights as tasks on a Dask scheduler (``client``: from :func:`connect_dask`); closes the client.

    The workers must see ``out_dir`` (the same machine, or a shared file system) and have this
    project installed. Each task is one flight; a task whose worker is lost is run again elsewhere.
    """
    from distributed import as_completed

    try:
        futs = {}
        for i, run in jobs:
            f = client.submit(flight_task, i, run, str(out_dir), timeout_s, launch,
                              key=f"rollpilot-flight-{campaign_key}-{i}", pure=False, retries=DASK_RETRIES)
            futs[f] = (i, run)
        try:
            for fut in as_completed(list(futs)):
                i, run = futs[fut]
                try:
                    yield i, fut.result()
                except Exception as exc:  # KilledWorker after repeated losses, or a task that kept raising
                    yield i, _lost_row(i, run, f"{type(exc).__name__}: {exc}")
        finally:
            client.cancel(list(futs))
    finally:
        client.close()
