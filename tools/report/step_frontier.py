"""Step ``frontier``: the RHP-zero undershoot bound, where every controller sits, and the searched Pareto front."""

from __future__ import annotations

import time
from typing import Any

import control as ct
import numpy as np

from companion.registry import LINEAR_KINDS
from tools.design.analysis import loop_margins, step_metrics
from tools.design.compensators import pi_ffc_controller_tfs
from tools.design.frontier import FRONTIER_RULE, FRONTIER_THESIS_ROLL, Structure, search_frontier
from tools.design.limits import rhp_real_zeros, undershoot_bound
from tools.design.models import roll_tf
from tools.design.twodof import TwoDOFParams, two_dof_true_roll

from ._kinds import kind_true_roll
from ._result import Options, Progress, Row, StepResult
from .step_compensator import THESIS_PI_TRUE

__all__ = ["run", "BOUND_POINTS"]

BOUND_POINTS = {8.0: 15.4, 12.0: 5.2, 18.0: 1.1}
"""docs/design.md section 4: settling time [s] -> least undershoot [%]."""

_T = np.linspace(0.0, 150.0, 7501)


def _round3(x: float) -> float:
    return float(f"{x:.3g}")


def run(opts: Options, progress: Progress) -> StepResult:
    """Compute the step (see the module docstring)."""
    t0 = time.perf_counter()
    res = StepResult("frontier", "The limit and the frontier: undershoot bound, Pareto front, the design that ships")
    g = roll_tf("thesis-roll")
    z = float(rhp_real_zeros(g)[0])
    res.rows.append(Row("slow RHP zero", z, 0.2499, "rad/s", "section 4.3 (printed 0.2499; docs/design.md 0.2497)"))
    for ts, th in BOUND_POINTS.items():
        res.rows.append(Row(f"undershoot bound at ts = {ts:g} s", 100 * float(undershoot_bound(ts, z)), th, "%",
                            "docs/design.md section 4: 0.98 / (exp(0.2497 ts) - 1)"))
    points = []
    for kind in LINEAR_KINDS:  # ff-2dof: tools.report.step_limit (its reference path is a FIR)
        info = step_metrics(kind_true_roll(kind), _T)
        if abs(kind_true_roll(kind).dcgain() - 1.0) > 0.05:
            points.append({"controller": kind.value, "settling_s": float("nan"), "undershoot_pct": info["Undershoot"],
                           "bound_at_settling_pct": float("nan"), "note": "does not track the reference"})
            continue
        points.append({"controller": kind.value, "settling_s": info["SettlingTime"], "undershoot_pct": info["Undershoot"],
                       "bound_at_settling_pct": 100 * float(undershoot_bound(info["SettlingTime"], z)), "note": ""})
    res.tables["controllers_against_the_bound"] = points
    progress("frontier: searching (this is the long part)")
    kw: dict[str, Any] = dict(n_initial=600, n_rounds=3, n_children=4, max_parents=30) if opts.quick else {}
    fr = search_frontier(g, seed=opts.seed, progress=lambda m: progress(f"frontier: {m}"), **kw)
    res.rows += [
        Row("designs screened", fr.n_screened, None, "", "ours", "random + refinement rounds"),
        Row("designs feasible (margins, robust settling)", len(fr.evaluated), None, "", "ours"),
        Row("designs on the front", len(fr.front), None, "", "ours"),
        Row("thesis PI on the search grid: settling", fr.reference[0], THESIS_PI_TRUE["SettlingTime"], "s",
            "docs/design.md section 4"),
        Row("thesis PI on the search grid: undershoot", fr.reference[1], THESIS_PI_TRUE["Undershoot"], "%",
            "docs/design.md section 4"),
    ]
    front_rows = []
    f = fr.front
    for i in range(len(f)):
        if f.settling_time_s[i] > 60.0:
            continue
        kp, ki, beta, tz, tp, zeta = (float(v) for v in f.params[i])
        front_rows.append({"structure": str(f.structure[i]), "settling_s": float(f.settling_time_s[i]),
                           "undershoot_pct": float(f.undershoot_pct[i]),
                           "bound_pct": 100 * float(undershoot_bound(f.settling_time_s[i], z)),
                           "worst_settling_s_gain_2.5pct": float(f.worst_settling_time_s[i]),
                           "kp": kp, "ki": ki, "beta": beta, "tz": tz, "tp": tp, "zeta": zeta,
                           "pm_deg": float(f.phase_margin_deg[i]), "gm_db": float(f.gain_margin_db[i]),
                           "delay_margin_s": float(f.delay_margin_s[i])})
    res.tables["front"] = front_rows
    res.tables["front_sizes"] = [{"structure": k, "points": len(v),
                                  "fastest_settling_s": float(v.settling_time_s.min()) if len(v) else float("nan"),
                                  "least_undershoot_pct": float(v.undershoot_pct.min()) if len(v) else float("nan")}
                                 for k, v in fr.fronts.items()]
    if fr.selected is not None:
        i = fr.selected
        found = f.design(i)
        rounded = TwoDOFParams(*(_round3(v) for v in f.params[i]))
        res.rows += [
            Row("selected: structure", str(f.structure[i]), None, "", FRONTIER_RULE),
            Row("selected: settling (search grid)", float(f.settling_time_s[i]), THESIS_PI_TRUE["SettlingTime"], "s",
                "vs the thesis PI's true roll"),
            Row("selected: undershoot (search grid)", float(f.undershoot_pct[i]), THESIS_PI_TRUE["Undershoot"], "%",
                "vs the thesis PI's true roll"),
            Row("selected (rounded to 3 digits)", ", ".join(f"{k} {v:g}" for k, v in rounded.as_dict().items()), None,
                "", "this run"),
            Row("same as the shipped design", rounded == FRONTIER_THESIS_ROLL, "yes", "",
                "tools.design.frontier.FRONTIER_THESIS_ROLL",
                "" if rounded == FRONTIER_THESIS_ROLL else "a different seed or --quick finds another point"),
        ]
        res.series["selected"] = found
    p = FRONTIER_THESIS_ROLL
    tr = two_dof_true_roll(p, g)
    info = step_metrics(tr, _T)
    k, _ = pi_ffc_controller_tfs(p.kp, p.ki, g, p.beta)
    m = loop_margins(k * g)
    res.rows += [
        Row("shipped pi-ffc-2dof", ", ".join(f"{k} {v:g}" for k, v in p.as_dict().items()), None, "",
            "companion.controller default_params('pi-ffc-2dof')"),
        Row("shipped: TRUE roll settling (python-control)", info["SettlingTime"], THESIS_PI_TRUE["SettlingTime"], "s",
            "thesis PI's true roll (docs/design.md section 4)", "beats it"),
        Row("shipped: TRUE roll undershoot (python-control)", info["Undershoot"], THESIS_PI_TRUE["Undershoot"], "%",
            "thesis PI's true roll (docs/design.md section 4)", "beats it"),
        Row("shipped: overshoot", info["Overshoot"], None, "%", "ours"),
        Row("shipped: rise time", info["RiseTime"], None, "s", "ours"),
        Row("shipped: bound at its settling time", 100 * float(undershoot_bound(info["SettlingTime"], z)), None, "%",
            "the RHP zero's limit"),
        Row("shipped: phase margin", m.phase_margin_deg, 45.0, "deg", "constraint (>=)"),
        Row("shipped: gain margin", m.gain_margin_db, 6.0, "dB", "constraint (>=)"),
        Row("shipped: delay margin", m.delay_margin_s, 0.5, "s", "constraint (>=)"),
    ]
    for gain in (0.95, 0.975, 1.025, 1.05):
        ig = step_metrics(two_dof_true_roll(p, g, plant_gain=gain), _T)
        it = step_metrics(ct.feedback(ct.tf([0.223, 0.0143], [1, 0]) * gain * g, 1), _T)
        res.rows.append(Row(f"shipped vs thesis PI, plant gain x{gain:g}: settling", ig["SettlingTime"], it["SettlingTime"],
                            "s", "thesis PI under the same gain error"))
    res.notes += [
        f"The bound: a real RHP zero z forces undershoot >= (1 - 0.02) / (exp(z ts) - 1) for 2 % settling in ts "
        f"(z = {z:.4f} rad/s here). It is a hard limit for every causal controller and far below what smooth "
        "responses reach: the thesis PI sits at 35.9 % where 1.1 % would be allowed.",
        "The search: four structures (pi, pi-ffc, and both with a reference pre-filter F(s) = (tz s + 1) / "
        "(tp^2 s^2 + 2 zeta tp s + 1)); every design keeps PM >= 45 deg, GM >= 6 dB and a delay margin >= 0.5 s on "
        "the feedback loop (the pre-filter cannot change them) and a settling time within 1.25 x nominal under "
        "+-2.5 % plant gain (settling times sit on knife edges).",
        f"Selection: {FRONTIER_RULE}.",
        "The pre-filter is what buys undershoot: the feedback loop alone (pi, pi-ffc fronts) trades settling for "
        "undershoot along the same curve as the thesis PI; with F the front moves down by 5-25 points of undershoot.",
    ]
    if opts.quick:
        res.notes.append("--quick: a small search; the shipped design comes from the full one (seed 0).")
    res.series.update(front=fr, points=points, z=z, t=_T[::5],
                      responses={kk.value: ct.step_response(kind_true_roll(kk), T=_T[::5]).outputs.ravel()
                                 for kk in LINEAR_KINDS},
                      structures=[s.value for s in Structure])
    res.seconds = time.perf_counter() - t0
    progress(f"frontier: done in {res.seconds:.1f} s")
    return res

