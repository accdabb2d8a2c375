"""``python -m tools design limit``: the table, its JSON rows, the figure, the minimum-phase case, bad options."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tools.report import main


def test_limit_json_rows_and_figure(tmp_path: Path, capsys) -> None:
    assert main(["limit", "--quick", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["step"] == "limit"
    rows = [r for r in out["rows"] if "settling_s" in r]
    assert [r["settling_s"] for r in rows] == [6.0, 10.0, 14.0, 18.0, 22.0]
    # property: the limit falls with the settling time and stays above Middleton's bound
    pct = [r["undershoot_pct"] for r in rows]
    assert all(a > b for a, b in zip(pct, pct[1:], strict=False))
    assert all(r["undershoot_pct"] >= r["middleton_pct"] for r in rows)
    # issue 11: 12.6 % at 10 s
    assert rows[1]["undershoot_pct"] == pytest.approx(12.6, rel=0.03)
    pts = {p["controller"]: p for p in out["tables"]["controllers_against_the_limit"]}
    assert pts["pi"]["x_the_limit"] == pytest.approx(25.0, rel=0.1)  # issue 11: the thesis PI is 25x
    assert pts["ff-2dof"]["x_the_limit"] < 1.3
    assert (tmp_path / "limit_curve.png").stat().st_size > 10_000
    assert "limit_curve.png" in (tmp_path / "report.md").read_text()


def test_minimum_phase_model_says_no_limit(capsys) -> None:
    assert main(["limit", "--model", "f16-lateral"]) == 0
    text = capsys.readouterr().out
    assert "no such limit" in text


def test_bad_options_exit_2(capsys) -> None:
    for argv in (["limit", "--amplitude", "0"], ["limit", "--preview", "-1"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert "--amplitude" in err or "--preview" in err


def _file(tmp_path: Path, num: str, den: str) -> str:
    f = tmp_path / "m.toml"
    f.write_text(f'name = "m"\n[transfer_function]\nnum = {num}\nden = {den}\n')
    return str(f)


def test_integrating_non_minimum_phase_file_gets_a_limit(tmp_path: Path, capsys) -> None:
    # (-0.5 s + 2) / (s (s + 1) (s + 2)): a roll angle's integrator and a zero at s = 4 (was a ZeroDivisionError)
    m = _file(tmp_path, "[-0.5, 2.0]", "[1.0, 3.0, 2.0, 0.0]")
    assert main(["limit", "--model", m, "--quick", "--json", "--amplitude", "20", "--preview", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["quantity"]: r for r in out["rows"]}
    t_min = rows["least settling time, any undershoot"]["ours"]
    assert 0.5 < t_min < 10.0
    curve = [r for r in out["rows"] if "settling_s" in r]
    assert curve[0]["settling_s"] == pytest.approx(t_min, abs=0.01)
    pct = [r["undershoot_pct"] for r in curve]
    assert all(v >= 0.0 for v in pct) and pct[0] >= pct[-1]
    assert "preview" in out["title"] and "20 deg" in out["title"]


def test_integrating_minimum_phase_file_gets_its_least_time(tmp_path: Path, capsys) -> None:
    m = _file(tmp_path, "[20.0]", "[1.0, 8.0, 0.0]")
    assert main(["limit", "--model", m, "--json"]) == 0
    rows = {r["quantity"]: r for r in json.loads(capsys.readouterr().out)["rows"]}
    # the actuator's 21.5 deg and 80 deg/s move 20 / (s (s + 8)) 30 deg in no less than ~0.8 s
    assert 0.5 < rows["least settling time, no undershoot"]["ours"] < 1.5


def test_a_larger_step_on_thesis_roll_costs_more_and_says_how_fast_it_can_be(capsys) -> None:
    assert main(["limit", "--quick", "--json", "--amplitude", "45"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["quantity"]: r for r in out["rows"]}
    t_min = rows["least settling time, any undershoot"]["ours"]
    # property: the 21.5 deg aileron moves 45 deg slower than 30 deg (which settles at 6 s): no 6 s point
    assert 6.0 < t_min < 10.0
    assert rows["limit at ts = 6 s"]["ours"] in ("nan", None) or math.isnan(float(rows["limit at ts = 6 s"]["ours"]))
    # the aileron limit binds harder: above the 30 deg step's 12.6 % at 10 s (issue 11)
    assert rows["limit at ts = 10 s"]["ours"] > 12.6


def test_a_step_no_aileron_can_hold_is_refused(tmp_path: Path, capsys) -> None:
    # 2 / ((s + 1) (s + 2)): DC gain 1, so a 30 deg step needs 30 deg of aileron at rest, past 21.5 deg
    stable = _file(tmp_path, "[2.0]", "[1.0, 3.0, 2.0]")
    assert main(["limit", "--model", stable]) == 2
    err = capsys.readouterr().err
    assert "--amplitude 30" in err and "21.5 deg" in err and "Traceback" not in err
    # a zero at s = 0: no aileron holds any step
    (tmp_path / "z").mkdir()
    washout = _file(tmp_path / "z", "[1.0, 0.0]", "[1.0, 3.0, 2.0]")
    assert main(["limit", "--model", washout]) == 2
    assert "zero at s = 0" in capsys.readouterr().err
