"""The UDP endpoints of ``udpin:`` and ``udpout:`` links, as pymavlink's ``mavutil.mavudp`` opens them.

The links frame and parse with :mod:`protocol.codec` and use a connection only for its socket, so
these two, the flight's links, do without ``mavutil``, whose import costs each flight process about
35 ms of CPU (it imports ``ssl`` and a MAVLink 1 dialect at import). What ``mavudp`` does and the
links rely on is kept: a non-blocking socket (``port``, ``fd``); ``udpin`` binds with
``SO_REUSEADDR`` and answers every peer it has heard from (``mavlink_connection``'s default: no
client timeout); ``udpout`` sends to its address, resolved once; ``recv`` returns one datagram, or
empty when there is none (or the peer's port is closed); ``write`` swallows socket errors.
"""

from __future__ import annotations

import errno
import socket

__all__ = ["UdpEndpoint", "UDP_MAX_PACKET_LEN"]

UDP_MAX_PACKET_LEN = 65535
_NOTHING = (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED)


class UdpEndpoint:
    """One UDP socket: bound to ``host:port`` (``listen``, udpin) or sending to it (udpout)."""

    def __init__(self, host: str, port: int, *, listen: bool) -> None:
        self.port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp_server = listen
        self.clients: set[tuple[str, int]] = set()
        self.destination_addr = (host, int(port))
        self._resolved: str | None = None
        try:
            if listen:
                self.port.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.port.bind((host, int(port)))
            self.port.setblocking(False)
        except BaseException:
            self.port.close()
            raise
        self.fd = self.port.fileno()

    def recv(self, n: int | None = None) -> bytes:
        try:
            data, addr = self.port.recvfrom(UDP_MAX_PACKET_LEN)
        except OSError as exc:
            if exc.errno in _NOTHING:
                return b""
            raise
        if self.udp_server:
            self.clients.add(addr)
        return data

    def write(self, buf: bytes) -> None:
        try:
            if self.udp_server:
                for addr in self.clients:
                    self.port.sendto(buf, addr)
            else:
                host = self.destination_addr[0]
                if host != self._resolved:  # a host name resolved once, not per datagram
                    self.destination_addr = (socket.gethostbyname(host), self.destination_addr[1])
                    self._resolved = self.destination_addr[0]
                self.port.sendto(buf, self.destination_addr)
        except OSError:
            pass

    def close(self) -> None:
        self.port.close()
