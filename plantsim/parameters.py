"""The plant's parameter store: values of a firmware's :func:`protocol.params.param_table`, checked
when set.

Values are checked against each parameter's range, and an RC or SERVO channel's MIN < TRIM < MAX is
kept true: a set that would break it is refused, so the channel maps in use are always valid (set
them in an order that keeps the inequality, as a ground station writing a calibration does).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping

from protocol.errors import ConfigError
from protocol.params import (
    DEFAULT_FIRMWARE,
    RC_PARAM_CHANNELS,
    SERVO_PARAM_CHANNELS,
    Firmware,
    ParamSpec,
    coerce_value,
    param_specs,
    param_table,
    rc_param,
    servo_param,
)
from protocol.pwm import RcChannelMap

__all__ = ["ParameterStore"]

_CAL = ("MIN", "TRIM", "MAX", "REVERSED")


def _channel_group(name: str) -> tuple[str, int] | None:
    """``("RC", n)`` or ``("SERVO", n)`` for a calibration parameter name, else None."""
    for prefix in ("SERVO", "RC"):
        if name.startswith(prefix):
            head, _, suffix = name[len(prefix) :].partition("_")
            if head.isdigit() and suffix in _CAL:
                return prefix, int(head)
    return None


class ParameterStore:
    """Parameter values by name and by index (the order of :func:`protocol.params.param_table`).

    Parameters
    ----------
    initial
        Values to start from instead of the defaults (validated like :meth:`set`).
    firmware
        Which ArduPilot version's parameter names to serve.

    Attributes
    ----------
    revision
        Counts the values stored by :meth:`set` (a refused set leaves it as it was), so that a
        reader keeping values derived from the parameters knows when to derive them again.
    """

    def __init__(
        self,
        initial: Mapping[str, float] | None = None,
        firmware: Firmware | str = DEFAULT_FIRMWARE,
    ) -> None:
        self.firmware = Firmware(firmware)
        self._table = param_table(self.firmware)
        self._specs = param_specs(self.firmware)
        self._values = {p.name: float(p.default) for p in self._table}
        self._index = {p.name: i for i, p in enumerate(self._table)}
        self._rc: dict[int, RcChannelMap] = {}
        self._servo: dict[int, RcChannelMap] = {}
        self.revision = 0
        for name, value in (initial or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._table)

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def get(self, name: str) -> float:
        """Value of ``name`` (KeyError if unknown)."""
        return self._values[name]

    def index(self, name: str) -> int:
        return self._index[name]

    def name_at(self, index: int) -> str:
        """Name of the parameter at ``index`` (IndexError if out of range)."""
        if not 0 <= index < len(self._table):
            raise IndexError(index)
        return self._table[index].name

    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value``; return the value stored (integers rounded).

        Raises
        ------
        KeyError
            For an unknown parameter.
        ConfigError
            For a value that is not finite, out of range, or breaks a channel's MIN < TRIM < MAX.
        """
        spec = self._specs[name]
        v = coerce_value(spec, value)
        group = _channel_group(name)
        if group is not None:
            prefix, ch = group
            name_of = rc_param if prefix == "RC" else servo_param
            trial = {s: self._values[name_of(ch, s)] for s in _CAL}
            trial[name[name.rindex("_") + 1 :]] = v
            if not trial["MIN"] < trial["TRIM"] < trial["MAX"]:
                raise ConfigError(
                    name,
                    f"{v:g} would break {prefix}{ch} MIN < TRIM < MAX "
                    f"({trial['MIN']:g}/{trial['TRIM']:g}/{trial['MAX']:g})",
                )
            (self._rc if prefix == "RC" else self._servo).pop(ch, None)
        self._values[name] = v
        self.revision += 1
        return v

    def get_int(self, name: str) -> int:
        """Value of an integer parameter ``name`` as an ``int``."""
        return int(self._values[name])

    def rc_map(self, channel: int) -> RcChannelMap:
        """Calibration of RC input ``channel`` (1-16) from RCn_MIN/TRIM/MAX/REVERSED."""
        m = self._rc.get(channel)
        if m is None:
            if not 1 <= channel <= RC_PARAM_CHANNELS:
                raise ConfigError("RC channel", f"{channel} outside 1..{RC_PARAM_CHANNELS}")
            m = self._map(rc_param, channel)
            self._rc[channel] = m
        return m

    def servo_map(self, channel: int) -> RcChannelMap:
        """Calibration of servo output ``channel`` (1-4) from SERVOn_MIN/TRIM/MAX/REVERSED."""
        m = self._servo.get(channel)
        if m is None:
            if not 1 <= channel <= SERVO_PARAM_CHANNELS:
                raise ConfigError("SERVO channel", f"{channel} outside 1..{SERVO_PARAM_CHANNELS}")
            m = self._map(servo_param, channel)
            self._servo[channel] = m
        return m

    def _map(self, name_of: Callable[[int, str], str], channel: int) -> RcChannelMap:
        v = self._values
        return RcChannelMap(
            min_pwm=int(v[name_of(channel, "MIN")]),
            trim_pwm=int(v[name_of(channel, "TRIM")]),
            max_pwm=int(v[name_of(channel, "MAX")]),
            reversed=bool(v[name_of(channel, "REVERSED")]),
        )
