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


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()
