"""``python -m tools chaos DIR``: the verdict on a chaos campaign (``make chaos``) flown into DIR.

A chaos campaign (``tools/campaign/chaos.toml``) flies short lockstep flights through random link
faults, RC failsafes and plant gain errors. This command reads every run of DIR back and checks
the three things such a campaign is for:

- every flight ended classified: the companion's own exit status names how it ended (completed,
  released and not back by the end, released by the envelope protection, never engaged, refused);
  a flight that had to be stopped (timeout) or died otherwise is *unclassified*;
- every recording reads back: complete, indexed, every message readable (no ``recover`` needed);
- no engaged flight went past the envelope: the largest true roll (ATTITUDE, as the controller saw
  it) over the ticks it was engaged is within the companion's envelope bank limit, as recorded in
  the flight's own summary.

It prints a table (markdown) of the outcomes per controller and the worst figures, writes it to
``DIR/chaos.md`` and a plot to ``DIR/chaos.png``, and exits 1 if any check failed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tools._outputs import add_overwrite, refusal

__all__ = ["OUTCOMES", "FlightCheck", "check_flight", "check_campaign", "markdown", "plot", "main"]

# companion exit status -> outcome (companion --help, "Exit status")
OUTCOMES: dict[int, str] = {
    0: "completed",
    3: "never engaged",
    4: "released by the envelope protection",
    5: "released, not flying at the end",
    6: "refused by the autopilot's parameters",
}
UNCLASSIFIED = "unclassified"


@dataclass
class FlightCheck:
    """One run of the campaign, read back."""

    run_index: int
    controller: str
    outcome: str
    readable: bool
    why_unreadable: str | None
    engaged_ticks: int
    max_engaged_roll_deg: float  # nan when never engaged
    envelope_bank_deg: float  # the companion's envelope bank limit in that flight (nan: unknown)
    lost_pct: float  # the companion's measured loss from the autopilot [%] (nan: nothing received)
    rejected: int  # frames the companion rejected (bad CRC and the like)
    link_loss: float  # configured, each direction
    link_corrupt: float
    gain_scale: float
    rc_lost_s: float
    breaches: list[str]  # the envelope checks that tripped (the flight's closing summary)

    @property
    def past_envelope(self) -> bool:
        return (self.engaged_ticks > 0 and math.isfinite(self.envelope_bank_deg)
                and not self.max_engaged_roll_deg <= self.envelope_bank_deg)


def _outcome(row: dict[str, Any]) -> str:
    if row.get("status") == "timeout":
        return UNCLASSIFIED
    code = row.get("companion_exit")
    return OUTCOMES.get(code, UNCLASSIFIED) if isinstance(code, int) else UNCLASSIFIED


def check_flight(row: dict[str, Any], out_dir: Path) -> FlightCheck:
    """Read run ``row``'s recording back: readable, engaged roll, envelope, link figures."""
    import numpy as np
    from mcap.reader import make_reader

    from protocol import topics
    from tools.logs.columns import read_flight
    from tools.logs.metrics import control_arrays, engagements

    path = out_dir / str(row.get("mcap") or "")
    readable, why = True, None
    max_roll, ticks, bank, lost, rejected = math.nan, 0, math.nan, math.nan, 0
    closing: dict[str, Any] = {}
    breaches: list[str] = []
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes:
                raise ValueError("no summary or no chunk index (a writer that did not finish)")
            for _s, ch, m in reader.iter_messages():  # every message, so a damaged chunk shows
                if ch.topic == topics.EVENTS:
                    ev = json.loads(m.data)
                    if ev.get("kind") == "summary":
                        closing = ev.get("data") or {}
        flight = read_flight(str(path), topic_filter=[topics.CONTROL, topics.EVENTS])
    except Exception as exc:  # any failure to read back is this check's finding, not a crash
        readable, why = False, f"{type(exc).__name__}: {exc}"
    else:
        c = control_arrays(flight)
        if c:
            roll = np.abs(np.degrees(c["roll_rad"].astype(float)))
            for e in engagements(flight, c):
                seg = roll[e.start:e.stop]
                seg = seg[np.isfinite(seg)]
                if seg.size:
                    ticks += int(seg.size)
                    max_roll = float(seg.max()) if math.isnan(max_roll) else max(max_roll, float(seg.max()))
        bank = float((closing.get("envelope") or {}).get("bank_deg", math.nan))
        q = closing.get("link_quality") or {}
        lost = float(q.get("lost_pct", math.nan)) if q.get("received") else math.nan
        rejected = int(q.get("rejected", 0))
        breaches = [str(b.get("check")) for b in (closing.get("envelope") or {}).get("breaches") or []]
    return FlightCheck(
        run_index=int(row.get("run_index", -1)), controller=str(row.get("controller")), outcome=_outcome(row),
        readable=readable, why_unreadable=why, engaged_ticks=ticks, max_engaged_roll_deg=max_roll,
        envelope_bank_deg=bank, lost_pct=lost, rejected=rejected,
        link_loss=float(row.get("link_loss") or 0.0), link_corrupt=float(row.get("link_corrupt") or 0.0),
        gain_scale=float(row.get("gain_scale") or 1.0), rc_lost_s=float(row.get("rc_lost_s") or 0.0),
        breaches=breaches,
    )


