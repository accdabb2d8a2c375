"""Recorder: valid indexed MCAP, every JSON message validates against its own schema, counts add up,
NaN recorded as null, and a killed writer leaves what was flushed readable in file order."""

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import jsonschema
from mcap.reader import NonSeekingReader, make_reader

from companion.recorder import Recorder
from protocol import topics
from protocol.codec import Codec
from protocol.mavlink import dialect as d


def _frames(n):
    a, b = Codec(1, 1), Codec(255, 191)
    out = []
    for i in range(n):
        out += b.feed(a.encode(d.MAVLink_attitude_message(i * 20, 0.01 * i, 0, 0, 0, 0, 0)))
    out += b.feed(b"\xfd\x09garbage")  # one rejected
    return out


def test_recording_is_valid_and_complete(tmp_path):
    path = str(tmp_path / "r.mcap")
    rec = Recorder(path)
    frames = _frames(50)
    for i, f in enumerate(frames):
        rec.rx(f, 1_000_000_000 + i)
    codec = Codec(255, 191)
    for i in range(50):
        m = d.MAVLink_rc_channels_override_message(1, 1, *([1500 + i] + [65535] * 17))
        rec.tx(m, codec.encode(m), 2_000_000_000 + i)
        rec.control({"tick": i, "t_s": i * 0.02, "mode": "ENGAGED", "aileron_pwm": 1500 + i, "stepped": True,
                     "augmented_rad": math.nan, "terms": {"p": 0.1, "i": math.inf}}, 2_000_000_000 + i, i)
    rec.metadata(topics.CONFIG_METADATA, {"config": "{}"})
    rec.close()
    assert rec.stats.dropped == 0 and rec.stats.error is None

    counts = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == rec.stats.written
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding == "json":
                doc = json.loads(message.data)
                jsonschema.validate(doc, json.loads(schema.data))
                if channel.topic == topics.CONTROL:
                    assert doc["augmented_rad"] is None and doc["terms"]["i"] is None
        assert [m.name for m in reader.iter_metadata()] == [topics.CONFIG_METADATA]
    assert counts["mavlink/rx/ATTITUDE"] == 50 and counts[topics.RAW_RX] == 50
    assert counts["mavlink/tx/RC_CHANNELS_OVERRIDE"] == 50 and counts[topics.RAW_TX] == 50
    assert counts[topics.CONTROL] == 50 and counts[topics.REJECTED_RX] == 1


def test_unwritable_path_fails_at_start(tmp_path):
    import pytest

    with pytest.raises(OSError):
        Recorder(str(tmp_path / "no" / "such" / "dir" / "r.mcap"))


def test_killed_writer_keeps_flushed_data(tmp_path):
    path = tmp_path / "k.mcap"
    script = textwrap.dedent(f"""
        import time, sys
        sys.path.insert(0, {os.getcwd()!r})
        from companion.recorder import Recorder
        rec = Recorder({str(path)!r}, flush_interval_s=0.2)
        i = 0
        t0 = time.monotonic()
        while True:
            rec.control({{"tick": i, "t_s": 0.0, "mode": "ENGAGED", "aileron_pwm": 1500, "stepped": True}}, time.time_ns(), i)
            i += 1
            if i == 200:
                print("200", flush=True)
            time.sleep(0.001)
    """)
    # the companion and its writer process both die (kill the process group): a crashed file
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, start_new_session=True)
    assert p.stdout.readline().strip() == "200"
    time.sleep(0.8)  # several flush intervals
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(5)
    n = 0
    with open(path, "rb") as f:
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += 1
        except Exception:  # the file ends mid-record: everything before it was read
            pass
    assert n >= 200, n


def test_parent_killed_alone_writer_finishes_the_file(tmp_path):
    """SIGKILL of the companion alone: its writer sees the pipe close and writes a complete, indexed file."""
    path = tmp_path / "p.mcap"
    script = textwrap.dedent(f"""
        import time, sys
        sys.path.insert(0, {os.getcwd()!r})
        from companion.recorder import Recorder
        rec = Recorder({str(path)!r})
        for i in range(500):
            rec.control({{"tick": i, "t_s": 0.0, "mode": "ENGAGED", "aileron_pwm": 1500, "stepped": True}}, time.time_ns(), i)
        print("done", flush=True)
        time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "done"
    p.kill()
    p.wait(5)
    deadline = time.monotonic() + 10
    summary = None
    while time.monotonic() < deadline:
        try:
            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
            if summary is not None:
                break
        except Exception:
            pass
        time.sleep(0.1)
    assert summary is not None and summary.statistics.message_count == 500


def test_gathered_records_are_handed_over_every_gather_s_and_all_at_close(tmp_path):
    path = str(tmp_path / "g.mcap")
    rec = Recorder(path, gather=True, gather_s=3600.0)
    writes = []
    real = rec._write_all
    rec._write_all = lambda data: (writes.append(len(data)), real(data))  # type: ignore[method-assign]
    for i in range(100):
        rec.control({"tick": i, "t_s": i * 0.02, "mode": "ENGAGED", "aileron_pwm": 1500, "stepped": True}, i, i)
        rec.commit()
    assert writes == []  # within gather_s: held
    rec._handed_over -= 3600.0
    rec.commit()
    assert len(writes) == 1  # one write for the 100 records
    for i in range(100, 150):
        rec.control({"tick": i, "t_s": i * 0.02, "mode": "ENGAGED", "aileron_pwm": 1500, "stepped": True}, i, i)
        rec.commit()
    rec.flush()  # a flush hands over whatever the time
    assert len(writes) == 2
    rec.control({"tick": 150, "t_s": 3.0, "mode": "ENGAGED", "aileron_pwm": 1500, "stepped": True}, 150, 150)
    rec.close()  # and so does close
    with open(path, "rb") as f:
        ticks = [json.loads(m.data)["tick"] for _s, c, m in make_reader(f).iter_messages() if c.topic == topics.CONTROL]
    assert ticks == list(range(151)) and rec.stats.dropped == 0


def test_the_writer_is_forked_only_from_a_process_of_one_thread() -> None:
    # a thread threading never sees (a library's own pool: here a raw _thread one) makes a fork
    # unsafe as a threading.Thread does; the OS's count sees both (Python 3.12 warns on such a fork)
    import subprocess
    import sys

    code = ("import _thread, threading, time\n"
            "from companion._fork import single_threaded\n"
            "alone = single_threaded()\n"
            "_thread.start_new_thread(time.sleep, (5,))\n"
            "time.sleep(0.1)\n"
            "print(alone, single_threaded(), threading.active_count())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "False", "1"]
