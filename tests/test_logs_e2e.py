"""The log tools on real lockstep SITL flights (plantsim and the companion over real UDP):

- offline replay of each controller reproduces every recorded command exactly; a changed parameter
  reports the first divergent tick;
- analyze's step info on a ``pi`` flight equals step info computed directly from the recorded arrays,
  and agrees with thesis Table 3.2.1 within 5 %;
- the flight's tlog is read by pymavlink and mavlogdump with the recording's counts, and survives
  export -> import -> export byte for byte;
- recover on a file from a companion killed with SIGKILL mid-flight keeps everything older than the
  last flush, and the result opens with the indexed reader.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader

try:
    import companion.controller  # noqa: F401
    import plantsim.cli  # noqa: F401
except ImportError as exc:  # pragma: no cover - while the plant or the controllers are not in the build
    pytest.skip(f"needs the SITL plant and the companion's controllers: {exc}", allow_module_level=True)

from protocol import topics
from protocol.codec import Codec
from tools.logs import analyze, recover, replay_offline, tlog
from tools.logs.metrics import step_metrics

PY = sys.executable
ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
MAVLOGDUMP = shutil.which("mavlogdump.py", path=os.path.dirname(PY))
DURATIONS = {"pi": 60.0, "pi-ffc-thesis": 15.0, "pi-ffc": 15.0}
CHANGED = {"pi": "kp=0.3", "pi-ffc-thesis": "L=50", "pi-ffc": "kp=0.3"}
TABLE_3_2_1 = {"rise_time_s": 8.39, "settling_time_s": 17.61, "undershoot_pct": 35.72}  # thesis, MATLAB stepinfo


def _start_flight(tmp_path_factory, name: str) -> tuple[subprocess.Popen, Path]:
    out = tmp_path_factory.mktemp(name)
    cmd = [PY, "-m", "tools", "sitl", "--controller", name, "--duration", f"{DURATIONS[name]:g}", "--no-plot",
           "--json", "--out", str(out), "--timeout", "150"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV), out


def _finish_flight(name: str, p: subprocess.Popen, out: Path) -> tuple[str, int]:
    """The flight's MCAP path and how many records its recorder dropped."""
    try:
        so, se = p.communicate(timeout=200)
    except subprocess.TimeoutExpired:
        p.kill()
        so, se = p.communicate()
    assert p.returncode == 0, f"{name}: {se[-3000:]}"
    dropped = int(((json.loads(so).get("companion") or {}).get("recorder") or {}).get("dropped", 0))
    return str(out / "flight.mcap"), dropped


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict[str, str]:
    """One lockstep flight per controller, flown in parallel by ``tools sitl``; name -> MCAP path.

    The companion's recorder drops records rather than stall the loop when its writer falls behind
    (``drop_when_busy``); a flight with drops cannot be replayed exactly past the first one, which
    is not what these tests are about, so such a flight is flown once more on its own.
    """
    started = {name: _start_flight(tmp_path_factory, name) for name in DURATIONS}
    paths = {}
    for name, (p, out) in started.items():
        path, dropped = _finish_flight(name, p, out)
        if dropped:
            path, dropped = _finish_flight(name, *_start_flight(tmp_path_factory, name))
            assert dropped == 0, f"{name}: the companion's recorder dropped {dropped} records twice"
        paths[name] = path
    return paths


def _tools(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "tools", *args], capture_output=True, text=True, timeout=timeout, env=ENV)


def _control_rows(path: str) -> list[dict]:
    """Oracle: the control records read with mcap's own reader and json."""
    with open(path, "rb") as f:
        return [json.loads(m.data) for _s, _c, m in make_reader(f).iter_messages(topics=[topics.CONTROL])]


@pytest.mark.parametrize("controller", list(DURATIONS))
def test_offline_replay_reproduces_every_command(flights, controller):
    res = replay_offline.replay_offline(flights[controller])
    stepped = [x for x in _control_rows(flights[controller]) if x["stepped"]]
    assert res.equal and res.first_divergence is None and res.mismatched_ticks == {}
    assert res.steps == len(stepped) > 0.9 * DURATIONS[controller] * 50
    assert res.describe_matches_metadata is True
    assert res.attitude_checked == len(stepped) and res.attitude_mismatches == 0
    assert res.tick_gaps == 0 and len(res.engagements) == 1
    if controller == "pi":  # and the command line says so, with exit status 0
        r = _tools("replay", flights[controller], "--offline", "--quiet")
        assert r.returncode == 0 and "every command equals the recorded one exactly" in r.stdout, r.stdout + r.stderr


