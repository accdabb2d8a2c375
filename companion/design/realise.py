"""Realisation of a controller for a fixed loop period: SIMO state space, Tustin, anti-windup.

A controller arrives as polynomials over one common denominator, one numerator per
output (error ``e = r - y`` [rad] in; aileron ``u`` [rad], augmentation ``w`` [rad] and any
term signals out). It is realised once as a continuous state space, discretised once at
the loop period, and given the anti-windup gain and the bumpless-reset direction that the
run-time step needs.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla
import scipy.signal as sig
from numpy.typing import ArrayLike, NDArray

from ._poly import pad_to, strip_common_origin_roots, trim

__all__ = [
    "DiscretisationMethod",
    "Realisation",
    "continuous_ss",
    "realise",
    "antiwindup_gain",
    "bumpless_direction",
    "zoh_plant",
    "properise",
]


class DiscretisationMethod(str, enum.Enum):
    """How the continuous controller is discretised (scipy ``cont2discrete`` names)."""

    TUSTIN = "bilinear"
    ZOH = "zoh"


def continuous_ss(outputs: Mapping[str, ArrayLike], den: ArrayLike) -> ct.StateSpace:
    """Continuous SIMO state space of ``{name: num / den}``.

    Parameters
    ----------
    outputs : mapping of str to array_like
        Numerator coefficients per output, highest power first; every one proper over
        ``den``. The order of the mapping is the order of the outputs.
    den : array_like
        Common denominator.

    Returns
    -------
    control.StateSpace
        One input, ``len(outputs)`` outputs named after the keys; order ``deg den`` (after
        cancelling factors of ``s`` common to everything, e.g. a PI with ki = 0).

    Raises
    ------
    ValueError
        When an output is improper (it needs a filter first, see ``properise``).
    """
    names = list(outputs)
    nums, d = strip_common_origin_roots([trim(outputs[k]) for k in names], trim(den))
    d = trim(d)
    for k, n in zip(names, nums, strict=True):
        if trim(n).size > d.size:
            raise ValueError(f"output {k!r} is improper: numerator degree {trim(n).size - 1} > {d.size - 1}")
    if d.size == 1:
        gain = np.array([[float(trim(n)[0]) / d[0]] for n in nums])
        return ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((len(names), 0)), gain,
                     outputs=names, inputs=["e"])
    # python-control 0.10 cannot realise a multi-output transfer function without slycot;
    # scipy's tf2ss takes several numerators over one denominator (controllable canonical
    # form). A diagonal similarity (matrix_balance) then evens out the companion matrix's
    # scaling before it is discretised.
    num2 = np.vstack([pad_to(trim(n), d.size) for n in nums])
    a, b, c, dd = sig.tf2ss(num2, d)
    _, (scale, _perm) = sla.matrix_balance(a, permute=False, separate=True)
    a = (a * scale) / scale[:, None] + 0.0  # T^-1 A T with T = diag(scale); + 0.0 drops -0.0
    b = b / scale[:, None] + 0.0
    c = c * scale[None, :] + 0.0
    return ct.ss(a, b, c, dd, outputs=names, inputs=["e"])


def properise(
    outputs: Mapping[str, ArrayLike], den: ArrayLike, tau_s: float
) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.float64]]:
    """Make every output proper with a fast filter ``1 / (tau_s s + 1)^k`` on all outputs.

    ``k`` is the largest excess of numerator over denominator degree (0: returned
    unchanged). None of the controllers here needs it: closing the FFC's inner loop
    analytically already makes it proper although G1 is improper (see
    ``ffc_closed_form``). Kept for structures that do not.

    Parameters
    ----------
    outputs : mapping of str to array_like
    den : array_like
    tau_s : float
        Filter time constant [s], > 0; well below the loop's time scales, above the period.
    """
    d = trim(den)
    nums = {k: trim(v) for k, v in outputs.items()}
    excess = max(n.size - d.size for n in nums.values())
    if excess <= 0:
        return nums, d
    if not tau_s > 0.0:
        raise ValueError(f"tau_s must be > 0, got {tau_s}")
    filt = np.array([1.0])
    for _ in range(excess):
        filt = np.polymul(filt, [tau_s, 1.0])
    return nums, np.polymul(d, filt)


def antiwindup_gain(a: NDArray[np.float64], b: NDArray[np.float64], c_u: NDArray[np.float64],
                    d_u: NDArray[np.float64]) -> NDArray[np.float64]:
    """Anti-windup gain ``H`` of the observer form ``x+ = (A - H C_u) x + (B - H D_u) e + H sat(u)``.

    Unsaturated, ``sat(u) = C_u x + D_u e`` and this is exactly the linear controller.
    Saturated, the state is driven by the aileron actually applied, through the stable
    ``A - H C_u``, so nothing winds up. The classical choice ``H = B / D_u`` (Hanus'
    conditioning) puts the eigenvalues of ``A - H C_u`` on the controller's zeros: for a
    PI that is back-calculation with tracking time Ti = kp/ki. It fails for controllers
    whose discrete zeros sit on the unit circle: a strictly proper K (the thesis's FFC in
    closed form) gets a Tustin zero at z = -1. So ``H`` is the steady-state Kalman gain
    that estimates the state from the applied output with the error as the unknown input
    (process noise ``B e``, measurement ``u = C_u x + D_u e + v``, ``var(v) = D_u^2``): it
    tends to Hanus' gain for well-placed zeros, stays stable otherwise (the z = -1 mode of
    the FFC goes to z = -0.09), and does not depend on the state coordinates.

    Parameters
    ----------
    a, b, c_u, d_u : ndarray
        Discrete controller matrices, ``c_u`` (1 x n) and ``d_u`` (1 x 1) for the aileron.

    Returns
    -------
    ndarray
        ``H``, shape (n, 1).
    """
    n = a.shape[0]
    if n == 0:
        return np.zeros((0, 1))
    du = float(d_u.reshape(-1)[0])
    rho = du * du if du != 0.0 else float((c_u @ c_u.T)[0, 0]) + 1e-12
    r = np.array([[du * du + rho]])
    s = b * du
    p = sla.solve_discrete_are(a.T, c_u.T, b @ b.T, r, s=s)
    h = (a @ p @ c_u.T + s) / float((c_u @ p @ c_u.T + r)[0, 0])
    return np.asarray(h, dtype=float)


def bumpless_direction(a: NDArray[np.float64], c_u: NDArray[np.float64]) -> NDArray[np.float64]:
    """State ``x1`` such that ``x = u0 * x1`` gives aileron ``u0`` at zero error, at rest if possible.

    Solves ``min |(I - A) x|^2`` subject to ``C_u x = 1``: for a controller with an
    integrator the minimum is 0 (a true steady state that holds ``u0`` for ever); for one
    without, ``u0`` is output at once and then relaxes at the controller's own dynamics.

    Returns
    -------
    ndarray
        Shape (n,).
    """
    n = a.shape[0]
    if n == 0:
        return np.zeros(0)
    m = np.eye(n) - a
    kkt = np.block([[2.0 * m.T @ m, c_u.T], [c_u, np.zeros((1, 1))]])
    rhs = np.concatenate([np.zeros(n), [1.0]])
    sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    return sol[:n]


@dataclass(frozen=True)
class Realisation:
    """A controller ready to run at a fixed period.

    Attributes
    ----------
    continuous : control.StateSpace
        The continuous SIMO state space (outputs named as given).
    a, b, c, d : ndarray
        Discrete matrices at ``dt_s``; rows of ``c``, ``d`` follow ``outputs``.
    h : ndarray
        Anti-windup gain, shape (n, 1) (see :func:`antiwindup_gain`).
    x1 : ndarray
        Bumpless-reset direction, shape (n,) (see :func:`bumpless_direction`).
    dt_s : float
        Loop period [s].
    method : DiscretisationMethod
    outputs : tuple of str
        Output names; the first is the aileron ``u``.
    """

    continuous: ct.StateSpace
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    d: NDArray[np.float64]
    h: NDArray[np.float64]
    x1: NDArray[np.float64]
    dt_s: float
    method: DiscretisationMethod
    outputs: tuple[str, ...]


def realise(
    outputs: Mapping[str, ArrayLike],
    den: ArrayLike,
    dt_s: float,
    method: DiscretisationMethod = DiscretisationMethod.TUSTIN,
) -> Realisation:
    """Realise, discretise once, and prepare anti-windup and bumpless reset.

    Tustin is the default: it keeps a direct feed-through (u responds to the error of the
    same tick; ZOH of a strictly proper K would add a sample of delay), maps every stable
    pole to a stable pole at any period, and turns the integrator into the trapezoidal
    rule. The tests check the discrete loop against the continuous one at 50 Hz.

    Parameters
    ----------
    outputs : mapping of str to array_like
        Numerators per output (first: the aileron).
    den : array_like
        Common denominator.
    dt_s : float
        Loop period [s], > 0.
    method : DiscretisationMethod

    Returns
    -------
    Realisation
    """
    if not (dt_s > 0.0 and np.isfinite(dt_s)):
        raise ValueError(f"dt_s must be a positive finite period, got {dt_s}")
    sys_c = continuous_ss(outputs, den)
    a_c, b_c, c_c, d_c = (np.asarray(m, dtype=float) for m in ct.ssdata(sys_c))
    n = a_c.shape[0]
    if n == 0:
        a, b, c, d = a_c, b_c, c_c, d_c
    else:
        a, b, c, d, _ = sig.cont2discrete((a_c, b_c, c_c, d_c), dt_s, method=method.value)
    h = antiwindup_gain(a, b, c[[0], :], d[[0], :])
    x1 = bumpless_direction(a, c[[0], :])
    return Realisation(
        continuous=sys_c,
        a=np.ascontiguousarray(a), b=np.ascontiguousarray(b),
        c=np.ascontiguousarray(c), d=np.ascontiguousarray(d),
        h=h, x1=x1, dt_s=float(dt_s), method=method, outputs=tuple(outputs),
    )


def zoh_plant(plant: ct.TransferFunction, dt_s: float) -> tuple[NDArray[np.float64], ...]:
    """Zero-order-hold discretisation of a SISO plant, ``(A, B, C, D)`` at ``dt_s`` [s].

    This is exact for a piecewise-constant aileron, i.e. what the loop applies.
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in ct.ssdata(ct.ss(plant)))
    ad, bd, cd, dd, _ = sig.cont2discrete((a, b, c, d), dt_s, method="zoh")
    return ad, bd, cd, dd
