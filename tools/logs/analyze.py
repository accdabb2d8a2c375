"""``python -m tools analyze FLIGHT.mcap``: the command line over :mod:`tools.logs.analysis` (compute),
:mod:`tools.logs.markdown` (the summary) and :mod:`tools.logs._figures` (the PNGs).

:func:`analyze_flight` here returns the JSON form of the report and the figure series as mappings;
the typed report is :func:`tools.logs.analysis.analyze_flight`'s.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

from tools._outputs import add_overwrite, refusal
from tools.logs import analysis
from tools.logs._progress import Progress, ProgressFn
from tools.logs.analysis import IMPORT_METADATA, PERIOD_ERROR_BINS_US
from tools.logs.errors import DamagedFileError, LogInputError
from tools.logs.legs import Plant
from tools.logs.markdown import format_markdown
from tools.logs.metrics import timing_summary

__all__ = [
    "PERIOD_ERROR_BINS_US",
    "REPORT_FILES",
    "IMPORT_METADATA",
    "analyze_flight",
    "analyze_columns",
    "timing_report",
    "format_markdown",
    "write_report",
    "build_parser",
    "main",
]

# what write_report may put in --out: a directory holding any of them holds a previous report
REPORT_FILES = ("roll.png", "aileron.png", "timing.png", "analysis.json", "summary.md")

timing_report = timing_summary  # the report's loop timing: the one timing summary of the log tools


def analyze_columns(flight: Any, plant: Plant | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The JSON form of the report of a flight already in columns, and the figure series."""
    a = analysis.analyze_columns(flight, plant)
    return a.report.to_dict(), a.series.to_dict()


def analyze_flight(path: str, progress: ProgressFn | None = None,
                   plant: Plant | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read and analyse ``path``: the JSON form of the report and the figure series (``plant``: the
    plant flown, for the legs' limits; None: not known, no limit quoted).

    Raises
    ------
    LogInputError
        Not a readable MCAP file.
    DamagedFileError
        The file was not finished (no summary) or a chunk is corrupt: run ``recover`` first.
    """
    a = analysis.analyze_flight(path, progress, plant)
    return a.report.to_dict(), a.series.to_dict()


def write_report(report: dict[str, Any], series: dict[str, Any], out_dir: str) -> list[str]:
    """Write roll.png, aileron.png, timing.png, analysis.json and summary.md into ``out_dir``; return the paths."""
    from tools.logs import _figures

    os.makedirs(out_dir, exist_ok=True)
    figs: list[str] = []
    cfg = report.get("config") or {}
    title = f"{cfg.get('controller', '?')} on {cfg.get('model', '?')}" if cfg else os.path.basename(report["file"]["path"])
    bounds = series.get("_bounds", [])
    if "t_s" in series:
        figs.append(_figures.plot_roll(os.path.join(out_dir, "roll.png"), series, bounds, title))
        if "aileron_deg" in series:
            figs.append(_figures.plot_aileron(os.path.join(out_dir, "aileron.png"), series,
                                              (report.get("aileron") or {}).get("limit_deg"), bounds, title))
        elif "aileron_pwm" in series:
            s2 = {"t_s": series["aileron_pwm_t_s"], "aileron_pwm": series["aileron_pwm"], "t_label": series.get("t_label", ""),
                  "pwm_label": "aileron PWM sent (RC_CHANNELS_OVERRIDE)"}
            figs.append(_figures.plot_aileron(os.path.join(out_dir, "aileron.png"), s2, None, [], title))
    if series.get("_timing_us"):
        p = _figures.plot_timing(os.path.join(out_dir, "timing.png"), series["_timing_us"], title)
        if p:
            figs.append(p)
    jpath = os.path.join(out_dir, "analysis.json")
    with open(jpath, "w") as fh:
        json.dump(report, fh, indent=2, allow_nan=False)
    mpath = os.path.join(out_dir, "summary.md")
    with open(mpath, "w") as fh:
        fh.write(format_markdown(report, figs))
    return [*figs, jpath, mpath]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools analyze",
        description="Analyse a recorded flight (MCAP from the companion, or a tlog imported with 'tools tlog import'). "
        "Per reference segment (split where the reference changes shape or level): step info of the TRUE roll "
        "angle (ATTITUDE) and, where the controller has one, of its augmented output; tracking error RMS/max; "
        "aileron use and saturation time. Then loop timing (period error histogram, p50/p99/max, missed "
        "deadlines, sense-to-send latency), message rates, sequence-number losses per link (sysid, compid) "
        "from the raw frames, and rejected or malformed input. Prints a Markdown summary (or JSON with --json).",
        epilog="A file whose writer was killed has no index: analyze refuses it; run 'python -m tools recover "
        "CRASHED.mcap FIXED.mcap' first. Exit status: 0 done, 2 unreadable or damaged input.",
    )
    p.add_argument("flight", metavar="FLIGHT.mcap", help="the recorded flight")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="also write roll.png, aileron.png, timing.png, analysis.json and summary.md into DIR")
    p.add_argument("--plant", metavar="MODEL", default=None,
                   help="the plant that was flown (thesis-roll, f16-lateral, a PATH.toml model file, jsbsim:c172p): "
                   "each leg (change of the reference) is put beside the limit on it ('x the limit'). The recording "
                   "names only the controller's design model, so without --plant no limit is quoted")
    p.add_argument("--plant-gain", type=float, default=1.0, metavar="K",
                   help="with --plant: the plant's gain was K times its model's (plantsim --gain-scale; default 1)")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    add_overwrite(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import math

    if not (math.isfinite(args.plant_gain) and args.plant_gain > 0):
        print(f"analyze: error: --plant-gain: must be a number > 0, got {args.plant_gain:g}", file=sys.stderr)
        return 2
    if args.plant_gain != 1.0 and args.plant is None:
        print("analyze: error: --plant-gain: needs --plant (the model whose gain it scales)", file=sys.stderr)
        return 2
    plant = Plant(args.plant, args.plant_gain) if args.plant else None
    if plant is not None:
        from tools.logs.legs import plant_problem

        why = plant_problem(plant)
        if why:
            print(f"analyze: error: --plant: {why}", file=sys.stderr)
            return 2
    if args.out and os.path.exists(args.out) and not os.path.isdir(args.out):
        print(f"analyze: error: --out {args.out}: is a file, not a directory", file=sys.stderr)
        return 2
    if args.out and (refused := refusal("--out", [os.path.join(args.out, n) for n in REPORT_FILES],
                                        args.overwrite)) is not None:
        print(f"analyze: error: {refused} (a previous report?)", file=sys.stderr)
        return 2
    prog = None if args.quiet else Progress("analyze: reading")
    try:
        report, series = analyze_flight(args.flight, progress=prog, plant=plant)
    except (LogInputError, DamagedFileError) as exc:
        if prog is not None:
            prog.close()
        print(f"analyze: error: {exc}", file=sys.stderr)
        return 2
    if prog is not None:
        prog.close()
    files: list[str] = []
    if args.out:
        try:
            files = write_report(report, series, args.out)
        except OSError as exc:
            print(f"analyze: error: --out {args.out}: {exc.strerror or exc}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(format_markdown(report, [p for p in files if p.endswith(".png")]))
        if files:
            print("files: " + ", ".join(files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
