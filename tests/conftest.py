"""Shared test fixtures: free loopback ports, the project's Python, subprocess helpers."""

from __future__ import annotations

import os
import socket
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

PYTHON = sys.executable


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now (bind to 0, read, release)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udp_socket_state(port: int) -> tuple[int, int] | None:
    """The socket bound to 127.0.0.1:``port``, from /proc/net/udp: the bytes waiting in its receive
    queue (not read by its process yet) and the datagrams the kernel dropped because that queue was
    full. None where that table is not there (not Linux) or has no such socket. Read it while the
    socket is open: the counts go with the socket."""
    try:
        with open("/proc/net/udp", encoding="ascii") as f:
            rows = [r.split() for r in f.read().splitlines()[1:]]
    except OSError:
        return None
    local = f"0100007F:{port:04X}"
    mine = [r for r in rows if r[1] == local]
    if not mine:
        return None
    return sum(int(r[4].split(":")[1], 16) for r in mine), sum(int(r[-1]) for r in mine)


def udp_drops(port: int) -> int | None:
    """Datagrams the kernel dropped for the socket bound to 127.0.0.1:``port`` (see
    :func:`udp_socket_state`), None where that cannot be read."""
    state = udp_socket_state(port)
    return None if state is None else state[1]


def wait_udp_drained(port: int, timeout_s: float) -> bool:
    """Wait until the process bound to 127.0.0.1:``port`` has read every datagram waiting for it
    (a loaded machine may leave a flood queued for seconds); False on timeout. True at once where
    the queue cannot be read."""
    deadline = time.monotonic() + timeout_s
    while True:
        state = udp_socket_state(port)
        if state is None or state[0] == 0:
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()
