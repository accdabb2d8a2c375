"""Realisation of a controller for a fixed loop period: SIMO state space, Tustin, anti-windup.

A controller arrives as polynomials over one common denominator, one numerator per
output (error ``e = r - y`` [rad] in; aileron ``u`` [rad], augmentation ``w`` [rad] and any
term signals out). It is realised once as a continuous state space, discretised once at
the loop period, and given the anti-windup gain and the bumpless-reset direction that the
run-time step needs. The two-degree-of-freedom controllers (inputs ``[r, y]``) are realised
here too (:func:`realise_two_dof`).

A flight builds its controller with this module, so it needs numpy only: the controllable
canonical form and the discretisations are written out (they are the formulas of scipy.signal's
``tf2ss`` and ``cont2discrete``, which would import scipy.signal's whole filter-design stack into
the flight process), and so are the balancing and the Riccati equation of the anti-windup gain
(:mod:`companion.design._linalg`, for scipy.linalg's ~0.11 CPU s of import in each flight process).
python-control is not imported here: its adapters (a realisation as a ``control.StateSpace``, a
plant sampled with a zero-order hold) are in :mod:`tools.design.realise`, and the tests check
both against the libraries.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.sampling import zoh

from ._linalg import balance_scaling, solve_discrete_are
from ._poly import pad_to, strip_common_origin_roots, trim

__all__ = [
    "DiscretisationMethod",
    "Realisation",
    "TwoInputRealisation",
    "StateSpaceArrays",
    "continuous_arrays",
    "tf2ss",
    "discretise",
    "realise",
    "realise_two_dof",
    "antiwindup_gain",
    "bumpless_direction",
    "properise",
]

StateSpaceArrays = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
"""``(A, B, C, D)`` as float arrays."""


class DiscretisationMethod(str, enum.Enum):
    """How the continuous controller is discretised (scipy ``cont2discrete`` names)."""

    TUSTIN = "bilinear"
    ZOH = "zoh"


def tf2ss(nums: ArrayLike, den: ArrayLike) -> StateSpaceArrays:
    """Controllable canonical form of several numerators over one denominator.

    The formula of ``scipy.signal.tf2ss`` (the same matrices to the last bit, which the
    tests check), without importing scipy.signal.

    Parameters
    ----------
    nums : array_like
        Shape (p, m) or (m,): numerators, highest power first, each at most as long as ``den``.
    den : array_like
        Denominator, leading coefficient non-zero.
    """
    num = np.atleast_2d(np.asarray(nums, dtype=float))
    d = trim(den)
    num, d = num / d[0], d / d[0]
    k = d.size
    if num.shape[1] > k:
        raise ValueError(f"improper: numerator length {num.shape[1]} > denominator length {k}")
    num = np.hstack([np.zeros((num.shape[0], k - num.shape[1])), num])
    if k == 1:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((num.shape[0], 1)), num[:, :1].copy()
    a = np.r_[-np.array([d[1:]]), np.eye(k - 2, k - 1)]
    b = np.eye(k - 1, 1)
    c = num[:, 1:] - np.outer(num[:, 0], d[1:])
    return a, b, c, num[:, :1].copy()


def continuous_arrays(outputs: Mapping[str, ArrayLike], den: ArrayLike) -> StateSpaceArrays:
    """Continuous SIMO state space of ``{name: num / den}`` as ``(A, B, C, D)`` arrays.

    Parameters
    ----------
    outputs : mapping of str to array_like
        Numerator coefficients per output, highest power first; every one proper over
        ``den``. The order of the mapping is the order of the outputs (rows of C, D).
    den : array_like
        Common denominator.

    Returns
    -------
    tuple of ndarray
        One input; order ``deg den`` (after cancelling factors of ``s`` common to
        everything, e.g. a PI with ki = 0).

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
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((len(names), 0)), gain
    # Several numerators over one denominator (python-control 0.10 cannot realise a
    # multi-output transfer function without slycot). A diagonal similarity (LAPACK's balancing,
    # as scipy.linalg.matrix_balance) then evens out the companion matrix's scaling before it is
    # discretised.
    num2 = np.vstack([pad_to(trim(n), d.size) for n in nums])
    a, b, c, dd = tf2ss(num2, d)
    scale = balance_scaling(a)
    a = (a * scale) / scale[:, None] + 0.0  # T^-1 A T with T = diag(scale); + 0.0 drops -0.0
    b = b / scale[:, None] + 0.0
    c = c * scale[None, :] + 0.0
    return a, b, c, dd


