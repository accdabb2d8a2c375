"""``python -m tools design --model``: the steps that apply to any model, on a file and on f16-lateral."""

from __future__ import annotations

import json

import pytest

from tools.design.pi import F16_PI
from tools.report.cli import main


def test_pi_on_f16_lateral_reproduces_the_companion_default(capsys) -> None:
    # oracle: F16_PI is tune_pi(f16_roll_tf()) rounded to 4 digits (tools.design.pi)
    assert main(["pi", "--model", "f16-lateral", "--json"]) == 0
    rows = {r["quantity"]: r for r in json.loads(capsys.readouterr().out)["rows"]}
    assert rows["PI kp"]["ours"] == pytest.approx(F16_PI.kp, rel=5e-4)
    assert rows["PI ki"]["ours"] == pytest.approx(F16_PI.ki, rel=5e-4)
    assert rows["PI phase margin"]["ours"] == pytest.approx(60.0, abs=0.5)
    assert rows["PI phase margin"]["thesis"] is None


def test_all_on_a_file_runs_model_pi_and_limit_with_figures(tmp_path, capsys) -> None:
    f = tmp_path / "m.toml"
    f.write_text('name = "m"\n[transfer_function]\nnum = [2.0, 1.0]\nden = [1.0, 3.0, 4.0, 0.5]\n')
    assert main(["all", "--model", str(f), "--json", "--out", str(tmp_path / "out")]) == 0
    body = json.loads(capsys.readouterr().out)
    assert [b["step"] for b in body] == ["model", "pi", "limit"]
    rows = {r["quantity"]: r["ours"] for r in body[0]["rows"]}
    assert rows["DC gain"] == pytest.approx(2.0)  # 1 / 0.5
    assert (tmp_path / "out" / "model_file.png").exists()
    assert (tmp_path / "out" / "pi_file_step.png").exists()


def test_thesis_only_steps_refused_on_a_file(tmp_path, capsys) -> None:
    f = tmp_path / "m.toml"
    f.write_text('name = "m"\n[transfer_function]\nnum = [1.0]\nden = [1.0, 1.0]\n')
    with pytest.raises(SystemExit) as ei:
        main(["ffc", "--model", str(f)])
    assert ei.value.code == 2
    assert "thesis-roll" in capsys.readouterr().err


def test_bad_model_file_is_a_clear_error(tmp_path, capsys) -> None:
    f = tmp_path / "m.toml"
    f.write_text('name = "m"\n[transfer_function]\nnum = [1.0]\nden = [1.0, -1.0]\n')
    with pytest.raises(SystemExit) as ei:
        main(["model", "--model", str(f)])
    assert ei.value.code == 2
    assert "transfer_function.den" in capsys.readouterr().err
