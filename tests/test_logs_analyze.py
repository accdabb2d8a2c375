"""analyze: figures agree with an independent read of the same file, losses and rejects equal what was
injected, segments follow the reference's shape, damaged or foreign input is refused with exit 2."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from protocol import topics
from protocol.codec import Codec
from protocol.mavlink import dialect as d
from tools.logs import analyze
from tools.logs._frames import frame_length, parse_header
from tools.logs._segments import SegmentKind, segment_reference
from tools.logs._synthetic import write_synthetic_flight
from tools.logs.columns import DamagedFileError, read_columns, read_flight
from tools.logs.metrics import step_metrics

PY = sys.executable


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("an") / "syn.mcap")
    return write_synthetic_flight(path, duration_s=40.0, lose_every=100, junk_every=50)


def _direct_control(path: str) -> dict[str, np.ndarray]:
    """The oracle: control records read with mcap's own indexed reader and json, no project code."""
    rows = []
    with open(path, "rb") as f:
        for _s, _ch, m in make_reader(f).iter_messages(topics=[topics.CONTROL]):
            rows.append(json.loads(m.data))
    rows = [r for r in rows if r["stepped"]]
    return {k: np.array([r[k] for r in rows], dtype=float) for k in ("t_s", "reference_rad", "roll_rad")}


def test_step_info_equals_direct_computation(flight):
    report, _ = analyze.analyze_flight(flight.path)
    c = _direct_control(flight.path)
    i0 = int(np.nonzero(c["reference_rad"])[0][0])
    direct = step_metrics(c["t_s"][i0:], c["roll_rad"][i0:], c["reference_rad"][i0])
    segs = report["segments"]
    assert [s["kind"] for s in segs] == ["hold", "step"]
    got = segs[1]["step"]["true_roll"]
    for k in ("rise_time_s", "settling_time_s", "overshoot_pct", "undershoot_pct", "final_value", "settling_min"):
        assert got[k] == pytest.approx(direct[k], rel=0, abs=0), k  # same samples, same function: equal
    assert segs[1]["t_start_s"] == pytest.approx(1.0)
    assert segs[1]["level_deg"] == pytest.approx(30.0) and segs[1]["from_level_deg"] == 0.0
    assert "augmented" not in segs[1]["step"]  # a PI has no augmented output: not reported as zeros
    # the synthetic flight is the thesis's G(s) under its PI: Table 3.2.1 (8.39 s, 17.61 s, 35.72 %) within 5 %
    assert got["rise_time_s"] == pytest.approx(8.39, rel=0.05)
    assert got["undershoot_pct"] == pytest.approx(35.72, rel=0.05)


def test_losses_rates_and_rejects_equal_what_was_injected(flight):
    report, _ = analyze.analyze_flight(flight.path)
    links = {(k["direction"], k["sysid"], k["compid"]): k for k in report["links"]}
    assert set(links) == {("rx", 1, 1), ("tx", 255, 191)}
    assert links[("rx", 1, 1)]["lost"] == flight.rx_lost == 20
    assert links[("rx", 1, 1)]["frames"] == flight.rx_frames
    assert links[("tx", 255, 191)]["lost"] == 0 and links[("tx", 255, 191)]["frames"] == flight.tx_frames
    assert links[("rx", 1, 1)]["loss_pct"] == pytest.approx(100 * 20 / (flight.rx_frames + 20))
    msgs = report["messages"]
    for name, n in flight.rx_counts.items():
        assert msgs[topics.rx_topic(name)]["count"] == n
    for name, n in flight.tx_counts.items():
        assert msgs[topics.tx_topic(name)]["count"] == n
    assert msgs[topics.rx_topic("ATTITUDE")]["rate_hz"] == pytest.approx(50.0 * 99 / 100, rel=0.01)
    rj = report["rejected"]
    assert rj["recorded"] == flight.junk == 40
    assert rj["link_counters"]["partial_dropped"] == 40 and rj["link_counters"]["rejected"] == 40
    tm = report["timing"]
    assert tm["ticks"] == flight.ticks and tm["held_ticks"] == 20 and tm["controller_steps"] == flight.ticks - 20
    assert tm["period_error"]["n"] == 0 and "lockstep" in tm["period_error"]["not_applicable"]
    assert tm["latency"]["p50_us"] == pytest.approx(180.0) and tm["latency"]["max_us"] == pytest.approx(210.0)
    assert report["events"]["engagements"] == 1 and report["events"]["end_reason"] == "duration reached"
    assert report["recording"]["complete"] is True and report["recording"]["missing"] == {}


def test_records_the_recorder_dropped_are_reported(tmp_path):
    f = write_synthetic_flight(str(tmp_path / "drop.mcap"), duration_s=4.0, unrecorded_ticks=frozenset(range(100, 110)))
    report, _ = analyze.analyze_flight(f.path)
    rc = report["recording"]
    assert rc["complete"] is False and rc["ticks_missing_between_records"] == 10
    assert rc["missing"]["ticks"] == 10 and rc["missing"]["tx_frames"] == 10
    tx = next(k for k in report["links"] if k["direction"] == "tx")
    assert tx["lost"] == 10  # our own frames are numbered consecutively: their gaps are unrecorded sends
    assert "INCOMPLETE" in analyze.format_markdown(report)


