"""tools.design.responses: the true roll and the augmented output from a controller's closed form,
against formulas written independently (python-control's feedback on the PI, the reduced forms of
pi-ffc and pi-ffc-2dof, the FFC's analytic final value)."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from companion.controller import ControllerKind, ControllerSpec, closed_form
from companion.design.params import FRONTIER_THESIS_ROLL, PI_FFC_THESIS_ROLL, THESIS_PI
from tools.design.compensators import pi_ffc_true_roll
from tools.design.ffc import THESIS_FFC, ffc_split, ffc_true_roll_dc
from tools.design.models import roll_tf
from tools.design.pi import pi_tf
from tools.design.responses import augmented_tf, ffc_responses, true_roll_tf
from tools.design.twodof import two_dof_true_roll

G = roll_tf("thesis-roll")
W = 1j * np.geomspace(1e-3, 1e2, 400)


def _fr(sys: ct.LTI) -> np.ndarray:
    return np.asarray(sys(W), dtype=complex).ravel()


def _rel(a: ct.LTI, b: ct.LTI) -> float:
    return float(np.max(np.abs(_fr(a) - _fr(b)) / np.maximum(np.abs(_fr(b)), 1e-12)))


@pytest.mark.parametrize(("kind", "oracle"), [
    (ControllerKind.PI, ct.feedback(pi_tf(THESIS_PI) * G, 1)),
    (ControllerKind.PI_FFC, pi_ffc_true_roll(PI_FFC_THESIS_ROLL.kp, PI_FFC_THESIS_ROLL.ki, G, PI_FFC_THESIS_ROLL.beta)),
    (ControllerKind.PI_FFC_2DOF, two_dof_true_roll(FRONTIER_THESIS_ROLL, G)),
])
def test_true_roll_equals_the_reduced_forms(kind, oracle):
    outs, den = closed_form(ControllerSpec(kind))
    assert _rel(true_roll_tf(outs, den, G), oracle) < 1e-6


def test_augmented_output():
    """None without augmentation (pi); for pi-ffc, y + w = T + K_w (1 - T) read off the closed form's
    own w, and its DC gain is 1 (Gp(0) = 0: the augmentation vanishes in steady state)."""
    outs, den = closed_form(ControllerSpec(ControllerKind.PI))
    assert augmented_tf(outs, den, G) is None
    outs, den = closed_form(ControllerSpec(ControllerKind.PI_FFC))
    aug = augmented_tf(outs, den, G)
    assert aug is not None and abs(float(aug.dcgain()) - 1.0) < 1e-5  # minreal's cancellation leaves ~2e-6


def test_ffc_responses_true_roll_final_value():
    """The thesis FFC's true roll settles at G2(0) / (L + G2(0)) (0.00183 at L = 100, exact split);
    its augmented output is the thesis's loop, DC gain 1."""
    split = ffc_split(G)
    aug, true = ffc_responses(pi_tf(THESIS_PI), split, THESIS_FFC["L"], G)
    assert abs(float(true.dcgain()) - ffc_true_roll_dc(split, THESIS_FFC["L"])) < 1e-9
    assert abs(float(true.dcgain()) - 0.00183) < 5e-5
    assert abs(float(aug.dcgain()) - 1.0) < 1e-9
