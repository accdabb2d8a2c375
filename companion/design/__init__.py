"""Control design math for the roll loop: models, PI and PID, FFC, compensators, 2-DOF, limits, robustness, frontier (no I/O).

Nothing is imported until a name is used (PEP 562 module ``__getattr__``): a flight imports
only the submodules it needs (:mod:`companion.design.params`, :mod:`~companion.design.models`,
:mod:`~companion.design.closed_forms`, :mod:`~companion.design.realise`, :mod:`~companion.design.registry`),
never python-control; the tools and tests may keep writing ``from companion.design import X``.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE: dict[str, str] = {
    # .analysis
    "Margins": "analysis",
    "has_rhp_zeros": "analysis",
    "is_stable": "analysis",
    "loop_margins": "analysis",
    "step_metrics": "analysis",
    # .compensators
    "PI_FFC_F16": "compensators",
    "PI_FFC_RULE": "compensators",
    "PI_FFC_THESIS_ROLL": "compensators",
    "PIFFCDesign": "compensators",
    "PIFFCParams": "compensators",
    "evaluate_pi_ffc": "compensators",
    "parallel_compensator": "compensators",
    "pi_ffc_closed_form": "compensators",
    "pi_ffc_controller_tfs": "compensators",
    "pi_ffc_params": "compensators",
    "pi_ffc_true_roll": "compensators",
    "reflect_rhp_zeros": "compensators",
    "slowest_real_pole": "compensators",
    "tune_pi_ffc": "compensators",
    # .ffc
    "THESIS_FFC": "ffc",
    "FFCSplit": "ffc",
    "augmentation_tf": "ffc",
    "ffc_closed_form": "ffc",
    "ffc_controller_tfs": "ffc",
    "ffc_loop": "ffc",
    "ffc_split": "ffc",
    "ffc_true_roll_dc": "ffc",
    "thesis_printed_split": "ffc",
    # .frontier
    "FRONTIER_RULE": "frontier",
    "FRONTIER_THESIS_ROLL": "frontier",
    "FeasibilityLimits": "frontier",
    "FrontierResult": "frontier",
    "SearchSpace": "frontier",
    "Structure": "frontier",
    "search_frontier": "frontier",
    # .limits
    "plant_undershoot_bound": "limits",
    "rhp_real_zeros": "limits",
    "undershoot_bound": "limits",
    # .models
    "AILERON_LIMIT_DEG": "models",
    "AILERON_RATE_LIMIT_DEG_S": "models",
    "AILERON_TIME_CONSTANT_S": "models",
    "F16_A": "models",
    "F16_B": "models",
    "F16_C": "models",
    "F16_D": "models",
    "F16_INPUTS": "models",
    "F16_STATES": "models",
    "RAD_TO_DEG": "models",
    "THESIS_ROLL_DEN": "models",
    "THESIS_ROLL_NUM": "models",
    "Model": "models",
    "aileron_actuator_tf": "models",
    "f16_lateral_ss": "models",
    "f16_lateral_tfs": "models",
    "f16_roll_tf": "models",
    "noise_tf": "models",
    "roll_tf": "models",
    "thesis_roll_tf": "models",
    "RollModel": "models",
    "ROLL_MODELS": "models",
    "roll_model": "models",
    "F16_ROLL_NUM": "models",
    "F16_ROLL_DEN": "models",
    # .params
    "FFCParams": "params",
    # .pi
    "F16_PI": "pi",
    "THESIS_PI": "pi",
    "TUNING_RULE": "pi",
    "PIGains": "pi",
    "PITuning": "pi",
    "pi_gains": "pi",
    "pi_tf": "pi",
    "plant_sign": "pi",
    "tune_pi": "pi",
    # .pid
    "P_RULE": "pid",
    "PID_RULE": "pid",
    "PIDGains": "pid",
    "PIDTuning": "pid",
    "pid_tf": "pid",
    "tune_p": "pid",
    "tune_pid": "pid",
    # .realise
    "DiscretisationMethod": "realise",
    "Realisation": "realise",
    "antiwindup_gain": "realise",
    "bumpless_direction": "realise",
    "continuous_ss": "realise",
    "properise": "realise",
    "realise": "realise",
    "zoh_plant": "realise",
    # .robustness
    "APPENDIX_B_BOX": "robustness",
    "THESIS_BOX": "robustness",
    "MonteCarloResult": "robustness",
    "ParameterBox": "robustness",
    "ffc_characteristic": "robustness",
    "monte_carlo": "robustness",
    "plant_characteristic": "robustness",
    "plant_coefficient_box": "robustness",
    "stability_margin_factor": "robustness",
    "vertex_check": "robustness",
    "worst_case": "robustness",
    # .twodof
    "TwoDOFParams": "twodof",
    "TwoInputRealisation": "twodof",
    "prefilter_tf": "twodof",
    "realise_two_dof": "twodof",
    "two_dof_closed_form": "twodof",
    "two_dof_true_roll": "twodof",
}

__all__ = list(_WHERE)


def __getattr__(name: str) -> Any:
    try:
        module = _WHERE[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
