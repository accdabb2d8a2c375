"""The JSBSim plant: trim, the pilot's pitch/power hold, determinism, the F-16's roll FCS off, a flight on the wire."""

from __future__ import annotations

import math
import sys
import time

import pytest

pytest.importorskip("jsbsim")

import protocol.mavlink  # noqa: E402,F401  (MAVLINK20 before pymavlink.mavutil)
from plantsim.dynamics import SimulationConfig  # noqa: E402
from plantsim.jsbsim_plant import AIRCRAFT, JsbsimPlant  # noqa: E402
from plantsim.plant import make_plant  # noqa: E402

from pymavlink import mavutil  # noqa: E402  isort: skip

from conftest import free_udp_port  # noqa: E402
from procs import plant  # noqa: E402


def _fly(p: JsbsimPlant, seconds: float, aileron_rad=lambda t, o: 0.0):
    out = []
    o = p.observation
    for k in range(int(round(seconds / 0.02))):
        o = p.step(aileron_rad(k * 0.02, o), 0.0, 0.02)
        out.append(o)
    return out


@pytest.mark.parametrize("name", ["c172p", "f16"])
def test_trimmed_straight_and_level_stays_there(name: str) -> None:
    # property: at the trim stick the aircraft stays wings level at its stated speed and height
    p = make_plant(SimulationConfig(model=f"jsbsim:{name}"), seed=0)
    s = AIRCRAFT[name]
    obs = _fly(p, 20.0)
    assert max(abs(math.degrees(o.roll_rad)) for o in obs) < 0.5
    assert max(abs(o.height_ft - s.height_ft) for o in obs) < 5.0
    assert max(abs(o.airspeed_kcas - s.speed_kcas) for o in obs) < 1.0


def test_lockstep_determinism_and_seeded_noise() -> None:
    cfg = SimulationConfig(model="jsbsim:c172p", roll_noise_rad=math.radians(0.05))
    def stick(t, _o):
        return math.radians(3.0) * math.sin(0.8 * t)
    a = _fly(make_plant(cfg, seed=7), 10.0, stick)
    b = _fly(make_plant(cfg, seed=7), 10.0, stick)
    c = _fly(make_plant(cfg, seed=8), 10.0, stick)
    assert [o.roll_measured_rad for o in a] == [o.roll_measured_rad for o in b]
    assert [o.roll_rad for o in a] == [o.roll_rad for o in c]  # the flight model does not depend on the seed
    assert [o.roll_measured_rad for o in a] != [o.roll_measured_rad for o in c]


def test_held_bank_pilot_holds_height_and_speed_without_the_aileron() -> None:
    # a 20 deg bank held by a crude roll P loop; the plant's own hold keeps height within 30 ft and
    # speed within 2 kt over 40 s (the hold writes elevator and throttle only)
    p = make_plant(SimulationConfig(model="jsbsim:c172p"), seed=0)

    def bank(t, o):
        return math.radians(0.5 * (20.0 - math.degrees(o.roll_rad))) - 0.3 * o.rollspeed_rad_s

    obs = _fly(p, 40.0, bank)
    s = AIRCRAFT["c172p"]
    assert math.degrees(obs[-1].roll_rad) == pytest.approx(20.0, abs=1.0)
    assert max(abs(o.height_ft - s.height_ft) for o in obs) < 30.0
    assert max(abs(o.airspeed_kcas - s.speed_kcas) for o in obs) < 2.0


def test_f16_roll_fcs_is_off_in_the_patched_copy() -> None:
    p = make_plant(SimulationConfig(model="jsbsim:f16"), seed=0)
    fdm = p._fdm
    assert fdm["fcs/roll-fcs-on"] == 0.0
    p.step(0.1 * p.aileron_full_scale_rad, 0.0, 0.02)  # stick 0.1
    # the roll channel's command is the stick itself, not the roll-rate PID's output
    assert fdm["fcs/roll-rate-command-switch"] == pytest.approx(fdm["fcs/aileron-cmd-norm"], abs=1e-12)
    assert fdm["fcs/aileron-cmd-norm"] == pytest.approx(p.trim["fcs/aileron-cmd-norm"] + 0.1, abs=1e-12)


def test_flight_over_the_wire_lockstep() -> None:
    # the real plantsim process, a pymavlink GCS: +100 us of aileron rolls the C172 right, ATTITUDE has
    # its pitch, SERVO_OUTPUT_RAW reports the surface
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    pl = plant(port, "--model", "jsbsim:c172p", "--clock", "lockstep", "--max-time", "8", "--seed", "1")
    try:
        rolls, servo, pitch = [], [], []
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and pl.p.poll() is None:
            m = gcs.recv_match(type=["ATTITUDE", "SERVO_OUTPUT_RAW"], blocking=True, timeout=1.0)
            if m is None:
                continue
            if m.get_type() == "SERVO_OUTPUT_RAW":
                servo.append(m.servo1_raw)
                continue
            rolls.append(math.degrees(m.roll))
            pitch.append(m.pitch)
            gcs.mav.rc_channels_override_send(1, 1, 1600, 65535, 65535, 65535, 65535, 65535, 65535, 65535)
        assert pl.wait(30) == 0, "\n".join(pl.lines)
    finally:
        pl.stop()
        gcs.close()
    assert len(rolls) >= 390  # 8 s at 50 Hz
    assert rolls[-1] > 10.0  # stick 0.25 right for 8 s
    assert servo and max(servo) > 1550
    assert any(abs(x) > 1e-4 for x in pitch)
    assert "jsbsim:c172p" in "\n".join(pl.lines)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
