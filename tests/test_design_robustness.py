"""Robust stability: the vectorised Monte-Carlo against python-control, the vertices, the worst-case search."""

from __future__ import annotations

import time

import control as ct
import numpy as np
import pytest

from companion.controller import ControllerKind, ControllerSpec, closed_form
from tools.design import batch
from tools.design import robustness as rb
from tools.design.ffc import ffc_controller_tfs, ffc_loop, ffc_split
from tools.design.models import roll_tf
from tools.design.pi import THESIS_PI, pi_tf

POLE_TOL = 1e-9  # same polynomial, two root finders


@pytest.fixture(scope="module")
def g() -> ct.TransferFunction:
    return roll_tf("thesis-roll")


@pytest.fixture(scope="module")
def ffc_char(g: ct.TransferFunction) -> rb.CharacteristicFn:
    return rb.ffc_characteristic(g, THESIS_PI.kp, THESIS_PI.ki)


def _ffc_loop_pc(g: ct.TransferFunction, p: np.ndarray) -> ct.TransferFunction:
    s = ffc_split(g, (p[0], p[1]), (p[2], p[3]))
    return ffc_controller_tfs(pi_tf(THESIS_PI), s, p[4])[0] * g


def _plant(p: np.ndarray) -> ct.TransferFunction:
    return ct.tf(p[:4], np.r_[1.0, p[4:]])


def test_boxes() -> None:
    # Appendix B: a1 = 5, a2 = 1, b1 = 6, b2 = 8 (section 4.4: 10) +-20 %, L = 100 +-50 %.
    b = rb.THESIS_BOX
    assert b.names == ("a1", "a2", "b1", "b2", "L")
    np.testing.assert_allclose(b.lower, [4.0, 0.8, 4.8, 8.0, 50.0])
    np.testing.assert_allclose(b.upper, [6.0, 1.2, 7.2, 12.0, 150.0])
    assert rb.APPENDIX_B_BOX.nominal[3] == 8.0
    v = b.vertices()
    assert v.shape == (32, 5) and np.all(np.abs(b.normalised(v)) == 1.0)
    s = b.sample(1000, seed=3)
    assert np.all((s >= b.lower) & (s <= b.upper))
    np.testing.assert_array_equal(s, b.sample(1000, seed=3))
    pb = rb.plant_coefficient_box(roll_tf("thesis-roll"))
    assert pb.names == ("n0", "n1", "n2", "n3", "d1", "d2", "d3", "d4") and pb.vertices().shape == (256, 8)
    np.testing.assert_allclose(pb.nominal, [1.202, -0.3684, -5.064, 1.2685, 1.551, 4.848, 3.25, 0.199])
    assert pb.lower[1] == pytest.approx(-0.3684 * 1.2), "negative coefficients: the box still spans +-20 %"


def test_ffc_characteristic_is_the_flying_loop_and_d1_times_the_thesis_loop(g, ffc_char) -> None:
    nominal = rb.THESIS_BOX.nominal
    char = ffc_char(nominal[None, :])[0]
    np.testing.assert_allclose(np.sort_complex(np.roots(char)),
                               np.sort_complex(ct.feedback(_ffc_loop_pc(g, nominal), 1).poles()), atol=1e-8)
    # = D1 (the plant's complex poles, cancelled by the controller's zeros) times the
    # denominator of the thesis's feedback(C G1 (G2 + L), 1).
    split = ffc_split(g)
    thesis = ffc_loop(pi_tf(THESIS_PI), split, 100.0)
    want = np.polymul(split.g1_den, thesis.den[0][0] / thesis.den[0][0][0])
    np.testing.assert_allclose(char / char[0], want, rtol=1e-8, atol=1e-10)


