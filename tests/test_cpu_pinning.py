"""tools.cpu: a lockstep flight's processes on one CPU, claimed so that two flights never share one.

The claims are real ``flock`` locks (in a directory of the test's own, so pytest's other workers'
flights do not take part), the pinning real ``sched_setaffinity``, checked on real child processes.
No CPU figure is asserted here: ``python -m tools.bench_baseline`` measures what pinning saves.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tools import cpu as cpumod
from tools.cpu import CpuClaim, claim_cpu, claim_for, parse_cpu_option

pytestmark = pytest.mark.skipif(not cpumod.supported(), reason="no sched_setaffinity on this platform")


@pytest.fixture(autouse=True)
def _own_locks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cpumod, "_lock_dir", lambda: str(tmp_path / "locks"))


def _allowed() -> list[int]:
    return sorted(os.sched_getaffinity(0))


def _child_affinity(claim: CpuClaim) -> set[int]:
    """The CPUs of a process started inside ``claim.pinned()``, as that process reads them itself."""
    with claim.pinned():
        out = subprocess.run([sys.executable, "-c", "import os, json; print(json.dumps(sorted(os.sched_getaffinity(0))))"],
                             capture_output=True, text=True, check=True).stdout
    return set(json.loads(out))


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_two_claims_take_two_cpus_and_a_closed_one_is_free_again() -> None:
    cpus = _allowed()
    claims = [claim_cpu(idle_sample_s=0.0) for _ in cpus]
    got = [c.cpu for c in claims]
    assert sorted(got) == cpus, got  # each CPU once, the highest first
    assert got[0] == cpus[-1]
    extra = claim_cpu(idle_sample_s=0.0)
    assert extra.cpu is None  # all held: the flight runs unpinned
    claims[0].close()
    again = claim_cpu(idle_sample_s=0.0)
    assert again.cpu == got[0]
    for c in [*claims[1:], again, extra]:
        c.close()


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_a_process_started_inside_pinned_runs_on_the_claimed_cpu_and_the_thread_is_restored() -> None:
    before = os.sched_getaffinity(0)
    with claim_cpu() as claim:
        assert claim.cpu is not None
        assert _child_affinity(claim) == {claim.cpu}
    assert os.sched_getaffinity(0) == before
    assert _child_affinity(CpuClaim(None, None)) == before  # no claim: inherited as it was


def test_a_claim_in_another_process_is_honoured() -> None:
    """The lock is the machine's, not this process's: a claim held by another process is skipped."""
    d = cpumod._lock_dir()
    code = ("import os, sys, fcntl; os.makedirs(sys.argv[1], exist_ok=True); "
            "fd = os.open(os.path.join(sys.argv[1], 'cpu%s.lock' % sys.argv[2]), os.O_CREAT | os.O_RDWR); "
            "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); sys.stdin.read()")
    top = _allowed()[-1]
    holder = subprocess.Popen([sys.executable, "-c", code, d, str(top)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with claim_cpu(idle_sample_s=0.0) as c:
            assert c.cpu != top
            assert c.cpu is None or c.cpu in _allowed()
    finally:
        assert holder.stdin is not None
        holder.stdin.close()
        holder.wait(10)
    with claim_cpu(idle_sample_s=0.0) as c:  # its process gone, the lock went with it
        assert c.cpu == top or len(_allowed()) < 2


def test_realtime_and_off_are_never_pinned_and_a_number_is_checked() -> None:
    assert claim_for("realtime", "auto").cpu is None
    assert claim_for("lockstep", "off").cpu is None
    cpu0 = _allowed()[0]
    with claim_for("lockstep", cpu0) as c:
        assert c.cpu == cpu0
    assert parse_cpu_option("AUTO") == "auto" and parse_cpu_option("off") == "off"
    assert parse_cpu_option(str(cpu0)) == cpu0
    with pytest.raises(ValueError, match="not a CPU this process may run on"):
        parse_cpu_option("4096")
    with pytest.raises(ValueError, match="auto, off or a CPU number"):
        parse_cpu_option("fast")


def test_sitl_refuses_a_cpu_it_cannot_use_naming_the_option() -> None:
    r = subprocess.run([sys.executable, "-m", "tools", "sitl", "--cpu", "4096", "--duration", "1", "--no-plot"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "--cpu" in r.stderr and "not a CPU" in r.stderr


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_a_helper_beside_the_pair_goes_back_to_the_cpus_the_flight_had() -> None:
    """plan's solver solves ahead while the flight flies on: a pinned flight's env names the CPUs it
    had, and protocol.process.leave_pinned_cpu moves the helper back onto them."""
    before = _allowed()
    with claim_cpu() as claim:
        env = claim.env()
        assert env == {"ROLLPILOT_FREE_CPUS": ",".join(map(str, before))}
        code = ("import os, json; from protocol.process import leave_pinned_cpu; a = sorted(os.sched_getaffinity(0)); "
                "leave_pinned_cpu(); print(json.dumps([a, sorted(os.sched_getaffinity(0))]))")
        with claim.pinned():
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                 env={**os.environ, **env}).stdout
    pinned, after = json.loads(out)
    assert pinned == [claim.cpu] and after == before
    assert CpuClaim(None, None).env() == {}


def test_a_claim_dropped_without_close_lets_its_cpu_go() -> None:
    import gc

    c = claim_cpu(idle_sample_s=0.0)
    cpu = c.cpu
    del c
    gc.collect()
    with claim_cpu(idle_sample_s=0.0) as again:
        assert again.cpu == cpu


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_apply_moves_a_running_process_and_an_empty_claim_moves_it_back() -> None:
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    try:
        with claim_cpu(idle_sample_s=0.0) as c:
            c.apply(child.pid)
            assert os.sched_getaffinity(child.pid) == {c.cpu}
        CpuClaim(None, None).apply(child.pid)
        assert os.sched_getaffinity(child.pid) == set(_allowed())
    finally:
        assert child.stdin is not None
        child.stdin.close()
        child.wait(10)


def test_the_idlest_free_cpu_is_taken(monkeypatch: pytest.MonkeyPatch) -> None:
    """Other work than flights keeps its CPU: of the free ones, the one idle longest over the sample."""
    samples = iter([{0: 100, 1: 100, 2: 100}, {0: 103, 1: 101, 2: 103}])  # 0 and 2 idler than 1
    monkeypatch.setattr(cpumod, "_idle_ticks", lambda: next(samples))
    assert cpumod._by_idleness([0, 1, 2], 0.0) == [2, 0, 1]  # ties: the highest numbered first
    monkeypatch.setattr(cpumod, "_idle_ticks", dict)  # no /proc/stat: the highest numbered first
    assert cpumod._by_idleness([0, 1, 2], 0.0) == [2, 1, 0]
