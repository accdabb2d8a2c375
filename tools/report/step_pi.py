"""Step ``pi``: chapter 3's PI (Table 3.2.1, eq. 4.2.1), our auto-tuner beside pidtune, the P and PID of Appendix A."""

from __future__ import annotations

import time

import control as ct
import numpy as np

from tools.design.analysis import loop_margins, step_metrics
from tools.design.models import roll_tf
from tools.design.pi import THESIS_PI, TUNING_RULE, pi_tf, tune_pi
from tools.design.pid import P_RULE, PID_RULE, tune_p, tune_pid

from ._result import Options, Progress, Row, StepResult

__all__ = ["run", "TABLE_3_2_1", "EQ_4_2_1_DEN"]

TABLE_3_2_1 = {"RiseTime": 8.3899, "SettlingTime": 17.6106, "SettlingMin": 0.9009, "SettlingMax": 0.9009,
               "Overshoot": 0.0, "Undershoot": 35.7232, "Peak": 0.9962, "PeakTime": 22.4702}
"""Thesis Table 3.2.1 (MATLAB stepinfo of feedback(C G, 1))."""

EQ_4_2_1_DEN = (1.0, 1.818, 4.783, 2.118, 0.409, 0.01812)
"""Denominator printed in eq. 4.2.1."""

_UNITS = {"RiseTime": "s", "SettlingTime": "s", "PeakTime": "s", "Overshoot": "%", "Undershoot": "%"}


