"""recover: a crashed or damaged MCAP file becomes a valid indexed one holding every complete record; the
counts of what was kept and lost, and the exit status, say what happened."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from protocol import topics
from tools.logs import analyze, recover
from tools.logs._synthetic import write_synthetic_flight

PY = sys.executable


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("rc") / "syn.mcap")
    return write_synthetic_flight(path, duration_s=20.0)


def _messages(path: str) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary() is not None
        return [(c.topic, m.log_time, m.publish_time, bytes(m.data)) for _s, c, m in reader.iter_messages(log_time_order=False)]


def _nonseeking(path: str) -> list[tuple[str, int, int, bytes]]:
    """What mcap's non-seeking reader gets out of a file in file order before it fails (the oracle)."""
    out = []
    with open(path, "rb") as f:
        try:
            for _s, c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                out.append((c.topic, m.log_time, m.publish_time, bytes(m.data)))
        except Exception:  # the file ends mid-record
            pass
    return out


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "tools", "recover", *args, "--json", "--quiet"], capture_output=True, text=True, timeout=60)


def test_complete_file_is_kept_whole(flight, tmp_path):
    out = tmp_path / "fixed.mcap"
    r = _run(flight.path, str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    st = json.loads(r.stdout)
    assert st["complete_input"] and st["lost_bytes"] == 0 and st["lost_records"] == 0
    assert sorted(_messages(str(out))) == sorted(_messages(flight.path))
    with open(out, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert topics.CONFIG_METADATA in meta and topics.CONTROLLER_METADATA in meta


@pytest.mark.parametrize("fraction", [0.25, 0.5, 0.9])
def test_truncated_file_keeps_every_complete_record(flight, tmp_path, fraction):
    data = open(flight.path, "rb").read()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(Exception):  # noqa: B017 - the indexed reader cannot read it: that is the point
        with open(cut, "rb") as f:
            list(make_reader(f).iter_messages())
    out = tmp_path / "fixed.mcap"
    r = _run(str(cut), str(out))
    assert r.returncode == 1, r.stdout + r.stderr
    st = json.loads(r.stdout)
    kept = _messages(str(out))
    oracle = _nonseeking(str(cut))
    assert kept == oracle and st["messages_kept"] == len(oracle) > 0
    assert st["lost_bytes"] == len(data[: int(len(data) * fraction)]) - st["good_bytes"] > 0
    with open(out, "rb") as f:
        assert {m.name for m in make_reader(f).iter_metadata()} == {topics.CONFIG_METADATA, topics.CONTROLLER_METADATA}
    report, _ = analyze.analyze_flight(str(out))  # the recovered file is analysable
    assert report["segments"][0]["kind"] == "hold"


def test_corrupt_chunk_is_skipped_and_the_rest_kept(flight, tmp_path):
    data = bytearray(open(flight.path, "rb").read())
    with open(flight.path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    victim = chunks[2]
    data[victim.chunk_start_offset + victim.chunk_length - 40] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = subprocess.run([PY, "-m", "tools", "analyze", str(bad)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "recover" in r.stderr  # CRCs are checked when reading
    out = tmp_path / "fixed.mcap"
    r = _run(str(bad), str(out))
    assert r.returncode == 1
    st = json.loads(r.stdout)
    assert st["lost_records"] == 1 and st["lost_bytes"] == victim.chunk_length
    with open(flight.path, "rb") as f:  # the oracle: the victim chunk's own messages, read from the intact file
        f.seek(victim.chunk_start_offset + 9)
        lost = [m for m in breakup_chunk(Chunk.read(ReadDataStream(f))) if isinstance(m, Message)]
    lost_keys = {(m.log_time, bytes(m.data)) for m in lost}
    expected = [x for x in _messages(flight.path) if (x[1], x[3]) not in lost_keys]
    assert len(lost) > 0 and _messages(str(out)) == expected


def test_killed_writer_keeps_everything_flushed(tmp_path):
    """A recording process and its MCAP writer killed with SIGKILL: every record older than the last flush
    comes back."""
    path = tmp_path / "k.mcap"
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {os.getcwd()!r})
        from companion.recorder import Recorder
        rec = Recorder({str(path)!r}, flush_interval_s=0.2)
        for i in range(500):
            rec.control({{"tick": i, "t_s": i * 0.02, "mode": "ENGAGED", "aileron_pwm": 1500, "stepped": True}}, time.time_ns(), i)
        time.sleep(1.0)  # several flush intervals: all 500 are on disk
        print("flushed", flush=True)
        i = 500
        while True:
            rec.control({{"tick": i, "t_s": i * 0.02, "mode": "ENGAGED", "aileron_pwm": 1500, "stepped": True}}, time.time_ns(), i)
            i += 1
            time.sleep(0.0005)
    """)
    p = subprocess.Popen([PY, "-c", script], stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert p.stdout.readline().strip() == "flushed"
        time.sleep(0.5)
        kill_ns = time.time_ns()
        os.killpg(p.pid, signal.SIGKILL)  # the process and its writer child: nobody finishes the file
        p.wait(10)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)
    r = subprocess.run([PY, "-m", "tools", "analyze", str(path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "recover" in r.stderr
    out = tmp_path / "fixed.mcap"
    r = _run(str(path), str(out))
    assert r.returncode in (0, 1), r.stderr
    kept = _messages(str(out))
    ticks = [json.loads(m[3])["tick"] for m in kept if m[0] == topics.CONTROL]
    assert ticks == list(range(len(ticks))) and len(ticks) >= 500  # contiguous from the start
    assert kept == _nonseeking(str(path))
    assert kept[-1][1] >= kill_ns - 1_000_000_000  # at most about a second lost (flush every 0.2 s)


def test_bad_input_exit_2(tmp_path, flight):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"definitely not mcap")
    r = _run(str(junk), str(tmp_path / "o.mcap"))
    assert r.returncode == 2 and "not an MCAP file" in r.stderr
    r = _run(flight.path, flight.path)
    assert r.returncode == 2 and "is the input file" in r.stderr
    assert recover.build_parser().format_help().count("Exit status") == 1
