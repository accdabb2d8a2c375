"""Robust stability over parameter boxes: vectorised Monte-Carlo, vertex check and worst-case search.

A closed loop is stable when every root of its characteristic polynomial has a negative real
part. For a box of uncertain parameters the polynomial's coefficients are assembled for all
samples at once with numpy polynomial arithmetic (:mod:`tools.design.batch`) and all roots
found together as eigenvalues of a stack of companion matrices. The figure of merit of a sample
is the largest real part of its closed-loop poles [rad/s] (below 0: stable).

Two boxes are provided:

- the thesis's (section 4.5, Appendix B): the FFC's Gc zeros a1, a2 and poles b1, b2 +-20 %
  and L +-50 %, around section 4.4's a1 = 5, a2 = 1, b1 = 6, b2 = 10, L = 100 (Appendix B
  writes b2 = 8; :data:`APPENDIX_B_BOX` is that one). These are controller parameters: the
  split ``G Gc = G1 G2`` holds for every sample, and the loop that flies is
  ``K = Gc C / (1 + L C G1)`` around the plant;
- the plant's: every coefficient of the roll model's numerator and denominator (but the
  leading 1) +-20 %, for any controller ``K``.

The thesis's own check (``robstab`` on ``G_total.nominal``) analysed a model with no uncertain
element left, so it proved nothing: MATLAB answered "System is not uncertain" (Figure 4.5.1).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import differential_evolution

from companion.design._poly import poly_from_roots, trim
from companion.design.closed_forms import is_rhp as _is_rhp
from tools.design import batch

from .ffc import THESIS_FFC

__all__ = [
    "ParameterBox",
    "THESIS_BOX",
    "APPENDIX_B_BOX",
    "plant_coefficient_box",
    "CharacteristicFn",
    "ffc_characteristic",
    "plant_characteristic",
    "MonteCarloResult",
    "monte_carlo",
    "VertexResult",
    "vertex_check",
    "WorstCaseResult",
    "worst_case",
    "stability_margin_factor",
    "max_real_pole_python_control",
]

CharacteristicFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""Maps samples ``(B, k)`` of a box to characteristic polynomials ``(B, n + 1)``."""


@dataclass(frozen=True)
class ParameterBox:
    """An axis-aligned box of uncertain parameters.

    Attributes
    ----------
    names : tuple of str
    nominal, lower, upper : ndarray
        Shape ``(k,)`` each, in the parameters' own units.
    """

    names: tuple[str, ...]
    nominal: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]

    @classmethod
    def relative(cls, names: Sequence[str], nominal: ArrayLike, rel: ArrayLike) -> ParameterBox:
        """Box ``nominal * (1 -+ rel)`` (``rel`` a fraction, scalar or per parameter)."""
        nom = np.asarray(nominal, dtype=float)
        r = np.broadcast_to(np.asarray(rel, dtype=float), nom.shape)
        a, b = nom * (1.0 - r), nom * (1.0 + r)
        return cls(tuple(names), nom, np.minimum(a, b), np.maximum(a, b))

    @property
    def dim(self) -> int:
        """Number of parameters."""
        return len(self.names)

    def sample(self, n: int, seed: int = 0) -> NDArray[np.float64]:
        """``n`` samples, uniform in the box, ``(n, k)`` (deterministic for a seed)."""
        rng = np.random.default_rng(seed)
        return self.lower + (self.upper - self.lower) * rng.random((n, self.dim))

    def vertices(self) -> NDArray[np.float64]:
        """All ``2**k`` corners, ``(2**k, k)``."""
        corners = np.array(list(itertools.product((0.0, 1.0), repeat=self.dim)))
        return self.lower + (self.upper - self.lower) * corners

    def normalised(self, x: ArrayLike) -> NDArray[np.float64]:
        """Position in the box, -1 (lower) to +1 (upper) per parameter: +-1 everywhere is a vertex."""
        half = (self.upper - self.lower) / 2.0
        mid = (self.upper + self.lower) / 2.0
        return (np.asarray(x, dtype=float) - mid) / np.where(half > 0, half, 1.0)


