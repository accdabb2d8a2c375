"""tlog export/import: pymavlink and mavlogdump read the export with the recording's counts, export ->
import -> export is byte-identical, frames and times survive exactly, direction is classified by sender."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
from collections import Counter

import pytest
from mcap.reader import make_reader

from protocol import topics
from protocol.codec import Codec
from protocol.mavlink import dialect as d
from tools.logs import analyze, tlog
from tools.logs._synthetic import write_synthetic_flight

PY = sys.executable
MAVLOGDUMP = shutil.which("mavlogdump.py", path=os.path.dirname(PY))


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("tl") / "syn.mcap")
    return write_synthetic_flight(path, duration_s=20.0, lose_every=50)


def _raw_frames(path: str) -> list[tuple[int, str, bytes]]:
    """Oracle: every raw frame via mcap's reader in log-time order."""
    out = []
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(topics=[topics.RAW_RX, topics.RAW_TX], log_time_order=True):
            out.append((m.log_time, "rx" if ch.topic == topics.RAW_RX else "tx", bytes(m.data)))
    return out


def _counts_by_type(frames: list[bytes]) -> Counter:
    c = Codec(0, 0)
    out: Counter = Counter()
    for fr in frames:
        for x in c.feed(fr):
            out[x.name] += 1
    return out


