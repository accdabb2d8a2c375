"""Step ``noise``: section 4.6's N(s) = 0.5/(s+4), as the thesis wired it and as a disturbance at the output."""

from __future__ import annotations

import time
from typing import Any

import control as ct
import numpy as np

from companion.controller import ControllerSpec, closed_form
from companion.references import ReferenceKind
from companion.registry import LINEAR_KINDS
from tools.design.ffc import THESIS_FFC, ffc_loop, ffc_split
from tools.design.models import noise_tf, roll_tf
from tools.design.pi import THESIS_PI, pi_tf

from ._kinds import kind_true_roll
from ._result import Options, Progress, Row, StepResult
from .step_ffc import reference_signal

__all__ = ["run"]


def run(opts: Options, progress: Progress) -> StepResult:
    """Compute the step (see the module docstring)."""
    t0 = time.perf_counter()
    res = StepResult("noise", "Noise (section 4.6): N(s) = 0.5/(s + 4)")
    g = roll_tf("thesis-roll")
    n = noise_tf()
    split = ffc_split(g)
    L = THESIS_FFC["L"]
    open_loop = pi_tf(THESIS_PI) * split.g1 * (split.g2 + L)
    clean = ffc_loop(pi_tf(THESIS_PI), split, L)
    wired = ct.feedback(open_loop + n, 1)  # Appendix A: G_tot13 = G_tot12 + G_noise
    series = {}
    for ref_kind, t_end in ((ReferenceKind.STEP, 150.0), (ReferenceKind.COMPLEX, 300.0)):
        t = np.linspace(0.0, t_end, int(t_end * 20) + 1)
        r = reference_signal(ref_kind, t)
        y0 = ct.forced_response(clean, T=t, U=r).outputs.ravel()
        y1 = ct.forced_response(wired, T=t, U=r).outputs.ravel()
        res.rows.append(Row(f"thesis wiring, {ref_kind.value} reference: max |y_noise - y| (augmented)",
                            float(np.max(np.abs(y1 - y0))), None, "of the peak", "Figures 4.6.1-4.6.2",
                            "the thesis saw 'similar performance'"))
        series[f"thesis_{ref_kind.value}"] = {"t": t, "r": r, "clean": y0, "noise": y1}
    # As a disturbance: d = N applied to a unit step, added to the measured roll at t = 0.
    t = np.linspace(0.0, 150.0, 3001)
    d = ct.step_response(n, T=t).outputs.ravel()
    dist: list[dict[str, Any]] = []
    curves = {}
    for kind in LINEAR_KINDS:  # ff-2dof: its figures on the wire (README)
        outs, den = closed_form(ControllerSpec(kind))
        k = ct.tf(outs["u"], den)
        s_out = ct.feedback(1, k * g)  # d -> measured roll (output sensitivity)
        yd = ct.forced_response(s_out, T=t, U=d).outputs.ravel()
        ys = ct.step_response(kind_true_roll(kind), T=t).outputs.ravel()
        total = ys + yd
        out = np.nonzero(np.abs(total - 1.0) > 0.02)[0]
        dist.append({"controller": kind.value, "disturbance_peak": float(np.max(np.abs(yd))),
                     "disturbance_final": float(yd[-1]),
                     "step_plus_disturbance_settling_s": float(t[out[-1] + 1]) if out.size and out[-1] + 1 < t.size
                     else (0.0 if not out.size else float("inf")),
                     "step_plus_disturbance_undershoot_pct": float(max(0.0, -total.min()) * 100)})
        curves[kind.value] = {"disturbance": yd, "step": ys, "total": total}
    res.tables["output_disturbance"] = dist
    for row in dist:
        res.rows.append(Row(f"output disturbance N/s, {row['controller']}: residual at 150 s", row["disturbance_final"],
                            None, "of the step", "ours", "integral action removes it" if abs(row["disturbance_final"]) < 1e-3
                            else "not rejected: no integrator on the true error"))
    res.notes += [
        "Appendix A adds G_noise to the OPEN loop (G_tot13 = G_tot12 + G_noise, then feedback): that is a second "
        "path from the error to the output, not a disturbance; it changes the loop itself. Its effect on the "
        "augmented output is shown as the thesis plotted it.",
        "As a disturbance it belongs at the output: d(t) = N applied to a unit step (0.125 of the step in steady "
        "state) added to the measured roll. Controllers with integral action on the true error (pi, pi-ffc, "
        "pi-ffc-2dof) remove it; the thesis's FFC, whose integrator is cancelled, barely reacts to it "
        "(its loop gain on the true roll is tiny).",
    ]
    res.series.update(thesis=series, t=t, d=d, curves=curves)
    res.seconds = time.perf_counter() - t0
    progress(f"noise: done in {res.seconds:.1f} s")
    return res
