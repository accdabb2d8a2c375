"""Campaigns end to end: real lockstep flights (plantsim + companion processes on loopback UDP, one
MCAP each) on one worker, a process pool and a real Dask scheduler + worker pair; failed runs,
--resume, malformed specs. Flights are 10-20 s of simulated time so the module stays lean."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.procs import ENV
from tools.campaign.cli import main as campaign_main
from tools.campaign.flight import ROW_COLUMNS, WALL_CLOCK_COLUMNS
from tools.campaign.results import read_csv
from tools.campaign.spec import SpecError, parse_spec, plant_has_option, run_id

GRID = """\
duration_s = 20
noise_deg = 0.05

[grid]
controller = ["pi", "pi-ffc"]
seed = [0, 1]
"""


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def _deterministic(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory) -> list[dict[str, str]]:
    tmp = tmp_path_factory.mktemp("one")
    spec = _write(tmp, "grid.toml", GRID)
    assert campaign_main([str(spec), "--out", str(tmp / "out"), "--workers", "1", "--no-plots"]) == 0
    return read_csv(tmp / "out" / "results.csv")


def test_one_worker_rows_are_real_flights(one_worker, tmp_path_factory):
    rows = one_worker
    assert len(rows) == 4 and list(rows[0]) == list(ROW_COLUMNS)
    # grid order: the product of the keys as written (controller outer, seed inner)
    assert [(r["controller"], r["seed"]) for r in rows] == [("pi", "0"), ("pi", "1"), ("pi-ffc", "0"), ("pi-ffc", "1")]
    for r in rows:
        assert r["status"] == "ok", r["error"]
        assert r["companion_exit"] == "0"
        # 20 s after engage at 50 Hz: 1000 controller steps (property of lockstep: one per ATTITUDE)
        assert int(r["ticks"]) == 1000
        assert 0.0 < float(r["aileron_peak_deg"]) <= 21.5  # thesis Table 2.1.2 limit
    # the true roll of either controller dips the wrong way first (RHP zero at 0.2497): undershoot > 0
    assert all(float(r["undershoot_pct"]) > 5.0 for r in rows)
    # noise seeds differ, so the figures of two seeds of one controller differ
    assert rows[0]["undershoot_pct"] != rows[1]["undershoot_pct"]


def test_pool_gives_identical_results(one_worker, tmp_path):
    spec = _write(tmp_path, "grid.toml", GRID)
    assert campaign_main([str(spec), "--out", str(tmp_path / "out"), "--workers", "2", "--no-plots"]) == 0
    assert _deterministic(read_csv(tmp_path / "out" / "results.csv")) == _deterministic(one_worker)


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    port = _free_tcp_port()
    addr = f"tcp://127.0.0.1:{port}"
    bin_dir = Path(sys.executable).parent
    sched = subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
    worker = None
    try:
        worker = subprocess.Popen([str(bin_dir / "dask"), "worker", addr, "--nworkers", "2", "--nthreads", "1",
                                   "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
        client = distributed.Client(addr, timeout="60s")
        client.wait_for_workers(2, timeout=60)
        client.close()
        yield addr
    finally:
        for p in (worker, sched):
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


def test_dask_cluster_gives_identical_results(one_worker, dask_cluster, tmp_path):
    spec = _write(tmp_path, "grid.toml", GRID)
    assert campaign_main([str(spec), "--out", str(tmp_path / "out"), "--scheduler", dask_cluster, "--no-plots"]) == 0
    assert _deterministic(read_csv(tmp_path / "out" / "results.csv")) == _deterministic(one_worker)


def test_a_lost_dask_worker_s_flights_are_flown_again(tmp_path):
    """Two `dask worker` processes; one is killed (with its launcher) while it flies: every run still
    ends as an ok row, flown by the worker that is left."""
    import os
    import signal
    import threading

    distributed = pytest.importorskip("distributed")
    port = _free_tcp_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).parent / "dask")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([dask, "worker", addr, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV,
                                          start_new_session=True))
        with distributed.Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=60)
        victim = procs[1]
        journal = tmp_path / "out" / "results.jsonl"
        killed = threading.Event()

        def kill_when_flying() -> None:  # once one flight is done, both workers are busy with the next
            end = time.monotonic() + 120
            while time.monotonic() < end and not (journal.exists() and journal.read_text().strip()):
                time.sleep(0.05)
            time.sleep(0.3)
            os.killpg(victim.pid, signal.SIGKILL)
            killed.set()

        t = threading.Thread(target=kill_when_flying, daemon=True)
        t.start()
        spec = _write(tmp_path, "grid.toml", "duration_s = 10\n[grid]\nseed = [0, 1, 2, 3, 4, 5]\n")
        assert campaign_main([str(spec), "--out", str(tmp_path / "out"), "--scheduler", addr, "--no-plots"]) == 0
        t.join(5)
        assert killed.is_set()
        rows = read_csv(tmp_path / "out" / "results.csv")
        assert [r["status"] for r in rows] == ["ok"] * 6
        assert {r["ticks"] for r in rows} == {"500"}
        from tools.logs.columns import read_flight

        for r in rows:  # each row's recording is its own attempt's, complete
            assert len(read_flight(str(tmp_path / "out" / r["mcap"])).topic("companion/control")) >= 500
        # the lost attempt (one thread on the killed worker) kept its own file name, apart from its retry's
        assert len(list((tmp_path / "out" / "runs").glob(".*.mcap"))) <= 1
    finally:
        for p in procs[::-1]:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


def test_failed_run_is_a_row_and_resume_flies_only_what_is_missing(tmp_path, capsys):
    out = tmp_path / "out"
    # L must be > 0 (companion.controller): the second run cannot start; the campaign goes on
    spec = _write(tmp_path, "a.toml", 'duration_s = 10\ncontroller = "pi-ffc-thesis"\n'
                                      '[grid]\nparams = [{}, {L = -1}]\n')
    assert campaign_main([str(spec), "--out", str(out), "--workers", "1"]) == 1
    rows = read_csv(out / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "failed"]
    # the thesis's FFC: its true roll stays near 0 of the step (README: 0.0000, analytically 0.0018),
    # so it is not "tracked" and no shape figure relative to its own final value is given
    thesis = rows[0]
    assert abs(float(thesis["final"])) < 0.01 and thesis["verdict"] not in ("tracked", "")
    assert thesis["settling_s"] == thesis["undershoot_pct"] == "nan"
    bad = rows[1]
    assert bad["companion_exit"] == "2" and "L: must be > 0" in bad["error"]
    assert bad["undershoot_pct"] == "" and bad["run_id"]
    assert (out / "settling_vs_undershoot.png").stat().st_size > 0
    assert (out / "results.parquet").exists() == _has_pyarrow()
    journal = (out / "results.jsonl").read_text().splitlines()
    assert len(journal) == 2
    # without --resume an existing campaign is never overwritten
    assert campaign_main([str(spec), "--out", str(out), "--workers", "1"]) == 2
    # a third run added: --resume flies it alone (the failed row is kept, not flown again)
    spec2 = _write(tmp_path, "b.toml", 'duration_s = 10\ncontroller = "pi-ffc-thesis"\n'
                                       '[grid]\nparams = [{}, {L = -1}, {L = 50}]\n')
    capsys.readouterr()
    assert campaign_main([str(spec2), "--out", str(out), "--workers", "1", "--resume"]) == 1
    assert "flew 1 in" in capsys.readouterr().out
    journal2 = (out / "results.jsonl").read_text().splitlines()
    assert journal2[:2] == journal and len(journal2) == 3
    rows2 = read_csv(out / "results.csv")
    assert [r["status"] for r in rows2] == ["ok", "failed", "ok"]
    assert rows2[0] == rows[0]  # the kept row is the same row
    assert json.loads(rows2[2]["params"]) == {"L": 50.0}
    # --resume with nothing missing flies nothing
    capsys.readouterr()
    campaign_main([str(spec2), "--out", str(out), "--workers", "1", "--resume", "--no-plots"])
    assert "flew 0 in" in capsys.readouterr().out


def _has_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize(
    "text, key",
    [
        ("duraton_s = 10\n", "duraton_s"),
        ("[grid]\ncontroller = ['pi', 'pid-x']\n", "grid.controller[1]"),
        ("[grid]\nseed = []\n", "grid.seed"),
        ("[grid]\nwind = [1, 2]\n", "grid.wind"),
        ("amplitude_deg = 120\n", "amplitude_deg"),
        ("[monte_carlo]\ncount = 3\nnoise_deg = {dist = 'gauss', mean = 0.1}\n", "monte_carlo.noise_deg.dist"),
        ("[monte_carlo]\nnoise_deg = {dist = 'uniform', low = 0.0, high = 0.1}\n", "monte_carlo.count"),
        ("[monte_carlo]\ncount = 2\nnoise_deg = {dist = 'uniform', low = -1.0, high = 0.1}\n", "monte_carlo.noise_deg.low"),
        ("duration_s = = 3\n", "spec"),
    ],
)
def test_malformed_spec_names_the_key(tmp_path, text, key):
    spec = _write(tmp_path, "bad.toml", text)
    p = subprocess.run([sys.executable, "-m", "tools", "campaign", str(spec), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, env=ENV, timeout=60)
    assert p.returncode == 2
    assert f"{key}:" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()  # nothing was flown or created


def test_monte_carlo_draws_are_seeded_and_shared_across_the_grid():
    doc = {"duration_s": 10, "grid": {"controller": ["pi", "pi-ffc"]},
           "monte_carlo": {"count": 4, "sampler_seed": 7,
                           "noise_deg": {"dist": "uniform", "low": 0.0, "high": 0.2},
                           "seed": {"dist": "integers", "low": 0, "high": 1000},
                           "params": {"kp": {"dist": "normal", "mean": 0.223, "sd": 0.02, "low": 0.1}}}}
    a, b = parse_spec(doc).runs(), parse_spec(doc).runs()
    assert a == b and len(a) == 8  # reproducible: the same spec, the same runs
    pi, ffc = a[:4], a[4:]
    strip = [{k: v for k, v in r.items() if k != "controller"} for r in pi]
    assert strip == [{k: v for k, v in r.items() if k != "controller"} for r in ffc]  # same draws per grid point
    assert all(0.0 <= r["noise_deg"] <= 0.2 and 0 <= r["seed"] < 1000 and r["params"]["kp"] >= 0.1 for r in a)
    assert len({r["noise_deg"] for r in pi}) == 4
    # six significant digits, as the command lines carry them
    assert all(float(f"{r['noise_deg']:g}") == r["noise_deg"] for r in a)
    assert len({run_id(r) for r in a}) == 8
    doc["monte_carlo"]["sampler_seed"] = 8
    assert parse_spec(doc).runs() != a


def test_gain_scale_reaches_the_plant(tmp_path):
    doc = {"duration_s": 20, "controller": "pi", "grid": {"gain_scale": [0.8, 1.2]}}
    if not plant_has_option("--gain-scale"):
        with pytest.raises(SpecError, match="gain_scale"):
            parse_spec(doc)
        return
    from tools.campaign.flight import _commands, fly_run

    runs = parse_spec(doc).runs()
    _comp, plant = _commands(runs[0], 14550, Path("x.mcap"), 60.0)
    assert plant[plant.index("--gain-scale") + 1] == "0.8"
    lo, hi = (fly_run(r, tmp_path) for r in runs)
    assert lo["status"] == hi["status"] == "ok"
    # property: under the same PI a plant with more gain has more loop gain, so its true roll
    # follows the step sooner: a smaller RMS tracking error and a final value nearer the step
    assert float(hi["track_rms_deg"]) < float(lo["track_rms_deg"])
    assert abs(float(hi["final"]) - 1.0) < abs(float(lo["final"]) - 1.0)


def test_each_launcher_holds_only_its_own_program():
    """The forked companion starts with the companion's modules and the plant with the plant's
    (they never import each other), and neither with python-control or matplotlib."""
    from tools.campaign.flight import Launcher

    comp, plant = Launcher("companion"), Launcher("plant")
    try:
        cm, pm = set(comp.call(op="modules")["modules"]), set(plant.call(op="modules")["modules"])
    finally:
        comp.close()
        plant.close()

    def top(mods: set[str]) -> set[str]:
        return {m.split(".")[0] for m in mods}

    assert {"companion", "protocol", "pymavlink", "mcap"} <= top(cm) and "plantsim" not in top(cm)
    assert {"plantsim", "protocol", "pymavlink"} <= top(pm) and "companion" not in top(pm)
    for mods in (cm, pm):
        assert not top(mods) & {"control", "matplotlib", "distributed", "dask"}
        assert not any(m.startswith("scipy.signal") for m in mods)


def test_launcher_flight_starts_fast(tmp_path):
    """Behaviour, not a timed assertion: a forked flight reports where its start-up went."""
    from tools.campaign.flight import Launcher, fly_run

    run = parse_spec({"duration_s": 5}).runs()[0]
    fly_run(run, tmp_path, launch="fork")  # starts the launcher
    t0 = time.monotonic()
    row = fly_run(run, tmp_path, launch="fork")
    wall = time.monotonic() - t0
    Launcher.close_pair()
    assert row["status"] == "ok", row["error"]
    assert 0.0 < row["startup_s"] < wall
    # its processes' CPU (wait4 in the launchers: the companion with its writer and solver, the plant)
    assert row["cpu_s"] is not None and 0.0 < row["cpu_s"] < 2 * wall
    exec_row = fly_run(run, tmp_path, launch="exec")
    assert exec_row["status"] == "ok" and exec_row["cpu_s"] is None  # exec'd: Popen reaps them, not measured
