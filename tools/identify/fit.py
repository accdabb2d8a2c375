"""Output-error identification of a continuous-time roll model from sampled aileron and roll, no I/O.

The model is ``roll(s) / aileron(s) = N(s) / D(s)`` behind a known aileron actuator lag
``1 / (tau s + 1)`` (the model file's ``[actuator]``, so the identified ``N/D`` is the airframe alone),
with ``n`` poles and up to ``n - 1`` zeros. The commanded aileron is held over each sample (zero-order
hold, as the plant holds a command until the next one), so the simulation is exact for that input:
the continuous model is discretised with scipy's ``cont2discrete`` (ZOH) and run with ``lfilter``.

Fitting is an output-error least-squares problem, ``min sum (y_k - yhat_k(theta))^2``, solved with
``scipy.optimize.least_squares`` over the denominator alone: for a given ``D`` the output is linear in
the numerator coefficients, so they are eliminated by linear least squares at every evaluation
(variable projection; Golub and Pereyra). That step, and the stable parameterisation of ``D`` as a
product of ``s^2 + e^a s + e^b`` sections (and one ``s + e^c`` for odd ``n``), are written here because
neither scipy nor python-control offers continuous-time output-error fitting. Several starts spread
over the identification band guard against local minima.

The order is chosen by validation when not given: each order ``n`` (with ``n - 1`` zeros, and from
order 2 also with ``n - 2``) is fitted on the estimation part of the record and scored by the
variance accounted for (VAF) on the held-out rest; the shape with the fewest parameters whose
held-out unexplained variance is within :data:`ORDER_TOLERANCE` of the best one's wins.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.signal import lfilter

from protocol.sampling import zoh
from tools.errors import ToolError

__all__ = [
    "IdentificationError",
    "FitResult",
    "OrderScore",
    "Identification",
    "vaf_pct",
    "simulate",
    "fit_order",
    "identify",
    "ORDER_TOLERANCE",
    "MIN_EXCITATION_DEG",
]

ORDER_TOLERANCE = (1.2, 0.02)
"""``(factor, points)``: a shape whose held-out unexplained variance ``100 - VAF`` [%] is at most
``factor`` times the best one's plus ``points`` is as good; the fewest parameters among those wins."""

MIN_EXCITATION_DEG = 0.1
"""Least standard deviation of the commanded aileron about its mean [deg] that counts as excitation."""

MIN_VAF_PCT = 50.0
"""Below this held-out VAF [%] no model is offered."""


class IdentificationError(ToolError, ValueError):
    """The record cannot give a model (no excitation, too short, no fit); the message says why."""


def vaf_pct(y: NDArray[np.float64], yhat: NDArray[np.float64]) -> float:
    """Variance accounted for, ``100 (1 - var(y - yhat) / var(y))`` [%]."""
    v = float(np.var(y))
    return 100.0 * (1.0 - float(np.var(y - yhat)) / v) if v > 0 else float("nan")


