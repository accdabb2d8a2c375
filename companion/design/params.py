"""The controllers' parameter records and the shipped designs, as plain constants.

Everything here is data: no design math runs and nothing but the standard library is
imported, so a flight can take its defaults from here without loading python-control. The
tuners that produced these numbers live in :mod:`tools.design.pi`,
:mod:`tools.design.compensators` and :mod:`tools.design.frontier` (which re-export
the records and constants under their historical names); the tests re-run the tuners and
check the constants against them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

__all__ = [
    "PIGains",
    "FFCParams",
    "PIFFCParams",
    "TwoDOFParams",
    "PIDParams",
    "THESIS_PI",
    "F16_PI",
    "THESIS_FFC",
    "PI_FFC_THESIS_ROLL",
    "PI_FFC_F16",
    "FRONTIER_THESIS_ROLL",
]


def _as_dict(obj: object) -> dict[str, float]:
    return {f.name: float(getattr(obj, f.name)) for f in fields(obj)}  # type: ignore[arg-type]


@dataclass(frozen=True)
class PIGains:
    """A PI controller ``C(s) = kp + ki / s``.

    Attributes
    ----------
    kp : float
        Proportional gain [rad/rad] (aileron per roll error).
    ki : float
        Integral gain [1/s].
    """

    kp: float
    ki: float

    def as_dict(self) -> dict[str, float]:
        """Plain floats keyed like the companion's ``--param`` names."""
        return _as_dict(self)


@dataclass(frozen=True)
class FFCParams:
    """Parameters of the thesis's FFC (``pi-ffc-thesis``, section 4.4).

    Attributes
    ----------
    kp : float
        PI proportional gain [rad/rad].
    ki : float
        PI integral gain [1/s].
    a1, a2 : float
        Gc's zeros at ``-a1``, ``-a2`` [rad/s].
    b1, b2 : float
        Gc's poles at ``-b1``, ``-b2`` [rad/s].
    L : float
        The feed-forward gain [-].
    """

    kp: float
    ki: float
    a1: float
    a2: float
    b1: float
    b2: float
    L: float  # noqa: N815 (the thesis's name)

    def as_dict(self) -> dict[str, float]:
        """Plain floats keyed like the companion's ``--param`` names."""
        return _as_dict(self)


@dataclass(frozen=True)
class PIFFCParams:
    """Parameters of ``pi-ffc``.

    Attributes
    ----------
    kp : float
        PI proportional gain [rad/rad].
    ki : float
        PI integral gain [1/s].
    beta : float
        Weight of the parallel compensator ``Gp = beta (Gmp - G)`` [-]; 0 is a plain PI,
        1 the full reflection of the RHP zeros.
    """

    kp: float
    ki: float
    beta: float

    def as_dict(self) -> dict[str, float]:
        """Plain floats keyed like the companion's ``--param`` names."""
        return _as_dict(self)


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
        return _as_dict(self)


@dataclass(frozen=True)
class PIDParams:
    """A PID with set-point weighting: ``u = kp (b r - y) + ki / s (r - y) - kd s / (tf_s s + 1) y``.

    The loop is ``C(s) = kp + ki / s + kd s / (tf_s s + 1)``; the reference enters the
    proportional part weighted by ``b`` and the derivative not at all (it acts on the measured
    roll), so a step does not kick the aileron and the controller's zeros do not overshoot.

    Attributes
    ----------
    kp : float
        Proportional gain [rad/rad].
    ki : float
        Integral gain [1/s].
    kd : float
        Derivative gain [s].
    tf_s : float
        Derivative filter time constant [s] (> 0).
    b : float
        Set-point weight of the proportional part [-] (0..1; 1 with the derivative on the
        measurement only).
    """

    kp: float
    ki: float
    kd: float
    tf_s: float
    b: float = 0.5

    def as_dict(self) -> dict[str, float]:
        """Plain floats keyed like the companion's ``--param`` names."""
        return _as_dict(self)


THESIS_PI = PIGains(kp=0.223, ki=0.0143)
"""Thesis section 3.2 (MATLAB pidtune on the thesis-roll G)."""

F16_PI = PIGains(kp=-0.2115, ki=-0.01783)
"""``tune_pi(f16_roll_tf())`` rounded to 4 significant digits (crossover 0.436 rad/s)."""

THESIS_FFC: dict[str, float] = {"a1": 5.0, "a2": 1.0, "b1": 6.0, "b2": 10.0, "L": 100.0}
"""Section 4.4's Gc zeros a1, a2, poles b1, b2 [rad/s] and L (Table 4.4.1's L = 100)."""

PI_FFC_THESIS_ROLL = PIFFCParams(kp=0.5, ki=0.034, beta=0.5)
"""``tune_pi_ffc`` on thesis-roll (kp 0.513, ki 0.0349, beta 0.5), kp rounded down to 0.5
and ki = 0.068 kp, which keeps the gain margin off its 6 dB constraint (6.16 dB).
True roll: 2 % settling 14.3 s, undershoot 57 %; the thesis PI: 18.1 s, 35.9 %."""

PI_FFC_F16 = PIFFCParams(kp=F16_PI.kp, ki=F16_PI.ki, beta=1.0)
"""f16-lateral's roll loop is minimum phase: ``Gmp = G``, ``Gp = 0``, pi-ffc is its PI."""

FRONTIER_THESIS_ROLL = TwoDOFParams(kp=0.499, ki=0.0339, beta=0.651, tz=3.37, tp=2.58, zeta=0.694)
"""``search_frontier(thesis_roll_tf())`` (seed 0) selected by ``FRONTIER_RULE``
(kp 0.4985, ki 0.03387, beta 0.6512, tz 3.369 s, tp 2.575 s, zeta 0.6945), rounded. ki/kp =
0.0679: the search rediscovered the PI zero on the plant's slow pole (0.06798 rad/s). With
python-control on the continuous loop, true roll: 2 % settling 15.4 s, undershoot 30.6 %,
overshoot 0.5 % (thesis PI: 18.1 s, 35.9 %); loop K G: PM 61.7 deg, GM 7.37 dB, delay margin
0.88 s (set by a gain crossover at 2.9 rad/s, where the compensator lifts the loop over 1
near the plant's lightly damped poles, as ``pi-ffc``'s does; the thesis PI has 10.3 s)."""