def test_export_is_read_by_pymavlink_and_mavlogdump_with_the_same_counts(flight, tmp_path):
    out = tmp_path / "f.tlog"
    r = subprocess.run([PY, "-m", "tools", "tlog", "export", flight.path, str(out), "--json", "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout)
    frames = _raw_frames(flight.path)
    assert st["frames"] == len(frames) == flight.rx_frames + flight.tx_frames
    assert st["rx"] == flight.rx_frames and st["tx"] == flight.tx_frames
    expected = _counts_by_type([f for _, _, f in frames])

    env = dict(os.environ, MAVLINK20="1")
    script = (
        "import sys, json, collections\n"
        "from pymavlink import mavutil\n"
        "m = mavutil.mavlink_connection(sys.argv[1])\n"
        "c = collections.Counter()\n"
        "ts = []\n"
        "while True:\n"
        "    x = m.recv_msg()\n"
        "    if x is None: break\n"
        "    c[x.get_type()] += 1\n"
        "    ts.append(x._timestamp)\n"
        "print(json.dumps({'counts': c, 'first': ts[0], 'last': ts[-1]}))\n"
    )
    r = subprocess.run([PY, "-c", script, str(out)], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0, r.stderr
    pm = json.loads(r.stdout)
    assert Counter(pm["counts"]) == expected
    assert pm["first"] == pytest.approx(frames[0][0] / 1e9, abs=1e-6)
    assert pm["last"] == pytest.approx(frames[-1][0] / 1e9, abs=1e-6)

    assert MAVLOGDUMP, "mavlogdump.py is installed with pymavlink"
    r = subprocess.run([PY, MAVLOGDUMP, "--format", "json", "--no-bad-data", str(out)],
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    dump = Counter(json.loads(line)["meta"]["type"] for line in r.stdout.splitlines() if line.strip())
    assert dump == expected


def test_export_import_export_is_byte_identical(flight, tmp_path):
    a, b, c = tmp_path / "a.tlog", tmp_path / "b.mcap", tmp_path / "c.tlog"
    tlog.export_tlog(flight.path, str(a))
    r = subprocess.run([PY, "-m", "tools", "tlog", "import", str(a), str(b), "--json", "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout)
    assert st["rx"] == flight.rx_frames and st["tx"] == flight.tx_frames and st["tx_senders"] == [[255, 191]]
    tlog.export_tlog(str(b), str(c))
    assert a.read_bytes() == c.read_bytes()
    # the record layout: 8-byte big-endian us, then the exact frame
    recs, trailing = tlog.read_tlog(str(a))
    assert trailing == 0
    frames = _raw_frames(flight.path)
    assert [(x.time_us, x.frame) for x in recs] == [(lt // 1000, fr) for lt, _, fr in frames]
    blob = a.read_bytes()
    assert struct.unpack(">Q", blob[:8])[0] == frames[0][0] // 1000 and blob[8:8 + len(frames[0][2])] == frames[0][2]
    # and the import keeps direction: the same frames on the same raw topics
    assert [(lt // 1000 * 1000, dr, fr) for lt, dr, fr in frames] == _raw_frames(str(b))


def test_imported_tlog_is_analysed_and_says_what_it_cannot_know(flight, tmp_path):
    a, b = tmp_path / "a.tlog", tmp_path / "b.mcap"
    tlog.export_tlog(flight.path, str(a))
    tlog.import_tlog(str(a), str(b))
    report, series = analyze.analyze_flight(str(b))
    assert report["file"]["source"] == "tlog import"
    assert "segments" not in report and "timing" not in report
    text = " ".join(report["unknown"])
    assert "no companion/control records" in text and "loop timing" in text and "direction" in text
    links = {(k["direction"], k["sysid"], k["compid"]): k for k in report["links"]}
    assert links[("rx", 1, 1)]["lost"] == flight.rx_lost
    assert report["true_roll"]["samples"] == flight.rx_counts["ATTITUDE"]
    assert report["messages"][topics.rx_topic("ATTITUDE")]["count"] == flight.rx_counts["ATTITUDE"]
    assert "roll_deg" in series


def test_foreign_tlog_direction_and_damaged_frames(tmp_path):
    """A MAVProxy-style tlog (written as MAVProxy writes it) from a GCS and a vehicle, with one corrupt frame."""
    gcs, veh = Codec(255, 190), Codec(1, 1)
    frames = []
    t = 1_600_000_000_000_000
    for i in range(30):
        frames.append((t + i * 1000, veh.encode(d.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3))))
        frames.append((t + i * 1000 + 10, gcs.encode(d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))))
        frames.append((t + i * 1000 + 20, veh.encode(d.MAVLink_attitude_message(i * 20, 0.01 * i, 0, 0, 0, 0, 0))))
        frames.append((t + i * 1000 + 30, gcs.encode(d.MAVLink_rc_channels_override_message(1, 1, *([1500] + [65535] * 17)))))
    bad = bytearray(frames[10][1])
    bad[-1] ^= 0xFF  # a CRC error
    frames[10] = (frames[10][0], bytes(bad))
    body = b"".join(struct.pack(">Q", ts) + fr for ts, fr in frames)
    key = gcs.encode(d.MAVLink_setup_signing_message(1, 1, bytes(range(32)), 0))
    src = tmp_path / "mavproxy.tlog"
    src.write_bytes(body + struct.pack(">Q", t + 99_000) + key + b"\x00\x01\x02")  # a signing key, a cut tail
    out = tmp_path / "m.mcap"
    st = tlog.import_tlog(str(src), str(out))
    assert st.frames == 120 and st.tx == 60 and st.rx == 60 and st.tx_senders == [[255, 190]]
    assert st.undecodable == 1 and st.truncated_bytes == 3 and st.redacted == 1
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert not any("SETUP_SIGNING" in c.topic for c in reader.get_summary().channels.values())
        assert all(bytes(range(32)) not in m.data for _s, _c, m in reader.iter_messages())
    again = tmp_path / "again.tlog"
    tlog.export_tlog(str(out), str(again))
    assert again.read_bytes() == body  # every frame byte for byte, the corrupt one too; never the key
    report, _ = analyze.analyze_flight(str(out))
    assert report["rejected"]["recorded"] == 1
    assert report["messages"][topics.tx_topic("RC_CHANNELS_OVERRIDE")]["count"] == 30
    # the override: forced direction with --tx-sysid
    st2 = tlog.import_tlog(str(src), str(tmp_path / "forced.mcap"), tx_sysids={1})
    assert st2.tx == 60 and st2.tx_senders == [[1, 1]]


def test_bad_input_exit_2(tmp_path):
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 8 + b"hello world, not mavlink")
    r = subprocess.run([PY, "-m", "tools", "tlog", "import", str(junk), str(tmp_path / "o.mcap")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no MAVLink start byte" in r.stderr
    r = subprocess.run([PY, "-m", "tools", "tlog", "export", str(tmp_path / "missing.mcap"), str(tmp_path / "o.tlog")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "missing.mcap" in r.stderr
    r = subprocess.run([PY, "-m", "tools", "tlog", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "byte-identical" in r.stdout


def test_import_resynchronises_over_a_corrupt_region_and_counts_it(flight, tmp_path):
    """200 random bytes written over the middle of a tlog: import skips the damaged region, counts it,
    and keeps every other record byte for byte; mavlogdump (the oracle) reads about as many."""
    import random

    src = tmp_path / "f.tlog"
    tlog.export_tlog(flight.path, str(src))
    total = len(_raw_frames(flight.path))
    blob = bytearray(src.read_bytes())
    rng = random.Random(0)
    mid = len(blob) // 2
    blob[mid:mid + 200] = bytes(rng.randrange(256) for _ in range(200))
    bad = tmp_path / "corrupt.tlog"
    bad.write_bytes(bytes(blob))
    r = subprocess.run([PY, MAVLOGDUMP, "--format", "json", "--no-bad-data", str(bad)],
                       capture_output=True, text=True, timeout=120)
    oracle = sum(1 for line in r.stdout.splitlines() if line.startswith("{"))
    out = tmp_path / "c.mcap"
    st = tlog.import_tlog(str(bad), str(out))
    decoded = st.frames - st.undecodable
    assert st.skipped_regions >= 1 and 0 < st.skipped_bytes <= 200 + 2 * 300, st  # at most two whole records more
    assert total - 10 <= decoded <= total and decoded >= oracle - 2, (decoded, oracle, total)
    # what was kept is the original, in order: a subsequence of the clean file's records
    clean = [(x.time_us, x.frame) for x in tlog.read_tlog(str(src))[0]]
    kept = [(x.time_us, x.frame) for x in tlog.read_tlog(str(bad))[0]]
    it = iter(clean)
    assert sum(1 for k in kept if k in it) >= len(kept) - st.undecodable
    print(f"tlog resync: {decoded} of {total} frames decoded ({oracle} by mavlogdump), "
          f"{st.skipped_bytes} bytes skipped in {st.skipped_regions} region(s), {st.undecodable} undecodable")
