"""protocol.udp's endpoints do what pymavlink's mavudp does for the links (oracle: mavudp itself)."""

from __future__ import annotations

import select
import socket

# isort: off
import protocol.mavlink  # noqa: F401  (MAVLINK20 before mavutil)

# isort: on
from conftest import free_udp_port
from pymavlink import mavutil

from protocol.udp import UdpEndpoint


def _recv(ep, timeout=2.0):
    select.select([ep.fd], [], [], timeout)
    return ep.recv()


def test_udpin_and_udpout_talk_as_mavudp_does():
    for make_in, make_out in ((lambda p: UdpEndpoint("127.0.0.1", p, listen=True),
                               lambda p: UdpEndpoint("localhost", p, listen=False)),
                              (lambda p: mavutil.mavudp(f"127.0.0.1:{p}", input=True),
                               lambda p: mavutil.mavudp(f"localhost:{p}", input=False))):
        port = free_udp_port()
        server, client = make_in(port), make_out(port)
        try:
            assert server.recv() in (b"", "")  # nothing yet: empty, not an exception
            server.write(b"nobody heard yet")  # no peer: nothing sent, no error
            client.write(b"hello")
            assert _recv(server) == b"hello"
            server.write(b"back")  # to every peer heard from
            assert _recv(client) == b"back"
            client.write(b"again")
            assert _recv(server) == b"again"
        finally:
            server.close()
            client.close()


def test_udpout_to_a_closed_port_and_a_bad_host_swallows_the_error():
    port = free_udp_port()
    out = UdpEndpoint("127.0.0.1", port, listen=False)
    out.write(b"x")
    out.write(b"y")  # the ICMP refusal of the first shows up here or in recv: neither raises
    assert out.recv() == b""
    out.close()
    bad = UdpEndpoint("no-such-host.invalid", port, listen=False)
    bad.write(b"x")  # unresolvable: dropped, as mavudp drops it
    bad.close()


def test_udpin_on_a_port_in_use_raises_oserror():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        try:
            UdpEndpoint("127.0.0.1", s.getsockname()[1], listen=True)
        except OSError:
            pass
        else:  # SO_REUSEADDR lets a second UDP socket bind on some systems: then mavudp binds too
            mavutil.mavudp(f"127.0.0.1:{s.getsockname()[1]}", input=True).close()
    finally:
        s.close()
