"""One recording layout: the companion's writer process and tlog import write through one writer, so
a flight's MCAP -> tlog -> MCAP keeps every frame byte for byte and every decoded message's record
too; the one redaction rule (SETUP_SIGNING, read from the header) holds in both; mode changes are
read from the event's data alone."""

from __future__ import annotations

import ast
import json
import pathlib

import jsonschema
import pytest
from mcap.reader import make_reader

from companion import _mcap_writer, mcap_file
from companion.recorder import Recorder
from protocol import recording, topics
from protocol.codec import Codec
from protocol.mavlink import dialect as d
from tools.logs import tlog
from tools.logs._synthetic import write_synthetic_flight
from tools.logs.columns import read_flight
from tools.logs.metrics import mode_changes

ROOT = pathlib.Path(__file__).resolve().parent.parent
KEY = bytes(range(100, 132))


def _records(path: str) -> dict[str, list[tuple[int, int, bytes]]]:
    """topic -> [(log_time, publish_time, data)] in file order, by mcap's own reader (the oracle)."""
    out: dict[str, list[tuple[int, int, bytes]]] = {}
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((m.log_time, m.publish_time, bytes(m.data)))
    return out


def _schemas(path: str) -> dict[str, tuple[str, str, bytes]]:
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {c.topic: (c.message_encoding, s.schemas[c.schema_id].name if c.schema_id else "",
                      s.schemas[c.schema_id].data if c.schema_id else b"") for c in s.channels.values()}


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("layout") / "syn.mcap")
    return write_synthetic_flight(path, duration_s=20.0, lose_every=50, junk_every=97)