@pytest.mark.parametrize("controller", list(DURATIONS))
def test_changed_parameter_reports_the_first_divergent_tick(flights, controller):
    name, value = CHANGED[controller].split("=")
    res = replay_offline.replay_offline(flights[controller], {name: float(value)})
    assert not res.equal
    d = res.first_divergence
    rows = {x["tick"]: x for x in _control_rows(flights[controller]) if x["stepped"]}
    # a controller reset to rest sees zero error until the reference moves: every gain gives 0 there,
    # so no tick before the step can differ (a property oracle)
    onset = min(t for t, x in rows.items() if x["reference_rad"] != 0.0)
    assert d.tick >= onset
    assert d.recorded == rows[d.tick][d.field] and d.replayed != d.recorded
    if controller == "pi":
        assert d.tick == onset  # kp is direct feed-through: the very first nonzero error shows it
        r = _tools("replay", flights[controller], "--offline", "--param", CHANGED[controller], "--quiet")
        assert r.returncode == 1 and f"FIRST DIVERGENCE at tick {d.tick}" in r.stdout, r.stdout + r.stderr


def test_replay_of_a_recording_with_dropped_ticks_says_where_exactness_ends(flights, tmp_path):
    """A copy of the pi flight without ten control records (as a recorder that dropped them leaves it)."""
    from mcap.writer import Writer

    src, dst = flights["pi"], tmp_path / "dropped.mcap"
    gone = set(range(1000, 1010))
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(out)
        w.start()
        sid = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in summary.schemas.values()}
        cid = {c.id: w.register_channel(c.topic, c.message_encoding, sid.get(c.schema_id, 0)) for c in summary.channels.values()}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        for _s, c, m in reader.iter_messages(log_time_order=False):
            if c.topic == topics.CONTROL and json.loads(m.data)["tick"] in gone:
                continue
            w.add_message(cid[c.id], m.log_time, m.data, m.publish_time)
        w.finish()
    res = replay_offline.replay_offline(str(dst))
    assert res.tick_gaps == 10 and res.first_missing_tick == 1000
    assert not res.equal and res.first_divergence.tick > 1000 and res.diverged_only_after_missing
    rep, _ = analyze.analyze_flight(str(dst))
    assert rep["recording"]["complete"] is False and rep["recording"]["missing"]["ticks"] == 10


def test_analyze_pi_step_info_matches_the_arrays_and_the_thesis(flights, tmp_path):
    r = _tools("analyze", flights["pi"], "--json", "--out", str(tmp_path / "an"), "--quiet")
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads(r.stdout)
    seg = next(s for s in rep["segments"] if s["kind"] == "step")
    got = seg["step"]["true_roll"]
    rows = [x for x in _control_rows(flights["pi"]) if x["stepped"]]
    t = np.array([x["t_s"] for x in rows])
    ref = np.array([x["reference_rad"] for x in rows])
    roll = np.array([x["roll_rad"] for x in rows])
    i0 = int(np.nonzero(ref)[0][0])
    direct = step_metrics(t[i0:], roll[i0:], ref[i0])
    for k in ("rise_time_s", "settling_time_s", "overshoot_pct", "undershoot_pct", "final_value"):
        assert got[k] == direct[k], k
    for k, v in TABLE_3_2_1.items():
        assert got[k] == pytest.approx(v, rel=0.05), (k, got[k], v)
    assert rep["links"] and all(k["lost"] == 0 for k in rep["links"])  # loopback lockstep loses nothing
    assert rep["timing"]["period_error"]["n"] == 0  # lockstep: no deadlines
    assert rep["timing"]["latency"]["n"] == len(rows)
    for png in ("roll.png", "aileron.png", "timing.png"):
        assert (tmp_path / "an" / png).stat().st_size > 1000


def test_analyze_reports_the_augmented_output_apart(flights):
    r = _tools("analyze", flights["pi-ffc-thesis"], "--json", "--quiet")
    rep = json.loads(r.stdout)
    seg = next(s for s in rep["segments"] if s["kind"] == "step")
    assert "augmented" in seg["step"] and "true_roll" in seg["step"]
    assert abs(seg["step"]["true_roll"]["final_value"]) < 0.05  # the thesis's trap: the aircraft barely rolls
    assert "not the aircraft's roll angle" in rep["augmented_note"]


