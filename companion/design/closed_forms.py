"""Controllers on the true error as numpy polynomials over one denominator (no python-control).

The closed forms every controller kind is built from: the parallel compensator of ``pi-ffc``
(:func:`pi_ffc_polys`), the thesis's FFC split and inner loop (:func:`ffc_split_polys`,
:func:`ffc_closed_form`) and the two-degree-of-freedom controller (:func:`prefilter_polys`,
:func:`two_dof_polys`). A plant is ``(num, den)``: coefficient arrays, highest power first.
The design library's modules that take python-control transfer functions
(:mod:`tools.design.compensators`, :mod:`tools.design.ffc`, :mod:`tools.design.twodof`) call
these; a flight calls them directly and never loads python-control.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._poly import pad_to, poly_from_roots, trim
from .params import TwoDOFParams

__all__ = [
    "FFCSplit",
    "reflected_num",
    "gp_num",
    "pi_ffc_polys",
    "is_rhp",
    "gc_polys",
    "ffc_split_polys",
    "ffc_closed_form",
    "prefilter_polys",
    "two_dof_polys",
]


# --- pi-ffc: the zero-DC-gain parallel compensator ------------------------------------------

def reflected_num(num: ArrayLike) -> NDArray[np.float64]:
    """Numerator of ``Gmp``: every right-half-plane zero ``z`` moved to ``-conj(z)``, same DC gain."""
    n = trim(num)
    if n.size <= 1:
        return n.copy()
    zeros = np.roots(n)
    rhp = zeros.real >= 0.0
    refl = np.where(rhp, -np.conj(zeros), zeros)
    # (s - z) -> (s + conj z): a real zero changes the sign of the constant term, a
    # conjugate pair does not.
    n_real = int(np.sum(rhp & (np.abs(zeros.imag) <= 1e-12 * np.maximum(1.0, np.abs(zeros)))))
    sign = -1.0 if n_real % 2 else 1.0
    return sign * poly_from_roots(list(refl), n[0])


def gp_num(num: ArrayLike, beta: float) -> NDArray[np.float64]:
    """Numerator of ``Gp = beta (Gmp - G)`` over the plant's denominator; its constant is exactly 0."""
    n = trim(num)
    nmp = reflected_num(n)
    diff = pad_to(nmp, n.size) - n
    diff[-1] = 0.0  # same DC gain by construction: remove the round-off residue
    return float(beta) * diff


def pi_ffc_polys(kp: float, ki: float, num: ArrayLike, den: ArrayLike, beta: float = 1.0) -> dict[str, NDArray[np.float64]]:
    """Closed form of ``pi-ffc`` on the true error for the plant ``num / den``.

    With ``C = (kp s + ki)/s = Nc/s``, ``G = N/D``, ``Gp = Np/D``::

        den = s D + Nc Np
        u = Nc D / den              (aileron: C / (1 + C Gp))
        w = Nc Np / den             (augmentation: Gp u)
        e_aug = (den - Nc Np) / den = s D / den     (the PI's input, e - w)

    ``Np(0) = 0`` keeps the pole at 0 in ``den``. When ``Gp = 0`` (no RHP zero) this is
    the PI, ``u = Nc / s``, returned in that (first-order) form.

    Returns
    -------
    dict
        ``{"den": ..., "u": ..., "w": ..., "e_aug": ...}`` coefficient arrays.
    """
    nc = np.array([float(kp), float(ki)])
    n = trim(num)
    den_g = trim(den)
    np_ = gp_num(n, beta)
    if not np.any(np_):
        return {"den": np.array([1.0, 0.0]), "u": nc, "w": np.zeros(1), "e_aug": np.array([1.0, 0.0])}
    s_d = np.polymul([1.0, 0.0], den_g)
    d = trim(np.polyadd(s_d, np.polymul(nc, np_)))
    return {
        "den": d,
        "u": trim(np.polymul(nc, den_g)),
        "w": trim(np.polymul(nc, np_)),
        "e_aug": trim(s_d),
    }


