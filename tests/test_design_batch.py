"""Vectorised polynomial and LTI helpers against numpy and python-control, one system at a time."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from tools.design import batch
from tools.design.analysis import loop_margins
from tools.design.compensators import pi_ffc_controller_tfs
from tools.design.models import roll_tf
from tools.design.pi import THESIS_PI, pi_tf

RNG = np.random.default_rng(42)
W = np.geomspace(1e-3, 1e3, 4000)


def _loops() -> list[ct.TransferFunction]:
    g = roll_tf("thesis-roll")
    out = [pi_tf(THESIS_PI) * g]
    for kp, ki, beta in [(0.5, 0.034, 0.5), (0.3, 0.02, 1.0), (0.8, 0.05, 0.3), (0.499, 0.0339, 0.651)]:
        out.append(pi_ffc_controller_tfs(kp, ki, g, beta)[0] * g)
    return out


def test_polynomial_arithmetic_matches_numpy() -> None:
    a = RNG.normal(size=(7, 4))
    b = RNG.normal(size=(7, 3))
    prod = batch.polymul(a, b)
    summ = batch.polyadd(a, b)
    s = np.array([0.3j, -1.0 + 2.0j, 5.0])
    vals = batch.polyval(a, s)
    for i in range(7):
        np.testing.assert_allclose(prod[i], np.polymul(a[i], b[i]), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(summ[i], np.polyadd(a[i], b[i]), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(vals[i], np.polyval(a[i], s), rtol=1e-12)
    # a single polynomial broadcasts against a stack
    np.testing.assert_allclose(batch.polymul([1.0, 2.0], b)[3], np.polymul([1.0, 2.0], b[3]), rtol=1e-12)


def test_batched_roots_are_np_roots() -> None:
    p = RNG.normal(size=(50, 7))
    r = batch.roots(p)
    for i in range(50):
        np.testing.assert_allclose(np.sort_complex(r[i]), np.sort_complex(np.roots(p[i])), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(batch.max_real_part(p), [np.roots(q).real.max() for q in p], rtol=1e-8, atol=1e-10)
    with pytest.raises(ValueError, match="leading coefficient"):
        batch.roots([[0.0, 1.0, 2.0]])


@pytest.mark.parametrize("case", ["thesis-pi", "repeated-poles", "biproper"])
def test_step_responses_match_python_control(case: str) -> None:
    if case == "thesis-pi":
        sys = ct.feedback(pi_tf(THESIS_PI) * roll_tf("thesis-roll"), 1)
    elif case == "repeated-poles":  # (s + 1)^3: the modal formula would break here, ZOH does not
        sys = ct.tf([2.0, 1.0], [1.0, 3.0, 3.0, 1.0])
    else:
        sys = ct.tf([0.5, 1.0, 2.0], [1.0, 2.0, 2.0])
    dt = 0.05
    n = 2001
    y = batch.step_responses(sys.num[0][0], sys.den[0][0], dt, n)
    want = ct.step_response(sys, T=np.arange(n) * dt).outputs.ravel()
    np.testing.assert_allclose(y[0], want, atol=1e-9)


def test_step_stats_match_step_info_to_the_grid() -> None:
    # python-control's step_info interpolates nothing for settling: same definition, so the
    # two agree to one sample (0.05 s); rise time and undershoot to the grid as well.
    sys = ct.feedback(pi_tf(THESIS_PI) * roll_tf("thesis-roll"), 1)
    dt = 0.05
    y = batch.step_responses(sys.num[0][0], sys.den[0][0], dt, 3001)
    s = batch.step_stats(y, dt)
    info = ct.step_info(sys)
    assert s.settling_time_s[0] == pytest.approx(info["SettlingTime"], abs=dt)
    assert s.undershoot_pct[0] == pytest.approx(info["Undershoot"], abs=0.05)
    assert s.rise_time_s[0] == pytest.approx(info["RiseTime"], abs=2 * dt + 0.1)
    assert s.overshoot_pct[0] == pytest.approx(info["Overshoot"], abs=1e-6)
    flat = batch.step_stats(np.ones((1, 10)), dt)
    assert flat.settling_time_s[0] == 0.0
    never = batch.step_stats(np.zeros((1, 10)), dt)
    assert never.settling_time_s[0] == np.inf


def test_margins_on_a_grid_match_python_control() -> None:
    loops = _loops()
    width = max(len(L.den[0][0]) for L in loops)
    num = np.stack([np.pad(L.num[0][0], (width - len(L.num[0][0]), 0)) for L in loops])
    den = np.stack([np.pad(L.den[0][0], (width - len(L.den[0][0]), 0)) for L in loops])
    m = batch.margins(num, den, W)
    for i, L in enumerate(loops):
        ref = loop_margins(L)
        assert m.gain_margin[i] == pytest.approx(ref.gain_margin, rel=1e-4)
        assert m.phase_margin_deg[i] == pytest.approx(ref.phase_margin_deg, abs=0.01)
        assert m.gain_crossover_rad_s[i] == pytest.approx(ref.gain_crossover_rad_s, rel=1e-4)
        assert m.delay_margin_s[i] == pytest.approx(ref.delay_margin_s, rel=1e-3)
    assert m.gain_margin_db[0] == pytest.approx(20 * np.log10(2.33), abs=0.02)


def test_margins_without_crossings() -> None:
    m = batch.margins([[0.1]], [[1.0, 1.0]], W)  # |L| < 1 everywhere, no phase crossover
    assert m.phase_margin_deg[0] == np.inf and m.gain_margin[0] == np.inf and m.delay_margin_s[0] == np.inf