def test_flight_tlog_read_by_pymavlink_and_mavlogdump_and_round_trips(flights, tmp_path):
    a, b, c = tmp_path / "a.tlog", tmp_path / "b.mcap", tmp_path / "c.tlog"
    assert _tools("tlog", "export", flights["pi-ffc"], str(a), "--quiet").returncode == 0
    frames = [fr for _, _, fr in tlog.mcap_frames(flights["pi-ffc"])]
    codec, expected = Codec(0, 0), Counter()
    for fr in frames:
        for x in codec.feed(fr):
            expected[x.name] += 1
    script = ("import sys, json, collections\nfrom pymavlink import mavutil\n"
              "m = mavutil.mavlink_connection(sys.argv[1]); c = collections.Counter()\n"
              "while True:\n    x = m.recv_msg()\n    if x is None: break\n    c[x.get_type()] += 1\n"
              "print(json.dumps(c))\n")
    r = subprocess.run([PY, "-c", script, str(a)], capture_output=True, text=True, timeout=60, env=ENV)
    assert Counter(json.loads(r.stdout)) == expected
    r = subprocess.run([PY, MAVLOGDUMP, "--format", "json", "--no-bad-data", str(a)], capture_output=True, text=True,
                       timeout=60, env=ENV)
    assert Counter(json.loads(x)["meta"]["type"] for x in r.stdout.splitlines() if x.strip()) == expected
    assert _tools("tlog", "import", str(a), str(b), "--quiet").returncode == 0
    assert _tools("tlog", "export", str(b), str(c), "--quiet").returncode == 0
    assert a.read_bytes() == c.read_bytes()
    rep = json.loads(_tools("analyze", str(b), "--json", "--quiet").stdout)
    assert rep["file"]["source"] == "tlog import" and rep["unknown"]


def _messages(path: str) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary() is not None
        return [(c.topic, m.log_time, bytes(m.data)) for _s, c, m in reader.iter_messages(log_time_order=False)]


