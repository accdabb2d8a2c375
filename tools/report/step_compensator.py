"""Step ``compensator``: the zero-DC-gain parallel compensator (``pi-ffc``) and every flying controller on the TRUE roll."""

from __future__ import annotations

import math
import time

import control as ct
import numpy as np

from companion.controller import (
    ControllerKind,
    ControllerSpec,
    DiscreteController,
    build_controller,
    closed_form,
    simulate_discrete_loop,
)
from companion.registry import LINEAR_KINDS
from tools.design.analysis import loop_margins, step_metrics
from tools.design.compensators import PI_FFC_RULE, PI_FFC_THESIS_ROLL
from tools.design.models import roll_tf
from tools.design.realise import zoh_plant

from ._kinds import kind_augmented, kind_true_roll
from ._result import Options, Progress, Row, StepResult

__all__ = ["run", "THESIS_PI_TRUE"]

THESIS_PI_TRUE = {"SettlingTime": 18.14, "Undershoot": 35.86}
"""The thesis PI's true-roll step (docs/design.md section 4, python-control)."""

DT = 0.02
"""The companion's default loop period [s] (50 Hz)."""


def run(opts: Options, progress: Progress) -> StepResult:
    """Compute the step (see the module docstring)."""
    t0 = time.perf_counter()
    res = StepResult("compensator", "The zero-DC-gain compensator (pi-ffc) and every controller on the TRUE roll")
    g = roll_tf("thesis-roll")
    p = PI_FFC_THESIS_ROLL
    res.rows += [Row("pi-ffc kp", p.kp, None, "rad/rad", "tools.design.compensators", PI_FFC_RULE),
                 Row("pi-ffc ki", p.ki, None, "1/s", "ki = 0.068 kp: the PI zero on the plant's slow pole"),
                 Row("pi-ffc beta", p.beta, None, "-", "weight of Gp = beta (Gmp - G)")]
    t = np.linspace(0.0, 150.0, 7501)
    pd = zoh_plant(g, DT)
    n = int(round(150.0 / DT)) + 1
    td = np.arange(n) * DT
    table = []
    series_true, series_aug, series_disc = {}, {}, {}
    for kind in LINEAR_KINDS:  # ff-2dof: tools.report.step_limit (its reference path is a FIR)
        tr = kind_true_roll(kind)
        info = step_metrics(tr, t)
        outs, den = closed_form(ControllerSpec(kind))
        m = loop_margins(ct.tf(outs["u"], den) * g)
        amp = math.radians(30.0)
        ctl = build_controller(ControllerSpec(kind), DT)
        assert isinstance(ctl, DiscreteController)  # a linear kind: one closed form
        sim = simulate_discrete_loop(ctl, pd, np.full(n, amp))
        y = sim["y"] / amp
        di = ct.step_info(y, T=td, yfinal=float(tr.dcgain())) if abs(tr.dcgain()) > 0.5 else None
        row = {"controller": kind.value, "settling_s": info["SettlingTime"], "undershoot_pct": info["Undershoot"],
               "overshoot_pct": info["Overshoot"], "final_value": float(tr.dcgain()),
               "sampled_50hz_settling_s": di["SettlingTime"] if di else math.nan,
               "sampled_50hz_undershoot_pct": di["Undershoot"] if di else math.nan,
               "aileron_peak_deg_30deg_step": float(np.degrees(np.max(np.abs(sim["u"])))),
               "pm_deg": m.phase_margin_deg, "gm_db": m.gain_margin_db, "delay_margin_s": m.delay_margin_s}
        aug = kind_augmented(kind)
        if aug is not None:
            ia = step_metrics(aug, t)
            row.update(augmented_undershoot_pct=ia["Undershoot"], augmented_final=float(aug.dcgain()))
            series_aug[kind.value] = ct.step_response(aug, T=t[::5]).outputs.ravel()
        table.append(row)
        series_true[kind.value] = ct.step_response(tr, T=t[::5]).outputs.ravel()
        series_disc[kind.value] = y
    res.tables["true_roll_by_controller"] = table
    by = {r["controller"]: r for r in table}
    pf = by[ControllerKind.PI_FFC.value]
    res.rows += [
        Row("pi-ffc TRUE roll settling", pf["settling_s"], THESIS_PI_TRUE["SettlingTime"], "s",
            "thesis PI's true roll (docs/design.md section 4)", "faster than the thesis PI"),
        Row("pi-ffc TRUE roll undershoot", pf["undershoot_pct"], THESIS_PI_TRUE["Undershoot"], "%",
            "thesis PI's true roll (docs/design.md section 4)", "but more undershoot: not better on both counts"),
        Row("pi-ffc TRUE roll final value", pf["final_value"], 1.0, "-", "integral action kept (Gp(0) = 0)"),
        Row("pi-ffc augmented output undershoot", pf["augmented_undershoot_pct"], 0.0, "%",
            "Table 4.4.1's 'no undershoot', now on a loop whose true roll also tracks"),
        Row("pi-ffc phase margin", pf["pm_deg"], None, "deg", "loop K G"),
        Row("pi-ffc gain margin", pf["gm_db"], None, "dB", "loop K G"),
        Row("pi-ffc delay margin", pf["delay_margin_s"], None, "s", "loop K G"),
        Row("thesis FFC (L = 100) TRUE roll final value", by[ControllerKind.PI_FFC_THESIS.value]["final_value"], 1.0,
            "-", "Table 4.4.1", "the thesis's structure: its true roll does not track"),
    ]
    res.notes += [
        "pi-ffc adds w = beta (Gmp - G) u to the measured roll, Gmp being G with its RHP zeros reflected: Gp(0) = 0, so "
        "the controller on the true error keeps its integrator and the aircraft's roll settles on the reference. "
        "With beta = 1 the loop sees the minimum-phase Gmp; the RHP zeros stay in the true roll's response.",
        "The default pi-ffc (kp 0.5, ki 0.034, beta 0.5) settles the true roll in 14.4 s against the thesis PI's "
        "18.1 s but undershoots 57 % against 35.9 %: it does not beat the thesis PI on both counts. The frontier "
        "step finds the design that does (pi-ffc-2dof).",
        "Sampled figures: the companion's Tustin controller at 50 Hz against the ZOH plant, 30 deg step "
        "(no actuator lag; tools sitl adds it and the rate limit).",
    ]
    res.series.update(t=t[::5], true=series_true, aug=series_aug, t_disc=td, disc=series_disc)
    res.seconds = time.perf_counter() - t0
    progress(f"compensator: done in {res.seconds:.1f} s")
    return res
