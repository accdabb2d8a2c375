"""`tools sitl --start fork|exec`: the flight's two processes as forks of the tool, or as fresh interpreters.

A forked flight must be the same flight: the same ATTITUDE roll, sample for sample, the same
control records, the same recording layout; the summary says how it started and what each
process cost (wait4). Interrupted, a forked flight leaves no process behind and a readable file.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from protocol import topics
from protocol.recording import message_topic
from tools.logs.columns import read_columns

ATTITUDE = message_topic("rx", "ATTITUDE")


def _fly(out: Path, start: str, *extra: str) -> dict:
    cmd = [sys.executable, "-m", "tools", "sitl", "--controller", "pi-ffc", "--duration", "20", "--no-plot",
           "--json", "--out", str(out), "--start", start, "--noise-deg", "0.05", "--seed", "3", *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


@pytest.fixture(scope="module")
def both(tmp_path_factory) -> dict[str, dict]:
    return {s: _fly(tmp_path_factory.mktemp(s), s) for s in ("fork", "exec")}


def test_forked_and_execd_flights_are_the_same_flight(both: dict[str, dict]) -> None:
    rolls, ctl = {}, {}
    for start, s in both.items():
        assert s["start"] == start
        f = read_columns(s["mcap"], decode=[topics.CONTROL, ATTITUDE])
        att, c = f.topic(ATTITUDE), f.topic(topics.CONTROL)
        assert att is not None and c is not None
        rolls[start] = np.asarray(att["roll"])
        ctl[start] = {k: np.asarray(c[k]) for k in ("reference_rad", "roll_rad", "aileron_rad", "augmented_rad")}
    assert rolls["fork"].size > 1000
    np.testing.assert_array_equal(rolls["fork"], rolls["exec"])  # lockstep, one seed: the same samples
    for k in ctl["fork"]:
        np.testing.assert_array_equal(ctl["fork"][k], ctl["exec"][k])
    assert both["fork"]["step"]["true_roll"] == both["exec"]["step"]["true_roll"]
    rec = {s: both[s]["companion"]["recorder"] for s in both}
    # the same topics (the handshake's retries before engagement go by the wall clock: their counts may differ)
    assert set(rec["fork"]["topics"]) == set(rec["exec"]["topics"]) and rec["fork"]["dropped"] == 0


def test_the_summary_gives_each_process_s_cpu(both: dict[str, dict]) -> None:
    for s in both.values():
        cpu = s["cpu_s"]
        assert cpu is not None and set(cpu) >= {"plant", "companion_and_writer", "writer", "all"}
        assert 0 < cpu["writer"] < cpu["companion_and_writer"]  # the writer is a child the companion reaps
        assert cpu["plant"] > 0 and abs(cpu["all"] - cpu["plant"] - cpu["companion_and_writer"]) < 1e-9


def test_a_pinned_flight_s_writer_stays_on_the_pair_s_cpu(both: dict[str, dict]) -> None:
    """The recorder's writer works on the lockstep pair's one CPU (a fifth less CPU per flight than
    beside it on another one), forked or exec'd; an unpinned flight's writer is left where it was."""
    for s in both.values():
        cpus = s["companion"]["recorder"]["writer_cpus"]
        if sys.platform.startswith("linux"):
            assert cpus == ([s["cpu"]] if s["cpu"] is not None else sorted(os.sched_getaffinity(0)))


def test_the_writer_goes_beside_the_pair_when_asked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """ROLLPILOT_WRITER_BESIDE (the flight bench's comparison): the writer back on the CPUs the
    flight had, as it was before it stayed on the pair's."""
    if not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two CPUs and Linux's affinity")
    monkeypatch.setenv("ROLLPILOT_WRITER_BESIDE", "1")
    s = _fly(tmp_path / "beside", "fork")
    if s["cpu"] is None:
        pytest.skip("no CPU was free to pin the flight to")
    assert s["companion"]["recorder"]["writer_cpus"] == sorted(os.sched_getaffinity(0))


def test_the_text_summary_says_how_it_started(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "tools", "sitl", "--controller", "pi", "--duration", "3", "--no-plot",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("CPU: "))
    assert "forked" in line and "plant" in line and "companion" in line


def _session_members(sid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                out.append(int(d))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("start,sig", [("fork", signal.SIGINT), ("fork", signal.SIGTERM), ("fork", signal.SIGKILL),
                                       ("exec", signal.SIGKILL)])
def test_an_interrupted_flight_leaves_nothing_behind(tmp_path: Path, start: str, sig: int) -> None:
    # real time, so that the flight is still flying when the signal comes; Ctrl-C reaches the whole
    # process group, as a terminal sends it; SIGTERM the tool alone, as a supervisor might; SIGKILL
    # the tool alone: its forks are told (PR_SET_PDEATHSIG) and the companion closes its recording
    p = subprocess.Popen([sys.executable, "-m", "tools", "sitl", "--clock", "realtime", "--controller", "pi",
                          "--duration", "60", "--no-plot", "--out", str(tmp_path), "--start", start],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    mcap = tmp_path / "flight.mcap"
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and (not mcap.exists() or mcap.stat().st_size < 20_000):
        time.sleep(0.1)
    members = _session_members(p.pid)
    assert len(members) >= 3, "the tool, the companion (its writer) and the plant"
    names = set()
    for m in members:
        try:
            names.add(Path(f"/proc/{m}/comm").read_text().strip())
        except OSError:  # gone since the listing
            pass
    if start == "fork":
        assert {"companion", "plantsim"} <= names, names  # forks keep the tool's command line, not its name
    if sig == signal.SIGINT:
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
    p.communicate(timeout=60)
    t_end = time.monotonic() + 20
    while _session_members(p.pid) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert _session_members(p.pid) == []
    f = read_columns(str(mcap), decode=[topics.CONTROL])
    c = f.topic(topics.CONTROL)
    # what was flown is in the file, readable: at least the first chunk the test waited for (20 kB,
    # about 1 s of a real-time flight at 50 Hz), however soon the signal came after it
    assert c is not None and len(c["t_s"]) >= 25


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_stop_while_the_flight_starts_leaves_nothing_behind(tmp_path: Path) -> None:
    # SIGTERM as soon as the companion exists: before it binds its port, or flies, whichever comes
    p = subprocess.Popen([sys.executable, "-m", "tools", "sitl", "--controller", "pi", "--duration", "60", "--no-plot",
                          "--out", str(tmp_path), "--clock", "realtime"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and len(_session_members(p.pid)) < 2:
        time.sleep(0.005)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "sitl: interrupted" in err
    t_end = time.monotonic() + 20
    while _session_members(p.pid) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert _session_members(p.pid) == []


def test_main_in_a_process_that_goes_on_leaves_its_signal_handler_as_it_was(tmp_path: Path) -> None:
    import threading

    from tools import sitl

    before = signal.getsignal(signal.SIGTERM)
    argv = ["--controller", "pi", "--duration", "2", "--no-plot", "--json"]
    assert sitl.main([*argv, "--out", str(tmp_path / "main")]) == 0
    assert signal.getsignal(signal.SIGTERM) is before
    # from a thread (no handler may be set there; the process has threads, so the flight is exec'd)
    res: list[int] = []
    th = threading.Thread(target=lambda: res.append(sitl.main([*argv, "--out", str(tmp_path / "thread")])))
    th.start()
    th.join(180)
    assert res == [0]
    s = json.loads((tmp_path / "thread" / "summary.json").read_text())
    assert s["start"] == "exec" and s["cpu_s"]["all"] > 0


def test_a_companion_that_refuses_its_options_exits_2_and_no_plant_starts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                           capfd: pytest.CaptureFixture[str]) -> None:
    """The companion exits before it listens (its options refused): the tool says so and exits with
    the companion's 2, and never starts a plant that would wait for a peer that is not there."""
    from tools import sitl

    real_commands, real_start = sitl.flight_commands, sitl.start_program
    started: list[list[str]] = []

    def refused(args, port, mcap_path):  # a real companion, given an option it does not have
        comp, plant = real_commands(args, port, mcap_path)
        return [*comp, "--no-such-option"], plant

    def start(cmd, env, **kw):
        started.append(cmd)
        return real_start(cmd, env, **kw)

    monkeypatch.setattr(sitl, "flight_commands", refused)
    monkeypatch.setattr(sitl, "start_program", start)
    for how in ("fork", "exec"):
        started.clear()
        code = sitl.main(["--controller", "pi", "--duration", "2", "--no-plot", "--start", how,
                          "--out", str(tmp_path / how)])
        err = capfd.readouterr().err
        assert code == 2, err
        assert "the companion exited with status 2 before the flight started" in err
        assert "--no-such-option" in err  # the companion's own error, above the tool's
        assert len(started) == 1 and "companion" in " ".join(started[0])  # no plant
