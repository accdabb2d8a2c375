"""Conditions besides MANUAL for flying: the pilot's engage switch and a live ground station.

Sans-I/O: messages and the time go in; each watcher says whether it allows engaging, and why not.

- :class:`EngageSwitch` (``--engage-channel N``): the channel's value from RC_CHANNELS; high above
  the threshold. Unknown (no RC_CHANNELS yet, a channel beyond ``chancount``, or a value of 0 or
  65535) counts as low, and so does an RC_CHANNELS stream older than ``stale_s``: consent must be
  seen to be given.
- :class:`GcsWatch` (``--gcs-timeout S``): heartbeats of a ground station (MAV_TYPE_GCS) other than
  ourselves. Before the first one nothing is said (the check does not block a bench test without a
  GCS unless ``require`` is set); once seen, ``S`` seconds of silence withdraw consent until one
  comes again. This is the companion's half of not hiding a lost ground station: its overrides
  count as ground station traffic for ArduPilot's GCS failsafe, so it stops sending them.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.mavlink import MAVLinkMessage, dialect

__all__ = ["EngageSwitch", "GcsWatch"]

_NO_VALUE = (0, 65535)


@dataclass
class EngageSwitch:
    """The pilot's engage switch on RC ``channel`` (1..18): high above ``threshold_pwm`` [us]."""

    channel: int
    threshold_pwm: int = 1800
    stale_s: float = 1.0  # RC_CHANNELS older than this: the switch counts as low
    pwm: int | None = None  # last value seen (None: never)
    seen_s: float | None = None

    def on_rc_channels(self, msg: MAVLinkMessage, now_s: float) -> None:
        value = int(getattr(msg, f"chan{self.channel}_raw", 0) or 0)
        count = int(getattr(msg, "chancount", 0) or 0)
        self.pwm = None if value in _NO_VALUE or (count and self.channel > count) else value
        self.seen_s = now_s

    def high(self, now_s: float) -> bool:
        return self.why_not(now_s) is None

    def why_not(self, now_s: float) -> str | None:
        """None when the switch is high now; else the reason, in words."""
        if self.seen_s is None:
            return f"no RC_CHANNELS yet (engage switch on RC{self.channel})"
        if now_s - self.seen_s > self.stale_s:
            return f"RC_CHANNELS older than {self.stale_s:g} s"
        if self.pwm is None:
            return f"RC{self.channel} has no value"
        if self.pwm <= self.threshold_pwm:
            return f"RC{self.channel} at {self.pwm} us, not above {self.threshold_pwm}"
        return None


@dataclass
class GcsWatch:
    """Heartbeats of ground stations (not our own sysid/compid); lost after ``timeout_s`` of silence."""

    timeout_s: float
    own: tuple[int, int]  # our (sysid, compid): a looped-back frame of ours is not the GCS
    require: bool = False  # block engaging until a ground station was seen once
    last_s: float | None = None
    last_sysid: int | None = None

    @staticmethod
    def is_gcs_heartbeat(msg: MAVLinkMessage) -> bool:
        return msg.get_type() == "HEARTBEAT" and int(msg.type) == dialect.MAV_TYPE_GCS

    def on_heartbeat(self, msg: MAVLinkMessage, now_s: float) -> bool:
        """Take a GCS HEARTBEAT; True if it was the first one after none or a loss."""
        if not self.is_gcs_heartbeat(msg) or (msg.get_srcSystem(), msg.get_srcComponent()) == self.own:
            return False
        back = self.last_s is None or now_s - self.last_s > self.timeout_s
        self.last_s = now_s
        self.last_sysid = msg.get_srcSystem()
        return back

    def lost(self, now_s: float) -> bool:
        """The ground station was seen and has now been silent for more than ``timeout_s``."""
        return self.last_s is not None and now_s - self.last_s > self.timeout_s

    def why_not(self, now_s: float) -> str | None:
        if self.last_s is None:
            return "no ground station heartbeat yet" if self.require else None
        if self.lost(now_s):
            return f"no ground station heartbeat for {now_s - self.last_s:.1f} s (--gcs-timeout {self.timeout_s:g})"
        return None
