"""Envelope protection on real processes: nominal flights stay engaged, faulty ones are released.

Lockstep flights (plant and companion over loopback UDP, deterministic, faster than real time). After
a release the lockstep companion answers each ATTITUDE with a release, so the aircraft flies on
without us and the test can see what the roll does next. Oracles: the limits are the companion's
defaults (README "Envelope protection"); "stays released" means no override other than a release
after the breach; the margins are stated beside each assertion.
"""

from __future__ import annotations

import json
import math
import time

import pytest
from conftest import free_udp_port
from mcap.reader import make_reader
from procs import companion, plant

from companion.controller import ControllerKind
from companion.loop import EXIT_PROTECTION
from protocol.codec import Codec

MAX_BANK_DEG = 60.0  # the companion's default --max-bank
AFTER_RELEASE_MARGIN_DEG = 10.0  # the roll may run on past the limit by this much once we let go


def _fly(tmp_path, plant_args=(), comp_args=(), duration=40):
    port = free_udp_port()
    rec = tmp_path / "flight.mcap"
    comp = companion(port, "--clock", "lockstep", "--duration", str(duration), "--record", str(rec), "--json",
                     *comp_args)
    pl = plant(port, "--clock", "lockstep", "--seed", "3", "--quiet", *plant_args)
    try:
        rc = comp.wait(120)
        out = comp.stdout()
    finally:
        comp.stop()
        pl.stop()
    return rc, json.loads(out), rec


