"""Shared test fixtures: free loopback ports, the project's Python, subprocess helpers."""

from __future__ import annotations

import os
import socket
import sys

import pytest

os.environ.setdefault("MAVLINK20", "1")

PYTHON = sys.executable


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now (bind to 0, read, release)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udp_drops(port: int) -> int | None:
    """Datagrams the kernel dropped for the socket bound to 127.0.0.1:``port`` (its receive buffer
    was full), from /proc/net/udp; None where that table is not there (not Linux) or has no such
    socket. Read it while the socket is open: the count goes with the socket."""
    try:
        with open("/proc/net/udp", encoding="ascii") as f:
            rows = f.read().splitlines()[1:]
    except OSError:
        return None
    local = f"0100007F:{port:04X}"
    drops = [int(r.split()[-1]) for r in rows if r.split()[1] == local]
    return sum(drops) if drops else None


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()
