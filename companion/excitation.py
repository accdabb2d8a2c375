"""Open-loop aileron excitation for system identification: doublet, 3-2-1-1 and chirp, as pure signals.

Each signal is a function of the time since the excitation started [s] and returns an aileron
offset [deg] to add to the trim aileron; after ``duration_s`` it is 0 (the aircraft is left at trim).

``doublet``
    ``+A`` for one unit time ``T``, ``-A`` for one ``T``, then ``2 T`` at trim; repeated with
    alternating sign until the duration ends (a repeated pattern gives the identification both
    estimation and held-out validation data).
``3211``
    The 3-2-1-1 multistep: ``+A`` for ``3 T``, ``-A`` for ``2 T``, ``+A`` for ``T``, ``-A`` for ``T``, then
    ``7 T`` at trim (the free response carries the slow modes); repeated with alternating sign.
``chirp``
    A logarithmic sine sweep from ``band_rad_s[0]`` to ``band_rad_s[1]`` over the duration, with
    amplitude ``A`` and half-cosine fades of ``min(2 s, duration / 10)`` at both ends.

The unit time is settable; by default it is chosen for the identification band (``band_rad_s``,
0.2-5 rad/s): ``T = 1.6 / sqrt(w_lo w_hi)`` for the doublet (its spectrum peaks at about 2.3 / T)
and ``T = 1.2 / sqrt(w_lo w_hi)`` for the 3-2-1-1, whose power is spread over about 0.3 / T .. 3 / T
(Klein and Morelli, *Aircraft System Identification*, section 9.2). The band of 0.2-5 rad/s gives
T = 1.6 s for a doublet and 1.2 s for a 3-2-1-1.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.control_step import ControlStep
from protocol.errors import ConfigError

__all__ = ["ExcitationKind", "Excitation", "ExcitationController", "default_unit_time_s", "DEFAULT_BAND_RAD_S"]

DEFAULT_BAND_RAD_S = (0.2, 5.0)
"""Identification band [rad/s]: the default chirp range and the band the unit time is chosen for."""


class ExcitationKind(str, enum.Enum):
    """``--excite``: which open-loop aileron signal."""

    DOUBLET = "doublet"
    MULTISTEP_3211 = "3211"
    CHIRP = "chirp"


_PATTERNS = {
    # (level, length in unit times); the trailing 0 is the free response before the next repeat
    ExcitationKind.DOUBLET: ((1.0, 1), (-1.0, 1), (0.0, 2)),
    ExcitationKind.MULTISTEP_3211: ((1.0, 3), (-1.0, 2), (1.0, 1), (-1.0, 1), (0.0, 7)),
}


def default_unit_time_s(kind: ExcitationKind | str, band_rad_s: tuple[float, float] = DEFAULT_BAND_RAD_S) -> float:
    """The unit time [s] for ``kind`` and the band (see the module docstring); 0 for the chirp."""
    kind = ExcitationKind(kind)
    w_mid = math.sqrt(band_rad_s[0] * band_rad_s[1])
    if kind is ExcitationKind.DOUBLET:
        return 1.6 / w_mid
    if kind is ExcitationKind.MULTISTEP_3211:
        return 1.2 / w_mid
    return 0.0


@dataclass(frozen=True)
class Excitation:
    """One excitation signal.

    Parameters
    ----------
    kind
        doublet, 3211 or chirp.
    amplitude_deg
        Aileron amplitude about trim [deg], > 0.
    duration_s
        How long the excitation lasts [s] (then the aileron returns to trim).
    unit_time_s
        Doublet / 3-2-1-1 unit time [s]; None chooses :func:`default_unit_time_s`.
    band_rad_s
        Chirp start and end frequency [rad/s] (and the band the default unit time is chosen for).
    """

    kind: ExcitationKind
    amplitude_deg: float
    duration_s: float = 40.0
    unit_time_s: float | None = None
    band_rad_s: tuple[float, float] = DEFAULT_BAND_RAD_S

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "kind", ExcitationKind(self.kind))
        except ValueError:
            raise ConfigError(
                "--excite", f"must be one of {', '.join(k.value for k in ExcitationKind)}, got {self.kind!r}"
            ) from None
        if not (math.isfinite(self.amplitude_deg) and self.amplitude_deg > 0.0):
            raise ConfigError("--amplitude", f"must be a positive number of degrees, got {self.amplitude_deg}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ConfigError("--duration", f"must be a positive number of seconds, got {self.duration_s}")
        lo, hi = self.band_rad_s
        if not (0.0 < lo < hi and math.isfinite(hi)):
            raise ConfigError("--band", f"must be 0 < low < high [rad/s], got {self.band_rad_s}")
        if self.unit_time_s is None:
            object.__setattr__(self, "unit_time_s", default_unit_time_s(self.kind, self.band_rad_s))
        elif not (math.isfinite(self.unit_time_s) and self.unit_time_s > 0.0):
            raise ConfigError("--unit-time", f"must be a positive number of seconds, got {self.unit_time_s}")

    def value_deg(self, t_s: float) -> float:
        """The aileron offset from trim [deg] at ``t_s`` [s] after the start (0 outside the duration)."""
        if not (0.0 <= t_s < self.duration_s):
            return 0.0
        a = self.amplitude_deg
        if self.kind is ExcitationKind.CHIRP:
            return a * self._fade(t_s) * math.sin(self._chirp_phase(t_s))
        pattern = _PATTERNS[self.kind]
        unit = float(self.unit_time_s or 0.0)
        period = unit * sum(n for _lvl, n in pattern)
        k, tau = divmod(t_s, period)
        sign = -1.0 if int(k) % 2 else 1.0
        edge = 0.0
        for level, n in pattern:
            edge += n * unit
            if tau < edge:
                return sign * level * a
        return 0.0

    def _fade(self, t_s: float) -> float:
        f = min(2.0, self.duration_s / 10.0)
        x = min(t_s, self.duration_s - t_s)
        return 1.0 if x >= f else 0.5 - 0.5 * math.cos(math.pi * x / f)

    def _chirp_phase(self, t_s: float) -> float:
        w0, w1 = self.band_rad_s
        k = math.log(w1 / w0)
        return w0 * self.duration_s / k * math.expm1(k * t_s / self.duration_s)

    def describe(self) -> str:
        """One line for the console and the recording."""
        if self.kind is ExcitationKind.CHIRP:
            return (f"chirp {self.band_rad_s[0]:g}-{self.band_rad_s[1]:g} rad/s (logarithmic), amplitude "
                    f"{self.amplitude_deg:g} deg, {self.duration_s:g} s")
        return (f"{self.kind.value}, unit time {self.unit_time_s:.3g} s, amplitude {self.amplitude_deg:g} deg, "
                f"{self.duration_s:g} s (repeated with alternating sign)")

    def as_dict(self) -> dict[str, object]:
        """JSON-able parameters, for the recording's metadata."""
        return {"kind": self.kind.value, "amplitude_deg": self.amplitude_deg, "duration_s": self.duration_s,
                "unit_time_s": self.unit_time_s, "band_rad_s": list(self.band_rad_s)}


