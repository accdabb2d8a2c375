"""The ``plan`` run-time controller: the aileron planned for the reference actually flown, re-planned on events.

Its parts, each small:

- the plan (:mod:`companion.planner`): the constrained optimum of the aileron over the next
  ``horizon_s`` for the reference as it is known (a step as it happens, held; with ``preview_s``
  the planned reference that far ahead), from the model's state estimate, for the actuator's
  deflection, rate and lag. It is solved in a process of its own (:mod:`companion._plan_worker`),
  so a solve never holds up a tick: a request at tick ``k`` asks for the plan that starts at
  ``k + d`` (``plan_delay_s``) from the state the model predicts there, and until it arrives the
  controller flies the plan it has. A reference that jumps without warning gets, for those first
  ticks, the planner's own unit-step plan scaled by the jump and added to the current plan (the
  ``ff-2dof`` way, which is what it costs when a solve is late); the optimum takes over at
  ``k + d``. In lockstep (``synchronous``) the flight waits at ``k + d`` for the answer, so a
  lockstep flight is the realtime one with every solve on time, and deterministic.
- the prediction ``y_pred``: the model driven by the plan's aileron from the plan's start state,
  ``y_off + g C x``, with the roll's dip where the model has a right-half-plane zero; in realtime
  the one of the tick the roll was measured at (the link's delay, fitted, and a held sample's age
  behind this tick's: :meth:`PlanController._lagged`). The envelope judges the roll against it
  (:mod:`companion.envelope`).
- the feedback: ``pi-ffc``'s loop (its parameters for the model) on ``y_pred - y``, with
  conditional anti-windup on its share of the applied aileron; reset when a new plan starts,
  since the plan then already contains what the feedback had done (its start state is the
  estimate driven by the whole applied aileron).
- the gain ``g``: the plant's gain relative to the model, estimated by least squares of the
  measured roll change on the model's (driven by the applied aileron; in realtime on the model's
  at the measurement's delay, fresh samples only); when it moves by more than ``gain_replan``
  from the plan's, the plan is solved again with it, from the estimate.
- the time: a step is a tick of ``dt_s``; in realtime each step also reads the tick's time (the scheduler's),
  and where the loop's period has drifted from ``dt_s`` by a whole tick the model waits a step
  or catches up, so that the plan is flown at the aircraft's time (:meth:`PlanController._slip`);
  after a pause of the stepping (a link failsafe, engaged again without a reset) the estimate is
  run through it (:meth:`PlanController._resume`). Lockstep steps are ticks of vehicle time: no
  clock, and every realtime addition here is off.

Only numpy is imported here (the solver lives in the worker). No I/O besides
the worker's pipes, no clock of its own: the time is the scheduler's, handed in.
"""

from __future__ import annotations

import marshal
import math
import os
import select
import struct
import subprocess
import sys
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from protocol.errors import ConfigError

from . import _plan_worker
from ._fork import ForkedChild, single_threaded
from .control_step import ControlStep
from .design.closed_forms import pi_ffc_polys
from .design.realise import realise
from .planner import PlannerSettings, model_zoh

__all__ = ["PlanParams", "PLAN_TERMS", "PlanController", "build_plan_controller"]

PLAN_TERMS = ("u_plan", "y_pred", "e_fb", "u_fb", "i", "gain", "plan_id", "leg_start_s", "leg_from_rad",
              "fallback", "solve_ms", "late_plans", "failed_plans")
"""The signals each step reports (besides ``saturated`` and ``held``): the planned aileron, the
predicted roll, the feedback's input and output and its integral part, the gain estimate, the plan
in force (its id: 0 is the start-up hold, -1 a fallback), when the leg being flown started [s since
engage] and from which reference [rad], whether the fallback shape is flying (1) or the optimum (0),
the adopted plan's solve time [ms], how many answers came too late so far and how many solves
failed (infeasible, or stopped by the solver's time limit) so far."""

RETRY_FIRST_S = 1.0
RETRY_MAX_S = 16.0
"""A failed solve is asked again this long after its answer [s], twice as long after each failure in
a row up to :data:`RETRY_MAX_S` (a model or reference the LP cannot plan for asks about every 16 s,
each solve at most the solver's time limit, so the worker mostly rests); the plan in force flies on."""


@dataclass(frozen=True)
class PlanParams:
    """Parameters of ``plan``.

    Attributes
    ----------
    kp, ki, beta : float
        The feedback: ``pi-ffc``'s loop on ``y_pred - y`` (defaults: ``pi-ffc``'s for the model).
    preview_s : float
        Look-ahead on a planned reference [s] (0: causal).
    plan_delay_s : float
        A plan requested now starts this much later [s] (the solve's budget).
    horizon_s : float
        Plan length [s] (at least ``preview_s`` + :data:`PREVIEW_SETTLE_S`).
    undershoot_budget : float
        The undershoot [fraction of the step] the planner may spend for speed: each leg is planned
        for the shortest settling time at which a step of its size from rest undershoots no more
        than this (a minimum-phase roll loop: the fastest the actuator allows;
        :class:`companion._plan_worker.SettleTable`).
    gain_replan : float
        Re-plan when the gain estimate moved by this fraction from the plan's (0: never estimate).
    bank_limit_deg : float
        The companion's bank limit [deg] (it sets it from ``--bank-limit``, the reference's own clip;
        0: none): no leg is planned to or settles past it, less :data:`CEILING_MARGIN_RAD`
        (:class:`companion.planner.PlannerSettings`' ``ceiling_rad``).
    amplitude_deg : float
        The step expected [deg] (the companion sets it to ``--amplitude`` for a step reference): a
        jump of the reference flies the planner's own plan of a step this size from rest, scaled,
        until the jump's own plan arrives (``plan_delay_s``). Below 30 deg its settling time is
        searched at start, so that those first ticks fly the shape its plan goes on with.
    """

    kp: float = 0.5
    ki: float = 0.034
    beta: float = 0.5
    preview_s: float = 0.0
    plan_delay_s: float = 0.5
    horizon_s: float = 25.0
    undershoot_budget: float = 0.08
    gain_replan: float = 0.05
    bank_limit_deg: float = 0.0
    amplitude_deg: float = 30.0

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}