def _den_from_params(theta: NDArray[np.float64], n: int, free_real: bool = False) -> NDArray[np.float64]:
    # free_real: the odd order's real pole is s + c with c of either sign (an unstable mode allowed)
    # np.convolve, not np.polymul: the same products bit for bit (leading coefficient 1, nothing to
    # trim) in a twelfth of the time, without polymul's poly1d objects and trim_zeros
    den = np.array([1.0])
    k = 0
    for _ in range(n // 2):
        den = np.convolve(den, [1.0, math.exp(theta[k]), math.exp(theta[k + 1])])
        k += 2
    if n % 2:
        den = np.convolve(den, [1.0, theta[k] if free_real else math.exp(theta[k])])
    return den


def _params_from_poles(poles: NDArray[np.complex128], n: int, free_real: bool = False) -> NDArray[np.float64]:
    # pair complex poles, then real ones, into the sections of _den_from_params
    cplx = sorted([p for p in poles if p.imag > 1e-9], key=lambda p: abs(p))
    real = sorted([p.real for p in poles if abs(p.imag) <= 1e-9], key=abs)
    th: list[float] = []
    for p in cplx:
        th += [math.log(max(-2 * p.real, 1e-6)), math.log(abs(p) ** 2)]
    while len(th) < 2 * (n // 2) and len(real) >= 2:
        a, b = real.pop(), real.pop()
        th += [math.log(max(-(a + b), 1e-6)), math.log(max(a * b, 1e-8))]
    if n % 2:
        if free_real:
            th.append(-real.pop(0) if real else 0.1)
        else:
            th.append(math.log(max(-real.pop(), 1e-6)) if real else 0.0)
    return np.array(th[: n])


def _basis(den: NDArray[np.float64], tau_s: float, u: NDArray[np.float64], dt_s: float, nz: int) -> NDArray[np.float64]:
    # responses of s^i / (D(s) (tau s + 1)), i = 0..nz, to u held over each sample
    full = np.convolve(den, [tau_s, 1.0]) if tau_s > 0 else np.asarray(den, dtype=float)
    lead = float(full[0])
    full = full / lead
    N = len(full) - 1
    A = np.zeros((N, N))
    A[0, :] = -full[1:]
    A[1:, :-1] = np.eye(N - 1)
    B = np.zeros((N, 1))
    B[0, 0] = 1.0
    # ZOH: exp([[A, B], [0, 0]] dt)
    ad, bd = zoh(A, B, dt_s)
    # The discrete transfer functions by hand, not with scipy's ss2tf: ss2tf finds each output's
    # numerator as poly(Ad - Bd C_i) - poly(Ad), an eigenvalue problem per output besides the
    # denominator's, and that was most of the fit's time (tens of thousands of residuals an
    # identification). Here the denominator a is Ad's characteristic polynomial (np.poly, as ss2tf
    # computes it) and each numerator comes from the Markov parameters h_0 = 0 (no feedthrough),
    # h_k = C_i Ad^(k-1) Bd: a(z) H(z) is a polynomial of degree N (Cayley-Hamilton), so b_i is the
    # first N + 1 terms of the convolution of a with h. That also avoids ss2tf's difference of two
    # nearly equal polynomials, whose rounding reaches 1e-6 of the response at order 4 behind the lag
    # and 1e-4 at order 5 (tests/test_identify_basis.py), 10 to 400 times what remains here.
    a = np.poly(ad)
    # output i of the controllable canonical form: x_{N-i} is s^i / full(s), so its Markov parameters
    # are row N-1-i of the Krylov matrix [Bd, Ad Bd, ..., Ad^(N-1) Bd]
    krylov = np.empty((N, N))
    v = bd[:, 0]
    for k in range(N):
        krylov[:, k] = v
        v = ad @ v
    cols = []
    for i in range(nz + 1):
        h = np.concatenate(([0.0], krylov[N - 1 - i]))
        cols.append(lfilter(np.convolve(a, h)[: N + 1], a, u))
    return np.column_stack(cols) / lead


def simulate(num: NDArray[np.float64], den: NDArray[np.float64], tau_s: float, u: NDArray[np.float64],
             dt_s: float) -> NDArray[np.float64]:
    """Output of ``num/den`` behind the lag ``1/(tau s + 1)`` for ``u`` held over each sample, from rest."""
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.asarray(den, dtype=float)
    nz = len(num) - 1
    phi = _basis(den / den[0], tau_s, u, dt_s, nz)
    coef = (num / den[0])[::-1]  # ascending powers
    return phi @ coef


@dataclass(frozen=True)
class FitResult:
    """One fitted order: ``num``/``den`` descending powers of s (den monic), the fit's figures."""

    order: int
    num: tuple[float, ...]
    den: tuple[float, ...]
    vaf_estimation_pct: float
    vaf_validation_pct: float
    cost: float
    nfev: int
    trend: tuple[float, float] = (0.0, 0.0)  # (offset [deg], rate [deg/s]) fitted on the estimation part

    @property
    def poles(self) -> np.ndarray:  # complex, or real when every pole is (numpy's roots)
        return np.roots(self.den)

    @property
    def zeros(self) -> np.ndarray:  # as poles
        return np.roots(self.num) if len(self.num) > 1 else np.array([], dtype=complex)

    @property
    def dc_gain(self) -> float:
        return float(self.num[-1] / self.den[-1]) if self.den[-1] != 0 else float("inf")


@dataclass(frozen=True)
class OrderScore:
    """Held-out VAF of one candidate shape (order, number of zeros)."""

    order: int
    vaf_validation_pct: float
    vaf_estimation_pct: float
    n_zeros: int = 0


@dataclass(frozen=True)
class Identification:
    """The chosen model and how it was chosen."""

    best: FitResult
    scores: tuple[OrderScore, ...]
    chosen_by: str
    n_estimation: int
    n_validation: int
    dt_s: float
    tau_s: float
    fits: dict[tuple[int, int], FitResult] = field(default_factory=dict, compare=False, repr=False)


def _starts(n: int, band: tuple[float, float], rng: np.random.Generator, count: int) -> list[NDArray[np.float64]]:
    lo, hi = band
    out = []
    for k in range(count):
        # poles spread log-uniformly over the band, damping 0.3-0.9 for the pairs
        w = np.exp(rng.uniform(math.log(lo / 3), math.log(hi), size=n)) if k else np.geomspace(lo, hi, n)
        th = []
        for i in range(n // 2):
            z = rng.uniform(0.3, 0.9) if k else 0.5
            th += [math.log(2 * z * w[2 * i]), math.log(w[2 * i] ** 2)]
        if n % 2:
            th.append(math.log(w[-1]))
        out.append(np.array(th))
    return out


def _arx_poles(u: NDArray[np.float64], y: NDArray[np.float64], dt_s: float, n: int,
               iterations: int = 15) -> NDArray[np.complex128]:
    # A start for the output-error search: the Steiglitz-McBride iteration (an equation-error fit
    # on data prefiltered by 1/A of the previous pass, which converges towards the output-error
    # optimum) by linear least squares; its discrete poles z map to s = ln(z) / dt (unstable ones
    # reflected into the unit circle)
    k = np.arange(n, len(y))
    a = np.array([1.0])
    for _ in range(iterations):
        uf, yf = lfilter([1.0], a, u), lfilter([1.0], a, y)
        cols = [-yf[k - i] for i in range(1, n + 1)] + [uf[k - i] for i in range(1, n + 1)]
        theta, *_ = np.linalg.lstsq(np.column_stack(cols), yf[k], rcond=None)
        z = np.roots(np.concatenate(([1.0], theta[:n])))
        z = np.where(np.abs(z) >= 1.0, 0.999 * z / np.abs(z) ** 2, z)
        a_new = np.real(np.poly(z))
        if not np.all(np.isfinite(a_new)):
            break
        a = a_new
    z = np.roots(a)
    z = np.where(np.abs(z) < 1e-6, 1e-6, z)
    sp = np.log(z.astype(complex)) / dt_s
    # a pole on the negative real z axis has imaginary part pi/dt: keep its decay only
    return np.where(np.abs(sp.imag) > 0.9 * np.pi / dt_s, sp.real + 0j, sp)


def fit_order(u: NDArray[np.float64], y: NDArray[np.float64], dt_s: float, order: int, *, tau_s: float,
              n_estimation: int, band_rad_s: tuple[float, float] = (0.2, 5.0), starts: int = 6,
              seed: int = 0, n_zeros: int | None = None,
              extra_starts: tuple[NDArray[np.complex128], ...] = (), allow_unstable: bool = False, trend: bool = False) -> FitResult:
    """Fit ``order`` poles and ``n_zeros`` (default ``order - 1``) zeros on ``u[:n_estimation]``.

    ``u`` [deg] is the commanded aileron about trim, ``y`` [deg] the roll about its initial value, both
    on one uniform grid of ``dt_s`` [s]; ``y[k]`` is the roll after ``u[k-1]`` was held for a sample.
    """
    nz = order - 1 if n_zeros is None else n_zeros
    free = allow_unstable and order % 2 == 1
    ue, ye = u[:n_estimation], y[:n_estimation]
    scale = float(np.std(ye)) or 1.0

    def project(theta: NDArray[np.float64]) -> tuple[np.ndarray, np.ndarray]:
        den = _den_from_params(theta, order, free)
        phi = _basis(den, tau_s, ue, dt_s, nz)
        if trend:
            phi = np.column_stack((phi, np.ones(len(ue)), np.arange(len(ue)) * dt_s))
        coef, *_ = np.linalg.lstsq(phi, ye, rcond=None)
        return coef, phi @ coef

    def resid(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            _c, yhat = project(theta)
        except (np.linalg.LinAlgError, ValueError):
            return np.full(ye.shape, 1e3)
        r = (ye - yhat) / scale
        return np.where(np.isfinite(r), r, 1e3)

    best = None
    rng = np.random.default_rng(seed)
    seeds = []
    for poles in (_arx_poles(ue, ye, dt_s, order), *extra_starts):
        poles = np.asarray(poles, dtype=complex)
        if poles.size == order:
            poles = np.where(poles.real < 0, poles, -np.abs(poles) - 1e-3)
            seeds.append(_params_from_poles(poles, order, free))
    lo_b, hi_b = np.full(order, -12.0), np.full(order, 8.0)
    if free:  # the free real pole c: a divergence no faster than 1/s, a decay up to 1000/s
        lo_b[-1], hi_b[-1] = -1.0, 1000.0
    randoms = _starts(order, band_rad_s, rng, starts)
    if free:  # the random starts' last entry is log(pole); as c, start stable
        for th in randoms:
            th[-1] = math.exp(th[-1])
    for th0 in [*seeds, *randoms]:
        if th0.size != order or not np.all(np.isfinite(th0)):
            continue
        th0 = np.clip(th0, lo_b + 1e-6, hi_b - 1e-6)
        sol = least_squares(resid, th0, method="trf", x_scale=1.0, max_nfev=200 * (order + 1),
                            bounds=(lo_b, hi_b))
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    den = _den_from_params(best.x, order, free)
    coef, _ = project(best.x)
    drift = (0.0, 0.0)
    if trend:
        coef, drift = coef[:-2], (float(coef[-2]), float(coef[-1]))
    num = np.trim_zeros(coef[::-1], "f") if np.any(coef) else np.zeros(1)
    ym = simulate(num, den, tau_s, u, dt_s)
    yv = y[n_estimation:]
    if trend:
        # held out: the trend is unknown there, so it is fitted to that part's residual alone and the
        # VAF is of the aileron-driven part (roll and model, both less that trend)
        tv = np.arange(len(yv)) * dt_s
        tt = np.column_stack((np.ones(len(yv)), tv))
        c, *_ = np.linalg.lstsq(tt, yv - ym[n_estimation:], rcond=None)
        yv = yv - tt @ c
        ye_cmp = ye - drift[0] - drift[1] * dt_s * np.arange(len(ye))
    else:
        ye_cmp = ye
    return FitResult(
        order=order,
        num=tuple(float(c) for c in num),
        den=tuple(float(c) for c in den),
        vaf_estimation_pct=vaf_pct(ye_cmp, ym[:n_estimation]),
        vaf_validation_pct=vaf_pct(yv, ym[n_estimation:]),
        cost=float(best.cost),
        nfev=int(best.nfev),
        trend=drift,
    )


def identify(u: NDArray[np.float64], y: NDArray[np.float64], dt_s: float, *, tau_s: float,
             order: int | None = None, orders: tuple[int, ...] = (1, 2, 3, 4, 5), estimation_fraction: float = 2 / 3,
             band_rad_s: tuple[float, float] = (0.2, 5.0), seed: int = 0,
             progress: Callable[[str], None] | None = None, allow_unstable: bool = False, trend: bool = False,
             strict: bool = True) -> Identification:
    """Identify a model from one record (see the module docstring); ``strict=False`` returns the fits
    even when none reaches :data:`MIN_VAF_PCT` (the caller chooses).

    Raises
    ------
    IdentificationError
        No excitation in ``u``, too few samples, or no order reaching :data:`MIN_VAF_PCT` held out.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise IdentificationError(f"aileron and roll must be one column each of equal length, got {u.shape}, {y.shape}")
    if u.size < 200:
        raise IdentificationError(f"only {u.size} samples: at least 200 are needed (4 s at 50 Hz)")
    sd = float(np.std(u))
    if not sd >= MIN_EXCITATION_DEG:
        raise IdentificationError(
            f"no excitation: the commanded aileron varies by {sd:.3g} deg (standard deviation about its mean), "
            f"below the {MIN_EXCITATION_DEG} deg an identification needs; fly an excitation "
            "(companion --excite doublet|3211|chirp --amplitude DEG)")
    if float(np.std(y)) < 1e-3:
        raise IdentificationError("the roll did not move (standard deviation below 0.001 deg): nothing to fit")
    n_est = int(round(estimation_fraction * u.size))
    fits: dict[tuple[int, int], FitResult] = {}
    candidates = (order,) if order is not None else orders
    # each order with n-1 zeros and, from order 2, with n-2 (relative degree 2, as roll angle per
    # aileron is for an airframe whose roll rate lags the aileron)
    shapes = [(n, z) for n in candidates for z in ((n - 1, n - 2) if n >= 2 else (0,))]
    for n, z in shapes:
        if progress:
            progress(f"fitting order {n} with {z} zero(s)")
        # nested start: the previous order's poles and one more in the middle of the band
        prev = fits.get((n - 1, z - 1)) or fits.get((n - 1, z))
        extra = (np.concatenate((prev.poles, [-math.sqrt(band_rad_s[0] * band_rad_s[1])])),) if prev else ()
        f = fit_order(u, y, dt_s, n, tau_s=tau_s, n_estimation=n_est, band_rad_s=band_rad_s, seed=seed,
                      n_zeros=z, extra_starts=extra, allow_unstable=allow_unstable, trend=trend)
        fits[(n, z)] = f
        if progress:
            progress(f"order {n}, {z} zero(s): VAF {f.vaf_estimation_pct:.3f} % estimation, "
                     f"{f.vaf_validation_pct:.3f} % held out")
    scores = tuple(OrderScore(n, f.vaf_validation_pct, f.vaf_estimation_pct, z) for (n, z), f in fits.items())
    valid = [s for s in scores if math.isfinite(s.vaf_validation_pct)]
    if not valid:
        raise IdentificationError("the held-out part of the record has no roll variation to validate on")
    top = max(s.vaf_validation_pct for s in valid)
    factor, points = ORDER_TOLERANCE
    near = [s for s in valid if 100.0 - s.vaf_validation_pct <= factor * (100.0 - top) + points]
    # fewest parameters (poles + zeros + gain), then the better held-out VAF
    pick = min(near, key=lambda s: (s.order + s.n_zeros, -s.vaf_validation_pct))
    chosen = (pick.order, pick.n_zeros)
    shape = f"{'order ' + str(order) + ' as asked (--order), ' if order is not None else ''}"
    how = (f"{shape}the fewest parameters whose held-out unexplained variance is within {factor:g} x the best's "
           f"+ {points:g} points (best VAF {top:.3f} %) among {len(shapes)} shapes (orders "
           f"{', '.join(map(str, candidates))}, n-1 or n-2 zeros)")
    best = fits[chosen]
    if strict and not best.vaf_validation_pct >= MIN_VAF_PCT:
        raise IdentificationError(
            f"no model fits: the best held-out VAF is {best.vaf_validation_pct:.1f} % (below {MIN_VAF_PCT:g} %); "
            "the roll does not follow the aileron linearly (closed-loop disturbance, saturation, or too little excitation)")
    return Identification(best=best, scores=scores, chosen_by=how, n_estimation=n_est,
                          n_validation=u.size - n_est, dt_s=dt_s, tau_s=tau_s, fits=fits)