THESIS_BOX = ParameterBox.relative(
    ("a1", "a2", "b1", "b2", "L"),
    [THESIS_FFC["a1"], THESIS_FFC["a2"], THESIS_FFC["b1"], THESIS_FFC["b2"], THESIS_FFC["L"]],
    [0.2, 0.2, 0.2, 0.2, 0.5],
)
"""Section 4.5 / Appendix B's box around section 4.4's design: a, b +-20 %, L +-50 %."""

APPENDIX_B_BOX = ParameterBox.relative(("a1", "a2", "b1", "b2", "L"), [5.0, 1.0, 6.0, 8.0, 100.0],
                                       [0.2, 0.2, 0.2, 0.2, 0.5])
"""The same box with Appendix B's b2 = 8 (section 4.4 uses 10)."""


def plant_coefficient_box(plant: ct.TransferFunction, rel: float = 0.2) -> ParameterBox:
    """+-``rel`` on every numerator coefficient and every denominator coefficient but the leading one.

    Names ``n0..`` (numerator, highest power first) and ``d1..`` (denominator after the
    monic leading 1).
    """
    num = trim(plant.num[0][0])
    den = trim(plant.den[0][0])
    num, den = num / den[0], den / den[0]
    names = [f"n{i}" for i in range(num.size)] + [f"d{i}" for i in range(1, den.size)]
    return ParameterBox.relative(names, np.concatenate([num, den[1:]]), rel)


