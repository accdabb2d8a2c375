"""Vectorised polynomial and LTI arithmetic on stacks of systems (one row per system, no loops over rows).

Polynomials are coefficient arrays with the highest power first, as in numpy; a stack of ``B``
polynomials of degree ``n`` is an array of shape ``(B, n + 1)``. Every function broadcasts a single
polynomial (1-D) against a stack. These are the building blocks of the Monte-Carlo robustness
check and of the frontier search, which evaluate thousands of closed loops at once; the tests
check each against python-control on single systems.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.sampling import zoh

__all__ = [
    "as_stack",
    "polymul",
    "polyadd",
    "polyval",
    "roots",
    "max_real_part",
    "step_responses",
    "StepStats",
    "step_stats",
    "BatchMargins",
    "margins",
]


def as_stack(p: ArrayLike) -> NDArray[np.float64]:
    """A polynomial or a stack of them as a 2-D float array ``(B, n + 1)``."""
    a = np.asarray(p, dtype=float)
    return a[None, :] if a.ndim == 1 else a


def polymul(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Row-wise product of two polynomial stacks (broadcasting a single polynomial).

    Parameters
    ----------
    a, b : array_like
        Shapes ``(B, m)`` or ``(m,)``, and ``(B, k)`` or ``(k,)``.

    Returns
    -------
    ndarray
        Shape ``(B, m + k - 1)``.
    """
    x, y = as_stack(a), as_stack(b)
    rows = max(x.shape[0], y.shape[0])
    out = np.zeros((rows, x.shape[1] + y.shape[1] - 1))
    if x.shape[1] > y.shape[1]:
        x, y = y, x
    for i in range(x.shape[1]):  # loop over the shorter polynomial's degree only
        out[:, i:i + y.shape[1]] += x[:, i:i + 1] * y
    return out


