"""pi-ffc: the zero-DC-gain parallel compensator, its closed form and its TRUE-roll response."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from tools.design.analysis import loop_margins, step_metrics
from tools.design.compensators import (
    PI_FFC_F16,
    PI_FFC_THESIS_ROLL,
    evaluate_pi_ffc,
    parallel_compensator,
    pi_ffc_closed_form,
    pi_ffc_controller_tfs,
    pi_ffc_params,
    pi_ffc_true_roll,
    reflect_rhp_zeros,
    slowest_real_pole,
    tune_pi_ffc,
)
from tools.design.models import roll_tf
from tools.design.pi import F16_PI, THESIS_PI, pi_tf

W = np.geomspace(1e-3, 1e3, 300)
THESIS_PI_TRUE_SETTLING_S = 18.14  # docs/design.md section 4 (python-control)
ONE_RHP_ZERO = ct.tf(np.polymul([-1.0, 1.0], [1.0, 3.0]), np.polymul([1.0, 0.5], [1.0, 0.8, 4.0]))


def _fr(sys: ct.TransferFunction) -> np.ndarray:
    return np.asarray(sys(1j * W), dtype=complex).ravel()


@pytest.fixture(scope="module")
def g() -> ct.TransferFunction:
    return roll_tf("thesis-roll")


@pytest.mark.parametrize("plant", [roll_tf("thesis-roll"), ONE_RHP_ZERO], ids=["thesis-roll", "one-rhp-zero"])
def test_reflection_keeps_magnitude_and_dc_gain(plant: ct.TransferFunction) -> None:
    gmp = reflect_rhp_zeros(plant)
    assert np.all(gmp.zeros().real < 0), "minimum phase"
    np.testing.assert_allclose(np.abs(_fr(gmp)), np.abs(_fr(plant)), rtol=1e-9)
    assert gmp.dcgain() == pytest.approx(plant.dcgain(), rel=1e-12), "same DC gain (sign too)"
    np.testing.assert_allclose(gmp.poles(), plant.poles())
    gp = parallel_compensator(plant, 1.0)
    assert gp.num[0][0][-1] == 0.0, "Gp(0) = 0 exactly"


def test_closed_form_is_C_over_1_plus_C_Gp_and_keeps_the_integrator(g: ct.TransferFunction) -> None:
    p = PI_FFC_THESIS_ROLL
    c = ct.tf([p.kp, p.ki], [1, 0])
    gp = parallel_compensator(g, p.beta)
    k_u, k_w = pi_ffc_controller_tfs(p.kp, p.ki, g, p.beta)
    np.testing.assert_allclose(_fr(k_u), _fr(ct.feedback(c, gp)), rtol=1e-8)
    np.testing.assert_allclose(_fr(k_w), _fr(gp * ct.feedback(c, gp)), rtol=1e-8)
    assert np.min(np.abs(k_u.poles())) < 1e-12, "pole at 0: integral action on the true error"
    cf = pi_ffc_closed_form(p.kp, p.ki, g, p.beta)
    assert len(cf["u"]) == len(cf["den"]), "biproper, no filter needed"
    # The true roll: no steady-state error; equal to C G / (1 + C (G + Gp)).
    t_true = ct.feedback(k_u * g, 1)
    np.testing.assert_allclose(_fr(t_true), _fr(pi_ffc_true_roll(p.kp, p.ki, g, p.beta)), rtol=1e-7)
    assert t_true.dcgain() == pytest.approx(1.0, abs=1e-9)


def test_default_design_beats_thesis_pi_on_true_roll_with_margins(g: ct.TransferFunction) -> None:
    # The brief: settle with no steady-state error, beat the thesis PI's true-roll
    # settling time (18.1 s), keep PM >= 45 deg and GM >= 6 dB on the loop K G.
    p = PI_FFC_THESIS_ROLL
    k_u, k_w = pi_ffc_controller_tfs(p.kp, p.ki, g, p.beta)
    t_true = ct.feedback(k_u * g, 1)
    info = step_metrics(t_true)
    assert info["SettlingTime"] < THESIS_PI_TRUE_SETTLING_S - 3.0
    assert info["SettlingTime"] == pytest.approx(14.37, rel=0.03)
    assert info["Undershoot"] == pytest.approx(57.0, rel=0.03), "the price: more undershoot"
    assert info["SteadyStateValue"] == pytest.approx(1.0)
    t = np.linspace(0, 300, 3001)
    assert ct.step_response(t_true, T=t).outputs.ravel()[-1] == pytest.approx(1.0, abs=1e-4)
    m = loop_margins(k_u * g)
    assert m.phase_margin_deg >= 45.0 and m.gain_margin_db >= 6.0
    assert m.delay_margin_s > 0.5
    # Augmented output y + w: no undershoot at all.
    aug = ct.minreal(t_true + k_w * ct.feedback(1, k_u * g), verbose=False)
    ainfo = step_metrics(aug)
    assert ainfo["Undershoot"] == pytest.approx(0.0, abs=1e-6)
    assert ainfo["SteadyStateValue"] == pytest.approx(1.0, abs=1e-5)
    # The fast evaluator agrees with python-control's step_info.
    d = evaluate_pi_ffc(p, g)
    assert d is not None
    assert d.settling_time_s == pytest.approx(info["SettlingTime"], abs=0.1)
    assert d.undershoot_pct == pytest.approx(info["Undershoot"], abs=0.3)  # different time grids


def test_thesis_pi_is_the_beta_0_case(g: ct.TransferFunction) -> None:
    # pi-ffc with beta = 0 is the plain PI: same true roll as feedback(C G, 1).
    k_u, k_w = pi_ffc_controller_tfs(THESIS_PI.kp, THESIS_PI.ki, g, 0.0)
    np.testing.assert_allclose(_fr(k_u), _fr(pi_tf(THESIS_PI)), rtol=1e-9)
    assert not np.any(pi_ffc_closed_form(THESIS_PI.kp, THESIS_PI.ki, g, 0.0)["w"])


def test_full_reflection_tends_to_the_all_pass(g: ct.TransferFunction) -> None:
    # Why beta = 1 is not the default: at high gain the true roll tends to G / Gmp, an
    # all-pass whose step settles (2 %) after 19.4 s.
    a = ct.minreal(g / reflect_rhp_zeros(g), verbose=False)
    np.testing.assert_allclose(np.abs(_fr(a)), 1.0, rtol=1e-9)
    assert step_metrics(a, np.linspace(0, 60, 60001))["SettlingTime"] == pytest.approx(19.41, abs=0.02)


def test_tuner_reproduces_the_default(g: ct.TransferFunction) -> None:
    d = tune_pi_ffc(g)
    assert d.params.beta == pytest.approx(PI_FFC_THESIS_ROLL.beta)
    assert d.params.kp == pytest.approx(PI_FFC_THESIS_ROLL.kp, rel=0.05)
    assert d.params.ki / d.params.kp == pytest.approx(slowest_real_pole(g), rel=1e-9)
    assert slowest_real_pole(g) == pytest.approx(0.06798, abs=1e-5)
    assert d.margins is not None and d.margins.gain_margin_db >= 6.0 and d.margins.phase_margin_deg >= 45.0
    assert d.settling_time_s < THESIS_PI_TRUE_SETTLING_S


def test_f16_has_no_rhp_zero_so_pi_ffc_is_its_pi() -> None:
    g = roll_tf("f16-lateral")
    assert not np.any(parallel_compensator(g).num[0][0])
    assert pi_ffc_params("f16-lateral") == PI_FFC_F16
    cf = pi_ffc_closed_form(F16_PI.kp, F16_PI.ki, g, 1.0)
    np.testing.assert_array_equal(cf["den"], [1.0, 0.0])
    assert pi_ffc_params("thesis-roll") == PI_FFC_THESIS_ROLL


def test_second_plant_with_one_rhp_zero_tracks() -> None:
    k_u, _ = pi_ffc_controller_tfs(0.2, 0.1, ONE_RHP_ZERO, 1.0)
    t_true = ct.feedback(k_u * ONE_RHP_ZERO, 1)
    assert np.all(t_true.poles().real < 0)
    assert t_true.dcgain() == pytest.approx(1.0, abs=1e-9)
