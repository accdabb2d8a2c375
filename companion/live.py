"""The live view: a recording's messages served over the Foxglove WebSocket protocol as they are written.

:class:`LiveServer` is a second consumer of what a recording holds: the one writer of flight
recordings (:class:`companion.mcap_file.RecordingFile`) hands it every channel as it registers it
and every message as it writes it, with the same topic, message encoding, schema and bytes, so the
Foxglove app sees live what it would see in the file (``mavlink/rx/*``, ``mavlink/tx/*``,
``mavlink/raw/*``, ``companion/control``, ``companion/events``, ...), stamped with the same log time.
``tools replay FLIGHT.mcap --live PORT`` feeds one from a file at the flight's own pace.

It runs where the recording is written, in the recorder's writer process, never in the control loop's:
the server is foxglove-sdk's (a Rust server on its own threads); ``log`` hands a message over and
returns (a few microseconds). Each client has a bounded queue (``backlog`` messages); when a slow or
stalled client lets it fill, the oldest message is dropped, so a viewer costs the writer nothing more
and the loop nothing at all. foxglove-sdk does not say how many it dropped: :attr:`stats` counts the
messages offered to clients and the times a client's queue overflowed, from the SDK's own log.

foxglove-sdk is an optional extra (``pip install 'rollpilot[live]'``), imported only when a server
starts: the flight process never imports it, and a run without ``--live`` does not either.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import asdict, dataclass
from typing import Any, cast

from protocol.errors import ConfigError

__all__ = ["DEFAULT_BACKLOG", "LiveServer", "LiveStats", "parse_live_address"]

DEFAULT_BACKLOG = 1024
"""Messages queued per client before the oldest is dropped (foxglove-sdk's default): about 2 s of a
50 Hz flight's topics."""

_SDK_LOGGER = "foxglove"
_OVERFLOW_LOGGER = "foxglove.websocket.connected_client.send_lossy"


def parse_live_address(text: str, option: str = "--live") -> tuple[str, int]:
    """``[HOST:]PORT`` as (host, port); the host defaults to 127.0.0.1 (this machine only).

    Port 0 picks a free port (the server reports the one it bound). Raises ConfigError naming
    ``option`` for anything else.
    """
    host, sep, port_s = text.rpartition(":")
    if not sep:
        host = "127.0.0.1"
    host = host.strip("[]")  # [::1]:8765
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError(option, f"expected [HOST:]PORT, e.g. 8765 or 0.0.0.0:8765, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ConfigError(option, f"port must be within 0..65535, got {port}")
    if sep and not host:
        raise ConfigError(option, f"empty host in {text!r} (leave out the ':' for 127.0.0.1)")
    return host, port


@dataclass
class LiveStats:
    """What the live server did (reported in the writer's closing figures)."""

    host: str = ""
    port: int = 0
    channels: int = 0
    logged: int = 0  # messages handed to the server (every recorded message)
    offered: int = 0  # messages handed over while at least one client subscribed to their channel
    clients: int = 0  # clients that subscribed to anything
    max_clients: int = 0  # most subscribed at once
    subscriptions: int = 0
    overflows: int = 0  # a client's queue filled: from then its oldest messages are dropped
    send_errors: int = 0  # messages not sent to a client that had gone away
    warnings: int = 0
    last_warning: str | None = None


class _Listener:
    """foxglove-sdk's server callbacks (called on its threads): who subscribed to what."""

    def __init__(self, stats: LiveStats, lock: threading.Lock) -> None:
        self._stats = stats
        self._lock = lock
        self._seen: set[int] = set()
        self._subs: dict[int, int] = {}  # client id -> channels subscribed now

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            if client.id not in self._seen:
                self._seen.add(client.id)
                self._stats.clients += 1
            self._subs[client.id] = self._subs.get(client.id, 0) + 1
            self._stats.subscriptions += 1
            self._stats.max_clients = max(self._stats.max_clients, sum(1 for n in self._subs.values() if n > 0))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._subs[client.id] = max(0, self._subs.get(client.id, 0) - 1)


class _SdkLog(logging.Handler):
    """foxglove-sdk's log (its Rust side logs through Python's ``logging``): counted, not printed.

    It logs one notice each time a client's queue fills (from then it drops that client's oldest
    messages) and one error per message it fails to send to a client that went away; printed,
    those would flood the flight's stderr.
    """

    def __init__(self, stats: LiveStats) -> None:
        super().__init__(logging.INFO)
        self._stats = stats

    def emit(self, record: logging.LogRecord) -> None:
        st = self._stats
        if record.name == _OVERFLOW_LOGGER:
            st.overflows += 1
        elif record.levelno >= logging.ERROR and record.getMessage().startswith("Error sending"):
            st.send_errors += 1
        elif record.levelno >= logging.WARNING:
            st.warnings += 1
            st.last_warning = record.getMessage()[:200]


class LiveServer:
    """A Foxglove WebSocket server (subprotocol ``foxglove.sdk.v1``) of a recording's channels.

    Parameters
    ----------
    host, port
        Where to listen (port 0: any free port, see :attr:`port`). Bind 127.0.0.1 unless the viewer
        is on another machine: the protocol has no authentication.
    name
        The server's name, shown by the Foxglove app.
    backlog
        Messages queued per client before the oldest is dropped.
    clock
        Advertise the ``time`` capability: :meth:`time` sets the clients' clock (a replay does,
        so the viewer's time is the flight's; live, the messages' log times are the clock).

    Raises
    ------
    ConfigError
        foxglove-sdk is not installed, or the address cannot be bound (named ``option``).
    """

    def __init__(self, host: str, port: int, *, name: str = "rollpilot", backlog: int = DEFAULT_BACKLOG,
                 clock: bool = False, option: str = "--live") -> None:
        try:
            # optional extra 'live': imported only when a live server starts
            import foxglove
        except ImportError:
            raise ConfigError(option, "needs foxglove-sdk: pip install 'rollpilot[live]' (or pip install foxglove-sdk)") from None
        self._fg = foxglove
        self.stats = LiveStats(host=host)
        self._lock = threading.Lock()
        self._log = _SdkLog(self.stats)
        logger = logging.getLogger(_SDK_LOGGER)
        logger.addHandler(self._log)
        logger.setLevel(logging.INFO)
        logger.propagate = False  # counted here, not printed into the flight's stderr
        # the SDK's Rust log records reach Python's logging only once enabled (the first call wins)
        foxglove.set_log_level("INFO")
        self._ctx = foxglove.Context()
        self._channels: dict[str, Any] = {}  # topic -> foxglove channel
        self._offered_ids: set[int] = set()
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._ctx, message_backlog_size=backlog,
                server_listener=cast(Any, _Listener(self.stats, self._lock)),  # the SDK's ServerListener protocol
                capabilities=[foxglove.Capability.Time] if clock else None,
            )
        except Exception as exc:  # foxglove raises its own error types for a port in use
            logger.removeHandler(self._log)
            raise ConfigError(option, f"cannot serve on {host}:{port}: {exc}") from None
        self.stats.port = int(self._server.port)
        self._closed = False

    @property
    def port(self) -> int:
        return self.stats.port

    @property
    def url(self) -> str:
        host = f"[{self.stats.host}]" if ":" in self.stats.host else self.stats.host
        return f"ws://{host}:{self.stats.port}"

    def channel(self, topic: str, message_encoding: str, schema_name: str = "", schema_encoding: str = "",
                schema_data: bytes = b"") -> None:
        """Advertise ``topic`` (once; later calls for the same topic are ignored)."""
        if topic in self._channels or self._closed:
            return
        fg = self._fg
        schema = fg.Schema(name=schema_name, encoding=schema_encoding, data=schema_data)
        self._channels[topic] = fg.Channel(topic, message_encoding=message_encoding, schema=schema, context=self._ctx)
        self.stats.channels += 1

    def log(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Serve one message of an advertised ``topic``: handed to each subscribed client's queue, never waited for."""
        ch = self._channels.get(topic)
        if ch is None or self._closed:
            return
        self.stats.logged += 1
        base = ch.base
        if base.has_sinks():
            self.stats.offered += 1
            base.log(data, log_time_ns)

    def time(self, log_time_ns: int) -> None:
        """Tell clients the current time (a replay's clock)."""
        if not self._closed:
            self._server.broadcast_time(log_time_ns)

    def summary(self) -> dict[str, Any]:
        with self._lock:
            return asdict(self.stats)

    def close(self) -> None:
        """Stop serving (clients are disconnected)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._server.stop()
        finally:
            logging.getLogger(_SDK_LOGGER).removeHandler(self._log)

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
