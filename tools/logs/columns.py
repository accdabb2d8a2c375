"""MCAP -> numpy columns per topic (logs are data: analysis and plotting sit on top of this)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mcap.exceptions import McapError

from protocol import topics
from tools.logs._chunks import iter_raw_messages
from tools.logs._mcapio import open_file, open_indexed
from tools.logs.errors import ChunkError, DamagedFileError

__all__ = ["Topic", "Flight", "read_flight", "read_columns", "DamagedFileError", "flatten"]


@dataclass
class Topic:
    """One topic's messages as columns: ``log_time_ns``, ``publish_time_ns`` and one per JSON field."""

    name: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    columns: dict[str, np.ndarray]
    raw: list[bytes] = field(default_factory=list)  # kept for raw (non-JSON) topics only

    def __len__(self) -> int:
        return int(self.log_time_ns.size)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]


@dataclass
class Flight:
    path: str
    topics: dict[str, Topic]
    metadata: dict[str, dict[str, str]]

    def topic(self, name: str) -> Topic | None:
        return self.topics.get(name)

    @property
    def config(self) -> dict[str, Any]:
        meta = self.metadata.get(topics.CONFIG_METADATA, {})
        return json.loads(meta["config"]) if "config" in meta else {}

    @property
    def controller(self) -> dict[str, Any]:
        meta = self.metadata.get(topics.CONTROLLER_METADATA, {})
        return json.loads(meta["describe"]) if "describe" in meta else {}


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts to dotted keys (``terms.p``); lists stay values."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = prefix + k if type(k) is str else f"{prefix}{k}"  # the common case without formatting
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


_NONE = type(None)
_NUMBER_TYPES = frozenset({int, float, bool, _NONE})


def _column(values: list[Any]) -> np.ndarray:
    types = set(map(type, values))  # one C-level pass decides the column's kind
    if types <= {_NONE}:  # a field that is always null (e.g. no augmented output): NaN
        return np.full(len(values), np.nan)
    if types <= {bool, _NONE}:
        if _NONE in types:
            return np.array([bool(v) if v is not None else False for v in values])
        return np.array(values, dtype=bool)
    if types <= _NUMBER_TYPES:
        if _NONE in types:
            return np.array([np.nan if v is None else float(v) for v in values], dtype=float)
        try:
            return np.array(values, dtype=float)
        except OverflowError:  # an integer beyond float range: as float() rounds it
            return np.array([float(v) for v in values], dtype=float)
    return np.array(values, dtype=object)


def _build(name: str, rows: list[dict[str, Any]], lt: list[int], pt: list[int], raw: list[bytes]) -> Topic:
    keys: list[str] = []
    seen: set[str] = set()
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                keys.append(k)
    cols = {k: _column([r.get(k) for r in rows]) for k in keys}
    return Topic(name, np.array(lt, dtype=np.int64), np.array(pt, dtype=np.int64), cols, raw)


def read_flight(path: str, topic_filter: Iterable[str] | None = None) -> Flight:
    """Read a (complete, indexed) MCAP flight into columns.

    Raises
    ------
    LogInputError
        Missing, a directory, or not an MCAP file.
    DamagedFileError
        The file has no summary (its writer was killed): recover it first.
    """
    wanted = set(topic_filter) if topic_filter is not None else None
    rows: dict[str, list[dict[str, Any]]] = {}
    lts: dict[str, list[int]] = {}
    pts: dict[str, list[int]] = {}
    raws: dict[str, list[bytes]] = {}
    with open_file(path) as f:
        reader, _summary = open_indexed(f, path)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        try:
            items = list(reader.iter_messages(topics=list(wanted) if wanted else None))
        except (McapError, EOFError, ValueError) as exc:  # CRCValidationError is a ValueError
            raise DamagedFileError(f"{path}: damaged chunk ({exc}); run 'python -m tools recover {path} FIXED.mcap'") from exc
        for _schema, channel, message in items:
            t = channel.topic
            lts.setdefault(t, []).append(message.log_time)
            pts.setdefault(t, []).append(message.publish_time)
            if channel.message_encoding == topics.JSON_ENCODING:
                rows.setdefault(t, []).append(flatten(json.loads(message.data)))
            else:
                rows.setdefault(t, []).append({"length": len(message.data)})
                raws.setdefault(t, []).append(bytes(message.data))
    return Flight(path, {t: _build(t, rows[t], lts[t], pts[t], raws.get(t, [])) for t in rows}, metadata)


