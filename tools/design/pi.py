"""PI controllers: the thesis's gains, and a phase-margin auto-tuner for any SISO plant."""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import minimize_scalar

from companion.design._poly import trim
from companion.design.models import Model
from companion.design.params import F16_PI, THESIS_PI, PIGains

from .analysis import loop_margins

__all__ = [
    "PIGains",
    "PITuning",
    "THESIS_PI",
    "F16_PI",
    "pi_tf",
    "plant_sign",
    "tune_pi",
    "pi_gains",
    "TUNING_RULE",
]

TUNING_RULE = (
    "phase margin 60 deg at the crossover that maximises the integral gain ki "
    "(the integrated error after a load step is 1/ki), loop verified: closed loop stable "
    "and the smallest phase margin over all crossovers within 0.5 deg of the target; "
    "for a plant of negative gain the gains are tuned on -G and negated"
)


@dataclass(frozen=True)
class PITuning:
    """Result of :func:`tune_pi`.

    Attributes
    ----------
    gains : PIGains
        The tuned gains (sign included).
    crossover_rad_s : float
        Gain crossover the rule chose [rad/s].
    phase_margin_deg : float
        Verified phase margin of the loop [deg].
    gain_margin : float
        Gain margin of the loop [-].
    delay_margin_s : float
        Delay margin of the loop [s].
    rule : str
        The rule followed, in words.
    """

    gains: PIGains
    crossover_rad_s: float
    phase_margin_deg: float
    gain_margin: float
    delay_margin_s: float
    rule: str = TUNING_RULE


def pi_tf(kp: float | PIGains, ki: float | None = None) -> ct.TransferFunction:
    """PI transfer function ``(kp s + ki) / s`` [rad/rad], of two gains or of a :class:`PIGains`."""
    if isinstance(kp, PIGains):
        gains = kp
    elif ki is None:
        raise TypeError("pi_tf needs ki with a numeric kp")
    else:
        gains = PIGains(kp, ki)
    return ct.tf([float(gains.kp), float(gains.ki)], [1.0, 0.0])


def plant_sign(plant: ct.TransferFunction) -> float:
    """Sign of the plant's low-frequency gain (+1 or -1).

    Uses the lowest-order non-zero coefficients of numerator and denominator, so a plant
    with an integrator (infinite DC gain) still has a sign.
    """
    num = trim(plant.num[0][0])
    den = trim(plant.den[0][0])
    n0 = next(c for c in num[::-1] if c != 0.0)
    d0 = next(c for c in den[::-1] if c != 0.0)
    return 1.0 if n0 / d0 > 0 else -1.0


def _pi_for_crossover(plant: ct.TransferFunction, w: np.ndarray, pm_deg: float) -> tuple[np.ndarray, np.ndarray]:
    # Closed form of "|C G(jw)| = 1 and arg C G(jw) = -180 + pm": the PI must supply the
    # phase phi_c = -180 + pm - arg G(jw), wrapped to (-180, 180]; kp = cos(phi_c)/|G|,
    # ki = -w sin(phi_c)/|G|. It is admissible (a true PI) only for phi_c in (-90, 0).
    g = np.asarray(plant(1j * w), dtype=complex).reshape(w.shape)
    phi_c = np.deg2rad(-180.0 + pm_deg) - np.angle(g)
    phi_c = (phi_c + np.pi) % (2.0 * np.pi) - np.pi
    mag = 1.0 / np.abs(g)
    return mag * np.cos(phi_c), -mag * np.sin(phi_c) * w


