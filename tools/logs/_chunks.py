"""A fast message walk over an indexed MCAP file: chunk by chunk from the summary's chunk index.

mcap's own reader builds a record object per message (about 130k messages/s here); analysis needs
only (channel, log time, publish time, bytes), which ``struct`` reads straight out of each
decompressed chunk several times faster. Chunk CRCs are checked (as ``validate_crcs=True`` does);
chunks holding none of the wanted channels are not even read. Files without chunks fall back to
mcap's reader.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from typing import IO

from mcap.records import Chunk
from mcap.stream_reader import CRCValidationError, get_chunk_data_stream
from mcap.summary import Summary

from tools.logs._progress import ProgressFn
from tools.logs.errors import ChunkError

__all__ = ["RawMessage", "ChunkError", "iter_raw_messages"]

RawMessage = tuple[int, int, int, bytes]
"""(channel id, log_time [ns], publish_time [ns], data)."""

_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    # lz4 and anything else: let mcap do it
    chunk = Chunk(compression=compression, data=data, message_end_time=0, message_start_time=0,
                  uncompressed_crc=0, uncompressed_size=size)
    stream, n = get_chunk_data_stream(chunk, validate_crc=False)
    return stream.read(n)


def _chunk_records(buf: bytes) -> bytes:
    """The decompressed records of one chunk record (``buf`` = opcode, length, body)."""
    op, _length = _REC.unpack_from(buf, 0)
    if op != _OP_CHUNK:
        raise ChunkError(f"chunk index points at opcode 0x{op:02x}, not a chunk")
    pos = _REC.size
    _start, _end, usize, ucrc = _CHUNK_HEAD.unpack_from(buf, pos)
    pos += _CHUNK_HEAD.size
    (clen,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    compression = buf[pos:pos + clen].decode()
    pos += clen
    (rlen,) = struct.unpack_from("<Q", buf, pos)
    pos += 8
    try:
        data = _decompress(compression, buf[pos:pos + rlen], usize)
    except Exception as exc:  # zstandard.ZstdError, lz4 errors: a damaged chunk either way
        raise ChunkError(f"chunk does not decompress ({type(exc).__name__}: {exc})") from exc
    if ucrc != 0:
        actual = zlib.crc32(data)
        if actual != ucrc:
            raise CRCValidationError(expected=ucrc, actual=actual, record=Chunk(
                compression=compression, data=b"", message_end_time=_end, message_start_time=_start,
                uncompressed_crc=ucrc, uncompressed_size=usize))
    return data


def iter_raw_messages(
    f: IO[bytes],
    summary: Summary,
    channel_ids: set[int] | None = None,
    progress: ProgressFn | None = None,
) -> Iterator[RawMessage]:
    """Every message on ``channel_ids`` (all when None) in file order, chunk CRCs checked.

    Parameters
    ----------
    f
        The open MCAP file (seekable).
    summary
        Its summary (from an indexed reader).
    channel_ids
        Channels wanted; chunks with none of them are skipped unread.
    progress
        Called with (messages seen, messages in the file's wanted channels).
    """
    st = summary.statistics
    total = 0
    if st is not None:
        total = sum(n for cid, n in st.channel_message_counts.items() if channel_ids is None or cid in channel_ids)
    unpack_rec = _REC.unpack_from
    unpack_msg = _MSG.unpack_from
    rec_size = _REC.size
    head = rec_size + _MSG.size
    n = 0
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if channel_ids is not None and ci.message_index_offsets and not (channel_ids & ci.message_index_offsets.keys()):
            continue
        f.seek(ci.chunk_start_offset)
        buf = f.read(ci.chunk_length)
        if len(buf) != ci.chunk_length:
            raise ChunkError(f"chunk at offset {ci.chunk_start_offset} is cut short")
        data = _chunk_records(buf)
        pos, end = 0, len(data)
        while pos < end:
            op, length = unpack_rec(data, pos)
            if op == _OP_MESSAGE:
                cid, _seq, log_time, pub = unpack_msg(data, pos + rec_size)
                if channel_ids is None or cid in channel_ids:
                    yield cid, log_time, pub, data[pos + head:pos + rec_size + length]
                    n += 1
                    if progress is not None and n % 8192 == 0:
                        progress(n, total)
            pos += rec_size + length
    if progress is not None:
        progress(n, total)
