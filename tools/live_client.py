"""A Foxglove WebSocket protocol client, written from the protocol's specification: the viewer side of
``companion --live`` for the tests and ``python -m tools bench --only live``.

Deliberately not foxglove-sdk (the server): it speaks the protocol with the ``websockets`` library
(optional extra ``live``), as the Foxglove app does: the subprotocol ``foxglove.sdk.v1`` in the
handshake, the JSON ``serverInfo`` and ``advertise`` messages, a JSON ``subscribe``, and binary
Message Data frames (opcode 0x01, uint32 subscription id, uint64 log time [ns], the message bytes;
little-endian).

:class:`StalledClient` is the viewer that stops reading: it does the same handshake and subscribe
on a raw socket with a small receive buffer, then reads nothing more until it is closed (the
handshake is written by hand because a WebSocket library would keep reading on its behalf).
"""

from __future__ import annotations

import base64
import json
import os
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import connect  # optional extra 'live' (and the tests')

SUBPROTOCOL = "foxglove.sdk.v1"
_MESSAGE_DATA = 0x01
_HEAD = struct.Struct("<BIQ")
_UNKNOWN_CHANNEL = re.compile(r"Unknown channel ID: (\d+)")


@dataclass
class Received:
    topic: str
    log_time_ns: int
    data: bytes
    received_ns: int  # this client's wall clock when the frame arrived


