"""Each controller kind with its default parameters, as the steps compare them: its closed form
(:func:`companion.controller.closed_form`) handed to :mod:`tools.design.responses`."""

from __future__ import annotations

import control as ct

from companion.controller import ControllerKind, ControllerSpec, closed_form
from tools.design.models import roll_tf
from tools.design.responses import augmented_tf, true_roll_tf

__all__ = ["kind_true_roll", "kind_augmented"]


def kind_true_roll(kind: ControllerKind, plant: ct.TransferFunction | None = None) -> ct.TransferFunction:
    """Reference -> true roll of ``kind`` with its default parameters (on thesis-roll unless ``plant``)."""
    outs, den = closed_form(ControllerSpec(kind))
    return true_roll_tf(outs, den, roll_tf("thesis-roll") if plant is None else plant)


def kind_augmented(kind: ControllerKind) -> ct.TransferFunction | None:
    """Reference -> augmented output ``y + w`` of ``kind`` on thesis-roll (None without augmentation)."""
    outs, den = closed_form(ControllerSpec(kind))
    return augmented_tf(outs, den, roll_tf("thesis-roll"))
