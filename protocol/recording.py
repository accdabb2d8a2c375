"""The recording layout: what an MCAP flight holds, in one place (pure: no I/O, no mcap import).

Every writer of a flight (the companion's writer process, ``tools tlog import``) goes through
:class:`companion.mcap_file.RecordingFile`, which takes from here:

- the topics (:mod:`protocol.topics`) of a frame by direction: raw bytes on ``mavlink/raw/<dir>``,
  the decoded message as JSON on ``mavlink/<dir>/<NAME>`` (:func:`raw_topic`, :func:`message_topic`);
- the schema of every topic (:func:`message_schema`, :func:`json_topic_schema`): jsonschema
  documents named ``mavlink.<NAME>``, ``companion.control``, ``companion.event``, ``mavlink.rejected``;
- the one redaction rule (:func:`never_recorded`): a frame whose header names a message in
  :data:`NEVER_RECORDED_IDS` (SETUP_SIGNING: it carries a signing key) is never written, neither
  its bytes, its JSON, nor the bytes of a rejected frame that claims to be one;
- the publish-time rule (:func:`publish_time_ns`): the sender's own clock (``time_boot_ms`` or
  ``time_usec``) where the message has one, else the log time;
- the record bodies (:func:`json_body`, :func:`rejected_record`, :func:`metadata_record`) and the
  mode-change event's data (:func:`mode_change`, read back by ``tools.logs.metrics.mode_changes``).
"""

from __future__ import annotations

import json
from typing import Any, TypedDict

from protocol import topics
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.schema import json_schema_for, jsonable

__all__ = [
    "CONTROL_SCHEMA",
    "ControlRecord",
    "strict",
    "EVENT_SCHEMA",
    "REJECTED_SCHEMA",
    "JSON_TOPICS",
    "NEVER_RECORDED_IDS",
    "MODE_EVENT",
    "REJECTED_BYTES_KEPT",
    "frame_msgid",
    "never_recorded",
    "vehicle_time_ns",
    "publish_time_ns",
    "raw_topic",
    "message_topic",
    "message_schema",
    "json_topic_schema",
    "json_body",
    "rejected_record",
    "metadata_record",
    "mode_change",
]

_DRAFT = "https://json-schema.org/draft/2020-12/schema"

CONTROL_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": "companion.control",
    "description": "One controller tick: what the loop saw, computed and sent",
    "type": "object",
    "properties": {
        "tick": {"type": "integer", "description": "tick number since start"},
        "t_s": {"type": "number", "description": "loop time since engage [s] (vehicle time in lockstep)"},
        "mode": {"type": "string", "description": "engagement mode"},
        "reference_rad": {"type": ["number", "null"]},
        "roll_rad": {"type": ["number", "null"], "description": "true roll angle from ATTITUDE [rad]"},
        "augmented_rad": {"type": ["number", "null"], "description": "roll + compensator augmentation [rad]; null when the controller has none"},
        "error_rad": {"type": ["number", "null"], "description": "reference - true roll [rad]"},
        "terms": {"type": "object", "additionalProperties": {"type": ["number", "null"]}},
        "aileron_rad": {"type": ["number", "null"], "description": "commanded aileron after limits [rad]"},
        "aileron_deg": {"type": ["number", "null"]},
        "aileron_unsat_rad": {"type": ["number", "null"]},
        "aileron_limit_deg": {"type": "number", "description": "the aileron limit the command is clipped to [deg]"},
        "aileron_pwm": {"type": "integer", "description": "PWM sent on the roll channel [us]"},
        "saturated": {"type": "boolean"},
        "attitude_time_boot_ms": {"type": ["integer", "null"]},
        "stepped": {"type": "boolean", "description": "false when the last command was repeated without a controller step"},
        "stale_ticks": {"type": "integer"},
        "period_error_ns": {"type": ["integer", "null"], "description": "tick start - its deadline [ns]"},
        "latency_ns": {"type": ["integer", "null"], "description": "ATTITUDE receipt to override send [ns]"},
        "missed_deadlines": {"type": "integer", "description": "deadlines skipped so far"},
        "roll_rate_rad_s": {"type": ["number", "null"], "description": "roll rate from ATTITUDE [rad/s]"},
        "dry_run": {"type": "boolean", "description": "a shadow flight: computed and recorded, never sent"},
        "stale": {"type": "boolean", "description": "present (true) once the held sample is older than --stale-ticks ticks"},
        "protection": {"type": "string", "description": "the envelope check that released the aileron on this tick"},
        "protection_would_trip": {"type": "string", "description": "dry run: the envelope check that would have released"},
        "airspeed_scale": {"type": "number", "description": "the controller's aileron was multiplied by this: the "
                           "model's reference airspeed / the measured one (companion.airspeed); only with a model "
                           "that has a reference airspeed"},
        "airspeed_m_s": {"type": ["number", "null"], "description": "VFR_HUD's airspeed the scale came from [m/s]"},
        "predicted_roll_rad": {"type": ["number", "null"],
                               "description": "the roll the designed loop flies on the design model from the same reference "
                                              "(the in-flight model check; null for an excitation) [rad]"},
        "envelope": {"type": "object", "additionalProperties": {"type": ["number", "null"]},
                     "description": "each protection check's value over its limit (1 trips it): bank, roll_rate, "
                                    "wrong_way, saturation, wrong_way_excursion, servo, tracking"},
    },
    "required": ["tick", "t_s", "mode", "aileron_pwm", "stepped"],
}
"""Every key a control record may hold (:class:`ControlRecord`, the same keys, typed). Recordings
are read by older and newer tools alike, so the schema written into a file admits more keys; the
tests validate every record against :func:`strict` of it."""


