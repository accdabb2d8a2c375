"""Two-degree-of-freedom roll controllers ``u = K (F r - y)``: reference pre-filter, closed form, realisation.

``K`` is the ``pi-ffc`` feedback controller (a PI plus the zero-DC-gain compensator
``beta (Gmp - G)``; ``beta = 0`` is the plain PI) and ``F`` a stable reference pre-filter of
unit DC gain::

    F(s) = (tz s + 1) / (tp^2 s^2 + 2 zeta tp s + 1)        (tp = 0, tz = 0: F = 1)

``F`` acts on the reference only, outside the feedback loop: the loop ``K G`` and therefore
every stability margin are those of ``K`` alone, while the reference response of the true roll
becomes ``F K G / (1 + K G)``. That is the natural way to trade undershoot for settling time
against the right-half-plane zero (see :mod:`companion.design.frontier`). A general 2-DOF
controller is ``u = C_r r - C_y y``; here ``C_r = K F`` and ``C_y = K``.

In the companion's single-input convention (the true error ``e = r - y``) the same controller is
``u = K e + K (F - 1) r``: a feedback path and a reference feed-forward path.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.signal as sig
from numpy.typing import ArrayLike, NDArray

from ._poly import pad_to, trim
from .compensators import pi_ffc_closed_form, pi_ffc_true_roll
from .realise import DiscretisationMethod, Realisation, realise

__all__ = [
    "TwoDOFParams",
    "prefilter_polys",
    "prefilter_tf",
    "two_dof_closed_form",
    "two_dof_true_roll",
    "TwoInputRealisation",
    "realise_two_dof",
]


@dataclass(frozen=True)
class TwoDOFParams:
    """Parameters of ``u = K (F r - y)``.

    Attributes
    ----------
    kp : float
        PI proportional gain [rad/rad].
    ki : float
        PI integral gain [1/s].
    beta : float
        Weight of the zero-DC-gain compensator in K [-] (0: plain PI).
    tz : float
        Pre-filter zero time constant [s] (>= 0).
    tp : float
        Pre-filter pole time constant [s] (>= 0; 0 with tz = 0 means no pre-filter).
    zeta : float
        Pre-filter damping ratio [-] (> 0).
    """

    kp: float
    ki: float
    beta: float
    tz: float
    tp: float
    zeta: float

    def as_dict(self) -> dict[str, float]:
        """Plain floats keyed like the companion's ``--param`` names."""
        return {k: float(v) for k, v in self.__dict__.items()}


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


def prefilter_tf(tz: float, tp: float, zeta: float) -> ct.TransferFunction:
    """The pre-filter ``F(s)`` as a transfer function (unit DC gain)."""
    n, d = prefilter_polys(tz, tp, zeta)
    return ct.tf(n, d)


def two_dof_closed_form(params: TwoDOFParams, plant: ct.TransferFunction) -> dict[str, NDArray[np.float64]]:
    """Closed form on the true error and the reference, as polynomials over one denominator.

    With ``K = (u_k, w_k, e_aug_k) / den_k`` from :func:`~companion.design.compensators.pi_ffc_closed_form`
    and ``F = Nf / Df``::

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
    cf = pi_ffc_closed_form(params.kp, params.ki, plant, params.beta)
    fn, fd = prefilter_polys(params.tz, params.tp, params.zeta)
    diff = np.polysub(pad_to(fn, fd.size), fd)
    out = {"den": trim(np.polymul(cf["den"], fd))}
    for key in ("u", "w", "e_aug"):
        out[key] = trim(np.polymul(cf[key], fd))
        out[f"{key}_r"] = trim(np.polymul(cf[key], diff)) if np.any(diff) else np.zeros(1)
    out.update(k_den=cf["den"], k_u=cf["u"], k_w=cf["w"], k_e_aug=cf["e_aug"], f_num=fn, f_den=fd)
    return out


def two_dof_true_roll(params: TwoDOFParams, plant: ct.TransferFunction, *,
                      plant_gain: float = 1.0) -> ct.TransferFunction:
    """Reference -> true roll, ``F K G' / (1 + K G')`` with ``G' = plant_gain * G``.

    ``K`` is designed on ``plant``; for ``plant_gain = 1`` the plant's poles cancel exactly
    and this is ``F C G / (1 + C (G + Gp))``.
    """
    t = pi_ffc_true_roll(params.kp, params.ki, plant, params.beta, plant_gain=plant_gain)
    return prefilter_tf(params.tz, params.tp, params.zeta) * t


@dataclass(frozen=True)
class TwoInputRealisation(Realisation):
    """A :class:`~companion.design.realise.Realisation` with two inputs ``[r, y]``.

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


def _prefilter_ss(f_num: ArrayLike, f_den: ArrayLike) -> ct.StateSpace:
    # SISO controllable canonical form (scipy's tf2ss on the unpadded numerator: no warning
    # about the leading zero that padding a strictly proper F would add).
    fn, fd = trim(f_num), trim(f_den)
    if fd.size == 1:
        return ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[float(fn[0] / fd[0])]])
    if fn.size > fd.size:
        raise ValueError(f"pre-filter is improper: numerator degree {fn.size - 1} > {fd.size - 1}")
    a, b, c, d = sig.tf2ss(fn, fd)
    return ct.ss(a, b, c, d)


def _discrete(sys_c: ct.StateSpace, dt_s: float, method: DiscretisationMethod) -> tuple[NDArray[np.float64], ...]:
    a, b, c, d = (np.asarray(m, dtype=float) for m in ct.ssdata(sys_c))
    if a.shape[0] == 0:
        return a, b, c, d
    ad, bd, cd, dd, _ = sig.cont2discrete((a, b, c, d), dt_s, method=method.value)
    return ad, bd, cd, dd


def _cascade(f: tuple[NDArray[np.float64], ...], k: tuple[NDArray[np.float64], ...]) -> tuple[NDArray[np.float64], ...]:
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
    only (``H = [0; H_K]``, with ``H_K`` from :func:`~companion.design.realise.realise`): the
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
    fd = _discrete(sys_f, dt_s, method)
    a, b, c, d = _cascade(fd, (rk.a, rk.b, rk.c, rk.d))
    fc = tuple(np.asarray(m, dtype=float) for m in ct.ssdata(sys_f))
    kc = tuple(np.asarray(m, dtype=float) for m in ct.ssdata(rk.continuous))
    ac, bc, cc, dc = _cascade(fc, kc)
    names = (*rk.outputs, "r_f")
    cont = ct.ss(ac, bc, cc, dc, inputs=["r", "y"], outputs=list(names))
    nf = fd[0].shape[0]
    h = np.vstack([np.zeros((nf, 1)), rk.h])
    x1 = np.concatenate([np.zeros(nf), rk.x1])
    x_ref = np.zeros(a.shape[0])
    if nf:
        x_ref[:nf] = np.linalg.solve(np.eye(nf) - fd[0], fd[1][:, 0])
    return TwoInputRealisation(
        continuous=cont,
        a=np.ascontiguousarray(a), b=np.ascontiguousarray(b),
        c=np.ascontiguousarray(c), d=np.ascontiguousarray(d),
        h=h, x1=x1, dt_s=float(dt_s), method=method, outputs=names,
        x_ref=x_ref, n_prefilter=nf,
    )