@dataclass
class FoxgloveClient:
    """Connect, read the advertisement, subscribe to ``topics`` (all advertised if None), collect in a thread."""

    url: str
    topics: list[str] | None = None
    connect_timeout_s: float = 10.0
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # channel id -> advertisement
    messages: list[Received] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    resubscribed: dict[int, int] = field(default_factory=dict)  # channel id -> subscriptions repeated
    error: str | None = None

    def __post_init__(self) -> None:
        self._subs: dict[int, int] = {}  # subscription id -> channel id
        self._next_sid = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        # entered as a context manager (websockets >= 17 warns otherwise); closed in close()
        self._ws = connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=self.connect_timeout_s,  # type: ignore[list-item]
                           max_size=None).__enter__()
        assert self._ws.subprotocol == SUBPROTOCOL, self._ws.subprotocol
        self.server_info = json.loads(self._ws.recv(timeout=self.connect_timeout_s))
        assert self.server_info.get("op") == "serverInfo", self.server_info
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # -- reading --------------------------------------------------------------------------------
    def _on_text(self, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        if op == "advertise":
            new = []
            with self._lock:
                for ch in msg["channels"]:
                    self.channels[ch["id"]] = ch
                    if self.topics is None or ch["topic"] in self.topics:
                        new.append(ch["id"])
            self._subscribe(new)
        elif op == "unadvertise":
            with self._lock:
                for cid in msg["channelIds"]:
                    self.channels.pop(cid, None)
        elif op == "status":
            self.statuses.append(msg)
            m = _UNKNOWN_CHANNEL.match(str(msg.get("message", "")))
            if m is not None:
                self._resubscribe(int(m.group(1)))

    def _subscribe(self, channel_ids: list[int]) -> None:
        if not channel_ids:
            return
        subs = []
        with self._lock:
            for cid in channel_ids:
                self._next_sid += 1
                sid = self._next_sid
                self._subs[sid] = cid
                subs.append({"id": sid, "channelId": cid})
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _resubscribe(self, channel_id: int) -> None:
        """Subscribe again to a channel the server advertised and then called unknown.

        foxglove-sdk (0.30) sends a channel's advertisement before it enters the channel in the
        client's table, so a subscription that arrives within that window is refused; the channel
        is there moments later.
        """
        with self._lock:
            if channel_id not in self.channels or self.resubscribed.get(channel_id, 0) >= 5:
                return
            self.resubscribed[channel_id] = self.resubscribed.get(channel_id, 0) + 1
            for sid in [s for s, c in self._subs.items() if c == channel_id]:
                del self._subs[sid]
        time.sleep(0.05)
        self._subscribe([channel_id])

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    frame = self._ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                now = time.time_ns()
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                    continue
                if frame[0] != _MESSAGE_DATA:
                    continue
                _op, sid, log_time = _HEAD.unpack_from(frame, 0)
                with self._lock:
                    cid = self._subs.get(sid)
                    ch = self.channels.get(cid) if cid is not None else None
                if ch is not None:
                    self.messages.append(Received(ch["topic"], log_time, bytes(frame[_HEAD.size:]), now))
        except Exception as exc:  # noqa: BLE001 - a closed connection ends the reader; the test reads .error
            if not self._stop.is_set():
                self.error = f"{type(exc).__name__}: {exc}"

    # -- results ----------------------------------------------------------------------------------
    def advertised(self) -> dict[str, dict[str, Any]]:
        """topic -> its advertisement (encoding, schemaName, schemaEncoding, schema)."""
        with self._lock:
            return {ch["topic"]: ch for ch in self.channels.values()}

    def schema(self, topic: str) -> dict[str, Any]:
        """The advertised JSON schema of ``topic``."""
        ch = self.advertised()[topic]
        text = ch["schema"]
        if ch.get("schemaEncoding") not in (None, "jsonschema"):
            raise ValueError(f"{topic}: schema encoding {ch.get('schemaEncoding')!r}")
        try:
            return json.loads(text)
        except ValueError:  # some servers send schemas base64-encoded
            return json.loads(base64.b64decode(text))

    def wait_for(self, topic: str, n: int = 1, timeout_s: float = 20.0) -> bool:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if sum(1 for m in list(self.messages) if m.topic == topic) >= n:
                return True
            time.sleep(0.05)
        return False

    def of(self, topic: str) -> list[Received]:
        return [m for m in list(self.messages) if m.topic == topic]

    def close(self) -> None:
        self._stop.set()
        try:
            self._ws.close()
        except Exception:  # noqa: BLE001
            pass
        self._thread.join(5)

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StalledClient:
    """A viewer that subscribes to ``topics`` and then stops reading (its socket stays open).

    The receive buffer is made small, so what the server sends piles up on its side.
    """

    def __init__(self, host: str, port: int, topics: list[str], timeout_s: float = 10.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        self.sock.settimeout(timeout_s)
        self.sock.connect((host, port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n").encode())
        self._buf = b""
        while b"\r\n\r\n" not in self._buf:
            self._buf += self._recv()
        head, self._buf = self._buf.split(b"\r\n\r\n", 1)
        assert head.startswith(b"HTTP/1.1 101"), head
        found: dict[str, int] = {}
        t_end = time.monotonic() + timeout_s
        while len(found) < len(topics) and time.monotonic() < t_end:  # advertisements may come in several messages
            opcode, payload = self._frame()
            if opcode == 1:
                msg = json.loads(payload)
                if msg.get("op") == "advertise":
                    found.update({c["topic"]: c["id"] for c in msg["channels"] if c["topic"] in topics})
        channels = list(found.values())
        time.sleep(0.2)  # past foxglove-sdk's window between advertising a channel and knowing it (see _resubscribe)
        self._send_text(json.dumps({"op": "subscribe",
                                    "subscriptions": [{"id": i + 1, "channelId": c} for i, c in enumerate(channels)]}))
        self.subscribed = len(channels)

    def _recv(self) -> bytes:
        chunk = self.sock.recv(65536)
        if not chunk:
            raise ConnectionError("server closed the connection")
        return chunk

    def _frame(self) -> tuple[int, bytes]:
        while len(self._buf) < 2:
            self._buf += self._recv()
        b0, b1 = self._buf[0], self._buf[1]
        n, pos = b1 & 0x7F, 2
        if n == 126:
            while len(self._buf) < 4:
                self._buf += self._recv()
            (n,), pos = struct.unpack_from(">H", self._buf, 2), 4
        elif n == 127:
            while len(self._buf) < 10:
                self._buf += self._recv()
            (n,), pos = struct.unpack_from(">Q", self._buf, 2), 10
        while len(self._buf) < pos + n:
            self._buf += self._recv()
        payload, self._buf = self._buf[pos:pos + n], self._buf[pos + n:]
        return b0 & 0x0F, payload

    def _send_text(self, text: str) -> None:
        data = text.encode()
        mask = os.urandom(4)
        n = len(data)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def close(self) -> None:
        self.sock.close()
