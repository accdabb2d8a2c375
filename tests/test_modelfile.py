"""Model files: the format (good and bad files), the built-in files, and plantsim flying them."""

from __future__ import annotations

import dataclasses
import math
from importlib.resources import files

import numpy as np
import pytest

from companion.design import models as cmodels
from plantsim import models as pmodels
from plantsim.dynamics import Simulation, SimulationConfig
from protocol.modelfile import (
    BUILTIN_MODEL_NAMES,
    BUILTIN_MODEL_PACKAGE,
    DEFAULT_ACTUATOR,
    ModelFileError,
    StateSpaceModel,
    TransferFunctionModel,
    dump_model,
    parse_model_text,
)
from tools.design.models import f16_roll_tf

THIRD = """
name = "third"
[transfer_function]
num = [2.0, 1.0]
den = [1.0, 3.0, 4.0, 0.5]
"""


def _builtin(name: str):
    return parse_model_text((files(BUILTIN_MODEL_PACKAGE) / f"{name}.toml").read_text(), source=name)


def test_thesis_roll_file_equals_both_builtins() -> None:
    mf = _builtin("thesis-roll")
    assert isinstance(mf.model, TransferFunctionModel)
    assert mf.model.num == cmodels.THESIS_ROLL_NUM == pmodels.THESIS_ROLL_NUM
    assert mf.model.den == cmodels.THESIS_ROLL_DEN == pmodels.THESIS_ROLL_DEN
    # Table 2.1.2 aileron row
    assert (mf.actuator.lag_s, mf.actuator.rate_deg_s, mf.actuator.limit_deg) == (
        cmodels.AILERON_TIME_CONSTANT_S,
        cmodels.AILERON_RATE_LIMIT_DEG_S,
        cmodels.AILERON_LIMIT_DEG,
    )


def test_f16_lateral_file_equals_both_builtins() -> None:
    mf = _builtin("f16-lateral")
    m = mf.model
    assert isinstance(m, StateSpaceModel)
    assert np.array_equal(np.array(m.A), cmodels.F16_A)
    assert np.array_equal(np.array(m.A), np.array(pmodels.F16_LATERAL_A))
    assert np.array_equal(np.array(m.B), cmodels.F16_B)
    assert m.states == cmodels.F16_STATES and m.inputs == cmodels.F16_INPUTS
    # the companion's C (p, r in deg/s) is rows 4-5 of the file's C
    assert np.array_equal(np.array(m.C)[3:], cmodels.F16_C)
    lt = pmodels.lti_model("f16-lateral")
    assert np.array_equal(np.array(m.C), lt.C)
    # the file's roll channel is the companion's f16_roll_tf (psi removed); the numerator differs by
    # 8.5e-9 relative: rad -> deg is exact 180/pi here, the thesis's printed 57.29578 there
    num, den = mf.roll_tf()
    g = f16_roll_tf()
    np.testing.assert_allclose(num, g.num[0][0], rtol=2e-8)
    np.testing.assert_allclose(den, g.den[0][0], rtol=1e-9)


@pytest.mark.parametrize("name", BUILTIN_MODEL_NAMES)
def test_dump_round_trip(name: str) -> None:
    mf = _builtin(name)
    assert parse_model_text(dump_model(mf, comment="a\nb")) == mf


@pytest.mark.parametrize("name", BUILTIN_MODEL_NAMES)
def test_plant_flies_the_file_as_the_builtin(name: str) -> None:
    # property: the same aileron sequence through the built-in and the file gives the same roll
    a = Simulation(SimulationConfig(model=name), seed=0)
    b = Simulation(SimulationConfig(model=_builtin(name)), seed=0)
    rng = np.random.default_rng(3)
    for _ in range(500):
        u = math.radians(float(rng.uniform(-25, 25)))
        oa, ob = a.step(u, 0.0, 0.02), b.step(u, 0.0, 0.02)
        assert ob.roll_rad == pytest.approx(oa.roll_rad, abs=1e-9)
        assert ob.rollspeed_rad_s == pytest.approx(oa.rollspeed_rad_s, abs=1e-6)
        assert ob.aileron_rad == oa.aileron_rad


