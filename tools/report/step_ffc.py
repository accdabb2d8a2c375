"""Step ``ffc``: section 4.3-4.4's feed-forward compensation, on the augmented output AND on the true roll."""

from __future__ import annotations

import time

import control as ct
import numpy as np

from companion.references import ReferenceKind, reference_rad
from tools.design.analysis import step_metrics
from tools.design.ffc import THESIS_FFC, ffc_split, ffc_true_roll_dc, thesis_printed_split
from tools.design.models import roll_tf
from tools.design.pi import THESIS_PI, pi_tf
from tools.design.responses import ffc_responses

from ._result import Options, Progress, Row, StepResult

__all__ = ["run", "TABLE_4_4_1", "EQ_4_4_8", "SECOND_PLANT", "L_SWEEP", "REFERENCES"]

TABLE_4_4_1 = {"RiseTime": 2.9875e-13, "SettlingTime": 66.5522, "SettlingMin": 0.9886, "SettlingMax": 1.0,
               "Overshoot": 1.3101e-12, "Undershoot": 0.0, "Peak": 1.0, "PeakTime": 0.0}
"""Thesis Table 4.4.1 (L = 100, augmented output)."""

EQ_4_4_8 = (-9.626, -6.438, -0.6126, -0.08862)
"""Zeros of G2 + L at L = 1 (eq. 4.4.8)."""

SECOND_PLANT = ct.tf(np.polymul([2.0, -2.0], [1.0, 3.0]), np.polymul(np.polymul([1.0, 0.5], [1.0, 0.8, 4.0]), [1.0, 2.0]))
"""A plant that is not the thesis's: one RHP zero (1), an LHP zero, a complex pair: the constructor's generality."""

L_SWEEP = tuple(float(x) for x in range(1, 101, 5))
"""Figures 4.4.5-4.4.6: L from 1 to 100 in steps of 5."""

REFERENCES = (ReferenceKind.STEP, ReferenceKind.SINE, ReferenceKind.SQUARE, ReferenceKind.RAMP, ReferenceKind.COMPLEX)
_W = np.geomspace(1e-3, 1e3, 500)


def _fr(sys: ct.LTI) -> np.ndarray:
    return np.asarray(sys(1j * _W), dtype=complex).ravel()


def reference_signal(kind: ReferenceKind, t: np.ndarray) -> np.ndarray:
    """Unit-peak reference of the companion (section 4.4 / Appendix A shapes), starting at t = 0."""
    return np.asarray(reference_rad(kind, t, 1.0, start_s=0.0, bank_limit_rad=10.0), dtype=float)


