"""The PI tuning rule on plain polynomials (numpy only): for a model the companion designs at start-up.

The one PI rule of the project (``tools.design.pi.TUNING_RULE``: phase margin 60 deg at the
crossover that maximises the integral gain, loop verified; :func:`tools.design.pi.tune_pi` runs it
on a python-control plant), which reproduces MATLAB's pidtune on thesis-roll, written on
``(num, den)`` so that a flight designing for a model file never loads
python-control, nor scipy.optimize (the flight process imports neither: a test checks it). So the
two one-dimensional searches are written here: margins from a dense logarithmic frequency grid with
each crossing refined by bisection, and the largest integral gain by golden-section search. The
tests check the margins against python-control's of the same loop, and the gains against the
shipped ones (MATLAB pidtune's for thesis-roll).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._poly import trim
from .closed_forms import reflected_num
from .params import PIDParams, PIGains

__all__ = ["PolyMargins", "PIDesign", "PIDDesign", "gain_sign", "poly_margins", "tune_pi_poly", "tune_pid_poly",
           "pid_polys", "reflected_min_phase", "design_pi", "design_pi_ffc", "design_pid"]


@dataclass(frozen=True)
class PolyMargins:
    """Margins of the loop ``L = Nl / Dl`` closed with unit negative feedback."""

    gain_margin: float  # [-], inf without a phase crossover
    phase_margin_deg: float  # smallest over all gain crossovers [deg]
    gain_crossover_rad_s: float
    delay_margin_s: float  # min PM_i / wc_i [s]
    closed_loop_stable: bool


@dataclass(frozen=True)
class PIDesign:
    """The rule's PI for a plant, with the loop's verified margins."""

    gains: PIGains
    crossover_rad_s: float
    margins: PolyMargins
    designed_on: str  # "the model" or "its minimum-phase reflection"

    def describe(self) -> str:
        m = self.margins
        gm = "inf" if not math.isfinite(m.gain_margin) else f"{m.gain_margin:.3g} ({20 * math.log10(m.gain_margin):.1f} dB)"
        return (f"PI kp {self.gains.kp:.4g}, ki {self.gains.ki:.4g} (designed on {self.designed_on}): crossover "
                f"{self.crossover_rad_s:.3g} rad/s, phase margin {m.phase_margin_deg:.1f} deg, gain margin {gm}, "
                f"delay margin {m.delay_margin_s:.3g} s")


def _bisect(f: Callable[[float], float], a: float, b: float, iterations: int = 80) -> float:
    fa = f(a)
    for _ in range(iterations):
        m = 0.5 * (a + b)
        fm = f(m)
        if (fm > 0) == (fa > 0):
            a, fa = m, fm
        else:
            b = m
    return 0.5 * (a + b)


def _golden_max(f: Callable[[float], float], a: float, b: float, iterations: int = 80) -> float:
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iterations):
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


def gain_sign(num: NDArray[np.float64], den: NDArray[np.float64]) -> float:
    """Sign of ``num / den``'s low-frequency gain (+1 or -1), from the lowest-order non-zero
    coefficients (a plant with an integrator still has one)."""
    n0 = next(c for c in num[::-1] if c != 0.0)
    d0 = next(c for c in den[::-1] if c != 0.0)
    return 1.0 if n0 / d0 > 0 else -1.0


def reflected_min_phase(num: ArrayLike) -> NDArray[np.float64]:
    """The numerator with every right-half-plane zero reflected (same magnitude, same DC gain)."""
    return reflected_num(num)


def poly_margins(lnum: ArrayLike, lden: ArrayLike, w_lo: float = 1e-4, w_hi: float = 1e4) -> PolyMargins:
    """Gain, phase and delay margins of ``L(s) = lnum / lden`` (highest power first)."""
    ln, ld = trim(lnum), trim(lden)
    w = np.geomspace(w_lo, w_hi, 20000)

    def L(x):
        return np.polyval(ln, 1j * x) / np.polyval(ld, 1j * x)

    h = L(w)
    mag = np.abs(h) - 1.0
    pms, wcs = [], []
    for i in np.nonzero(np.sign(mag[:-1]) != np.sign(mag[1:]))[0]:
        wc = _bisect(lambda x: abs(L(x)) - 1.0, w[i], w[i + 1])
        pm = (math.degrees(np.angle(L(wc))) + 180.0) % 360.0
        pms.append(pm if pm <= 180.0 else pm - 360.0)
        wcs.append(wc)
    im = h.imag
    gms = []
    for i in np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (h.real[:-1] < 0))[0]:
        wp = _bisect(lambda x: L(x).imag, w[i], w[i + 1])
        v = L(wp).real
        if v < 0:
            gms.append(-1.0 / v)
    cl = np.polyadd(ld, ln)
    stable = bool(np.all(np.roots(trim(cl)).real < 0))
    if pms:
        k = int(np.argmin(np.abs(pms)))
        pm, wgc = pms[k], wcs[k]
        delays = [math.radians(p % 360.0) / c for p, c in zip(pms, wcs, strict=True) if c > 0]
        dm = min(delays)
    else:
        pm, wgc, dm = math.inf, math.nan, math.inf
    gm = min((g for g in gms if g > 1.0), default=math.inf) if gms else math.inf
    return PolyMargins(gain_margin=gm, phase_margin_deg=float(pm), gain_crossover_rad_s=float(wgc),
                       delay_margin_s=float(dm), closed_loop_stable=stable)


def _pi_for_crossover(num, den, w, pm_deg):
    # the closed form of "|C G(jw)| = 1 and arg C G(jw) = -180 + pm": the PI must supply the
    # phase phi_c = -180 + pm - arg G(jw), wrapped to (-180, 180]; kp = cos(phi_c)/|G|,
    # ki = -w sin(phi_c)/|G|. It is admissible (a true PI) only for phi_c in (-90, 0).
    g = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    phi_c = np.deg2rad(-180.0 + pm_deg) - np.angle(g)
    phi_c = (phi_c + np.pi) % (2.0 * np.pi) - np.pi
    mag = 1.0 / np.abs(g)
    return mag * np.cos(phi_c), -mag * np.sin(phi_c) * w


def tune_pi_poly(num: ArrayLike, den: ArrayLike, phase_margin_deg: float = 60.0, *, n_grid: int = 2000,
                 designed_on: str = "the model", w_range_rad_s: tuple[float, float] | None = None) -> PIDesign:
    """The tuning rule's PI for ``num / den`` (see the module docstring).

    The crossover is searched in ``w_range_rad_s`` [rad/s], by default two decades either side
    of the plant's poles and zeros, on ``n_grid`` points and then refined.

    Raises
    ------
    ValueError
        When no crossover gives an admissible PI with a stable loop and the target margin.
    """
    n = trim(num)
    d = trim(den)
    sign = gain_sign(n, d)
    ns = sign * n
    if w_range_rad_s is None:
        pz = np.concatenate([np.roots(d), np.roots(ns) if ns.size > 1 else np.zeros(0)])
        mags = np.abs(pz[np.abs(pz) > 0])
        lo = 0.01 * float(mags.min()) if mags.size else 1e-3
        hi = 100.0 * float(mags.max()) if mags.size else 1e3
    else:
        lo, hi = (float(x) for x in w_range_rad_s)
    w = np.geomspace(lo, hi, n_grid)
    kp, ki = _pi_for_crossover(ns, d, w, phase_margin_deg)
    score = np.where((kp > 0) & (ki > 0), ki, -np.inf)
    idx = [i for i in range(n_grid) if np.isfinite(score[i])
           and (i == 0 or score[i] >= score[i - 1]) and (i == n_grid - 1 or score[i] >= score[i + 1])]
    idx.sort(key=lambda i: -score[i])
    for i in idx:
        a, b = w[max(i - 1, 0)], w[min(i + 1, n_grid - 1)]
        wc = _golden_max(lambda x: float(_pi_for_crossover(ns, d, np.array([x]), phase_margin_deg)[1][0]), a, b)
        kpc, kic = (float(v[0]) for v in _pi_for_crossover(ns, d, np.array([wc]), phase_margin_deg))
        if not (kpc > 0 and kic > 0):
            continue
        m = poly_margins(np.polymul([kpc, kic], ns), np.polymul([1.0, 0.0], d), lo / 10, hi * 10)
        if not m.closed_loop_stable or m.phase_margin_deg < phase_margin_deg - 0.5:
            continue
        return PIDesign(PIGains(kp=sign * kpc, ki=sign * kic), wc, m, designed_on)
    raise ValueError(f"no PI reaches a verified {phase_margin_deg:g} deg phase margin in [{lo:.3g}, {hi:.3g}] rad/s")


def design_pi(num: ArrayLike, den: ArrayLike) -> tuple[dict[str, float], str]:
    """``pi``'s start-up design for a model without a shipped one: the rule's PI on the model.

    Returns the parameters and a one-line account; ``ValueError`` with the reason for a model
    the rule cannot control.
    """
    d = tune_pi_poly(trim(num), den)
    return {"kp": d.gains.kp, "ki": d.gains.ki}, d.describe()


def design_pi_ffc(num: ArrayLike, den: ArrayLike) -> tuple[dict[str, float], str]:
    """``pi-ffc``'s start-up design for a model without a shipped one.

    On a minimum-phase model its compensator is 0 and it is the rule's PI (beta 1); with
    right-half-plane zeros the PI is designed on the minimum-phase reflection ``Gmp`` that the
    compensator's inner loop presents (beta 1, so the PI sees ``Gmp``). Returns the parameters
    and a one-line account; ``ValueError`` with the reason for a model the rule cannot control.
    """
    n = trim(num)
    zeros = np.roots(n) if n.size > 1 else np.zeros(0)
    rhp = bool(np.any(zeros.real >= 0.0)) if zeros.size else False
    if not rhp:
        d = tune_pi_poly(n, den)
        return ({"kp": d.gains.kp, "ki": d.gains.ki, "beta": 1.0},
                d.describe() + "; minimum phase: the compensator is 0, pi-ffc is this PI")
    d = tune_pi_poly(reflected_min_phase(n), den, designed_on="the minimum-phase reflection Gmp")
    return ({"kp": d.gains.kp, "ki": d.gains.ki, "beta": 1.0},
            d.describe() + "; right-half-plane zeros: compensator Gp = Gmp - G (beta 1)")


PID_SETPOINT_WEIGHT = 0.5
"""``b`` of the start-up design: the proportional part sees half the reference (the derivative none).
Flown on the 23 JSBSim aircraft's models identified with defaults (``python -m tools.bench_byo``, a
20 deg step): peaks of 20.4-30.0 deg, against 24.6-33.3 deg with the whole PID on the error."""

PID_FILTER_N = 10.0
"""The derivative filter's ratio: ``tf = Td / N`` (the PID rule's; ``tools.design.pid.PID_RULE``)."""


@dataclass(frozen=True)
class PIDDesign:
    """The PID rule's controller for a plant, with the loop's verified margins."""

    params: PIDParams
    crossover_rad_s: float
    margins: PolyMargins

    def describe(self) -> str:
        p, m = self.params, self.margins
        gm = "inf" if not math.isfinite(m.gain_margin) else f"{m.gain_margin:.3g} ({20 * math.log10(m.gain_margin):.1f} dB)"
        return (f"PID kp {p.kp:.4g}, ki {p.ki:.4g}, kd {p.kd:.4g}, tf {p.tf_s:.3g} s, set-point weight {p.b:g}: crossover "
                f"{self.crossover_rad_s:.3g} rad/s, phase margin {m.phase_margin_deg:.1f} deg, gain margin {gm}, "
                f"delay margin {m.delay_margin_s:.3g} s")


def _pid_shape(x: NDArray[np.float64]) -> NDArray[np.complex128]:
    # C(jw) / kp with Ti = x / w, Td = Ti / 4, tf = Td / N: a function of x = w Ti alone
    return 1.0 - 1j / x + 1j * (x / 4.0) / (1.0 + 1j * x / (4.0 * PID_FILTER_N))


def pid_polys(kp: float, ki: float, kd: float, tf_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``C = kp + ki / s + kd s / (tf_s s + 1)`` as ``[(kp tf + kd) s^2 + (kp + ki tf) s + ki] / [tf s^2 + s]``
    (highest power first, not reduced: a P has leading zeros)."""
    return np.array([kp * tf_s + kd, kp + ki * tf_s, ki]), np.array([tf_s, 1.0, 0.0])


