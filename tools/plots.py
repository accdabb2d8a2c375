"""Figures of a flight (plotting apart from analysis), and the helpers every figure of the tools uses.

Every saved figure has labelled axes with units and, where an axes draws more than one thing, a
legend that says what each is; :func:`finish_legend` marks curves that the axes limits leave off
the picture instead of listing them as if they were shown.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from tools.logs.columns import Flight
from tools.logs.metrics import control_arrays, engagement_breaks, engagements

__all__ = ["plot_flight", "draw_roll", "draw_limits", "finish_legend", "mark_engagements", "mark_legs"]


def _visible(line: Any) -> bool:
    """Whether any finite point of ``line`` falls inside its axes (in display coordinates, so
    axhline/axvline, drawn partly in axes coordinates, are judged as drawn)."""
    x = np.asarray(line.get_xdata(), float)
    y = np.asarray(line.get_ydata(), float)
    if x.size == 0 or y.size == 0:
        return False
    x, y = np.broadcast_arrays(x, y)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return False
    ax = line.axes
    ax.get_xlim(), ax.get_ylim()  # bring the view limits up to date (autoscaling)
    d = line.get_transform().transform(np.column_stack([x[ok], y[ok]]))
    bb = ax.bbox
    tol = 0.5  # [px]: a line on the frame is shown
    inside = (d[:, 0] >= bb.x0 - tol) & (d[:, 0] <= bb.x1 + tol) & (d[:, 1] >= bb.y0 - tol) & (d[:, 1] <= bb.y1 + tol)
    return bool(inside.any())


def finish_legend(ax: Any, **kw: Any) -> None:
    """A legend on ``ax`` in which every curve the axes limits leave off the picture says so.

    The limits must be set first. A labelled line with no point inside the axes limits keeps its
    entry, marked "(off scale)", so the reader knows it exists but is not drawn.
    """
    for line in ax.get_lines():
        lab = line.get_label()
        if lab and not lab.startswith("_") and not lab.endswith("(off scale)") and not _visible(line):
            line.set_label(f"{lab} (off scale)")
    kw.setdefault("fontsize", 8)
    ax.legend(**kw)


def draw_limits(ax: Any, limit: float, label: str, *, color: str = "r") -> None:
    """Dashed lines at +-``limit`` on ``ax``, labelled once (``label`` says which limit and its value)."""
    ax.axhline(limit, color=color, lw=0.9, ls="--", label=label)
    ax.axhline(-limit, color=color, lw=0.9, ls="--")


def mark_engagements(ax: Any, starts_s: Iterable[float]) -> None:
    """A vertical line at each re-engagement (the companion was released before it), labelled once."""
    for i, t in enumerate(starts_s):
        ax.axvline(t, color="C3", lw=1.2, ls="-.", alpha=0.8,
                   label="released, then re-engaged (line broken: not flown by us)" if i == 0 else None)


def _leg_tag(leg: dict[str, Any]) -> str:
    """A leg's label on a figure: its number and size, then its settling or verdict, and its ratio."""
    m = leg.get("true_roll") or {}
    head = f"{leg['index'] + 1}: {leg['size_deg']:+.3g} deg"
    if m.get("verdict") == "tracked" and m.get("settling_time_s") is not None:
        body = f"ts {m['settling_time_s']:.1f} s, U {leg.get('undershoot_pct') or 0.0:.2g} %"
        lim = leg.get("limit") or {}
        x = lim.get("x_the_limit")
        xt = lim.get("x_the_least_time")
        if isinstance(x, float) and math.isfinite(x):
            body += f"\n{x:.2f} x the limit"
        elif isinstance(xt, float) and math.isfinite(xt):
            body += f"\n{xt:.2f} x least time"
    else:
        body = str(m.get("verdict", ""))
    return f"{head}\n{body}"


def mark_legs(ax: Any, legs: list[dict[str, Any]]) -> None:
    """A vertical line at each change of the reference, labelled with the leg's figures (``tools.logs.legs``)."""
    for i, leg in enumerate(legs):
        t = float(leg["t_change_s"])
        ax.axvline(t, color="0.45", lw=0.8, ls=":", label="change of the reference (a leg; its figures beside)"
                   if i == 0 else None)
        ax.annotate(_leg_tag(leg), xy=(t, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -3),
                    textcoords="offset points", va="top", ha="left", fontsize=7, color="0.2",
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.75", "alpha": 0.85})


def draw_roll(
    ax: Any,
    t: np.ndarray,
    reference_deg: np.ndarray | None = None,
    roll_deg: np.ndarray | None = None,
    augmented_deg: np.ndarray | None = None,
) -> None:
    """Reference, true roll and (where finite) augmented output on ``ax``, labelled as such [deg]."""
    if reference_deg is not None:
        ax.plot(t, reference_deg, "k--", lw=1.2, label="reference")
    if roll_deg is not None:
        ax.plot(t, roll_deg, "C0", lw=1.6, label="true roll (ATTITUDE)")
    if augmented_deg is not None and np.isfinite(augmented_deg).any():
        ax.plot(t, augmented_deg, "C1", lw=1.2, alpha=0.9, label="augmented output (the compensator's own signal)")
    ax.set_ylabel("roll [deg]")
    ax.grid(True, alpha=0.3)


def plot_flight(flight: Flight, path: str, title: str = "", legs: list[dict[str, Any]] | None = None) -> str:
    """Write a PNG of reference, true roll, augmented output and aileron (with its limit) against time.

    Engagements are drawn apart: the lines break where the companion was released. ``legs``
    (:func:`tools.logs.legs.flight_legs`) are marked where the reference changes, each with its
    own figures. Returns ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = control_arrays(flight)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(10, 6.5), height_ratios=(2, 1))
    limit_rad = flight.config.get("aileron_limit_rad")
    if c:
        engs = engagements(flight, c)
        b = engagement_breaks(c, engs, ("t_s", "reference_rad", "roll_rad", "augmented_rad", "aileron_deg", "saturated"))
        t = b["t_s"]
        aug = b.get("augmented_rad")
        draw_roll(ax1, t, np.degrees(b["reference_rad"]), np.degrees(b["roll_rad"]),
                  np.degrees(aug) if aug is not None else None)
        ail = b["aileron_deg"]
        ax2.plot(t, ail, "C2", lw=1.2, label="aileron command")
        sat = np.nan_to_num(b.get("saturated", np.zeros_like(t))).astype(bool)
        if sat.any():
            ax2.plot(t[sat], ail[sat], "r.", ms=2, label="saturated (at the limit)")
        starts = [float(c["t_s"][e.start]) for e in engs[1:]]
        mark_engagements(ax1, starts)
        mark_engagements(ax2, starts)
        if legs:
            mark_legs(ax1, legs)
    if limit_rad:
        draw_limits(ax2, math.degrees(limit_rad), f"aileron limit +-{math.degrees(limit_rad):.1f} deg")
        ax2.set_ylim(-1.15 * math.degrees(limit_rad), 1.15 * math.degrees(limit_rad))
    finish_legend(ax1, loc="best", fontsize=9)
    ax2.set_ylabel("aileron [deg]")
    ax2.set_xlabel("loop time since engage [s]")
    ax2.grid(True, alpha=0.3)
    finish_legend(ax2, loc="best", fontsize=9)
    if title:
        ax1.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
