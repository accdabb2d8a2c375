"""Loop analysis used by the design rules and the tests: margins (with delay margin) and step info."""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike

__all__ = ["Margins", "loop_margins", "step_metrics", "is_stable", "has_rhp_zeros"]


@dataclass(frozen=True)
class Margins:
    """Stability margins of an open loop ``L`` closed with unit negative feedback.

    Attributes
    ----------
    gain_margin : float
        Factor on the loop gain that reaches instability (``inf`` when there is no phase
        crossover) [-].
    gain_margin_db : float
        The same in [dB].
    phase_margin_deg : float
        Smallest phase margin over all gain crossovers [deg].
    gain_crossover_rad_s : float
        Gain-crossover frequency of that phase margin [rad/s].
    phase_crossover_rad_s : float
        Phase-crossover frequency of the gain margin [rad/s].
    delay_margin_s : float
        Smallest pure delay that destabilises the loop, ``min(PM_i / wc_i)`` over all gain
        crossovers [s]: what a telemetry/command link eats into.
    """

    gain_margin: float
    gain_margin_db: float
    phase_margin_deg: float
    gain_crossover_rad_s: float
    phase_crossover_rad_s: float
    delay_margin_s: float

    def as_dict(self) -> dict[str, float]:
        """Plain floats, JSON-able (``inf`` and ``nan`` stay floats)."""
        return {k: float(v) for k, v in self.__dict__.items()}


def loop_margins(loop: ct.LTI) -> Margins:
    """Gain, phase and delay margins of an open loop.

    Parameters
    ----------
    loop : control.LTI
        SISO open loop ``L = K G`` (negative feedback is applied around it).

    Returns
    -------
    Margins
        python-control's ``stability_margins`` (the margins closest to instability) plus
        the delay margin, which python-control does not compute.
    """
    gm, pm, _sm, wpc, wgc, _ws = ct.stability_margins(loop)
    _gms, pms, _sms, _w180, wcs, _wst = ct.stability_margins(loop, returnall=True)
    delays = []
    for p_deg, wc in zip(np.atleast_1d(pms), np.atleast_1d(wcs), strict=True):
        if wc > 0 and np.isfinite(p_deg):
            delays.append(math.radians(float(p_deg) % 360.0) / float(wc))
    dm = min(delays) if delays else math.inf
    gm = float(gm)
    gm_db = 20.0 * math.log10(gm) if gm > 0 and math.isfinite(gm) else math.inf
    return Margins(
        gain_margin=gm,
        gain_margin_db=gm_db,
        phase_margin_deg=float(pm),
        gain_crossover_rad_s=float(wgc),
        phase_crossover_rad_s=float(wpc),
        delay_margin_s=dm,
    )


def step_metrics(sys: ct.LTI, t_s: ArrayLike | None = None, *, final: float | None = None) -> dict[str, float]:
    """python-control ``step_info`` of ``sys``, plus the value at the end of the grid.

    Parameters
    ----------
    sys : control.LTI
        SISO system (proper).
    t_s : array_like, optional
        Time grid [s]; python-control chooses one when omitted.
    final : float, optional
        Steady-state value to measure against; by default the DC gain.

    Returns
    -------
    dict of str to float
        ``RiseTime``, ``SettlingTime`` [s], ``SettlingMin``, ``SettlingMax``,
        ``Overshoot``, ``Undershoot`` [%], ``Peak``, ``PeakTime`` [s],
        ``SteadyStateValue`` (python-control's keys), and ``FinalValue``.
    """
    kw = {} if final is None else {"yfinal": final}
    if t_s is None:
        info = ct.step_info(sys, **kw)
        resp = ct.step_response(sys)
    else:
        t = np.asarray(t_s, dtype=float)
        info = ct.step_info(sys, T=t, **kw)
        resp = ct.step_response(sys, T=t)
    out = {k: float(v) for k, v in info.items()}
    out["FinalValue"] = float(np.asarray(resp.outputs).ravel()[-1])
    return out


def is_stable(sys: ct.LTI, tol: float = 0.0) -> bool:
    """True when every pole has a real part below ``-tol`` [rad/s] (continuous time)."""
    p = np.atleast_1d(sys.poles())
    return bool(np.all(p.real < -tol)) if p.size else True


def has_rhp_zeros(sys: ct.LTI) -> bool:
    """True when some zero lies in the closed right half plane."""
    z = np.atleast_1d(sys.zeros())
    return bool(np.any(z.real >= 0.0)) if z.size else False