class _ControlRequired(TypedDict):
    tick: int
    t_s: float
    mode: str
    aileron_pwm: int
    stepped: bool


class ControlRecord(_ControlRequired, total=False):
    """One control record as the companion builds it (the keys and types of :data:`CONTROL_SCHEMA`;
    a NaN float is recorded as null)."""

    reference_rad: float | None
    roll_rad: float | None
    augmented_rad: float | None
    error_rad: float | None
    terms: dict[str, float]
    aileron_rad: float
    aileron_deg: float
    aileron_unsat_rad: float
    aileron_limit_deg: float
    saturated: bool
    attitude_time_boot_ms: int
    stale_ticks: int
    period_error_ns: int | None
    latency_ns: int | None
    missed_deadlines: int
    roll_rate_rad_s: float
    dry_run: bool
    stale: bool
    protection: str
    protection_would_trip: str
    predicted_roll_rad: float | None
    airspeed_scale: float
    airspeed_m_s: float | None
    envelope: dict[str, float]


def strict(schema: dict[str, Any]) -> dict[str, Any]:
    """``schema`` admitting no key it does not declare (what the tests validate against)."""
    return {**schema, "additionalProperties": False}


MODE_EVENT = "mode"
"""The ``kind`` of the event recorded at every mode change; its ``data`` is :func:`mode_change`'s."""

EVENT_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": "companion.event",
    "description": "Something the companion reports: a mode change, a warning, the closing summary",
    "type": "object",
    "properties": {
        "kind": {"type": "string", "description": "mode, protection, failsafe, link, input, warning, error, config, summary"},
        "text": {"type": "string", "description": "for people; tools read data, never this"},
        "data": {
            "type": "object",
            "description": "the event's figures; for kind 'mode': from, event, to (state and event names), "
                           "reason, values (other kinds use the same keys for their own values: "
                           "'autopilot' has from/to custom mode numbers)",
        },
    },
    "required": ["kind", "text"],
}

REJECTED_BYTES_KEPT = 512
"""How many bytes of a rejected chunk are recorded (as hex): enough to see what it was."""

REJECTED_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": "mavlink.rejected",
    "type": "object",
    "properties": {
        "reason": {"type": "string"},
        "length": {"type": "integer", "description": "bytes rejected"},
        "data_hex": {"type": "string", "description": f"the first {REJECTED_BYTES_KEPT} of them; empty when redacted"},
        "redacted": {"type": "boolean", "description": "the bytes claim to be a message that is never recorded"},
    },
    "required": ["reason", "length", "data_hex"],
}

JSON_TOPICS: dict[str, tuple[str, dict[str, Any]]] = {
    topics.CONTROL: ("companion.control", CONTROL_SCHEMA),
    topics.EVENTS: ("companion.event", EVENT_SCHEMA),
    topics.REJECTED_RX: ("mavlink.rejected", REJECTED_SCHEMA),
}
"""The JSON topics the companion writes besides MAVLink messages: topic -> (schema name, schema)."""

