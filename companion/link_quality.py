"""Link quality as MAVLink reports it: sequence gaps per sender, "N % lost", late and duplicate frames.

Every MAVLink frame carries its sender's 8-bit sequence number, one more than the sender's previous
frame on that link. A gap in it is frames that never arrived whole: lost on the way, or rejected
by our CRC check (a corrupted frame still consumed its number). That is how ArduPilot's and
MAVProxy's link statistics count loss, and what :class:`LinkQuality` does per sender
(system, component), sans-I/O: :meth:`LinkQuality.on_frame` takes each accepted frame.

A number behind the newest one seen is a frame that was overtaken on the way (delay jitter) and
arrives *late*, after it had been counted lost: it is counted late and no longer lost. A number
seen within the last :data:`WINDOW` frames is a *duplicate*. The frames our codec rejected
(bad CRC, bad signature, partial) are the link's own counters (:class:`protocol.codec.CodecCounters`);
:func:`describe` puts the two together in one line.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

__all__ = ["SenderQuality", "LinkQuality", "WINDOW", "describe"]

WINDOW = 64  # sequence numbers remembered per sender, to tell a duplicate from a late frame


@dataclass
class SenderQuality:
    """One sender's sequence: frames received, lost (gaps), late (overtaken), duplicates."""

    received: int = 0  # accepted frames, duplicates included
    lost: int = 0  # sequence numbers never seen (lost, or rejected as corrupt)
    late: int = 0  # arrived after a later frame of the same sender (then no longer lost)
    duplicates: int = 0
    _last: int | None = None
    _recent: deque[int] = field(default_factory=lambda: deque(maxlen=WINDOW))

    def on_seq(self, seq: int) -> None:
        self.received += 1
        if self._last is None:
            self._last = seq
            self._recent.append(seq)
            return
        gap = (seq - self._last - 1) % 256
        if gap < 128:  # at or ahead of the next expected number: the numbers skipped are lost
            self.lost += gap
            self._last = seq
            self._recent.append(seq)
        elif seq in self._recent:
            self.duplicates += 1
        else:  # behind: one of the numbers counted lost has come after all
            self.late += 1
            self.lost = max(0, self.lost - 1)
            self._recent.append(seq)

    @property
    def expected(self) -> int:
        """Frames the sender sent on this link since its first one we saw (by sequence numbers)."""
        return self.received - self.duplicates + self.lost

    @property
    def lost_pct(self) -> float:
        n = self.expected
        return 100.0 * self.lost / n if n else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "lost": self.lost, "lost_pct": round(self.lost_pct, 3),
                "late": self.late, "duplicates": self.duplicates}


class LinkQuality:
    """Per-sender sequence statistics of everything accepted on one link."""

    def __init__(self) -> None:
        self.senders: dict[tuple[int, int], SenderQuality] = {}

    def on_frame(self, msg: Any) -> None:
        """Take one accepted message (a pymavlink message: its sender's ids and sequence number)."""
        key = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        s = self.senders.get(key)
        if s is None:
            s = self.senders[key] = SenderQuality()
        s.on_seq(int(msg.get_seq()))

    def totals(self) -> SenderQuality:
        t = SenderQuality()
        for s in self.senders.values():
            t.received += s.received
            t.lost += s.lost
            t.late += s.late
            t.duplicates += s.duplicates
        return t

    def as_dict(self, rejected: dict[str, int] | None = None) -> dict[str, Any]:
        """``{"senders": {"1/1": {...}}, "lost_pct": ..., "rejected": ...}`` for the summary and the recording."""
        t = self.totals()
        out: dict[str, Any] = {
            "senders": {f"{k[0]}/{k[1]}": s.as_dict() for k, s in sorted(self.senders.items())},
            **t.as_dict(),
        }
        if rejected is not None:
            out["rejected"] = int(rejected.get("rejected", 0))
            out["bad_crc"] = int(rejected.get("bad_crc", 0))
        return out


def describe(quality: dict[str, Any]) -> str:
    """One line from :meth:`LinkQuality.as_dict`, e.g.
    ``1/1: 5400 frames, 600 lost (10.0 % lost), 12 late, 0 duplicate; 108 rejected (bad CRC 108)``."""
    parts = [
        f"{k}: {s['received']} frames, {s['lost']} lost ({s['lost_pct']:.1f} % lost), {s['late']} late, "
        f"{s['duplicates']} duplicate"
        for k, s in quality.get("senders", {}).items()
    ]
    line = "; ".join(parts) if parts else "nothing received"
    if "rejected" in quality:
        line += f"; {quality['rejected']} rejected (bad CRC {quality['bad_crc']})"
    return line
