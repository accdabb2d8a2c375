"""The ``ff-2dof`` design: an LP-optimal aileron feed-forward for a reference step, smoothed, and its tables.

The feed-forward is the solution of the limit LP (:mod:`tools.design.causal_limit`) for a
unit step at a chosen settling time, with a small penalty on the aileron's total variation
(the pure optimum is bang-bang; the penalty costs a few hundredths of a point) and the
stricter rate model (the lag's own rate stays within 80 deg/s, so the plant flies exactly as
the nominal model predicts). The run-time controller (:mod:`companion.ff2dof`) applies it to
every reference change by superposition and runs the nominal model on it for the ideal
response; its PI acts only on the difference between that prediction and the measured roll.

The tables the companion flies are generated here, once, and shipped as package data
(``companion/ff2dof_tables.json``, JSON; ``python -m tools design tables --write`` writes it
from :func:`tables_data`, ``--check`` compares it with a fresh solve by :func:`compare_table`,
and a test runs the check on every table), so that the flight process needs neither
python-control nor the LP solver. No I/O (the command, :mod:`tools.report.tables`, does it).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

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
    "ALL_SPECS",
    "TABLE_U_TOL",
    "TABLE_UNDERSHOOT_TOL_PCT",
    "table_data",
    "tables_data",
    "tables_text",
    "compare_table",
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

ALL_SPECS: tuple[FeedforwardSpec, ...] = (CAUSAL_SPEC, *PREVIEW_SPECS)
"""Every table the companion ships, in the data file's order."""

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


TABLE_U_TOL = 1e-5
"""How far a shipped table's aileron may be from a fresh solve, per sample [rad per rad of step].

HiGHS returns an optimal vertex to its feasibility and optimality tolerances (1e-7, scaled), not
the same vertex to the last digit on every machine and version: the tables written by one scipy
and solved again by another differ by up to 3e-6 (all six, measured), the rounding to 9 decimals
adds 5e-10. 1e-5 is 0.0003 deg on a 30 deg step; a real change of the design (a spec, the model,
the actuator) moves the tables by 1e-3 or more."""

TABLE_UNDERSHOOT_TOL_PCT = 1e-3
"""How far a shipped table's LP undershoot may be from a fresh solve [percentage points]
(measured across versions: up to 3e-5; the file holds it to 4 decimals)."""


def _spec_fields(spec: FeedforwardSpec) -> dict[str, float]:
    return {"settling_time_s": spec.settling_time_s, "preview_s": spec.preview_s, "smoothness": spec.smoothness,
            "tracking_weight": spec.tracking_weight, "amplitude_deg": spec.amplitude_deg}


def table_data(spec: FeedforwardSpec) -> dict[str, Any]:
    """One table as the data file holds it: its spec, the LP's undershoot and ``u`` (9 decimals)."""
    sol = design_feedforward(spec)
    return {**_spec_fields(spec), "lp_undershoot_pct": round(sol.undershoot_pct, 4),
            "u": [float(v) for v in np.round(sol.u, 9)]}


def tables_data(specs: tuple[FeedforwardSpec, ...] = ALL_SPECS,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The content of the shipped data file (``companion/ff2dof_tables.json``): every table, solved."""
    tables = {}
    for spec in specs:
        if progress is not None:
            progress(f"solving {spec.key}")
        tables[spec.key] = table_data(spec)
    return {"generated_by": "python -m tools design tables --write",
            "table_dt_s": TABLE_DT_S, "plant_num": [float(v) for v in THESIS_ROLL_NUM],
            "plant_den": [float(v) for v in THESIS_ROLL_DEN],
            "gp_num_per_beta": [float(v) for v in gp_num_per_beta()], "tables": tables}


def tables_text(data: dict[str, Any]) -> str:
    """The data file's text: JSON, one number per line (a changed sample is a one-line diff)."""
    return json.dumps(data, indent=1) + "\n"


def compare_table(key: str, shipped: dict[str, Any], fresh: dict[str, Any]) -> list[str]:
    """How a shipped table differs from a fresh one beyond the tolerances (empty: it is the design)."""
    bad = [f"{key}: {k} is {shipped.get(k)!r}, the spec says {v!r}"
           for k, v in fresh.items() if k not in ("u", "lp_undershoot_pct") and shipped.get(k) != v]
    u_s, u_f = np.asarray(shipped["u"], float), np.asarray(fresh["u"], float)
    if u_s.shape != u_f.shape:
        return [*bad, f"{key}: {u_s.size} samples, the design has {u_f.size}"]
    du = np.abs(u_s - u_f)
    if du.max() > TABLE_U_TOL:
        k = int(du.argmax())
        bad.append(f"{key}: u[{k}] is {u_s[k]:.9f}, the design {u_f[k]:.9f} (|diff| {du[k]:.2e} > {TABLE_U_TOL:g})")
    dd = abs(float(shipped["lp_undershoot_pct"]) - float(fresh["lp_undershoot_pct"]))
    if dd > TABLE_UNDERSHOOT_TOL_PCT:
        bad.append(f"{key}: LP undershoot {shipped['lp_undershoot_pct']} %, the design {fresh['lp_undershoot_pct']} %")
    return bad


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
    from protocol.sampling import zoh

    from .causal_limit import plant_with_actuator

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
