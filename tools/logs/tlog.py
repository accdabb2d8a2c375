"""``python -m tools tlog export|import``: MCAP <-> MAVProxy / QGroundControl telemetry log (tlog).

A tlog is a plain sequence of records: 8 bytes of big-endian microseconds since the Unix epoch, then
one MAVLink frame exactly as it was on the wire. There is no header and no direction.

Export writes every raw frame of the flight (``mavlink/raw/rx`` and ``mavlink/raw/tx``) in log-time
order (stable: file order among equal times), each stamped with its log time truncated to whole
microseconds. Import reads the frames back byte for byte into an MCAP file laid out as the companion
records (raw topics, JSON per message with its jsonschema, vehicle time as publish time), so
``analyze`` reads it. A tlog carries no direction, so import classifies each frame by its sender:
frames from a (sysid, compid) whose HEARTBEAT says ``autopilot = MAV_AUTOPILOT_INVALID`` (a GCS, a
companion: us) are ``tx``, frames from autopilots are ``rx``; a sender that never sent a heartbeat
is ``tx`` when its sysid is 255 (SYSID_MYGCS) or belongs to a system that is otherwise ``tx``.
``--tx-sysid`` overrides the rule. Direction never changes the bytes or their order, so
export -> import -> export is byte-identical whatever the classification. Import writes through
the companion's own writer (:class:`companion.mcap_file.RecordingFile`), so the layout, publish
times and the redaction rule are the recording's: the one frame import never writes is
SETUP_SIGNING (it carries a signing key; the companion never records it either).
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
from dataclasses import asdict, dataclass, field
from typing import Any

import protocol.mavlink  # noqa: F401  (MAVLINK20 before anything imports mavutil)
from companion.mcap_file import BULK_CHUNK_SIZE, RecordingFile
from protocol import ids, topics
from protocol.codec import Codec
from protocol.mavlink import dialect
from tools._outputs import add_overwrite, refusal
from tools.logs._chunks import iter_raw_messages
from tools.logs._frames import frame_length, parse_header
from tools.logs._mcapio import IMPORT_METADATA, open_indexed
from tools.logs._progress import Progress, ProgressFn
from tools.logs.errors import ChunkError, DamagedFileError, LogInputError

__all__ = [
    "TlogRecord",
    "ExportStats",
    "ImportStats",
    "TlogScan",
    "scan_tlog",
    "read_tlog",
    "mcap_frames",
    "export_tlog",
    "import_tlog",
    "classify_senders",
    "build_parser",
    "main",
]

_TS = struct.Struct(">Q")


@dataclass(frozen=True)
class TlogRecord:
    """One tlog record: the time [us since the Unix epoch] and one frame's bytes."""

    time_us: int
    frame: bytes


@dataclass
class ExportStats:
    frames: int = 0
    rx: int = 0
    tx: int = 0
    bytes: int = 0


@dataclass
class ImportStats:
    frames: int = 0
    rx: int = 0
    tx: int = 0
    undecodable: int = 0  # framed by length but refused by the parser (bad CRC, unknown id)
    truncated_bytes: int = 0  # a last record cut short (not imported)
    skipped_bytes: int = 0  # corrupt regions skipped to resynchronise (not imported)
    skipped_regions: int = 0
    redacted: int = 0  # SETUP_SIGNING frames (they carry a signing key): never written
    tx_senders: list[list[int]] = field(default_factory=list)


# -- reading ------------------------------------------------------------------------------------
_TS_MIN_US = 946_684_800_000_000  # 2000-01-01: an earlier timestamp is no tlog's
_TS_MAX_US = 4_102_444_800_000_000  # 2100-01-01
_TS_JUMP_US = 86_400_000_000  # a record more than a day from the last good one is not in sequence
_MIN_RECORD = _TS.size + 3


@dataclass
class TlogScan:
    """What reading a tlog found: the records, and the bytes it could not read as records."""

    records: list[TlogRecord]
    trailing_bytes: int = 0  # a last record cut short (or garbage up to the end of the file)
    skipped_bytes: int = 0  # bytes of corrupt regions skipped to find the next record
    skipped_regions: list[tuple[int, int]] = field(default_factory=list)  # (offset, length) of each


def _framed(buf: bytes, pos: int, ref_us: int | None) -> int | None:
    """The end of a record that starts at ``pos`` (a plausible timestamp, then a MAVLink header whose
    frame fits in the file), or None."""
    n = len(buf)
    if n - pos < _MIN_RECORD:
        return None
    length = frame_length(buf, pos + _TS.size)
    if length is None or pos + _TS.size + length > n:
        return None
    (ts,) = _TS.unpack_from(buf, pos)
    if ref_us is None:
        if not _TS_MIN_US <= ts <= _TS_MAX_US:
            return None
    elif abs(ts - ref_us) > _TS_JUMP_US:
        return None
    return pos + _TS.size + length


