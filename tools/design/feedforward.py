"""The ``ff-2dof`` design: an LP-optimal aileron feed-forward for a reference step, smoothed, and its tables.

The feed-forward is the solution of the limit LP (:mod:`tools.design.causal_limit`) for a
unit step at a chosen settling time, with a small penalty on the aileron's total variation
(the pure optimum is bang-bang; the penalty costs a few hundredths of a point) and the
stricter rate model (the lag's own rate stays within 80 deg/s, so the plant flies exactly as
the nominal model predicts). The run-time controller (:mod:`companion.ff2dof`) applies it to
every reference change by superposition and runs the nominal model on it for the ideal
response; its PI acts only on the difference between that prediction and the measured roll.

The tables the companion flies are generated here, once, and shipped as constants
(``companion/_ff2dof_tables.py``, written by :func:`write_tables_module`; a test checks that
the shipped tables are what this module computes), so that the flight process needs neither
python-control nor the LP solver. No I/O except :func:`write_tables_module`'s one file.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from companion.design.models import THESIS_ROLL_DEN, THESIS_ROLL_NUM

from .causal_limit import LimitProblem, LimitSolution, RateModel, solve_limit

if TYPE_CHECKING:
    import control as ct

    from companion.ff2dof import FF2DOFController, FF2DOFParams

__all__ = [
    "FeedforwardSpec",
    "CAUSAL_SPEC",
    "PREVIEW_SPECS",
    "design_feedforward",
    "gp_num_per_beta",
    "simulate_ff2dof",
    "feedback_loop",
    "feedback_margins",
    "tables_source",
    "write_tables_module",
]


@dataclass(frozen=True)
class FeedforwardSpec:
    """What one feed-forward table is designed for (thesis-roll, a 30 deg step).

    Attributes
    ----------
    settling_time_s : float
        2 % settling time the LP is asked for [s].
    preview_s : float
        How long before the reference change the aileron may start [s] (0: causal).
    smoothness : float
        Weight of the aileron's total variation (per unit step) in the LP objective.
    amplitude_deg : float
        The step the aileron limits are met for [deg]; larger changes are clipped at run time.
    horizon_s : float
        The table's length after the change [s]; then the aileron is constant.
    tracking_weight : float
        Weight of ``|y - 1|`` after the settling time [1/s]: the roll goes on to the reference
        rather than resting on the edge of the band.
    """

    settling_time_s: float
    preview_s: float = 0.0
    smoothness: float = 2e-3
    amplitude_deg: float = 30.0
    horizon_s: float = 60.0
    tracking_weight: float = 3e-2

    @property
    def key(self) -> str:
        """The name of the table: ``causal`` or ``preview_<S>s``."""
        return "causal" if self.preview_s == 0.0 else f"preview_{self.preview_s:g}s"


CAUSAL_SPEC = FeedforwardSpec(settling_time_s=12.0)
"""The causal feed-forward that flies by default: 12 s asked (the flight settles in about 12.2 s;
with the plant's gain 10 % off, the feedback needs another 11-12 s, so 12 s keeps that within 25 s)."""

PREVIEW_SPECS: tuple[FeedforwardSpec, ...] = tuple(
    FeedforwardSpec(settling_time_s=6.0, preview_s=s) for s in (5.0, 10.0, 15.0, 20.0, 30.0)
)
"""Preview feed-forwards (``--preview S`` uses the longest one not longer than S)."""

TABLE_DT_S = 0.1
"""Hold period of the tables [s] (the LP's zero-order hold)."""


def design_feedforward(spec: FeedforwardSpec, num: Sequence[float] = THESIS_ROLL_NUM,
                       den: Sequence[float] = THESIS_ROLL_DEN) -> LimitSolution:
    """Solve the smoothed LP for one table: the aileron per unit step from ``-preview_s`` on.

    Raises
    ------
    ValueError
        If the LP has no solution (the settling time asked is too short for the actuator).
    """
    problem = LimitProblem(num=tuple(num), den=tuple(den), amplitude_deg=spec.amplitude_deg, dt_s=TABLE_DT_S,
                           horizon_s=spec.horizon_s, preview_s=spec.preview_s)
    sol = solve_limit(problem, spec.settling_time_s, smoothness=spec.smoothness,
                      tracking_weight=spec.tracking_weight, rate_model=RateModel.SURFACE)
    if sol.status != "optimal":
        raise ValueError(f"no feed-forward for {spec}: {sol.status}")
    return sol


def gp_num_per_beta(num: ArrayLike = THESIS_ROLL_NUM) -> np.ndarray:
    """Numerator of ``Gmp - G`` over the plant's denominator (pi-ffc's compensator for beta = 1)."""
    from .compensators import _gp_num

    return _gp_num(np.asarray(num, float), 1.0)


def tables_source(specs: tuple[FeedforwardSpec, ...] = (CAUSAL_SPEC, *PREVIEW_SPECS)) -> str:
    """The Python source of the shipped tables module (deterministic text)."""
    lines = [
        '"""Feed-forward tables of ``ff-2dof`` (generated by tools.design.feedforward.write_tables_module; do not edit).',
        "",
        "Each table: the aileron per unit reference step [rad/rad] held over TABLE_DT_S from",
        "``-preview_s`` on (the last value holds for ever after), and the LP's figures.",
        '"""',
        "",
        "TABLE_DT_S = " + repr(TABLE_DT_S),
        "PLANT_NUM = " + repr(tuple(THESIS_ROLL_NUM)),
        "PLANT_DEN = " + repr(tuple(THESIS_ROLL_DEN)),
        "# pi-ffc's parallel compensator for beta = 1: Gp = (Gmp - G), over PLANT_DEN",
        "GP_NUM_PER_BETA = " + repr(tuple(float(v) for v in gp_num_per_beta())),
        "",
        "TABLES = {",
    ]
    for spec in specs:
        sol = design_feedforward(spec)
        u = np.round(sol.u, 9)
        body = ", ".join(repr(float(v)) for v in u)
        lines += [
            f"    {spec.key!r}: {{",
            f"        'settling_time_s': {spec.settling_time_s!r}, 'preview_s': {spec.preview_s!r},",
            f"        'smoothness': {spec.smoothness!r}, 'tracking_weight': {spec.tracking_weight!r},",
            f"        'amplitude_deg': {spec.amplitude_deg!r},",
            f"        'lp_undershoot_pct': {round(sol.undershoot_pct, 4)!r},",
            f"        'u': ({body}),",
            "    },",
        ]
    lines += ["}", ""]
    return "\n".join(lines)


def write_tables_module(path: str) -> None:
    """Write :func:`tables_source` to ``path`` (the package's ``companion/_ff2dof_tables.py``)."""
    with open(path, "w", encoding="utf-8") as f:
        f.write(tables_source())


def simulate_ff2dof(controller: FF2DOFController, t_end_s: float, reference_rad: Callable[[float], float], *,
                    plant_gain: float = 1.0, reference_ahead_rad: Callable[[float], float] | None = None,
                    output_noise_rad: ArrayLike | None = None, num: ArrayLike = THESIS_ROLL_NUM,
                    den: ArrayLike = THESIS_ROLL_DEN) -> dict[str, np.ndarray]:
    """The sampled loop offline: an ``ff-2dof`` controller against the ZOH plant behind its lag.

    At tick k the plant's roll ``y_k`` is measured, the controller computes ``u_k`` and the plant
    holds it for one period (as in lockstep flight). The plant starts at rest.

    Parameters
    ----------
    controller : companion.ff2dof.FF2DOFController
        Used as it is (reset it first for a run from rest).
    t_end_s : float
        Length [s].
    reference_rad : callable
        ``r(t)`` [rad], t since the start [s].
    plant_gain : float
        Multiplies the plant (a gain error of the model).
    reference_ahead_rad : callable, optional
        ``r(t + lead)`` for a previewing controller (default: ``reference_rad`` at ``t + lead_s``).
    output_noise_rad : ndarray, optional
        Added to the measured roll per tick [rad].

    Returns
    -------
    dict of str to ndarray
        ``t`` [s], ``r``, ``y`` (true roll), ``u``, ``u_ff``, ``y_ff`` [rad] per tick.
    """
    from companion.design.models import AILERON_TIME_CONSTANT_S

    from .causal_limit import plant_with_actuator, zoh

    dt = controller.dt_s
    a, b, c = plant_with_actuator(num, den, AILERON_TIME_CONSTANT_S)
    ad, bd = zoh(a, b, dt)
    c = plant_gain * c[0]
    n = int(round(t_end_s / dt))
    t = np.arange(n) * dt
    lead = getattr(controller, "lead_s", 0.0)
    ahead = reference_ahead_rad or (lambda tt: reference_rad(tt + lead))
    noise = np.zeros(n) if output_noise_rad is None else np.asarray(output_noise_rad, float)
    out: dict[str, np.ndarray] = {k: np.empty(n) for k in ("r", "y", "u", "u_ff", "y_ff")}
    x = np.zeros(ad.shape[0])
    for k in range(n):
        y = float(c @ x)
        r = float(reference_rad(t[k]))
        s = controller.step(r, y + float(noise[k]), float(ahead(t[k])) if lead > 0.0 else None)
        out["r"][k], out["y"][k], out["u"][k] = r, y, s.u_rad
        out["u_ff"][k], out["y_ff"][k] = s.terms["u_ff"], s.terms["y_ff"]
        x = ad @ x + bd[:, 0] * s.u_rad
    out["t"] = t
    return out


def feedback_loop(params: FF2DOFParams, dt_s: float) -> ct.StateSpace:
    """The discrete feedback loop of ``ff-2dof`` as it runs: ``K(z) G(z)``, a state space.

    ``G`` is the plant behind its lag with a zero-order hold at ``dt_s``; ``K`` is the PI (the
    integrator as the run-time step has it, ``i_k = sum_(j<k) ki dt v_j``) on ``e - w`` with
    ``w = Gp u_fb`` (ZOH). Built by state-space interconnection: discrete transfer-function
    algebra with poles this close to 1 loses the loop to round-off.
    """
    import control as ct

    from .models import aileron_actuator_tf, thesis_roll_tf

    g = ct.ss(ct.c2d(thesis_roll_tf() * aileron_actuator_tf(), dt_s, "zoh"))
    c = ct.ss([[1.0]], [[1.0]], [[params.ki * dt_s]], [[params.kp]], dt_s)
    gp_num = params.beta * gp_num_per_beta()
    k = ct.feedback(c, ct.ss(ct.c2d(ct.tf(gp_num, THESIS_ROLL_DEN), dt_s, "zoh"))) if np.any(gp_num) else c
    return ct.series(k, g)


def feedback_margins(params: FF2DOFParams, dt_s: float) -> dict[str, float]:
    """Gain [dB], phase [deg] and delay [s] margins of :func:`feedback_loop`, and its stability.

    Computed on the frequency response (20,000 points up to Nyquist); the delay margin is the
    least ``(phase margin mod 360 deg) / crossover frequency`` over every gain crossover.
    """
    import control as ct

    loop = feedback_loop(params, dt_s)
    w = np.logspace(-3.0, np.log10(np.pi / dt_s) - 1e-3, 20000)
    frd = ct.frd(loop, w)
    gm, pm, _sm, _wpc, wgc, _ws = ct.stability_margins(frd)
    _g, pms, _s, _w1, wcs, _w2 = ct.stability_margins(frd, returnall=True)
    # a delay tau turns the phase at a crossover wc by -wc tau: the first crossover to reach
    # -180 deg needs (pm mod 360) of extra lag (a negative pm there is measured the other way round)
    dms = [np.radians(p % 360.0) / wc for p, wc in zip(np.atleast_1d(pms), np.atleast_1d(wcs), strict=True) if wc > 0]
    closed = ct.feedback(loop, 1)
    return {"gain_margin_db": float(20 * np.log10(gm)), "phase_margin_deg": float(pm),
            "gain_crossover_rad_s": float(wgc), "delay_margin_s": float(min(dms)) if dms else float("inf"),
            "closed_loop_max_pole_abs": float(np.max(np.abs(ct.poles(closed))))}
