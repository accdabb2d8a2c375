"""P and PID controllers of Appendix A (``pidtune(G, 'P')``, ``pidtune(G, 'PID')``), by stated rules.

MATLAB's ``pidtune`` targets a 60 deg phase margin and the highest bandwidth it can get; its
exact algorithm is not published. Our rules, in the spirit of :func:`tools.design.pi.tune_pi`
(whose PI lands within 0.4 % of pidtune's):

- **P**: the largest ``kp`` whose loop is stable with a phase margin of at least 60 deg at
  every gain crossover (a P controller leaves a steady-state error ``1 / (1 + kp G(0))``);
- **PID**: ``C = kp + ki / s + kd s / (tf s + 1)`` with ``Td = kd / kp = Ti / 4`` (the classical
  double-zero PID) and the derivative filtered at ``tf = Td / N`` (N = 10); the PI rule
  (60 deg at the crossover that maximises ``ki``, the Astrom-Hagglund load-disturbance
  criterion) with that fixed shape.

Appendix A's figure 3.2.2 shows pidtune's PI and PID on top of each other ("they have common
coefficients P and I"); whether ours agree is reported by ``python -m tools design pi``.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from companion.design._poly import trim
from companion.design.pi_rule import pid_polys, tune_pid_poly
from tools.design import batch

from .analysis import Margins, loop_margins
from .pi import plant_sign

__all__ = ["PIDGains", "PIDTuning", "P_RULE", "PID_RULE", "pid_tf", "tune_p", "tune_pid"]

P_RULE = "largest kp with a stable loop and phase margin >= 60 deg at every gain crossover"
PID_RULE = (
    "phase margin 60 deg at the crossover that maximises ki, as the PI rule, with Td = Ti/4 "
    "(a double zero) and the derivative filtered at tf = Td/10; loop verified: closed loop "
    "stable and the smallest phase margin over all crossovers within 0.5 deg of the target"
)


@dataclass(frozen=True)
class PIDGains:
    """``C(s) = kp + ki / s + kd s / (tf_s s + 1)``.

    Attributes
    ----------
    kp : float
        [rad/rad].
    ki : float
        [1/s].
    kd : float
        [s].
    tf_s : float
        Derivative filter time constant [s] (0 when kd = 0).
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    tf_s: float = 0.0

    def tf(self) -> ct.TransferFunction:
        """The controller as a transfer function."""
        return pid_tf(self.kp, self.ki, self.kd, self.tf_s)


@dataclass(frozen=True)
class PIDTuning:
    """Result of :func:`tune_p` or :func:`tune_pid`.

    Attributes
    ----------
    gains : PIDGains
    margins : Margins
        Of the loop ``C G`` (python-control, verified).
    rule : str
    """

    gains: PIDGains
    margins: Margins
    rule: str


def pid_tf(kp: float, ki: float = 0.0, kd: float = 0.0, tf_s: float = 0.0) -> ct.TransferFunction:
    """``kp + ki / s + kd s / (tf_s s + 1)`` in reduced form (a P is a constant, a PI ``(kp s + ki) / s``)."""
    if ki == 0.0 and kd == 0.0:
        return ct.tf([float(kp)], [1.0])
    num, den = pid_polys(float(kp), float(ki), float(kd), float(tf_s))
    return ct.tf(trim(num), trim(den))


def tune_p(plant: ct.TransferFunction, phase_margin_deg: float = 60.0) -> PIDTuning:
    """P controller by :data:`P_RULE` (sign-corrected for a plant of negative gain).

    Raises
    ------
    ValueError
        When no gain on the scan (1e-4 to 1e2) gives a verified loop.
    """
    sign = plant_sign(plant)
    g = sign * plant
    w = np.geomspace(1e-3, 1e3, 4000)
    kp = np.geomspace(1e-4, 1e2, 1200)
    zeros = np.zeros_like(kp)
    # A P's loop L = kp G; its closed loop D + kp N is stable on the scan's stable stretch.
    gn, gd = trim(g.num[0][0]), trim(g.den[0][0])
    m = batch.margins(kp[:, None] * gn[None, :], np.broadcast_to(gd, (kp.size, gd.size)), w)
    stable = batch.max_real_part(batch.polyadd(gd, kp[:, None] * gn[None, :])) < 0.0
    ok = stable & (m.phase_margin_deg >= phase_margin_deg)
    del zeros
    # the first stretch of feasible gains from the bottom of the scan
    if not ok[0]:
        raise ValueError("even the smallest gain of the scan is not a verified P loop")
    last = int(np.argmin(ok)) - 1 if not ok.all() else kp.size - 1
    lo, hi = kp[last], kp[min(last + 1, kp.size - 1)]
    for _ in range(30):  # bisection on the edge of the first feasible stretch
        mid = 0.5 * (lo + hi)
        mm = loop_margins(mid * g)
        good = bool(np.all(ct.feedback(mid * g, 1).poles().real < 0)) and mm.phase_margin_deg >= phase_margin_deg
        lo, hi = (mid, hi) if good else (lo, mid)
    gains = PIDGains(kp=float(sign * lo))
    return PIDTuning(gains=gains, margins=loop_margins(gains.tf() * plant), rule=P_RULE)


def tune_pid(plant: ct.TransferFunction, phase_margin_deg: float = 60.0) -> PIDTuning:
    """PID controller by :data:`PID_RULE` (sign-corrected for a plant of negative gain).

    The rule is :func:`companion.design.pi_rule.tune_pid_poly`'s (what ``--controller pid`` designs
    at start-up), run on the plant's polynomials: for every candidate crossover ``wc`` the PID that
    puts the loop at exactly ``phase_margin_deg`` there, in closed form (with ``Td = Ti / 4`` and
    ``tf = Td / N``, ``C(j wc) / kp`` depends on ``x = wc Ti`` only), the verified loop with the
    largest ``ki = kp / Ti``, as :func:`tools.design.pi.tune_pi` does for the PI. The margins here
    are python-control's of the same loop.

    Raises
    ------
    ValueError
        When no crossover gives a verified loop.
    """
    d = tune_pid_poly(trim(plant.num[0][0]), trim(plant.den[0][0]), phase_margin_deg)
    p = d.params
    gains = PIDGains(kp=p.kp, ki=p.ki, kd=p.kd, tf_s=p.tf_s)
    return PIDTuning(gains=gains, margins=loop_margins(gains.tf() * plant), rule=PID_RULE)