def tune_pi(
    plant: ct.TransferFunction,
    phase_margin_deg: float = 60.0,
    *,
    w_range_rad_s: tuple[float, float] | None = None,
    n_grid: int = 2000,
) -> PITuning:
    """Tune a PI controller for a SISO plant by a stated phase-margin rule.

    The rule (``TUNING_RULE``): for every candidate gain crossover ``wc`` the PI that puts
    the loop at exactly ``phase_margin_deg`` there is found in closed form; among the
    crossovers where that PI is a true PI (kp > 0, ki > 0 on the sign-corrected plant) the
    one with the largest integral gain ``ki`` is taken, and the loop is verified (stable,
    phase margin at every crossover). "The highest crossover" alone would be degenerate:
    it is where the PI may add no phase lag at all, i.e. ``ki -> 0`` (pure P). Maximising
    ``ki`` under the phase-margin constraint is the Astrom-Hagglund criterion (minimum
    integrated error for a load step) and lands close to MATLAB pidtune.

    Parameters
    ----------
    plant : control.TransferFunction
        Stable SISO plant [rad/rad].
    phase_margin_deg : float
        Target phase margin [deg].
    w_range_rad_s : (float, float), optional
        Crossover search interval [rad/s]; by default two decades either side of the
        plant's poles and zeros.
    n_grid : int
        Grid points for the initial scan (then refined by a bounded scalar search).

    Returns
    -------
    PITuning

    Raises
    ------
    ValueError
        When no crossover gives an admissible, verified PI.
    """
    sign = plant_sign(plant)
    g = sign * plant
    if w_range_rad_s is None:
        pz = np.concatenate([np.atleast_1d(g.poles()), np.atleast_1d(g.zeros())])
        mags = np.abs(pz[np.abs(pz) > 0])
        lo = 0.01 * float(mags.min()) if mags.size else 1e-3
        hi = 100.0 * float(mags.max()) if mags.size else 1e3
    else:
        lo, hi = w_range_rad_s
    w = np.geomspace(lo, hi, n_grid)
    kp, ki = _pi_for_crossover(g, w, phase_margin_deg)
    score = np.where((kp > 0) & (ki > 0), ki, -np.inf)
    # Local maxima of ki on the grid, best first; each is refined and verified.
    idx = [i for i in range(n_grid) if np.isfinite(score[i])
           and (i == 0 or score[i] >= score[i - 1]) and (i == n_grid - 1 or score[i] >= score[i + 1])]
    idx.sort(key=lambda i: -score[i])
    for i in idx:
        a, b = w[max(i - 1, 0)], w[min(i + 1, n_grid - 1)]
        res = minimize_scalar(
            lambda x: -float(_pi_for_crossover(g, np.array([x]), phase_margin_deg)[1][0]),
            bounds=(a, b), method="bounded", options={"xatol": 1e-9 * b},
        )
        wc = float(res.x)
        kpc, kic = (float(v[0]) for v in _pi_for_crossover(g, np.array([wc]), phase_margin_deg))
        if not (kpc > 0 and kic > 0):
            continue
        loop = pi_tf(kpc, kic) * g
        cl = ct.feedback(loop, 1)
        if not np.all(np.real(cl.poles()) < 0):
            continue
        m = loop_margins(loop)
        if m.phase_margin_deg < phase_margin_deg - 0.5:
            continue
        return PITuning(
            gains=PIGains(kp=sign * kpc, ki=sign * kic),
            crossover_rad_s=wc,
            phase_margin_deg=m.phase_margin_deg,
            gain_margin=m.gain_margin,
            delay_margin_s=m.delay_margin_s,
        )
    raise ValueError(
        f"no PI reaches a verified {phase_margin_deg} deg phase margin in [{lo:.3g}, {hi:.3g}] rad/s"
    )


def pi_gains(model: str | Model) -> PIGains:
    """Default PI gains for a model.

    ``thesis-roll``: the thesis's 0.223 / 0.0143 (section 3.2). ``f16-lateral``: the
    thesis's gains belong to the other model, so :data:`F16_PI` (``tune_pi`` on that model,
    rounded; its roll gain is negative, so are the gains).
    """
    m = Model(model)
    return THESIS_PI if m is Model.THESIS_ROLL else F16_PI