def run(opts: Options, progress: Progress) -> StepResult:
    """Compute the step (see the module docstring)."""
    t0 = time.perf_counter()
    res = StepResult("ffc", "Feed-forward compensation (sections 4.3-4.4): the split, Table 4.4.1, and the true roll")
    g = roll_tf("thesis-roll")
    exact = ffc_split(g)
    printed = thesis_printed_split()
    L = THESIS_FFC["L"]
    # The constructor's properties, on the thesis's plant and on a second one.
    for name, plant, a, b in (("thesis-roll", g, (5.0, 1.0), (6.0, 10.0)), ("second plant", SECOND_PLANT, (2.0,), (8.0,))):
        s = ffc_split(plant, a, b)
        err = float(np.max(np.abs(_fr(s.g1) * _fr(s.g2) - _fr(plant) * _fr(s.gc)) / np.abs(_fr(plant) * _fr(s.gc))))
        rhp = sorted(z.real for z in plant.zeros() if z.real >= 0)
        res.rows += [
            Row(f"{name}: max |G1 G2 - G Gc| / |G Gc|", err, 0.0, "-", "section 4.3 (G Gc = G1 G2)"),
            Row(f"{name}: G1 minimum phase", bool(np.all(np.roots(s.g1_num).real < 0)), "yes", "", "section 4.3"),
            Row(f"{name}: RHP zeros carried by G2", ", ".join(f"{z.real:.4f}" for z in np.sort(np.roots(s.g2_num))),
                ", ".join(f"{z:.4f}" for z in rhp), "rad/s", "section 4.3"),
        ]
    z1 = np.sort(np.roots(exact.g1_num).real)
    res.rows.append(Row("G1 plant zero", float(z1[1]), -2.208, "rad/s", "eq. 4.4.5",
                        "erratum: 2.208 is a transposed 2.028 (the plant's zero is -2.0278)"))
    for which, s in (("exact", exact), ("printed", printed)):
        for z, th in zip(np.sort((s.g2 + 1.0).zeros().real), EQ_4_4_8, strict=True):
            res.rows.append(Row(f"zero of G2 + L, L = 1 ({which} split)", float(z), th, "rad/s", "eq. 4.4.8"))
    for which, s in (("printed", printed), ("exact", exact)):
        aug, _true = ffc_responses(pi_tf(THESIS_PI), s, L, g)
        info = step_metrics(aug)
        for k, th in TABLE_4_4_1.items():
            note = ""
            if k == "RiseTime":
                d_ff = np.asarray(ct.ss(aug).D).item()
                note = f"direct feed-through (D = {d_ff:.4f}): the output jumps at t = 0; not speed"
            elif k == "SettlingTime":
                note = ("not reproducible: the output starts at the feed-through value 1.0 and never leaves "
                        "the 2 % band (its minimum is 0.989); MATLAB's 66.55 s is an artefact of measuring the "
                        "band against |y_final - y(0)|, which is about 0 here")
            res.rows.append(Row(f"L = 100 augmented output ({which} split): {k}", info[k], th,
                                "s" if "Time" in k else ("%" if "shoot" in k else ""), "Table 4.4.1", note))
    for which, s in (("printed", printed), ("exact", exact)):
        for LL in (100.0, 1.0):
            _aug, true = ffc_responses(pi_tf(THESIS_PI), s, LL, g)
            res.rows.append(Row(f"TRUE roll final value, L = {LL:g} ({which} split)", float(true.dcgain()), 1.0, "-",
                                "Table 4.4.1 (Peak 1: 'perfectly follows'; of the augmented output)",
                                f"G2(0) / (L + G2(0)) = {ffc_true_roll_dc(s, LL):.5f}; docs/design.md section 4: "
                                "0.00168 / 0.144 printed split, 0.00183 / 0.155 exact"))
    for which, s in (("printed", printed), ("exact", exact)):
        a1, _t1 = ffc_responses(pi_tf(THESIS_PI), s, 1.0, g)
        res.rows.append(Row(f"L = 1 augmented output: settling time ({which} split)",
                            step_metrics(a1, np.linspace(0.0, 400.0, 40001))["SettlingTime"], 126.0, "s",
                            "section 4.4, after Figure 4.4.3 ('around 126 seconds', read off the plot)"))
    h = complex(np.asarray(ct.feedback(pi_tf(THESIS_PI) * g, 1)(1j * 1.0)).ravel()[0])
    res.rows += [
        Row("PI, sine reference (1 rad/s): lag behind the reference", float(-(np.angle(h) % (-2 * np.pi))), 5.0, "s",
            "section 4.4, after Figure 4.4.4 ('a phase shift of approximately 5 seconds')",
            "phase lag / frequency, the lag taken in (0, 2 pi)"),
        Row("PI, sine reference (1 rad/s): amplitude ratio", abs(h), None, "-", "ours"),
        Row("augmented output L = 1, sine reference (1 rad/s): amplitude ratio",
            abs(complex(np.asarray(ffc_responses(pi_tf(THESIS_PI), exact, 1.0, g)[0](1j * 1.0)).ravel()[0])), None, "-",
            "Figure 4.4.4 ('the issue with an amplitude exists')", "in phase, but short of the reference"),
    ]
    aug, true = ffc_responses(pi_tf(THESIS_PI), exact, L, g)
    c = pi_tf(THESIS_PI)
    t_bd = g * exact.gc * c / (1 + c * g * exact.gc + L * c * exact.g1)
    res.rows.append(Row("closed form K = Gc C / (1 + L C G1) vs block diagram, max rel. error",
                        float(np.max(np.abs(_fr(true) - _fr(t_bd)) / np.maximum(np.abs(_fr(t_bd)), 1e-12))), 0.0, "-",
                        "Figure 4.4.1"))
    ti = step_metrics(true, np.linspace(0, 400, 8001))
    res.rows += [Row("TRUE roll, L = 100: undershoot", ti["Undershoot"], None, "%", "ours"),
                 Row("TRUE roll, L = 100: peak |y|", max(abs(ti["Peak"]), abs(ti["SettlingMin"])), None, "-", "ours")]
    progress("ffc: L sweep and references")
    sweep = []
    t_sw = np.linspace(0.0, 200.0, 2001)
    sw_aug, sw_true = {}, {}
    t_sine = np.linspace(0.0, 100.0, 1000)
    sine = np.sin(t_sine)
    sw_sine = {}
    for LL in L_SWEEP:
        a, tr = ffc_responses(pi_tf(THESIS_PI), exact, LL, g)
        ya = ct.step_response(a, T=t_sw).outputs.ravel()
        yt = ct.step_response(tr, T=t_sw).outputs.ravel()
        sw_aug[LL], sw_true[LL] = ya, yt
        sw_sine[LL] = ct.forced_response(a, T=t_sine, U=sine).outputs.ravel()
        ia = step_metrics(a, t_sw)
        sweep.append({"L": LL, "augmented_final": float(a.dcgain()), "augmented_undershoot_pct": ia["Undershoot"],
                      "augmented_settling_min": ia["SettlingMin"], "true_roll_final": float(tr.dcgain()),
                      "true_roll_peak_abs": float(np.max(np.abs(yt)))})
    res.tables["L_sweep"] = sweep
    refs = {}
    pi_cl = ct.feedback(pi_tf(THESIS_PI) * g, 1)
    aug1, true1 = ffc_responses(pi_tf(THESIS_PI), exact, 1.0, g)
    for kind in REFERENCES:
        t_end = {ReferenceKind.STEP: 150.0, ReferenceKind.SINE: 30.0, ReferenceKind.SQUARE: 20.0,
                 ReferenceKind.RAMP: 100.0, ReferenceKind.COMPLEX: 300.0}[kind]
        t = np.linspace(0.0, t_end, int(t_end * 20) + 1)
        r = reference_signal(kind, t)
        out = {"t": t, "r": r}
        for name, sys in (("augmented L=100", aug), ("true roll L=100", true), ("PI", pi_cl),
                          ("augmented L=1", aug1), ("true roll L=1", true1)):
            out[name] = ct.forced_response(sys, T=t, U=r).outputs.ravel()
        refs[kind.value] = out
    res.series.update(sweep_t=t_sw, sweep_aug=sw_aug, sweep_true=sw_true, sweep_sine_t=t_sine, sweep_sine=sw_sine,
                      refs=refs)
    w = np.geomspace(1e-3, 1e2, 3000)
    res.series["nyquist_w"] = w
    res.series["nyquist"] = {LL: np.asarray((pi_tf(THESIS_PI) * exact.g1 * (exact.g2 + LL))(1j * w), dtype=complex).ravel()
                             for LL in (1.0, 10.0, 50.0, 100.0)}
    res.series["locus"] = {LL: ffc_responses(pi_tf(THESIS_PI), exact, LL, g)[1].poles() for LL in np.geomspace(1.0, 100.0, 60)}
    res.notes += [
        "The trap (docs/design.md section 4): the thesis's loop feedback(C G1 (G2 + L), 1) outputs the AUGMENTED signal "
        "y + L G1 v, not the aircraft's roll. On the true roll the same controller is K = Gc C / (1 + L C G1), whose "
        "integrator is cancelled: a unit step settles at 0.0018 of the step for L = 100 (0.155 for L = 1) with the "
        "exact split; 0.0017 / 0.144 with the printed one. Table 4.4.1's 'perfect tracking' is tracking of the "
        "compensator's own output.",
        "Table 4.4.1's rise time 3e-13 s and overshoot 1e-12 are the signature of direct feed-through: the "
        "augmented output jumps to 1.0 at t = 0 (D = 1), dips to 0.989 (SettlingMin) and creeps back.",
        "The printed G1 (2.208) and the exact one (2.028) differ by 9 % at DC; the thesis's numbers come from the "
        "printed parts, which is why both are shown.",
        "The constructor (tools.design.ffc.ffc_split) is general: on a second plant with one RHP zero the same "
        "properties hold (G Gc = G1 G2, G1 minimum phase, G2 carries the RHP zero).",
    ]
    res.seconds = time.perf_counter() - t0
    progress(f"ffc: done in {res.seconds:.1f} s")
    return res