def discretise(sys_c: StateSpaceArrays, dt_s: float, method: DiscretisationMethod) -> StateSpaceArrays:
    """Discretise ``(A, B, C, D)`` at ``dt_s`` [s], once.

    Tustin: ``Ad = (I - A T/2)^-1 (I + A T/2)``, ``Bd = (I - A T/2)^-1 B T``,
    ``Cd = C (I - A T/2)^-1``, ``Dd = D + C Bd / 2``; ZOH: ``[Ad Bd; 0 I] = expm([A B; 0 0] T)``,
    ``Cd = C``, ``Dd = D``. Both are ``scipy.signal.cont2discrete``'s formulas: Tustin
    evaluated the same way (the tests compare it bit for bit), ZOH with
    :func:`protocol.sampling.zoh`'s exponential (numpy's, within 1e-14 of scipy's).
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in sys_c)
    n = a.shape[0]
    if n == 0:
        return a, b, c, d
    if method is DiscretisationMethod.TUSTIN:
        alpha = 0.5
        ima = np.eye(n) - alpha * dt_s * a
        ad = np.linalg.solve(ima, np.eye(n) + (1.0 - alpha) * dt_s * a)
        bd = np.linalg.solve(ima, dt_s * b)
        cd = np.linalg.solve(ima.transpose(), c.transpose()).transpose()
        dd = d + alpha * np.dot(c, bd)
        return ad, bd, cd, dd
    if method is DiscretisationMethod.ZOH:
        ad, bd = zoh(a, b, dt_s)
        return ad, bd, c, d
    raise ValueError(f"unknown discretisation method {method!r}")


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
    p = solve_discrete_are(a.T, c_u.T, b @ b.T, r, s)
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
    continuous_abcd : tuple of ndarray
        The continuous state space ``(A, B, C, D)`` (rows of C, D follow ``outputs``);
        ``tools.design.realise.realisation_ss`` gives it as a ``control.StateSpace``.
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
    inputs : tuple of str
        Input names: ``("e",)`` (the true error) or ``("r", "y")``.
    """

    continuous_abcd: StateSpaceArrays
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    d: NDArray[np.float64]
    h: NDArray[np.float64]
    x1: NDArray[np.float64]
    dt_s: float
    method: DiscretisationMethod
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]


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
    sys_c = continuous_arrays(outputs, den)
    a, b, c, d = discretise(sys_c, float(dt_s), method)
    h = antiwindup_gain(a, b, c[[0], :], d[[0], :])
    x1 = bumpless_direction(a, c[[0], :])
    return Realisation(
        continuous_abcd=sys_c,
        a=np.ascontiguousarray(a), b=np.ascontiguousarray(b),
        c=np.ascontiguousarray(c), d=np.ascontiguousarray(d),
        h=h, x1=x1, dt_s=float(dt_s), method=method, outputs=tuple(outputs), inputs=("e",),
    )


@dataclass(frozen=True)
class TwoInputRealisation(Realisation):
    """A :class:`Realisation` with two inputs ``[r, y]``.

    ``b`` and ``d`` have two columns (reference, measured roll). The state is
    ``[x_F; x_K]``: pre-filter first, then the feedback controller.

    Attributes
    ----------
    x_ref : ndarray
        Shape (n,): the steady state per unit of a constant reference equal to the measured
        roll (pre-filter settled, feedback controller at rest, zero output). ``x = u0 x1 +
        y0 x_ref`` holds aileron ``u0`` for ever at ``r = y = y0``: the bumpless start.
    n_prefilter : int
        Number of pre-filter states (the first ones).
    """

    x_ref: NDArray[np.float64]
    n_prefilter: int


