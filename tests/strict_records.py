"""Every message of a recording validated against its schema made strict: no key it does not declare.

The schema written into a file admits more keys than it declares (older and newer readers); the
tests hold the writer to what it declares, and the JSON topics' schemas in the file to the code's.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
from mcap.reader import make_reader

from protocol.recording import JSON_TOPICS, strict

__all__ = ["validate_strict"]


def validate_strict(path: str | Path) -> dict[str, set[str]]:
    """Validate every JSON message of the MCAP file ``path`` against :func:`strict` of its schema
    (MAVLink messages: their ``_header`` too); returns, for each topic, the keys its messages held."""
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    keys: dict[str, set[str]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "json" or schema is None:
                continue
            v = validators.get(schema.id)
            if v is None:
                sc: dict[str, Any] = json.loads(schema.data)
                if channel.topic in JSON_TOPICS:
                    assert sc == JSON_TOPICS[channel.topic][1], channel.topic
                sc = strict(sc)
                if "_header" in sc.get("properties", {}):
                    sc["properties"] = {**sc["properties"], "_header": strict(sc["properties"]["_header"])}
                jsonschema.Draft202012Validator.check_schema(sc)
                v = validators[schema.id] = jsonschema.Draft202012Validator(sc)
            doc = json.loads(message.data)
            v.validate(doc)
            keys.setdefault(channel.topic, set()).update(doc)
    return keys