CEILING_MARGIN_RAD = math.radians(0.1)
"""No leg is planned past ``bank_limit_deg`` less this [rad]: the plan bounds its 0.1 s samples, and
between them, with the PWM's rounding, a leg settled at the limit's own samples rose up to 0.09 deg
past it (thesis-roll x0.8, a 45 deg step at the 45 deg limit). A reference at the limit is flown
to 0.1 deg inside it."""

PREVIEW_SETTLE_S = 15.0
"""The plan reaches this far past the preview [s] (a change seen at the preview's end settles in it)."""


LAG_MAX_S = 0.2
"""Realtime: the longest delay of the measured roll behind the model's [s] that the feedback and the
gain estimate align to (a link's delay each way and the sample's wait; see :meth:`PlanController._lagged`)."""
LAG_SWITCH = 0.9
"""A delay is taken over only when its fit leaves at most this fraction of the one in use's residual."""
PAUSE_S = 0.25
"""Realtime: a step this much later than the schedule is after a pause of the stepping (not engaged)."""

_MOVED_RAD = 1e-7  # a held reference is exactly constant; a slow ramp moves a little each tick
_JUMP_RAD = math.radians(0.5)


def _leg_change(prev: float, now: float, moving: bool) -> tuple[bool, bool]:
    """(the reference moved from ``prev`` to ``now``, a new leg starts there): a jump, or the reference
    moving again after it held (``moving``: it moved on the tick before; a ramp is one leg from
    where it began)."""
    moved = abs(now - prev) > _MOVED_RAD
    return moved, moved and (abs(now - prev) > _JUMP_RAD or not moving)


WORKER_START = "fork"
"""How the solver process starts: ``"fork"``, a fork of this process running
:func:`companion._plan_worker.main` (its interpreter and numpy are this one's: about 0.1 CPU s less
than ``"exec"``), or ``"exec"``, a fresh ``python -m companion._plan_worker``. Fork only while this
process is single-threaded, else exec (:class:`companion._fork.ForkedChild`, as the recorder's
writer)."""