def check_campaign(out_dir: Path) -> list[FlightCheck]:
    """Every run in ``out_dir``'s journal, checked (in run order)."""
    from tools.campaign.results import Journal

    rows = sorted(Journal(out_dir).rows.values(), key=lambda r: r.get("run_index", 0))
    return [check_flight(r, out_dir) for r in rows]


def _fmt(x: float, spec: str = ".1f") -> str:
    return "-" if not math.isfinite(x) else format(x, spec)


def markdown(checks: list[FlightCheck]) -> str:
    """The campaign's tables: outcomes per controller, then the three checks and the link figures."""
    import numpy as np

    controllers = sorted({c.controller for c in checks})
    names = [*OUTCOMES.values(), UNCLASSIFIED]
    lines = ["| outcome | " + " | ".join(controllers) + " | all |", "|---|" + "---:|" * (len(controllers) + 1)]
    for name in names:
        per = [sum(c.outcome == name and c.controller == k for c in checks) for k in controllers]
        lines.append(f"| {name} | " + " | ".join(str(n) for n in per) + f" | {sum(per)} |")
    lines.append("| **flights** | " + " | ".join(str(sum(c.controller == k for c in checks)) for k in controllers)
                 + f" | **{len(checks)}** |")
    engaged = [c for c in checks if c.engaged_ticks]
    worst = max(engaged, key=lambda c: c.max_engaged_roll_deg, default=None)
    unreadable = [c for c in checks if not c.readable]
    past = [c for c in checks if c.past_envelope]
    unclassified = [c for c in checks if c.outcome == UNCLASSIFIED]
    lines += ["", "| check | result |", "|---|---|",
              f"| every flight ended classified | {'yes' if not unclassified else 'NO'}: "
              f"{len(checks) - len(unclassified)} of {len(checks)} |",
              f"| every recording reads back indexed | {'yes' if not unreadable else 'NO'}: "
              f"{len(checks) - len(unreadable)} of {len(checks)} |",
              f"| no engaged tick past the envelope | {'yes' if not past else 'NO'}: largest engaged roll "
              + (f"{worst.max_engaged_roll_deg:.1f} deg (run {worst.run_index}) against the envelope's "
                 f"{_fmt(worst.envelope_bank_deg, 'g')} deg |" if worst else "none engaged |")]
    measured = [c for c in checks if math.isfinite(c.lost_pct) and c.readable]
    if measured:
        by: dict[float, list[FlightCheck]] = {}
        for c in measured:
            by.setdefault(c.link_loss, []).append(c)
        # a corrupted frame is rejected, so it is also a gap in the sender's sequence numbers
        lines += ["", "| configured loss each way | flights | loss + corruption configured, median [%] "
                  "| companion's measured loss, median (min..max) [%] |", "|---:|---:|---:|---|"]
        for p in sorted(by):
            v = np.array([c.lost_pct for c in by[p]])
            w = np.array([100 * (c.link_loss + c.link_corrupt) for c in by[p]])
            lines.append(f"| {100 * p:g} % | {v.size} | {np.median(w):.1f} | {np.median(v):.1f} "
                         f"({v.min():.1f}..{v.max():.1f}) |")
    tripped = [c for c in checks if c.breaches]
    if tripped:
        lines += ["", "| envelope check that released | flights | of them with an RC failsafe flown |", "|---|---:|---:|"]
        for name, n in Counter(c.breaches[0] for c in tripped).most_common():
            rc = sum(c.breaches[0] == name and c.rc_lost_s > 0 for c in tripped)
            lines.append(f"| {name} | {n} | {rc} |")
    corrupt = [c for c in checks if c.link_corrupt > 0 and c.readable]
    if corrupt:
        lines.append(f"\ncorrupted frames: {sum(c.rejected for c in corrupt)} rejected by the companion over the "
                     f"{len(corrupt)} flights with corruption on; {sum(c.rejected for c in checks if c.link_corrupt == 0)}"
                     " over the others")
    return "\n".join(lines)


