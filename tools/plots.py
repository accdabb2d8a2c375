"""Figures of a flight (plotting apart from analysis): reference, true roll, augmented, aileron."""

from __future__ import annotations

import numpy as np

from tools.logs.columns import Flight
from tools.logs.metrics import control_arrays

__all__ = ["plot_flight"]


def plot_flight(flight: Flight, path: str, title: str = "") -> str:
    """Write a PNG of reference, true roll, augmented output and aileron against time; return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = control_arrays(flight)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(10, 6.5), height_ratios=(2, 1))
    if c:
        t = c["t_s"]
        ax1.plot(t, np.degrees(c["reference_rad"]), "k--", lw=1.2, label="reference")
        ax1.plot(t, np.degrees(c["roll_rad"]), "C0", lw=1.6, label="true roll (ATTITUDE)")
        aug = c.get("augmented_rad")
        if aug is not None and np.isfinite(aug).any():
            ax1.plot(t, np.degrees(aug), "C1", lw=1.2, alpha=0.9, label="augmented output (compensator's own signal)")
        ax2.plot(t, c["aileron_deg"], "C2", lw=1.2, label="aileron command")
    ax1.set_ylabel("roll [deg]")
    ax1.grid(True, alpha=0.3)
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
