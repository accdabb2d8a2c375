"""Software-in-the-loop plant: the thesis's roll dynamics behind an ArduPilot-Plane MAVLink face.

The simulation core (:class:`Simulation`) and the autopilot logic (:class:`Autopilot`, the pacers)
are pure: values and times in, values and messages out. Only :mod:`plantsim.link` owns the
connection and only :mod:`plantsim.server` reads the clock; :mod:`plantsim.cli` is the ``plantsim``
command.
"""

import protocol.process  # noqa: F401  (one BLAS thread, set before numpy is imported)
from plantsim.actuator import AILERON, ELEVATOR, IDEAL, RUDDER, ActuatorSpec
from plantsim.autopilot import (
    MODE_TRANSITIONS,
    SUPPORTED_MODES,
    Autopilot,
    AutopilotConfig,
    AutopilotCounters,
    HandleResult,
    ModeError,
)
from plantsim.dynamics import Observation, Simulation, SimulationConfig
from plantsim.failsafe import FailsafeEvent, FailsafeState, RadioFailsafe, ReceiverWindow
from plantsim.link import DEFAULT_CONNECT, Link, SerialLink, open_link, parse_connect
from plantsim.models import LtiModel, ModelKind, RollLoopGains, lti_model
from plantsim.pacing import LockstepPacer, RealtimePacer
from plantsim.parameters import ParameterStore
from plantsim.rc import RcOverrides
from plantsim.server import RunSummary, ServerConfig, run
from protocol.clock import ClockKind  # re-exported: the plant is started with it

__all__ = [
    "AILERON",
    "ELEVATOR",
    "IDEAL",
    "RUDDER",
    "ActuatorSpec",
    "Autopilot",
    "AutopilotConfig",
    "AutopilotCounters",
    "ClockKind",
    "DEFAULT_CONNECT",
    "FailsafeEvent",
    "FailsafeState",
    "HandleResult",
    "Link",
    "LockstepPacer",
    "LtiModel",
    "MODE_TRANSITIONS",
    "ModeError",
    "ModelKind",
    "Observation",
    "ParameterStore",
    "RadioFailsafe",
    "RcOverrides",
    "ReceiverWindow",
    "RealtimePacer",
    "RollLoopGains",
    "RunSummary",
    "SUPPORTED_MODES",
    "SerialLink",
    "ServerConfig",
    "Simulation",
    "SimulationConfig",
    "lti_model",
    "open_link",
    "parse_connect",
    "run",
]
