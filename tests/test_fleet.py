"""The bring-your-own-aircraft path with defaults, on eight JSBSim aircraft the project was not built around.

For each: ``companion --excite 3211`` (default amplitude) flies ``plantsim --model jsbsim:NAME``;
``tools identify`` with its defaults writes a model file; the default controller for that file flies
a 20 deg bank step, every step a real process over loopback UDP in lockstep. Oracle (the issue): the
true roll (ATTITUDE) is held within 1 deg of 20 at the end and peaks below 30 deg, the companion
exits 0 and protection never released. Flights are short (20 s of excitation, 25 s of step) to keep
the module's time modest; ``python -m tools.bench_byo`` measures the full-length figures.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from conftest import free_udp_port  # noqa: E402
from procs import companion, plant  # noqa: E402

from tools.identify.cli import main as identify  # noqa: E402
from tools.logs.columns import read_columns  # noqa: E402
from tools.logs.metrics import control_arrays  # noqa: E402

FLEET = ("J3Cub", "pa28", "c172r", "c182", "Camel", "T37", "t6texan2", "OV10")


def _fly(args: tuple[str, ...], plant_args: tuple[str, ...]) -> list[str]:
    port = free_udp_port()
    comp = companion(port, "--clock", "lockstep", "--connect-timeout", "60", *args)
    pl = None
    try:
        time.sleep(0.5)  # the listener must be up before the plant's first datagram matters
        pl = plant(port, "--clock", "lockstep", "--quiet", *plant_args)
        assert comp.wait(300) == 0, "\n".join(comp.lines)
    finally:
        comp.stop()
        if pl is not None:
            pl.stop()
    return comp.lines


@pytest.mark.slow
@pytest.mark.parametrize("aircraft", FLEET)
def test_defaults_hold_a_20_deg_bank(tmp_path, capsys, aircraft: str) -> None:
    excite = str(tmp_path / "excite.mcap")
    _fly(("--excite", "3211", "--duration", "21", "--record", excite),
         ("--model", f"jsbsim:{aircraft}", "--seed", "1", "--noise-deg", "0.05"))
    model = tmp_path / "model.toml"
    assert identify([excite, "--out", str(model), "--json", "--no-plot"]) == 0
    ident = json.loads(capsys.readouterr().out)
    assert ident["choice"][0].startswith("chosen: ")
    assert "airspeed_m_s" in model.read_text()  # from the excitation's VFR_HUD
    step = str(tmp_path / "step.mcap")
    lines = _fly(("--model", str(model), "--reference", "step", "--amplitude", "20", "--duration", "25",
                  "--record", step), ("--model", f"jsbsim:{aircraft}", "--seed", "2", "--noise-deg", "0.05"))
    assert not any("PROTECTION" in x or "protection:" in x for x in lines), "\n".join(lines)
    c = control_arrays(read_columns(step, decode=["companion/control"]))
    t, roll = c["t_s"], np.degrees(c["roll_rad"])
    end = roll[t >= t[-1] - 5.0]
    assert float(np.max(np.abs(end - 20.0))) < 1.0, (aircraft, float(np.mean(end)))
    assert float(np.max(roll)) < 30.0


@pytest.mark.slow
def test_pid_rolls_an_aircraft_whose_pi_is_held_low(tmp_path, capsys) -> None:
    # The T-38 identified with defaults: its roll subsidence (-0.67 rad/s) holds the PI rule's
    # crossover at 0.28 rad/s (20 +- 1 deg in 30 s with pi-ffc, bench_byo); identify sees the PI slow
    # on every plausible model and a PID that holds them all, and writes controller = "pid", which
    # the companion then flies without being told. Oracle: the true roll within 1 deg of 20 from
    # 12 s after the step, peak below 30.
    excite = str(tmp_path / "excite.mcap")
    _fly(("--excite", "3211", "--duration", "31", "--record", excite), ("--model", "jsbsim:T38", "--seed", "1"))
    model = tmp_path / "model.toml"
    assert identify([excite, "--out", str(model), "--json", "--no-plot"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "pid"
    assert 'controller = "pid"' in model.read_text()
    step = str(tmp_path / "step.mcap")
    lines = _fly(("--model", str(model), "--reference", "step", "--amplitude", "20",
                  "--duration", "25", "--record", step), ("--model", "jsbsim:T38", "--seed", "2"))
    assert any("designed for" in x and "PID kp" in x for x in lines), "\n".join(lines)
    assert not any("PROTECTION" in x or "protection:" in x for x in lines), "\n".join(lines)
    c = control_arrays(read_columns(step, decode=["companion/control"]))
    t, roll, ref = c["t_s"], np.degrees(c["roll_rad"]), np.degrees(c["reference_rad"])
    t_step = float(t[np.argmax(ref > 10.0)])
    late = t >= t_step + 12.0
    print(f"\nT-38, pid: |roll - 20| after 12 s at most {float(np.max(np.abs(roll[late] - 20.0))):.2f} deg, "
          f"peak {float(np.max(roll)):.1f} deg")
    assert float(np.max(np.abs(roll[late] - 20.0))) < 1.0
    assert float(np.max(roll)) < 30.0
