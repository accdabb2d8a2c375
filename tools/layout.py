"""``python -m tools layout``: the Foxglove layout of a flight's view, and a picture of its panels from a recording.

The layout (``docs/foxglove/rollpilot-layout.json``, written by ``--write``) is built here from
:data:`PANELS`, one list of (Foxglove message path, label) per panel; ``--picture FLIGHT.mcap``
draws the same panels from a recording with matplotlib by evaluating the same paths, so the
README's picture shows what the layout shows. It is labelled as drawn by matplotlib, not a
Foxglove screenshot.

The file is Foxglove's layout export format (``configById``, ``layout``, ``globalVariables``,
``userNodes``, ``playbackConfig``), the one its "Import from file" reads. It is written here by
hand rather than with ``foxglove.layouts``: that module writes a newer format (``version``,
``content``) for the SDK's notebook viewer, and the tests then need no foxglove-sdk.

Paths are Foxglove message paths (FoxQL): ``topic.field.sub``, an optional ``{field==value}``
filter after the topic, and trailing ``.@degrees`` / ``.@negative`` / ``.@abs``. Topic names are
the recording's (``companion/control``, ``mavlink/rx/ATTITUDE``), live and in a file alike.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from protocol import topics
from tools._outputs import refusal

__all__ = ["LAYOUT_PATH", "PANELS", "Panel", "Series", "layout", "layout_text", "evaluate", "picture", "main"]

LAYOUT_PATH = os.path.join("docs", "foxglove", "rollpilot-layout.json")
"""Where the layout ships, relative to the repository."""

_C = topics.CONTROL
_ATT = topics.rx_topic("ATTITUDE")
_HB = topics.rx_topic("HEARTBEAT")


@dataclass(frozen=True)
class Series:
    path: str
    label: str


@dataclass(frozen=True)
class Panel:
    kind: str  # Foxglove panel type: Plot, StateTransitions, RawMessages
    key: str  # its id in the layout: "<kind>!<key>"
    title: str
    series: tuple[Series, ...]
    y_label: str = ""


PANELS: tuple[Panel, ...] = (
    Panel("Plot", "roll", "Roll: true (ATTITUDE) against reference and prediction [deg]", (
        Series(f"{_ATT}.roll.@degrees", "true roll (ATTITUDE)"),
        Series(f"{_C}.reference_rad.@degrees", "reference"),
        Series(f"{_C}.terms.y_ff.@degrees", "prediction y_ff (ff-2dof)"),
        Series(f"{_C}.augmented_rad.@degrees", "augmented y + compensator (pi-ffc)"),
    ), "deg"),
    Panel("Plot", "aileron", "Aileron against its limits [deg]", (
        Series(f"{_C}.aileron_deg", "aileron command"),
        Series(f"{_C}.aileron_unsat_rad.@degrees", "before the limit"),
        Series(f"{_C}.aileron_limit_deg", "+limit"),
        Series(f"{_C}.aileron_limit_deg.@negative", "-limit"),
    ), "deg"),
    Panel("Plot", "envelope", "Envelope checks: each value over its limit (1 releases the aileron)", (
        Series(f"{_C}.envelope.bank", "bank"),
        Series(f"{_C}.envelope.roll_rate", "roll rate"),
        Series(f"{_C}.envelope.wrong_way", "wrong way (time)"),
        Series(f"{_C}.envelope.wrong_way_excursion", "wrong-way excursion"),
        Series(f"{_C}.envelope.saturation", "saturation (time)"),
        Series(f"{_C}.envelope.servo", "servo mismatch (time)"),
    ), "fraction of limit"),
    Panel("Plot", "timing", "Loop timing [ns]: tick start against its deadline, ATTITUDE-to-override latency", (
        Series(f"{_C}.period_error_ns", "period error"),
        Series(f"{_C}.latency_ns", "latency"),
    ), "ns"),
    Panel("StateTransitions", "mode", "Mode: the companion's, the autopilot's (custom_mode)", (
        Series(f"{_C}.mode", "companion"),
        Series(f"{_HB}{{type==1}}.custom_mode", "autopilot"),
        Series(f"{_C}.missed_deadlines", "missed deadlines (count)"),
    )),
    Panel("RawMessages", "events", "Events", (Series(topics.EVENTS, "events"),)),
)
"""The panels, top to bottom (the RawMessages panel sits beside the mode panel)."""


def _panel_config(p: Panel) -> dict[str, Any]:
    if p.kind == "Plot":
        return {
            "paths": [{"value": s.path, "label": s.label, "enabled": True, "timestampMethod": "receiveTime"}
                      for s in p.series],
            "foxglovePanelTitle": p.title,
            "showLegend": True, "legendDisplay": "left", "showPlotValuesInLegend": True,
            "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": True,
            "xAxisVal": "timestamp", "followingViewWidth": 30, "sidebarDimension": 200,
            "yAxisLabel": p.y_label,
        }
    if p.kind == "StateTransitions":
        return {"paths": [{"value": s.path, "label": s.label, "timestampMethod": "receiveTime"} for s in p.series],
                "foxglovePanelTitle": p.title, "isSynced": True, "showPoints": False}
    return {"topicPath": p.series[0].path, "foxglovePanelTitle": p.title, "diffEnabled": False,
            "diffMethod": "custom", "diffTopicPath": "", "showFullMessageForDiff": False, "expansion": "all"}


def _pid(p: Panel) -> str:
    return f"{p.kind}!{p.key}"


def layout() -> dict[str, Any]:
    """The layout as Foxglove exports one: plots stacked, the events beside the mode."""
    ids = [_pid(p) for p in PANELS]
    by = dict(zip((p.key for p in PANELS), ids, strict=True))
    bottom: Any = {"first": by["mode"], "second": by["events"], "direction": "row", "splitPercentage": 60}
    tree: Any = bottom
    for key, pct in (("timing", 100 / 3), ("envelope", 100 / 4), ("aileron", 100 / 5), ("roll", 100 / 6)):
        tree = {"first": by[key], "second": tree, "direction": "column", "splitPercentage": round(pct * 1.3, 1)}
    return {
        "configById": {_pid(p): _panel_config(p) for p in PANELS},
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": tree,
    }


def layout_text() -> str:
    return json.dumps(layout(), indent=2) + "\n"


# -- evaluating paths on a recording (for the picture) ------------------------------------------------
_PATH = re.compile(r"^(?P<topic>[A-Za-z0-9_/-]+)(?:\{(?P<ff>[A-Za-z0-9_]+)(?P<op>==|!=)(?P<fv>[^}]+)\})?(?P<rest>(?:\.[A-Za-z0-9_@]+)*)$")
_FUNCS: dict[str, Callable[[float], float]] = {"degrees": math.degrees, "negative": lambda v: -v, "abs": abs}


def _parse(path: str) -> tuple[str, tuple[str, str, str] | None, list[str], list[str]]:
    m = _PATH.match(path)
    if m is None:
        raise ValueError(f"not a message path this evaluator reads: {path!r}")
    parts = [s for s in m["rest"].split(".") if s]
    fields = [s for s in parts if not s.startswith("@")]
    funcs = [s[1:] for s in parts if s.startswith("@")]
    for f in funcs:
        if f not in _FUNCS:
            raise ValueError(f"{path!r}: function @{f} is not one the picture knows")
    filt = (m["ff"], m["op"], m["fv"]) if m["ff"] else None
    return m["topic"], filt, fields, funcs


def evaluate(path: str, messages: dict[str, list[tuple[int, dict[str, Any]]]]) -> tuple[list[int], list[Any]]:
    """The (log times [ns], values) a Foxglove panel would plot for ``path`` from decoded ``messages``
    (topic -> [(log time, message)]); messages without the field are left out, as Foxglove does."""
    topic, filt, fields, funcs = _parse(path)
    ts: list[int] = []
    vs: list[Any] = []
    for lt, msg in messages.get(topic, []):
        if filt is not None:
            have = str(msg.get(filt[0]))
            if (have == filt[2]) != (filt[1] == "=="):
                continue
        v: Any = msg
        for f in fields:
            v = v.get(f) if isinstance(v, dict) else None
        if v is None or isinstance(v, (dict, list)):
            continue
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            for fn in funcs:
                v = _FUNCS[fn](v)
        ts.append(lt)
        vs.append(v)
    return ts, vs


def _read(path: str) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    from mcap.reader import make_reader

    from tools.logs.errors import LogInputError

    wanted = {_parse(s.path)[0] for p in PANELS for s in p.series}
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {t: [] for t in wanted}
    try:
        with open(path, "rb") as f:
            for _sc, ch, m in make_reader(f).iter_messages(topics=sorted(wanted)):
                out[ch.topic].append((m.log_time, json.loads(m.data)))
    except OSError as exc:
        raise LogInputError(f"{path}: cannot read ({exc.strerror})") from exc
    except Exception as exc:  # mcap raises its own errors for a damaged or foreign file
        raise LogInputError(f"{path}: not a readable MCAP recording ({type(exc).__name__}: {exc}); "
                            f"'python -m tools recover' rewrites a crashed one") from exc
    return out


def picture(flight: str, out: str, *, title: str | None = None) -> str:
    """Draw :data:`PANELS` from the recording ``flight`` into the image ``out`` (matplotlib)."""
    import matplotlib  # optional extra 'plot': only the picture needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    msgs = _read(flight)
    t0 = min((v[0][0] for v in msgs.values() if v), default=0)
    plots = [p for p in PANELS if p.kind != "RawMessages"]
    fig, axes = plt.subplots(len(plots) + 1, 1, figsize=(11, 2.3 * (len(plots) + 1)), sharex=True,
                             gridspec_kw={"height_ratios": [3] * len(plots) + [1.6]})
    for ax, p in zip(axes, plots, strict=False):
        ax.set_title(p.title, fontsize=9, loc="left")
        if p.kind == "Plot":
            for s in p.series:
                ts, vs = evaluate(s.path, msgs)
                if ts:
                    ax.plot([(t - t0) / 1e9 for t in ts], vs, lw=1, label=s.label,
                            ls="--" if "limit" in s.label else "-")
            ax.set_ylabel(p.y_label, fontsize=8)
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        else:  # state transitions: one row per series, a colour per state
            for row, s in enumerate(p.series):
                ts, vs = evaluate(s.path, msgs)
                states = list(dict.fromkeys(str(v) for v in vs))
                for i in range(len(ts)):
                    end = ts[i + 1] if i + 1 < len(ts) else ts[i]
                    if i and vs[i] == vs[i - 1] and i + 1 < len(ts):
                        continue
                    j = i
                    while j + 1 < len(ts) and vs[j + 1] == vs[i]:
                        j += 1
                    end = ts[j + 1] if j + 1 < len(ts) else ts[j]
                    k = states.index(str(vs[i]))
                    ax.barh(row, (end - ts[i]) / 1e9, left=(ts[i] - t0) / 1e9, height=0.6,
                            color=f"C{k % 10}", edgecolor="none")
                    ax.text((ts[i] - t0) / 1e9, row, f" {vs[i]}", va="center", fontsize=7)
            ax.set_yticks(range(len(p.series)), [s.label for s in p.series], fontsize=8)
            ax.invert_yaxis()
    ev = axes[-1]
    ev.set_title("Events (companion/events)", fontsize=9, loc="left")
    ev.set_yticks([])
    for k, (lt, e) in enumerate(msgs.get(topics.EVENTS, [])):
        x = (lt - t0) / 1e9
        ev.axvline(x, color="0.6", lw=0.8)
        ev.text(x, (k % 4) * 0.25 + 0.05, f" {e.get('kind')}: {str(e.get('text'))[:60]}", fontsize=6.5, va="bottom")
    ev.set_ylim(0, 1.1)
    ev.set_xlabel("time since the first message [s] (log time)")
    fig.suptitle(title or f"The panels of docs/foxglove/rollpilot-layout.json, drawn with matplotlib from "
                 f"{os.path.basename(flight)} (not a Foxglove screenshot)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# -- command line -------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools layout",
        description="The Foxglove layout of a flight (roll against reference and prediction, aileron against its\n"
        "limits, the envelope's checks, loop timing, the mode, the events) and a picture of its panels.\n\n"
        "  --write [PATH]        write the layout (default docs/foxglove/rollpilot-layout.json)\n"
        "  --check [PATH]        exit 1 if the shipped layout differs from the one built here\n"
        "  --picture FLIGHT.mcap OUT.png\n"
        "                        draw the same panels from a recording (matplotlib; not a Foxglove screenshot)\n\n"
        "In Foxglove: Layouts > Import from file > rollpilot-layout.json; then open a recording, or\n"
        "Open connection > Foxglove WebSocket > ws://127.0.0.1:PORT for 'companion --live PORT' or\n"
        "'python -m tools replay FLIGHT.mcap --live PORT'.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit status: 0 done, 1 --check found a difference, 2 bad input.",
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", nargs="?", const=LAYOUT_PATH, metavar="PATH")
    g.add_argument("--check", nargs="?", const=LAYOUT_PATH, metavar="PATH")
    g.add_argument("--picture", nargs=2, metavar=("FLIGHT.mcap", "OUT.png"))
    p.add_argument("--overwrite", action="store_true",
                   help="let --picture or --write PATH replace an existing file (--write regenerates the shipped "
                   "layout without it)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.write:
        overwrite = args.overwrite or os.path.abspath(args.write) == os.path.abspath(LAYOUT_PATH)
        if (refused := refusal("--write", [args.write], overwrite)) is not None:
            print(f"layout: error: {refused}", file=sys.stderr)
            return 2
        os.makedirs(os.path.dirname(args.write) or ".", exist_ok=True)
        with open(args.write, "w", encoding="utf-8") as f:
            f.write(layout_text())
        print(f"layout: wrote {args.write} ({len(PANELS)} panels)")
        return 0
    if args.check:
        try:
            with open(args.check, encoding="utf-8") as f:
                shipped = f.read()
        except OSError as exc:
            print(f"layout: error: --check: cannot read {args.check!r}: {exc.strerror}", file=sys.stderr)
            return 2
        if shipped != layout_text():
            print(f"layout: {args.check} differs from the layout built by tools/layout.py; "
                  "run 'python -m tools layout --write'", file=sys.stderr)
            return 1
        print(f"layout: {args.check} is up to date")
        return 0
    from tools.logs.errors import LogInputError

    flight, out = args.picture
    if (refused := refusal("--picture OUT.png", [out], args.overwrite)) is not None:
        print(f"layout: error: {refused}", file=sys.stderr)
        return 2
    try:
        picture(flight, out)
    except LogInputError as exc:
        print(f"layout: error: --picture: {exc}", file=sys.stderr)
        return 2
    print(f"layout: drew {out} from {flight}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