def _start_worker() -> ForkedChild | subprocess.Popen[bytes]:
    if WORKER_START == "fork" and single_threaded():
        return ForkedChild(_plan_worker.main, "companion._plan_worker")
    return subprocess.Popen([sys.executable, "-m", "companion._plan_worker"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, env=dict(os.environ), close_fds=True)


def _stop_worker(proc: ForkedChild | subprocess.Popen[bytes]) -> None:
    try:
        if proc.stdin is not None:
            proc.stdin.close()
    except OSError:
        pass
    try:
        proc.wait(2.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(2.0)


class _Pipe:
    """Length-prefixed marshal messages over the worker's pipes; reads never block unless asked to."""

    def __init__(self, fin: IO[bytes], fout: IO[bytes]) -> None:
        self._w = fin
        self._fd = fout.fileno()
        os.set_blocking(self._fd, False)
        self._buf = bytearray()

    def send(self, msg: Any) -> None:
        body = marshal.dumps(msg)
        self._w.write(struct.pack("<I", len(body)) + body)
        self._w.flush()

    def poll(self, timeout_s: float = 0.0) -> Any:
        """The next whole message, or None if there is none within ``timeout_s``."""
        while True:
            if len(self._buf) >= 4:
                (n,) = struct.unpack_from("<I", self._buf)
                if len(self._buf) >= 4 + n:
                    body = bytes(self._buf[4:4 + n])
                    del self._buf[:4 + n]
                    return marshal.loads(body)
            r, _, _ = select.select([self._fd], [], [], timeout_s)
            if not r:
                return None
            try:
                chunk = os.read(self._fd, 1 << 16)
            except BlockingIOError:
                continue
            if not chunk:
                raise EOFError("the planner process has gone")
            self._buf += chunk


class PlanController:
    """``plan`` at a fixed period; build it with :func:`build_plan_controller`."""

    synchronous = False
    """Wait for each plan at its start tick (lockstep: deterministic); the pilot sets it."""
    reads_ahead = True
    """``step`` takes ``ahead`` (the reference ``s`` seconds ahead) when the pilot has a plan."""
    counts_missed = True
    """The pilot calls :meth:`skip` with the periods the loop skipped after an overrun (realtime)."""
    spreads_rounding = True
    """The pilot carries each tick's PWM rounding to the next (the prediction and the integral
    settle a 5 deg step inside 2 % only if the mean aileron can sit between two microseconds)."""
    clock: Callable[[], float] | None
    """Realtime (not :attr:`synchronous`): the clock each step reads [s], so that the model's ticks
    keep to the aircraft's time when the loop's period drifts from ``dt_s`` (:meth:`_slip`); None:
    none (each step is one tick), as built: the pilot gives a realtime flight's controller the
    scheduler's time of each tick (the one clock the companion reads, :mod:`companion.loop`)."""

    def __init__(self, p: PlanParams, num: Any, den: Any, dt_s: float, u_limit_rad: float,
                 bank_limit_rad: float = math.radians(75.0), model_name: str = "") -> None:
        self.spec: Any = None
        self.clock = None
        self.dt_s = float(dt_s)
        self.u_limit_rad = float(u_limit_rad)
        self.terms: tuple[str, ...] = PLAN_TERMS
        self.model_name = model_name
        self.lead_s = float(p.preview_s)
        self.params = p.as_dict()
        self._p = p
        self._n_sub = max(1, int(round(0.1 / self.dt_s)))
        self.plan_dt_s = self._n_sub * self.dt_s
        self._delay = max(1, int(math.ceil(p.plan_delay_s / self.dt_s - 1e-9)))
        self._delay0 = self._delay  # as built (a late answer makes _delay longer)
        self._ad, self._bd, self._c = model_zoh(num, den, self.dt_s, PlannerSettings().time_constant_s)
        self._m = self._ad.shape[0]
        # the feedback: pi-ffc's K on y_pred - y (Tustin, observer anti-windup on its applied share)
        cf = pi_ffc_polys(p.kp, p.ki, num, den, p.beta)
        real = realise({"u": cf["u"], "e_aug": cf["e_aug"], "w": cf["w"]}, cf["den"], self.dt_s)
        c_u, d_u = real.c[[0], :], real.d[[0], :]
        self._fb_m = np.hstack([real.a - real.h @ c_u, real.b - real.h @ d_u, real.h])
        self._fb_cd = np.hstack([real.c[0], real.d[0]])
        self._fb_n = real.a.shape[0]
        self._fb_z = np.zeros(self._fb_n + 2)
        self._fb_i = 0.0
        self._ki = float(p.ki)
        # the horizon holds the preview and then a leg's settling (a change seen at the preview's end)
        horizon_s = max(p.horizon_s, p.preview_s + PREVIEW_SETTLE_S)
        settings = PlannerSettings(dt_s=self.plan_dt_s, horizon_s=horizon_s, aileron_limit_rad=self.u_limit_rad,
                                   bank_limit_rad=bank_limit_rad,
                                   ceiling_rad=(math.radians(p.bank_limit_deg) - CEILING_MARGIN_RAD
                                                if p.bank_limit_deg > 0.0 else math.inf))
        self._nk = settings.n_samples
        # realtime: the delays of the measured roll (in ticks) the gain's fit is kept for, and the
        # history of the prediction and of the model's output (by tick, a held sample's age on top)
        self._n_lag = 1 + max(1, int(math.ceil(LAG_MAX_S / self.dt_s - 1e-9)))
        self._h_n = 2 * self._n_lag
        self._h_pred = np.zeros(self._h_n)
        self._h_phi = np.zeros(self._h_n)
        self._proc = _start_worker()
        self._finalizer = weakref.finalize(self, _stop_worker, self._proc)
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._pipe = _Pipe(self._proc.stdin, self._proc.stdout)
        s_dict = {k: float(getattr(settings, k)) for k in settings.__dataclass_fields__}
        # the planner's sampled model, made here and sent, so that the solver process plans on the
        # matrices this process predicts with, to the bit (marshal keeps every float's bits)
        sampled = [np.asarray(v, float).tolist() for v in model_zoh(num, den, settings.dt_s, settings.time_constant_s)]
        self._pipe.send({"num": [float(v) for v in num], "den": [float(v) for v in den], "settings": s_dict,
                         "sampled": sampled, "amplitude": math.radians(30.0), "first": math.radians(p.amplitude_deg),
                         "budget": float(p.undershoot_budget)})
        try:
            init = self._pipe.poll(60.0)
        except EOFError:
            init = None
        if init is None or not init.get("ok"):
            why = "no answer" if init is None else init.get("error", "?")
            self.close()
            raise ConfigError("controller", f"plan: the planner cannot plan for {model_name or 'this model'}: {why}")
        self.settle_s = float(init["settle"])
        self._unit = np.repeat(np.asarray(init["unit_u"], float), self._n_sub)  # per tick, per unit step
        self.solve_ms: list[float] = []
        self.late_plans = 0
        self.failed_plans = 0
        self.skipped_ticks = 0
        self.slipped_ticks = 0  # ticks the clock made the model wait (-) or catch up (+), so far
        self.resumed = 0  # pauses of the stepping the model was run through (realtime), so far
        self.log: list[dict[str, float]] = []  # the last plans adopted (for describe and the tests)
        self.reset(0.0)

    # ------------------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the planner process (also done when the controller is collected or at exit)."""
        self._finalizer()

    def reset(self, u0_rad: float = 0.0, y0_rad: float | None = None) -> None:
        """Bumpless reset: hold ``u0_rad`` (clipped), the model at rest at the roll ``y0_rad``
        (default: the roll measured at the next step), no plan but the hold."""
        u0 = float(u0_rad) if math.isfinite(float(u0_rad)) else 0.0
        self._u0 = min(max(u0, -self.u_limit_rad), self.u_limit_rad)
        self._k = 0
        self._x_hat = np.zeros(self._m)
        self._x_p = np.zeros(self._m)
        self._seq = np.zeros(1)  # planned aileron (deviation from u0) per tick from _seq_k0; holds its last
        self._seq_k0 = 0
        self._ref_k0 = 0  # the plan's assumed reference: samples at _ref_k0 + j n_sub, j = 0..
        self._ref = np.zeros(1)
        self._plan_gain = 1.0
        self._plan_id = 0
        self._fallback = False
        self._last_solve_ms = math.nan
        self._next_id = 1
        self._pending: dict[str, Any] | None = None
        self._jumps: list[tuple[int, float]] = []  # (tick, size) of the jumps since the last request
        self._ready: tuple[dict[str, Any], dict[str, Any]] | None = None
        self._want = False
        self._fails_in_row = 0
        self._retry_k: int | None = None  # the tick a failed solve is asked again
        self._urgent = False  # a jump of the reference asks at once, back-off or not
        self._end_last = math.nan  # the reference at the preview's end, last tick
        self._fb_z[:] = 0.0
        self._fb_i = 0.0
        self._sxx = np.zeros(self._n_lag)  # by delay of the model's output: sum of its squares, of it x the roll
        self._sxy = np.zeros(self._n_lag)
        self._syy = 0.0
        self._lag = 0  # the delay in use [ticks]
        self._age = 0  # steps the same sample was stepped on since it came (realtime's held sample)
        self._y_in: float | None = None
        self._gain = 1.0
        self._last_u = self._u0
        self._last_u_plan = self._u0
        self._y0: float | None = None
        self._r_last: float | None = None
        self._leg_from = 0.0
        self._leg_k = 0
        self._r_moving = False
        self._r_change_k = 0
        self._clock_last: float | None = None  # the clock at the last step (realtime)
        self._clock_skipped = 0  # periods skip() was told of since then
        self._slip_ticks = 0.0  # the clock's ticks since the first step less the model's
        self._last_step: Any = None
        if y0_rad is not None and math.isfinite(float(y0_rad)):
            self._start(float(y0_rad))
        # answers to requests of a previous engagement are dropped when they come
        self._drop_ids = True

    def _start(self, y0: float) -> None:
        self._y0 = y0
        self._r_last = y0
        self._leg_from = y0
        self._ref = np.array([y0])
        self._h_pred[:] = y0  # at rest before
        self._h_phi[:] = 0.0

    @property
    def state(self) -> np.ndarray:
        return np.concatenate([self._x_hat, self._x_p, self._fb_z[: self._fb_n], [self._gain]])

    # -- the plan in force ---------------------------------------------------------------------
    def _seq_at(self, k: int) -> float:
        j = k - self._seq_k0
        s = self._seq
        return float(s[j] if 0 <= j < s.size else (s[-1] if j >= s.size else 0.0))

    def _assumed(self, k: int) -> float:
        """The plan's reference at tick ``k`` (linear between its samples, its last held)."""
        f = (k - self._ref_k0) / self._n_sub
        ref = self._ref
        if f <= 0.0:
            return float(ref[0])
        i = int(f)
        if i + 1 >= ref.size:
            return float(ref[-1])
        return float(ref[i] + (ref[i + 1] - ref[i]) * (f - i))

    def _window(self, ks: int, r_now: float, ahead: Callable[[float], float] | None) -> np.ndarray:
        """The reference at the plan samples ``0 .. N`` of a plan starting at tick ``ks``."""
        n = self._nk
        if self.lead_s <= 0.0 or ahead is None:
            return np.full(n + 1, r_now)
        base = (ks - self._k) * self.dt_s
        s = base + np.arange(n + 1) * self.plan_dt_s
        s = np.minimum(s, self.lead_s)
        return np.array([ahead(float(v)) for v in s])

    def _request(self, r_now: float, ahead: Callable[[float], float] | None) -> None:
        """Ask for the plan that starts ``d`` ticks from the next one, from the predicted state there."""
        ks = self._k + self._delay  # called after the tick: the estimate is already the next tick's state
        x = self._x_hat.copy()
        for k in range(self._k, ks):  # the plan in force flies until then (feedback unknown: 0)
            x = self._ad @ x + self._bd * self._clip_dev(self._seq_at(k))
        ref = self._window(ks, r_now, ahead)
        assert self._y0 is not None
        y_now = self._y0 + self._gain * float(self._c @ x)
        # the leg's settling is counted from the reference's last change (a step: the leg's start;
        # a ramp: where it got to), as the planner counts it for the changes it sees ahead
        since = (ks - self._r_change_k) * self.dt_s
        r_before = self._leg_from
        if self.lead_s > 0.0 and ahead is not None:
            # with preview the reference may change before the plan starts (the plan's window begins
            # at ks): the leg the plan starts in is then that change's, as the step at its tick will
            # find it (a plan asked just before a step would otherwise hold the new reference to a
            # band from long before it, and buy it with a dip)
            prev, moving = r_now, self._r_moving
            for i in range(self._k, ks):
                s = (i - self._k) * self.dt_s
                if s > self.lead_s:
                    break
                v = float(ahead(s))
                moved, new_leg = _leg_change(prev, v, moving)
                if new_leg:
                    r_before = prev
                if moved:
                    since = (ks - i) * self.dt_s
                moving = moved
                prev = v
        # plain floats only (marshal writes a numpy scalar as bytes)
        req = {"id": self._next_id, "x0": x.tolist(), "ref": ref[1:].tolist(), "u_prev": float(self._seq_at(ks - 1)),
               "y_off": float(self._y0), "gain": float(self._gain), "y_now": float(y_now),
               "r_before": float(r_before), "since": float(since), "settle": float(self.settle_s)}
        try:
            self._pipe.send(req)
        except OSError:
            return  # the worker is gone: the plan in force flies on
        self._pending = {"id": self._next_id, "ks": ks, "x0": x, "ref": ref, "gain": self._gain}
        self._retry_k = None  # this request is the retry of a failed one, if one was due
        self._urgent = False
        self._jumps = []
        self._next_id += 1
        self._want = False

    def _clip_dev(self, dev: float) -> float:
        lim = self.u_limit_rad
        return min(max(self._u0 + dev, -lim), lim) - self._u0

    def _receive(self) -> None:
        """Adopt an answer whose start tick has come; drop a stale or late one."""
        pend = self._pending
        if pend is None:
            return
        if self._k < pend["ks"]:
            timeout = 0.0
        else:
            timeout = 30.0 if self.synchronous else 0.0
        try:
            while True:
                ans = self._pipe.poll(timeout)
                if ans is None:
                    if self._k > pend["ks"]:  # the start tick passed without it: too late
                        self._late()
                        self._pending = None
                        self._want = True
                    return
                if ans.get("id") == pend["id"]:
                    break
        except EOFError:
            self._pending = None
            return
        self._pending = None
        if ans.get("status") != "optimal":
            self._failed()
            return
        if self._k > pend["ks"]:
            self._late()
            self._want = True
            return
        self.solve_ms.append(1e3 * float(ans["solve_s"]))
        if self._k < pend["ks"]:  # early: keep it until its tick
            self._ready = (pend, ans)
            return
        self._adopt(pend, ans)

    def _failed(self) -> None:
        """A solve failed (not optimal: infeasible, a time limit, an error in the worker): the plan
        in force flies on and the same request is asked again after a back-off."""
        self.failed_plans += 1
        self._fails_in_row += 1
        wait_s = min(RETRY_MAX_S, RETRY_FIRST_S * 2.0 ** (self._fails_in_row - 1))
        self._retry_k = self._k + max(1, int(math.ceil(wait_s / self.dt_s - 1e-9)))

    def _late(self) -> None:
        """An answer missed its start tick: ask further ahead from now on (twice as far, at most
        2 s), so that a loaded machine's slow solves stop queueing up behind each other."""
        self.late_plans += 1
        self._delay = min(2 * self._delay, max(self._delay, int(math.ceil(2.0 / self.dt_s))))

    def _adopt(self, pend: dict[str, Any], ans: dict[str, Any]) -> None:
        seq = np.repeat(np.asarray(ans["u"], float), self._n_sub)  # the plan is in deviations from u0
        ref = pend["ref"]
        if self._jumps:
            # jumps of the reference after the request: each one's unit-step plan from its own
            # tick on top of the optimum (the model is linear), as they were flown until now; the
            # optimum for the reference as it is now is asked for next
            ks, unit = pend["ks"], self._unit
            n = max(seq.size, max(unit.size - (ks - kj) for kj, _ in self._jumps))
            seq = np.concatenate([seq, np.full(max(0, n - seq.size), seq[-1])])
            for kj, size in self._jumps:
                idx = np.minimum(np.arange(n) + (ks - kj), unit.size - 1)
                seq = seq + size / pend["gain"] * unit[idx]
            ref = ref + sum(size for _, size in self._jumps)
            self._jumps = []
            self._want = True
        self._seq = seq
        self._seq_k0 = pend["ks"]
        self._ref = ref
        self._ref_k0 = pend["ks"]
        self._x_p = pend["x0"].copy()
        self._plan_gain = pend["gain"]
        self._plan_id = pend["id"]
        self._fallback = False
        self._fails_in_row = 0
        self._last_solve_ms = 1e3 * float(ans["solve_s"])
        self.log.append({"id": pend["id"], "tick": pend["ks"], "gain": pend["gain"], "settle_s": ans["settle"],
                         "tries": ans["tries"], "undershoot_rad": ans["undershoot"], "solve_ms": self._last_solve_ms})
        del self.log[:-50]
        self._fb_z[:] = 0.0  # the plan starts from the estimate that holds what the feedback did
        self._fb_i = 0.0

    # -- the model's time against the clock (realtime) -----------------------------------------
    def _timed(self) -> bool:
        """Whether the steps are timed by the clock (realtime: not :attr:`synchronous`)."""
        return self.clock is not None and not self.synchronous

    def _slip(self) -> tuple[int, int]:
        """Realtime: how many ticks the model is behind the clock (> 0: advance it that many before
        this step) or ahead of it (-1: it waits, this step repeats the last command); and the
        ticks of a pause of the stepping that ended with this step (0: none; :meth:`_resume`).

        The model advances ``dt_s`` a step; the loop's period may not be that (a schedule that
        shifts its phase to a link's jittered arrivals ran at 52 Hz for 50), and the aircraft holds
        each command for the period it really had: a plan flown faster or slower than planned, and
        a prediction that drifts from the roll. So each step reads the clock and counts the ticks
        it has gained or lost since the first; at a whole tick, the model catches up (the last
        command held, as :meth:`skip` does) or waits (the last command again). An interval longer
        than one period (and those :meth:`skip` was told of) by :data:`PAUSE_S` or more is a pause
        of the stepping (not engaged), not the schedule's drift: it counts as on time."""
        if not self._timed():
            return 0, 0
        assert self.clock is not None
        now = float(self.clock())
        last, self._clock_last = self._clock_last, now
        sched = 1 + self._clock_skipped
        self._clock_skipped = 0
        if last is None:
            return 0, 0
        over = (now - last) / self.dt_s - sched
        pause = 0
        if -1.5 < over < PAUSE_S / self.dt_s:
            self._slip_ticks += over
        elif over >= PAUSE_S / self.dt_s:
            pause = int(round(over))
        if self._slip_ticks <= -1.0:
            return -1, pause
        return max(0, int(math.floor(self._slip_ticks))), pause

    def _resume(self, n: int, r_rad: float, y_rad: float) -> None:
        """Realtime: the stepping paused for ``n`` ticks and goes on without a reset (the pilot
        released the surface in a link failsafe and engaged again by itself: the controller resumes
        as it stopped, as the reference does). In lockstep the aircraft stood still meanwhile; here
        it flew on, with the surface back where the receiver holds it, as at the engagement
        (``u0``), or, where the release was lost on the link, at the last command. The estimate is
        run through the pause with whichever of the two puts the model's roll nearer the one
        measured now (``y_rad``); the prediction starts again from the estimate with the feedback at
        rest, the plan in force becomes the hold of that aileron, and the plan from the estimate is
        asked at once (for the leg's settling as it was counted: one counted from now again left
        a pause late in a 30 deg step still settling 10 s later)."""
        assert self._y0 is not None
        n = max(1, min(n, int(math.ceil(60.0 / self.dt_s))))
        back = min(self._lag, n - 1)  # the roll now was measured that many ticks back
        best, u_held = math.inf, self._u0
        for u in (self._u0, self._last_u):
            x = self._x_hat.copy()
            for _j in range(n - back):
                x = self._ad @ x + self._bd * (u - self._u0)
            y = self._y0 + self._plan_gain * float(self._c @ x)
            if abs(y - y_rad) < best:
                best, u_held = abs(y - y_rad), u
        self._last_u = self._last_u_plan = u_held
        self._x_p = self._x_hat.copy()
        self._advance_held(n)
        self._seq = np.array([u_held - self._u0])
        self._seq_k0 = self._k
        self._ref = np.array([r_rad])
        self._ref_k0 = self._k
        self._plan_id = 0
        self._fallback = False
        self._fb_z[:] = 0.0
        self._fb_i = 0.0
        self._pending = None  # its answer, when it comes, matches no request
        self._ready = None
        self._jumps = []
        self._want = True
        self._urgent = True
        self._age = 0
        self.resumed += 1

    def _lagged(self, k: int, y_pred: float, phi: float, y_rad: float) -> float:
        """The prediction the measured roll is compared with: this tick's (``y_pred``; lockstep), or
        in realtime the one of the tick the roll was measured at, ``_lag`` ticks back (the link's
        delay each way and the sample's wait, estimated by :meth:`_fit`) and one more for each
        step the pilot held the sample (a sample lost or late: the same roll, older by a tick). A
        roll rising at 60 deg/s is 3.6 deg behind a prediction 60 ms ahead of it: compared with
        that, the feedback fought a delay and the gain fit saw a smaller gain. Records this tick's
        prediction and model output (``phi``) in the history."""
        i = k % self._h_n
        self._h_pred[i] = y_pred
        self._h_phi[i] = phi
        if not self._timed():
            return y_pred
        self._age = self._age + 1 if y_rad == self._y_in else 0
        self._y_in = y_rad
        back = min(self._lag + self._age, self._h_n - 1)
        return float(self._h_pred[(k - back) % self._h_n])

    def _fit(self, k: int, psi: float) -> None:
        """One fresh sample ``psi`` (the roll less the engagement's) into the gain's least squares
        on the model's output (forgetting over 20 s), for each delay of it (realtime; lockstep: none),
        and the delay in use moved to the best fit when it fits clearly better."""
        lam = math.exp(-self.dt_s / 20.0)
        n = self._n_lag if self._timed() else 1  # lockstep: the roll is measured at the tick, delay 0
        phis = self._h_phi[(k - np.arange(n)) % self._h_n]
        self._sxx[:n] = lam * self._sxx[:n] + phis * phis
        self._sxy[:n] = lam * self._sxy[:n] + phis * psi
        if n == 1:
            return
        self._syy = lam * self._syy + psi * psi
        ok = self._sxx > 0.0
        if not ok.any():
            return
        res = np.where(ok, self._syy - np.divide(self._sxy ** 2, self._sxx, out=np.zeros(n), where=ok), np.inf)
        best = int(np.argmin(res))
        if res[best] < LAG_SWITCH * res[self._lag]:
            self._lag = best

    def _advance_held(self, n: int) -> None:
        """The estimate and the prediction ``n`` ticks on with the last applied aileron (the surface
        held it), the tick count with them."""
        du = self._last_u - self._u0
        dp = self._last_u_plan - self._u0
        assert self._y0 is not None
        for _ in range(n):
            self._x_hat = self._ad @ self._x_hat + self._bd * du
            self._x_p = self._ad @ self._x_p + self._bd * dp
            self._k += 1
            i = self._k % self._h_n  # the ticks' history as a step would have written it
            self._h_pred[i] = self._y0 + self._plan_gain * float(self._c @ self._x_p)
            self._h_phi[i] = float(self._c @ self._x_hat)

    # -- one tick ------------------------------------------------------------------------------
    def step(self, r_rad: float, y_rad: float, r_ahead_rad: float | None = None,
             ahead: Callable[[float], float] | None = None) -> Any:
        """Advance one period: the reference now, the measured roll, (with preview) the reference
        ``lead_s`` ahead and, from a pilot that has it, the reference ``s`` seconds ahead."""
        r_rad, y_rad = float(r_rad), float(y_rad)  # plain floats: they go to the solver by marshal
        if not (math.isfinite(r_rad) and math.isfinite(y_rad) and abs(r_rad) <= 2 * math.pi and abs(y_rad) <= 2 * math.pi):
            return self._held()
        if self._y0 is None:
            self._start(float(y_rad))
        slip, pause = self._slip()
        if pause:
            self._resume(pause, r_rad, y_rad)
        elif slip < 0 and self._last_step is not None:
            # the model is a tick ahead of the clock: it waits, and the surface holds the last command
            self._slip_ticks += 1.0
            self.slipped_ticks -= 1
            return self._last_step
        if slip > 0:
            # behind: the ticks the loop's longer periods added up to, flown with the last command; a
            # plan on its way stays (its start state differs by the plan's change over them)
            self._advance_held(slip)
            self._slip_ticks -= slip
            self.slipped_ticks += slip
        if self._drop_ids:
            self._drop_ids = False
            self._pending = None
            self._ready = None
            self._want = True  # the first plan: from where the aircraft is, for the reference
        k = self._k
        # 1. a plan whose tick has come
        ready = self._ready
        if ready is not None and ready[0]["ks"] <= k:
            self._ready = None
            self._adopt(*ready)
        if self._pending is not None:
            self._receive()
            ready = self._ready
            if ready is not None and ready[0]["ks"] <= k:
                self._ready = None
                self._adopt(*ready)
        if self._retry_k is not None and k >= self._retry_k:
            self._retry_k = None  # a failed solve's back-off is over: ask again
            self._want = True
        # 2. the reference against what the plan assumed
        tol = math.radians(0.02)
        assumed = self._assumed(k)
        jump = r_rad - assumed
        causal = self.lead_s <= 0.0 or ahead is None
        assert self._r_last is not None
        r_prev = self._r_last
        moved, new_leg = _leg_change(self._r_last, r_rad, self._r_moving)
        if new_leg:
            # a new leg (its size sets the band, its start the settling time): a jump, or the
            # reference moving again after it held (a ramp is one leg from where it began)
            self._leg_from = self._r_last
            self._leg_k = k
        if moved:
            self._r_change_k = k
        self._r_moving = moved
        self._r_last = r_rad
        if causal and abs(jump) > tol:
            # unannounced: the unit-step plan scaled by the jump, on top of the plan in force, until
            # the optimum for it starts
            j = k - self._seq_k0
            fut = np.array([self._seq_at(i) for i in range(k, k + self._unit.size)]) if j >= 0 else None
            if fut is None:
                fut = np.full(self._unit.size, self._seq_at(k))
            self._seq = fut + jump / self._plan_gain * self._unit
            self._seq_k0 = k
            # the assumed reference becomes the new value (held)
            self._ref = np.array([r_rad])
            self._ref_k0 = k
            self._fallback = True
            self._plan_id = -1
            if self._pending is not None or self._ready is not None:
                self._jumps.append((k, jump))  # the plan on its way is for the reference before it
            self._want = True
            self._urgent = True
        elif not causal:
            end = ahead(self.lead_s) if ahead is not None else r_rad
            if abs(end - self._assumed(k + int(round(self.lead_s / self.dt_s)))) > tol or abs(jump) > math.radians(0.5):
                self._want = True
            if abs(r_rad - r_prev) > _JUMP_RAD or abs(end - self._end_last) > _JUMP_RAD:
                self._urgent = True  # a step now or one coming into view (not a failed plan's old jump)
            self._end_last = end
        # 3. the aileron: plan + feedback on the prediction's error
        lim = self.u_limit_rad
        assert self._y0 is not None
        u_plan = self._u0 + self._clip_dev(self._seq_at(k))
        phi = float(self._c @ self._x_hat)
        y_pred = self._lagged(k, self._y0 + self._plan_gain * float(self._c @ self._x_p), phi, y_rad)
        e = y_pred - y_rad
        z = self._fb_z
        n = self._fb_n
        z[n] = e
        u_fb_unsat = float(self._fb_cd @ z[: n + 1])
        u_unsat = u_plan + u_fb_unsat
        u = min(max(u_unsat, -lim), lim)
        z[n + 1] = u - u_plan
        z[:n] = self._fb_m @ z
        # 4. the estimate (driven by the applied aileron), the gain, the prediction
        if self._p.gain_replan > 0.0 and self._age == 0:  # a held sample says nothing new
            self._fit(k, y_rad - self._y0)
            d = self._lag
            info = float(self._sxx[d]) * self.dt_s  # rad^2 s
            # enough of the model's own motion to judge: a second of a tenth of the leg (the dip
            # of a step on thesis-roll gives it in about 2 s)
            leg = abs(r_rad - self._leg_from)
            if info > max(0.1 * leg, math.radians(0.3)) ** 2 * 1.0:
                self._gain = min(2.0, max(0.5, float(self._sxy[d] / self._sxx[d])))
                if abs(self._gain - self._plan_gain) > self._p.gain_replan * self._plan_gain:
                    self._want = True
        self._x_hat = self._ad @ self._x_hat + self._bd * (u - self._u0)
        self._x_p = self._ad @ self._x_p + self._bd * (u_plan - self._u0)
        self._k = k + 1
        # after a failed solve only a new leg (a jump of the reference) asks before the back-off is
        # over: a moving preview or gain estimate would otherwise ask every tick a model the LP
        # cannot solve
        if self._want and self._pending is None and self._ready is None and (self._retry_k is None or self._urgent):
            self._request(r_rad, ahead)
        self._last_u = u
        self._last_u_plan = u_plan
        terms = {"u_plan": u_plan, "y_pred": y_pred, "e_fb": e, "u_fb": u - u_plan, "i": float(z[0]) if n else 0.0,
                 "gain": self._gain, "plan_id": float(self._plan_id), "leg_start_s": self._leg_k * self.dt_s,
                 "leg_from_rad": self._leg_from, "fallback": 1.0 if self._fallback else 0.0,
                 "solve_ms": self._last_solve_ms, "late_plans": float(self.late_plans),
                 "failed_plans": float(self.failed_plans), "saturated": 1.0 if u != u_unsat else 0.0, "held": 0.0}
        self._last_step = ControlStep(u_rad=u, u_unsat_rad=u_unsat, error_rad=r_rad - y_rad,
                                      augmented_rad=math.nan, terms=terms, predicted_rad=y_pred)
        return self._last_step

    def skip(self, n: int) -> None:
        """``n`` periods passed without a step (the loop overran and skipped them): the surface held
        the last command all along. The estimate advances ``n`` ticks with the last applied aileron,
        the prediction with the plan's share of it (the feedback's share is the estimate's alone,
        as on a stepped tick), and the tick count with them, so that the plan in force goes on at
        the real time. A plan on its way was planned from a state that assumed the plan in force
        flew meanwhile: it is dropped and asked again from the estimate. The feedback and the gain
        estimate see no new sample (none came)."""
        n = int(n)
        if n <= 0 or self._y0 is None:
            return
        self._clock_skipped += n
        n = min(n, int(math.ceil(60.0 / self.dt_s)))  # a minute: past that the model has long rested
        self._advance_held(n)
        self.skipped_ticks += n
        if self._pending is not None or self._ready is not None:
            self._pending = None  # its answer, when it comes, matches no request
            self._ready = None
            self._want = True

    def _held(self) -> Any:
        terms = {k: math.nan for k in PLAN_TERMS}
        terms.update(saturated=0.0, held=1.0)
        return ControlStep(u_rad=self._last_u, u_unsat_rad=self._last_u, error_rad=math.nan,
                               augmented_rad=math.nan, terms=terms)

    def describe(self) -> dict[str, Any]:
        """JSON-able description of what was built (the same for a replay of the flight)."""
        return {
            "kind": "plan",
            "model": self.model_name,
            "params": dict(self.params),
            "dt_s": self.dt_s,
            "plan_dt_s": self.plan_dt_s,
            "plan_delay_ticks": self._delay0,
            "plan_samples": self._nk,
            "settle_s": self.settle_s,
            "u_limit_rad": self.u_limit_rad,
            "model_Ad": self._ad.tolist(),
            "model_Bd": self._bd.tolist(),
            "model_C": self._c.tolist(),
            "input": "[r_rad, y_rad] (+ the reference ahead with preview); feedback on y_pred - y",
        }

    def solver_stats(self) -> dict[str, float]:
        """Solve times of the plans adopted so far [ms], the answers that came too late and the
        solves that failed."""
        sm = np.asarray(self.solve_ms, float)
        return {"solves": float(sm.size),
                "solve_ms_p50": float(np.median(sm)) if sm.size else math.nan,
                "solve_ms_p99": float(np.percentile(sm, 99)) if sm.size else math.nan,
                "solve_ms_max": float(np.max(sm)) if sm.size else math.nan,
                "late_plans": float(self.late_plans), "failed_plans": float(self.failed_plans)}


def build_plan_controller(p: PlanParams, num: Any, den: Any, dt_s: float, u_limit_rad: float,
                          model_name: str = "") -> PlanController:
    """Build ``plan`` for a model and a loop period (starts its planner process)."""
    return PlanController(p, num, den, dt_s, u_limit_rad, model_name=model_name)
