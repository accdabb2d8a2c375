"""``python -m tools <command> ...``: one entry point, each command a module with ``main(argv) -> int``."""

from __future__ import annotations

import importlib
import sys

__all__ = ["COMMANDS", "main"]

# command -> (module, one-line help). Modules are imported only when their command runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "sitl": ("tools.sitl", "fly the bundled plant with the companion, record MCAP, plot, summarise"),
    "design": ("tools.report.cli", "reproduce and extend the thesis's design math"),
    "analyze": ("tools.logs.analyze", "analyse a recorded flight (MCAP)"),
    "replay": ("tools.logs.replay", "replay a recorded flight offline or to a live endpoint"),
    "tlog": ("tools.logs.tlog", "convert between MCAP and MAVProxy/QGC tlog"),
    "recover": ("tools.logs.recover", "rewrite a crashed MCAP file as a valid indexed one"),
    "bench": ("tools.bench", "benchmarks: codec, controller step, recorder, lockstep speed"),
    "bench-plan": ("tools.bench_plan", "the plan controller leg by leg on the wire, and its solver timed"),
    "identify": ("tools.identify.cli", "fit a roll model (model file) to a recorded flight's aileron and roll"),
    "jsbsim": ("tools.jsbsim_check", "trim and pitch/power-hold figures of the JSBSim aircraft"),
    "campaign": ("tools.campaign.cli", "fly a grid / Monte-Carlo campaign of SITL flights on a pool or a Dask cluster"),
    "chaos": ("tools.chaos", "check a chaos campaign: every flight classified, recordings readable, envelope kept"),
    "soak": ("tools.soak", "long realtime flight: deadlines, period error, memory growth, log size"),
    "layout": ("tools.layout", "the Foxglove layout of a flight, and a picture of its panels from a recording"),
}


def _usage() -> str:
    lines = ["usage: python -m tools <command> [options]", "", "commands:"]
    for name, (_mod, text) in COMMANDS.items():
        lines.append(f"  {name:<9} {text}")
    lines.append("")
    lines.append("Run 'python -m tools <command> --help' for a command's options.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(COMMANDS[name][0])
    except ModuleNotFoundError as exc:
        print(f"command {name!r} is not available in this build ({exc})", file=sys.stderr)
        return 2
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