def test_period_error_histogram_counts_every_tick(tmp_path):
    from companion.recorder import Recorder

    path = str(tmp_path / "rt.mcap")
    rec = Recorder(path)
    errs = [5_000, 15_000, 30_000, 250_000, -40_000, 3_000_000] * 10
    for i, e in enumerate(errs):
        rec.control({"tick": i + 1, "t_s": i * 0.02, "mode": "ENGAGED", "reference_rad": 0.1, "roll_rad": 0.05,
                     "aileron_rad": 0.01, "aileron_pwm": 1510, "saturated": False, "stepped": True,
                     "period_error_ns": e, "latency_ns": 100_000, "missed_deadlines": i // 30},
                    1_000_000_000 + i * 20_000_000, i)
    rec.close()
    report, series = analyze.analyze_flight(path)
    pe = report["timing"]["period_error"]
    assert sum(pe["histogram"]["counts"]) == len(errs)
    edges = pe["histogram"]["edges_us"]
    assert pe["histogram"]["counts"][edges.index(0)] == 10  # 5 us
    assert pe["max_us"] == pytest.approx(3000.0) and report["timing"]["missed_deadlines"] == 1
    assert np.allclose(sorted(series["_timing_us"]["|period error|"]), sorted(abs(e) / 1e3 for e in errs))


def test_square_reference_gives_one_step_segment_per_edge(tmp_path):
    f = write_synthetic_flight(str(tmp_path / "sq.mcap"), duration_s=41.0, reference="square",
                               amplitude_rad=math.radians(10))
    report, _ = analyze.analyze_flight(f.path)
    segs = report["segments"]
    assert [s["kind"] for s in segs] == ["hold", "step", "step", "step", "step"]
    assert [round(s["level_deg"], 6) for s in segs[1:]] == [10.0, -10.0, 10.0, -10.0]
    assert [s["step"]["amplitude_deg"] for s in segs[2:4]] == [pytest.approx(-20.0), pytest.approx(20.0)]


@pytest.mark.parametrize("shape, kinds", [
    ("step", ["hold", "step"]),
    ("ramp", ["hold", "ramp", "hold"]),
    ("sine", ["hold", "varying"]),
    ("complex", ["hold", "ramp", "varying", "hold"]),
    ("square", ["hold", "step", "step", "step"]),
])
def test_segments_follow_the_shape(shape, kinds):
    t = np.arange(0.0, 40.0, 0.02)
    a = math.radians(30)
    r = {
        "step": np.where(t >= 1, a, 0.0),
        "ramp": np.clip((t - 1) * 0.05, 0, a) * (t >= 1),
        "sine": np.where(t >= 1, a * np.sin(0.6 * (t - 1)), 0.0),
        "complex": np.where(t < 1, 0, np.where(t < 11, (t - 1) * 0.03,
                                                np.where(t < 31, 0.3 + 0.1 * np.sin(0.5 * (t - 11)), 0.3 + 0.1 * np.sin(10.0)))),
        "square": np.where(t < 1, 0.0, np.where(((t - 1) // 13) % 2 == 0, a, -a)),
    }[shape]
    segs = segment_reference(r)
    assert [s.kind.value for s in segs] == kinds
    assert segs[0].start == 0 and segs[-1].stop == t.size
    assert all(p.stop == q.start for p, q in zip(segs, segs[1:], strict=False))
    if shape == "step":
        assert segs[1].start == int(np.argmax(r > 0)) and segs[1].kind is SegmentKind.STEP


def test_frame_headers_agree_with_pymavlink():
    a, b = Codec(7, 42), Codec(255, 191)
    msgs = [d.MAVLink_attitude_message(i, 0.1, 0, 0, 0, 0, 0) for i in range(300)]
    msgs.append(d.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3))
    for m in msgs:
        raw = a.encode(m)
        (fr,) = b.feed(raw)
        h = parse_header(raw)
        assert h is not None and frame_length(raw) == len(raw) == h.length
        assert (h.seq, h.sysid, h.compid, h.msgid) == (fr.msg.get_seq(), 7, 42, fr.msg.get_msgId())
    assert parse_header(b"\x00junk") is None and frame_length(b"\x00junk") is None


def test_columns_reader_matches_read_flight(flight):
    fast = read_columns(flight.path)
    slow = read_flight(flight.path)
    assert set(fast.topics) == set(slow.topics)
    for name, t in slow.topics.items():
        ft = fast.topics[name]
        assert np.array_equal(ft.log_time_ns, t.log_time_ns) and np.array_equal(ft.publish_time_ns, t.publish_time_ns)
        assert ft.raw == t.raw
        assert set(ft.columns) == set(t.columns)
        for k, v in t.columns.items():
            if v.dtype == object:
                assert list(ft.columns[k]) == list(v)
            else:
                assert np.array_equal(ft.columns[k], v, equal_nan=True), (name, k)


def test_cli_json_and_out_dir(flight, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([PY, "-m", "tools", "analyze", flight.path, "--json", "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep == json.loads((out / "analysis.json").read_text())
    for name in ("roll.png", "aileron.png", "timing.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "summary.md").read_text()
    assert "TRUE roll" in md and "| step |" in md and "roll.png" in md


def test_damaged_and_foreign_input_exit_2(flight, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(open(flight.path, "rb").read()[: 200_000])
    r = subprocess.run([PY, "-m", "tools", "analyze", str(cut)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "recover" in r.stderr and str(cut) in r.stderr
    with pytest.raises(DamagedFileError, match="recover"):
        analyze.analyze_flight(str(cut))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all" * 10)
    r = subprocess.run([PY, "-m", "tools", "analyze", str(junk)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not an MCAP file" in r.stderr
    r = subprocess.run([PY, "-m", "tools", "analyze", str(tmp_path / "missing.mcap")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no such file" in r.stderr
    r = subprocess.run([PY, "-m", "tools", "analyze", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "TRUE roll" in r.stdout and "recover" in r.stdout