def _pid_polys(kp: float, x: float, w: float) -> tuple[PIDParams, NDArray[np.float64], NDArray[np.float64]]:
    ti = x / w
    td = ti / 4.0
    p = PIDParams(kp=kp, ki=kp / ti, kd=kp * td, tf_s=td / PID_FILTER_N)
    return (p, *pid_polys(p.kp, p.ki, p.kd, p.tf_s))


def tune_pid_poly(num: ArrayLike, den: ArrayLike, phase_margin_deg: float = 60.0, *,
                  n_grid: int = 3000) -> PIDDesign:
    """The PID rule (``tools.design.pid.PID_RULE``) on ``num / den``: for each candidate crossover
    ``wc`` the PID with ``Td = Ti / 4`` and ``tf = Td / 10`` that puts the loop at exactly
    ``phase_margin_deg`` there, in closed form (``C(j wc) / kp`` depends on ``x = wc Ti`` only: the
    phase fixes ``x`` on the lag side of the PID's phase curve, the magnitude ``kp``); of the
    verified loops (closed loop stable, the smallest phase margin over all crossovers within
    0.5 deg of the target) the one with the largest ``ki``, as the PI rule. Numpy only, as
    :func:`tune_pi_poly` (``tools.design.pid.tune_pid`` runs it and adds python-control's
    margins; a test compares them with these).

    Raises
    ------
    ValueError
        When no crossover gives a verified loop.
    """
    n = trim(num)
    d = trim(den)
    sign = gain_sign(n, d)
    ns = sign * n
    pz = np.concatenate([np.roots(d), np.roots(ns) if ns.size > 1 else np.zeros(0)])
    mags = np.abs(pz[np.abs(pz) > 0])
    lo = 0.01 * float(mags.min()) if mags.size else 1e-3
    hi = 100.0 * float(mags.max()) if mags.size else 1e3
    w = np.geomspace(lo, hi, n_grid)
    xs = np.geomspace(1e-2, 1e3, 20000)
    ph = np.angle(_pid_shape(xs))
    top = int(np.argmax(ph))
    xs, ph = xs[: top + 1], ph[: top + 1]  # increasing from -90 deg to the largest lead
    g = np.polyval(ns, 1j * w) / np.polyval(d, 1j * w)
    need = np.deg2rad(-180.0 + phase_margin_deg) - np.angle(g)
    need = (need + np.pi) % (2.0 * np.pi) - np.pi
    inside = (need > ph[0]) & (need < ph[-1])
    x = np.interp(need, ph, xs)
    kp = 1.0 / np.abs(_pid_shape(x) * g)
    ki = np.where(inside, kp * w / x, -np.inf)
    for i in np.argsort(-ki):
        if not np.isfinite(ki[i]):
            break
        p, cn, cd = _pid_polys(float(kp[i]), float(x[i]), float(w[i]))
        ln, ld = np.polymul(cn, ns), np.polymul(cd, d)
        # the closed loop's roots first, as poly_margins takes them (the same test, so the same
        # choice): on thesis-roll some 1400 candidates are unstable, and their margins cost 3 ms each
        if not np.all(np.roots(trim(np.polyadd(ld, ln))).real < 0):
            continue
        m = poly_margins(ln, ld, lo / 10, hi * 10)
        if not m.closed_loop_stable or m.phase_margin_deg < phase_margin_deg - 0.5:
            continue
        signed = PIDParams(kp=sign * p.kp, ki=sign * p.ki, kd=sign * p.kd, tf_s=p.tf_s, b=PID_SETPOINT_WEIGHT)
        return PIDDesign(signed, float(w[i]), m)
    raise ValueError(f"no PID reaches a verified {phase_margin_deg:g} deg phase margin in [{lo:.3g}, {hi:.3g}] rad/s")


def design_pid(num: ArrayLike, den: ArrayLike) -> tuple[dict[str, float], str]:
    """``pid``'s start-up design for any model: the PID rule's controller on the model (on a
    non-minimum-phase one too: the rule verifies the loop, it does not reflect zeros). Returns
    the parameters and a one-line account; ``ValueError`` with the reason for a model the rule
    cannot control."""
    d = tune_pid_poly(trim(num), den)
    return d.params.as_dict(), d.describe()
