"""PI controllers: the thesis's gains, and a phase-margin auto-tuner for any SISO plant."""

from __future__ import annotations

from dataclasses import dataclass

import control as ct

from companion.design._poly import trim
from companion.design.models import Model
from companion.design.params import F16_PI, THESIS_PI, PIGains
from companion.design.pi_rule import gain_sign, tune_pi_poly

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
    return gain_sign(trim(plant.num[0][0]), trim(plant.den[0][0]))


def tune_pi(
    plant: ct.TransferFunction,
    phase_margin_deg: float = 60.0,
    *,
    w_range_rad_s: tuple[float, float] | None = None,
    n_grid: int = 2000,
) -> PITuning:
    """Tune a PI controller for a SISO plant by a stated phase-margin rule.

    The rule (``TUNING_RULE``) is :func:`companion.design.pi_rule.tune_pi_poly`'s, run on the
    plant's polynomials (one rule for the flight's start-up design and the tools): for every
    candidate gain crossover ``wc`` the PI that puts the loop at exactly ``phase_margin_deg``
    there is found in closed form; among the crossovers where that PI is a true PI (kp > 0,
    ki > 0 on the sign-corrected plant) the one with the largest integral gain ``ki`` is
    taken, and the loop is verified (stable, phase margin at every crossover). "The highest
    crossover" alone would be degenerate: it is where the PI may add no phase lag at all,
    i.e. ``ki -> 0`` (pure P). Maximising ``ki`` under the phase-margin constraint is the
    Astrom-Hagglund criterion (minimum integrated error for a load step) and lands close to
    MATLAB pidtune. The margins reported are python-control's of the tuned loop.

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
        Grid points for the initial scan (then refined by a golden-section search).

    Returns
    -------
    PITuning

    Raises
    ------
    ValueError
        When no crossover gives an admissible, verified PI.
    """
    d = tune_pi_poly(trim(plant.num[0][0]), trim(plant.den[0][0]), phase_margin_deg, n_grid=n_grid,
                     w_range_rad_s=w_range_rad_s)
    m = loop_margins(pi_tf(d.gains) * plant)
    return PITuning(
        gains=d.gains,
        crossover_rad_s=d.crossover_rad_s,
        phase_margin_deg=m.phase_margin_deg,
        gain_margin=m.gain_margin,
        delay_margin_s=m.delay_margin_s,
    )


def pi_gains(model: str | Model) -> PIGains:
    """Default PI gains for a model.

    ``thesis-roll``: the thesis's 0.223 / 0.0143 (section 3.2). ``f16-lateral``: the
    thesis's gains belong to the other model, so :data:`F16_PI` (``tune_pi`` on that model,
    rounded; its roll gain is negative, so are the gains).
    """
    m = Model(model)
    return THESIS_PI if m is Model.THESIS_ROLL else F16_PI