def run(opts: Options, progress: Progress) -> StepResult:
    """Compute the step (see the module docstring)."""
    t0 = time.perf_counter()
    res = StepResult("pi", "PI controller (chapter 3): step info, margins, closed-loop poles, auto-tuner, P and PID")
    g = roll_tf("thesis-roll")
    loop = pi_tf(THESIS_PI) * g
    cl = ct.feedback(loop, 1)
    info = step_metrics(cl)
    for k, th in TABLE_3_2_1.items():
        note = ""
        if k == "SettlingMax":
            note = "the table repeats SettlingMin; the response never exceeds 1 (ours: the largest value)"
        elif k in ("Peak", "PeakTime"):
            note = "MATLAB measured against the last sample of a ~45 s run, not the DC gain (see below)"
        elif k in ("RiseTime", "SettlingTime"):
            note = "python-control on its own time grid (3 % tolerance, docs/design.md section 4)"
        res.rows.append(Row(f"PI step: {k}", info[k], th, _UNITS.get(k, ""), "Table 3.2.1", note))
    t45 = np.linspace(0.0, 45.0, 4501)
    y_end = float(ct.step_response(cl, T=t45).outputs.ravel()[-1])
    info45 = ct.step_info(cl, T=t45, yfinal=y_end)
    for k in ("RiseTime", "SettlingTime", "Undershoot", "Peak"):
        res.rows.append(Row(f"PI step, MATLAB convention (final = y(45 s)): {k}", float(info45[k]), TABLE_3_2_1[k],
                            _UNITS.get(k, ""), "Table 3.2.1", "reproduces the table: its Peak < 1 gives the convention away"))
    m = loop_margins(loop)
    res.rows += [
        Row("PI phase margin", m.phase_margin_deg, None, "deg", "docs/design.md section 4: 59.96"),
        Row("PI gain crossover", m.gain_crossover_rad_s, None, "rad/s", "docs/design.md section 4: 0.102"),
        Row("PI gain margin", m.gain_margin, None, "-", "docs/design.md section 4: 2.33"),
        Row("PI delay margin", m.delay_margin_s, None, "s", "PM / wc; docs/design.md section 4: 10.3"),
    ]
    den = cl.den[0][0]
    for i, (ours, th) in enumerate(zip(den[1:], EQ_4_2_1_DEN[1:], strict=True)):
        res.rows.append(Row(f"closed loop denominator s^{4 - i}", float(ours), th, "", "eq. 4.2.1",
                            "MATLAB used pidtune's unrounded gains"))
    printed_roots = np.sort_complex(np.roots(EQ_4_2_1_DEN))
    ours_p = np.sort_complex(cl.poles())
    printed_listed = np.sort_complex([-0.6636 + 1.8849j, -0.6636 - 1.8849j, -0.2152 - 0.1656j, -0.2152 + 0.1656j,
                                      -0.061])
    for p, q, r in zip(ours_p, printed_listed, printed_roots, strict=True):
        note = (f"the printed polynomial's own root is {r.real:.4f} {'+' if r.imag >= 0 else '-'} {abs(r.imag):.4f}j: "
                "the listed 1.8849 is a misprint of 1.8950" if abs(q.imag) > 1 else "")
        res.rows.append(Row("closed-loop pole", complex(p), complex(q), "rad/s", "eq. 4.2.1", note))
    for z, q in zip(np.sort_complex(cl.zeros()), np.sort_complex([2.0846, -2.0278, 0.2497, -0.0642]), strict=True):
        res.rows.append(Row("closed-loop zero", complex(z), complex(q), "rad/s", "eq. 4.2.1"))
    tun = tune_pi(g)
    res.rows += [
        Row("auto-tuner kp", tun.gains.kp, THESIS_PI.kp, "rad/rad", "section 3.2 (MATLAB pidtune)", TUNING_RULE),
        Row("auto-tuner ki", tun.gains.ki, THESIS_PI.ki, "1/s", "section 3.2 (MATLAB pidtune)"),
        Row("auto-tuner crossover", tun.crossover_rad_s, None, "rad/s", "ours"),
        Row("auto-tuner phase margin", tun.phase_margin_deg, None, "deg", "ours"),
    ]
    progress("pi: tuning P and PID")
    p = tune_p(g)
    d = tune_pid(g)
    variants = [("P (ours)", p.gains.tf(), P_RULE), ("PI (thesis, pidtune)", pi_tf(THESIS_PI), "MATLAB pidtune"),
                ("PI (ours)", pi_tf(tun.gains), TUNING_RULE), ("PID (ours)", d.gains.tf(), PID_RULE)]
    table = []
    for name, c, rule in variants:
        mm = loop_margins(c * g)
        ii = step_metrics(ct.feedback(c * g, 1))
        gains = {"P (ours)": p.gains.__dict__, "PID (ours)": d.gains.__dict__}.get(
            name, {"kp": float(c.num[0][0][0]), "ki": float(c.num[0][0][-1])})
        table.append({"controller": name, **{k: float(v) for k, v in gains.items()},
                      "rise_s": ii["RiseTime"], "settling_s": ii["SettlingTime"], "undershoot_pct": ii["Undershoot"],
                      "overshoot_pct": ii["Overshoot"], "final_value": ii["SteadyStateValue"],
                      "pm_deg": mm.phase_margin_deg, "gm_db": mm.gain_margin_db, "delay_margin_s": mm.delay_margin_s,
                      "rule": rule})
    res.tables["p_pi_pid"] = table
    res.notes += [
        "Table 3.2.1's Peak 0.9962 (< 1) and SettlingMax = SettlingMin show MATLAB measured against the last sample "
        "of a finite simulation; with that convention (about 45 s) python-control reproduces the table; against the "
        "DC gain the settling time is 18.14 s.",
        "Eq. 4.2.1 lists -0.6636 +- 1.8849j; the printed denominator's roots are -0.6633 +- 1.8950j (misprint).",
        f"The PID with Td = Ti/4 gets less integral gain (ki {d.gains.ki:.4g}) than the PI ({tun.gains.ki:.4g}): "
        "derivative action does not help against the right-half-plane zeros, which is why pidtune's PID lies on "
        "top of its PI in Figure 3.2.2 ('they have common coefficients P and I'). The thesis prints no P or PID gains.",
        f"A P controller leaves a steady-state error: final value {table[0]['final_value']:.3f} "
        f"(1 / (1 + kp G(0)) off), with {table[0]['undershoot_pct']:.0f} % undershoot.",
    ]
    t = np.linspace(0.0, 100.0, 2001)
    res.series["t"] = t
    res.series["steps"] = {name: ct.step_response(ct.feedback(c * g, 1), T=t).outputs.ravel() for name, c, _ in variants}
    res.series["plant_step"] = ct.step_response(g, T=t).outputs.ravel()
    res.series["loop"] = loop
    res.seconds = time.perf_counter() - t0
    progress(f"pi: done in {res.seconds:.1f} s")
    return res