def _wants(decode: Iterable[str] | None) -> Callable[[str], bool]:
    if decode is None:
        return lambda _topic: True
    names = set(decode)
    prefixes = tuple(n for n in names if n.endswith("/"))
    return lambda topic: topic in names or (bool(prefixes) and topic.startswith(prefixes))


def read_columns(
    path: str,
    decode: Iterable[str] | None = None,
    *,
    topic_filter: Iterable[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Flight:
    """Read an indexed MCAP flight into columns, decoding JSON only where asked; CRCs checked.

    Faster than :func:`read_flight` on big files: messages are read straight out of the chunks,
    and JSON is parsed only for the topics in ``decode``. Every topic read keeps its
    ``log_time_ns`` and ``publish_time_ns`` (so counts and rates need no decoding); raw topics keep
    their bytes in ``Topic.raw`` and a ``length`` column, as in :func:`read_flight`. Rows of each
    topic are in log-time order (stable: file order among equal times).

    Parameters
    ----------
    path
        The MCAP file.
    decode
        Topics whose JSON fields become columns; a name ending in ``/`` is a prefix
        (``"mavlink/rx/"``). None decodes every JSON topic.
    topic_filter
        Read only these topics (default: all).
    progress
        Called with (messages read, messages to read).

    Raises
    ------
    DamagedFileError
        No summary (the writer was killed), or a chunk fails its CRC or does not decompress.
    """
    want_decode = _wants(decode)
    wanted = set(topic_filter) if topic_filter is not None else None
    with open_file(path) as f:
        reader, summary = open_indexed(f, path)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        channels = {cid: ch for cid, ch in summary.channels.items() if wanted is None or ch.topic in wanted}
        per: dict[int, tuple[list[int], list[int], list[bytes]]] = {cid: ([], [], []) for cid in channels}
        try:
            if summary.chunk_indexes:
                for cid, lt, pt, data in iter_raw_messages(f, summary, set(channels), progress):
                    slot = per[cid]
                    slot[0].append(lt)
                    slot[1].append(pt)
                    slot[2].append(data)
            else:  # an unchunked file: mcap's reader walks it
                for _schema, channel, message in reader.iter_messages(log_time_order=False):
                    if channel.id in per:
                        slot = per[channel.id]
                        slot[0].append(message.log_time)
                        slot[1].append(message.publish_time)
                        slot[2].append(bytes(message.data))
        except (ChunkError, McapError, EOFError, ValueError) as exc:  # CRCValidationError is a ValueError
            raise DamagedFileError(f"{path}: damaged chunk ({exc}); run 'python -m tools recover {path} FIXED.mcap'") from exc
    out: dict[str, Topic] = {}
    for cid, (lts, pts, datas) in per.items():
        if not lts:
            continue
        ch = channels[cid]
        log_ns = np.array(lts, dtype=np.int64)
        pub_ns = np.array(pts, dtype=np.int64)
        order = np.argsort(log_ns, kind="stable")
        if not np.all(order[1:] > order[:-1]):
            log_ns, pub_ns = log_ns[order], pub_ns[order]
            datas = [datas[i] for i in order]
        if ch.message_encoding == topics.JSON_ENCODING:
            if want_decode(ch.topic):
                rows = [flatten(json.loads(b)) for b in datas]
                t = _build(ch.topic, rows, [], [], [])
                out[ch.topic] = Topic(ch.topic, log_ns, pub_ns, t.columns, [])
            else:
                out[ch.topic] = Topic(ch.topic, log_ns, pub_ns, {}, [])
        else:
            out[ch.topic] = Topic(ch.topic, log_ns, pub_ns, {"length": np.array([len(b) for b in datas], dtype=float)}, list(datas))
    return Flight(path, out, metadata)