def test_file_actuator_is_flown(tmp_path) -> None:
    mf = parse_model_text(THIRD + "[actuator]\nlimit_deg = 10.0\nrate_deg_s = 1000.0\nlag_s = 0.0\n")
    sim = Simulation(SimulationConfig(model=mf), seed=0)
    obs = sim.step(math.radians(30.0), 0.0, 0.1)
    assert math.degrees(obs.aileron_rad) == pytest.approx(10.0)
    assert math.degrees(sim.aileron_full_scale_rad) == pytest.approx(10.0)
    # DC gain 1/0.5 = 2: after 60 s of 10 deg the roll is near 20 deg
    for _ in range(600):
        obs = sim.step(math.radians(10.0), 0.0, 0.1)
    assert math.degrees(obs.roll_rad) == pytest.approx(20.0, rel=1e-3)


def test_defaults() -> None:
    mf = parse_model_text(THIRD)
    assert mf.actuator == DEFAULT_ACTUATOR
    assert mf.roll_tf() == ((2.0, 1.0), (1.0, 3.0, 4.0, 0.5))


@pytest.mark.parametrize(
    "text, key, words",
    [
        ("[transfer_function]\nnum=[1.0]\nden=[1.0, 1.0]\n", "name", "missing"),
        ('name="x"\n', "transfer_function", "neither"),
        ('name="x"\n[transfer_function]\nden=[1.0, 1.0]\n', "transfer_function.num", "missing"),
        ('name="x"\n[transfer_function]\nnum=[1.0, 2.0, 3.0]\nden=[1.0, 1.0]\n', "transfer_function.num", "improper"),
        ('name="x"\n[transfer_function]\nnum=[1.0]\nden=[1.0, -1.0]\n', "transfer_function.den", "unstable"),
        ('name="x"\n[transfer_function]\nnum=[1.0]\nden=[0.0, 1.0]\n', "transfer_function.den", "leading"),
        ('name="x"\n[transfer_function]\nnum=["a"]\nden=[1.0, 1.0]\n', "transfer_function.num[0]", "number"),
        ('name="x"\n[transfer_function]\nnum=[nan]\nden=[1.0, 1.0]\n', "transfer_function.num[0]", "finite"),
        ('name="x"\n[transfer_function]\nnum=[1.0]\nden=[1.0, 1.0]\nzeros=[1]\n', "transfer_function.zeros", "unknown"),
        ('name="x"\ncolour="red"\n[transfer_function]\nnum=[1.0]\nden=[1.0, 1.0]\n', "colour", "unknown"),
        (THIRD + "[actuator]\nlag_s = -1.0\n", "actuator.lag_s", "[0, 10]"),
        (THIRD + "[actuator]\nlimit_deg = 0\n", "actuator.limit_deg", "> 0"),
        ('name="x"\n[state_space]\nA=[[-1.0]]\nB=[[1.0, 2.0]]\nC=[[1.0]]\ninputs=["a"]\ninput_units=["deg"]\n'
         'outputs=["phi"]\noutput_units=["deg"]\naileron="a"\nroll="phi"\n', "state_space.inputs", "2 name"),
        ('name="x"\n[state_space]\nA=[[-1.0, 0.0]]\nB=[[1.0]]\nC=[[1.0]]\ninputs=["a"]\ninput_units=["deg"]\n'
         'outputs=["phi"]\noutput_units=["deg"]\naileron="a"\nroll="phi"\n', "state_space.A", "square"),
        ('name="x"\n[state_space]\nA=[[1.0]]\nB=[[1.0]]\nC=[[1.0]]\ninputs=["a"]\ninput_units=["deg"]\n'
         'outputs=["phi"]\noutput_units=["deg"]\naileron="a"\nroll="phi"\n', "state_space.A", "unstable"),
        ('name="x"\n[state_space]\nA=[[-1.0]]\nB=[[1.0]]\nC=[[1.0]]\ninputs=["a"]\ninput_units=["deg"]\n'
         'outputs=["phi"]\noutput_units=["deg"]\naileron="b"\nroll="phi"\n', "state_space.aileron", "one of"),
        ('name="x"\n[state_space]\nA=[[-1.0]]\nB=[[1.0]]\nC=[[1.0]]\ninputs=["a"]\ninput_units=["deg"]\n'
         'outputs=["phi"]\noutput_units=["deg/s"]\naileron="a"\nroll="phi"\n', "state_space.roll", "unit"),
        ('name="x"\n[state_space]\nA=[[-1.0]]\nB=[[1.0]]\nC=[[1.0]]\ninputs=["a"]\ninput_units=["furlong"]\n'
         'outputs=["phi"]\noutput_units=["deg"]\naileron="a"\nroll="phi"\n', "state_space.input_units[0]", "unit"),
        ('name="x"\n[state_space]\nA=[[-1.0]]\nB=[[0.0]]\nC=[[1.0]]\ninputs=["a"]\ninput_units=["deg"]\n'
         'outputs=["phi"]\noutput_units=["deg"]\naileron="a"\nroll="phi"\n', "state_space", "does not move"),
        ("name = [", "f.toml", "TOML"),
    ],
)
def test_bad_files_name_the_key(text: str, key: str, words: str) -> None:
    with pytest.raises(ModelFileError) as ei:
        parse_model_text(text, source="f.toml")
    assert ei.value.option == key
    assert words in str(ei.value)
    assert "f.toml" in str(ei.value)