def plot(checks: list[FlightCheck], path: Path) -> Path:
    """Engaged |roll| max against configured loss by outcome; measured against configured loss."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rng = np.random.default_rng(0)  # horizontal jitter only, to separate equal loss settings
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.6))
    names = [*OUTCOMES.values(), UNCLASSIFIED]
    for name in names:
        sel = [c for c in checks if c.outcome == name and c.engaged_ticks]
        if sel:
            x = np.array([100 * c.link_loss for c in sel]) + rng.uniform(-0.8, 0.8, len(sel))
            a.scatter(x, [c.max_engaged_roll_deg for c in sel], s=14, label=f"{name} ({len(sel)})", alpha=0.8)
    banks = {c.envelope_bank_deg for c in checks if math.isfinite(c.envelope_bank_deg)}
    for bk in banks:
        a.axhline(bk, color="r", lw=1, ls="--", label=f"envelope bank limit {bk:g} deg")
    a.set_xlabel("configured loss each way [%] (jittered)")
    a.set_ylabel("largest true |roll| while engaged [deg]")
    a.set_title(f"{len(checks)} chaos flights: engaged roll by outcome")
    a.legend(fontsize=7, loc="lower right")
    ok = [c for c in checks if math.isfinite(c.lost_pct)]
    x = np.array([100 * c.link_loss for c in ok]) + rng.uniform(-0.8, 0.8, len(ok))
    b.scatter(x, [c.lost_pct for c in ok], s=12, alpha=0.7)
    lim = max([0.0, *(100 * c.link_loss for c in ok)]) + 3
    b.plot([0, lim], [0, lim], "k--", lw=1, label="measured = configured")
    b.set_xlabel("configured loss each way [%] (jittered)")
    b.set_ylabel("companion's measured loss from the autopilot [%]")
    b.set_title("link quality as the companion reports it")
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools chaos", description=__doc__.splitlines()[0],
                                epilog="Exit status: 0 every check passed, 1 a check failed, 2 bad input.")
    p.add_argument("dir", metavar="DIR", help="the campaign directory (python -m tools campaign "
                   "tools/campaign/chaos.toml --out DIR)")
    p.add_argument("--no-plot", action="store_true", help="write no DIR/chaos.png")
    p.add_argument("--json", action="store_true", help="print every flight's check as JSON")
    add_overwrite(p)
    a = p.parse_args(argv)
    out_dir = Path(a.dir)
    if not (out_dir / "results.jsonl").is_file():
        p.error(f"DIR: {a.dir!r} holds no campaign (no results.jsonl)")
    outputs = [out_dir / "chaos.md"] + ([] if a.no_plot else [out_dir / "chaos.png"])
    if (refused := refusal("DIR", outputs, a.overwrite)) is not None:
        p.error(refused)
    checks = check_campaign(out_dir)
    if not checks:
        p.error(f"DIR: {a.dir!r} has no finished runs")
    text = markdown(checks)
    (out_dir / "chaos.md").write_text(text + "\n")
    if not a.no_plot:
        plot(checks, out_dir / "chaos.png")
    if a.json:
        print(json.dumps([vars(c) | {"past_envelope": c.past_envelope} for c in checks], indent=1))
    else:
        print(text)
        print("files: " + ", ".join(str(o) for o in outputs))
    counts = Counter(c.outcome for c in checks)
    bad = counts[UNCLASSIFIED] + sum(not c.readable for c in checks) + sum(c.past_envelope for c in checks)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
