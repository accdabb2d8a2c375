"""Lockstep flights with the plant's per-tick shortcuts against the same flights without them.

Without them: the autopilot derives what it reads of its parameters afresh at every read (as when
every read went to the store) and flies the step as it was written before (``step_as_before``).
Both flights are flown here, side by side, through a script of overrides, PARAM_SETs, modes,
MANUAL_CONTROL, interval changes, failsafes, bad frames and a lost override; every frame either
plant sends (its bytes, in order, per call) and every observation must be the same.
"""

from __future__ import annotations

import math

import pytest
from step_as_before import StepAsBefore

from plantsim.autopilot import Autopilot, AutopilotConfig, _Settings
from plantsim.dynamics import SimulationConfig
from plantsim.failsafe import ReceiverWindow, StickChange
from plantsim.pacing import LockstepPacer
from protocol.codec import Codec, Frame
from protocol.ids import PlaneMode
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.params import ParamType

IGN = 65535


class _AsBefore(Autopilot):
    """The autopilot reading the store at every read, flying the step as it was."""

    def __init__(self, config: AutopilotConfig) -> None:
        super().__init__(config)
        self.sim = StepAsBefore(config.sim, seed=config.seed)

    def _settings(self) -> _Settings:
        self._derived = _Settings(self.params, self._gcs_param, self._gcs_hi_param)
        return self._derived


def _wire(msg: MAVLinkMessage, src: int = 255) -> Frame:
    mav = dialect.MAVLink(None, srcSystem=src, srcComponent=190)
    (frame,) = Codec(1, 1).feed(bytes(msg.pack(mav)))
    return frame


def _rc(*chans: int) -> MAVLinkMessage:
    low = list(chans[:8]) + [IGN] * (8 - len(chans[:8]))
    return dialect.MAVLink_rc_channels_override_message(1, 1, *low, *[0] * 10)


def _set(name: str, value: float) -> MAVLinkMessage:
    return dialect.MAVLink_param_set_message(1, 1, name.encode(), value, ParamType.REAL32)


def _cmd(command: int, *p: float) -> MAVLinkMessage:
    return dialect.MAVLink_command_long_message(1, 1, command, 0, *p, *[0.0] * (7 - len(p)))


_BAD = Frame(b"\xfd\x01", None, "bad crc")
_SCRIPT: dict[int, list[MAVLinkMessage | Frame]] = {
    40: [_set("RC1_TRIM", 1510)],
    60: [_set("RC_OPTIONS", 2), _BAD],
    80: [_set("RC_OPTIONS", 0)],
    100: [_cmd(176, 1, 5), _set("LIM_ROLL_CD", 3000)],  # FBWA
    160: [_cmd(176, 1, 0), _set("RCMAP_ROLL", 2)],  # MANUAL
    180: [_set("RCMAP_ROLL", 1), _set("RC_OVERRIDE_TIME", 0.05)],
    200: [_set("RC_OVERRIDE_TIME", -1), _cmd(511, 36, 50_000)],
    220: [_set("RC_OVERRIDE_TIME", 3), dialect.MAVLink_manual_control_message(1, 0, 300, 500, 100, 0)],
    260: [_cmd(176, 1, 1)],  # CIRCLE
    300: [_cmd(176, 1, 0), _set("THR_FS_VALUE", 950)],
    330: [_rc(IGN, IGN, 900)],  # throttle below THR_FS_VALUE: RC failsafe, short, long
    420: [_rc(IGN, IGN, 1500), _set("RCMAP_YAW", 2), _set("SERVO1_REVERSED", 1)],
    480: [_set("FS_SHORT_ACTN", 2), _rc(IGN, IGN, 900)],
    560: [_rc(IGN, IGN, 1500), _cmd(511, 30, -1)],  # ATTITUDE off ...
    565: [_cmd(511, 30, 20_000), _set("RC_OPTIONS", 1)],  # ... and on again
    600: [_set("RC_OPTIONS", 0), _set("RC1_MAX", 2000), _set("RC1_MIN", 1600)],  # the last refused
    640: [_cmd(176, 1, 6), _set("RCMAP_ROLL", 3)],  # FBWB
    680: [_set("RCMAP_ROLL", 1), _cmd(176, 1, 0)],
}
_LOST = (250, 500)  # no override: the plant resends its ATTITUDE


def _fly(ap: Autopilot, period_us: int, ticks: int) -> list[bytes]:
    pacer = LockstepPacer(ap, period_us, max_time_us=ticks * period_us)
    codec = Codec(1, 1)
    out: list[bytes] = []

    def sent(tag: str, msgs: list[MAVLinkMessage]) -> None:
        out.append(tag.encode())
        out.extend(codec.encode(m) for m in msgs)
        out.append(repr((ap.time_us, ap.observation, ap.surface_commands_rad, ap.mode)).encode())

    wall = 100.0
    sent("start", pacer.start(wall))
    roll = 0.0
    for k in range(1, ticks + 1):
        wall += 0.0004
        deadline = pacer.next_deadline()
        if deadline is not None and wall >= deadline:
            sent("poll", pacer.poll(wall))
        if k in _LOST:
            wall += 0.6
            sent("poll", pacer.poll(wall))
        pwm = max(1000, min(2000, int(1500 - 2000 * roll + 100 * math.sin(0.05 * k))))
        frames = [_wire(_rc(pwm, IGN, IGN, 1500 + k % 37))]
        if k % 50 == 0:
            frames.append(_wire(dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        if k % 97 == 0:
            frames.append(_wire(_rc(1700), src=42))  # not the ground station
        frames += [m if isinstance(m, Frame) else _wire(m) for m in _SCRIPT.get(k, [])]
        msgs = pacer.on_frames(frames, wall)
        roll = next((m.roll for m in msgs if m.get_type() == "ATTITUDE"), roll)
        sent("frames", msgs)
    return out


@pytest.mark.parametrize(
    ("sim", "period_us", "options"),
    [
        (SimulationConfig(), 20_000, {}),
        (
            SimulationConfig(model="f16-lateral", roll_noise_rad=0.01, disturbance=True),
            12_500,
            {"firmware": "4.6", "rc_lost": (ReceiverWindow(3.0, 4.0),),
             "rc_schedule": (StickChange(1, 1700, 2.0), StickChange(4, 1300, 2.5))},
        ),
        (SimulationConfig(model="f16-lateral", actuators=False), 20_000,
         {"initial_mode": PlaneMode.FBWA, "rc_receiver": False, "gcs": False}),
    ],
    ids=["thesis-roll", "f16-noise-4.6-receiver-lost", "f16-no-actuators-fbwa-no-receiver"],
)
def test_a_lockstep_flight_sends_what_it_sent_without_the_shortcuts(
    sim: SimulationConfig, period_us: int, options: dict[str, object]
) -> None:
    config = AutopilotConfig(sim=sim, seed=7, grid_us=period_us, lockstep=True, **options)  # type: ignore[arg-type]
    now = _fly(Autopilot(config), period_us, 720)
    before = _fly(_AsBefore(config), period_us, 720)
    assert len(now) == len(before) and now == before
    assert sum(b.startswith(b"\xfd") for b in now) > 720  # frames, not only tags and states
    assert b"Failsafe" in b"".join(now)  # the script reached the failsafe chain