def test_unstable_on_purpose() -> None:
    mf = parse_model_text('name="x"\nallow_unstable=true\n[transfer_function]\nnum=[1.0]\nden=[1.0, -1.0]\n')
    assert mf.allow_unstable


def test_integrator_is_accepted() -> None:
    # a roll angle that integrates the roll rate (neutral spiral): pole at 0 is not unstable
    mf = parse_model_text('name="x"\n[transfer_function]\nnum=[5.0]\nden=[1.0, 2.0, 0.0]\n')
    assert mf.roll_tf()[1] == (1.0, 2.0, 0.0)


def test_plantsim_model_option(tmp_path) -> None:
    from plantsim.cli import main

    p = tmp_path / "bad.toml"
    p.write_text('name="x"\n[transfer_function]\nnum=[1.0]\nden=[1.0, -1.0]\n')
    assert main(["--model", str(p), "--clock", "lockstep"]) == 2
    assert main(["--model", "no-such-model"]) == 2


def test_the_controller_a_model_was_validated_with_is_kept_and_checked(tmp_path) -> None:
    # identify writes the kind it validated the model with; the file reads back equal, a wrong value
    # is refused naming the key, and the companion flies the kind unless --controller says otherwise
    from companion.cli import config_from_args, parse_args
    from companion.registry import ControllerKind
    from protocol.errors import ConfigError

    mf = parse_model_text(THIRD + '\n', source="third")
    text = dump_model(dataclasses.replace(mf, controller="pid"))
    assert 'controller = "pid"' in text
    again = parse_model_text(text)
    assert again.controller == "pid" and again.model == mf.model
    with pytest.raises(ModelFileError) as e:
        parse_model_text('controller = "p i d"\n' + THIRD)
    assert e.value.option == "controller"
    path = tmp_path / "m.toml"
    path.write_text(text)
    assert config_from_args(parse_args(["--model", str(path)])).controller is ControllerKind.PID
    assert config_from_args(parse_args(["--model", str(path), "--controller", "pi"])).controller is ControllerKind.PI
    path.write_text('controller = "nosuch"\n' + THIRD)
    with pytest.raises(ConfigError) as e2:
        config_from_args(parse_args(["--model", str(path)]))
    assert e2.value.option == "--model" and "not a controller kind" in str(e2.value)
    path.write_text(THIRD)  # a file that names no kind (written by hand): plan, designed for it
    assert config_from_args(parse_args(["--model", str(path)])).controller is ControllerKind.PLAN


def test_a_file_plan_cannot_plan_for_flies_pi_ffc_and_says_so(tmp_path) -> None:
    # a roll loop so slow that no plan settles a step within the planner's horizon: the default for
    # a file without a controller key falls back to pi-ffc with a warning (exit 3: no autopilot here)
    import subprocess
    import sys

    from conftest import free_udp_port

    slow = tmp_path / "slow.toml"
    slow.write_text('name = "slow"\n[transfer_function]\nnum = [0.002]\nden = [1.0, 0.05, 0.0]\n')
    cp = subprocess.run([sys.executable, "-m", "companion.cli", "--model", str(slow), "--clock", "lockstep",
                         "--connect", f"udpin:127.0.0.1:{free_udp_port()}", "--connect-timeout", "1"],
                        capture_output=True, text=True, timeout=120)
    assert cp.returncode == 3, cp.stderr
    assert "the planner cannot plan for slow" in cp.stderr and "flying pi-ffc for the model file instead" in cp.stderr
    assert "companion: pi-ffc on slow" in cp.stderr
