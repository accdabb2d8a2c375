"""Step ``robustness``: section 4.5 done right (Monte-Carlo, vertices, worst case) and every controller's margins."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import control as ct
import numpy as np

from companion.controller import ControllerKind, ControllerSpec, closed_form
from tools.design import robustness as rb
from tools.design.analysis import loop_margins
from tools.design.ffc import ffc_controller_tfs, ffc_split
from tools.design.models import noise_tf, roll_tf
from tools.design.pi import THESIS_PI, pi_tf, tune_pi
from tools.design.pid import tune_p, tune_pid

from ._result import Options, Progress, Row, StepResult

__all__ = ["run", "appendix_b_as_printed"]


def appendix_b_as_printed(kp: float = THESIS_PI.kp, ki: float = THESIS_PI.ki) -> ct.TransferFunction:
    """Appendix B's ``G_total`` at the nominal values, typed as printed.

    ``G2_s`` has ``(s - 2.085*s)`` (a zero at the origin, gain -1.085) for ``(s - 2.085)``,
    ``b2 = 8``, G1's ``(s + 2.208)``, and ``G_noise`` added to the open loop before
    ``feedback``; ``robstab`` was then called on ``G_total.nominal``.
    """
    s = ct.tf("s")
    c = ct.tf([kp, ki], [1.0, 0.0])
    g1 = 1.202 * (s + 2.208) * (s + 5.0) * (s + 1.0) / (s**2 + 0.7859 * s + 4.199)
    g2 = (s - 2.085 * s) * (s - 0.2499) / ((s + 0.06798) * (s + 0.6971) * (s + 6.0) * (s + 8.0))
    return ct.feedback(c * g1 * (g2 + 100.0) + noise_tf(), 1)


def _ffc_loop_pc(g: ct.TransferFunction, p: np.ndarray) -> ct.TransferFunction:
    s = ffc_split(g, (p[0], p[1]), (p[2], p[3]))
    return ffc_controller_tfs(pi_tf(THESIS_PI), s, p[4])[0] * g


def _box_rows(name: str, box: rb.ParameterBox, char: rb.CharacteristicFn, loop_of: Callable[..., Any], opts: Options,
              progress: Progress) -> tuple[list[Row], dict]:
    n_sub = 50 if opts.quick else 200
    mc = rb.monte_carlo(char, box, n=opts.samples, seed=opts.seed)
    vx = rb.vertex_check(char, box)
    t1 = time.perf_counter()
    ref_v = rb.max_real_pole_python_control([loop_of(v) for v in vx.vertices])
    t_vert = time.perf_counter() - t1
    sub = mc.samples[:n_sub]
    t1 = time.perf_counter()
    ref_s = rb.max_real_pole_python_control([loop_of(x) for x in sub])
    per_pc = (time.perf_counter() - t1) / n_sub
    per_vec = mc.seconds / mc.samples.shape[0]
    init = np.vstack([mc.worst_params, vx.vertices[vx.worst_index]])
    wc = rb.worst_case(char, box, seed=opts.seed, init=init, maxiter=30 if opts.quick else 60)
    factor, at = (None, None) if opts.quick else rb.stability_margin_factor(char, box, seed=opts.seed)
    progress(f"robustness: {name}: {mc.samples.shape[0]} samples in {mc.seconds * 1e3:.0f} ms, "
             f"{per_pc / per_vec:.0f}x faster than python-control per sample")
    where = ", ".join(f"{n}={v:+.2f}" for n, v in zip(box.names, box.normalised(mc.worst_params), strict=True))
    where_wc = ", ".join(f"{n}={v:+.2f}" for n, v in zip(box.names, box.normalised(wc.params), strict=True))
    rows = [
        Row(f"{name}: Monte-Carlo samples", mc.samples.shape[0], None, "", "vectorised (stacked companion matrices)"),
        Row(f"{name}: fraction stable", mc.fraction_stable, None, "-", "ours"),
        Row(f"{name}: worst closed-loop pole (Monte-Carlo)", mc.worst_pole, None, "rad/s", "ours",
            f"at (normalised, -1 = lower edge, +1 = upper): {where}"),
        Row(f"{name}: vertices stable", f"{int(np.sum(vx.max_real_rad_s < 0))} / {vx.vertices.shape[0]}", None, "",
            "exact check: python-control at every vertex"),
        Row(f"{name}: worst vertex pole", vx.worst_pole, None, "rad/s", "vertex check"),
        Row(f"{name}: vectorised vs python-control at the vertices, max |diff| of max Re",
            float(np.max(np.abs(vx.max_real_rad_s - ref_v))), 0.0, "rad/s", "same polynomial, two root finders"),
        Row(f"{name}: vectorised vs python-control on {n_sub} samples, max |diff|",
            float(np.max(np.abs(mc.max_real_rad_s[:n_sub] - ref_s))), 0.0, "rad/s", "ours"),
        Row(f"{name}: Monte-Carlo worst <= worst vertex", bool(mc.max_real_rad_s.max() <= vx.max_real_rad_s.max() + 1e-12),
            "yes", "", "agreement of the sampled and the exact vertex check"),
        Row(f"{name}: worst case (differential evolution)", wc.pole, None, "rad/s", "scipy.optimize", f"at {where_wc}"),
        Row(f"{name}: stability margin factor", "not computed (--quick)" if factor is None else factor, None, "x box",
            "robstab's margin: largest scaling of the box that stays stable (> 1: the box is robustly stable)",
            "" if at is None else ("capped where a parameter would change sign" if at.max_real_rad_s < 0 else
                                   f"destabilised at {', '.join(f'{v:.4g}' for v in at.params)}")),
        Row(f"{name}: time per sample, vectorised", per_vec * 1e6, None, "us", "ours"),
        Row(f"{name}: time per sample, python-control loop", per_pc * 1e6, None, "us", "ours"),
        Row(f"{name}: speed ratio", per_pc / per_vec, None, "x", "ours"),
    ]
    extra = {"max_real": mc.max_real_rad_s, "vertex_max_real": vx.max_real_rad_s, "speed_ratio": per_pc / per_vec,
             "vertex_check_s": t_vert}
    return rows, extra


def run(opts: Options, progress: Progress) -> StepResult:
    """Compute the step (see the module docstring)."""
    t0 = time.perf_counter()
    res = StepResult("robustness", "Robustness (section 4.5) done right, and the margins of every controller")
    g = roll_tf("thesis-roll")
    ffc_char = rb.ffc_characteristic(g, THESIS_PI.kp, THESIS_PI.ki)
    hist = {}
    for name, box in (("thesis box (a, b +-20 %, L +-50 %; b2 = 10)", rb.THESIS_BOX),
                      ("Appendix B box (b2 = 8)", rb.APPENDIX_B_BOX)):
        rows, extra = _box_rows(name, box, ffc_char, lambda p: _ffc_loop_pc(g, p), opts, progress)
        res.rows += rows
        hist[name] = extra
    tb = appendix_b_as_printed()
    res.rows.append(Row("Appendix B's G_total.nominal as printed: max real pole", float(np.max(tb.poles().real)), None,
                        "rad/s", "Appendix B (maxrealpole)",
                        "typed as printed: (s - 2.085*s), b2 = 8, 2.208, G_noise in the open loop; stable, "
                        "but it is one nominal model"))
    res.rows.append(Row("the thesis's robstab verdict", "no uncertainty analysed", "robustly stable (margins Inf)", "",
                        "Figure 4.5.1", "robstab was called on G_total.nominal: 'System is not uncertain'"))
    pbox = rb.plant_coefficient_box(g)
    for kind in ControllerKind:
        outs, den = closed_form(ControllerSpec(kind))
        k = ct.tf(outs["u"], den)
        char = rb.plant_characteristic(outs["u"], den, 4)
        rows, extra = _box_rows(f"plant +-20 %, {kind.value}", pbox, char,
                                lambda p, k=k: k * ct.tf(p[:4], np.r_[1.0, p[4:]]), opts, progress)
        res.rows += rows
        hist[f"plant +-20 %, {kind.value}"] = extra
    res.series["hist"] = hist
    progress("robustness: margins of every controller")
    margins = []
    tun = tune_pi(g)
    variants: list[tuple[str, ct.TransferFunction, str]] = [
        ("P (ours)", tune_p(g).gains.tf() * g, "loop C G"),
        ("PI (thesis)", pi_tf(THESIS_PI) * g, "loop C G"),
        ("PI (ours)", pi_tf(tun.gains) * g, "loop C G"),
        ("PID (ours)", tune_pid(g).gains.tf() * g, "loop C G"),
        ("FFC as the thesis analysed it", pi_tf(THESIS_PI) * ffc_split(g).g1 * (ffc_split(g).g2 + 100.0),
         "loop C G1 (G2 + L): not the loop around the aircraft"),
    ]
    for kind in ControllerKind:
        outs, den = closed_form(ControllerSpec(kind))
        variants.append((kind.value, ct.tf(outs["u"], den) * g, "loop K G on the true error (what flies)"))
    for name, loop, what in variants:
        m = loop_margins(loop)
        margins.append({"controller": name, "loop": what, "gain_margin": m.gain_margin, "gain_margin_db": m.gain_margin_db,
                        "phase_margin_deg": m.phase_margin_deg, "gain_crossover_rad_s": m.gain_crossover_rad_s,
                        "delay_margin_s": m.delay_margin_s,
                        "delay_margin_ticks_50hz": m.delay_margin_s / 0.02})
    res.tables["margins"] = margins
    res.notes += [
        "The thesis's robustness check (section 4.5, Appendix B) called robstab on G_total.nominal: a model with "
        "no uncertain element left. MATLAB said so ('System is not uncertain, robustness margins are infinite', "
        "Figure 4.5.1): it proved nothing. Appendix B also types (s - 2.085*s) for (s - 2.085) and b2 = 8 where "
        "section 4.4 uses 10.",
        "Here the box is sampled (Monte-Carlo, vectorised: every sample's closed-loop characteristic polynomial "
        "assembled with numpy polynomial arithmetic, all roots at once as eigenvalues of stacked companion "
        "matrices), checked exactly at every vertex with python-control, and searched for its worst case with "
        "differential evolution; the stability margin factor is what robstab would have reported.",
        "The a, b, L box is a box of CONTROLLER parameters (the split G Gc = G1 G2 holds for every sample); the loop "
        "analysed is the one that flies, K = Gc C / (1 + L C G1) around the plant, whose characteristic polynomial "
        "is the thesis loop's times the plant's complex-pole pair (cancelled by K's zeros).",
        "Stable is not the same as useful: every sample of the thesis box is stable, and every one leaves the true "
        "roll at a fraction of a percent of the reference (ffc step).",
        "The delay margin is what the MAVLink link, the sampling and the actuator eat into: at 50 Hz one tick is "
        "0.02 s and the aileron lag 0.05 s. The pi-ffc kinds keep about 0.9 s (a crossover near the plant's "
        "lightly damped poles), the PI 10 s.",
    ]
    res.seconds = time.perf_counter() - t0
    progress(f"robustness: done in {res.seconds:.1f} s")
    return res
