"""MAVLink frame headers read straight from the wire bytes (no payload decoding), and frame lengths.

Analysis of sequence numbers and rates needs only the header, and reading it with ``struct`` is
much cheaper than a full pymavlink parse; tlog import needs the length of a frame from its first bytes.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["FrameHeader", "parse_header", "frame_length", "MAVLINK1_STX", "MAVLINK2_STX"]

MAVLINK1_STX = 0xFE
MAVLINK2_STX = 0xFD
_V1_HEADER = 6
_V2_HEADER = 10
_CRC = 2
_SIGNATURE = 13
_IFLAG_SIGNED = 0x01


class FrameHeader(NamedTuple):
    """What a frame's header says: MAVLink version, sequence number, ids, message id, signed."""

    version: int
    seq: int
    sysid: int
    compid: int
    msgid: int
    signed: bool
    length: int  # whole frame [bytes], as its header announces it


def frame_length(buf: bytes | bytearray | memoryview, offset: int = 0) -> int | None:
    """The length [bytes] of the frame starting at ``buf[offset]`` as its header announces it.

    Returns None when the byte there is no MAVLink start byte or the header is cut short.
    """
    if len(buf) - offset < 3:
        return None
    stx = buf[offset]
    if stx == MAVLINK2_STX:
        n = buf[offset + 1]
        signed = buf[offset + 2] & _IFLAG_SIGNED
        return _V2_HEADER + n + _CRC + (_SIGNATURE if signed else 0)
    if stx == MAVLINK1_STX:
        return _V1_HEADER + buf[offset + 1] + _CRC
    return None


def parse_header(frame: bytes | bytearray | memoryview) -> FrameHeader | None:
    """The header of one frame, or None when ``frame`` does not start like a MAVLink frame."""
    if len(frame) >= _V2_HEADER and frame[0] == MAVLINK2_STX:
        signed = bool(frame[2] & _IFLAG_SIGNED)
        msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        length = _V2_HEADER + frame[1] + _CRC + (_SIGNATURE if signed else 0)
        return FrameHeader(2, frame[4], frame[5], frame[6], msgid, signed, length)
    if len(frame) >= _V1_HEADER and frame[0] == MAVLINK1_STX:
        return FrameHeader(1, frame[2], frame[3], frame[4], frame[5], False, _V1_HEADER + frame[1] + _CRC)
    return None
