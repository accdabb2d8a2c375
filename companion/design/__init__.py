"""Control design math for the roll loop: models, PI, FFC, compensators, realisation (no I/O)."""

from .analysis import Margins, has_rhp_zeros, is_stable, loop_margins, step_metrics
from .ffc import (
    THESIS_FFC,
    FFCSplit,
    augmentation_tf,
    ffc_closed_form,
    ffc_controller_tfs,
    ffc_loop,
    ffc_split,
    ffc_true_roll_dc,
    thesis_printed_split,
)
from .models import (
    AILERON_LIMIT_DEG,
    AILERON_RATE_LIMIT_DEG_S,
    AILERON_TIME_CONSTANT_S,
    F16_A,
    F16_B,
    F16_C,
    F16_D,
    F16_INPUTS,
    F16_STATES,
    RAD_TO_DEG,
    THESIS_ROLL_DEN,
    THESIS_ROLL_NUM,
    Model,
    aileron_actuator_tf,
    f16_lateral_ss,
    f16_lateral_tfs,
    f16_roll_tf,
    noise_tf,
    roll_tf,
    thesis_roll_tf,
)
from .pi import (
    F16_PI,
    THESIS_PI,
    TUNING_RULE,
    PIGains,
    PITuning,
    pi_gains,
    pi_tf,
    plant_sign,
    tune_pi,
)

__all__ = [
    "Margins", "has_rhp_zeros", "is_stable", "loop_margins", "step_metrics",
    "AILERON_LIMIT_DEG", "AILERON_RATE_LIMIT_DEG_S", "AILERON_TIME_CONSTANT_S",
    "F16_A", "F16_B", "F16_C", "F16_D", "F16_INPUTS", "F16_STATES", "RAD_TO_DEG",
    "THESIS_ROLL_DEN", "THESIS_ROLL_NUM", "Model", "aileron_actuator_tf", "f16_lateral_ss",
    "f16_lateral_tfs", "f16_roll_tf", "noise_tf", "roll_tf", "thesis_roll_tf",
    "F16_PI", "THESIS_PI", "TUNING_RULE", "PIGains", "PITuning", "pi_gains", "pi_tf",
    "plant_sign", "tune_pi",
    "THESIS_FFC", "FFCSplit", "augmentation_tf", "ffc_closed_form", "ffc_controller_tfs",
    "ffc_loop", "ffc_split", "ffc_true_roll_dc", "thesis_printed_split",
]
