"""The whole bring-your-own-aircraft path on the nonlinear JSBSim C172: excite, identify, design, fly.

Every step is the real program over real UDP: ``companion --excite`` flies ``plantsim --model
jsbsim:c172p``; ``tools identify`` writes a model file; ``companion --model FILE`` designs its
controller for that file at start-up and flies a 20 deg bank step. Oracle (the issue): the true roll
(ATTITUDE) ends within 2 deg of 20 and stays within 45 deg.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from conftest import free_udp_port  # noqa: E402
from excite_flight import excite_flight  # noqa: E402
from procs import companion, plant  # noqa: E402

from protocol.modelfile import parse_model_text  # noqa: E402
from tools.identify.cli import main as identify  # noqa: E402
from tools.logs.columns import read_columns  # noqa: E402


def test_excite_identify_design_fly_the_c172(tmp_path, capsys) -> None:
    flight = str(tmp_path / "excite.mcap")
    excite_flight(flight, "3211", 1.0, 40.0, "--model", "jsbsim:c172p", "--noise-deg", "0.05", "--seed", "1")
    model = tmp_path / "c172.toml"
    # order 2: roll subsidence and the roll integration; --trend: the slow spiral drift the aileron does
    # not explain; --actuator-lag 0: the C172's aileron is direct
    assert identify([flight, "--out", str(model), "--order", "2", "--trend", "--actuator-lag", "0", "--json",
                     "--no-plot"]) == 0
    ident = json.loads(capsys.readouterr().out)
    assert ident["vaf_validation_pct"] > 90.0  # 93.5 % at the surveyed 90 KCAS
    parse_model_text(model.read_text())

    port = free_udp_port()
    rec = str(tmp_path / "step.mcap")
    comp = companion(port, "--clock", "lockstep", "--model", str(model), "--reference", "step", "--amplitude", "20",
                     "--duration", "40", "--record", rec, "--connect-timeout", "60")
    pl = None
    try:
        i = comp.wait_line("designed for identified-excite")
        assert "PI kp" in comp.lines[i] and "phase margin 60.0 deg" in comp.lines[i]
        time.sleep(0.3)
        pl = plant(port, "--clock", "lockstep", "--model", "jsbsim:c172p", "--quiet", "--seed", "2",
                   "--noise-deg", "0.05")
        assert comp.wait(120) == 0, "\n".join(comp.lines)
    finally:
        comp.stop()
        if pl is not None:
            pl.stop()
    att = read_columns(rec, decode=["mavlink/rx/ATTITUDE"]).topic("mavlink/rx/ATTITUDE")
    roll = np.degrees(np.asarray(att["roll"], dtype=float))
    t = np.asarray(att["time_boot_ms"], dtype=float) * 1e-3
    end = roll[t >= t[-1] - 2.0]  # the last 2 s
    assert abs(float(np.mean(end)) - 20.0) < 2.0
    assert float(np.max(np.abs(roll))) < 45.0
    assert math.isfinite(float(np.max(roll)))


def test_defaults_hold_the_c172_whatever_the_excitation(tmp_path, capsys) -> None:
    # the case a new user meets: a 3211 of 2 deg for 30 s, identify with its defaults (the model is
    # chosen by the loop designed on it: tools.identify.choose), the default controller for the file;
    # oracle (the issue): 20 deg held within 1 deg over the last 20 s, peak below 30 deg
    flight = str(tmp_path / "excite.mcap")
    excite_flight(flight, "3211", 2.0, 30.0, "--model", "jsbsim:c172p", "--noise-deg", "0.05", "--seed", "1")
    model = tmp_path / "c172.toml"
    assert identify([flight, "--out", str(model), "--json", "--no-plot"]) == 0
    ident = json.loads(capsys.readouterr().out)
    assert ident["choice"] and ident["choice"][0].startswith("chosen: ")
    port = free_udp_port()
    rec = str(tmp_path / "step.mcap")
    comp = companion(port, "--clock", "lockstep", "--model", str(model), "--reference", "step", "--amplitude", "20",
                     "--duration", "40", "--record", rec, "--connect-timeout", "60")
    pl = None
    try:
        comp.wait_line("designed for identified-excite")
        time.sleep(0.3)
        pl = plant(port, "--clock", "lockstep", "--model", "jsbsim:c172p", "--quiet", "--seed", "2", "--noise-deg", "0.05")
        assert comp.wait(120) == 0, "\n".join(comp.lines)
    finally:
        comp.stop()
        if pl is not None:
            pl.stop()
    att = read_columns(rec, decode=["mavlink/rx/ATTITUDE"]).topic("mavlink/rx/ATTITUDE")
    roll = np.degrees(np.asarray(att["roll"], dtype=float))
    t = np.asarray(att["time_boot_ms"], dtype=float) * 1e-3
    assert float(np.max(np.abs(roll[t >= t[-1] - 20.0] - 20.0))) < 1.0
    assert float(np.max(roll)) < 30.0
