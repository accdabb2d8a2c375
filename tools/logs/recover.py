"""``python -m tools recover CRASHED.mcap FIXED.mcap``: rewrite a file whose writer died as a valid indexed MCAP.

A killed recorder leaves no summary and no index, and mcap's indexed reader (``make_reader``) reads
nothing from such a file; read in file order (``NonSeekingReader(f).iter_messages(log_time_order=False)``,
which walks mcap's ``StreamReader``) everything up to the last complete record is still there. This
tool walks the same ``StreamReader`` (so it also sees schemas, channels, metadata and attachments, not
only messages), CRCs checked, and writes every complete record to a new file with a summary and
indexes. A chunk that fails its CRC is skipped (counted lost) and reading resumes after it; a record
cut short at the end is lost with the bytes after the last complete record. Exit status: 0 when
nothing was lost, 1 when something was, 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
from dataclasses import asdict, dataclass
from typing import IO, Any

from mcap.exceptions import InvalidMagic
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from tools._outputs import add_overwrite, refusal
from tools.logs._progress import Progress, ProgressFn
from tools.logs.errors import LogInputError

__all__ = ["RecoverStats", "recover", "build_parser", "main"]

_MAGIC_SIZE = 8
_OPCODE_NAMES = {int(v): v.name.lower() for v in Opcode}


@dataclass
class RecoverStats:
    """What recover kept and what it lost."""

    input_bytes: int = 0
    complete_input: bool = False  # the input had a footer: it was a finished file
    records_kept: int = 0
    messages_kept: int = 0
    schemas_kept: int = 0
    channels_kept: int = 0
    metadata_kept: int = 0
    attachments_kept: int = 0
    good_bytes: int = 0  # input bytes up to the end of the last complete record
    lost_bytes: int = 0  # input bytes that held no complete record (a cut-off tail, corrupt chunks)
    lost_records: int = 0  # records cut off, corrupt, or orphaned (a message whose channel was lost)
    summary_bytes_dropped: int = 0  # a summary section cut short after the data end: no data lost, rebuilt
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    problems: list[str] | None = None

    @property
    def lost_anything(self) -> bool:
        return self.lost_bytes > 0 or self.lost_records > 0


def _describe_tail(f: IO[bytes], pos: int, size: int) -> tuple[str, int | None]:
    """What the record at ``pos`` announces (its kind and end), for the report."""
    f.seek(pos)
    head = f.read(9)
    if len(head) < 9:
        return f"{size - pos} bytes that do not make a record header", None
    op, length = struct.unpack("<BQ", head)
    kind = _OPCODE_NAMES.get(op, f"opcode 0x{op:02x}")
    end = pos + 9 + length
    if end > size:
        return f"a {kind} record of {9 + length} bytes cut short at {size - pos} bytes", None
    return f"a {kind} record of {9 + length} bytes", end


class _Rewriter:
    def __init__(self, out: IO[bytes], stats: RecoverStats) -> None:
        self.out = out
        self.w: Writer | None = None
        self.st = stats
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}

    def start(self, profile: str = "", library: str = "") -> None:
        if self.w is None:
            self.w = Writer(self.out, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
            lib = f"{library} (recovered by rollpilot-tools)" if library else "rollpilot-tools recover"
            self.w.start(profile=profile, library=lib)

    def add(self, rec: Any) -> None:
        st = self.st
        if isinstance(rec, Header):
            self.start(rec.profile, rec.library)
            return
        self.start()
        assert self.w is not None
        if isinstance(rec, Schema):
            if rec.id not in self.schemas and rec.id != 0:
                self.schemas[rec.id] = self.w.register_schema(rec.name, rec.encoding, rec.data)
                st.schemas_kept += 1
                st.records_kept += 1
        elif isinstance(rec, Channel):
            if rec.id in self.channels:
                return
            if rec.schema_id != 0 and rec.schema_id not in self.schemas:
                st.lost_records += 1
                self._problem(f"channel {rec.topic!r}: its schema {rec.schema_id} was lost")
                return
            self.channels[rec.id] = self.w.register_channel(
                rec.topic, rec.message_encoding, self.schemas.get(rec.schema_id, 0), dict(rec.metadata))
            st.channels_kept += 1
            st.records_kept += 1
        elif isinstance(rec, Message):
            cid = self.channels.get(rec.channel_id)
            if cid is None:
                st.lost_records += 1
                return
            self.w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
            st.messages_kept += 1
            st.records_kept += 1
            if st.first_log_time_ns is None or rec.log_time < st.first_log_time_ns:
                st.first_log_time_ns = rec.log_time
            if st.last_log_time_ns is None or rec.log_time > st.last_log_time_ns:
                st.last_log_time_ns = rec.log_time
        elif isinstance(rec, Metadata):
            self.w.add_metadata(rec.name, dict(rec.metadata))
            st.metadata_kept += 1
            st.records_kept += 1
        elif isinstance(rec, Attachment):
            self.w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
            st.attachments_kept += 1
            st.records_kept += 1
        # indexes, statistics, summary offsets, data end, footer: rewritten by the writer

    def _problem(self, text: str) -> None:
        if self.st.problems is None:
            self.st.problems = []
        if len(self.st.problems) < 50:
            self.st.problems.append(text)

    def finish(self) -> None:
        self.start()
        assert self.w is not None
        self.w.finish()


def recover(src: str, dst: str, progress: ProgressFn | None = None) -> RecoverStats:
    """Rewrite the complete records of ``src`` into a new indexed MCAP file ``dst``.

    Raises
    ------
    LogInputError
        ``src`` cannot be read or is not an MCAP file, or ``dst`` is ``src``.
    """
    if os.path.exists(dst) and os.path.exists(src) and os.path.samefile(src, dst):
        raise LogInputError(f"{dst}: is the input file; write the recovered file elsewhere")
    try:
        f = open(src, "rb")
    except OSError as exc:
        raise LogInputError(f"{src}: cannot open ({exc.strerror})") from exc
    st = RecoverStats()
    with f:
        size = os.fstat(f.fileno()).st_size
        st.input_bytes = size
        head = f.read(_MAGIC_SIZE)
        f.seek(0)
        if len(head) < _MAGIC_SIZE or head[1:5] != b"MCAP":
            raise LogInputError(f"{src}: not an MCAP file (no MCAP magic at the start)")
        try:
            out = open(dst, "wb")
        except OSError as exc:
            raise LogInputError(f"{dst}: cannot create ({exc.strerror})") from exc
        with out:
            rw = _Rewriter(out, st)
            good = _MAGIC_SIZE
            data_end = False
            reader = StreamReader(f, skip_magic=False, validate_crcs=True, record_size_limit=size)
            while True:
                records = reader.records
                try:
                    for rec in records:
                        rw.add(rec)
                        good = f.tell()
                        if progress is not None:
                            progress(good, size)
                        if isinstance(rec, Footer):
                            st.complete_input = True
                        elif isinstance(rec, DataEnd):
                            data_end = True
                    break
                except InvalidMagic as exc:
                    if good == _MAGIC_SIZE and not st.records_kept:
                        raise LogInputError(f"{src}: not an MCAP file ({exc})") from exc
                    good = size if st.complete_input else good
                    break
                except Exception as exc:  # cut-off or corrupt record: truncation shows as EndOfFile, struct.error, zstd errors
                    if good >= size:  # the file ends exactly after a complete record: nothing lost in it
                        break
                    what, end = _describe_tail(f, good, size)
                    if data_end:  # only the summary section is damaged: every data record was read
                        rw._problem(f"at byte {good}: {what} in the summary section (rebuilt; no data lost)")
                        st.summary_bytes_dropped = size - good
                        good = size
                        break
                    if end is None:  # nothing complete after ``good``: the tail is lost
                        rw._problem(f"at byte {good}: {what} ({type(exc).__name__}: {exc})")
                        st.lost_records += 1
                        break
                    # a complete but corrupt record (a chunk failing its CRC): skip it, read on
                    rw._problem(f"at byte {good}: {what} skipped ({type(exc).__name__}: {exc})")
                    st.lost_records += 1
                    st.lost_bytes += end - good
                    good = end
                    f.seek(end)
                    reader = StreamReader(f, skip_magic=True, validate_crcs=True, record_size_limit=size)
            if st.complete_input:
                good = size
            st.good_bytes = good
            st.lost_bytes += size - good
            rw.finish()
    if progress is not None:
        progress(size, size)
    return st


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools recover",
        description="Rewrite an MCAP file whose writer was killed (no summary, no index: 'analyze' refuses it) as a "
        "valid indexed file. The input is read in file order with CRCs checked; every complete record (schemas, "
        "channels, messages, metadata, attachments) is kept. Lost: the bytes after the last complete record (what "
        "the writer had not flushed is not in the file at all), and any chunk that fails its CRC.",
        epilog="An existing FIXED.mcap is replaced only with --overwrite. Exit status: 0 nothing lost, 1 something lost "
        "(the output is still valid), 2 bad input.",
    )
    p.add_argument("crashed", metavar="CRASHED.mcap", help="the damaged (or any) MCAP file")
    p.add_argument("fixed", metavar="FIXED.mcap", help="the file to write")
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    add_overwrite(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if os.path.exists(args.fixed) and os.path.exists(args.crashed) and os.path.samefile(args.crashed, args.fixed):
        print(f"recover: error: {args.fixed}: is the input file; write the recovered file elsewhere", file=sys.stderr)
        return 2
    if (refused := refusal("FIXED.mcap", [args.fixed], args.overwrite)) is not None:
        print(f"recover: error: {refused}", file=sys.stderr)
        return 2
    prog = None if args.quiet else Progress("recover", unit="bytes")
    try:
        st = recover(args.crashed, args.fixed, progress=prog)
    except LogInputError as exc:
        if prog is not None:
            prog.close()
        print(f"recover: error: {exc}", file=sys.stderr)
        return 2
    if prog is not None:
        prog.close()
    if args.json:
        print(json.dumps(asdict(st) | {"lost_anything": st.lost_anything}))
    else:
        span = ""
        if st.first_log_time_ns is not None and st.last_log_time_ns is not None:
            span = f" spanning {(st.last_log_time_ns - st.first_log_time_ns) / 1e9:.3f} s"
        print(f"recover: kept {st.messages_kept} messages{span}, {st.channels_kept} channels, {st.schemas_kept} schemas, "
              f"{st.metadata_kept} metadata, {st.attachments_kept} attachments ({st.records_kept} records, "
              f"{st.good_bytes} of {st.input_bytes} bytes) -> {args.fixed}")
        state = "the input was complete" if st.complete_input else "the input was not finished (no complete summary)"
        print(f"recover: lost {st.lost_records} records, {st.lost_bytes} bytes; {state}")
        for p in st.problems or []:
            print(f"recover:   {p}")
    return 1 if st.lost_anything else 0


if __name__ == "__main__":
    sys.exit(main())
