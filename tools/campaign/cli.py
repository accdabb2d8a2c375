"""``python -m tools campaign SPEC.toml --out DIR``: fly every run of a spec, tabulate, plot."""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tools.campaign.spec import SpecError, load_spec
from tools.logs._progress import Progress
from tools.logs.metrics import Verdict

__all__ = ["main", "build_parser", "run_campaign", "scheduler_problem", "CampaignProgress"]

_EPILOG = """\
spec (TOML): fixed settings at the top, [grid] lists whose product is the set of runs, and an
optional [monte_carlo] table of distributions with a count of draws per grid point:

  duration_s = 30                 # run keys: controller, model, reference, amplitude_deg,
  reference = "step"              #   duration_s, rate_hz, seed, noise_deg, disturbance,
  [grid]                          #   gain_scale (plantsim --gain-scale), params (a table)
  controller = ["pi", "pi-ffc", "pi-ffc-2dof"]
  seed = [0, 1, 2]
  [monte_carlo]
  count = 5
  noise_deg = {dist = "uniform", low = 0.0, high = 0.2}

Every run is a real lockstep flight: plantsim and the companion as two processes on a loopback UDP
port, recorded to DIR/runs/<run_id>.mcap. DIR/results.csv (and results.parquet with pyarrow) has a
row per run: its settings, the TRUE roll's step figures, aileron peak and time saturated, loop
figures, the exit status and the MCAP path; a failed run is a row with its status and log tail.
The same spec gives the same figures on one worker, a pool or a Dask cluster (the wall-clock
columns latency_*, startup_s, flight_wall_s aside).

Ctrl-C: the first starts no more flights and lets the running ones finish (their rows are written);
a second cancels the running ones. Either way the campaign exits within seconds with every finished
row in results.jsonl and results.csv and no process of its own left; --resume flies the rest.
--resume refuses a directory holding runs that are not runs of SPEC (another campaign); a spec that
only adds runs to the one flown there is fine.

exit status: 0 every run ok, 1 some runs failed (see their rows), 2 bad spec or options, 130
interrupted.
"""


class CampaignProgress(Progress):
    """``campaign: [#####.....] 12/40 runs, 1 failed, 23.4 flights/min, 1m12s left`` on stderr."""

    def __init__(self, total: int, stream: Any = None) -> None:
        super().__init__("campaign", unit="runs", stream=stream, interval_s=0.5)
        self.failed = 0
        self._t0 = time.monotonic()
        self._total = total

    def _line(self) -> str:
        done, total = self._done, self._total
        el = time.monotonic() - self._t0
        rate = done / el * 60.0 if el > 0 and done else 0.0
        width = 24
        fill = int(width * done / total) if total else width
        left = (total - done) / (rate / 60.0) if rate > 0 else math.nan
        eta = "--" if not math.isfinite(left) else (f"{int(left // 60)}m{int(left % 60):02d}s" if left >= 60 else f"{left:.0f}s")
        return (f"campaign: [{'#' * fill}{'.' * (width - fill)}] {done}/{total} runs, {self.failed} failed, "
                f"{rate:.1f} flights/min, {eta} left")

    def update(self, done: int, failed: int) -> None:
        self.failed = failed
        self(done, self._total)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools campaign",
        description="Fly a campaign of real SITL flights (a grid and Monte-Carlo draws of settings) on a "
        "local process pool or a Dask cluster; write results.csv and summary figures.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("spec", metavar="SPEC.toml", help="the campaign specification")
    p.add_argument("--out", metavar="DIR", help="campaign directory (results, MCAP files, figures); required but with --dry-run")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the number of cores; 1 flies in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the flights as tasks on this Dask scheduler (tcp://HOST:PORT) instead of locally; "
                        "its workers must see DIR and have this project installed")
    p.add_argument("--resume", action="store_true", help="keep the runs DIR already has (matched by their settings), fly the rest")
    p.add_argument("--retry-failed", action="store_true", help="with --resume: fly failed runs again too")
    p.add_argument("--launch", choices=["fork", "exec"], default="fork",
                   help="fork: a launcher that imported both programs once forks them per flight (default); "
                        "exec: start 'python -m companion.cli' and 'python -m plantsim.cli' per flight")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--dry-run", action="store_true", help="list the runs and exit")
    return p