NEVER_RECORDED_IDS = frozenset({dialect.MAVLINK_MSG_ID_SETUP_SIGNING})
"""Message ids never written to a recording: SETUP_SIGNING carries the link's signing key."""


def frame_msgid(raw: bytes | bytearray | memoryview) -> int | None:
    """The message id a frame's header announces (MAVLink 1 or 2), or None when it is no frame start."""
    if len(raw) >= 10 and raw[0] == 0xFD:
        return raw[7] | (raw[8] << 8) | (raw[9] << 16)
    if len(raw) >= 6 and raw[0] == 0xFE:
        return raw[5]
    return None


def never_recorded(raw: bytes | bytearray | memoryview) -> bool:
    """Whether the frame ``raw`` must not be recorded (the redaction rule).

    Read from the header, not from a decoded message, so it holds for frames that fail their CRC
    or signature too: their payload still carries the key.
    """
    return frame_msgid(raw) in NEVER_RECORDED_IDS


def vehicle_time_ns(msg: MAVLinkMessage) -> int | None:
    """The sender's own timestamp of ``msg`` [ns] (time_boot_ms or time_usec), when it has one."""
    t = getattr(msg, "time_boot_ms", None)
    if isinstance(t, int):
        return t * 1_000_000
    t = getattr(msg, "time_usec", None)
    if isinstance(t, int):
        return t * 1_000
    return None


def publish_time_ns(msg: MAVLinkMessage | None, log_time_ns: int) -> int:
    """A frame's publish time [ns]: the sender's clock where the message has one (and it is not 0),
    else its log time."""
    return (vehicle_time_ns(msg) or log_time_ns) if msg is not None else log_time_ns


def raw_topic(direction: str) -> str:
    """``mavlink/raw/rx`` or ``mavlink/raw/tx`` for direction ``"rx"`` / ``"tx"``."""
    return {"rx": topics.RAW_RX, "tx": topics.RAW_TX}[direction]


def message_topic(direction: str, name: str) -> str:
    """``mavlink/rx/NAME`` or ``mavlink/tx/NAME``."""
    return {"rx": topics.RX_PREFIX, "tx": topics.TX_PREFIX}[direction] + name


def message_schema(name: str) -> tuple[str, dict[str, Any]]:
    """(schema name, jsonschema) of MAVLink message NAME's JSON topic; a bare object for
    ``UNKNOWN_<id>`` messages, which have no definition."""
    try:
        schema = json_schema_for(name)
    except (AttributeError, KeyError):
        schema = {"type": "object", "title": f"mavlink.{name}"}
    return f"mavlink.{name}", schema


def json_topic_schema(topic: str) -> tuple[str, dict[str, Any]]:
    """(schema name, jsonschema) of one of the companion's JSON topics; any other topic gets a bare object."""
    return JSON_TOPICS.get(topic, (topic, {"type": "object"}))


def json_body(record: dict[str, Any]) -> bytes:
    """A record's bytes as written: compact JSON of plain values (non-finite floats as null)."""
    return json.dumps(jsonable(record), separators=(",", ":"), allow_nan=False).encode()


def rejected_record(reason: str, raw: bytes) -> dict[str, Any]:
    """What ``mavlink/rejected/rx`` records of a rejected chunk; the bytes go unless the chunk
    claims to be a message that is never recorded."""
    if never_recorded(raw):
        return {"reason": reason, "length": len(raw), "data_hex": "", "redacted": True}
    return {"reason": reason, "length": len(raw), "data_hex": raw[:REJECTED_BYTES_KEPT].hex()}


def metadata_record(data: dict[Any, Any]) -> dict[str, str]:
    """An MCAP metadata record's map: every key and value as a string."""
    return {str(k): str(v) for k, v in data.items()}


def mode_change(frm: str, event: str, to: str, reason: str = "", values: dict[str, Any] | None = None) -> dict[str, Any]:
    """The data of a :data:`MODE_EVENT` event: the state left, the event fired, the state entered,
    why (empty when the event says it all) and the figures behind it."""
    return {"from": frm, "event": event, "to": to, "reason": reason, "values": dict(values or {})}