class ExcitationController:
    """An excitation flown in place of the controller: a :class:`~companion.control_step.RollController`.

    Its aileron is the trim (the aileron at the first engagement: the first :meth:`reset`) plus
    the signal at ``clock() - start_s`` (``clock``: the flight's time since engaging [s]), limited
    to +-``u_limit_rad`` like a controller's. It reads neither the reference nor the roll, so
    its error and augmentation are NaN (recorded as null); its terms are ``trim_deg`` and
    ``excitation_deg``.
    """

    def __init__(self, excitation: Excitation, u_limit_rad: float, dt_s: float, *, start_s: float,
                 clock: Callable[[], float]) -> None:
        self.excitation = excitation
        self.u_limit_rad = float(u_limit_rad)
        self.dt_s = float(dt_s)
        self.params: dict[str, float] = {}
        self.terms: tuple[str, ...] = ("trim_deg", "excitation_deg")
        self.lead_s = 0.0
        self._start_s = float(start_s)
        self._clock = clock
        self._trim_rad: float | None = None

    def reset(self, u0_rad: float = 0.0, y0_rad: float | None = None) -> None:
        """The first reset sets the trim; a re-engagement flies about the same one."""
        if self._trim_rad is None:
            self._trim_rad = float(u0_rad)

    @property
    def state(self) -> NDArray[np.float64]:
        return np.zeros(0)

    def step(self, r_rad: float, y_rad: float, r_ahead_rad: float | None = None) -> ControlStep:
        trim = self._trim_rad if self._trim_rad is not None else 0.0
        e_deg = self.excitation.value_deg(self._clock() - self._start_s)
        u_unsat = trim + math.radians(e_deg)
        u = max(-self.u_limit_rad, min(self.u_limit_rad, u_unsat))
        return ControlStep(u_rad=u, u_unsat_rad=u_unsat, error_rad=math.nan, augmented_rad=math.nan,
                           terms={"trim_deg": math.degrees(trim), "excitation_deg": e_deg,
                                  "saturated": 1.0 if u != u_unsat else 0.0, "held": 0.0})

    def describe(self) -> dict[str, Any]:
        return {"kind": "excitation", "excitation": self.excitation.as_dict(), "u_limit_rad": self.u_limit_rad,
                "dt_s": self.dt_s}