def test_flight_to_tlog_to_mcap_keeps_every_frame_and_its_record(flight, tmp_path):
    """Oracle: mcap's reader over both files. Raw frames byte for byte (log time to the tlog's
    microsecond); every MAVLink topic's JSON bytes and publish times identical, its schema too."""
    a, b = tmp_path / "a.tlog", tmp_path / "b.mcap"
    tlog.export_tlog(flight.path, str(a))
    st = tlog.import_tlog(str(a), str(b))
    assert st.frames == flight.rx_frames + flight.tx_frames
    orig, back = _records(flight.path), _records(str(b))
    mav = sorted(t for t in orig if t.startswith(("mavlink/rx/", "mavlink/tx/", "mavlink/raw/")))
    assert mav == sorted(t for t in back if t.startswith(("mavlink/rx/", "mavlink/tx/", "mavlink/raw/")))
    for t in mav:
        want = [(lt // 1000 * 1000, pt if pt != lt else lt // 1000 * 1000, data) for lt, pt, data in orig[t]]
        assert back[t] == want, t
    so, sb = _schemas(flight.path), _schemas(str(b))
    assert {t: so[t] for t in mav} == {t: sb[t] for t in mav}
    # the companion's own topics are not in a tlog: only the MAVLink ones above are compared
    assert topics.CONTROL in orig and topics.CONTROL not in back


def _signing_frames() -> tuple[bytes, bytes]:
    """A SETUP_SIGNING frame carrying KEY, and the same frame with its CRC broken."""
    good = Codec(255, 191).encode(d.MAVLink_setup_signing_message(1, 1, KEY, 0))
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    return good, bytes(bad)


def test_the_companion_writer_never_records_a_signing_key(tmp_path):
    good, bad = _signing_frames()
    path = str(tmp_path / "r.mcap")
    rec = Recorder(path)
    gcs = Codec(255, 191)
    hb = d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    rec.tx(hb, gcs.encode(hb), 1_000)
    rec.tx(d.MAVLink_setup_signing_message(1, 1, KEY, 0), good, 2_000)  # what the companion sends
    rx = Codec(0, 0)
    frames = rx.feed(bad)  # one the parser refuses: recorded as rejected, without its bytes
    assert len(frames) == 1 and not frames[0].ok
    rec.rx(frames[0], 3_000)
    rec.close()
    assert rec.stats.redacted == 1 and rec.stats.error is None
    blob = pathlib.Path(path).read_bytes()
    assert KEY not in blob and KEY.hex().encode() not in blob
    recs = _records(path)
    assert not any("SETUP_SIGNING" in t for t in recs)
    assert len(recs[topics.RAW_TX]) == 1
    (rej,) = [json.loads(x[2]) for x in recs[topics.REJECTED_RX]]
    assert rej["redacted"] is True and rej["data_hex"] == "" and rej["length"] == len(bad) and rej["reason"]
    with open(path, "rb") as f:
        for schema, _c, m in make_reader(f).iter_messages(topics=[topics.REJECTED_RX]):
            jsonschema.validate(json.loads(m.data), json.loads(schema.data))


def test_tlog_import_never_records_a_signing_key_even_in_a_bad_frame(tmp_path):
    import struct

    good, bad = _signing_frames()
    hb = Codec(255, 190).encode(d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    t = 1_600_000_000_000_000
    src = tmp_path / "k.tlog"
    src.write_bytes(b"".join(struct.pack(">Q", t + i) + fr for i, fr in enumerate((hb, good, hb, bad, hb))))
    st = tlog.import_tlog(str(src), str(tmp_path / "k.mcap"))
    assert st.redacted == 2 and st.frames == 3 and st.undecodable == 0
    blob = (tmp_path / "k.mcap").read_bytes()
    assert KEY not in blob and KEY.hex().encode() not in blob


def test_one_writer_and_one_redaction_rule(tmp_path):
    """Both writers hold the same writer class; the rule and the schemas are defined in
    protocol.recording alone (a scan of the source: no other module names SETUP_SIGNING's id,
    defines a schema constant, or builds mcap's Writer for a flight)."""
    assert tlog.RecordingFile is _mcap_writer.RecordingFile is mcap_file.RecordingFile
    pipe = _mcap_writer._PipeWriter(str(tmp_path / "w.mcap"), 4096)  # what the writer process writes through
    assert type(pipe.out) is mcap_file.RecordingFile
    pipe.finish()
    assert recording.never_recorded(_signing_frames()[1])
    own = {"protocol/recording.py"}
    # mcap Writer users that are no flight writers: recover copies a damaged file's own records
    # as they are; bench times the bare Writer as the baseline
    writers = {"companion/mcap_file.py", "tools/logs/recover.py", "tools/bench.py"}
    for pkg in ("companion", "protocol", "tools", "plantsim"):
        for p in (ROOT / pkg).rglob("*.py"):
            rel = p.relative_to(ROOT).as_posix()
            src = p.read_text()
            if rel not in own:
                assert "MSG_ID_SETUP_SIGNING" not in src and '"SETUP_SIGNING"' not in src, rel
                names = {t.id for n in ast.walk(ast.parse(src)) if isinstance(n, ast.Assign)
                         for t in n.targets if isinstance(t, ast.Name)}
                assert not names & {"CONTROL_SCHEMA", "EVENT_SCHEMA", "REJECTED_SCHEMA", "NEVER_RECORDED"}, rel
            if rel not in writers:
                assert "mcap.writer" not in src, rel


def test_mode_changes_are_read_from_data_not_text(flight, tmp_path):
    """The synthetic flight's four mode events, from their data; an event whose text reads like a
    mode change but carries no data is not one."""
    f = read_flight(flight.path, topic_filter=[topics.EVENTS])
    got = [(frm, to, ev) for _t, frm, to, ev in mode_changes(f)]
    assert got == [("CONNECTING", "CONFIGURING", "HEARTBEAT"), ("CONFIGURING", "STANDBY", "CONFIGURED"),
                   ("STANDBY", "ENGAGED", "ENGAGE_OK"), ("ENGAGED", "STOPPED", "STOP")]
    path = str(tmp_path / "text.mcap")
    rec = Recorder(path)
    rec.event(recording.MODE_EVENT, "STANDBY -> ENGAGED on ENGAGE_OK", 1_000)
    rec.event(recording.MODE_EVENT, "ENGAGED -> STOPPED on STOP", 2_000, recording.mode_change("ENGAGED", "STOP", "STOPPED"))
    rec.close()
    assert [(frm, to, ev) for _t, frm, to, ev in mode_changes(read_flight(path))] == [("ENGAGED", "STOPPED", "STOP")]


def test_every_event_kind_validates_against_the_event_schema(tmp_path):
    """A mode change, an autopilot mode change (integer from/to) and a summary all validate."""
    path = str(tmp_path / "ev.mcap")
    rec = Recorder(path)
    rec.event(recording.MODE_EVENT, "STANDBY -> ENGAGED on ENGAGE_OK", 1_000,
              recording.mode_change("STANDBY", "ENGAGE_OK", "ENGAGED", "", {"roll_deg": 1.5}))
    rec.event("autopilot", "mode 0 -> 5", 2_000, {"from": 0, "to": 5})
    rec.event("summary", "duration reached", 3_000, {"pilot": {"ticks": 3}})
    rec.close()
    with open(path, "rb") as f:
        n = 0
        for schema, _c, m in make_reader(f).iter_messages(topics=[topics.EVENTS]):
            jsonschema.validate(json.loads(m.data), json.loads(schema.data))
            n += 1
    assert n == 3


def test_the_typed_control_record_has_the_schema_s_keys():
    """ControlRecord and CONTROL_SCHEMA name the same keys, and the same required ones."""
    hints = recording.ControlRecord.__annotations__.keys() | recording._ControlRequired.__annotations__.keys()
    assert set(hints) == set(recording.CONTROL_SCHEMA["properties"])
    assert recording.ControlRecord.__required_keys__ == set(recording.CONTROL_SCHEMA["required"])
    strict = recording.strict(recording.CONTROL_SCHEMA)
    with pytest.raises(jsonschema.ValidationError, match="undeclared"):
        jsonschema.validate({"tick": 1, "t_s": 0.0, "mode": "engaged", "aileron_pwm": 1500, "stepped": True,
                             "undeclared": 1}, strict)