def ffc_characteristic(plant: ct.TransferFunction, kp: float, ki: float) -> CharacteristicFn:
    """Characteristic polynomial of the thesis's FFC loop for samples of (a1, a2, b1, b2, L).

    The loop that flies is ``K = Gc C / (1 + L C G1)`` on the true error around the plant
    ``G = N / D`` (see :mod:`tools.design.ffc`). With ``C = Nc / s``, ``Gc = Na / Db``,
    ``G1 = N1 / D1`` (``N1 = k N_lhp Na``, ``D1`` the plant's complex poles)::

        char = Db (s D1 + L Nc N1) D + Na Nc D1 N

    which is ``D1`` times the thesis's ``feedback(C G1 (G2 + L), 1)`` denominator (the
    controller's zeros cancel the plant's complex poles, stably). Its roots are exactly the
    poles python-control finds for ``feedback(K G, 1)``.

    Parameters
    ----------
    plant : control.TransferFunction
        The roll model.
    kp, ki : float
        The PI's gains [rad/rad], [1/s].

    Returns
    -------
    CharacteristicFn
    """
    num = trim(plant.num[0][0])
    den = trim(plant.den[0][0])
    gain = num[0] / den[0]
    zeros = np.roots(num)
    n_lhp = poly_from_roots([z for z in zeros if not _is_rhp(z)], gain)
    poles = np.roots(den)
    d1 = poly_from_roots([p for p in poles if abs(p.imag) > 1e-12 * max(1.0, abs(p))])
    nc = np.array([kp, ki])
    s_d1 = np.polymul([1.0, 0.0], d1)
    nc_d1_n = np.polymul(np.polymul(nc, d1), num)
    nc_nlhp = np.polymul(nc, n_lhp)

    def char(x: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.atleast_2d(x)
        ones = np.ones(p.shape[0])
        na = batch.polymul(np.stack([ones, p[:, 0]], 1), np.stack([ones, p[:, 1]], 1))
        db = batch.polymul(np.stack([ones, p[:, 2]], 1), np.stack([ones, p[:, 3]], 1))
        inner = batch.polyadd(s_d1, p[:, 4:5] * batch.polymul(nc_nlhp, na))
        return batch.polyadd(batch.polymul(batch.polymul(db, inner), den), batch.polymul(na, nc_d1_n))

    return char


def plant_characteristic(k_num: ArrayLike, k_den: ArrayLike, n_num: int) -> CharacteristicFn:
    """Characteristic polynomial ``Dk D' + Nk N'`` of a fixed controller around sampled plants.

    Parameters
    ----------
    k_num, k_den : array_like
        The controller ``K`` on the true error (e.g. ``closed_form(spec)``'s ``u`` over ``den``).
    n_num : int
        How many of a sample's parameters are numerator coefficients (the rest are the
        denominator's after a leading 1), as :func:`plant_coefficient_box` lays them out.
    """
    kn = trim(k_num)
    kd = trim(k_den)

    def char(x: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.atleast_2d(x)
        num = p[:, :n_num]
        den = np.hstack([np.ones((p.shape[0], 1)), p[:, n_num:]])
        return batch.polyadd(batch.polymul(kd, den), batch.polymul(kn, num))

    return char


def _worst_root(char: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
    lead = np.abs(char[:, 0])
    if np.any(lead == 0.0):
        raise ValueError("a sample's characteristic polynomial drops degree (leading coefficient 0)")
    r = batch.roots(char)
    i = np.argmax(r.real, axis=1)
    worst = r[np.arange(r.shape[0]), i]
    return worst.real, worst


@dataclass(frozen=True)
class MonteCarloResult:
    """Outcome of :func:`monte_carlo`.

    Attributes
    ----------
    samples : ndarray
        ``(n, k)`` parameter samples.
    max_real_rad_s : ndarray
        ``(n,)`` largest closed-loop real part per sample [rad/s].
    fraction_stable : float
        Share of samples with every pole in the open left half plane [-].
    worst_index : int
        Sample with the largest real part.
    worst_pole : complex
        That sample's rightmost pole [rad/s].
    seconds : float
        Wall time of assembling the polynomials and finding every root [s].
    """

    samples: NDArray[np.float64]
    max_real_rad_s: NDArray[np.float64]
    fraction_stable: float
    worst_index: int
    worst_pole: complex
    seconds: float

    @property
    def worst_params(self) -> NDArray[np.float64]:
        """Parameters of the worst sample."""
        return self.samples[self.worst_index]


def monte_carlo(char: CharacteristicFn, box: ParameterBox, n: int = 10_000, seed: int = 0) -> MonteCarloResult:
    """Sample the box uniformly and find every closed-loop pole of every sample at once.

    Parameters
    ----------
    char : CharacteristicFn
        E.g. :func:`ffc_characteristic` or :func:`plant_characteristic`.
    box : ParameterBox
    n : int
        Number of samples.
    seed : int

    Returns
    -------
    MonteCarloResult
    """
    x = box.sample(n, seed)
    t0 = time.perf_counter()
    mr, worst = _worst_root(char(x))
    dt = time.perf_counter() - t0
    i = int(np.argmax(mr))
    return MonteCarloResult(samples=x, max_real_rad_s=mr, fraction_stable=float(np.mean(mr < 0.0)),
                            worst_index=i, worst_pole=complex(worst[i]), seconds=dt)


@dataclass(frozen=True)
class VertexResult:
    """Every vertex of a box, evaluated.

    Attributes
    ----------
    vertices : ndarray
        ``(2**k, k)``.
    max_real_rad_s : ndarray
        ``(2**k,)`` largest closed-loop real part [rad/s].
    all_stable : bool
    worst_index : int
    worst_pole : complex
    """

    vertices: NDArray[np.float64]
    max_real_rad_s: NDArray[np.float64]
    all_stable: bool
    worst_index: int
    worst_pole: complex


def vertex_check(char: CharacteristicFn, box: ParameterBox) -> VertexResult:
    """Closed-loop poles at every vertex of the box (vectorised, like :func:`monte_carlo`)."""
    v = box.vertices()
    mr, worst = _worst_root(char(v))
    i = int(np.argmax(mr))
    return VertexResult(vertices=v, max_real_rad_s=mr, all_stable=bool(np.all(mr < 0.0)), worst_index=i,
                        worst_pole=complex(worst[i]))


@dataclass(frozen=True)
class WorstCaseResult:
    """Outcome of :func:`worst_case`.

    Attributes
    ----------
    params : ndarray
        ``(k,)`` where the rightmost closed-loop pole is furthest right.
    max_real_rad_s : float
        Its real part [rad/s].
    pole : complex
        That pole [rad/s].
    evaluations : int
        Characteristic polynomials evaluated.
    """

    params: NDArray[np.float64]
    max_real_rad_s: float
    pole: complex
    evaluations: int


def worst_case(char: CharacteristicFn, box: ParameterBox, *, seed: int = 0, maxiter: int = 60,
               popsize: int = 15, init: NDArray[np.float64] | None = None) -> WorstCaseResult:
    """Maximise the rightmost closed-loop real part over the box (scipy differential evolution).

    The population is evaluated as one batch per generation (``vectorized=True``) and the
    best point is polished with L-BFGS-B inside the bounds.

    Parameters
    ----------
    char : CharacteristicFn
    box : ParameterBox
    seed : int
    maxiter, popsize : int
        Differential-evolution settings.
    init : ndarray, optional
        Extra starting points ``(m, k)`` (e.g. the Monte-Carlo worst sample and the worst
        vertex) put into the initial population.

    Returns
    -------
    WorstCaseResult
    """
    count = [0]

    def objective(x: NDArray[np.float64]) -> NDArray[np.float64] | float:
        pts = np.asarray(x, dtype=float)
        single = pts.ndim == 1
        p = pts[None, :] if single else pts.T
        count[0] += p.shape[0]
        mr, _ = _worst_root(char(p))
        return float(-mr[0]) if single else -mr

    bounds = list(zip(box.lower, box.upper, strict=True))
    n_pop = popsize * box.dim
    rng = np.random.default_rng(seed)
    pop = box.lower + (box.upper - box.lower) * rng.random((n_pop, box.dim))
    if init is not None:
        extra = np.atleast_2d(init)[:n_pop]
        pop[: extra.shape[0]] = np.clip(extra, box.lower, box.upper)
    res = differential_evolution(objective, bounds, init=pop, maxiter=maxiter, tol=1e-10, seed=seed,
                                 vectorized=True, updating="deferred", polish=True)
    x = np.clip(np.asarray(res.x, dtype=float), box.lower, box.upper)
    mr, worst = _worst_root(char(x[None, :]))
    return WorstCaseResult(params=x, max_real_rad_s=float(mr[0]), pole=complex(worst[0]), evaluations=count[0])


def stability_margin_factor(char: CharacteristicFn, box: ParameterBox, *, max_factor: float | None = None,
                            tol: float = 1e-3, seed: int = 0) -> tuple[float, WorstCaseResult]:
    """How far the box can be scaled about its nominal before the loop can go unstable.

    The analogue of MATLAB's ``robstab`` stability margin (what the thesis meant to compute):
    the largest factor ``f`` such that every point of ``nominal +- f * (half-width)`` is
    stable, found by bisection on :func:`worst_case`. ``f > 1``: the whole box is stable.

    Parameters
    ----------
    char : CharacteristicFn
    box : ParameterBox
    max_factor : float, optional
        Upper end of the search; by default the largest scale that keeps every parameter's
        sign (0.99 / the largest relative half-width).
    tol : float
        Bisection tolerance on ``f``.
    seed : int

    Returns
    -------
    factor : float
        The margin (``max_factor`` itself when no instability was found up to it).
    worst : WorstCaseResult
        The worst case at ``factor`` (the destabilising point when ``factor < max_factor``).
    """
    half = (box.upper - box.lower) / 2.0
    mid = (box.upper + box.lower) / 2.0
    if max_factor is None:
        rel = np.max(half / np.maximum(np.abs(mid), 1e-300))
        max_factor = 0.99 / rel if rel > 0 else 1.0

    def scaled(f: float) -> ParameterBox:
        return ParameterBox(box.names, box.nominal, mid - f * half, mid + f * half)

    def worst_at(f: float) -> WorstCaseResult:
        b = scaled(f)
        v = vertex_check(char, b)
        return worst_case(char, b, seed=seed, maxiter=30, init=v.vertices[[v.worst_index]])

    top = worst_at(max_factor)
    if top.max_real_rad_s < 0.0:
        return float(max_factor), top
    lo, hi, at_hi = 0.0, float(max_factor), top
    while hi - lo > tol:
        mid_f = 0.5 * (lo + hi)
        w = worst_at(mid_f)
        if w.max_real_rad_s < 0.0:
            lo = mid_f
        else:
            hi, at_hi = mid_f, w
    return lo, at_hi


def max_real_pole_python_control(loops: Sequence[ct.TransferFunction]) -> NDArray[np.float64]:
    """The reference path: ``max(real(feedback(L, 1).poles()))`` per loop, one python-control call each.

    Used to check the vectorised path on a subset of samples and at the vertices, and to
    measure how much faster the vectorised path is.
    """
    return np.array([float(np.max(ct.feedback(L, 1).poles().real)) for L in loops])
