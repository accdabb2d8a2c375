"""PNG figures of an analysed flight (plotting apart from analysis): roll, aileron, loop timing."""

from __future__ import annotations

import os
from typing import Any, cast

import numpy as np

from tools.logs.metrics import percentiles
from tools.plots import draw_limits, draw_roll, finish_legend, mark_engagements, mark_legs

__all__ = ["plot_roll", "plot_aileron", "plot_timing"]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _segment_lines(ax: Any, bounds_s: list[float]) -> None:
    for i, t in enumerate(bounds_s):
        ax.axvline(t, color="0.6", lw=0.8, ls=":", label="reference segment boundary" if i == 0 else None)


def plot_roll(path: str, series: dict[str, np.ndarray], bounds_s: list[float], title: str = "") -> str:
    """Reference, true roll (ATTITUDE) and augmented output [deg] against time [s]; return ``path``.

    ``series`` holds ``t_s`` and any of ``reference_deg``, ``roll_deg``, ``augmented_deg``.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4.5))
    draw_roll(ax, series["t_s"], series.get("reference_deg"), series.get("roll_deg"), series.get("augmented_deg"))
    legs = cast("list[dict[str, Any]]", series.get("_legs", []))
    if legs:
        mark_legs(ax, legs)  # the legs' own lines stand for the segment boundaries they start
        bounds_s = [b for b in bounds_s if all(abs(b - g["t_change_s"]) > 1e-6 for g in legs)]
    _segment_lines(ax, bounds_s)
    mark_engagements(ax, series.get("_engaged_at", []))
    ax.set_xlabel(series.get("t_label", "loop time since engage [s]"))
    finish_legend(ax, loc="best", fontsize=9)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_aileron(path: str, series: dict[str, np.ndarray], limit_deg: float | None, bounds_s: list[float], title: str = "") -> str:
    """Aileron command [deg] (or PWM [us] when only that is known) against time, saturation marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 3.5))
    t = series["t_s"]
    if "aileron_deg" in series:
        ax.plot(t, series["aileron_deg"], "C2", lw=1.2, label="aileron command")
        sat = series.get("saturated")
        if sat is not None and sat.any():
            ax.plot(t[sat], series["aileron_deg"][sat], "r.", ms=2, label="saturated")
        if limit_deg:
            draw_limits(ax, limit_deg, f"aileron limit +-{limit_deg:.1f} deg")
            ax.set_ylim(-1.15 * limit_deg, 1.15 * limit_deg)
        ax.set_ylabel("aileron [deg]")
    elif "aileron_pwm" in series:
        ax.plot(t, series["aileron_pwm"], "C2", lw=1.2, label=series.get("pwm_label", "aileron PWM"))
        ax.set_ylabel("PWM [us]")
    _segment_lines(ax, bounds_s)
    mark_engagements(ax, series.get("_engaged_at", []))
    ax.set_xlabel(series.get("t_label", "loop time since engage [s]"))
    ax.grid(True, alpha=0.3)
    finish_legend(ax, loc="best", fontsize=9)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_timing(path: str, samples_us: dict[str, np.ndarray], title: str = "") -> str | None:
    """Histograms [us] of the loop's timing figures (period error, sense-to-send latency, ...)."""
    items = [(k, v[np.isfinite(v)]) for k, v in samples_us.items() if v is not None and np.isfinite(v).any()]
    if not items:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(items), figsize=(5 * len(items), 3.5), squeeze=False)
    for ax, (name, v) in zip(axes[0], items, strict=True):
        hi = percentiles(v, (99.9,))["p99.9"] if v.size > 10 else float(v.max())
        lo = float(v.min())
        lo = min(lo, 0.0) if lo < 0.5 * hi else 0.9 * lo
        bins = np.linspace(lo, max(hi, lo + 1.0), 60)
        counts, _, _ = ax.hist(np.clip(v, lo, bins[-1]), bins=bins, color="C0")
        pc = percentiles(v, (50.0, 99.0, 99.9))
        for q, ls in ((50, "-"), (99, "--")):
            ax.axvline(pc[f"p{q}"], color="k", lw=0.8, ls=ls, label=f"p{q} {pc[f'p{q}']:.0f} us")
        if float(v.max()) > bins[-1]:
            ax.axvline(bins[-1], color="r", lw=0.8, ls=":",
                       label=f"{int(np.sum(v > bins[-1]))} above {bins[-1]:.0f} us in the last bin (max {v.max():.0f} us)")
        ax.set_xlabel(f"{name} [us]")
        ax.set_ylabel("ticks per bin [count]")
        if counts.max() > 50 * max(1.0, np.median(counts[counts > 0])):
            ax.set_yscale("log")
        ax.xaxis.set_major_locator(plt.MaxNLocator(6))
        ax.grid(True, alpha=0.3)
        finish_legend(ax, fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
