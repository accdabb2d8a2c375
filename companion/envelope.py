"""Flight-envelope protection on the MEASURED roll: limits, a tracking check and a servo check.

Pure code (values and times in, a verdict out): :class:`companion.pilot.Pilot` feeds it each control
step and each SERVO_OUTPUT_RAW, and releases the channel on the first :class:`Breach`.

Checks, each with its own limit (:class:`EnvelopeLimits`):

- bank: ``|roll| > bank_rad`` (the true roll from ATTITUDE, never an augmented signal);
- roll rate: ``|rollspeed| > roll_rate_rad_s``;
- wrong way: the tracking error has grown for ``wrong_way_s`` while the aileron pushed it the wrong
  way, judged by the sign of the design model's DC gain (a wrong-sign gain, a reversed channel);
- saturation: the aileron has sat at its limit for ``saturation_s`` without a break (a loop that
  cannot track: a plant unlike the model, a surface that does not act);
- tracking: the error has stayed beyond ``tracking_error_rad`` for ``Envelope.tracking_s`` (a loop
  that holds a steady error of many degrees: a model that missed the aircraft); the time is set from
  the designed loop's expected settling on its model (:mod:`companion.model_check`), so a slow
  design is not judged by a fast one's clock;
- servo: SERVO_OUTPUT_RAW on the aileron output has been away from every command we sent in the last
  ``servo_window_s`` by more than ``servo_tolerance`` (normalised) for ``servo_s`` (another
  controller on the channel, RC_OPTIONS ignoring overrides, a mixing or reversal surprise).

The thesis plant is non-minimum-phase: after a step the roll first goes the wrong way by 30-55 % of
the step, so the error GROWS for several seconds although the aileron pushes the right way. The
wrong-way check therefore looks at the direction of the push, not at the growth alone; the README's
"Envelope protection" section lists the margins measured on nominal flights of every controller.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from protocol.errors import ConfigError

__all__ = ["Check", "Breach", "EnvelopeLimits", "Envelope", "EnvelopePeaks", "tracking_time_s", "TRACKING_FLOOR_S"]


class Check(str, Enum):
    BANK = "bank"
    ROLL_RATE = "roll_rate"
    WRONG_WAY = "wrong_way"
    SATURATION = "saturation"
    WRONG_WAY_EXCURSION = "wrong_way_excursion"
    SERVO = "servo"
    TRACKING = "tracking"


@dataclass(frozen=True)
class Breach:
    """Why protection released the channel: the check, a sentence, and the values that decided."""

    check: Check
    reason: str
    values: dict[str, float]


@dataclass(frozen=True)
class EnvelopeLimits:
    """Protection limits. Angles [rad], rates [rad/s], times [s]; servo tolerance normalised (1 = full throw).

    Defaults (see the README's "Envelope protection" for the measurements behind them): a small
    aeroplane's bank and roll-rate limits well outside every nominal flight of the shipped
    controllers, and times several times the longest nominal episode.
    """

    enabled: bool = True
    bank_rad: float = math.radians(60.0)
    roll_rate_rad_s: float = math.radians(90.0)
    wrong_way_s: float = 2.0
    saturation_s: float = 5.0
    excursion_ratio: float = 1.0  # roll run away from the reference by this fraction of the error it had to correct
    excursion_floor_rad: float = math.radians(5.0)  # errors smaller than this count as this (small steps)
    excursion_history_s: float = 5.0  # "the error it had to correct": the largest |e| of this long
    servo_tolerance: float = 0.10  # of the half throw: 0.10 = 40 us on 1100/1500/1900, 2.15 deg of aileron
    servo_s: float = 1.0
    servo_window_s: float = 0.5  # the servo lags (0.05 s lag, 80 deg/s): compare with this much command history
    growth_window_s: float = 0.5  # "the error grows": |e| now exceeds |e| this long ago ...
    growth_deadband_rad: float = math.radians(0.5)  # ... by more than this (sensor noise)
    push_deadband_rad: float = math.radians(0.5)  # an aileron within this of the holding one pushes neither way
    wrong_way_min_error_rad: float = math.radians(3.0)  # smaller errors never count as pushed the wrong way
    tracking_error_rad: float = math.radians(5.0)  # a steady error beyond this, held for Envelope.tracking_s

    def __post_init__(self) -> None:
        checks = {
            "--max-bank": (self.bank_rad, math.radians(1), math.radians(180), math.degrees),
            "--max-roll-rate": (self.roll_rate_rad_s, math.radians(1), math.radians(2000), math.degrees),
            "--wrong-way-time": (self.wrong_way_s, 0.05, 600.0, float),
            "--saturation-time": (self.saturation_s, 0.05, 600.0, float),
            "--max-excursion": (self.excursion_ratio, 0.1, 10.0, lambda v: v * 100),
            "--servo-tolerance": (self.servo_tolerance, 0.01, 2.0, lambda v: v * 100),
            "--servo-time": (self.servo_s, 0.05, 600.0, float),
        }
        for opt, (v, lo, hi, show) in checks.items():
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(opt, f"must be within {show(lo):g}..{show(hi):g}, got {show(v):g}")


@dataclass
class EnvelopePeaks:
    """How close a flight came to each limit (for the summary and for choosing limits)."""

    max_abs_roll_rad: float = 0.0
    max_abs_rate_rad_s: float = 0.0
    longest_wrong_way_s: float = 0.0
    longest_saturation_s: float = 0.0
    worst_excursion_ratio: float = 0.0  # wrong-way roll run / the error it had to correct
    longest_servo_mismatch_s: float = 0.0
    worst_servo_mismatch: float = 0.0  # normalised, outside the command window
    servo_samples: int = 0
    longest_off_track_s: float = 0.0  # error beyond tracking_error_rad without a break

    def as_dict(self) -> dict[str, float]:
        return {
            "max_abs_roll_deg": math.degrees(self.max_abs_roll_rad),
            "max_abs_rate_deg_s": math.degrees(self.max_abs_rate_rad_s),
            "longest_wrong_way_s": self.longest_wrong_way_s,
            "longest_saturation_s": self.longest_saturation_s,
            "worst_excursion_ratio": self.worst_excursion_ratio,
            "longest_servo_mismatch_s": self.longest_servo_mismatch_s,
            "worst_servo_mismatch": self.worst_servo_mismatch,
            "servo_samples": self.servo_samples,
            "longest_off_track_s": self.longest_off_track_s,
        }


TRACKING_FLOOR_S = 15.0
"""The tracking check's shortest time [s]; it is :data:`TRACKING_SETTLING_FACTOR` x the designed loop's
expected settling when that is longer (:func:`tracking_time_s`)."""
TRACKING_SETTLING_FACTOR = 4.0


def tracking_time_s(expected_settling_s: float, lead_s: float = 0.0) -> float:
    """The tracking check's time for a loop expected to settle in ``expected_settling_s`` (a
    previewing controller's look-ahead ``lead_s`` added: it moves before the reference does)."""
    if not math.isfinite(expected_settling_s):
        return math.inf  # a design that does not settle on its own model: nothing to judge it against
    return max(TRACKING_FLOOR_S, TRACKING_SETTLING_FACTOR * expected_settling_s) + lead_s


# the checks' names as the usage record keys them (an enum member's .value is a descriptor call)
_BANK, _ROLL_RATE, _WRONG_WAY, _SATURATION = (Check.BANK.value, Check.ROLL_RATE.value, Check.WRONG_WAY.value,
                                              Check.SATURATION.value)
_WRONG_WAY_EXCURSION, _SERVO, _TRACKING = Check.WRONG_WAY_EXCURSION.value, Check.SERVO.value, Check.TRACKING.value


def _sign(x: float, deadband: float) -> int:
    return 0 if abs(x) <= deadband else (1 if x > 0 else -1)


@dataclass
class Envelope:
    """The protection's state over one engagement; :meth:`reset` at each engagement.

    Parameters
    ----------
    limits
        The limits.
    plant_sign
        Sign of the design model's DC gain (roll per aileron): +1 for thesis-roll, -1 for f16-lateral.
    plant_inv_dc_gain
        1 / G(0) of the design model [rad/rad] (thesis-roll 1/6.374), the aileron that holds a bank.
    """

    limits: EnvelopeLimits = field(default_factory=EnvelopeLimits)
    plant_sign: int = 1
    plant_inv_dc_gain: float = 0.0  # 1 / G(0): aileron per roll at steady state (0: integrating model)
    tracking_s: float = math.inf  # off until set from the designed loop's expected settling (the pilot does)
    peaks: EnvelopePeaks = field(default_factory=EnvelopePeaks)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self, t_s: float | None = None, u_norm: float | None = None) -> None:
        """A new engagement at ``t_s``, the surface at ``u_norm`` (it starts from there)."""
        self._err: deque[tuple[float, float, float]] = deque()  # (t, |e|, roll)
        self._against = "the reference"  # what the run-away checks judge the roll against (see step)
        self._away: tuple[float, float, int] | None = None  # wrong-way run: (|e| at start, base, sign e)
        self._hist: deque[tuple[float, float]] = deque()  # (t, |e|) of the last excursion_history_s
        self._wrong_since: float | None = None
        self._sat_since: float | None = None
        self._off_since: float | None = None
        self._cmd: deque[tuple[float, float]] = deque()
        self._mismatch_s = 0.0
        self._servo_t: float | None = None
        self.usage: dict[str, float] = {}  # each check's value over its limit at the last step
        if t_s is not None and u_norm is not None:
            self._cmd.append((t_s, u_norm))

    # -- each control step ----------------------------------------------------------------------
    def step(self, t_s: float, *, roll_rad: float, rollspeed_rad_s: float, error_rad: float, u_rad: float,
             saturated: bool, u_norm: float, predicted_rad: float = math.nan) -> Breach | None:
        """Check one control step at loop time ``t_s`` [s]; the first breach, or None.

        ``predicted_rad``: what the controller expects the roll to be now (its model's prediction
        for the aileron it planned, dip included), where it has one. Then the run-away checks
        (wrong way, excursion) judge the roll against that, not against the reference: a planned
        manoeuvre (a preview's pre-action, a staircase, a reversal) moves the roll away from the
        reference on purpose, and only a roll that leaves the prediction is running away.
        """
        if math.isfinite(predicted_rad):
            error_rad = predicted_rad - roll_rad
            self._against = "the controller's prediction"
        else:
            self._against = "the reference"
        lim = self.limits
        pk = self.peaks
        pk.max_abs_roll_rad = max(pk.max_abs_roll_rad, abs(roll_rad))
        pk.max_abs_rate_rad_s = max(pk.max_abs_rate_rad_s, abs(rollspeed_rad_s))
        self._cmd.append((t_s, u_norm))
        while len(self._cmd) > 1 and self._cmd[1][0] <= t_s - lim.servo_window_s:
            self._cmd.popleft()
        # error growth over the window
        abs_e = abs(error_rad)
        self._err.append((t_s, abs_e, roll_rad))
        while len(self._err) > 1 and self._err[1][0] <= t_s - lim.growth_window_s:
            self._err.popleft()
        t_old, e_old, y_old = self._err[0]
        full = t_s - t_old >= 0.9 * lim.growth_window_s
        # wrong-way run of the roll itself (not of the reference): the NMP start of every nominal
        # flight runs away by 30-55 % of the step; a plant unlike the model by much more
        self._hist.append((t_s, abs_e))
        while self._hist and self._hist[0][0] < t_s - lim.excursion_history_s:
            self._hist.popleft()
        sgn = _sign(error_rad, 0.0)
        moving = -sgn * (roll_rad - y_old) if full else 0.0
        if self._away is None:
            if moving > lim.growth_deadband_rad:
                # the run began at |e| = e_start (0 if the roll crossed the reference on the way: an
                # overshoot); the error it had to correct is the largest of the last few seconds
                e_start = max(0.0, abs_e - moving)
                base = max(e for _t, e in self._hist)
                self._away = (e_start, max(base, lim.excursion_floor_rad), sgn)
        elif moving < -lim.growth_deadband_rad or sgn != self._away[2]:
            self._away = None
        excursion = ratio = 0.0
        if self._away is not None:
            e_start, base, _s0 = self._away
            excursion = abs_e - e_start
            ratio = excursion / base
            pk.worst_excursion_ratio = max(pk.worst_excursion_ratio, ratio)
        # the push is judged against the aileron that would hold the reference (r / G(0)), so a loop
        # holding a bank with its integrator does not "push the wrong way" when the roll passes the
        # reference; and only while the error is large enough to matter
        u_hold = (roll_rad + error_rad) * self.plant_inv_dc_gain
        push = (_sign(u_rad - u_hold, lim.push_deadband_rad) * self.plant_sign
                * _sign(error_rad, max(lim.growth_deadband_rad, lim.wrong_way_min_error_rad)))
        # "the error grows" by the roll's own motion away from the reference, so a reference step
        # (the error jumping) never starts the timer
        if full and moving > lim.growth_deadband_rad and push < 0:
            if self._wrong_since is None:
                self._wrong_since = t_s
            pk.longest_wrong_way_s = max(pk.longest_wrong_way_s, t_s - self._wrong_since)
        else:
            self._wrong_since = None
        if saturated:
            if self._sat_since is None:
                self._sat_since = t_s
            pk.longest_saturation_s = max(pk.longest_saturation_s, t_s - self._sat_since)
        else:
            self._sat_since = None
        if abs_e > lim.tracking_error_rad:
            if self._off_since is None:
                self._off_since = t_s
            pk.longest_off_track_s = max(pk.longest_off_track_s, t_s - self._off_since)
        else:
            self._off_since = None
        off_s = t_s - self._off_since if self._off_since is not None else 0.0
        # how far along each check is, 1 = it trips (the live view and the recording plot these)
        self.usage = {
            _BANK: abs(roll_rad) / lim.bank_rad,
            _ROLL_RATE: abs(rollspeed_rad_s) / lim.roll_rate_rad_s,
            _WRONG_WAY: (t_s - self._wrong_since) / lim.wrong_way_s if self._wrong_since is not None else 0.0,
            _SATURATION: (t_s - self._sat_since) / lim.saturation_s if self._sat_since is not None else 0.0,
            _WRONG_WAY_EXCURSION: ratio / lim.excursion_ratio,
            _SERVO: self._mismatch_s / lim.servo_s,
            _TRACKING: off_s / self.tracking_s if self.tracking_s > 0 else 0.0,
        }
        if not lim.enabled:
            return None
        if abs(roll_rad) > lim.bank_rad:
            return Breach(Check.BANK, f"bank {math.degrees(roll_rad):.1f} deg beyond +-{math.degrees(lim.bank_rad):g} deg",
                          {"roll_deg": math.degrees(roll_rad), "limit_deg": math.degrees(lim.bank_rad)})
        if abs(rollspeed_rad_s) > lim.roll_rate_rad_s:
            return Breach(Check.ROLL_RATE,
                          f"roll rate {math.degrees(rollspeed_rad_s):.1f} deg/s beyond +-{math.degrees(lim.roll_rate_rad_s):g} deg/s",
                          {"roll_rate_deg_s": math.degrees(rollspeed_rad_s), "limit_deg_s": math.degrees(lim.roll_rate_rad_s)})
        if ratio > lim.excursion_ratio:
            return Breach(Check.WRONG_WAY_EXCURSION,
                          f"roll ran {math.degrees(excursion):.1f} deg further away from {self._against}, "
                          f"{ratio * 100:.0f} % of the error it had to correct (limit {lim.excursion_ratio * 100:g} %)",
                          {"excursion_deg": math.degrees(excursion), "ratio": ratio, "limit_ratio": lim.excursion_ratio,
                           "roll_deg": math.degrees(roll_rad), "error_deg": math.degrees(error_rad),
                           "aileron_deg": math.degrees(u_rad)})
        if self._wrong_since is not None and t_s - self._wrong_since >= lim.wrong_way_s:
            return Breach(Check.WRONG_WAY,
                          f"error grew for {t_s - self._wrong_since:.2f} s (limit {lim.wrong_way_s:g} s), to "
                          f"{math.degrees(error_rad):.1f} deg, while the aileron ({math.degrees(u_rad):.1f} deg) pushed "
                          "it the wrong way",
                          {"seconds": t_s - self._wrong_since, "limit_s": lim.wrong_way_s,
                           "error_deg": math.degrees(error_rad), "aileron_deg": math.degrees(u_rad),
                           "roll_deg": math.degrees(roll_rad)})
        if self._sat_since is not None and t_s - self._sat_since >= lim.saturation_s:
            return Breach(Check.SATURATION,
                          f"aileron saturated at {math.degrees(u_rad):.1f} deg for {t_s - self._sat_since:.2f} s "
                          f"(limit {lim.saturation_s:g} s)",
                          {"seconds": t_s - self._sat_since, "limit_s": lim.saturation_s,
                           "aileron_deg": math.degrees(u_rad), "error_deg": math.degrees(error_rad),
                           "roll_deg": math.degrees(roll_rad)})
        if self._off_since is not None and off_s >= self.tracking_s:
            return Breach(Check.TRACKING,
                          f"error {math.degrees(error_rad):.1f} deg (roll {math.degrees(roll_rad):.1f} deg) beyond "
                          f"{math.degrees(lim.tracking_error_rad):g} deg for {off_s:.1f} s (limit {self.tracking_s:.1f} s, "
                          "from the designed loop's expected settling): the loop does not track; the model may have "
                          "missed the aircraft",
                          {"seconds": off_s, "limit_s": self.tracking_s, "error_deg": math.degrees(error_rad),
                           "roll_deg": math.degrees(roll_rad), "limit_deg": math.degrees(lim.tracking_error_rad),
                           "aileron_deg": math.degrees(u_rad)})
        return None

    # -- each SERVO_OUTPUT_RAW ------------------------------------------------------------------
    def servo(self, t_s: float, servo_norm: float) -> Breach | None:
        """Check the reported surface (normalised) against our recent commands; the breach, or None."""
        if not self._cmd:
            return None
        lim = self.limits
        pk = self.peaks
        pk.servo_samples += 1
        lo = min(c for _t, c in self._cmd)
        hi = max(c for _t, c in self._cmd)
        off = max(lo - servo_norm, servo_norm - hi, 0.0)
        pk.worst_servo_mismatch = max(pk.worst_servo_mismatch, off)
        # leaky time counter: up by the time since the last report while the surface is away from our
        # commands, down at a quarter of that rate while it follows them: a surface that follows
        # another controller half the time (two companions alternating) trips after 2.7 * servo_s, one
        # that strays in fewer than 1 report of 5 (a glitch) never does
        dt = min(0.5, max(0.0, t_s - self._servo_t)) if self._servo_t is not None else 0.0
        self._servo_t = t_s
        if off > lim.servo_tolerance:
            self._mismatch_s += dt
        else:
            self._mismatch_s = max(0.0, self._mismatch_s - dt / 4)
        pk.longest_servo_mismatch_s = max(pk.longest_servo_mismatch_s, self._mismatch_s)
        if not lim.enabled or self._mismatch_s < lim.servo_s:
            return None
        return Breach(Check.SERVO,
                      f"servo output {servo_norm:+.2f} of full throw, our commands {lo:+.2f}..{hi:+.2f}, for "
                      f"{self._mismatch_s:.2f} s (tolerance {lim.servo_tolerance:g}, limit {lim.servo_s:g} s): "
                      "another controller, an ignored override or a mixing surprise",
                      {"servo_norm": servo_norm, "command_min_norm": lo, "command_max_norm": hi,
                       "seconds": self._mismatch_s, "limit_s": lim.servo_s,
                       "tolerance_norm": lim.servo_tolerance})

    def describe(self) -> dict[str, Any]:
        lim = self.limits
        return {
            "enabled": lim.enabled, "bank_deg": math.degrees(lim.bank_rad),
            "roll_rate_deg_s": math.degrees(lim.roll_rate_rad_s), "wrong_way_s": lim.wrong_way_s,
            "saturation_s": lim.saturation_s, "excursion_ratio": lim.excursion_ratio, "servo_tolerance": lim.servo_tolerance, "servo_s": lim.servo_s,
            "plant_sign": self.plant_sign, "tracking_error_deg": math.degrees(lim.tracking_error_rad),
            "tracking_s": self.tracking_s,
        }
