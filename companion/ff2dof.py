"""The ``ff-2dof`` run-time controller: LP-optimal feed-forward + predicted response + PI on the difference.

Two degrees of freedom, each small and inspectable:

- feed-forward ``u_ff``: a causal FIR on the reference increments. Every change ``dr`` of the
  reference starts a copy of the table's aileron response (the LP optimum for a unit step, see
  :mod:`tools.design.feedforward`) scaled by ``dr``; the copies add up (superposition). With
  preview the FIR runs on the reference ``preview_s`` ahead and its table starts that long
  before the change. ``u_ff`` is clipped to the aileron limit, so overlapping changes never ask
  for more than the surface can give;
- the ideal response ``y_ff``: the nominal model (the plant behind its actuator lag, sampled at
  the loop period) driven by that clipped ``u_ff``, i.e. what the roll would do if the model
  were exact;
- feedback: ``pi-ffc``'s loop on ``e_fb = y_ff - y`` (the prediction minus the measured roll;
  0 when the model is exact, whatever the reference does): a PI on ``e_fb - w`` with the
  zero-DC-gain parallel compensator ``w = Gp u_fb``, ``Gp = beta (Gmp - G)``
  (:mod:`tools.design.compensators`), driven by the feedback's share of the aileron as it
  was applied (after the limit), and conditional integration: together the anti-windup. The
  loop it closes is ``K G`` with ``K = C / (1 + C Gp)``: PM 56 deg, GM 6.1 dB, delay margin
  0.88 s with the defaults; the feed-forward cannot change it.

The aileron is ``u = clip(u_ff + u_fb)``. Only numpy (one matrix exponential at build time,
:mod:`protocol.expm`) is used: the tables are shipped data (``ff2dof_tables.json``, read by
:mod:`companion._ff2dof_tables`), so the flight process needs neither python-control nor an
LP solver. No I/O, no clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.sampling import zoh_siso

from . import _ff2dof_tables as tables
from .control_step import ControlStep

__all__ = ["FF2DOFParams", "FF2DOF_TERMS", "FF2DOFController", "build_ff2dof", "table_for_preview",
           "AILERON_TIME_CONSTANT_S"]

AILERON_TIME_CONSTANT_S = 0.0495
"""Table 2.1.2: the aileron actuator's lag [s] (the same constant as companion.design.models)."""

_MAX_INPUT_RAD = 2.0 * math.pi
_SPARSE_MAX_CHANGES = 24
"""Reference changes within the FIR's window up to which it sums them alone (back from the window's
product once the window has emptied)."""


FF2DOF_TERMS = ("u_ff", "y_ff", "e_fb", "w_fb", "p", "i", "ff_clipped")
"""The signals each step reports (besides ``saturated`` and ``held``): the feed-forward's
aileron, the predicted roll, the feedback's input ``y_ff - y``, the compensator's ``Gp u_fb``,
the PI's parts, and whether the feed-forward was clipped to the aileron limit."""


@dataclass(frozen=True)
class FF2DOFParams:
    """Parameters of ``ff-2dof``.

    Attributes
    ----------
    kp : float
        PI proportional gain [rad/rad] (``pi-ffc``'s 0.5).
    ki : float
        PI integral gain [1/s] (``pi-ffc``'s 0.034).
    beta : float
        Weight of the parallel compensator ``Gp = beta (Gmp - G)`` [-] in [0, 1] (0.5).
    preview_s : float
        Look-ahead on the reference [s]; 0: causal (only the reference so far is known).
    """

    kp: float = 0.5
    ki: float = 0.034
    beta: float = 0.5
    preview_s: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """The parameters by name."""
        return {"kp": self.kp, "ki": self.ki, "beta": self.beta, "preview_s": self.preview_s}