def test_vectorised_agrees_with_python_control_on_a_subset_and_at_the_vertices(g, ffc_char) -> None:
    mc = rb.monte_carlo(ffc_char, rb.THESIS_BOX, n=10_000, seed=0)
    sub = mc.samples[:40]
    ref = rb.max_real_pole_python_control([_ffc_loop_pc(g, p) for p in sub])
    np.testing.assert_allclose(mc.max_real_rad_s[:40], ref, atol=POLE_TOL)
    vx = rb.vertex_check(ffc_char, rb.THESIS_BOX)
    ref_v = rb.max_real_pole_python_control([_ffc_loop_pc(g, p) for p in vx.vertices])
    np.testing.assert_allclose(vx.max_real_rad_s, ref_v, atol=POLE_TOL)
    # The Monte-Carlo result agrees with the exact vertex check: stable everywhere, and no
    # interior sample is worse than the worst vertex (the box's worst case is a corner).
    assert mc.fraction_stable == 1.0 and vx.all_stable
    assert mc.max_real_rad_s.max() <= vx.max_real_rad_s.max() + 1e-12
    # 10,000 samples, vectorised: well under a second.
    assert mc.seconds < 2.0


def test_worst_case_search_finds_the_worst_vertex(ffc_char) -> None:
    vx = rb.vertex_check(ffc_char, rb.THESIS_BOX)
    wc = rb.worst_case(ffc_char, rb.THESIS_BOX, seed=0, maxiter=30)
    assert wc.max_real_rad_s == pytest.approx(vx.max_real_rad_s.max(), abs=1e-9)
    # a1, a2 at their lower edges, b1, b2 at their upper edges, L at its lower edge.
    np.testing.assert_allclose(rb.THESIS_BOX.normalised(wc.params), [-1, -1, 1, 1, -1], atol=1e-6)
    assert wc.max_real_rad_s < 0.0


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_plant_box_vectorised_matches_python_control(kind: ControllerKind, g) -> None:
    outs, den = closed_form(ControllerSpec(kind))
    box = rb.plant_coefficient_box(g)
    char = rb.plant_characteristic(outs["u"], den, 4)
    x = box.sample(25, seed=5)
    k = ct.tf(outs["u"], den)
    ref = rb.max_real_pole_python_control([k * _plant(p) for p in x])
    np.testing.assert_allclose(batch.max_real_part(char(x)), ref, atol=POLE_TOL)


def test_detects_instability_against_the_gain_margin(g) -> None:
    # An oracle: the thesis PI's gain margin is 2.33 (docs/design.md section 4), so a box of
    # plant gains [0.5, 3] is unstable above 2.33: the fraction stable is (2.33 - 0.5) / 2.5,
    # the worst case sits at 3 and the stability margin factor reaches 2.33 at the box's top.
    num, den = g.num[0][0], g.den[0][0]
    nc = np.array([THESIS_PI.kp, THESIS_PI.ki])

    def char(x: np.ndarray) -> np.ndarray:
        return batch.polyadd(np.polymul([1.0, 0.0], den), x[:, :1] * np.polymul(nc, num)[None, :])

    box = rb.ParameterBox(("k",), np.array([1.75]), np.array([0.5]), np.array([3.0]))
    mc = rb.monte_carlo(char, box, n=20_000, seed=1)
    assert mc.fraction_stable == pytest.approx((2.3284 - 0.5) / 2.5, abs=0.01)
    assert mc.max_real_rad_s[mc.worst_index] > 0.0
    wc = rb.worst_case(char, box, maxiter=20)
    assert wc.params[0] == pytest.approx(3.0) and wc.max_real_rad_s > 0.0
    f, at = rb.stability_margin_factor(char, box, max_factor=1.0)
    assert 1.75 + f * 1.25 == pytest.approx(2.3284, abs=2e-3)
    assert at.max_real_rad_s >= 0.0


def test_vectorised_is_much_faster_than_per_sample_python_control(g, ffc_char) -> None:
    # The closing note reports the measured ratio (about 150x here); the test only asks for 10x.
    x = rb.THESIS_BOX.sample(2000, seed=2)
    t0 = time.perf_counter()
    batch.max_real_part(ffc_char(x))
    vec = (time.perf_counter() - t0) / x.shape[0]
    t0 = time.perf_counter()
    rb.max_real_pole_python_control([_ffc_loop_pc(g, p) for p in x[:30]])
    per = (time.perf_counter() - t0) / 30
    assert per / vec > 10.0
