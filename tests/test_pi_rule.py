"""The one PI rule: its margins against python-control's of the same loop, its gains against the shipped ones; designs for model files."""

from __future__ import annotations

import pytest

from companion.controller import ControllerSpec
from companion.design.models import (
    F16_ROLL_DEN,
    F16_ROLL_NUM,
    THESIS_ROLL_DEN,
    THESIS_ROLL_NUM,
    RollModel,
)
from companion.design.params import F16_PI, THESIS_PI
from companion.design.pi_rule import design_pi_ffc, tune_pi_poly
from protocol.errors import ConfigError
from tools.design.models import f16_roll_tf, thesis_roll_tf
from tools.design.pi import tune_pi


@pytest.mark.parametrize("num, den, g, shipped", [(THESIS_ROLL_NUM, THESIS_ROLL_DEN, thesis_roll_tf, THESIS_PI),
                                                   (F16_ROLL_NUM, F16_ROLL_DEN, f16_roll_tf, F16_PI)])
def test_one_rule_for_the_flight_and_the_tools(num, den, g, shipped) -> None:
    d = tune_pi_poly(num, den)
    ref = tune_pi(g())  # the same rule on the python-control plant; its margins are python-control's
    # (f16_roll_tf's polynomials are python-control's reduction of the state space: equal to 1e-8)
    assert d.gains.kp == pytest.approx(ref.gains.kp, rel=1e-6) and d.gains.ki == pytest.approx(ref.gains.ki, rel=1e-6)
    assert d.crossover_rad_s == pytest.approx(ref.crossover_rad_s, rel=1e-6)
    assert d.margins.phase_margin_deg == pytest.approx(60.0, abs=0.5)
    assert d.margins.phase_margin_deg == pytest.approx(ref.phase_margin_deg, abs=1e-3)
    assert d.margins.gain_margin == pytest.approx(ref.gain_margin, rel=1e-4)
    assert d.margins.delay_margin_s == pytest.approx(ref.delay_margin_s, rel=1e-4)
    # thesis section 3.2 (MATLAB pidtune) / F16_PI, to their printed digits
    assert d.gains.kp == pytest.approx(shipped.kp, rel=5e-3) and d.gains.ki == pytest.approx(shipped.ki, rel=5e-3)


def test_a_file_model_gets_the_rule_through_the_registry() -> None:
    m = RollModel("c172-like (file)", (30.8,), (1.0, 10.66, 0.0))
    spec = ControllerSpec(kind="pi", model=m)
    d = tune_pi_poly(m.num, m.den)
    assert spec.effective_params() == pytest.approx({"kp": d.gains.kp, "ki": d.gains.ki})
    params, text = design_pi_ffc(m.num, m.den)
    assert params["beta"] == 1.0 and "minimum phase" in text
    # with the thesis's RHP zeros the PI is designed on the reflection
    _p, text = design_pi_ffc(THESIS_ROLL_NUM, THESIS_ROLL_DEN)
    assert "minimum-phase reflection" in text


def test_a_model_without_a_rule_is_refused_with_the_reason() -> None:
    m = RollModel("odd (file)", (1.0,), (1.0, 0.0, 0.0, 0.0))  # a triple integrator: no PI reaches 60 deg
    with pytest.raises(ConfigError) as ei:
        ControllerSpec(kind="pi", model=m)
    assert ei.value.option == "model" and "cannot design pi" in str(ei.value)


# The T-38's model as tools identify wrote it from a 2 deg 3-2-1-1 (JSBSim T38 at 194 KCAS): roll
# subsidence -0.67 rad/s, a lightly damped Dutch roll and near-integration. A PI at 60 deg is held
# below 0.39 rad/s there (the plant's phase passes -120 deg at 0.67 tan 30 deg); the PID's lead is not.
T38_NUM = (6.02517143824516, 2.4460727926123886, 9.69035321034507)
T38_DEN = (0.03, 1.036776648184241, 1.3243947733825163, 3.342466902883089, 1.9642057810399622, 0.010321886110519683)


@pytest.mark.parametrize("num, den", [(F16_ROLL_NUM, F16_ROLL_DEN), ((20.0,), (1.0, 8.0, 0.0)), (T38_NUM, T38_DEN),
                                      ((-30.8,), (1.0, 10.66, 0.0))])
def test_one_pid_rule_for_the_flight_and_the_tools_margins_as_python_control_says(num, den) -> None:
    import control as ct

    from companion.design.pi_rule import tune_pid_poly
    from tools.design.pid import tune_pid

    d = tune_pid_poly(num, den)
    ref = tune_pid(ct.tf(list(num), list(den)))  # the same rule; its margins are python-control's of the loop
    for k in ("kp", "ki", "kd", "tf_s"):
        assert getattr(d.params, k) == pytest.approx(getattr(ref.gains, k), rel=1e-12), k
    assert d.margins.phase_margin_deg == pytest.approx(60.0, abs=0.5)
    assert d.margins.phase_margin_deg == pytest.approx(ref.margins.phase_margin_deg, abs=1e-3)
    assert d.margins.delay_margin_s == pytest.approx(ref.margins.delay_margin_s, rel=1e-3)
    assert d.margins.closed_loop_stable


def test_pid_on_a_slow_roll_subsidence_crosses_over_ten_times_higher_than_pi() -> None:
    from companion.design.pi_rule import tune_pid_poly

    pi, pid = tune_pi_poly(T38_NUM, T38_DEN), tune_pid_poly(T38_NUM, T38_DEN)
    assert pi.crossover_rad_s < 0.39 < 3.0 < pid.crossover_rad_s
    spec = ControllerSpec(kind="pid", model=RollModel("t38 (file)", T38_NUM, T38_DEN))
    assert spec.effective_params() == pytest.approx(pid.params.as_dict())
