"""``python -m tools design``: every step's reported numbers against the thesis's, the JSON, the text, the report.

Tolerances (docs/design.md section 4 and the issue): 3 % for time-grid-dependent step information
(MATLAB and python-control sample differently), 1e-3 for poles and zeros (four printed digits).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tools.report import STEPS, Options, main, run_steps
from tools.report import figures as figs
from tools.report._result import Row, StepResult, dumps
from tools.report.text import format_text, markdown_report

STEP_TOL = 0.03
POLE_ZERO_TOL = 1e-3


@pytest.fixture(scope="module")
def results() -> dict[str, StepResult]:
    opts = Options(samples=500, seed=0, quick=True)
    return {r.step: r for r in run_steps(list(STEPS), opts, lambda _m: None)}


def _row(res: StepResult, quantity: str) -> Row:
    hits = [r for r in res.rows if r.quantity == quantity]
    assert hits, f"no row {quantity!r} in {res.step}"
    return hits[0]


def _rows(res: StepResult, prefix: str) -> list[Row]:
    return [r for r in res.rows if r.quantity == prefix or r.quantity.startswith(prefix + ",")
            or r.quantity.startswith(prefix + " (")]


def test_model_step_eq_2_3_10_to_2_3_12(results) -> None:
    r = results["model"]
    poles = _rows(r, "pole of G")
    assert len(poles) == 4
    for p in poles:  # eq. 2.3.10
        assert abs(complex(p.ours) - complex(p.thesis)) < POLE_ZERO_TOL and p.source == "eq. 2.3.10"
    s2 = _row(r, "closed loop without controller, s^2 coefficient")  # eq. 2.3.11 vs the 4.848 of eq. 2.3.12
    assert s2.ours == pytest.approx(4.48, abs=1e-3) and "4.848" in s2.note
    rhp = [p for p in _rows(r, "pole of G/(1+G)") if complex(p.ours).real > 0]
    for p in rhp:  # 0.2312 +- 0.4512j below eq. 2.3.12
        assert abs(complex(p.ours) - complex(p.thesis)) < POLE_ZERO_TOL
    g1 = [z for z in _rows(r, "zero of G") if "2.208" in z.source]
    assert g1 and complex(g1[0].ours).real == pytest.approx(-2.028, abs=POLE_ZERO_TOL)


def test_pi_step_table_3_2_1_and_eq_4_2_1(results) -> None:
    r = results["pi"]
    for k in ("RiseTime", "SettlingTime", "Undershoot", "Peak"):  # Table 3.2.1, MATLAB convention
        row = _row(r, f"PI step, MATLAB convention (final = y(45 s)): {k}")
        assert row.ours == pytest.approx(row.thesis, rel=STEP_TOL) and row.source == "Table 3.2.1"
    assert _row(r, "PI step: SettlingTime").ours == pytest.approx(18.14, rel=STEP_TOL)  # docs/design.md section 4
    assert _row(r, "PI phase margin").ours == pytest.approx(59.96, abs=0.05)
    assert _row(r, "PI delay margin").ours == pytest.approx(10.3, abs=0.1)
    listed = [p for p in _rows(r, "closed-loop pole") if abs(complex(p.ours).imag) > 1]
    assert all("1.8950" in p.note for p in listed), "the eq. 4.2.1 misprint is named"
    assert _row(r, "auto-tuner kp").ours == pytest.approx(0.223, rel=0.01)  # section 3.2 (pidtune)
    assert _row(r, "auto-tuner ki").ours == pytest.approx(0.0143, rel=0.01)
    names = [row["controller"] for row in r.tables["p_pi_pid"]]
    assert names == ["P (ours)", "PI (thesis, pidtune)", "PI (ours)", "PID (ours)"]


def test_ffc_step_eq_4_4_8_table_4_4_1_and_the_trap(results) -> None:
    r = results["ffc"]
    for z in _rows(r, "zero of G2 + L, L = 1"):  # eq. 4.4.8
        assert abs(float(z.ours) - float(z.thesis)) < POLE_ZERO_TOL and z.source == "eq. 4.4.8"
    assert _row(r, "L = 100 augmented output (printed split): SettlingMin").ours == pytest.approx(0.9886, rel=STEP_TOL)
    assert _row(r, "L = 100 augmented output (exact split): SettlingMin").ours == pytest.approx(0.9877, abs=5e-4)
    # The trap, docs/design.md section 4: 0.00168 / 0.144 (printed split), 0.00183 / 0.155 (exact).
    for q, want in [("TRUE roll final value, L = 100 (printed split)", 0.00168),
                    ("TRUE roll final value, L = 1 (printed split)", 0.144),
                    ("TRUE roll final value, L = 100 (exact split)", 0.00183),
                    ("TRUE roll final value, L = 1 (exact split)", 0.155)]:
        row = _row(r, q)
        assert row.ours == pytest.approx(want, rel=0.01) and row.thesis == 1.0
    assert _row(r, "second plant: max |G1 G2 - G Gc| / |G Gc|").ours < 1e-9
    assert len(r.tables["L_sweep"]) == 20 and r.tables["L_sweep"][0]["L"] == 1.0 and r.tables["L_sweep"][-1]["L"] == 96.0


def test_compensator_and_frontier_steps(results) -> None:
    c = {row["controller"]: row for row in results["compensator"].tables["true_roll_by_controller"]}
    assert c["pi"]["settling_s"] == pytest.approx(18.14, rel=STEP_TOL)
    assert c["pi-ffc"]["settling_s"] == pytest.approx(14.4, rel=STEP_TOL)
    assert c["pi-ffc"]["undershoot_pct"] == pytest.approx(57.0, rel=STEP_TOL)
    assert c["pi-ffc-thesis"]["final_value"] == pytest.approx(0.00183, rel=0.01)
    two = c["pi-ffc-2dof"]
    assert two["settling_s"] < 18.14 and two["undershoot_pct"] < 35.86, "beats the thesis PI on both counts"
    f = results["frontier"]
    for ts, want in [(8, 15.4), (12, 5.2), (18, 1.1)]:  # docs/design.md section 4
        assert _row(f, f"undershoot bound at ts = {ts} s").ours == pytest.approx(want, abs=0.05)
    assert _row(f, "shipped: TRUE roll settling (python-control)").ours == pytest.approx(15.4, rel=STEP_TOL)
    assert _row(f, "shipped: TRUE roll undershoot (python-control)").ours == pytest.approx(30.6, rel=STEP_TOL)
    assert any("--quick" in n for n in f.notes)


def test_robustness_step(results) -> None:
    r = results["robustness"]
    assert _row(r, "the thesis's robstab verdict").ours == "no uncertainty analysed"
    for box in ("thesis box (a, b +-20 %, L +-50 %; b2 = 10)", "plant +-20 %, pi-ffc-2dof"):
        assert _row(r, f"{box}: fraction stable").ours == 1.0
        assert _row(r, f"{box}: vectorised vs python-control at the vertices, max |diff| of max Re").ours < 1e-9
        assert _row(r, f"{box}: Monte-Carlo worst <= worst vertex").ours is True
        assert _row(r, f"{box}: speed ratio").ours > 10.0
    kinds = {m["controller"] for m in r.tables["margins"]}
    assert {"pi", "pi-ffc-thesis", "pi-ffc", "pi-ffc-2dof", "P (ours)", "PID (ours)"} <= kinds
    assert all("delay_margin_s" in m for m in r.tables["margins"])


def test_noise_step(results) -> None:
    d = {row["controller"]: row for row in results["noise"].tables["output_disturbance"]}
    assert abs(d["pi"]["disturbance_final"]) < 1e-3 and abs(d["pi-ffc-2dof"]["disturbance_final"]) < 1e-3
    assert d["pi-ffc-thesis"]["disturbance_final"] == pytest.approx(0.125, rel=0.01), "not rejected"


def test_text_json_and_report_render(results, tmp_path: Path) -> None:
    res = list(results.values())
    text = "\n".join(format_text(r) for r in res)
    assert "== frontier" in text and "thesis" in text
    body = json.loads(dumps(res))
    assert [b["step"] for b in body] == list(STEPS)
    written = {}
    for r in res:
        written[r.step] = figs.render(r, tmp_path)
        for name, caption in written[r.step]:
            assert (tmp_path / name).stat().st_size > 10_000 and caption
    md = markdown_report(res, written, command="python -m tools design all --quick", quick=True, versions={"x": "1"})
    assert md.count("![") == sum(len(v) for v in written.values()) >= 13
    assert "| quantity | ours | thesis | diff |" in md


def test_main_json_text_and_out(tmp_path: Path, capsys) -> None:
    assert main(["model", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["step"] == "model" and out["rows"][0]["source"].startswith("eq.")
    assert main(["noise"]) == 0
    captured = capsys.readouterr()
    assert "== noise" in captured.out and "design: noise: done" in captured.err, "progress on stderr"
    assert main(["model", "--out", str(tmp_path / "rep")]) == 0
    capsys.readouterr()
    rep = (tmp_path / "rep" / "report.md").read_text()
    assert "model_transfer_functions.png" in rep and (tmp_path / "rep" / "model_transfer_functions.png").exists()
    assert json.loads((tmp_path / "rep" / "results.json").read_text())["step"] == "model"
    with pytest.raises(SystemExit):
        main(["nonsense"])
    with pytest.raises(SystemExit):
        main(["model", "--samples", "3"])


def test_registered_in_the_tools_entry_point() -> None:
    p = subprocess.run([sys.executable, "-m", "tools", "design", "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "frontier" in p.stdout and "all" in p.stdout


def test_report_modules_are_named_apart_from_the_design_layer():
    """No module of the report package shares a name with one of the design layers (companion/design
    and tools/design; the steps are step_<name>.py), and every step the CLI lists has its module."""
    import pathlib

    import companion.design
    import tools.design
    import tools.report

    design = {p.stem for pkg in (companion.design, tools.design)
              for p in pathlib.Path(pkg.__file__).parent.glob("*.py")}
    report = {p.stem for p in pathlib.Path(tools.report.__file__).parent.glob("*.py")}
    assert not (design - {"__init__"}) & report
    assert {f"step_{name}" for name in STEPS} <= report
