"""The identification's basis responses (``tools.identify.fit._basis``) against the formula they replace.

``_basis`` finds the discrete transfer functions of the ZOH-sampled controllable canonical form by
hand (denominator ``det(zI - Ad)``, numerators from the Markov parameters); it used scipy's
``ss2tf``, which is kept here as the oracle, as the fit ran it before. Both are also compared with
the sampled system itself, ``(Ad, Bd)`` stepped sample by sample in extended precision.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter, ss2tf

from companion.excitation import Excitation
from protocol.sampling import zoh
from tools.identify.fit import _basis

DT = 0.02
TAU = 0.0495  # the thesis's servo, the lag identify tries besides none
EPS = float(np.finfo(float).eps)

# orders 1-5: in-band roll modes, and slow ones (spiral-like, poles near z = 1 at 50 Hz, the
# ill-conditioned end for a direct-form filter), the last with a triple pole
DENS = {
    "s+0.66": [1.0, 0.66],
    "s+8": [1.0, 8.0],
    "s+0.05": [1.0, 0.05],
    "wn2": [1.0, 1.2, 4.0],
    "wn0.2": [1.0, 0.1, 0.04],
    "s+3,s+10": [1.0, 13.0, 30.0],
    "s+0.5,wn2": np.convolve([1.0, 0.5], [1.0, 1.2, 4.0]).tolist(),
    "s+0.05,wn0.3": np.convolve([1.0, 0.05], [1.0, 0.3, 0.09]).tolist(),
    "wn2,wn0.22": np.convolve([1.0, 0.8, 4.0], [1.0, 0.3, 0.05]).tolist(),
    "s+0.07,s+0.7,wn2": np.convolve(np.convolve([1.0, 0.07], [1.0, 0.7]), [1.0, 0.79, 4.2]).tolist(),
    "wn2,wn0.22,s+0.2": np.convolve(np.convolve([1.0, 0.8, 4.0], [1.0, 0.3, 0.05]), [1.0, 0.2]).tolist(),
    "(s+0.2)^3,wn0.22": np.convolve(np.convolve([1.0, 0.4, 0.04], [1.0, 0.3, 0.05]), [1.0, 0.2]).tolist(),
}
CASES = [pytest.param(den, tau, nz, id=f"{name}-tau{tau:g}-nz{nz}")
         for name, den in DENS.items() for tau in (0.0, TAU) for nz in range(len(den) - 1)]


def _u() -> np.ndarray:
    # a 3-2-1-1 as the companion flies it, 14 s: the estimation part of a 21 s excitation flight
    e = Excitation("3211", 3.0, duration_s=14.0)
    return np.array([e.value_deg(k * DT) for k in range(700)])


def _sampled(den, tau_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    # the old formula's sampled system: (Ad, Bd) of the companion form of den (tau s + 1), and its lead
    full = np.polymul(den, [tau_s, 1.0]) if tau_s > 0 else np.asarray(den, dtype=float)
    lead = float(full[0])
    full = full / lead
    n = len(full) - 1
    a = np.zeros((n, n))
    a[0, :] = -full[1:]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    ad, bd = zoh(a, b, DT)
    return ad, bd, lead


def _ss2tf(den, tau_s: float, nz: int) -> tuple[np.ndarray, np.ndarray, float]:
    # the old formula's transfer functions: ss2tf of the sampled companion form, outputs x_{n-1-i}
    ad, bd, lead = _sampled(den, tau_s)
    n = ad.shape[0]
    c = np.zeros((nz + 1, n))
    for i in range(nz + 1):
        c[i, n - 1 - i] = 1.0
    nums, dend = ss2tf(ad, bd, c, np.zeros((nz + 1, 1)))
    return nums, dend, lead


def _basis_ss2tf(den, tau_s: float, u: np.ndarray, nz: int) -> np.ndarray:
    # the formula _basis replaced, as it was (ss2tf on the sampled companion form, then lfilter)
    nums, dend, lead = _ss2tf(den, tau_s, nz)
    return np.column_stack([lfilter(nums[i], dend, u) for i in range(nz + 1)]) / lead


def _basis_stepped(den, tau_s: float, u: np.ndarray, nz: int) -> np.ndarray:
    # the sampled system itself, x[k+1] = Ad x[k] + Bd u[k], output i = x_{n-1-i}[k]: no polynomial
    # in between, and in np.longdouble (where that is wider than a double) for a further margin
    ad, bd, lead = _sampled(den, tau_s)
    n = ad.shape[0]
    adl, bdl = ad.astype(np.longdouble), bd[:, 0].astype(np.longdouble)
    x = np.zeros(n, dtype=np.longdouble)
    rows = n - 1 - np.arange(nz + 1)
    out = np.empty((len(u), nz + 1), dtype=np.longdouble)
    for k, uk in enumerate(u):
        out[k] = x[rows]
        x = adl @ x + bdl * np.longdouble(uk)
    return (out / np.longdouble(lead)).astype(float)


def _tolerance(den, tau_s: float, u: np.ndarray, scale: np.ndarray) -> np.ndarray:
    # Relative to each response's scale [max |response|]: 1e-9, plus ten times the rounding floor of
    # the direct-form filter both formulas end in (lfilter on a(z) = det(zI - Ad), poles near z = 1 at
    # 50 Hz). The floor is measured: how far the old formula's response moves when its coefficients
    # are rounded the other way, by one unit in the last place of a's coefficients, in a and in the
    # numerators (ss2tf has them as differences of two polynomials of a's size, so they carry that
    # absolute rounding). It is ~1e-13 of the response at order 1 and 1e-4 and more at order 5 behind
    # the lag, where neither formula can be closer to the other or to the sampled system. Over these
    # cases and 300 random denominators the two differed by at most twice the floor.
    nums, a, lead = _ss2tf(den, tau_s, scale.size - 1)
    base = np.column_stack([lfilter(b, a, u) for b in nums])
    rng = np.random.default_rng(0)
    floor = np.zeros(scale.size)
    for _ in range(3):
        a2 = a * (1.0 + EPS * rng.choice([-1.0, 1.0], a.size))
        moved = np.column_stack([lfilter(b + EPS * np.abs(a) * rng.choice([-1.0, 1.0], a.size), a2, u) for b in nums])
        floor = np.maximum(floor, np.max(np.abs(moved - base), axis=0) / (abs(lead) * scale))
    return 1e-9 + 10.0 * floor


@pytest.mark.parametrize(("den", "tau_s", "nz"), CASES)
def test_basis_matches_the_ss2tf_formula(den, tau_s: float, nz: int) -> None:
    u = _u()
    new = _basis(np.asarray(den, dtype=float), tau_s, u, DT, nz)
    old = _basis_ss2tf(den, tau_s, u, nz)
    assert new.shape == old.shape == (len(u), nz + 1)
    scale = np.max(np.abs(old), axis=0)
    err = np.max(np.abs(new - old), axis=0) / scale
    tol = _tolerance(den, tau_s, u, scale)
    assert np.all(err <= tol), (err, tol)


@pytest.mark.parametrize(("den", "tau_s", "nz"), CASES)
def test_basis_is_the_sampled_system_within_its_rounding(den, tau_s: float, nz: int) -> None:
    # the same bound against the sampled system stepped by itself: the hand-written transfer functions
    # are that system, not merely close to ss2tf's
    u = _u()
    new = _basis(np.asarray(den, dtype=float), tau_s, u, DT, nz)
    ref = _basis_stepped(den, tau_s, u, nz)
    scale = np.max(np.abs(ref), axis=0)
    err = np.max(np.abs(new - ref), axis=0) / scale
    tol = _tolerance(den, tau_s, u, scale)
    assert np.all(err <= tol), (err, tol)
