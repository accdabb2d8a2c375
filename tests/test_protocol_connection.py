"""protocol.connection: one parser for connection strings and --baud, and the serial load figures."""

from __future__ import annotations

import pytest

from protocol.connection import (
    DEFAULT_BAUD,
    Scheme,
    frame_bytes,
    parse_connection,
    serial_load,
)
from protocol.errors import ConfigError
from protocol.mavlink import dialect


@pytest.mark.parametrize(
    ("text", "baud", "scheme", "where", "rate"),
    [
        ("udpin:0.0.0.0:14550", None, Scheme.UDPIN, "udpin:0.0.0.0:14550", 0),
        ("udpout:127.0.0.1:14551", None, Scheme.UDPOUT, "udpout:127.0.0.1:14551", 0),
        ("tcp:localhost:5760", 921600, Scheme.TCP, "tcp:localhost:5760", 0),
        ("/dev/ttyACM0", None, Scheme.SERIAL, "/dev/ttyACM0", DEFAULT_BAUD),
        ("/dev/ttyACM0,921600", None, Scheme.SERIAL, "/dev/ttyACM0", 921600),
        ("/dev/ttyAMA0", 921600, Scheme.SERIAL, "/dev/ttyAMA0", 921600),
        (
            "/dev/serial/by-id/usb-ArduPilot_Pixhawk6X_210028-if00,115200",
            None,
            Scheme.SERIAL,
            "/dev/serial/by-id/usb-ArduPilot_Pixhawk6X_210028-if00",
            115200,
        ),
        ("/srv/links/autopilot", None, Scheme.SERIAL, "/srv/links/autopilot", DEFAULT_BAUD),
        ("relative/pty", 57600, Scheme.SERIAL, "relative/pty", 57600),
        ("COM7,57600", None, Scheme.SERIAL, "COM7", 57600),
        ("/dev/ttyUSB0,115200", 115200, Scheme.SERIAL, "/dev/ttyUSB0", 115200),
    ],
)
def test_parse(text: str, baud: int | None, scheme: Scheme, where: str, rate: int) -> None:
    c = parse_connection(text, baud=baud)
    assert c.scheme is scheme
    assert c.pymavlink() == where
    assert c.baud == rate
    assert c.serial == (scheme is Scheme.SERIAL)


def test_properties() -> None:
    assert parse_connection("udpin:127.0.0.1:1").listens
    assert parse_connection("udpin:127.0.0.1:1").datagram
    assert not parse_connection("tcp:127.0.0.1:1").datagram
    assert parse_connection("/dev/x").stream
    assert parse_connection("/dev/x,9600").describe() == "/dev/x at 9600 baud"


@pytest.mark.parametrize(
    ("text", "baud", "option", "words"),
    [
        ("", None, "--connect", "empty"),
        ("udpin:127.0.0.1", None, "--connect", "HOST:PORT"),
        ("udpin:127.0.0.1:x", None, "--connect", "not a number"),
        ("udpin:127.0.0.1:70000", None, "--connect", "outside 1-65535"),
        ("udp://:14540", None, "--connect", "URL"),
        ("udpn:127.0.0.1:14550", None, "--connect", "unknown scheme"),
        ("udp-in:127.0.0.1:1", None, "--connect", "unknown scheme"),  # not a device to wait for
        ("/dev/ttyACM0,57600", 115200, "--baud", "disagrees"),
        ("/dev/ttyACM0", 10, "--baud", "outside"),
        (",57600", None, "--connect", "no device"),
        (" /dev/ttyACM0", None, "--connect", "blanks"),
    ],
)
def test_bad_strings_name_the_option(text: str, baud: int | None, option: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_connection(text, baud=baud)
    assert info.value.option == option
    assert words in str(info.value)


def test_frame_bytes_against_the_message_definitions() -> None:
    # MAVLink 2: 10-byte header + payload + 2-byte CRC; ATTITUDE's payload is 7 x 4 bytes
    assert frame_bytes(dialect.MAVLINK_MSG_ID_ATTITUDE) == 12 + 28
    assert frame_bytes(dialect.MAVLINK_MSG_ID_HEARTBEAT) == 12 + 9
    assert frame_bytes(dialect.MAVLINK_MSG_ID_ATTITUDE, signed=True) == 12 + 28 + 13
    # RC_CHANNELS_OVERRIDE: 18 uint16 channels + 2 target bytes (with the extension fields)
    assert frame_bytes(dialect.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE) == 12 + 38


def test_serial_load() -> None:
    att = dialect.MAVLINK_MSG_ID_ATTITUDE
    load = serial_load(57600, {att: 50.0})
    assert load.capacity_bytes_s == 5760.0  # 8N1: 10 bits per byte
    assert load.needed_bytes_s == 50 * 40
    assert load.fits()
    assert not serial_load(9600, {att: 50.0}).fits()  # 2000 of 960 B/s
    assert serial_load(921600, [(att, 400.0)]).fraction == pytest.approx(400 * 40 / 92160)