def _after(rec, t_ns):
    """ATTITUDE rolls [deg] and the roll-channel values we sent, from log time ``t_ns`` on."""
    codec = Codec(0, 0, datagram=True)
    rolls, sent = [], []
    with open(rec, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(topics=["mavlink/rx/ATTITUDE", "mavlink/raw/tx"]):
            if m.log_time < t_ns:
                continue
            if ch.topic == "mavlink/rx/ATTITUDE":
                rolls.append(math.degrees(json.loads(m.data)["roll"]))
            else:
                for fr in codec.feed(bytes(m.data)):
                    if fr.msg is not None and fr.msg.get_type() == "RC_CHANNELS_OVERRIDE":
                        sent.append(fr.msg.chan1_raw)
    return rolls, sent


def _breach_time_ns(rec):
    with open(rec, "rb") as f:
        for _s, _ch, m in make_reader(f).iter_messages(topics=["companion/events"]):
            ev = json.loads(m.data)
            if ev["kind"] == "protection":
                return m.log_time, ev
    raise AssertionError("no protection event recorded")


@pytest.mark.parametrize("kind", [k.value for k in ControllerKind])
def test_nominal_flight_of_each_controller_stays_engaged(tmp_path, kind):
    # the thesis plant's non-minimum-phase start (the roll first goes 30-55 % the wrong way for
    # several seconds) must never trip the tracking check
    rc, s, _ = _fly(tmp_path, comp_args=("--controller", kind), duration=40)
    assert rc == 0, s["reason"]
    assert s["reason"] == "duration reached"
    assert s["pilot"]["protection_trips"] == 0 and s["pilot"]["engagements"] == 1
    pk = s["envelope"]["peaks"]
    print(f"{kind}: peaks {json.dumps({k: round(v, 2) for k, v in pk.items()})}")


def _assert_released(rc, s, rec, check, within_s):
    assert rc == EXIT_PROTECTION, s["reason"]
    assert s["pilot"]["protection_trips"] == 1 and s["pilot"]["engagements"] == 1
    (b,) = s["envelope"]["breaches"]
    assert b["check"] in check, b
    assert b["values"]["engaged_s"] <= within_s, b
    t_ns, ev = _breach_time_ns(rec)
    rolls, sent = _after(rec, t_ns)
    assert rolls, "the aircraft flew on after the release"
    assert all(v == 0 for v in sent), "stays released: nothing but releases after the breach"
    worst = max(abs(r) for r in rolls)
    assert worst <= MAX_BANK_DEG + AFTER_RELEASE_MARGIN_DEG
    print(f"{b['check']}: released {b['values']['engaged_s']:.2f} s after engaging; |roll| at most {worst:.1f} deg "
          f"in the {len(rolls) * 0.02:.0f} s after; {b['reason']}")
    assert s["final_mode"] == "STOPPED"


def test_wrong_sign_gain_is_released(tmp_path):
    rc, s, rec = _fly(tmp_path, comp_args=("--controller", "pi-ffc", "--param", "kp=-0.5"), duration=30)
    _assert_released(rc, s, rec, {"wrong_way", "wrong_way_excursion"}, within_s=5.0)


def test_mismatched_model_is_released(tmp_path):
    # the plant flies f16-lateral (roll per aileron of the opposite DC sign), the controller is
    # designed for thesis-roll
    rc, s, rec = _fly(tmp_path, plant_args=("--model", "f16-lateral"), comp_args=("--controller", "pi-ffc"), duration=30)
    _assert_released(rc, s, rec, {"wrong_way_excursion", "saturation", "bank"}, within_s=5.0)


def test_second_companion_on_the_same_aircraft_is_caught(tmp_path):
    # two companions on one plant in real time (the plant listens; both send to it): each sees the
    # surface follow the other's commands part of the time, and the servo check releases
    port = free_udp_port()
    recs = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    pl = plant(port, "--clock", "realtime", "--seed", "3", "--quiet", connect=f"udpin:127.0.0.1:{port}")
    a = companion(port, "--clock", "realtime", "--duration", "12", "--record", str(recs[0]), "--json",
                  connect=f"udpout:127.0.0.1:{port}")
    try:
        a.wait_line(r"STANDBY -> ENGAGED", 20)
        b = companion(port, "--clock", "realtime", "--duration", "8", "--amplitude", "-30", "--record", str(recs[1]),
                      "--json", connect=f"udpout:127.0.0.1:{port}")
        try:
            b.wait_line(r"STANDBY -> ENGAGED", 20)
            t_both = time.monotonic()
            first = None
            while time.monotonic() - t_both < 10 and first is None:
                for who, p in (("a", a), ("b", b)):
                    if any("protection: " in line for line in p.lines):
                        first = (who, time.monotonic() - t_both)
                        break
                time.sleep(0.05)
            rcs = [a.wait(30), b.wait(30)]
            outs = [json.loads(a.stdout()), json.loads(b.stdout())]
        finally:
            b.stop()
    finally:
        a.stop()
        pl.stop()
    assert first is not None, "neither companion noticed the other"
    caught = [s for s in outs if s["pilot"]["protection_trips"]]
    assert caught, "at least one of the two is released"
    assert all(rc == EXIT_PROTECTION for rc, s in zip(rcs, outs, strict=True) if s["pilot"]["protection_trips"])
    print(f"second companion: {first[0]} released {first[1]:.2f} s after both were engaged by "
          f"{[s['envelope']['breaches'][0]['check'] for s in caught]}; {len(caught)} of 2 released")
    # the servo check needs 1 s of mismatch and the run-away check a few seconds of roll; the rest is
    # real-time scheduling and stderr pumping on a loaded 2-core machine (seen 0.95-3.9 s)
    assert first[1] <= 5.0


def test_plant_killed_for_good_ends_the_run_by_duration():
    # the plant stops after 3 simulated seconds and never comes back: the companion fails safe, then
    # exits --duration after its first engagement, non-zero, with the reason
    from companion.loop import EXIT_INCOMPLETE

    port = free_udp_port()
    comp = companion(port, "--clock", "lockstep", "--duration", "8", "--json")
    pl = plant(port, "--clock", "lockstep", "--seed", "3", "--quiet", "--max-time", "3")
    t0 = time.monotonic()
    try:
        rc = comp.wait(60)
        s = json.loads(comp.stdout())
    finally:
        comp.stop()
        pl.stop()
    assert rc == EXIT_INCOMPLETE, s["reason"]
    assert "--duration 8 s passed" in s["reason"] and s["pilot"]["stale_events"] >= 1
    print(f"killed plant: exit {rc} after {time.monotonic() - t0:.1f} s wall: {s['reason']}")
    assert time.monotonic() - t0 < 30
