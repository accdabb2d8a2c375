"""MCAP topic names, encodings and metadata keys shared by the recorder and the log tools."""

__all__ = [
    "RX_PREFIX",
    "TX_PREFIX",
    "RAW_RX",
    "RAW_TX",
    "REJECTED_RX",
    "CONTROL",
    "EVENTS",
    "LINK_STATS",
    "JSON_ENCODING",
    "JSONSCHEMA_ENCODING",
    "MAVLINK_ENCODING",
    "CONFIG_METADATA",
    "CONTROLLER_METADATA",
    "rx_topic",
    "tx_topic",
]

RX_PREFIX = "mavlink/rx/"
TX_PREFIX = "mavlink/tx/"
RAW_RX = "mavlink/raw/rx"
RAW_TX = "mavlink/raw/tx"
REJECTED_RX = "mavlink/rejected/rx"  # input that was not a valid frame: bytes (hex) and the reason
CONTROL = "companion/control"
EVENTS = "companion/events"
LINK_STATS = "companion/link_stats"

JSON_ENCODING = "json"
JSONSCHEMA_ENCODING = "jsonschema"
MAVLINK_ENCODING = "mavlink"  # message encoding of raw frames (bytes exactly as on the wire)

CONFIG_METADATA = "companion.config"
CONTROLLER_METADATA = "companion.controller"


def rx_topic(name: str) -> str:
    return RX_PREFIX + name


def tx_topic(name: str) -> str:
    return TX_PREFIX + name
