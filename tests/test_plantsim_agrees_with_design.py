"""The plant and the companion's design code agree on the nominal model (docs/design.md section 2).

They never import each other; this test imports both and compares what each believes.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from companion.design import models as cmodels
from plantsim.actuator import AILERON
from plantsim.models import ModelKind, lti_model

design = pytest.importorskip(
    "tools.design.models", reason="the design library is not present"
)

pytestmark = pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")


def _sorted(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=complex)
    return z[np.lexsort((np.round(z.imag, 8), np.round(z.real, 8)))]


@pytest.mark.parametrize("kind", list(ModelKind))
def test_roll_transfer_function_agrees(kind: ModelKind) -> None:
    m = lti_model(kind)
    plant = ct.ss(
        m.A, m.B[:, :1], m.C[m.roll_output : m.roll_output + 1] * m.roll_output_deg_per_unit, 0
    )
    g = ct.minreal(ct.ss2tf(plant), tol=1e-9, verbose=False)  # f16: cancel the psi pole at 0
    num = np.ravel(g.num[0][0])
    num = num[np.argmax(np.abs(num) > 1e-9 * np.abs(num).max()) :]  # ss2tf leaves a ~1e-15 lead
    plant = ct.tf(num, np.ravel(g.den[0][0]))
    theirs = design.roll_tf(kind.value)  # aileron [deg] -> roll [deg]
    np.testing.assert_allclose(_sorted(plant.poles()), _sorted(theirs.poles()), atol=1e-6)
    np.testing.assert_allclose(_sorted(plant.zeros()), _sorted(theirs.zeros()), atol=1e-6)
    assert ct.dcgain(plant) == pytest.approx(ct.dcgain(theirs), rel=1e-6)


def test_actuator_constants_agree() -> None:
    assert math.degrees(AILERON.limit_rad) == pytest.approx(cmodels.AILERON_LIMIT_DEG)
    assert math.degrees(AILERON.rate_limit_rad_s) == pytest.approx(cmodels.AILERON_RATE_LIMIT_DEG_S)
    assert AILERON.tau_s == cmodels.AILERON_TIME_CONSTANT_S
