"""A campaign's summary figures (PNG): settling against undershoot per run, and each figure's spread
per grid value. Plotting only: the numbers come from the results rows."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

__all__ = ["plot_campaign", "FIGURES"]

# figure column -> axis label with its unit (all of the TRUE roll, what ATTITUDE says)
FIGURES: dict[str, str] = {
    "rise_s": "true-roll rise time (10-90 %) [s]",
    "settling_s": "true-roll 2 % settling time [s]",
    "overshoot_pct": "true-roll overshoot [%]",
    "undershoot_pct": "true-roll undershoot [%]",
    "final": "true-roll final value [fraction of step]",
    "aileron_peak_deg": "aileron peak |deflection| [deg]",
    "aileron_saturated_s": "aileron time at its limit [s]",
    "track_rms_deg": "RMS tracking error, reference - true roll [deg]",
}


def _num(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def _label(key: str, v: Any) -> str:
    if key == "params":
        return v if isinstance(v, str) else str(v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def plot_campaign(rows: list[dict[str, Any]], out_dir: Path, varied: list[str]) -> list[Path]:
    """Write ``settling_vs_undershoot.png`` and ``spread_<key>.png`` per varied key; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    paths: list[Path] = []
    ok = [r for r in rows if r.get("status") == "ok"]
    failed = len(rows) - len(ok)
    step = [r for r in ok if r.get("reference") == "step"]
    if step:
        settled = [r for r in step if r.get("verdict") == "tracked"]
        unsettled = len(step) - len(settled)
        fig, ax = plt.subplots(figsize=(7.5, 5.5))
        controllers = sorted({r["controller"] for r in step})
        shown = 0
        for i, c in enumerate(controllers):
            pts = [(_num(r["settling_s"]), _num(r["undershoot_pct"])) for r in settled if r["controller"] == c]
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.scatter(xs, ys, s=16, alpha=0.7, color=f"C{i}", label=f"{c} ({len(pts)})")
                shown += 1
        ax.set_xlabel(FIGURES["settling_s"])
        ax.set_ylabel(FIGURES["undershoot_pct"])
        note = []
        if unsettled:  # by verdict: a run still moving at the end is no steady-state error
            counts: dict[str, int] = {}
            for r in step:
                if r.get("verdict") != "tracked":
                    counts[str(r.get("verdict") or "no verdict")] = counts.get(str(r.get("verdict") or "no verdict"), 0) + 1
            note.append(f"{unsettled} step runs did not track the step (not shown: "
                        + ", ".join(f"{n} {v}" for v, n in sorted(counts.items())) + ")")
        if failed:
            note.append(f"{failed} runs failed")
        ax.set_title("Each tracked run's true-roll step: settling against undershoot" + ("\n" + "; ".join(note) if note else ""),
                     fontsize=10)
        ax.grid(True, alpha=0.3)
        if shown:
            ax.legend(title="controller (runs)", fontsize=8)
        fig.tight_layout()
        p = out_dir / "settling_vs_undershoot.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    for key in varied:
        values = []
        for r in ok:
            v = r.get(key)
            if v not in values:
                values.append(v)
        if len(values) < 2 or len(values) > 40:
            continue  # one value has no spread; a continuous sampled key has too many for boxes
        figs = [k for k in FIGURES if any(math.isfinite(_num(r.get(k))) for r in ok)]
        if not figs:
            continue
        ncol = 2
        nrow = math.ceil(len(figs) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(11, 2.8 * nrow), squeeze=False)
        # beside each other per controller (when the controller varies too), so a spread is one
        # controller's, not the gap between controllers
        groups = sorted({r["controller"] for r in ok}) if key != "controller" else [None]
        width = 0.8 / len(groups)
        for ax, fk in zip(axes.flat, figs, strict=False):
            for g, ctl in enumerate(groups):
                data = [[x for x in (_num(r.get(fk)) for r in ok if r.get(key) == v and ctl in (None, r["controller"]))
                         if math.isfinite(x)] for v in values]
                pos = [i for i, d in enumerate(data) if d]
                if not pos:
                    continue
                off = (g - (len(groups) - 1) / 2) * width
                colour = "k" if ctl is None else f"C{g}"
                bp = ax.boxplot([data[i] for i in pos], positions=[i + off for i in pos], widths=width * 0.85,
                                showfliers=True, manage_ticks=False)
                for part in ("boxes", "whiskers", "caps", "medians"):
                    for line in bp[part]:
                        line.set_color(colour)
                for line in bp["fliers"]:
                    line.set_markeredgecolor(colour)
            ax.set_xticks(range(len(values)))
            ax.set_xticklabels([_label(key, v) for v in values], rotation=30 if len(values) > 5 else 0, fontsize=8)
            ax.set_ylabel(FIGURES[fk], fontsize=8)
            ax.set_xlabel(key)
            ax.grid(True, alpha=0.3)
        for ax in list(axes.flat)[len(figs):]:
            ax.set_visible(False)
        fig.suptitle(f"Spread of each figure per {key} ({len(ok)} runs)", fontsize=11)
        fig.tight_layout(rect=(0, 0, 1, 0.97 if len(groups) == 1 else 0.95))
        if len(groups) > 1:
            from matplotlib.lines import Line2D

            fig.legend(handles=[Line2D([], [], color=f"C{g}", label=c) for g, c in enumerate(groups)],
                       loc="upper center", bbox_to_anchor=(0.5, 0.975), ncol=len(groups), fontsize=8,
                       title="controller", title_fontsize=8, frameon=False)
        p = out_dir / f"spread_{key}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths
