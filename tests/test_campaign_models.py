"""Model files and JSBSim aircraft as a campaign's grid values, and ``tools sitl --model``.

A campaign over ``model = ["jsbsim:c172p", "jsbsim:pa28", FILE.toml]`` flies every run (real
plantsim and companion processes in lockstep), and every flight replays offline bit for bit from
its recording alone (the model file's transfer function is in the recorded configuration: the
file is deleted before the replay).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.campaign.cli import main as campaign_main
from tools.campaign.results import read_csv
from tools.campaign.spec import SpecError, parse_spec
from tools.logs.replay import replay_offline

THIRD = 'name = "third"\n[transfer_function]\nnum = [4.0, 6.0]\nden = [1.0, 1.7, 4.6, 2.0]\n'
THIRD_PID = 'controller = "pid"\n' + THIRD  # as identify writes a model it validated with the PID


def test_spec_takes_model_files_and_jsbsim_names(tmp_path) -> None:
    f = tmp_path / "third.toml"
    f.write_text(THIRD)
    g = tmp_path / "third-pid.toml"
    g.write_text(THIRD_PID)
    spec = parse_spec({"grid": {"model": ["jsbsim:c172p", "jsbsim:pa28@100,3000", str(f), "f16-lateral", str(g)]}})
    runs = spec.runs()
    assert [r["model"] for r in runs] == ["jsbsim:c172p", "jsbsim:pa28@100,3000", str(f), "f16-lateral", str(g)]
    # no controller in the spec: a model file's run flies what the companion flies on the file (its
    # controller key, else plan), the others the companion's default (plan)
    assert runs[2]["controller"] == "plan" and runs[0]["controller"] == runs[3]["controller"] == "plan"
    assert runs[4]["controller"] == "pid"
    for bad, why in (("missing.toml", "cannot read"), ("jsbsim:c172p@fast", "@KCAS,FT"), ("nope", "unknown model")):
        with pytest.raises(SpecError, match=why) as ei:
            parse_spec({"grid": {"model": [bad]}})
        assert ei.value.key == "grid.model[0]"
    bad_kind = tmp_path / "bad-kind.toml"
    bad_kind.write_text('controller = "nosuch"\n' + THIRD)
    with pytest.raises(SpecError, match="not a controller kind") as ei:
        parse_spec({"grid": {"model": [str(bad_kind)]}})
    assert ei.value.key == "grid.model[0]"


def test_campaign_over_jsbsim_aircraft_and_a_model_file_replays_bit_for_bit(tmp_path) -> None:
    pytest.importorskip("jsbsim")
    model = tmp_path / "third.toml"
    model.write_text(THIRD)
    pid_model = tmp_path / "third-pid.toml"
    pid_model.write_text(THIRD_PID)
    spec = tmp_path / "spec.toml"
    spec.write_text(f'duration_s = 6\namplitude_deg = 10\nnoise_deg = 0.05\n\n[grid]\n'
                    f'model = ["jsbsim:c172p", "jsbsim:pa28", "{model}", "{pid_model}"]\n')
    out = tmp_path / "out"
    assert campaign_main([str(spec), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    rows = read_csv(out / "results.csv")
    assert [r["model"] for r in rows] == ["jsbsim:c172p", "jsbsim:pa28", str(model), str(pid_model)]
    assert all(r["status"] == "ok" and r["companion_exit"] == "0" for r in rows), rows
    assert rows[3]["controller"] == "pid"
    model.unlink()  # the replay needs the recording alone
    pid_model.unlink()
    for r in rows:
        res = replay_offline(str(out / r["mcap"]))
        assert res.steps == 300 and res.equal, (r["model"], res.first_divergence)
        assert res.attitude_checked == 300 and res.attitude_mismatches == 0


def test_sitl_refuses_a_bad_model_with_exit_2(capsys) -> None:
    from tools.sitl import main as sitl

    assert sitl(["--model", "jsbsim:c172p", "--design-model", "jsbsim:f16", "--out", "/nonexistent/x"]) == 2
    assert "--design-model" in capsys.readouterr().err
    assert sitl(["--model", str(Path("/nonexistent.toml")), "--out", "/nonexistent/x"]) == 2
    assert "cannot read model file" in capsys.readouterr().err
    assert sitl(["--model", "thesis-roll", "--speed-profile", "10:80", "--out", "/nonexistent/x"]) == 2
    assert "--speed-profile" in capsys.readouterr().err