def _lines_up(buf: bytes, end: int, ref_us: int | None) -> bool:
    """Whether another record (or the end of the file, or a tail too short for one) follows at ``end``."""
    return len(buf) - end < _MIN_RECORD or _framed(buf, end, ref_us) is not None


def _resync(buf: bytes, start: int, ref_us: int | None, codec: Codec) -> int | None:
    """The first offset after ``start`` where a record whose frame passes its CRC begins and another
    record follows it: where reading resumes after a corrupt region. None when there is none."""
    n = len(buf)
    stx = (0xFD, 0xFE)
    p = start + 1
    while p <= n - _MIN_RECORD:
        # only offsets 8 bytes before a start byte can begin a record
        q = min((i for i in (buf.find(bytes([x]), p + _TS.size) for x in stx) if i >= 0), default=-1)
        if q < 0:
            return None
        p = q - _TS.size
        end = _framed(buf, p, ref_us)
        if end is not None and _lines_up(buf, end, ref_us):
            frames = codec.feed(bytes(buf[p + _TS.size:end]))
            if any(fr.ok for fr in frames):
                return p
        p += 1
    return None


def scan_tlog(path: str) -> TlogScan:
    """Every record of tlog ``path``, resynchronising over corrupt regions.

    Reading is lenient with the file, as pymavlink's own tlog reader is: a record is taken when its
    timestamp is plausible (within a day of the last good one) and the next record lines up after
    it; a frame whose bytes fail their CRC is still a record (the import keeps it and counts it
    undecodable). Where the framing is lost (a corrupt timestamp, start byte or length), the bytes
    are skipped up to the next record whose frame passes its CRC and is followed by another record;
    each such region is counted. Hand-written because pymavlink's reader skips silently and does
    not give the skipped offsets or keep the frames it cannot parse.

    Raises
    ------
    LogInputError
        The file cannot be read, or holds no tlog record at all (not a tlog, or one without timestamps).
    """
    try:
        with open(path, "rb") as f:
            buf = f.read()
    except OSError as exc:
        raise LogInputError(f"{path}: cannot read ({exc.strerror})") from exc
    out = TlogScan([])
    n = len(buf)
    codec = Codec(0, 0, datagram=True)
    pos, ref = 0, None
    while pos < n:
        if n - pos < _MIN_RECORD:
            break
        end = _framed(buf, pos, ref)
        if end is not None and _lines_up(buf, end, ref):
            (ts,) = _TS.unpack_from(buf, pos)
            out.records.append(TlogRecord(ts, bytes(buf[pos + _TS.size:end])))
            ref = ts
            pos = end
            continue
        nxt = _resync(buf, pos, ref, codec)
        if nxt is None:
            break
        out.skipped_regions.append((pos, nxt - pos))
        out.skipped_bytes += nxt - pos
        pos = nxt
    out.trailing_bytes = n - pos
    if not out.records:
        if n == 0:
            raise LogInputError(f"{path}: empty file, no tlog records")
        first = f"0x{buf[_TS.size]:02x}" if n > _TS.size else f"only {n} bytes"
        raise LogInputError(
            f"{path}: no tlog record found (byte {_TS.size}: {first} is no MAVLink start byte after a timestamp); "
            "not a tlog (8-byte big-endian microseconds, then one frame, per record)")
    return out


def read_tlog(path: str) -> tuple[list[TlogRecord], int]:
    """The records of tlog ``path`` and the number of bytes not read as records (see :func:`scan_tlog`).

    Raises
    ------
    LogInputError
        The file cannot be read or holds no tlog record.
    """
    scan = scan_tlog(path)
    return scan.records, scan.trailing_bytes + scan.skipped_bytes


def mcap_frames(path: str, progress: ProgressFn | None = None) -> list[tuple[int, str, bytes]]:
    """Every raw frame of an MCAP flight as (log_time [ns], ``"rx"``/``"tx"``, bytes) in log-time order.

    Equal log times keep file order (the recorder's order), so the result is deterministic.
    """
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise LogInputError(f"{path}: cannot open ({exc.strerror})") from exc
    with f:
        _reader, summary = open_indexed(f, path)
        dirs = {cid: ("rx" if ch.topic == topics.RAW_RX else "tx") for cid, ch in summary.channels.items()
                if ch.topic in (topics.RAW_RX, topics.RAW_TX)}
        items: list[tuple[int, str, bytes]] = []
        if dirs:
            try:
                for cid, lt, _pt, data in iter_raw_messages(f, summary, set(dirs), progress):
                    items.append((lt, dirs[cid], data))
            except (ChunkError, ValueError) as exc:
                raise DamagedFileError(f"{path}: damaged chunk ({exc}); run 'python -m tools recover {path} FIXED.mcap'") from exc
    items.sort(key=lambda x: x[0])  # list.sort is stable
    return items


