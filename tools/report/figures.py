"""PNG figures of the design steps (plotting apart from the computation: each takes a StepResult's series)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tools.plots import finish_legend

from ._result import StepResult

__all__ = ["render", "FIGURES"]

Figure = tuple[str, str]
"""(file name, caption)."""


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    _plt().close(fig)
    return name


def _model(r: StepResult, out: Path) -> list[Figure]:
    plt = _plt()
    s = r.series
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for k, y in s["steps"].items():
        (ax[0] if k.endswith("rudder") else ax[1]).plot(s["t"], y, label=k)
    for a, title in zip(ax, ("rudder step (Figure 2.3.1)", "aileron step (Figure 2.3.2)"), strict=True):
        a.set_title(title)
        a.set_xlabel("time [s]")
        a.set_ylabel("rate [deg/s per deg]")
        a.grid(True, alpha=0.3)
        finish_legend(a)
    f1 = _save(fig, out, "model_transfer_functions.png")
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(s["g_poles"].real, s["g_poles"].imag, "x", ms=10, label="poles of G")
    ax[0].plot(s["g_zeros"].real, s["g_zeros"].imag, "o", mfc="none", ms=10, label="zeros of G")
    ax[0].plot(s["cl_poles"].real, s["cl_poles"].imag, "s", mfc="none", ms=8, label="poles of G/(1+G)")
    ax[0].axvline(0, color="k", lw=0.8)
    ax[0].set_xlabel("Re [rad/s]")
    ax[0].set_ylabel("Im [rad/s]")
    ax[0].set_title("G(s): two RHP zeros; closed without a controller: two RHP poles")
    ax[0].grid(True, alpha=0.3)
    finish_legend(ax[0])
    ax[1].plot(s["t_cl"], s["cl_step"])
    ax[1].set_title("step of G/(1+G): unstable (Figure 2.3.6)")
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("roll rate / aileron step [-]")
    ax[1].grid(True, alpha=0.3)
    f2 = _save(fig, out, "model_poles_zeros.png")
    return [(f1, "Step responses of the four transfer functions of eq. 2.3.5-2.3.8, computed from the state space "
                 "(thesis Figures 2.3.1-2.3.2)."),
            (f2, "Poles and zeros of the roll loop G(s) and of G/(1+G); the unity-feedback loop without a controller "
                 "is unstable (thesis Figures 2.3.4, 2.3.6-2.3.7).")]


def _pi(r: StepResult, out: Path) -> list[Figure]:
    import control as ct

    plt = _plt()
    s = r.series
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(s["t"], s["plant_step"] / 6.374, "k:", lw=1, label="plant G (scaled by 1/G(0))")
    for name, y in s["steps"].items():
        if "thesis" in name:  # drawn over ours (they nearly coincide), dashed with markers, so both show
            ax.plot(s["t"], y, color="k", ls="--", lw=1.4, marker="o", ms=3.5, mfc="none", markevery=40, zorder=5,
                    label=name)
        else:
            ax.plot(s["t"], y, lw=1.6, label=name)
    ax.axhline(1.0, color="k", lw=0.6, label="reference")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("roll / reference [-]")
    ax.set_title("Closed-loop step: P, PI (thesis and ours), PID (Figures 3.2.2-3.2.3)")
    ax.grid(True, alpha=0.3)
    finish_legend(ax)
    f1 = _save(fig, out, "pi_step.png")
    loop = s["loop"]
    w = np.geomspace(1e-3, 1e2, 4000)
    h = np.asarray(loop(1j * w), dtype=complex).ravel()
    ks = np.geomspace(0.05, 5.0, 300)
    poles = np.array([ct.feedback(k * loop, 1).poles() for k in ks])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    ax[0].plot(h.real, h.imag, "C0", label="C G(jw), w > 0")
    ax[0].plot(h.real, -h.imag, "C0--", lw=0.8, label="w < 0")
    ax[0].plot([-1], [0], "r+", ms=12, label="-1 (critical point)")
    ax[0].set_xlim(-3, 2)
    ax[0].set_ylim(-3, 3)
    ax[0].set_xlabel("Re C G(jw) [-]")
    ax[0].set_ylabel("Im C G(jw) [-]")
    ax[0].set_title("Nyquist of the PI loop (Figure 3.2.4): -1 not encircled")
    ax[0].grid(True, alpha=0.3)
    finish_legend(ax[0])
    for j in range(poles.shape[1]):
        ax[1].plot(poles[:, j].real, poles[:, j].imag, ".", ms=2, color="C1",
                   label="closed-loop poles, k = 0.05..5" if j == 0 else None)
    p1 = ct.feedback(loop, 1).poles()
    ax[1].plot(p1.real, p1.imag, "kx", ms=9, label="k = 1 (the thesis PI)")
    ax[1].axvline(0, color="k", lw=0.8)
    ax[1].set_xlim(-3, 1)
    ax[1].set_title("closed-loop poles of k C G, k = 0.05..5 (Figure 3.2.5)")
    ax[1].set_xlabel("Re [rad/s]")
    ax[1].set_ylabel("Im [rad/s]")
    ax[1].grid(True, alpha=0.3)
    finish_legend(ax[1])
    f2 = _save(fig, out, "pi_nyquist_locus.png")
    return [(f1, "Step responses of the thesis PI, our auto-tuned PI (on top of it), our P (steady-state error) and "
                 "our PID (thesis Figures 3.2.2-3.2.3)."),
            (f2, "Nyquist plot of the PI loop and the locus of the closed-loop poles as the loop gain is scaled "
                 "(thesis Figures 3.2.4-3.2.5): it goes unstable at k = 2.33, the gain margin.")]


def _ffc(r: StepResult, out: Path) -> list[Figure]:
    plt = _plt()
    s = r.series
    figs = []
    fig, ax = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    cmap = plt.get_cmap("viridis")
    for i, (L, y) in enumerate(s["sweep_aug"].items()):
        c = cmap(i / max(1, len(s["sweep_aug"]) - 1))
        ax[0].plot(s["sweep_t"], y, color=c, lw=1, label=f"L = {L:g}" if i % 4 == 0 else None)
        ax[1].semilogy(s["sweep_t"], np.maximum(np.abs(s["sweep_true"][L]), 1e-6), color=c, lw=1,
                       label=f"L = {L:g}" if i % 4 == 0 else None)
    ax[0].set_title("augmented output y + L G1 v, L = 1..100 step 5 (Figure 4.4.5): tracks")
    ax[1].set_title("TRUE roll of the same loops: |y| settles at G2(0)/(L + G2(0)), 0.155 .. 0.0018")
    ax[1].set_xlabel("time [s]")
    ax[0].set_ylabel("augmented output / reference [-]")
    ax[1].set_ylabel("|TRUE roll| / reference [-]")
    for a in ax:
        a.grid(True, alpha=0.3)
        finish_legend(a, fontsize=7, ncol=3, title="every 5th curve labelled", title_fontsize=7)
    figs.append((_save(fig, out, "ffc_L_sweep_step.png"),
                 "Step responses for L = 1..100 (step 5): the augmented output the thesis plotted (top, Figure "
                 "4.4.5) and the aircraft's true roll angle of the same loops (bottom, log scale)."))
    fig, ax = plt.subplots(figsize=(9, 4))
    for i, (L, y) in enumerate(s["sweep_sine"].items()):
        ax.plot(s["sweep_sine_t"], y, color=cmap(i / max(1, len(s["sweep_sine"]) - 1)), lw=0.8,
                label=f"L = {L:g}" if i % 4 == 0 else None)
    ax.plot(s["sweep_sine_t"], np.sin(s["sweep_sine_t"]), "k--", lw=1, label="reference sin(t)")
    ax.set_xlim(0, 30)
    ax.set_title("augmented output, sine reference, L = 1..100 (Figure 4.4.6)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("augmented output / reference amplitude [-]")
    ax.grid(True, alpha=0.3)
    finish_legend(ax, fontsize=7, ncol=3)
    figs.append((_save(fig, out, "ffc_L_sweep_sine.png"),
                 "Sine responses of the augmented output for L = 1..100 (thesis Figure 4.4.6)."))
    refs = s["refs"]
    fig, ax = plt.subplots(len(refs), 1, figsize=(10, 2.6 * len(refs)))
    for a, (name, d) in zip(ax, refs.items(), strict=True):
        a.plot(d["t"], d["r"], "k--", lw=1.2, label="reference")
        a.plot(d["t"], d["augmented L=1"], "C4", lw=0.9, alpha=0.8, label="augmented, L = 1")
        a.plot(d["t"], d["augmented L=100"], "C1", lw=1.4, label="augmented, L = 100")
        a.plot(d["t"], d["true roll L=100"], "C3", lw=1.6, label="TRUE roll, L = 100")
        a.plot(d["t"], d["PI"], "C0", lw=1, alpha=0.8, label="PI (true roll)")
        a.set_title(f"{name} reference")
        a.set_xlabel("time [s]")
        a.set_ylabel("roll / reference peak [-]")
        a.grid(True, alpha=0.3)
        finish_legend(a, fontsize=7, ncol=5)
    figs.append((_save(fig, out, "ffc_references.png"),
                 "Step, sine, square, ramp and complex (ramp + sine + hold) references (thesis Figures 4.4.3-4.4.10: "
                 "L = 1 for the step and sine of 4.4.3-4.4.4, L = 100 for the rest): the augmented output follows, "
                 "the aircraft's true roll stays near zero; the PI's true roll for comparison."))
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    for L, h in s["nyquist"].items():
        ax[0].plot(h.real, h.imag, lw=1, label=f"L = {L:g}")
    ax[0].plot([-1], [0], "r+", ms=14, mew=2, label="-1 (critical point)")
    ax[0].set_xlim(-4, 12)
    ax[0].set_ylim(-8, 8)
    ax[0].set_xlabel("Re C G1 (G2 + L) (jw) [-]")
    ax[0].set_ylabel("Im C G1 (G2 + L) (jw) [-]")
    ax[0].set_title("Nyquist of C G1 (G2 + L) near -1 (Figure 4.4.11)")
    ax[0].grid(True, alpha=0.3)
    finish_legend(ax[0])
    Ls = np.array(list(s["locus"]))
    sc = None
    for L, p in s["locus"].items():
        sc = ax[1].scatter(p.real, p.imag, c=np.full(p.size, np.log10(L)), cmap="viridis", s=6, vmin=0, vmax=2,
                           label="closed-loop poles" if sc is None else None)
    ax[1].axvline(0, color="k", lw=0.8, label="imaginary axis (stability limit)")
    ax[1].set_xlim(-11, 0.5)
    ax[1].set_title(f"closed-loop poles as L goes {Ls.min():g}..{Ls.max():g} (Figure 4.4.12)")
    ax[1].set_xlabel("Re [rad/s]")
    ax[1].set_ylabel("Im [rad/s]")
    ax[1].grid(True, alpha=0.3)
    finish_legend(ax[1])
    if sc is not None:
        fig.colorbar(sc, ax=ax[1], label="log10 L [-]")
    figs.append((_save(fig, out, "ffc_nyquist_locus.png"),
                 "Nyquist plot of the thesis's open loop C G1 (G2 + L) for L = 1, 10, 50, 100, and the closed-loop "
                 "poles as L sweeps 1..100 (thesis Figures 4.4.11-4.4.12): the open loop stays far from -1 (it is "
                 "improper, |C G1 (G2 + L)| grows without bound), the closed loop is stable throughout."))
    return figs


def _compensator(r: StepResult, out: Path) -> list[Figure]:
    plt = _plt()
    s = r.series
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for name, y in s["true"].items():
        ax.plot(s["t"], y, lw=1.6, label=f"{name}: TRUE roll")
    for name, y in s["aug"].items():
        ax.plot(s["t"], y, lw=0.9, ls="--", label=f"{name}: augmented output")
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlim(0, 80)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("roll / reference [-]")
    ax.set_title("Every controller on the TRUE roll (solid) and its augmented output (dashed)")
    ax.grid(True, alpha=0.3)
    finish_legend(ax)
    return [(_save(fig, out, "compensator_true_roll.png"),
             "Unit-step responses of the true roll for pi, the thesis's FFC, pi-ffc and pi-ffc-2dof, with the "
             "augmented outputs dashed: only the zero-DC-gain compensators track on the true roll.")]


def _robustness(r: StepResult, out: Path) -> list[Figure]:
    plt = _plt()
    hist = r.series["hist"]
    fig, ax = plt.subplots(len(hist), 1, figsize=(9, 1.9 * len(hist)), sharex=False)
    for a, (name, d) in zip(np.atleast_1d(ax), hist.items(), strict=True):
        a.hist(d["max_real"], bins=80, color="C0", alpha=0.8, label=f"Monte-Carlo samples ({len(d['max_real'])})")
        for j, v in enumerate(d["vertex_max_real"]):
            a.axvline(v, color="C3", lw=0.3, alpha=0.5,
                      label=f"box vertices ({len(d['vertex_max_real'])})" if j == 0 else None)
        a.axvline(0.0, color="k", lw=1, label="0: stability limit")
        a.set_title(name, fontsize=9)
        a.set_xlabel("rightmost closed-loop pole, Re [rad/s]", fontsize=8)
        a.set_ylabel("samples per bin [count]", fontsize=8)
        a.tick_params(labelsize=8)
        finish_legend(a, fontsize=7, loc="upper center")
    return [(_save(fig, out, "robustness_histograms.png"),
             "Monte-Carlo distribution of the rightmost closed-loop pole for each box (10,000 samples each), with "
             "the box's vertices in red: every sample and vertex is stable; the worst cases sit at vertices.")]


def _noise(r: StepResult, out: Path) -> list[Figure]:
    plt = _plt()
    s = r.series
    fig, ax = plt.subplots(2, 2, figsize=(11, 6.5))
    for a, key in zip(ax[0], ("thesis_step", "thesis_complex"), strict=True):
        d = s["thesis"][key]
        a.plot(d["t"], d["r"], "k--", lw=1, label="reference")
        a.plot(d["t"], d["clean"], "C1", lw=1.4, label="augmented, no N")
        a.plot(d["t"], d["noise"], "C2", lw=0.8, ls=":", label="augmented, N in the open loop")
        a.set_title(f"thesis wiring, {key.split('_')[1]} (Figures 4.6.1-4.6.2)", fontsize=9)
        a.set_xlabel("time [s]")
        a.set_ylabel("roll / reference peak [-]")
        a.grid(True, alpha=0.3)
        finish_legend(a, fontsize=7)
    for name, c in s["curves"].items():
        ax[1][0].plot(s["t"], c["disturbance"], label=name)
        ax[1][1].plot(s["t"], c["total"], label=name)
    ax[1][0].plot(s["t"], s["d"], "k--", lw=1, label="d = N(s)/s")
    ax[1][0].set_title("TRUE roll response to an output disturbance d", fontsize=9)
    ax[1][1].set_title("TRUE roll: unit step plus the disturbance", fontsize=9)
    for a in ax[1]:
        a.set_xlim(0, 60)
        a.set_xlabel("time [s]")
        a.set_ylabel("TRUE roll / reference [-]")
        a.grid(True, alpha=0.3)
        finish_legend(a, fontsize=7)
    return [(_save(fig, out, "noise.png"),
             "Section 4.6's N(s) = 0.5/(s + 4): as the thesis wired it (added to the open loop; top) and as a "
             "disturbance at the output (bottom): integral action on the true error rejects it, the thesis's FFC "
             "does not.")]


def _frontier(r: StepResult, out: Path) -> list[Figure]:
    plt = _plt()
    s = r.series
    fr = s["front"]
    z = s["z"]
    fig, ax = plt.subplots(figsize=(10, 6.5))
    ev = fr.evaluated
    ax.scatter(ev.settling_time_s, ev.undershoot_pct, s=2, c="0.8", label="feasible designs evaluated")
    ts = np.linspace(5.0, 60.0, 400)
    ax.plot(ts, 100 * 0.98 / np.expm1(z * ts), "k-", lw=2, label=f"bound 0.98/(exp({z:.4f} ts) - 1)")
    marks = {"pi": "C0", "pi-ffc": "C1", "pi+prefilter": "C2", "pi-ffc+prefilter": "C3"}
    for name, f in fr.fronts.items():
        o = np.argsort(f.settling_time_s)
        ax.step(f.settling_time_s[o], f.undershoot_pct[o], where="post", color=marks.get(name, "C4"), lw=1.4,
                label=f"front: {name}")
    for p in s["points"]:
        if np.isfinite(p["settling_s"]):
            ax.plot(p["settling_s"], p["undershoot_pct"], "o", ms=9, mfc="none", mew=2,
                    label=f"{p['controller']} (default)")
    ax.axvline(18.14, color="C0", lw=0.6, ls=":")
    ax.axhline(35.86, color="C0", lw=0.6, ls=":")
    ax.fill_between([0, 18.14], 0, 35.86, color="C2", alpha=0.07, label="better than the thesis PI on both")
    ax.set_xlim(5, 60)
    ax.set_ylim(0, 80)
    ax.set_xlabel("TRUE roll 2 % settling time [s]")
    ax.set_ylabel("TRUE roll undershoot [%]")
    ax.set_title("Settling against undershoot: the RHP-zero bound, the fronts, the controllers")
    ax.grid(True, alpha=0.3)
    finish_legend(ax, fontsize=7, loc="upper right")
    f1 = _save(fig, out, "frontier.png")
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for name, y in s["responses"].items():
        if name == "pi":  # the thesis PI, dashed with markers on top, so a curve under it still shows
            ax.plot(s["t"], y, color="k", ls="--", lw=1.4, marker="o", ms=3.5, mfc="none", markevery=25, zorder=5,
                    label="pi (the thesis PI)")
        elif name != "pi-ffc-thesis":
            ax.plot(s["t"], y, lw=1.6, label=name)
    ax.axhline(1.0, color="k", lw=0.6, label="reference")
    ax.axhspan(0.98, 1.02, color="0.9", label="2 % band")
    ax.set_xlim(0, 50)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("TRUE roll / reference [-]")
    ax.set_title("TRUE roll step: thesis PI, pi-ffc, and the frontier design pi-ffc-2dof")
    ax.grid(True, alpha=0.3)
    finish_legend(ax, fontsize=8)
    f2 = _save(fig, out, "frontier_responses.png")
    return [(f1, "True-roll settling time against undershoot: the lower bound from the RHP zero at 0.2497 rad/s "
                 "(black), every feasible design the search evaluated (grey), each structure's Pareto front, and "
                 "the companion's controllers with their default parameters; the shaded box beats the thesis PI on "
                 "both counts."),
            (f2, "True-roll unit-step responses of the thesis PI, pi-ffc and the frontier design pi-ffc-2dof (2 % "
                 "band shaded).")]


def _limit(r: StepResult, out: Path) -> list[Figure]:
    from .step_limit import render as render_limit

    return render_limit(r, out)


FIGURES: dict[str, Callable[[StepResult, Path], list[Figure]]] = {
    "model": _model, "pi": _pi, "ffc": _ffc, "compensator": _compensator, "robustness": _robustness,
    "noise": _noise, "frontier": _frontier, "limit": _limit,
}
"""Step name -> figure writer."""


def render(result: StepResult, out_dir: str | Path) -> list[Figure]:
    """Write a step's PNGs into ``out_dir``; return (file name, caption) pairs."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if result.series.get("model_file"):
        from .plantfile import file_figures

        return file_figures(result, out, _plt(), _save)
    return FIGURES[result.step](result, out)
