"""One error root per layer, each class also the builtin it is a case of; ConfigError apart from all."""

from __future__ import annotations

import pytest

from companion.errors import CompanionError
from companion.registry import NoDefaults
from companion.state import IllegalTransition
from plantsim.autopilot import ModeError
from plantsim.errors import PlantError, StepError
from protocol.errors import ConfigError, LocalProtocolError, ProtocolError, RemoteProtocolError
from protocol.modelfile import ModelFileError
from tools.campaign.spec import SpecError
from tools.errors import ToolError
from tools.identify.fit import IdentificationError
from tools.logs.errors import ChunkError, DamagedFileError, LogError, LogInputError
from tools.sitl import SitlError

ROOTS = (ProtocolError, CompanionError, PlantError, ToolError)


@pytest.mark.parametrize(("cls", "root", "builtin"), [
    (LocalProtocolError, ProtocolError, ValueError),
    (RemoteProtocolError, ProtocolError, Exception),
    (IllegalTransition, CompanionError, ValueError),
    (NoDefaults, CompanionError, LookupError),
    (ModeError, PlantError, ValueError),
    (StepError, PlantError, ValueError),
    (LogError, ToolError, ValueError),
    (LogInputError, ToolError, ValueError),
    (DamagedFileError, ToolError, ValueError),
    (ChunkError, ToolError, ValueError),
    (IdentificationError, ToolError, ValueError),
    (SpecError, ToolError, ValueError),
    (SitlError, ToolError, RuntimeError),
])
def test_each_error_has_its_layer_s_root_alone(cls, root, builtin):
    assert issubclass(cls, root) and issubclass(cls, builtin)
    assert [r for r in ROOTS if issubclass(cls, r)] == [root]


@pytest.mark.parametrize("cls", [ConfigError, ModelFileError])
def test_bad_input_is_no_layer_s_failure(cls):
    assert issubclass(cls, ValueError)
    assert not any(issubclass(cls, r) for r in ROOTS)
