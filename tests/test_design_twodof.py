"""Two-degree-of-freedom controller u = K (F r - y): closed form, block diagram, two-input realisation."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from tools.design.compensators import pi_ffc_controller_tfs
from tools.design.models import roll_tf
from tools.design.realise import realisation_ss
from tools.design.twodof import (
    TwoDOFParams,
    prefilter_polys,
    prefilter_tf,
    realise_two_dof,
    two_dof_closed_form,
    two_dof_true_roll,
)

W = np.geomspace(1e-3, 10, 300)
P = TwoDOFParams(kp=0.499, ki=0.0339, beta=0.651, tz=3.37, tp=2.58, zeta=0.694)
DT = 0.02


def _fr(sys: ct.TransferFunction) -> np.ndarray:
    return np.asarray(sys(1j * W), dtype=complex).ravel()


@pytest.fixture(scope="module")
def g() -> ct.TransferFunction:
    return roll_tf("thesis-roll")


def test_prefilter_has_unit_dc_gain_and_rejects_bad_values() -> None:
    assert prefilter_tf(3.0, 2.0, 0.7).dcgain() == pytest.approx(1.0)
    n, d = prefilter_polys(0.0, 0.0, 1.0)
    assert n.tolist() == [1.0] and d.tolist() == [1.0]
    for bad in [(-1.0, 1.0, 1.0), (1.0, 1.0, 0.0), (1.0, 0.0, 1.0)]:
        with pytest.raises(ValueError):
            prefilter_polys(*bad)


def test_closed_form_is_the_block_diagram(g: ct.TransferFunction) -> None:
    # u = K (F r - y) = K e + K (F - 1) r; reference -> true roll = F K G / (1 + K G).
    cf = two_dof_closed_form(P, g)
    k, _ = pi_ffc_controller_tfs(P.kp, P.ki, g, P.beta)
    f = prefilter_tf(P.tz, P.tp, P.zeta)
    np.testing.assert_allclose(_fr(ct.tf(cf["u"], cf["den"])), _fr(k), rtol=1e-9)
    np.testing.assert_allclose(_fr(ct.tf(cf["u_r"], cf["den"])), _fr(k * (f - 1)), rtol=1e-8, atol=1e-12)
    t_bd = f * ct.feedback(k * g, 1)
    t_cf = ct.feedback(g, ct.tf(cf["u"], cf["den"])) * (ct.tf(cf["u"], cf["den"]) + ct.tf(cf["u_r"], cf["den"]))
    np.testing.assert_allclose(_fr(t_cf), _fr(t_bd), rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(_fr(two_dof_true_roll(P, g)), _fr(t_bd), rtol=1e-7, atol=1e-12)
    assert two_dof_true_roll(P, g).dcgain() == pytest.approx(1.0, abs=1e-9), "integral action kept"


def test_without_prefilter_it_is_pi_ffc(g: ct.TransferFunction) -> None:
    p = TwoDOFParams(kp=0.5, ki=0.034, beta=0.5, tz=0.0, tp=0.0, zeta=1.0)
    cf = two_dof_closed_form(p, g)
    assert not np.any(cf["u_r"])
    k, _ = pi_ffc_controller_tfs(0.5, 0.034, g, 0.5)
    np.testing.assert_allclose(_fr(ct.tf(cf["u"], cf["den"])), _fr(k), rtol=1e-9)


def test_two_input_realisation(g: ct.TransferFunction) -> None:
    cf = two_dof_closed_form(P, g)
    r = realise_two_dof({"u": cf["k_u"], "w": cf["k_w"], "e_aug": cf["k_e_aug"]}, cf["k_den"],
                        cf["f_num"], cf["f_den"], DT)
    n = r.a.shape[0]
    assert r.b.shape == (n, 2) and r.d.shape == (4, 2) and r.outputs == ("u", "w", "e_aug", "r_f")
    assert r.n_prefilter == 2 and n == 2 + len(cf["k_den"]) - 1
    # Continuous: r -> u is K F and y -> u is -K.
    k, _ = pi_ffc_controller_tfs(P.kp, P.ki, g, P.beta)
    f = prefilter_tf(P.tz, P.tp, P.zeta)
    sys = realisation_ss(r)
    got_r = np.array([complex(np.asarray(sys[0, 0](1j * w)).ravel()[0]) for w in W[::10]])
    got_y = np.array([complex(np.asarray(sys[0, 1](1j * w)).ravel()[0]) for w in W[::10]])
    np.testing.assert_allclose(got_r, np.asarray((k * f)(1j * W[::10])).ravel(), rtol=1e-7)
    np.testing.assert_allclose(got_y, -np.asarray(k(1j * W[::10])).ravel(), rtol=1e-7)
    # Discrete: Tustin of K F (warped frequencies), u row.
    wd = np.array([0.05, 0.5, 2.0])
    z = np.exp(1j * wd * DT)
    hd = np.array([(r.c[0] @ np.linalg.solve(zz * np.eye(n) - r.a, r.b[:, 0])).item() + r.d[0, 0] for zz in z])
    wc = 2 / DT * np.tan(wd * DT / 2)
    np.testing.assert_allclose(hd, np.asarray((k * f)(1j * wc)).ravel(), rtol=1e-7)
    # Anti-windup on K's states only: A - H C_u is block triangular and stable.
    assert not np.any(r.h[:2])
    ev = np.linalg.eigvals(r.a - r.h @ r.c[[0], :])
    assert np.max(np.abs(ev)) < 1.0
    for pole in np.linalg.eigvals(r.a[:2, :2]):  # the pre-filter's poles, untouched
        assert np.min(np.abs(ev - pole)) < 1e-9
    # x_ref: a steady state at r = y = 1 with zero output; x1 holds u = 1 at r = y = 0.
    inp = np.array([1.0, 1.0])
    np.testing.assert_allclose(r.a @ r.x_ref + r.b @ inp, r.x_ref, atol=1e-12)
    assert (r.c[0] @ r.x_ref + r.d[0] @ inp) == pytest.approx(0.0, abs=1e-12)
    assert (r.c[3] @ r.x_ref + r.d[3] @ inp) == pytest.approx(1.0, abs=1e-12), "r_f settled on r"
    np.testing.assert_allclose(r.a @ r.x1, r.x1, atol=1e-9)
    assert (r.c[0] @ r.x1) == pytest.approx(1.0, abs=1e-12)


def test_realisation_without_prefilter_has_no_extra_state(g: ct.TransferFunction) -> None:
    p = TwoDOFParams(kp=0.5, ki=0.034, beta=0.5, tz=0.0, tp=0.0, zeta=1.0)
    cf = two_dof_closed_form(p, g)
    r = realise_two_dof({"u": cf["k_u"], "w": cf["k_w"], "e_aug": cf["k_e_aug"]}, cf["k_den"],
                        cf["f_num"], cf["f_den"], DT)
    assert r.n_prefilter == 0 and r.a.shape[0] == len(cf["k_den"]) - 1
    # K's outputs depend on r - y only; r_f is r itself.
    np.testing.assert_allclose(r.b[:, 0], -r.b[:, 1], atol=1e-15)
    np.testing.assert_allclose(r.d[:3, 0], -r.d[:3, 1], atol=1e-15)
    np.testing.assert_allclose(r.d[3], [1.0, 0.0])
