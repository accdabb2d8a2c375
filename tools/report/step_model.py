"""Step ``model``: chapter 2's transfer functions from the state space, the roll loop G(s), the open loop closed."""

from __future__ import annotations

import time

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from tools.design.models import f16_lateral_tfs, f16_roll_tf, thesis_roll_tf

from ._result import Options, Progress, Row, StepResult

__all__ = ["run", "PRINTED_TFS", "PRINTED_DEN"]

# Thesis eq. 2.3.5-2.3.8 as printed (numerators; the common printed denominator below).
PRINTED_TFS: dict[str, tuple[float, ...]] = {
    "p/aileron": (-5.911, -2.393, -6.952, 0.3628),
    "r/aileron": (-0.1222, -0.1403, -2.338, -1.068),
    "p/rudder": (1.202, -0.3684, -5.064, 0.2685),
    "r/rudder": (-0.6139, -0.7769, -1.784, -0.7901),
}
PRINTED_DEN: tuple[float, ...] = (1.0, 1.551, 4.848, 3.25, 0.199)
_EQ = {"p/aileron": "eq. 2.3.5", "r/aileron": "eq. 2.3.6", "p/rudder": "eq. 2.3.7", "r/rudder": "eq. 2.3.8"}


def _sorted(z: ArrayLike) -> np.ndarray:
    return np.sort_complex(np.asarray(z, dtype=complex))


def run(opts: Options, progress: Progress) -> StepResult:
    """Compute the step (see the module docstring)."""
    t0 = time.perf_counter()
    res = StepResult("model", "Models (chapter 2): state space, transfer functions, the roll loop G(s)")
    tfs = f16_lateral_tfs()
    tf_rows = []
    for key, printed in PRINTED_TFS.items():
        num = tfs[key].num[0][0]
        den = tfs[key].den[0][0]
        tf_rows.append({"transfer function": key, "source": _EQ[key],
                        "numerator (ours, from A, B)": [round(float(c), 4) for c in num],
                        "numerator (thesis)": list(printed),
                        "max rel. diff of numerator [%]": float(np.max(np.abs((num - printed) / np.abs(printed))) * 100)})
    res.tables["f16_lateral_transfer_functions"] = tf_rows
    den = tfs["p/aileron"].den[0][0]
    for i, (ours, th) in enumerate(zip(den[1:], PRINTED_DEN[1:], strict=True)):
        res.rows.append(Row(f"denominator s^{3 - i} coefficient", float(ours), th, "", "eq. 2.3.5-2.3.9",
                            "from the printed A; the thesis's polynomial came from a slightly different A"))
    res.rows.append(Row("p/rudder constant term", float(tfs["p/rudder"].num[0][0][-1]), 0.2685, "", "eq. 2.3.7",
                        "the script (Appendix A) uses 1.2685: G(s) is p/rudder with that constant"))
    g = thesis_roll_tf()
    poles = _sorted(g.poles())
    printed_poles = _sorted([-0.3930 + 2.0113j, -0.3930 - 2.0113j, -0.6970, -0.0680])
    for p, q in zip(poles, printed_poles, strict=True):
        res.rows.append(Row("pole of G", complex(p), complex(q), "rad/s", "eq. 2.3.10"))
    zeros = _sorted(g.zeros())
    for z, q, src in zip(zeros, [-2.028, 0.2499, 2.085], ["eq. 4.4.2 prints -2.208", "section 4.3", "section 4.3"],
                         strict=True):
        res.rows.append(Row("zero of G", complex(z), q, "rad/s", src,
                            "the printed 2.208 is a transposed 2.028 (erratum)" if q == -2.028 else ""))
    res.rows.append(Row("DC gain of G", float(g.dcgain()), None, "deg/deg", "docs/design.md section 3: 6.374"))
    cl = ct.feedback(g, 1)
    cd = cl.den[0][0]
    printed_cl = [2.753, 4.48, -1.814, 1.468]
    for i, (ours, th) in enumerate(zip(cd[1:], printed_cl, strict=True)):
        note = ("eq. 2.3.12 prints 4.848 (copied from the open loop) where eq. 2.3.11 has 4.48" if i == 1 else "")
        res.rows.append(Row(f"closed loop without controller, s^{3 - i} coefficient", float(ours), th, "",
                            "eq. 2.3.11", note))
    clp = _sorted(cl.poles())
    printed_clp = _sorted([0.2312 + 0.4512j, 0.2312 - 0.4512j, -1.6007 + 1.7677j, -1.6007 - 1.7677j])
    for p, q in zip(clp, printed_clp, strict=True):
        note = "printed -1.6007 contradicts eq. 2.3.11 (poles must sum to -2.753): -1.6077" if p.real < -1 else ""
        res.rows.append(Row("pole of G/(1+G)", complex(p), complex(q), "rad/s", "below eq. 2.3.12", note))
    phi = f16_roll_tf()
    res.rows.append(Row("roll/aileron of the F-16 model: DC gain", float(phi.dcgain()), None, "deg/deg",
                        "docs/design.md section 3: -39.8 (positive aileron rolls left)"))
    for z in _sorted(phi.zeros()):
        res.rows.append(Row("roll/aileron zero (minimum phase)", complex(z), None, "rad/s", "docs/design.md: -0.214 +- 1.12j"))
    res.notes += [
        "G(s) of the thesis's roll loop (eq. 4.3.9, Appendix A) is numerically the p/rudder transfer function of "
        "eq. 2.3.7 with the constant 1.2685 of the script (0.2685 in the equation, 0.2634 from A and B); the true "
        "roll/aileron of the same state space is minimum phase. Both models are kept: thesis-roll (the thesis's G) "
        "and f16-lateral (roll angle per aileron from eq. 2.3.1-2.3.4).",
        "Errata: eq. 2.3.12 prints 4.848 s^2 where the closed loop has 4.48; the poles printed under it have real "
        "part -1.6007 where eq. 2.3.11 gives -1.6077; eq. 4.4.2 prints (s + 2.208) for the zero at -2.028.",
    ]
    t = np.linspace(0.0, 60.0, 1201)
    res.series["t"] = t
    res.series["steps"] = {k: ct.step_response(v, T=t).outputs.ravel() for k, v in tfs.items()}
    res.series["g_poles"], res.series["g_zeros"] = g.poles(), g.zeros()
    res.series["cl_poles"] = cl.poles()
    t2 = np.linspace(0.0, 20.0, 801)
    res.series["t_cl"] = t2
    res.series["cl_step"] = ct.step_response(cl, T=t2).outputs.ravel()
    res.seconds = time.perf_counter() - t0
    progress(f"model: done in {res.seconds:.1f} s")
    return res
