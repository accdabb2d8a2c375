"""Realisation: SIMO state space, one-time discretisation, anti-windup gain, bumpless reset."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.signal as sig

from companion.design.realise import DiscretisationMethod, properise, realise
from tools.design.compensators import pi_ffc_closed_form
from tools.design.ffc import ffc_closed_form, ffc_split
from tools.design.models import roll_tf
from tools.design.realise import continuous_ss, realisation_ss

W = np.geomspace(1e-3, 10, 200)


def _cases() -> dict[str, tuple[dict[str, np.ndarray], np.ndarray]]:
    g = roll_tf("thesis-roll")
    ffc = ffc_closed_form([0.223, 0.0143], [1.0, 0.0], ffc_split(g), 100.0)
    pf = pi_ffc_closed_form(0.5, 0.034, g, 0.5)
    return {
        "pi": ({"u": np.array([0.223, 0.0143]), "w": np.zeros(1)}, np.array([1.0, 0.0])),
        "pi-ffc-thesis": ({"u": ffc["u"], "w": ffc["w"], "v": ffc["v"]}, ffc["den"]),
        "pi-ffc": ({"u": pf["u"], "w": pf["w"]}, pf["den"]),
    }


CASES = _cases()


@pytest.mark.parametrize("name", list(CASES))
def test_continuous_realisation_reproduces_each_output(name: str) -> None:
    outputs, den = CASES[name]
    sys = continuous_ss(outputs, den)
    assert sys.ninputs == 1 and sys.noutputs == len(outputs)
    assert sys.nstates == len(den) - 1
    for i, (key, num) in enumerate(outputs.items()):
        want = np.asarray(ct.tf(num, den)(1j * W)).ravel() if np.any(num) else np.zeros(W.size)
        got = np.array([complex(np.asarray(sys[i, 0](1j * w)).ravel()[0]) for w in W])
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-12, err_msg=key)


def test_pi_with_ki_zero_is_a_pure_gain() -> None:
    sys = continuous_ss({"u": [2.0, 0.0], "w": [0.0]}, [1.0, 0.0])
    assert sys.nstates == 0
    np.testing.assert_allclose(np.asarray(sys.D).ravel(), [2.0, 0.0])


@pytest.mark.parametrize("name", list(CASES))
def test_tustin_is_scipy_bilinear_once(name: str) -> None:
    outputs, den = CASES[name]
    r = realise(outputs, den, 0.02)
    a, b, c, d = (np.asarray(m) for m in ct.ssdata(realisation_ss(r)))
    ad, bd, cd, dd, _ = sig.cont2discrete((a, b, c, d), 0.02, method="bilinear")
    np.testing.assert_array_equal(r.a, ad)
    np.testing.assert_array_equal(r.d, dd)
    assert r.method is DiscretisationMethod.TUSTIN and r.dt_s == 0.02
    # Discrete frequency response = continuous one at the warped frequency.
    wd = np.array([0.05, 0.5, 2.0])
    z = np.exp(1j * wd * 0.02)
    hd = np.array([(r.c[0] @ np.linalg.solve(zz * np.eye(len(r.a)) - r.a, r.b)).item() + r.d[0, 0] for zz in z])
    wc = 2 / 0.02 * np.tan(wd * 0.02 / 2)
    hc = np.asarray(ct.tf(outputs["u"], den)(1j * wc)).ravel()
    np.testing.assert_allclose(hd, hc, rtol=1e-8)


@pytest.mark.parametrize("name", list(CASES))
def test_antiwindup_observer_is_stable(name: str) -> None:
    outputs, den = CASES[name]
    r = realise(outputs, den, 0.02)
    ev = np.linalg.eigvals(r.a - r.h @ r.c[[0], :])
    assert np.max(np.abs(ev)) < 1.0
    if name == "pi-ffc-thesis":
        # Hanus' H = B / D_u would leave Tustin's zero at z = -1 as an undamped mode.
        hanus = np.linalg.eigvals(r.a - r.b @ r.c[[0], :] / r.d[0, 0])
        assert np.min(np.abs(hanus + 1.0)) < 1e-6
        assert np.min(np.abs(ev + 1.0)) > 0.5
    if name == "pi":
        # Back-calculation: the tracking pole lies between Ti = kp/ki (Hanus) and 2 Ti.
        ti = 0.223 / 0.0143
        assert np.exp(-0.02 / ti) <= ev[0].real <= np.exp(-0.02 / (2 * ti))


@pytest.mark.parametrize("name", list(CASES))
def test_bumpless_direction(name: str) -> None:
    outputs, den = CASES[name]
    r = realise(outputs, den, 0.02)
    assert (r.c[0] @ r.x1).item() == pytest.approx(1.0, abs=1e-12)
    if name != "pi-ffc-thesis":  # integrating controllers: a true steady state
        np.testing.assert_allclose(r.a @ r.x1, r.x1, atol=1e-9)


def test_properise_adds_a_filter_only_when_needed() -> None:
    nums, den = properise({"u": [1.0, 2.0, 3.0]}, [1.0, 1.0], 0.01)
    assert len(den) == 3 and np.allclose(den, np.polymul([1.0, 1.0], [0.01, 1.0]))
    nums2, den2 = properise({"u": [1.0, 2.0]}, [1.0, 1.0], 0.01)
    np.testing.assert_array_equal(den2, [1.0, 1.0])
    with pytest.raises(ValueError, match="improper"):
        continuous_ss({"u": [1.0, 2.0, 3.0]}, [1.0, 1.0])


def test_bad_period_rejected() -> None:
    outputs, den = CASES["pi"]
    for dt in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="dt_s"):
            realise(outputs, den, dt)
