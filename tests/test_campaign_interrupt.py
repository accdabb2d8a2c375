"""Ctrl-C during a campaign, as a terminal sends it (SIGINT to the whole process group), on one
worker and on a pool of two: the first stops starting flights and lets the running ones finish, a
second cancels them; either way the campaign exits within seconds, writes every finished row, and
leaves no process behind (pool workers, launchers, plants, companions: found by a marker in their
environment, which every descendant inherits). And --resume refuses another campaign's directory.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from procs import ENV

from tools.campaign.results import read_csv

SPEC = """\
duration_s = 60
[grid]
seed = [0, 1, 2, 3, 4, 5]
"""


def _ours(mark: str) -> list[str]:
    """Command lines of live processes whose environment carries ``mark``."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            env = Path(f"/proc/{pid}/environ").read_bytes()
            if mark.encode() not in env:
                continue
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        if stat.split(") ", 1)[-1].startswith("Z"):
            continue  # a zombie is already gone, waiting to be reaped by its parent
        found.append(f"{pid}: {cmd}")
    return found


def _start(tmp_path: Path, workers: int) -> tuple[subprocess.Popen, Path, str]:
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    mark = f"ROLLPILOT_TEST_MARK={uuid.uuid4().hex}"
    env = dict(ENV, ROLLPILOT_TEST_MARK=mark.split("=", 1)[1])
    p = subprocess.Popen([sys.executable, "-m", "tools", "campaign", str(spec), "--out", str(out), "--workers",
                          str(workers), "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env, start_new_session=True)  # its own process group, as a shell job has
    return p, out, mark


def _wait_flying(out: Path, p: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Until a flight's recording is being written (the hidden per-attempt file)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if list((out / "runs").glob(".*.mcap")) if (out / "runs").exists() else []:
            return
        assert p.poll() is None, p.communicate()
        time.sleep(0.02)
    raise AssertionError("no flight started")


def _journal(out: Path) -> list[dict]:
    j = out / "results.jsonl"
    return [json.loads(line) for line in j.read_text().splitlines()] if j.exists() else []


def _no_process_left(mark: str) -> None:
    end = time.monotonic() + 5.0  # (a flight told to stop by its launcher's death takes a moment)
    left = _ours(mark)
    while left and time.monotonic() < end:
        time.sleep(0.1)
        left = _ours(mark)
    for line in left:  # a failing run leaves nothing flying on the machine either
        try:
            os.kill(int(line.split(":", 1)[0]), signal.SIGKILL)
        except (OSError, ValueError):
            pass
    assert not left, "left behind:\n" + "\n".join(left)


@pytest.mark.parametrize("workers", [1, 2])
def test_one_ctrl_c_lets_the_running_flights_finish_and_starts_no_more(tmp_path, workers):
    p, out, mark = _start(tmp_path, workers)
    try:
        _wait_flying(out, p)
        os.killpg(p.pid, signal.SIGINT)
        t_int = time.monotonic()
        stdout, stderr = p.communicate(timeout=120)
        took = time.monotonic() - t_int
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    print(f"\n--workers {workers}, one Ctrl-C: exit {p.returncode} after {took:.1f} s; {stderr.strip().splitlines()[-1]}")
    assert p.returncode == 130 and "Traceback" not in stderr, stderr
    assert "starting no more flights; letting the" in stderr and "finish" in stderr
    rows = _journal(out)
    # the flights that were running finished (no more started): ok rows, in the journal and the table
    assert 1 <= len(rows) <= workers and all(r["status"] == "ok" for r in rows), rows
    assert sorted(r["run_id"] for r in read_csv(out / "results.csv")) == sorted(r["run_id"] for r in rows)
    assert all((out / r["mcap"]).stat().st_size > 0 for r in rows)
    assert "--resume flies the other" in stderr
    _no_process_left(mark)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_second_ctrl_c_cancels_the_running_flights_within_seconds(tmp_path, workers):
    p, out, mark = _start(tmp_path, workers)
    try:
        _wait_flying(out, p)
        os.killpg(p.pid, signal.SIGINT)
        time.sleep(0.5)
        os.killpg(p.pid, signal.SIGINT)
        t_int = time.monotonic()
        stdout, stderr = p.communicate(timeout=60)
        took = time.monotonic() - t_int
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    print(f"\n--workers {workers}, two Ctrl-C: exit {p.returncode} after {took:.1f} s")
    assert p.returncode == 130 and "Traceback" not in stderr, stderr
    assert "cancelling the running flights" in stderr
    assert took < 15.0  # seconds, not the flights' length (and not for good)
    rows = _journal(out)
    assert all(r["status"] == "ok" for r in rows)  # a cancelled flight is no row: --resume flies it
    assert (out / "results.csv").exists()
    _no_process_left(mark)


def test_resume_refuses_another_campaigns_directory(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.jsonl").write_text(json.dumps({"run_id": "0123456789ab", "status": "ok"}) + "\n")
    spec = tmp_path / "b.toml"
    spec.write_text("duration_s = 10\n")
    r = subprocess.run([sys.executable, "-m", "tools", "campaign", str(spec), "--out", str(out), "--resume"],
                       capture_output=True, text=True, env=ENV, timeout=60)
    assert r.returncode == 2 and "--resume" in r.stderr and "not runs of" in r.stderr, r.stderr
    assert not (out / "runs").exists()  # nothing flown


def test_a_campaign_killed_outright_leaves_no_exec_d_flight_behind(tmp_path):
    """--launch exec starts each flight as two python -m processes of their own sessions (no Ctrl-C
    reaches them): SIGKILL to the campaign alone, nothing of its is left flying."""
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    mark = uuid.uuid4().hex
    p = subprocess.Popen([sys.executable, "-m", "tools", "campaign", str(spec), "--out", str(out), "--workers", "1",
                          "--launch", "exec", "--no-plots"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True, env=dict(ENV, ROLLPILOT_TEST_MARK=mark), start_new_session=True)
    try:
        _wait_flying(out, p)
        end = time.monotonic() + 20
        while not (any("companion" in c for c in _ours(mark)) and any("plantsim" in c for c in _ours(mark))):
            assert time.monotonic() < end, _ours(mark)  # the plant starts once the companion listens
            time.sleep(0.05)
        os.kill(p.pid, signal.SIGKILL)  # the campaign's process only, not its group
        p.wait(30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    _no_process_left(mark)
