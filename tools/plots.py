"""Figures of a flight (plotting apart from analysis): reference, true roll, augmented, aileron."""

from __future__ import annotations

import numpy as np

from tools.logs.columns import Flight
from tools.logs.metrics import control_arrays

__all__ = ["plot_flight", "draw_roll"]


def draw_roll(ax, t, reference_deg=None, roll_deg=None, augmented_deg=None) -> None:
    """Reference, true roll and (where finite) augmented output on ``ax``, labelled as such [deg]."""
    if reference_deg is not None:
        ax.plot(t, reference_deg, "k--", lw=1.2, label="reference")
    if roll_deg is not None:
        ax.plot(t, roll_deg, "C0", lw=1.6, label="true roll (ATTITUDE)")
    if augmented_deg is not None and np.isfinite(augmented_deg).any():
        ax.plot(t, augmented_deg, "C1", lw=1.2, alpha=0.9, label="augmented output (the compensator's own signal)")
    ax.set_ylabel("roll [deg]")
    ax.grid(True, alpha=0.3)


def plot_flight(flight: Flight, path: str, title: str = "") -> str:
    """Write a PNG of reference, true roll, augmented output and aileron against time; return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = control_arrays(flight)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(10, 6.5), height_ratios=(2, 1))
    if c:
        t = c["t_s"]
        aug = c.get("augmented_rad")
        draw_roll(ax1, t, np.degrees(c["reference_rad"]), np.degrees(c["roll_rad"]),
                  np.degrees(aug) if aug is not None else None)
        ax2.plot(t, c["aileron_deg"], "C2", lw=1.2, label="aileron command")
    ax1.legend(loc="best", fontsize=9)
    ax2.set_ylabel("aileron [deg]")
    ax2.set_xlabel("time since engage [s]")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="best", fontsize=9)
    if title:
        ax1.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
