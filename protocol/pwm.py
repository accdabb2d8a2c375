"""PWM <-> normalised stick <-> surface angle, as ArduPilot maps an RC channel (RCn_MIN/TRIM/MAX/REVERSED).

``u`` is the normalised deflection in [-1, 1]; ``PWM = TRIM + u (MAX - TRIM)`` for ``u >= 0`` and
``TRIM + u (TRIM - MIN)`` below (the two halves scale separately, as ArduPilot's ``RC_Channel`` does);
``REVERSED`` flips the sign of ``u``. A surface with limit ``L`` [rad] deflects ``u L``.
"""

from dataclasses import dataclass

from protocol.errors import ConfigError

__all__ = ["RcChannelMap", "PWM_MIN_VALID", "PWM_MAX_VALID"]

PWM_MIN_VALID = 800  # ArduPilot ignores RC inputs outside roughly this band
PWM_MAX_VALID = 2200


@dataclass(frozen=True)
class RcChannelMap:
    """One RC channel's calibration: ``RCn_MIN``, ``RCn_TRIM``, ``RCn_MAX`` [us] and ``RCn_REVERSED``."""

    min_pwm: int = 1100
    trim_pwm: int = 1500
    max_pwm: int = 1900
    reversed: bool = False

    def __post_init__(self) -> None:
        if not (self.min_pwm < self.trim_pwm < self.max_pwm):
            raise ConfigError(
                "RC_MIN/TRIM/MAX",
                f"need MIN < TRIM < MAX, got {self.min_pwm}/{self.trim_pwm}/{self.max_pwm}",
            )

    def pwm_from_norm(self, u: float) -> int:
        """Integer PWM [us] for normalised deflection ``u`` (clipped to [-1, 1])."""
        return int(round(self.pwm_float_from_norm(u)))

    def pwm_float_from_norm(self, u: float) -> float:
        """Unquantised PWM [us] for ``u`` (clipped to [-1, 1])."""
        if self.reversed:
            u = -u
        u = min(1.0, max(-1.0, u))
        if u >= 0.0:
            return self.trim_pwm + u * (self.max_pwm - self.trim_pwm)
        return self.trim_pwm + u * (self.trim_pwm - self.min_pwm)

    def pwm_carrying(self, u: float, carry: float) -> tuple[int, float]:
        """PWM [us] for ``u`` with the rounding left over from the last tick (``carry``) added, and
        the rounding left over now (first-order error feedback: the mean PWM is the command). The
        carry is dropped at the travel's ends, where it could not be sent."""
        want = self.pwm_float_from_norm(u) + carry
        pwm = min(max(int(round(want)), self.min_pwm), self.max_pwm)
        return pwm, (want - pwm if abs(want - pwm) < 1.0 else 0.0)

    def norm_from_pwm(self, pwm: float) -> float:
        """Normalised deflection in [-1, 1] for a PWM [us] (clipped at MIN and MAX)."""
        if pwm >= self.trim_pwm:
            u = (pwm - self.trim_pwm) / (self.max_pwm - self.trim_pwm)
        else:
            u = (pwm - self.trim_pwm) / (self.trim_pwm - self.min_pwm)
        u = min(1.0, max(-1.0, u))
        return -u if self.reversed else u
