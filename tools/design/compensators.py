"""The zero-DC-gain parallel compensator (``pi-ffc``): PI plus ``Gp = beta (Gmp - G)``.

``Gmp`` is the plant with its right-half-plane zeros reflected into the left half plane
(same poles, same DC gain), so ``Gp(0) = 0``. The compensator adds ``w = Gp u`` to the
measured roll (the augmented output ``y + w``, for ``beta = 1`` the output of ``Gmp``);
closing that inner loop gives one controller on the TRUE error::

    u = C / (1 + C Gp) e        w = Gp C / (1 + C Gp) e

Because ``Gp(0) = 0`` the denominator keeps C's pole at 0: the controller integrates the
true error and the roll angle settles on the reference (unlike the thesis's FFC). For
``beta = 1`` and an exact model the true roll is ``C G / (1 + C Gmp)``, a loop designed on a
minimum-phase plant times the all-pass ``G / Gmp``; ``beta`` in [0, 1] blends between the
plain PI (0) and that full reflection (1). The RHP zeros stay in the true roll response
whatever is done (the undershoot bound of docs/design.md section 4).

Full reflection is not the fastest on the true roll: as the loop gain grows the true roll
tends to the all-pass ``G / Gmp`` itself, whose step response settles (2 %) only after
19.4 s (its pole at -0.2497 mirrors the slow RHP zero); within 45 deg / 6 dB the best
``beta = 1`` design took about 24 s. The tuner (:func:`tune_pi_ffc`) lands on
``beta = 0.5`` for thesis-roll.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np
from numpy.typing import NDArray

from companion.design._poly import pad_to, trim
from companion.design.closed_forms import gp_num as _gp_num
from companion.design.closed_forms import pi_ffc_polys
from companion.design.closed_forms import reflected_num as _reflected_num
from companion.design.models import Model
from companion.design.params import PI_FFC_F16, PI_FFC_THESIS_ROLL, PIFFCParams

from .analysis import Margins, loop_margins
from .pi import tune_pi

__all__ = [
    "PIFFCParams",
    "PIFFCDesign",
    "PI_FFC_THESIS_ROLL",
    "PI_FFC_F16",
    "PI_FFC_RULE",
    "reflect_rhp_zeros",
    "parallel_compensator",
    "pi_ffc_closed_form",
    "pi_ffc_controller_tfs",
    "pi_ffc_true_roll",
    "pi_ffc_params",
    "evaluate_pi_ffc",
    "slowest_real_pole",
    "tune_pi_ffc",
]

PI_FFC_RULE = (
    "PI zero on the plant's slowest real pole (ki = p_slow kp); kp and the compensator "
    "weight beta in [0, 1] minimise the 1 % settling time of the TRUE roll unit-step "
    "response subject to: controller and closed loop stable, phase margin >= 45 deg and "
    "gain margin >= 6 dB on the loop K G at the plant input"
)


def reflect_rhp_zeros(plant: ct.TransferFunction) -> ct.TransferFunction:
    """``Gmp``: the plant with every right-half-plane zero ``z`` moved to ``-conj(z)``.

    Same poles, same magnitude on the imaginary axis, same DC gain (the sign flip that an
    odd number of real reflected zeros would cause is undone), minimum phase.

    Parameters
    ----------
    plant : control.TransferFunction
        SISO plant.
    """
    num = trim(plant.num[0][0])
    den = trim(plant.den[0][0])
    return ct.tf(_reflected_num(num), den)


def parallel_compensator(plant: ct.TransferFunction, beta: float = 1.0) -> ct.TransferFunction:
    """``Gp = beta (Gmp - G)``, zero DC gain (the numerator's constant is exactly 0).

    Parameters
    ----------
    plant : control.TransferFunction
    beta : float
        Weight [-].
    """
    num = trim(plant.num[0][0])
    den = trim(plant.den[0][0])
    return ct.tf(_gp_num(num, beta), den)


def pi_ffc_closed_form(
    kp: float, ki: float, plant: ct.TransferFunction, beta: float = 1.0
) -> dict[str, NDArray[np.float64]]:
    """:func:`~companion.design.closed_forms.pi_ffc_polys` (which documents the closed form) for a
    python-control plant."""
    return pi_ffc_polys(kp, ki, plant.num[0][0], plant.den[0][0], beta)


def pi_ffc_controller_tfs(
    kp: float, ki: float, plant: ct.TransferFunction, beta: float = 1.0
) -> tuple[ct.TransferFunction, ct.TransferFunction]:
    """``(K_u, K_w)``: error -> aileron and error -> augmentation."""
    cf = pi_ffc_closed_form(kp, ki, plant, beta)
    return ct.tf(cf["u"], cf["den"]), ct.tf(cf["w"], cf["den"])


def pi_ffc_true_roll(
    kp: float, ki: float, plant: ct.TransferFunction, beta: float = 1.0, *, plant_gain: float = 1.0
) -> ct.TransferFunction:
    """Reference -> true roll, ``K G' / (1 + K G')``, in reduced form.

    ``K`` is designed on ``plant`` = G; the aircraft is ``G' = plant_gain * G``. For
    ``plant_gain = 1`` this is ``C G / (1 + C (G + Gp))``: the plant's poles cancel exactly.
    """
    nc = np.array([float(kp), float(ki)])
    num = trim(plant.num[0][0])
    den_g = trim(plant.den[0][0])
    np_ = _gp_num(num, beta)
    num_true = float(plant_gain) * pad_to(num, np_.size)
    char = np.polyadd(np.polymul([1.0, 0.0], den_g), np.polymul(nc, np.polyadd(np_, num_true)))
    return ct.tf(np.polymul(nc, float(plant_gain) * num), trim(char))


def pi_ffc_params(model: str | Model) -> PIFFCParams:
    """Default ``pi-ffc`` parameters for a model."""
    return PI_FFC_THESIS_ROLL if Model(model) is Model.THESIS_ROLL else PI_FFC_F16


@dataclass(frozen=True)
class PIFFCDesign:
    """A ``pi-ffc`` design and how it does on the TRUE roll angle (unit step).

    Attributes
    ----------
    params : PIFFCParams
    settling_time_s : float
        2 % settling time of the true roll on the nominal plant [s] (``inf`` if never).
    settling_time_1pct_s : float
        1 % settling time of the same [s] (the tuner's objective).
    robust_settling_time_s : float
        Worst 2 % settling time over the plant-gain errors evaluated [s].
    undershoot_pct, overshoot_pct : float
        Of the true roll on the nominal plant [%].
    margins : Margins or None
        Margins of the loop K G (None when not computed).
    rule : str
    """

    params: PIFFCParams
    settling_time_s: float
    settling_time_1pct_s: float
    robust_settling_time_s: float
    undershoot_pct: float
    overshoot_pct: float
    margins: Margins | None
    rule: str = field(default=PI_FFC_RULE)


def _fast_step(num: NDArray[np.float64], den: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    # Modal step response of a strictly proper, stable T = num/den with simple poles:
    # y(t) = sum_i r_i (exp(p_i t) - 1) / p_i, r_i = num(p_i) / den'(p_i). Written out
    # because the tuner evaluates ~1300 candidates and python-control's step_response
    # costs ~20 ms each; the numbers reported for a chosen design come from
    # python-control's step_info (see the tests).
    p = np.roots(den)
    r = np.polyval(num, p) / np.polyval(np.polyder(den), p)
    coef = r / p
    return np.real(np.exp(np.outer(t, p)) @ coef - np.sum(coef))


def _settling(y: NDArray[np.float64], t: NDArray[np.float64], band: float = 0.02) -> float:
    # Last time |y - 1| > band, on the grid (python-control step_info uses the same definition).
    out = np.nonzero(np.abs(y - 1.0) > band)[0]
    if out.size == 0:
        return 0.0
    if out[-1] + 1 >= t.size:
        return math.inf
    return float(t[out[-1] + 1])


def evaluate_pi_ffc(
    params: PIFFCParams,
    plant: ct.TransferFunction,
    *,
    gain_errors: tuple[float, ...] = (0.95, 1.0, 1.05),
    t_end_s: float = 150.0,
    dt_s: float = 0.02,
    with_margins: bool = True,
) -> PIFFCDesign | None:
    """True-roll step metrics and loop margins of one ``pi-ffc`` design.

    The controller is designed on ``plant``; the true roll is evaluated on ``g * plant``
    for each ``g`` in ``gain_errors`` (1.0 is the nominal case and must be included).

    Returns ``None`` when the controller or a closed loop is unstable.
    """
    cf = pi_ffc_closed_form(params.kp, params.ki, plant, params.beta)
    if np.any(np.roots(cf["den"]).real > 1e-9):
        return None
    t = np.arange(0.0, t_end_s + dt_s / 2, dt_s)
    nominal: tuple[float, float, float, float] | None = None
    worst = 0.0
    for g in gain_errors:
        t_cl = pi_ffc_true_roll(params.kp, params.ki, plant, params.beta, plant_gain=g)
        if np.any(np.real(np.roots(t_cl.den[0][0])) >= 0.0):
            return None
        y = _fast_step(t_cl.num[0][0], t_cl.den[0][0], t)
        ts = _settling(y, t)
        worst = max(worst, ts)
        if g == 1.0:
            nominal = (ts, _settling(y, t, 0.01), max(0.0, -float(y.min())) * 100.0,
                       max(0.0, float(y.max()) - 1.0) * 100.0)
    if nominal is None:
        raise ValueError("gain_errors must include 1.0 (the nominal plant)")
    m = loop_margins(ct.tf(cf["u"], cf["den"]) * plant) if with_margins else None
    return PIFFCDesign(
        params=params,
        settling_time_s=nominal[0],
        settling_time_1pct_s=nominal[1],
        robust_settling_time_s=worst,
        undershoot_pct=nominal[2],
        overshoot_pct=nominal[3],
        margins=m,
    )


def slowest_real_pole(plant: ct.TransferFunction) -> float | None:
    """Magnitude of the plant's slowest stable real pole [rad/s], or None if it has none."""
    poles = np.atleast_1d(plant.poles())
    real = [-p.real for p in poles if abs(p.imag) <= 1e-12 * max(1.0, abs(p)) and p.real < 0]
    return min(real) if real else None


def tune_pi_ffc(
    plant: ct.TransferFunction,
    *,
    min_phase_margin_deg: float = 45.0,
    min_gain_margin_db: float = 6.0,
    kp_factors: NDArray[np.float64] | None = None,
    betas: NDArray[np.float64] | None = None,
) -> PIFFCDesign:
    """Choose ``pi-ffc``'s kp, ki and beta by :data:`PI_FFC_RULE`.

    1. The PI zero goes on the plant's slowest real pole (``ki = p_slow kp``; thesis-roll:
       0.06798 rad/s). Both terms of the true-roll characteristic polynomial
       ``s D + Nc (N + Np)`` then vanish there, so that mode cancels from the reference
       response: no slow tail hovering at the edge of the settling band. (Without it the
       settling time was a knife edge: a design optimised to 14.0 s took 29.8 s once its
       gains were rounded to three digits.) It stays in the load-disturbance response, as
       in any controller that cancels a stable plant pole. A plant without a stable real
       pole keeps :func:`tune_pi`'s ratio ki/kp.
    2. kp and beta are chosen on a grid (kp from 0.5x to 3x the :func:`tune_pi` gain,
       beta in [0, 1]) to minimise the 1 % settling time of the true roll subject to the
       margins; the 1 % band is the objective so that the reported 2 % settling time has
       room to spare.

    Parameters
    ----------
    plant : control.TransferFunction
        Stable SISO plant [rad/rad].
    min_phase_margin_deg, min_gain_margin_db : float
        Constraints on the loop K G [deg], [dB].
    kp_factors : ndarray, optional
        Multiples of the :func:`tune_pi` kp to scan (default 61 points, 0.5x-3x).
    betas : ndarray, optional
        Compensator weights to scan (default 0, 0.05, ..., 1).

    Returns
    -------
    PIFFCDesign

    Raises
    ------
    ValueError
        When no grid point meets the margins.
    """
    base = tune_pi(plant).gains
    p_slow = slowest_real_pole(plant)
    ratio = p_slow if p_slow is not None else base.ki / base.kp
    factors = np.geomspace(0.5, 3.0, 61) if kp_factors is None else np.asarray(kp_factors, dtype=float)
    bs = np.linspace(0.0, 1.0, 21) if betas is None else np.asarray(betas, dtype=float)
    best: PIFFCDesign | None = None
    for beta in bs:
        for f in factors:
            kp = float(base.kp * f)
            p = PIFFCParams(kp, kp * ratio, float(beta))
            d = evaluate_pi_ffc(p, plant, gain_errors=(1.0,), with_margins=False)
            if d is None or not math.isfinite(d.settling_time_1pct_s):
                continue
            if best is not None and d.settling_time_1pct_s >= best.settling_time_1pct_s:
                continue
            d = evaluate_pi_ffc(p, plant)
            if (
                d is not None
                and d.margins is not None
                and d.margins.phase_margin_deg >= min_phase_margin_deg
                and d.margins.gain_margin_db >= min_gain_margin_db
            ):
                best = d
    if best is None:
        raise ValueError("no pi-ffc design meets the margins on this plant")
    return best
