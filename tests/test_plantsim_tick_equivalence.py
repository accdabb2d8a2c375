"""Flights with the plant's per-tick shortcuts against the same flights without them.

Without them: the autopilot derives what it reads of its parameters afresh at every read (as when
every read went to the store), looks for the next grid point as it did (every candidate, however
short the advance) and flies the step as it was written before (``step_as_before``). Both flights
are flown here, side by side, through a script of overrides, PARAM_SETs, modes, MANUAL_CONTROL,
interval changes, failsafes, bad frames and a lost override, in lockstep, in realtime and advanced
off the grid; every frame either plant sends (its bytes, in order, per call) and every observation
must be the same.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from step_as_before import StepAsBefore

from plantsim.autopilot import Autopilot, AutopilotConfig, _Settings
from plantsim.dynamics import SimulationConfig
from plantsim.failsafe import ReceiverWindow, StickChange
from plantsim.pacing import LockstepPacer, RealtimePacer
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

    def advance_to(self, target_us: int, wall_s: float) -> list[MAVLinkMessage]:
        g = self._grid
        while self.time_us < target_us:
            t = self.time_us
            if t >= self.failsafe.next_tick_us:
                self._radio_tick()
            ail, rud = self._commands = self._surface_commands()
            nxt = target_us
            candidates = [self.failsafe.next_tick_us]
            if self.mode in (PlaneMode.FBWA, PlaneMode.FBWB, PlaneMode.CIRCLE, PlaneMode.RTL):
                candidates.append(self._next_loop_us)
            timeout = self.params.get("RC_OVERRIDE_TIME")
            for ch in (int(self.params.get("RCMAP_ROLL")), int(self.params.get("RCMAP_YAW"))):
                e = self.rc.expiry_us(ch, timeout)
                if e is not None:
                    candidates.append(e)
            for c in candidates:
                c = -(-c // g) * g
                if t < c < nxt:
                    nxt = c
            self.sim.step(ail, rud, (nxt - t) * 1e-6)
            self.time_us = nxt
        if self.time_us >= self.failsafe.next_tick_us:
            self._radio_tick()
            self._commands = self._surface_commands()
        out = self._take_pending()
        return out + self._due_streams(wall_s)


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


def _fly_realtime(ap: Autopilot, off_grid: bool) -> list[bytes]:
    """Random wall times (and overrides, timeouts, modes): realtime on its 1 ms grid, or advanced to
    targets off the grid, which the pacers never ask for but advance_to takes."""
    rng = np.random.default_rng(3)
    pacer = RealtimePacer(ap, max_time_us=6_000_000)
    codec = Codec(1, 1)
    out: list[bytes] = []

    def sent(msgs: list[MAVLinkMessage]) -> None:
        out.extend(codec.encode(m) for m in msgs)
        out.append(repr((ap.time_us, ap.observation, ap.surface_commands_rad, ap.mode)).encode())

    wall = 50.0
    sent(pacer.start(wall))
    while ap.time_us < 6_000_000:
        wall += float(rng.uniform(0.0001, 0.009))
        frames = []
        if rng.random() < 0.3:
            frames.append(_wire(_rc(int(rng.integers(1000, 2000)), IGN, IGN, int(rng.integers(1000, 2000)))))
            if rng.random() < 0.08:
                frames.append(_wire(_set("RC_OVERRIDE_TIME", float(rng.choice([0.0105, 0.5, 3.0, -1.0])))))
            if rng.random() < 0.04:
                frames.append(_wire(_cmd(176, 1, float(rng.choice([0, 5, 6, 1])))))
        if off_grid:
            target = ap.time_us + int(rng.integers(1, 7000))  # anywhere, not on the 1 ms grid
            sent(ap.advance_to(target, wall))
            for f in frames:
                assert f.msg is not None
                sent(ap.handle(f.msg, wall).replies)
        else:
            sent(pacer.on_frames(frames, wall) if frames else pacer.poll(wall))
    return out


@pytest.mark.parametrize("off_grid", [False, True], ids=["realtime", "off-grid"])
@pytest.mark.parametrize("model", ["thesis-roll", "f16-lateral"])
def test_a_realtime_flight_sends_what_it_sent_without_the_shortcuts(model: str, off_grid: bool) -> None:
    config = AutopilotConfig(sim=SimulationConfig(model=model), seed=3,
                             rc_schedule=(StickChange(1, 1800, 1.0),))
    now = _fly_realtime(Autopilot(config), off_grid)
    before = _fly_realtime(_AsBefore(config), off_grid)
    assert len(now) == len(before) and now == before
