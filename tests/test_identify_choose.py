"""``tools.identify.choose``: the model AND the controller kind chosen by what the loop does.

The PI is the default; the PID replaces it only where the PI is slow on the plausible models and
the PID holds every one of them much faster. Candidates here are written by hand (no flight): a
roll loop whose slow subsidence holds the PI rule's crossover low (the JSBSim T-38 as identified
with defaults), and a C172-like one a PI rolls in about 3 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from tools.identify.choose import (
    FAILED_S,
    PI_SLOW_S,
    PID_MAX_OVERSHOOT,
    PID_RATIO,
    Candidate,
    choose,
    pid_loop_step,
)

# the T-38's airframe as identified from a default excitation (deg per deg), behind the thesis lag
T38_NUM = (0.58819, 5.661725, 3.182202, 9.035405)
T38_DEN = (1.0, 1.112243, 3.176675, 1.822422, 0.010157)
C172_NUM = (30.40,)
C172_DEN = (1.0, 10.53, 0.0)


def _family(num, den, tau_s, gains=(1.0, 0.95, 1.05)) -> list[Candidate]:
    return [Candidate(f"gain x{g:g}", tuple(g * x for x in num), den, tau_s, 99.0 - i * 0.1, len(num) + len(den))
            for i, g in enumerate(gains)]


def test_a_slow_pi_gives_way_to_a_pid_that_holds_every_plausible_model() -> None:
    cands = _family(T38_NUM, T38_DEN, 0.0495)
    ch = choose(cands)
    assert ch.kind == "pid", ch.why
    assert ch.worst_pid is not None
    pi_best = min(ch.worst[i] for i in ch.plausible)
    pid_worst = ch.worst_pid[ch.index]
    assert pi_best > PI_SLOW_S
    assert pid_worst * PID_RATIO <= pi_best
    assert ch.gains is not None and {"kp", "ki", "kd", "tf_s", "b"} <= set(ch.gains)
    # the oracle, recomputed: the chosen PID on every plausible model, stable, settled, overshoot bounded
    for j in ch.plausible:
        f = pid_loop_step(ch.gains, cands[j].num, cands[j].den, cands[j].tau_s)
        assert f.stable and f.settling_s <= pid_worst + 1e-9 and f.overshoot <= PID_MAX_OVERSHOOT
    assert "the file asks for pid" in ch.why
    print(f"\nT-38-like: PI worst {pi_best:.2f} s, PID worst {pid_worst:.2f} s ({ch.design})")


def test_a_pi_that_rolls_in_seconds_stays_and_the_pid_is_not_tried() -> None:
    ch = choose(_family(C172_NUM, C172_DEN, 0.0))
    assert ch.kind == "pi-ffc"
    assert ch.worst_pid is None  # not even simulated: the PI is fast enough
    assert max(ch.worst[i] for i in ch.plausible) < PI_SLOW_S


def test_a_pid_that_fails_on_a_plausible_model_is_not_chosen(monkeypatch: pytest.MonkeyPatch) -> None:
    # every PID the rule designs is made to fail on the last plausible model: the PI stays, and the
    # explanation says why, although it is slow
    import tools.identify.choose as mod

    cands = _family(T38_NUM, T38_DEN, 0.0495)
    real = mod.pid_loop_step

    def failing(p, num, den, tau_s, **kw):
        f = real(p, num, den, tau_s, **kw)
        return mod.LoopFigures(False, np.inf, np.inf, np.nan) if num == cands[-1].num else f

    monkeypatch.setattr(mod, "pid_loop_step", failing)
    ch = mod.choose(cands)
    assert ch.kind == "pi-ffc"
    assert ch.worst_pid is not None and min(ch.worst_pid[i] for i in ch.plausible) >= FAILED_S
    assert "no PID holds every plausible model" in ch.why