# --- the thesis's FFC -------------------------------------------------------------------------

def is_rhp(z: complex) -> bool:
    """A zero that is not minimum phase: in the right half plane or on the imaginary axis."""
    return z.real >= -1e-12 * max(1.0, abs(z))


@dataclass(frozen=True)
class FFCSplit:
    """A plant augmented with Gc and split as ``G Gc = G1 G2``.

    Polynomials are numpy coefficient arrays, highest power first.

    Attributes
    ----------
    g1_num, g1_den : ndarray
        G1: the plant's gain, its left-half-plane zeros, Gc's zeros; over the poles chosen
        for G1 (by default the plant's complex poles, as the thesis does). Minimum phase;
        may be improper.
    g2_num, g2_den : ndarray
        G2: every right-half-plane zero of the plant (monic); over the remaining plant
        poles and Gc's poles.
    gc_num, gc_den : ndarray
        Gc = prod(s + a_i) / prod(s + b_i).
    """

    g1_num: NDArray[np.floating]
    g1_den: NDArray[np.floating]
    g2_num: NDArray[np.floating]
    g2_den: NDArray[np.floating]
    gc_num: NDArray[np.floating]
    gc_den: NDArray[np.floating]


def gc_polys(a: Sequence[float], b: Sequence[float]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``Gc(s) = prod(s + a_i) / prod(s + b_i)`` as (numerator, denominator) (eq. 4.3.11 / 4.4.1)."""
    if len(a) != len(b):
        raise ValueError(f"Gc needs as many zeros as poles, got a={list(a)} b={list(b)}")
    return poly_from_roots([-x for x in a]), poly_from_roots([-x for x in b])


def ffc_split_polys(
    num: ArrayLike,
    den: ArrayLike,
    a: Sequence[float],
    b: Sequence[float],
    *,
    g1_poles: Sequence[complex] | None = None,
) -> FFCSplit:
    """Augment the plant ``num / den`` with Gc and split it into G1 (minimum phase) and G2.

    See :func:`tools.design.ffc.ffc_split` (the same on a transfer function).
    """
    n = trim(num)
    d = trim(den)
    gain = n[0] / d[0]
    zeros = np.roots(n) if n.size > 1 else np.zeros(0, dtype=complex)
    poles = np.roots(d) if d.size > 1 else np.zeros(0, dtype=complex)
    rhp = [z for z in zeros if is_rhp(z)]
    lhp = [z for z in zeros if not is_rhp(z)]
    if g1_poles is None:
        p1 = [p for p in poles if abs(p.imag) > 1e-12 * max(1.0, abs(p))]
    else:
        p1 = []
        for q in g1_poles:
            i = int(np.argmin(np.abs(poles - q)))
            if abs(poles[i] - q) > 1e-6 * max(1.0, abs(q)):
                raise ValueError(f"{q} is not a pole of the plant (poles {poles})")
            p1.append(poles[i])
    rest = list(poles)
    for q in p1:
        rest.pop(int(np.argmin(np.abs(np.asarray(rest) - q))))
    gc_num, gc_den = gc_polys(a, b)
    g1_num = np.polymul(poly_from_roots(lhp, gain), gc_num)
    g1_den = poly_from_roots(p1)
    g2_num = poly_from_roots(rhp)
    g2_den = np.polymul(poly_from_roots(rest), gc_den)
    return FFCSplit(g1_num, g1_den, g2_num, g2_den, gc_num, gc_den)


def ffc_closed_form(
    c_num: Sequence[float], c_den: Sequence[float], split: FFCSplit, L: float  # noqa: N803
) -> dict[str, NDArray[np.float64]]:
    """Closed form of the FFC controller on the true error, as polynomials.

    With ``C = Nc/Dc``, ``G1 = N1/D1``, ``Gc = Na/Db``::

        den = Db (Dc D1 + L Nc N1)
        u = Na Nc D1 / den          (aileron: Gc C / (1 + L C G1))
        w = L N1 Nc Db / den        (augmentation: L G1 C / (1 + L C G1))
        v = Nc D1 Db / den          (the PI's output: C / (1 + L C G1))

    Dc (the integrator) cancels structurally, so no numerical cancellation is needed.
    Both outputs are proper even though G1 is improper: ``deg den`` exceeds ``deg u``
    by ``1 + deg N1 - deg D1 >= 1`` and equals ``deg w``.

    Returns
    -------
    dict
        ``{"den": ..., "u": ..., "w": ..., "v": ...}`` coefficient arrays.
    """
    nc = np.asarray(c_num, dtype=float)
    dc = np.asarray(c_den, dtype=float)
    inner = np.polyadd(np.polymul(dc, split.g1_den), L * np.polymul(nc, split.g1_num))
    den = trim(np.polymul(split.gc_den, inner))
    u = np.polymul(np.polymul(split.gc_num, nc), split.g1_den)
    w = L * np.polymul(np.polymul(split.g1_num, nc), split.gc_den)
    v = np.polymul(np.polymul(nc, split.g1_den), split.gc_den)
    return {"den": den, "u": trim(u), "w": trim(w), "v": trim(v)}


# --- two degrees of freedom -------------------------------------------------------------------

def prefilter_polys(tz: float, tp: float, zeta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Numerator and denominator of ``F(s) = (tz s + 1) / (tp^2 s^2 + 2 zeta tp s + 1)``.

    Parameters
    ----------
    tz, tp : float
        Time constants [s]; ``tp = 0`` requires ``tz = 0`` and gives ``F = 1``.
    zeta : float
        Damping ratio [-], > 0.

    Raises
    ------
    ValueError
        For a negative time constant, a non-positive damping, or ``tp = 0 < tz`` (improper).
    """
    if not (tz >= 0.0 and tp >= 0.0 and zeta > 0.0):
        raise ValueError(f"pre-filter needs tz >= 0, tp >= 0, zeta > 0; got tz={tz}, tp={tp}, zeta={zeta}")
    if tp == 0.0:
        if tz != 0.0:
            raise ValueError(f"pre-filter with tp = 0 must have tz = 0 (else improper); got tz={tz}")
        return np.ones(1), np.ones(1)
    return trim([float(tz), 1.0]), np.array([tp * tp, 2.0 * zeta * tp, 1.0])


def two_dof_polys(params: TwoDOFParams, num: ArrayLike, den: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """Closed form of ``u = K (F r - y)`` on the true error and the reference, over one denominator.

    With ``K = (u_k, w_k, e_aug_k) / den_k`` from :func:`pi_ffc_polys` and ``F = Nf / Df``::

        den = den_k Df
        u = u_k Df          (K, the feedback path on e = r - y: the loop that flies)
        u_r = u_k (Nf - Df) (K (F - 1), the reference feed-forward path)
        w, e_aug likewise from w_k, e_aug_k (and w_r, e_aug_r)

    so that ``u = (u e + u_r r) / den``.

    Returns
    -------
    dict
        ``den``, ``u``, ``u_r``, ``w``, ``w_r``, ``e_aug``, ``e_aug_r``; also the parts:
        ``k_den``, ``k_u``, ``k_w``, ``k_e_aug`` (K alone), ``f_num``, ``f_den`` (F).
    """
    cf = pi_ffc_polys(params.kp, params.ki, num, den, params.beta)
    fn, fd = prefilter_polys(params.tz, params.tp, params.zeta)
    diff = np.polysub(pad_to(fn, fd.size), fd)
    out = {"den": trim(np.polymul(cf["den"], fd))}
    for key in ("u", "w", "e_aug"):
        out[key] = trim(np.polymul(cf[key], fd))
        out[f"{key}_r"] = trim(np.polymul(cf[key], diff)) if np.any(diff) else np.zeros(1)
    out.update(k_den=cf["den"], k_u=cf["u"], k_w=cf["w"], k_e_aug=cf["e_aug"], f_num=fn, f_den=fd)
    return out