def _prefilter_ss(f_num: ArrayLike, f_den: ArrayLike) -> StateSpaceArrays:
    # SISO controllable canonical form of the pre-filter.
    fn, fd = trim(f_num), trim(f_den)
    if fd.size == 1:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(fn[0] / fd[0])]])
    if fn.size > fd.size:
        raise ValueError(f"pre-filter is improper: numerator degree {fn.size - 1} > {fd.size - 1}")
    return tf2ss(fn, fd)


def _cascade(f: StateSpaceArrays, k: StateSpaceArrays) -> StateSpaceArrays:
    # r_f = Cf xf + Df r; e_f = r_f - y; out = Ck xk + Dk e_f; outputs: K's rows then r_f.
    af, bf, cf, df = f
    ak, bk, ck, dk = k
    nf, nk = af.shape[0], ak.shape[0]
    a = np.zeros((nf + nk, nf + nk))
    a[:nf, :nf] = af
    a[nf:, :nf] = bk @ cf
    a[nf:, nf:] = ak
    b = np.zeros((nf + nk, 2))
    b[:nf, 0] = bf[:, 0]
    b[nf:, 0] = (bk @ df)[:, 0]
    b[nf:, 1] = -bk[:, 0]
    rows = ck.shape[0] + 1
    c = np.zeros((rows, nf + nk))
    c[:-1, :nf] = dk @ cf
    c[:-1, nf:] = ck
    c[-1, :nf] = cf[0]
    d = np.zeros((rows, 2))
    d[:-1, 0] = (dk @ df)[:, 0]
    d[:-1, 1] = -dk[:, 0]
    d[-1, 0] = df[0, 0]
    return a + 0.0, b + 0.0, c + 0.0, d + 0.0


def realise_two_dof(
    k_outputs: Mapping[str, ArrayLike],
    k_den: ArrayLike,
    f_num: ArrayLike,
    f_den: ArrayLike,
    dt_s: float,
    method: DiscretisationMethod = DiscretisationMethod.TUSTIN,
) -> TwoInputRealisation:
    """Realise ``u = K (F r - y)`` as one state space with inputs ``[r, y]``.

    ``F`` and ``K`` are each realised and discretised once (Tustin by default, so the
    cascade is the Tustin image of ``K F``), then stacked. Anti-windup acts on K's states
    only (``H = [0; H_K]``, with ``H_K`` from :func:`realise`): the
    pre-filter is outside the loop and has nothing to wind up, so ``A - H C_u`` is block
    triangular with the pre-filter's poles and K's observer poles.

    Parameters
    ----------
    k_outputs : mapping of str to array_like
        K's numerators on its input ``e_f = F r - y`` (first: the aileron ``u``).
    k_den : array_like
        K's denominator.
    f_num, f_den : array_like
        The pre-filter (unit DC gain, stable, proper).
    dt_s : float
        Loop period [s].
    method : DiscretisationMethod

    Returns
    -------
    TwoInputRealisation
        Outputs: K's outputs in order, then ``"r_f"`` (the filtered reference).
    """
    rk = realise(k_outputs, k_den, dt_s, method)
    sys_f = _prefilter_ss(f_num, f_den)
    fd = discretise(sys_f, float(dt_s), method)
    a, b, c, d = _cascade(fd, (rk.a, rk.b, rk.c, rk.d))
    cont = _cascade(sys_f, rk.continuous_abcd)
    names = (*rk.outputs, "r_f")
    nf = fd[0].shape[0]
    h = np.vstack([np.zeros((nf, 1)), rk.h])
    x1 = np.concatenate([np.zeros(nf), rk.x1])
    x_ref = np.zeros(a.shape[0])
    if nf:
        x_ref[:nf] = np.linalg.solve(np.eye(nf) - fd[0], fd[1][:, 0])
    return TwoInputRealisation(
        continuous_abcd=cont,
        a=np.ascontiguousarray(a), b=np.ascontiguousarray(b),
        c=np.ascontiguousarray(c), d=np.ascontiguousarray(d),
        h=h, x1=x1, dt_s=float(dt_s), method=method, outputs=names, inputs=("r", "y"),
        x_ref=x_ref, n_prefilter=nf,
    )