def table_for_preview(preview_s: float) -> tuple[str, dict[str, Any]]:
    """The shipped table a preview asks for: the longest preview not longer than ``preview_s``.

    Returns ``("causal", table)`` for a preview shorter than the shortest shipped one.
    """
    all_tables: dict[str, dict[str, Any]] = tables.TABLES
    best = ("causal", all_tables["causal"])
    for key, tab in all_tables.items():
        s = float(tab["preview_s"])
        if 0.0 < s <= preview_s + 1e-9 and s > float(best[1]["preview_s"]):
            best = (key, tab)
    return best


def _model_zoh(dt_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The nominal plant behind its actuator lag, ZOH at ``dt_s``."""
    return zoh_siso(tables.PLANT_NUM, tables.PLANT_DEN, dt_s, AILERON_TIME_CONSTANT_S)


class FF2DOFController:
    """``ff-2dof`` at a fixed period; build it with :func:`build_ff2dof`.

    Attributes
    ----------
    dt_s : float
        Loop period [s].
    u_limit_rad : float
        Aileron limit [rad]: the output and the feed-forward are clipped to +-this.
    params : dict of str to float
        ``kp``, ``ki``, ``preview_s`` (as asked) and ``table_preview_s`` (the table flown).
    table_key : str
        Which shipped table flies (``causal`` or ``preview_<S>s``).
    """

    def __init__(self, p: FF2DOFParams, dt_s: float, u_limit_rad: float, model_name: str = "thesis-roll") -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive period, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.u_limit_rad = float(u_limit_rad)
        self.model_name = model_name
        self.terms: tuple[str, ...] = FF2DOF_TERMS
        self.table_key, tab = table_for_preview(p.preview_s)
        self.lead_s = float(tab["preview_s"])
        self.params = {"kp": p.kp, "ki": p.ki, "beta": p.beta, "preview_s": p.preview_s,
                       "table_preview_s": self.lead_s}
        self._kp, self._ki = float(p.kp), float(p.ki)
        # Gp = beta (Gmp - G): zero DC gain, strictly proper (same leading coefficient), so w_k
        # depends on the feedback's aileron up to k-1 only: no algebraic loop
        gp_num = float(p.beta) * np.asarray(tables.GP_NUM_PER_BETA, float)
        self._has_gp = bool(np.any(gp_num != 0.0))
        self._gd, self._gb, self._gc = zoh_siso(gp_num if self._has_gp else [0.0], tables.PLANT_DEN, self.dt_s)
        u_tab = np.asarray(tab["u"], float)
        t_tab = float(tables.TABLE_DT_S)
        # tap i: the table's value i ticks after the (previewed) change; the last value holds
        n_taps = int(math.ceil(u_tab.size * t_tab / self.dt_s))
        idx = np.minimum(np.floor((np.arange(n_taps) * self.dt_s + 1e-9) / t_tab).astype(int), u_tab.size - 1)
        self._h_rev = np.ascontiguousarray(u_tab[idx][::-1])
        self._h_inf = float(u_tab[-1])
        self._n_taps = n_taps
        # While few reference changes lie within the window (a step, a staircase, a plan's corners)
        # the FIR is their sum alone, sum_c h_(k-t_c) dr_c + h_inf * (the increments older than the
        # window): a few terms a tick instead of a product over the window. Past 24 changes in it
        # (a ramp, a sine) the window's buffers are rebuilt from them (one scatter: 0.4 ms once at
        # 1 kHz) and carry on until the window is empty again. The same sum, to rounding.
        self._h = u_tab[idx].tolist()
        self._sparse = True
        # A loop faster than the table holds each table value over several taps. Then the same sum
        # is one term per table value: with C the running sum of the increments (the reference since
        # the reset), sum_i h_i dr_(k-i) + h_inf C_(k-n) = sum_j (u_j - u_(j-1)) C_(k-a_j), a_j the
        # first tap holding u_j: 3000 terms instead of 60000 at 1 kHz, the same value to rounding.
        starts = np.flatnonzero(np.diff(idx, prepend=-1))
        self._blocks = 2 * starts.size <= n_taps  # worth it from two taps per value on
        if self._blocks:
            w = u_tab[idx[starts]]
            self._blk_d = np.diff(w, prepend=0.0)
            self._blk_g = n_taps - starts  # C_(k-a) sits at window[n - a], the window holding C_(k-n)..C_k
        self._cbuf = np.zeros(2 * (n_taps + 1) if self._blocks else 0)
        self._c_now = 0.0
        self.lead_ticks = int(round(self.lead_s / self.dt_s))
        self._ad, self._bd, self._c = _model_zoh(self.dt_s)
        self._buf = np.zeros(2 * n_taps)
        # One product a step: z = [x; xg; u_ff - u0; u - u_ff] -> [x'; xg'; C x'; Gc xg'], the next
        # step's two outputs computed with the states (a handful of numpy calls on 4-5 element
        # arrays cost more per tick than the arithmetic, more so with a cache another process
        # cooled since the last tick)
        nx, ng = self._ad.shape[0], self._gd.shape[0]
        self._nz = nz = nx + ng
        m = np.zeros((nz + 2, nz + 2))
        m[:nx, :nx] = self._ad
        m[:nx, nz] = self._bd
        m[nz] = self._c @ m[:nx]
        if self._has_gp:  # else the compensator's state stays at rest, as its output at 0
            m[nx:nz, nx:nz] = self._gd
            m[nx:nz, nz + 1] = self._gb
            m[nz + 1] = self._gc @ m[nx:nz]
        self._m = m
        self._z = np.zeros(nz + 2)
        self._zn = np.zeros(nz + 2)
        self.reset(0.0)

    # ------------------------------------------------------------------------------------------
    def reset(self, u0_rad: float = 0.0, y0_rad: float | None = None) -> None:
        """Bumpless reset: hold ``u0_rad`` (clipped) with the prediction at the roll ``y0_rad``.

        By default (None) the prediction starts at the roll measured at the next step, and the
        reference's first value counts as a change from there.
        """
        u0 = float(u0_rad) if math.isfinite(float(u0_rad)) else 0.0
        self._u0 = min(max(u0, -self.u_limit_rad), self.u_limit_rad)
        self._buf[:] = 0.0
        self._cbuf[:] = 0.0
        self._c_now = 0.0
        self._pos = 0
        self._quiet = self._n_taps  # ticks since the last non-zero increment
        self._r_old = 0.0  # sum of increments older than the FIR (their response is constant)
        self._k = 0  # ticks since the reset
        self._changes: deque[tuple[int, float]] = deque()  # (tick, increment) of the non-zero ones in the window
        self._sp_old = 0.0  # sum of the increments that left the window
        self._dense = False  # the window's buffers are current (kept while the reference moves on most ticks)
        self._z[:] = 0.0
        self._yx = self._w = 0.0  # C x and Gc xg of the state now
        self._i = 0.0
        self._last_u = self._u0
        self._y0: float | None = None
        self._r_prev: float | None = None
        if y0_rad is not None and math.isfinite(float(y0_rad)):
            self._y0 = float(y0_rad)
            self._r_prev = self._y0

    @property
    def state(self) -> NDArray[np.float64]:
        """A copy of the state: model, compensator, integrator, sum of the FIR's old increments."""
        old = self._sp_old if self._sparse and not self._dense else self._r_old
        return np.concatenate([self._z[: self._nz], [self._i, old]])

    def _fir(self, dr: float) -> float:
        """Push one increment, return ``sum_i h_i dr_(k-i)`` + the constant tail."""
        if not self._sparse:
            return self._fir_dense(dr)
        k = self._k
        self._k = k + 1
        n = self._n_taps
        if self._dense:
            v = self._fir_dense(dr)
            if self._quiet >= n:  # the window emptied: the sum again, of no change yet
                self._dense = False
                self._sp_old = self._r_old
            return v
        ch = self._changes
        if dr != 0.0:
            ch.append((k, dr))
        while ch and k - ch[0][0] >= n:
            self._sp_old += ch.popleft()[1]
        if len(ch) > _SPARSE_MAX_CHANGES:
            self._dense = True
            v = self._rebuild_window(k)
            ch.clear()  # the window's buffers hold them now (at most this many: never a long list)
            return v
        h = self._h
        v = self._h_inf * self._sp_old
        for t, d in ch:
            v += h[k - t] * d
        return v

    def _fir_dense(self, dr: float) -> float:
        """:meth:`_fir` as the window's product: one term per table value, or per tap."""
        return self._fir_blocks(dr) if self._blocks else self._fir_window(dr)

    def _rebuild_window(self, k: int) -> float:
        """The window's buffers as the dense FIR would hold them at tick ``k`` (from the changes in
        it and the sum of those before), read at its start; its value now."""
        n = self._n_taps
        ch = self._changes
        self._quiet = k - ch[-1][0] if ch else n
        # the window's increments oldest first (age n - 1 at 0, this tick's at n - 1), in one scatter:
        # a window of 60000 taps rebuilt in Python would hold a 1 kHz tick for milliseconds
        inc = np.zeros(n)
        if ch:
            ticks, dr = zip(*ch, strict=True)
            inc[n - 1 - (k - np.asarray(ticks))] = dr
        if self._blocks:
            size = n + 1
            win = np.empty(size)  # C_(k-n) .. C_k: the running sums of the increments
            win[0] = self._sp_old
            np.cumsum(inc, out=win[1:])
            win[1:] += self._sp_old
            cb = self._cbuf
            cb[:size] = win
            cb[size:] = win
            self._pos = 0
            self._c_now = float(win[-1])
            self._r_old = float(win[0])
            if self._quiet >= n:
                return self._h_inf * self._r_old
            return float(np.dot(self._blk_d, cb[:size][self._blk_g]))
        self._buf[:n] = inc
        self._buf[n:] = inc
        self._pos = 0
        self._r_old = self._sp_old
        if self._quiet >= n:
            return self._h_inf * self._r_old
        return float(np.dot(self._h_rev, self._buf[:n])) + self._h_inf * self._r_old

    def _fir_window(self, dr: float) -> float:
        """:meth:`_fir` as a product over the window of the last ``n`` increments, one term per tap."""
        n = self._n_taps
        pos = self._pos
        old = float(self._buf[pos])  # the increment leaving the window (n ticks old); plain floats throughout
        self._r_old += old
        self._buf[pos] = dr
        self._buf[pos + n] = dr
        self._pos = pos = (pos + 1) % n
        if dr != 0.0:
            self._quiet = 0
        else:
            self._quiet += 1
        if self._quiet >= n:  # nothing moved within the window: only the tail remains
            return self._h_inf * self._r_old
        return float(np.dot(self._h_rev, self._buf[pos: pos + n])) + self._h_inf * self._r_old

    def _fir_blocks(self, dr: float) -> float:
        """:meth:`_fir` as one term per table value (see the constructor), over a window of C."""
        n = self._n_taps
        size = n + 1
        c = self._c_now + dr
        self._c_now = c
        pos = self._pos
        cb = self._cbuf
        cb[pos] = c
        cb[pos + size] = c
        self._pos = pos = (pos + 1) % size
        self._r_old = float(cb[pos])  # C_(k-n): the increments older than the window
        if dr != 0.0:
            self._quiet = 0
        else:
            self._quiet += 1
        if self._quiet >= n:
            return self._h_inf * self._r_old
        return float(np.dot(self._blk_d, cb[pos: pos + size][self._blk_g]))

    def step(self, r_rad: float, y_rad: float, r_ahead_rad: float | None = None) -> ControlStep:
        """Advance one period.

        Parameters
        ----------
        r_rad : float
            Reference now [rad] (what the error is reported against).
        y_rad : float
            Measured (true) roll [rad].
        r_ahead_rad : float, optional
            The reference ``lead_s`` ahead (a planned manoeuvre); the FIR runs on it. Default:
            ``r_rad`` (causal, or nothing planned ahead).
        """
        ra = r_rad if r_ahead_rad is None else r_ahead_rad
        # a roll or reference beyond a full turn is not an input (NaN, inf, garbage): hold
        if not (abs(r_rad) <= _MAX_INPUT_RAD and abs(y_rad) <= _MAX_INPUT_RAD and abs(ra) <= _MAX_INPUT_RAD):
            return self._held()
        if self._y0 is None:
            self._y0 = float(y_rad)
            self._r_prev = self._y0
        assert self._r_prev is not None
        dr = ra - self._r_prev
        self._r_prev = ra
        lim = self.u_limit_rad
        y_ff = self._y0 + self._yx
        u_ff_raw = self._u0 + self._fir(dr)
        u_ff = min(max(u_ff_raw, -lim), lim)
        e = y_ff - y_rad
        w = self._w
        v = e - w
        p = self._kp * v
        u_unsat = u_ff + p + self._i
        u = min(max(u_unsat, -lim), lim)
        # conditional integration: no integration that would drive the saturated output further
        de = self._ki * self.dt_s * v
        if u == u_unsat or (u_unsat > lim and de < 0.0) or (u_unsat < -lim and de > 0.0):
            self._i += de
        # the model sees the clipped feed-forward; the compensator the feedback's share as applied
        # (after the limit)
        z, nz = self._z, self._nz
        z[nz] = u_ff - self._u0
        z[nz + 1] = u - u_ff
        zn = self._zn
        np.dot(self._m, z, out=zn)
        self._yx, self._w = zn[nz:].tolist()
        self._z, self._zn = zn, z
        self._last_u = u
        terms = {"u_ff": u_ff, "y_ff": y_ff, "e_fb": e, "w_fb": w, "p": p, "i": self._i,
                 "ff_clipped": 1.0 if u_ff != u_ff_raw else 0.0,
                 "saturated": 1.0 if u != u_unsat else 0.0, "held": 0.0}
        # no augmented output: y_ff is a prediction, recorded as a term, never passed off as the roll
        return ControlStep(u_rad=u, u_unsat_rad=u_unsat, error_rad=r_rad - y_rad, augmented_rad=math.nan, terms=terms)

    def _held(self) -> ControlStep:
        terms = {k: math.nan for k in FF2DOF_TERMS}
        terms.update(saturated=0.0, held=1.0)
        return ControlStep(u_rad=self._last_u, u_unsat_rad=self._last_u, error_rad=math.nan,
                           augmented_rad=math.nan, terms=terms)

    def describe(self) -> dict[str, Any]:
        """JSON-able description: what was built (the table by name, the model matrices)."""
        tab = tables.TABLES[self.table_key]
        return {
            "kind": "ff-2dof",
            "model": self.model_name,
            "params": dict(self.params),
            "dt_s": self.dt_s,
            "u_limit_rad": self.u_limit_rad,
            "table": self.table_key,
            "table_settling_time_s": tab["settling_time_s"],
            "table_lp_undershoot_pct": tab["lp_undershoot_pct"],
            "table_dt_s": tables.TABLE_DT_S,
            "fir_taps": self._n_taps,
            "model_Ad": self._ad.tolist(),
            "model_Bd": self._bd.tolist(),
            "model_C": self._c.tolist(),
            "input": "[r_rad, y_rad] (+ r_ahead_rad with preview); feedback on y_ff - y",
        }


def build_ff2dof(params: FF2DOFParams, dt_s: float, u_limit_rad: float = math.radians(21.5), *,
                 model_name: str = "thesis-roll") -> FF2DOFController:
    """Build ``ff-2dof`` for a loop period (reset to zero output)."""
    return FF2DOFController(params, dt_s, u_limit_rad, model_name)
