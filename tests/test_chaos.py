"""The chaos campaign's parts: its run keys reach the plant, older runs keep their ids, and
``tools chaos`` classifies every run, finds an unreadable recording and an engaged roll past the
envelope. (``make chaos`` flies the campaign itself; it is not part of ``make test``.)"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import pytest

from tools.campaign.flight import plant_fault_options, sitl_namespace
from tools.campaign.spec import DEFAULTS, load_spec, parse_spec, run_id
from tools.chaos import UNCLASSIFIED, check_campaign
from tools.chaos import main as chaos_main
from tools.logs._synthetic import write_synthetic_flight
from tools.sitl import flight_commands

ROOT = Path(__file__).resolve().parents[1]
_OLD_KEYS = ("controller", "model", "reference", "amplitude_deg", "duration_s", "rate_hz", "seed", "noise_deg",
             "disturbance", "gain_scale", "params")


def test_link_faults_and_rc_failsafe_reach_the_plant_command():
    run = parse_spec({"link_loss": 0.1, "link_delay_ms": 20, "link_jitter_ms": 10, "link_corrupt": 0.02,
                      "link_duplicate": 0.01, "rc_lost_at_s": 4, "rc_lost_s": 2}).runs()[0]
    _comp, plant = flight_commands(sitl_namespace(run, 60.0), 14555, "x.mcap")  # the file is never written
    text = " ".join(plant)
    for part in ("--link-loss 0.1", "--link-delay-ms 20", "--link-jitter-ms 10", "--link-corrupt 0.02",
                 "--link-duplicate 0.01", "--rc-lost 4:6"):
        assert part in text, text
    assert plant_fault_options(parse_spec({}).runs()[0]) == []  # none at the defaults


def test_a_run_without_the_new_keys_keeps_its_id():
    run = parse_spec({"gain_scale": 0.9}).runs()[0]
    canon = json.dumps({k: run.get(k) for k in (*_OLD_KEYS, "draw")}, sort_keys=True, separators=(",", ":"))
    assert run_id(run) == hashlib.sha256(canon.encode()).hexdigest()[:12]  # the id before link keys existed
    assert run_id(parse_spec({"gain_scale": 0.9, "link_loss": 0.1}).runs()[0]) != run_id(run)


@pytest.mark.parametrize(("spec", "key"), [({"link_loss": 1.5}, "link_loss"), ({"link_delay_ms": -1}, "link_delay_ms"),
                                           ({"rc_lost_s": -2}, "rc_lost_s")])
def test_bad_fault_keys_name_the_key(spec, key):
    from tools.campaign.spec import SpecError

    with pytest.raises(SpecError, match=key):
        parse_spec(spec)


def test_the_shipped_chaos_spec_draws_hundreds_of_faulty_flights():
    runs = load_spec(str(ROOT / "tools" / "campaign" / "chaos.toml")).runs()
    assert len(runs) >= 200
    assert sum(r["link_loss"] > 0 for r in runs) > len(runs) / 2
    assert any(r["rc_lost_s"] > 0 for r in runs) and any(r["link_corrupt"] > 0 for r in runs)
    assert len({r["gain_scale"] for r in runs}) > 50
    assert all(r[k] == DEFAULTS[k] for r in runs for k in ("model", "disturbance"))


def _row(i: int, mcap: str, code: int | None, status: str = "failed") -> dict:
    return {"run_index": i, "run_id": f"r{i}", "controller": "pi", "status": status, "companion_exit": code,
            "mcap": mcap, "link_loss": 0.1, "link_corrupt": 0.0, "gain_scale": 1.0, "rc_lost_s": 0.0}


def test_chaos_classifies_each_run_and_finds_an_unreadable_recording(tmp_path, capsys):
    good = write_synthetic_flight(str(tmp_path / "good.mcap"), duration_s=4.0).path
    blob = Path(good).read_bytes()
    (tmp_path / "cut.mcap").write_bytes(blob[: len(blob) // 2])  # a writer that was killed
    rows = [_row(0, "good.mcap", 0, "ok"), _row(1, "good.mcap", 5), _row(2, "good.mcap", 4),
            _row(3, "good.mcap", None, "timeout"), _row(4, "cut.mcap", 0, "ok")]
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    checks = check_campaign(tmp_path)
    assert [c.outcome for c in checks] == ["completed", "released, not flying at the end",
                                           "released by the envelope protection", UNCLASSIFIED, "completed"]
    assert [c.readable for c in checks] == [True, True, True, True, False]
    # the oracle: the largest roll the autopilot's ATTITUDE frames carried (the same samples, read apart)
    from mcap.reader import make_reader

    with open(good, "rb") as f:
        att = [abs(json.loads(m.data)["roll"]) for _s, _c, m in make_reader(f).iter_messages(topics=["mavlink/rx/ATTITUDE"])]
    assert checks[0].engaged_ticks > 0
    assert math.degrees(max(att)) * 0.9 <= checks[0].max_engaged_roll_deg <= math.degrees(max(att)) + 1e-9
    assert chaos_main([str(tmp_path), "--no-plot"]) == 1  # an unclassified run and an unreadable file
    out = capsys.readouterr().out
    assert "| every recording reads back indexed | NO: 4 of 5 |" in out
    assert "| every flight ended classified | NO: 4 of 5 |" in out


def test_chaos_refuses_to_replace_its_table_and_a_directory_without_a_campaign(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        chaos_main([str(tmp_path)])
    assert e.value.code == 2 and "results.jsonl" in capsys.readouterr().err
    good = write_synthetic_flight(str(tmp_path / "good.mcap"), duration_s=4.0).path
    (tmp_path / "results.jsonl").write_text(json.dumps(_row(0, Path(good).name, 0, "ok")) + "\n")
    assert chaos_main([str(tmp_path), "--no-plot"]) == 0
    with pytest.raises(SystemExit) as e:
        chaos_main([str(tmp_path), "--no-plot"])
    assert e.value.code == 2 and "--overwrite" in capsys.readouterr().err
    assert chaos_main([str(tmp_path), "--no-plot", "--overwrite"]) == 0