def polyadd(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Row-wise sum of two polynomial stacks of possibly different degree."""
    x, y = as_stack(a), as_stack(b)
    n = max(x.shape[1], y.shape[1])
    x = np.pad(x, ((0, 0), (n - x.shape[1], 0)))
    y = np.pad(y, ((0, 0), (n - y.shape[1], 0)))
    return x + y


def polyval(p: ArrayLike, s: ArrayLike) -> NDArray[np.complex128]:
    """Evaluate every polynomial of a stack at every point of ``s`` (Horner).

    Returns
    -------
    ndarray
        Shape ``(B, len(s))``, complex.
    """
    c = as_stack(p)
    x = np.asarray(s, dtype=complex).ravel()
    out = np.zeros((c.shape[0], x.size), dtype=complex)
    for j in range(c.shape[1]):
        out = out * x[None, :] + c[:, j:j + 1]
    return out


def roots(p: ArrayLike) -> NDArray[np.complex128]:
    """Roots of every polynomial of a stack: eigenvalues of stacked companion matrices.

    Parameters
    ----------
    p : array_like
        ``(B, n + 1)``, every leading coefficient non-zero (same degree ``n`` in every row).

    Returns
    -------
    ndarray
        ``(B, n)`` complex roots, in no particular order (``np.linalg.eigvals`` on a
        ``(B, n, n)`` stack; ``np.roots`` does the same for one polynomial).

    Raises
    ------
    ValueError
        When a leading coefficient is zero (the degree would drop).
    """
    c = as_stack(p)
    lead = c[:, 0]
    if np.any(lead == 0.0):
        raise ValueError("leading coefficient is zero in some row: pad or trim the stack first")
    n = c.shape[1] - 1
    if n == 0:
        return np.zeros((c.shape[0], 0), dtype=complex)
    comp = np.zeros((c.shape[0], n, n))
    comp[:, 0, :] = -c[:, 1:] / lead[:, None]
    if n > 1:
        idx = np.arange(n - 1)
        comp[:, idx + 1, idx] = 1.0
    # complex always, as documented: eigvals returns a real array when every root is real
    return np.linalg.eigvals(comp).astype(np.complex128, copy=False)


def max_real_part(p: ArrayLike) -> NDArray[np.float64]:
    """Largest real part of the roots of each polynomial [rad/s]: below 0 means stable (continuous time)."""
    r = roots(p)
    return r.real.max(axis=1) if r.shape[1] else np.full(r.shape[0], -np.inf)


def _companion_ss(num: NDArray[np.float64], den: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    # Controllable canonical form of num/den per row (proper: deg num <= deg den).
    lead = den[:, :1]
    den = den / lead
    num = num / lead
    n = den.shape[1] - 1
    d = num[:, 0].copy()
    c = num[:, 1:] - d[:, None] * den[:, 1:]
    a = np.zeros((den.shape[0], n, n))
    a[:, 0, :] = -den[:, 1:]
    if n > 1:
        idx = np.arange(n - 1)
        a[:, idx + 1, idx] = 1.0
    b = np.zeros((den.shape[0], n))
    b[:, 0] = 1.0
    return a, b, c, d


def step_responses(num: ArrayLike, den: ArrayLike, dt_s: float, n_samples: int,
                   chunk: int = 2048) -> NDArray[np.float64]:
    """Unit-step responses of a stack of SISO systems on the grid ``k dt_s``, k = 0..n_samples-1.

    Exact at the samples for a step (zero-order hold of a constant input), repeated poles
    included: each row is put in controllable canonical form, ``[[A, B], [0, 0]] dt`` is
    exponentiated once (scaling and squaring on the whole stack) and the state is stepped for
    all rows together.

    Parameters
    ----------
    num, den : array_like
        ``(B, n + 1)`` each (``num`` left-padded with zeros to the length of ``den``), proper.
    dt_s : float
        Sample period [s].
    n_samples : int
        Number of samples (the first at t = 0).
    chunk : int
        Rows processed at a time (bounds the memory).

    Returns
    -------
    ndarray
        ``(B, n_samples)``.
    """
    nm, dn = as_stack(num), as_stack(den)
    if nm.shape[1] < dn.shape[1]:
        nm = np.pad(nm, ((0, 0), (dn.shape[1] - nm.shape[1], 0)))
    if nm.shape[1] > dn.shape[1]:
        raise ValueError("improper system: numerator longer than denominator")
    rows = max(nm.shape[0], dn.shape[0])
    nm = np.broadcast_to(nm, (rows, nm.shape[1]))
    dn = np.broadcast_to(dn, (rows, dn.shape[1]))
    out = np.empty((rows, n_samples))
    n = dn.shape[1] - 1
    for lo in range(0, rows, chunk):
        hi = min(lo + chunk, rows)
        a, b, c, d = _companion_ss(np.array(nm[lo:hi]), np.array(dn[lo:hi]))
        if n == 0:
            out[lo:hi] = d[:, None]
            continue
        ad_t, bd_t = zoh(a, b[:, :, None], dt_s)
        ad = np.ascontiguousarray(np.swapaxes(ad_t, 1, 2))  # x @ Ad^T, row-vector form
        bd = bd_t[:, :, 0]
        x = np.zeros((hi - lo, 1, n))
        cc = c[:, :, None]
        for k in range(n_samples):
            out[lo:hi, k] = (x @ cc)[:, 0, 0] + d
            x = x @ ad + bd[:, None, :]
    return out


@dataclass(frozen=True)
class StepStats:
    """Step-response figures of a stack of responses normalised to a final value of 1.

    Attributes
    ----------
    settling_time_s : ndarray
        First sample time after which ``|y - 1| <= band`` for good [s]; ``inf`` when the last
        sample is still outside (python-control's ``step_info`` definition, measured against 1).
    undershoot_pct : ndarray
        ``-min(y)`` in [%] (0 when y never goes negative).
    overshoot_pct : ndarray
        ``max(y) - 1`` in [%] (0 when it never exceeds 1).
    rise_time_s : ndarray
        Time from 10 % to 90 % of the final value [s] (first crossings on the grid; NaN
        when the response never reaches 10 %).
    """

    settling_time_s: NDArray[np.float64]
    undershoot_pct: NDArray[np.float64]
    overshoot_pct: NDArray[np.float64]
    rise_time_s: NDArray[np.float64]


def step_stats(y: ArrayLike, dt_s: float, band: float = 0.02) -> StepStats:
    """Settling time, undershoot, overshoot and rise time of each row of ``y`` (unit step, final value 1).

    Parameters
    ----------
    y : array_like
        ``(B, T)`` responses on the grid ``k dt_s``.
    dt_s : float
        Sample period [s].
    band : float
        Settling band as a fraction of the final value (0.02: 2 %).
    """
    yy = as_stack(y)
    n = yy.shape[1]
    t = np.arange(n) * dt_s
    out = np.abs(yy - 1.0) > band
    any_out = out.any(axis=1)
    last = n - 1 - np.argmax(out[:, ::-1], axis=1)
    ts = np.where(any_out, np.where(last + 1 < n, t[np.minimum(last + 1, n - 1)], np.inf), 0.0)
    us = np.maximum(0.0, -yy.min(axis=1)) * 100.0
    os_ = np.maximum(0.0, yy.max(axis=1) - 1.0) * 100.0
    above10 = yy >= 0.1
    above90 = yy >= 0.9
    t10 = np.where(above10.any(axis=1), t[np.argmax(above10, axis=1)], np.inf)
    t90 = np.where(above90.any(axis=1), t[np.argmax(above90, axis=1)], np.inf)
    with np.errstate(invalid="ignore"):  # inf - inf: never rose, rise time nan
        rise = t90 - t10
    return StepStats(settling_time_s=ts, undershoot_pct=us, overshoot_pct=os_, rise_time_s=rise)


@dataclass(frozen=True)
class BatchMargins:
    """Stability margins of a stack of open loops, found on a frequency grid.

    The selection follows python-control's ``stability_margins``: the gain margin closest to
    1 (smallest ``|log GM|``) over the crossings of the negative real axis, the phase margin
    smallest in magnitude over the gain crossovers; the delay margin is ``min(PM_i / wc_i)``
    as in :func:`tools.design.analysis.loop_margins`.

    Attributes
    ----------
    gain_margin : ndarray
        [-] (``inf`` without a phase crossover).
    phase_margin_deg : ndarray
        [deg] (``inf`` without a gain crossover).
    gain_crossover_rad_s : ndarray
        [rad/s] of that phase margin (``nan`` when none).
    delay_margin_s : ndarray
        [s] (``inf`` without a gain crossover).
    """

    gain_margin: NDArray[np.float64]
    phase_margin_deg: NDArray[np.float64]
    gain_crossover_rad_s: NDArray[np.float64]
    delay_margin_s: NDArray[np.float64]

    @property
    def gain_margin_db(self) -> NDArray[np.float64]:
        """Gain margin in [dB]."""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(self.gain_margin)


def margins(num: ArrayLike, den: ArrayLike, w_rad_s: ArrayLike) -> BatchMargins:
    """Gain, phase and delay margins of a stack of open loops ``L = num / den``.

    Crossings are bracketed on the grid ``w_rad_s`` and located by linear interpolation
    (in log frequency; log magnitude for the gain crossover, the imaginary part for the
    phase crossover), so the grid must be fine enough to separate neighbouring crossings:
    with 4000 points over six decades the margins agree with python-control's exact
    polynomial method to about 0.01 deg and 1e-4 (see the tests).

    Parameters
    ----------
    num, den : array_like
        ``(B, m)``, ``(B, k)`` stacks (or single polynomials).
    w_rad_s : array_like
        Increasing frequency grid [rad/s], logarithmic spacing recommended.

    Returns
    -------
    BatchMargins
    """
    w = np.asarray(w_rad_s, dtype=float).ravel()
    lw = np.log(w)
    lj = polyval(num, 1j * w) / polyval(den, 1j * w)
    rows = lj.shape[0]
    gm = np.full(rows, np.inf)
    pm = np.full(rows, np.inf)
    wc_out = np.full(rows, np.nan)
    dm = np.full(rows, np.inf)
    # Gain crossovers: sign changes of log|L|.
    lm = np.log(np.abs(lj))
    bi, bk = np.nonzero(np.signbit(lm[:, :-1]) != np.signbit(lm[:, 1:]))
    if bi.size:
        f = lm[bi, bk] / (lm[bi, bk] - lm[bi, bk + 1])
        lwc = lw[bk] + f * (lw[bk + 1] - lw[bk])
        wc = np.exp(lwc)
        l0, l1 = lj[bi, bk], lj[bi, bk + 1]
        # Phase at the crossover: interpolate the phase increment (no wrapping across the step).
        ph = np.angle(l0) + f * np.angle(l1 / l0)
        pmi = np.remainder(np.degrees(ph), 360.0) - 180.0
        dmi = np.radians(np.remainder(pmi, 360.0)) / wc
        order = np.lexsort((np.abs(pmi), bi))
        bi_o, pm_o, wc_o = bi[order], pmi[order], wc[order]
        first = np.r_[True, bi_o[1:] != bi_o[:-1]]
        pm[bi_o[first]] = pm_o[first]
        wc_out[bi_o[first]] = wc_o[first]
        np.minimum.at(dm, bi, dmi)
    # Phase crossovers: sign changes of Im L where Re L < 0.
    im = lj.imag
    ci, ck = np.nonzero(np.signbit(im[:, :-1]) != np.signbit(im[:, 1:]))
    if ci.size:
        f = im[ci, ck] / (im[ci, ck] - im[ci, ck + 1])
        re = lj.real[ci, ck] + f * (lj.real[ci, ck + 1] - lj.real[ci, ck])
        keep = re < 0.0
        ci, re = ci[keep], re[keep]
        gmi = 1.0 / np.abs(re)
        score = np.abs(np.log(gmi))
        order = np.lexsort((score, ci))
        ci_o, gm_o = ci[order], gmi[order]
        first = np.r_[True, ci_o[1:] != ci_o[:-1]] if ci_o.size else np.zeros(0, bool)
        gm[ci_o[first]] = gm_o[first]
    return BatchMargins(gain_margin=gm, phase_margin_deg=pm, gain_crossover_rad_s=wc_out, delay_margin_s=dm)
