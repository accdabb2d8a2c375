"""Reading the companion's MCAP files for the log tools: indexed, CRC-checked, in file order, with progress.

Every reader here validates chunk CRCs. A file without a summary (its writer was killed) or with a
corrupt chunk raises :class:`tools.logs.columns.DamagedFileError`, whose message names ``recover``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from typing import IO

from mcap.exceptions import InvalidMagic, McapError
from mcap.reader import McapReader, make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import CRCValidationError
from mcap.summary import Summary

from tools.logs._progress import ProgressFn
from tools.logs.errors import DamagedFileError, LogInputError

__all__ = [
    "IMPORT_METADATA",
    "MCAP_MAGIC",
    "LogInputError",
    "open_file",
    "recover_hint",
    "open_indexed",
    "check_indexed",
    "iter_messages",
    "read_metadata",
    "message_total",
]


MCAP_MAGIC = b"\x89MCAP0\r\n"
"""The 8 bytes every MCAP file starts (and ends) with."""

IMPORT_METADATA = "tools.tlog_import"
"""Metadata written by ``tools tlog import``: the file came from a tlog, not from the companion."""


def recover_hint(path: str) -> str:
    """The sentence that tells the user how to repair ``path``."""
    return f"run 'python -m tools recover {path} FIXED.mcap' and use FIXED.mcap"


def open_indexed(f: IO[bytes], path: str) -> tuple[McapReader, Summary]:
    """An indexed, CRC-validating reader on ``f`` and the file's summary.

    Raises
    ------
    LogInputError
        ``f`` is not an MCAP file.
    DamagedFileError
        The file has no summary or index (its writer did not finish).
    """
    start = f.tell()
    head = f.read(len(MCAP_MAGIC))
    f.seek(start)
    if head != MCAP_MAGIC:
        # checked here: mcap's reader meets a short file with EndOfFile or struct.error, not InvalidMagic
        what = f"{len(head)} bytes" if len(head) < len(MCAP_MAGIC) else f"starts with {head[:8].hex(' ')}"
        raise LogInputError(f"{path}: not an MCAP file ({what}; an MCAP file starts with {MCAP_MAGIC.hex(' ')})")
    try:
        reader = make_reader(f, validate_crcs=True)
    except InvalidMagic as exc:
        raise LogInputError(f"{path}: not an MCAP file ({exc})") from exc
    try:
        summary = reader.get_summary()
    except (McapError, EOFError, ValueError, OSError) as exc:
        raise DamagedFileError(f"{path}: not a complete MCAP file ({type(exc).__name__}: {exc}); {recover_hint(path)}") from exc
    except Exception as exc:  # truncated records surface as struct.error and the like
        raise DamagedFileError(f"{path}: not a complete MCAP file ({type(exc).__name__}: {exc}); {recover_hint(path)}") from exc
    if summary is None or (summary.statistics is not None and summary.statistics.message_count and not summary.chunk_indexes):
        raise DamagedFileError(f"{path}: no summary section (the writer did not finish); {recover_hint(path)}")
    return reader, summary


def open_file(path: str) -> IO[bytes]:
    """``path`` opened for reading, or a LogInputError saying why not (missing, a directory, no access)."""
    return _open(path)


def _open(path: str) -> IO[bytes]:
    if not os.path.exists(path):
        raise LogInputError(f"{path}: no such file")
    if os.path.isdir(path):
        raise LogInputError(f"{path}: is a directory, not an MCAP file")
    try:
        return open(path, "rb")
    except OSError as exc:
        raise LogInputError(f"{path}: cannot open ({exc.strerror})") from exc


def check_indexed(path: str) -> Summary:
    """The summary of ``path``, after checking it is a complete, indexed MCAP file (see :func:`open_indexed`)."""
    with _open(path) as f:
        return open_indexed(f, path)[1]


def message_total(summary: Summary, topics: Iterable[str] | None = None) -> int:
    """Messages in the file (on ``topics`` only, when given), from the summary's statistics."""
    st = summary.statistics
    if st is None:
        return 0
    if topics is None:
        return int(st.message_count)
    wanted = set(topics)
    return int(sum(n for cid, n in st.channel_message_counts.items()
                   if cid in summary.channels and summary.channels[cid].topic in wanted))


def iter_messages(
    path: str,
    topics: Iterable[str] | None = None,
    progress: ProgressFn | None = None,
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Every message of ``path`` (on ``topics`` only, when given) in file order, chunk CRCs checked.

    File order is the order the recorder wrote, which is not strictly log-time order; sort by
    ``log_time`` (stably) where order matters.

    Raises
    ------
    DamagedFileError
        No summary, or a chunk fails its CRC or cannot be decoded.
    """
    wanted = list(topics) if topics is not None else None
    with _open(path) as f:
        reader, summary = open_indexed(f, path)
        total = message_total(summary, wanted)
        n = 0
        try:
            for item in reader.iter_messages(topics=wanted, log_time_order=False):
                n += 1
                if progress is not None and n % 4096 == 0:
                    progress(n, total)
                yield item
        except CRCValidationError as exc:
            raise DamagedFileError(f"{path}: corrupt chunk ({exc}); {recover_hint(path)} (it keeps what is intact)") from exc
        except (McapError, EOFError) as exc:
            raise DamagedFileError(f"{path}: unreadable chunk ({type(exc).__name__}: {exc}); {recover_hint(path)}") from exc
        if progress is not None:
            progress(n, total)


def read_metadata(path: str) -> dict[str, dict[str, str]]:
    """The file's metadata records by name (a later record of the same name wins)."""
    with _open(path) as f:
        reader, _summary = open_indexed(f, path)
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}