def _median(rows: list[dict[str, Any]], key: str) -> float:
    v = [r[key] for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return statistics.median(v) if v else math.nan


def _summary_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Per controller: runs, ok, tracked, and medians of the true roll's figures."""
    lines = [f"{'controller':<16}{'runs':>5}{'ok':>5}{'tracked':>8}{'unsettled':>10}{'off ref':>8}"
             f"{'settling [s]':>14}{'undershoot [%]':>16}"
             f"{'undershoot max':>16}{'final':>8}{'aileron peak [deg]':>20}"]
    for c in sorted({r["controller"] for r in rows}):
        rs = [r for r in rows if r["controller"] == c]
        ok = [r for r in rs if r["status"] == "ok"]
        st = [r for r in ok if r.get("verdict") == "tracked"]
        us = [r["undershoot_pct"] for r in ok if isinstance(r.get("undershoot_pct"), float) and math.isfinite(r["undershoot_pct"])]
        unsettled = sum(r.get("verdict") == Verdict.NOT_SETTLED.value for r in ok)
        off = sum(r.get("verdict") == Verdict.OFF_REFERENCE.value for r in ok)
        lines.append(f"{c:<16}{len(rs):>5}{len(ok):>5}{len(st):>8}{unsettled:>10}{off:>8}{_median(st, 'settling_s'):>14.2f}"
                     f"{_median(ok, 'undershoot_pct'):>16.2f}{(max(us) if us else math.nan):>16.2f}"
                     f"{_median(ok, 'final'):>8.4f}{_median(ok, 'aileron_peak_deg'):>20.2f}")
    lines.append("(medians over the ok runs; settling over the tracked ones; all of the TRUE roll; unsettled: still "
                 "moving when the flight ended; off ref: flat away from the reference)")
    return lines


def run_campaign(spec_path: str, out: str, *, workers: int | None = None, scheduler: str | None = None,
                 resume: bool = False, retry_failed: bool = False, launch: str = "fork", plots: bool = True,
                 log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Fly the spec's runs into ``out``; return ``{"rows", "flown", "csv", "parquet", "figures", "wall_s"}``.

    Raises SpecError for a bad spec, FileExistsError when ``out`` holds a campaign and not ``resume``.
    """
    from tools.campaign.executors import (
        Interrupt,
        connect_dask,
        default_workers,
        run_dask,
        run_pool,
        run_serial,
    )
    from tools.campaign.results import CSV, PARQUET, Journal, write_csv, write_parquet
    from tools.campaign.spec import run_id

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    spec = load_spec(spec_path)
    runs = spec.runs()
    out_dir = Path(out).resolve()  # absolute: a Dask worker's working directory is its own
    journal_exists = (out_dir / "results.jsonl").exists()
    if journal_exists and not resume:
        raise FileExistsError(f"{out_dir} already holds a campaign: --resume to continue it, or another --out")
    if journal_exists:
        foreign = set(Journal(out_dir).rows) - {run_id(r) for r in runs}
        if foreign:
            raise SpecError("--resume", f"{out_dir} holds {len(foreign)} runs that are not runs of {spec_path} "
                            f"(it is another campaign, flown from {out_dir / 'spec.toml'}): give another --out, "
                            "or a spec that includes those runs")
    out_dir.mkdir(parents=True, exist_ok=True)
    if not (out_dir / "spec.toml").exists() or journal_exists:
        shutil.copyfile(spec_path, out_dir / "spec.toml")  # the spec every row now belongs to
    journal = Journal(out_dir)
    done_status = {"ok", "failed", "timeout"} - ({"failed", "timeout"} if retry_failed else set())
    jobs = [(i, r) for i, r in enumerate(runs) if journal.rows.get(run_id(r), {}).get("status") not in done_status]
    kept = len(runs) - len(jobs)
    n_workers = 1 if scheduler is None and workers == 1 else (workers or default_workers())
    where = f"Dask scheduler {scheduler}" if scheduler else (f"{n_workers} local workers" if n_workers > 1 else "1 worker")
    durations = ", ".join(f"{d:g} s" for d in sorted({r["duration_s"] for r in runs}))
    log(f"campaign: {len(runs)} runs ({kept} already done, {len(jobs)} to fly) on {where}, "
        f"lockstep flights of {durations}; {out_dir}")
    t0 = time.monotonic()
    client = None
    if scheduler and jobs:
        try:
            client = connect_dask(scheduler)
        except ImportError:
            raise SpecError("--scheduler", "needs Dask: pip install 'rollpilot[campaign]'") from None
        except (OSError, TimeoutError, ValueError) as exc:
            raise SpecError("--scheduler", f"cannot reach {scheduler}: {exc}") from None
    progress = CampaignProgress(len(jobs))
    flown: list[dict[str, Any]] = []
    failed = 0
    intr = Interrupt(log)
    restore = intr.install()
    try:
        if client is not None:
            it = run_dask(jobs, out_dir, spec.timeout_s, client, launch, campaign_key=uuid.uuid4().hex[:8],
                          interrupt=intr)
        elif n_workers > 1 and len(jobs) > 1:
            it = run_pool(jobs, out_dir, spec.timeout_s, min(n_workers, len(jobs)), launch, interrupt=intr)
        else:
            it = run_serial(jobs, out_dir, spec.timeout_s, launch, interrupt=intr)
        try:
            for _i, row in it:
                journal.append(row)  # flushed at once: a finished flight is never lost
                flown.append(row)
                failed += row["status"] != "ok"
                progress.update(len(flown), failed)
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()  # the executor's clean-up now (workers, launchers), not at garbage collection
    finally:
        restore()
        progress.close()
        journal.close()
    wall = time.monotonic() - t0
    rows = []
    for i, r in enumerate(runs):
        kept_row = journal.rows.get(run_id(r))
        if kept_row is None:
            continue  # not flown yet (interrupted): --resume flies it
        row = dict(kept_row)
        row["run_index"] = i
        rows.append(row)
    csv_path = write_csv(rows, out_dir / CSV)
    pq = write_parquet(rows, out_dir / PARQUET)
    figures: list[Path] = []
    if plots and rows and not intr.count:  # interrupted: out within seconds, no figures
        try:
            from tools.campaign.plots import plot_campaign

            varied = [*spec.grid, *(d.key for d in spec.mc if not d.key.startswith("params."))]
            figures = plot_campaign(rows, out_dir, varied)
        except ImportError:
            log("campaign: matplotlib is not installed: no figures (pip install 'rollpilot[campaign]')")
    return {"rows": rows, "flown": flown, "csv": csv_path, "parquet": pq, "figures": figures, "wall_s": wall,
            "workers": where, "interrupted": intr.count > 0, "runs": len(runs)}


_SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def scheduler_problem(address: str) -> str | None:
    """Why ``address`` is not a Dask scheduler address ``[tcp://]HOST:PORT``, or None when it is one."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in _SCHEDULER_SCHEMES:
        return f"{address!r}: unknown protocol {scheme!r} (one of {', '.join(_SCHEDULER_SCHEMES)})"
    host, colon, port = rest.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        return f"{address!r} is not a scheduler address: give HOST:PORT or tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    if a.out is None and not a.dry_run:
        parser.error("--out: required (the campaign directory)")
    if a.out is not None and os.path.exists(a.out) and not os.path.isdir(a.out):
        parser.error(f"--out: {a.out!r} is a file, not a directory")
    if a.workers is not None and a.workers < 1:
        parser.error("--workers: must be >= 1")
    if a.scheduler is not None and a.workers is not None:
        parser.error("--workers: the Dask scheduler's workers fly the runs; give --workers or --scheduler")
    if a.scheduler is not None and (why := scheduler_problem(a.scheduler)) is not None:
        parser.error(f"--scheduler: {why}")
    try:
        if a.dry_run:
            spec = load_spec(a.spec)
            from tools.campaign.spec import run_id

            for i, r in enumerate(spec.runs()):
                shown = {k: v for k, v in r.items() if v != {}}
                print(f"{i:5d} {run_id(r)} {shown}")
            return 0
        res = run_campaign(a.spec, a.out, workers=a.workers, scheduler=a.scheduler, resume=a.resume,
                           retry_failed=a.retry_failed, launch=a.launch, plots=not a.no_plots)
    except SpecError as exc:
        print(f"campaign: error: {a.spec}: {exc}" if not str(exc).startswith("--") else f"campaign: error: {exc}",
              file=sys.stderr)
        return 2
    except FileExistsError as exc:
        print(f"campaign: error: --out: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ncampaign: interrupted; the finished runs are kept in {a.out}: --resume flies the rest",
              file=sys.stderr)
        return 130
    rows, flown = res["rows"], res["flown"]
    if res["interrupted"]:
        print(f"campaign: interrupted: {len(flown)} flights finished now, {len(rows)} of {res['runs']} runs in "
              f"{res['csv']}; --resume flies the other {res['runs'] - len(rows)}", file=sys.stderr)
        return 130
    n_fail = sum(r["status"] != "ok" for r in rows)
    rate = len(flown) / res["wall_s"] * 60.0 if flown and res["wall_s"] > 0 else math.nan
    print(f"campaign: {len(rows)} runs, {len(rows) - n_fail} ok, {n_fail} failed; flew {len(flown)} in "
          f"{res['wall_s']:.1f} s on {res['workers']} ({rate:.1f} flights/min)")
    for line in _summary_lines(rows):
        print("  " + line)
    for r in rows:
        if r["status"] != "ok":
            first = (r.get("error") or "").splitlines()[:1]
            print(f"  failed: run {r['run_index']} ({r['controller']}, params {r['params']}): {r['status']}: "
                  f"{first[0] if first else ''}")
    files = [str(res["csv"])] + ([str(res["parquet"])] if res["parquet"] else []) + [str(p) for p in res["figures"]]
    print("files: " + ", ".join(files))
    return 0 if n_fail == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
