"""Unit conversions, in one place (SI inside: rad, rad/s, s, ns)."""

import math

__all__ = [
    "deg_from_rad",
    "rad_from_deg",
    "ns_from_s",
    "s_from_ns",
    "ns_from_ms",
    "ms_from_s",
    "us_from_s",
    "NS_PER_S",
]

NS_PER_S = 1_000_000_000


def deg_from_rad(x_rad: float) -> float:
    return x_rad * (180.0 / math.pi)


def rad_from_deg(x_deg: float) -> float:
    return x_deg * (math.pi / 180.0)


def ns_from_s(t_s: float) -> int:
    return int(round(t_s * NS_PER_S))


def s_from_ns(t_ns: int) -> float:
    return t_ns / NS_PER_S


def ns_from_ms(t_ms: int) -> int:
    return int(t_ms) * 1_000_000


def ms_from_s(t_s: float) -> int:
    """Milliseconds, rounded to the nearest (time_boot_ms)."""
    return int(round(t_s * 1000.0))


def us_from_s(t_s: float) -> int:
    return int(round(t_s * 1_000_000.0))