@pytest.mark.parametrize("victim", ["companion and its writer", "companion alone"])
def test_recover_after_sigkill_mid_flight(tmp_path, udp_port, victim):
    port = udp_port
    path = tmp_path / "killed.mcap"
    comp = subprocess.Popen(
        [PY, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "lockstep", "--controller", "pi",
         "--duration", "3000", "--record", str(path), "--connect-timeout", "30", "--quiet"],
        env=ENV, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    plant = None
    try:
        time.sleep(0.5)  # the listener must be up first
        plant = subprocess.Popen([PY, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", "--clock",
                                  "lockstep", "--period", "0.02", "--model", "thesis-roll", "--seed", "0", "--quiet"],
                                 env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while (not path.exists() or path.stat().st_size < 100_000) and time.monotonic() < deadline:
            assert comp.poll() is None, comp.stderr.read()
            time.sleep(0.1)
        time.sleep(0.7)  # mid-flight, more than a flush interval after the file has grown
        kill_ns = time.time_ns()
        if victim == "companion alone":
            os.kill(comp.pid, signal.SIGKILL)
        else:
            os.killpg(comp.pid, signal.SIGKILL)
        comp.wait(10)
    finally:
        if comp.poll() is None:
            os.killpg(comp.pid, signal.SIGKILL)
            comp.wait(10)
        if plant is not None:
            plant.terminate()
            try:
                plant.wait(10)
            except subprocess.TimeoutExpired:
                plant.kill()
    # the companion's writer process (same process group) sees its pipe close and may still be finishing
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            os.killpg(comp.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    fixed = tmp_path / "fixed.mcap"
    st = recover.recover(str(path), str(fixed))
    kept = _messages(str(fixed))  # opens with mcap's indexed reader
    oracle = []
    with open(path, "rb") as f:
        try:
            for _s, c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                oracle.append((c.topic, m.log_time, bytes(m.data)))
        except Exception:  # the crashed file ends mid-record
            pass
    assert kept == oracle and st.messages_kept == len(kept)
    ticks = [json.loads(d)["tick"] for tp, _, d in kept if tp == topics.CONTROL]
    assert ticks == list(range(1, len(ticks) + 1)) and len(ticks) > 100  # nothing missing before the cut
    last = max(lt for _, lt, _ in kept)
    assert last >= kill_ns - 1_000_000_000, (kill_ns - last) / 1e9  # flushed at least every 0.5 s
    if victim == "companion alone":  # its writer finished the file: nothing lost at all
        assert st.complete_input and not st.lost_anything
    # and the recovered flight replays exactly, up to where it ends
    res = replay_offline.replay_offline(str(fixed))
    assert res.equal and res.steps == len(ticks)


def _flown_s(path: Path) -> float:
    """The newest control record's time since engage [s] in a recording still being written (its
    writer flushes at least every 0.5 s; the file ends mid-record)."""
    t = -1.0
    try:
        with open(path, "rb") as f:
            for _s, c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                if c.topic == topics.CONTROL:
                    t = max(t, float(json.loads(m.data).get("t_s") or -1.0))
    except Exception:  # the file ends mid-record, or has no header yet
        pass
    return t


def test_replay_across_a_failsafe_and_re_engagement(tmp_path, udp_port):
    """The plant stalls (SIGSTOP) longer than the ATTITUDE timeout: the companion releases, the autopilot
    comes back, is configured afresh, and the companion re-engages automatically, its controller
    resuming as it stopped. The replay resets at the first engagement and resumes at the second as
    the companion did, and reproduces every command."""
    path = tmp_path / "reengaged.mcap"
    comp = subprocess.Popen(
        [PY, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{udp_port}", "--clock", "lockstep", "--controller",
         "pi", "--duration", "40", "--record", str(path), "--connect-timeout", "30"],
        env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plant = None
    try:
        time.sleep(0.5)
        plant = subprocess.Popen([PY, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{udp_port}", "--clock",
                                  "lockstep", "--period", "0.02", "--seed", "0", "--quiet"], env=ENV)
        deadline = time.monotonic() + 30
        for line in comp.stderr:  # bounded: the companion gives up after --connect-timeout 30 s
            if "-> ENGAGED" in line or time.monotonic() > deadline:
                break
        # flying, past the step (1 s after engaging) and its non-minimum-phase dip, by the flight's
        # own clock, whatever the load: pi's error peaks 2.3 s after the step, and a window the
        # failsafe cuts while the dip still deepens reads "diverged" (its last quarter's error is
        # past every earlier one); a loaded machine used to land the pause there (at 2-3.5 s)
        while _flown_s(path) < 5.0 and time.monotonic() < deadline and comp.poll() is None:
            time.sleep(0.05)
        plant.send_signal(signal.SIGSTOP)
        time.sleep(2.5)  # > the 2 s lockstep ATTITUDE timeout
        plant.send_signal(signal.SIGCONT)
        _, err = comp.communicate(timeout=60)
    finally:
        if comp.poll() is None:
            comp.kill()
            comp.wait(10)
        if plant is not None:
            plant.send_signal(signal.SIGCONT)
            plant.terminate()
            try:
                plant.wait(10)
            except subprocess.TimeoutExpired:
                plant.kill()
    # the plant stood still through the failsafe and the controller resumes as it stopped: the
    # flight goes on as if uninterrupted, to its duration, without a protection release
    assert comp.returncode == 0, err[-2000:]
    assert "protection" not in err, err[-2000:]
    res = replay_offline.replay_offline(str(path))
    assert len(res.engagements) == 2, [e.log_time_ns for e in res.engagements]
    first, second = res.engagements
    assert not first.resumed and second.resumed
    assert first.u0_rad == 0.0 and second.servo_pwm is not None and second.servo_pwm != 1500
    assert second.u0_rad == second.rc.norm_from_pwm(second.servo_pwm) * math.radians(21.5)
    assert res.equal and res.tick_gaps == 0, res.first_divergence
    rep, _ = analyze.analyze_flight(str(path))
    assert rep["events"]["engagements"] == 2 and rep["events"]["failsafes"] >= 1
    # each engagement on its own: the step of the first is cut short by the failsafe, never merged
    # with the second; the figure series break (NaN) between them
    engs = rep["engagements"]
    assert len(engs) == 2 and "FAILSAFE" in engs[0]["ended_by"] and not engs[0]["completed"]
    assert "duration reached" in engs[1]["ended_by"] and engs[1]["completed"]
    steps = [s for s in rep["segments"] if "amplitude_deg" in s["step"]]
    assert steps and all(s["engagement"] == 0 for s in steps)
    assert steps[0]["step"]["true_roll"]["verdict"] in ("released early", "tracked"), (steps[0], err[-3000:])
    assert {s["engagement"] for s in rep["segments"]} == {0, 1}
    _, series = analyze.analyze_flight(str(path))
    assert int(np.isnan(series["t_s"]).sum()) == 1 and series["_engaged_at"] == [engs[1]["t_start_s"]]
    from tools.logs.columns import read_flight
    from tools.logs.metrics import flight_step_metrics

    st = flight_step_metrics(read_flight(str(path)))
    assert st["engagements"] == 2 and st["engagement"]["index"] == 0 and "FAILSAFE" in st["engagement"]["ended_by"]


def test_replay_of_a_flight_ended_by_the_envelope_is_exact(tmp_path):
    """kp = -0.5 runs the roll away and the envelope releases on one tick (mode PROTECTED, PWM 0 sent
    although the controller stepped): the replay expects the release on that tick, and every other
    command equal."""
    out = tmp_path / "run"
    p = subprocess.run([PY, "-m", "tools", "sitl", "--controller", "pi", "--param", "kp=-0.5", "--duration", "20",
                        "--no-plot", "--out", str(out), "--timeout", "120"], env=ENV, capture_output=True, text=True,
                       timeout=180)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["companion_exit"] == 4, p.stderr[-2000:]
    res = replay_offline.replay_offline(str(out / "flight.mcap"))
    assert res.protected_ticks == 1
    assert res.equal, res.first_divergence
