"""The realisation's numpy balancing and Riccati solver (:mod:`companion.design._linalg`) against scipy.linalg's.

Captured where the realisation calls them, for every kind and built-in model at three loop
periods, and on random matrices. Balancing is scipy's ``matrix_balance`` scaling to the bit (the
same LAPACK algorithm, line for line). The Riccati solution's oracle is the equation itself: its
residual within 1e-14 of the equation's largest term (measured worst 3.4e-16). scipy's
``solve_discrete_are`` is a second, weaker oracle: its own residual reaches 8e-8 on the thesis FFC's
seven states (f16-lateral, 5 ms), so it is compared to 1e-6 (measured difference at most 2.4e-8,
on that equation).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

import companion.design.realise as realise_module
from companion.controller import ControllerKind, ControllerSpec, build_controller
from companion.design._linalg import balance_scaling, solve_discrete_are
from companion.design.models import Model
from companion.registry import kind_name

RESIDUAL_RTOL = 1e-14
SCIPY_RTOL = 1e-6


def _captured() -> tuple[dict[str, np.ndarray], dict[str, tuple[np.ndarray, ...]]]:
    balanced: dict[str, np.ndarray] = {}
    riccati: dict[str, tuple[np.ndarray, ...]] = {}
    label = [""]

    def balance(a):
        balanced[f"{label[0]}#{len(balanced)}"] = np.array(a)
        return balance_scaling(a)

    def dare(a, b, q, r, s=None):
        riccati[f"{label[0]}#{len(riccati)}"] = (np.array(a), np.array(b), np.array(q), np.array(r), np.array(s))
        return solve_discrete_are(a, b, q, r, s)

    mp = pytest.MonkeyPatch()
    mp.setattr(realise_module, "balance_scaling", balance)
    mp.setattr(realise_module, "solve_discrete_are", dare)
    try:
        for kind in ControllerKind:
            if kind is ControllerKind.PLAN:
                continue  # its realisation is pi-ffc's (the kind itself starts a solver process)
            for m in Model:
                if kind is ControllerKind.FF_2DOF and m is not Model.THESIS_ROLL:
                    continue
                for dt in (0.005, 0.02, 0.05):
                    label[0] = f"{kind_name(kind)}-{m.value}-{dt:g}"
                    build_controller(ControllerSpec(kind, model=m.value), dt)
    finally:
        mp.undo()
    return balanced, riccati


BALANCED, RICCATI = _captured()


def test_every_kind_was_captured() -> None:
    names = {k.split("#")[0] for k in RICCATI}
    assert {"pi-ffc-thesis-roll-0.02", "pi-ffc-thesis-thesis-roll-0.02", "pid-f16-lateral-0.02"} <= names
    assert len(BALANCED) >= 20 and len(RICCATI) >= 20


def _scipy_scaling(a: np.ndarray) -> np.ndarray:
    return sla.matrix_balance(a, permute=False, separate=True)[1][0]


@pytest.mark.parametrize("name", sorted(BALANCED))
def test_balancing_is_scipys_on_the_flights_matrices(name: str) -> None:
    a = BALANCED[name]
    np.testing.assert_array_equal(balance_scaling(a), _scipy_scaling(a))


def test_balancing_is_scipys_on_random_matrices() -> None:
    # companion matrices with coefficients over eight decades, and full matrices over six
    rng = np.random.default_rng(0)
    for _ in range(2000):
        n = int(rng.integers(1, 9))
        if rng.random() < 0.7:
            coeffs = rng.standard_normal(n) * 10.0 ** rng.uniform(-4, 4, n)
            a = np.r_[-coeffs[None, :], np.eye(n - 1, n)]
        else:
            a = rng.standard_normal((n, n)) * 10.0 ** rng.uniform(-3, 3, (n, n))
        np.testing.assert_array_equal(balance_scaling(a), _scipy_scaling(a))


def test_balancing_rejects_what_scipy_rejects() -> None:
    for bad in (np.array([[1.0, np.nan], [0.0, 1.0]]), np.ones((2, 3))):
        with pytest.raises(ValueError):
            balance_scaling(bad)
    assert balance_scaling(np.zeros((0, 0))).shape == (0,)


def _residual(a, b, q, r, s, x) -> float:
    # the equation's residual relative to its largest term (the rounding any solution leaves)
    k = np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a + s.T)
    terms = (a.T @ x @ a, (a.T @ x @ b + s) @ k, q, x)
    res = terms[0] - terms[1] + terms[2] - terms[3]
    return float(np.abs(res).max() / max(float(np.abs(t).max()) for t in terms))


@pytest.mark.parametrize("name", sorted(RICCATI))
def test_riccati_on_the_flights_equations(name: str) -> None:
    a, b, q, r, s = RICCATI[name]
    x = solve_discrete_are(a, b, q, r, s)
    # oracle 1: the equation, to 1e-14 of the solution; the solution is symmetric and stabilising
    assert _residual(a, b, q, r, s, x) <= RESIDUAL_RTOL
    assert np.array_equal(x, x.T)
    k = np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a + s.T)
    assert np.abs(np.linalg.eigvals(a - b @ k)).max() < 1.0
    # oracle 2: scipy's solution, to 1e-6 (its own residual, module docstring)
    want = sla.solve_discrete_are(a, b, q, r, s=s)
    assert np.abs(x - want).max() <= SCIPY_RTOL * np.abs(want).max()


def test_riccati_on_random_equations() -> None:
    # controllable, random (A unstable in places) with positive definite Q and R and a cross term
    # small enough that Q - S R^-1 S' stays positive semi-definite; solutions up to ~1e4. Residual
    # within 1e-11 of the largest term (measured worst 1.8e-12; scipy's on the same: 1.2e-12), and
    # scipy's solution to 1e-9 (measured 1.3e-11)
    rng = np.random.default_rng(5)
    for _ in range(200):
        n, m = int(rng.integers(1, 7)), int(rng.integers(1, 3))
        a = rng.standard_normal((n, n)) * 0.6
        b = rng.standard_normal((n, m))
        g = rng.standard_normal((n, n))
        q = g @ g.T + 0.1 * np.eye(n)
        h = rng.standard_normal((m, m))
        r = h @ h.T + 0.5 * np.eye(m)
        s = 0.1 * rng.standard_normal((n, m))
        if np.linalg.eigvalsh(q - s @ np.linalg.solve(r, s.T)).min() < 0.0:
            continue
        x = solve_discrete_are(a, b, q, r, s)
        assert _residual(a, b, q, r, s, x) <= 1e-11
        want = sla.solve_discrete_are(a, b, q, r, s=s)
        assert np.abs(x - want).max() <= 1e-9 * np.abs(want).max()


def test_riccati_without_a_stabilising_solution_raises() -> None:
    # an integrator neither the input nor the weight reaches: its eigenvalue 1 stays in any closed
    # loop. scipy returns a solution that leaves it there; this raises
    a = np.array([[1.0, 0.0], [0.0, 0.5]])
    b = np.array([[0.0], [1.0]])
    with pytest.raises(np.linalg.LinAlgError, match="stabilising"):
        solve_discrete_are(a, b, np.diag([0.0, 1.0]), np.eye(1))
    x = sla.solve_discrete_are(a, b, np.diag([0.0, 1.0]), np.eye(1))
    k = np.linalg.solve(np.eye(1) + b.T @ x @ b, b.T @ x @ a)
    assert np.abs(np.linalg.eigvals(a - b @ k)).max() == pytest.approx(1.0)
