"""JSON encoding of MAVLink messages for MCAP, with a jsonschema built from pymavlink's definition.

Non-finite floats (NaN, inf) are not JSON; they are written as ``null`` and the schema allows it,
so a hostile or broken peer's values stay visible without making the file unreadable.
"""

from __future__ import annotations

import json
import math
from typing import Any

from protocol.mavlink import MAVLinkMessage, message_class

__all__ = ["json_schema_for", "message_to_json_dict", "encode_message_json", "jsonable"]

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
    "uint8_t_mavlink_version": (0, 255),
}


def _field_schema(ftype: str, array_len: int, description: str, units: str) -> dict[str, Any]:
    base = ftype.replace("_mavlink_version", "") if ftype.endswith("_mavlink_version") else ftype
    if base == "char":
        s: dict[str, Any] = {"type": "string"}
    elif base in ("float", "double"):
        s = {"type": ["number", "null"]}
    elif ftype in _INT_RANGES:
        lo, hi = _INT_RANGES[ftype]
        s = {"type": "integer", "minimum": lo, "maximum": hi}
    else:
        s = {}
    if array_len and base != "char":
        s = {"type": "array", "items": s, "maxItems": array_len}
    if description:
        s["description"] = description
    if units:
        s["description"] = (s.get("description", "") + f" [{units}]").strip()
    return s


def json_schema_for(name: str) -> dict[str, Any]:
    """A JSON Schema (draft 2020-12) for message NAME as :func:`message_to_json_dict` writes it."""
    cls = message_class(name)
    props: dict[str, Any] = {"mavpackettype": {"const": name}}
    units = getattr(cls, "fieldunits_by_name", {}) or {}
    alens = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=False))  # wire order, unlike fieldtypes
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=False):
        props[fname] = _field_schema(ftype, alens[fname], "", units.get(fname, ""))
    props["_header"] = {
        "type": "object",
        "properties": {
            "srcSystem": {"type": "integer"},
            "srcComponent": {"type": "integer"},
            "seq": {"type": "integer"},
            "signed": {"type": "boolean"},
        },
    }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"mavlink.{name}",
        "description": f"MAVLink message {name} (id {cls.id}), fields as pymavlink decodes them",
        "type": "object",
        "properties": props,
        "required": ["mavpackettype", *cls.fieldnames],
    }


def jsonable(v: Any) -> Any:
    """``v`` as plain JSON values: non-finite floats -> None, bytes -> lists of ints, numpy scalars
    and arrays -> Python numbers and lists, recursively."""
    if type(v).__module__ == "numpy" and hasattr(v, "tolist"):  # np.float32/int64/bool_/ndarray (no numpy import here)
        return jsonable(v.tolist())
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    return v


def message_to_json_dict(msg: MAVLinkMessage) -> dict[str, Any]:
    """The message's fields as plain JSON values, plus its header (ids, sequence, signed)."""
    d: dict[str, Any] = {"mavpackettype": msg.get_type()}
    for fname, ftype in zip(msg.fieldnames, msg.fieldtypes, strict=False):
        v = getattr(msg, fname)
        if isinstance(v, bytes) and ftype == "char":
            v = v.decode("utf-8", errors="replace")
        d[fname] = jsonable(v)
    d["_header"] = {
        "srcSystem": msg.get_srcSystem(),
        "srcComponent": msg.get_srcComponent(),
        "seq": msg.get_seq(),
        "signed": bool(getattr(msg, "_signed", False)),
    }
    return d


def encode_message_json(msg: MAVLinkMessage) -> bytes:
    return json.dumps(message_to_json_dict(msg), separators=(",", ":"), allow_nan=False).encode()