# -- export -------------------------------------------------------------------------------------
def export_tlog(mcap_path: str, tlog_path: str, progress: ProgressFn | None = None) -> ExportStats:
    """Write every raw frame of ``mcap_path`` to ``tlog_path`` (see the module docstring)."""
    frames = mcap_frames(mcap_path, progress)
    st = ExportStats()
    parts: list[bytes] = []
    for lt, direction, data in frames:
        parts.append(_TS.pack(lt // 1000))
        parts.append(data)
        st.frames += 1
        st.bytes += len(data)
        if direction == "rx":
            st.rx += 1
        else:
            st.tx += 1
    with open(tlog_path, "wb") as out:
        out.write(b"".join(parts))
    return st


# -- import -------------------------------------------------------------------------------------
def classify_senders(records: list[TlogRecord], tx_sysids: set[int] | None = None) -> set[tuple[int, int]]:
    """The (sysid, compid) senders whose frames are ``tx`` (ours), by the rule in the module docstring."""
    senders: set[tuple[int, int]] = set()
    hb_autopilot: dict[tuple[int, int], bool] = {}
    for rec in records:
        h = parse_header(rec.frame)
        if h is None:
            continue
        key = (h.sysid, h.compid)
        senders.add(key)
        if h.msgid == dialect.MAVLINK_MSG_ID_HEARTBEAT and key not in hb_autopilot:
            # HEARTBEAT payload: custom_mode u32, type u8, autopilot u8, ... (MAVLink 2 may trim zeros)
            off = 10 if h.version == 2 else 6
            payload = rec.frame[off:off + rec.frame[1]]
            autopilot = payload[5] if len(payload) > 5 else 0
            hb_autopilot[key] = autopilot != dialect.MAV_AUTOPILOT_INVALID
    if tx_sysids is not None:
        return {k for k in senders if k[0] in tx_sysids}
    tx = {k for k, is_ap in hb_autopilot.items() if not is_ap}
    tx_systems = {k[0] for k in tx}
    rx_systems = {k[0] for k, is_ap in hb_autopilot.items() if is_ap}
    for k in senders - hb_autopilot.keys():
        if k[0] == ids.GCS_SYSID or (k[0] in tx_systems and k[0] not in rx_systems):
            tx.add(k)
    return tx


def import_tlog(
    tlog_path: str,
    mcap_path: str,
    *,
    tx_sysids: set[int] | None = None,
    progress: ProgressFn | None = None,
) -> ImportStats:
    """Write the frames of ``tlog_path`` to a new MCAP file ``mcap_path`` (see the module docstring).

    Every frame goes to ``mavlink/raw/rx`` or ``mavlink/raw/tx`` byte for byte, even one the parser
    refuses (it is then also counted on ``mavlink/rejected/rx``), so nothing of the tlog is lost;
    each decoded frame is also written as JSON on ``mavlink/<dir>/<NAME>``. log_time is the tlog's
    time [us] in ns; publish_time the vehicle's own time when the message has one.
    """
    scan = scan_tlog(tlog_path)
    records = scan.records
    tx_keys = classify_senders(records, tx_sysids)
    st = ImportStats(truncated_bytes=scan.trailing_bytes, skipped_bytes=scan.skipped_bytes,
                     skipped_regions=len(scan.skipped_regions), tx_senders=[list(k) for k in sorted(tx_keys)])
    out = RecordingFile(mcap_path, library="rollpilot-tools tlog import", chunk_size=BULK_CHUNK_SIZE)
    total = len(records)
    try:
        for i, rec in enumerate(records):
            h = parse_header(rec.frame)
            direction = "tx" if h is not None and (h.sysid, h.compid) in tx_keys else "rx"
            t_ns = rec.time_us * 1000
            frames = out.frame(direction, rec.frame, t_ns)
            if frames is None:  # the recording's redaction rule: never the key or SETUP_SIGNING
                st.redacted += 1
                continue
            bad = [fr for fr in frames if not fr.ok]
            if bad:
                st.undecodable += 1
                for fr in bad:
                    out.rejected(fr.error or "", fr.raw, t_ns)
            st.frames += 1
            if direction == "tx":
                st.tx += 1
            else:
                st.rx += 1
            if progress is not None and i % 4096 == 0:
                progress(i, total)
        out.metadata(IMPORT_METADATA, {
            "source": os.path.basename(tlog_path),
            "frames": str(st.frames),
            "rx_frames": str(st.rx),
            "tx_frames": str(st.tx),
            "undecodable": str(st.undecodable),
            "truncated_bytes": str(st.truncated_bytes),
            "skipped_bytes": str(st.skipped_bytes),
            "skipped_regions": json.dumps(scan.skipped_regions[:100]),
            "redacted_setup_signing": str(st.redacted),
            "tx_senders": json.dumps(st.tx_senders),
            "tx_sysids": ",".join(str(s) for s in sorted({k[0] for k in tx_keys})) or "none",
            "direction_rule": "given by --tx-sysid" if tx_sysids is not None else
            "tx: senders whose HEARTBEAT has autopilot=MAV_AUTOPILOT_INVALID (or sysid 255 without heartbeat)",
        })
    finally:
        out.finish()
    if progress is not None:
        progress(total, total)
    return st


# -- command line -------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools tlog",
        description="Convert between the companion's MCAP recordings and MAVProxy / QGroundControl telemetry "
        "logs (tlog: per frame, 8-byte big-endian microseconds since the Unix epoch, then the frame's exact bytes).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="export: every raw frame (rx and tx) in log-time order, byte for byte.\n"
        "import: every frame byte for byte into mavlink/raw/rx|tx, plus decoded JSON per message, so\n"
        "        'tools analyze' reads the result. A tlog has no direction: frames from senders whose\n"
        "        HEARTBEAT says autopilot=INVALID (GCS, companion) become tx, autopilots' frames rx;\n"
        "        senders without a heartbeat are tx when their sysid is 255. --tx-sysid overrides.\n"
        "export -> import -> export is byte-identical. An existing output file is replaced only with --overwrite.\n"
        "Exit status: 0 done, 2 bad input.",
    )
    sub = p.add_subparsers(dest="action", required=True, metavar="{export,import}")
    e = sub.add_parser("export", help="MCAP -> tlog", description="Write every raw MAVLink frame of FLIGHT.mcap to OUT.tlog.")
    e.add_argument("flight", metavar="FLIGHT.mcap")
    e.add_argument("tlog", metavar="OUT.tlog")
    e.add_argument("--json", action="store_true", help="print the counts as JSON")
    e.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    add_overwrite(e)
    i = sub.add_parser("import", help="tlog -> MCAP", description="Read IN.tlog into a new MCAP file OUT.mcap that 'tools analyze' reads.")
    i.add_argument("tlog", metavar="IN.tlog")
    i.add_argument("flight", metavar="OUT.mcap")
    i.add_argument("--tx-sysid", type=int, action="append", default=None, metavar="SYSID",
                   help="frames from this system id are tx (ours); repeatable; default: by heartbeat, see below")
    i.add_argument("--json", action="store_true", help="print the counts as JSON")
    i.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    add_overwrite(i)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = None if args.quiet else Progress(f"tlog {args.action}", unit="frames")
    try:
        if args.action == "export":
            if os.path.abspath(args.flight) == os.path.abspath(args.tlog):
                raise LogInputError("OUT.tlog is the input file")
            if (refused := refusal("OUT.tlog", [args.tlog], args.overwrite)) is not None:
                raise LogInputError(refused)
            stats: Any = export_tlog(args.flight, args.tlog, progress=prog)
            text = f"tlog export: {stats.frames} frames ({stats.rx} rx, {stats.tx} tx, {stats.bytes} bytes) -> {args.tlog}"
        else:
            if os.path.abspath(args.flight) == os.path.abspath(args.tlog):
                raise LogInputError("OUT.mcap is the input file")
            if (refused := refusal("OUT.mcap", [args.flight], args.overwrite)) is not None:
                raise LogInputError(refused)
            tx = set(args.tx_sysid) if args.tx_sysid else None
            stats = import_tlog(args.tlog, args.flight, tx_sysids=tx, progress=prog)
            text = (f"tlog import: {stats.frames} frames ({stats.rx} rx, {stats.tx} tx from {stats.tx_senders}), "
                    f"{stats.undecodable} undecodable, {stats.skipped_bytes} corrupt bytes skipped in {stats.skipped_regions} "
                    f"region(s), {stats.truncated_bytes} trailing bytes dropped -> {args.flight}")
    except (LogInputError, DamagedFileError) as exc:
        if prog is not None:
            prog.close()
        print(f"tlog {args.action}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if prog is not None:
            prog.close()
        print(f"tlog {args.action}: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if prog is not None:
        prog.close()
    print(json.dumps(asdict(stats)) if args.json else text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
