"""The shipped Foxglove layout: built by tools/layout.py, every path names a recorded topic and a field
its schema has, and the picture draws its panels from a real recording."""

from __future__ import annotations

import json
import os
import sys
import time

from conftest import free_udp_port
from procs import Proc

from protocol import recording, topics
from tools import layout as lay

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_shipped_layout_is_the_one_built():
    with open(os.path.join(ROOT, lay.LAYOUT_PATH), encoding="utf-8") as f:
        shipped = json.load(f)
    assert shipped == lay.layout()
    assert set(shipped) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(shipped["layout"])) == sorted(shipped["configById"])


def _schema_has(schema: dict, fields: list[str]) -> bool:
    node = schema
    for f in fields:
        props = node.get("properties", {})
        if f in props:
            node = props[f]
        elif "additionalProperties" in node:  # terms, envelope: named by the controller / the checks
            node = node["additionalProperties"]
        else:
            return False
    return True


def test_every_path_names_a_recorded_field():
    from companion.envelope import Check

    for panel in lay.PANELS:
        for s in panel.series:
            topic, _filt, fields, _funcs = lay._parse(s.path)
            if topic.startswith(topics.RX_PREFIX):
                _name, schema = recording.message_schema(topic[len(topics.RX_PREFIX):])
            else:
                assert topic in recording.JSON_TOPICS, s.path
                schema = recording.json_topic_schema(topic)[1]
            assert _schema_has(schema, fields), s.path
            if fields[:1] == ["envelope"]:
                assert fields[1] in {c.value for c in Check}, s.path


def test_the_picture_draws_the_panels_from_a_flight(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = Proc([sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "lockstep",
                 "--duration", "8", "--record", str(rec), "--quiet"])
    time.sleep(0.3)
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", "--clock", "lockstep",
                  "--quiet"])
    try:
        assert comp.wait(90) == 0
    finally:
        plant.stop()
    msgs = lay._read(str(rec))
    for panel in lay.PANELS:
        if panel.kind == "Plot" and panel.key != "timing":  # lockstep has no deadlines: its timing is null
            ts, vs = lay.evaluate(panel.series[0].path, msgs)
            assert len(ts) > 300 and all(isinstance(v, float) for v in vs), panel.key
    ts, vs = lay.evaluate(f"{topics.CONTROL}.envelope.bank", msgs)
    roll_ts, roll = lay.evaluate(f"{topics.CONTROL}.roll_rad.@degrees", msgs)
    assert max(vs) > 0 and abs(max(vs) - max(abs(r) for r in roll) / 60.0) < 1e-9  # |roll| / the 60 deg limit
    out = tmp_path / "p.png"
    assert lay.main(["--picture", str(rec), str(out)]) == 0
    assert out.stat().st_size > 20_000
    assert lay.main(["--picture", str(tmp_path / "none.mcap"), str(out)]) == 2
