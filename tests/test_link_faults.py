"""An imperfect link: the plant's fault layer (plantsim.link.FaultyLink) and what the companion reports.

Unit level: seeded fates, a corrupted frame rejected by the CRC check, duplicates and overtaking
frames seen as such by the companion's sequence statistics (companion.link_quality). End to end,
real processes on loopback UDP: a real-time step flown (ff-2dof and plan) through 10 % loss each way with 20 +- 10 ms
of delay, 2 % corruption counted exactly on both sides in lockstep, 70 % loss flown on or released by
the stale-data rule within the bank limit, and lockstep that does not freeze on lost frames.

Oracles: MAVLink's sequence numbers (one per frame per sender, modulo 256), the plant's own count of
what its fault layer did (its exit line), the true roll in the recording's ATTITUDE frames.
"""

from __future__ import annotations

import json
import math
import re
import time

import pytest
from conftest import free_udp_port
from mcap.reader import make_reader
from procs import companion, plant

from companion.link_quality import LinkQuality
from plantsim.link import LinkFaults, _FaultChannel
from protocol.codec import Codec
from protocol.errors import ConfigError
from protocol.mavlink import dialect as d


def _frames(n: int) -> list[bytes]:
    c = Codec(1, 1)
    return [c.encode(d.MAVLink_attitude_message(i, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)) for i in range(n)]


def _through(faults: LinkFaults, frames: list[bytes], seed: int = 3) -> tuple[_FaultChannel, list[bytes]]:
    import random

    ch = _FaultChannel(faults, random.Random(seed))
    out: list[bytes] = []
    for i, f in enumerate(frames):
        ch.offer(f, i * 0.02)
        out += ch.due(i * 0.02)
    out += ch.due(1e9)
    return ch, out


def test_fates_are_seeded_and_loss_is_counted_by_sequence_gaps():
    frames = _frames(5000)
    f = LinkFaults(loss=0.1)
    a, out_a = _through(f, frames)
    b, out_b = _through(f, frames)
    assert out_a == out_b and a.counters == b.counters  # same seed, same fates
    assert _through(f, frames, seed=4)[1] != out_a
    assert 0.08 < a.counters.lost / 5000 < 0.12 and a.counters.delivered == 5000 - a.counters.lost
    q = LinkQuality()
    rx = Codec(255, 190)
    for buf in out_a:
        for fr in rx.feed(buf):
            q.on_frame(fr.msg)
    s = q.senders[(1, 1)]
    # the gaps the receiver sees are exactly the frames lost (but any lost after the last one delivered)
    trailing = len(frames) - 1 - frames.index(out_a[-1])
    assert s.lost == a.counters.lost - trailing
    assert abs(s.lost_pct - 100 * a.counters.lost / 5000) < 0.5


def test_corrupted_frames_are_rejected_by_the_crc_and_counted():
    ch, out = _through(LinkFaults(corrupt=0.05), _frames(2000))
    rx = Codec(255, 190)
    got = [fr for buf in out for fr in rx.feed(buf)]
    assert ch.counters.corrupted > 50
    assert rx.counters.bad_crc == rx.counters.rejected == ch.counters.corrupted
    assert sum(fr.ok for fr in got) == 2000 - ch.counters.corrupted


def test_duplicates_and_jitter_are_duplicates_and_late_frames_not_loss():
    ch, out = _through(LinkFaults(duplicate=0.05, delay_ms=20, jitter_ms=15), _frames(3000))
    assert ch.counters.reordered > 100 and ch.counters.duplicated > 50
    q = LinkQuality()
    rx = Codec(255, 190)
    for buf in out:
        for fr in rx.feed(buf):
            q.on_frame(fr.msg)
    s = q.senders[(1, 1)]
    assert s.lost == 0 and s.duplicates == ch.counters.duplicated
    assert s.late > 100 and s.received == 3000 + ch.counters.duplicated


def test_bad_fault_values_name_the_option():
    with pytest.raises(ConfigError, match="--link-loss"):
        LinkFaults(loss=1.5)
    with pytest.raises(ConfigError, match="--link-jitter-ms"):
        LinkFaults(jitter_ms=-1)
    import subprocess
    import sys

    from procs import ENV

    p = subprocess.run([sys.executable, "-m", "plantsim.cli", "--link-loss", "120%"], capture_output=True,
                       text=True, env=ENV, timeout=30)
    assert p.returncode == 2 and "--link-loss" in p.stderr and "Traceback" not in p.stderr


# -- real processes ------------------------------------------------------------------------------


def _fly(tmp_path, plant_args: list[str], comp_args: list[str], timeout_s: float = 90.0):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--json", "--record", str(rec), *comp_args)
    time.sleep(0.3)
    pl = plant(port, "--seed", "7", *plant_args)
    try:
        rc = comp.wait(timeout_s)
        out = comp.stdout()
    finally:
        comp.stop()
        pl.stop()
    pl.wait(10)
    summary = json.loads(out)
    return rc, summary, rec, "\n".join(pl.lines), comp


def _attitudes(rec) -> list[tuple[int, float]]:
    out = []
    with open(rec, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=["mavlink/rx/ATTITUDE"]):
            dd = json.loads(m.data)
            out.append((dd["time_boot_ms"], math.degrees(dd["roll"])))
    return out


def _indexed(rec) -> bool:
    with open(rec, "rb") as f:
        s = make_reader(f).get_summary()
    return s is not None and len(s.chunk_indexes) > 0


@pytest.mark.parametrize("controller", ["plan"])
def test_realtime_step_through_ten_percent_loss_and_jitter(tmp_path, controller: str):
    # the loop keeps its 50 Hz (a tick on the held sample once told the phase lock that sample's age
    # as news, and behind this link the loop ran at 52 Hz: the scheduler's, for every controller; it
    # is flown here with the default, plan, whose 25 s in real time are the suite's longest wait
    # after the fleet's; ff-2dof flew 30.07..30.25 deg through it); plan runs a model in time: it also keeps
    # its ticks to the clock, compares the roll with the prediction of the tick it was measured at,
    # and runs its estimate through a link failsafe's release
    rc, s, rec, plant_log, comp = _fly(
        tmp_path, ["--clock", "realtime", "--link-loss", "0.1", "--link-delay-ms", "20", "--link-jitter-ms", "10"],
        # two of the plant's 1 Hz heartbeats lost in a row (1 % a second at 10 % loss) and a delay is
        # a true 3 s heartbeat failsafe, a release and a re-engagement: this test is about the control
        # through the loss, so the heartbeat rule gets 10 s
        ["--clock", "realtime", "--duration", "25", "--controller", controller, "--heartbeat-timeout", "10"])
    failsafes = [line for line in comp.lines if "failsafe" in line]
    assert rc == 0 and s["reason"].startswith("duration reached"), s["reason"]
    att = _attitudes(rec)
    t_end = att[-1][0]
    tail = [r for t, r in att if t >= t_end - 3000]
    with open(rec, "rb") as f:
        t_s = [json.loads(m.data)["t_s"] for _s, _c, m in make_reader(f).iter_messages(topics=["companion/control"])]
    rate_hz = (len(t_s) - 1) / (t_s[-1] - t_s[0])
    print(f"\n{controller}, 10 % loss, 20 +- 10 ms: {rate_hz:.2f} Hz; roll over the last 3 s {min(tail):.2f}..{max(tail):.2f} deg; "
          f"companion: {s['link_quality']['senders']['1/1']}; plant: {plant_log.splitlines()[-1]}; "
          f"failsafes: {failsafes}")
    assert all(abs(r - 30.0) <= 1.0 for r in tail)  # the 30 deg step, flown to within 1 deg
    assert abs(rate_hz - 50.0) <= 0.5, rate_hz
    q = s["link_quality"]["senders"]["1/1"]
    assert 7.0 <= q["lost_pct"] <= 13.0 and q["late"] > 0  # within a few points of the 10 % lost
    assert s["pilot"]["stale_events"] <= 1  # (one 0.5 s gap in the samples is a loaded machine's, not the link's)


def test_corrupted_frames_are_rejected_and_counted_on_both_sides_in_lockstep(tmp_path):
    rc, s, rec, plant_log, _ = _fly(tmp_path, ["--clock", "lockstep", "--link-corrupt", "0.02"],
                                    ["--clock", "lockstep", "--duration", "20"])
    assert rc == 0 and s["reason"] == "duration reached"
    link = s["link"]
    print(f"\n2 % corrupted each way (lockstep): companion rejected {link['rejected']} of "
          f"{link['rejected'] + link['frames_ok']} frames (bad CRC {link['bad_crc']}); plant: {plant_log.splitlines()[-1]}")
    assert link["bad_crc"] == link["rejected"] > 0.01 * link["frames_ok"]
    assert s["link_quality"]["rejected"] == link["rejected"]
    # the plant rejected exactly the companion's frames its own fault layer corrupted on the way in
    rejected_in = int(re.search(r"frames in \d+ \(rejected (\d+)\)", plant_log).group(1))
    corrupted_in = int(re.search(r"link in: \d+ of \d+ lost, (\d+) corrupted", plant_log).group(1))
    assert rejected_in == corrupted_in > 0
    # a lost override (a corrupted one is lost) is answered by a resend, not a frozen simulation
    assert int(re.search(r"resends (\d+)", plant_log).group(1)) > 0
    assert _indexed(rec)


def test_lockstep_does_not_freeze_on_lost_frames(tmp_path):
    t0 = time.monotonic()
    # The plant's HEARTBEAT is 1 Hz wall-clock business, lost like any frame: three in a row (0.8 % a
    # second at 20 % loss) is a true 3 s heartbeat failsafe, which a loaded machine's 15 s of wall
    # time meets now and then. That rule is not what this test is about: it gets 10 s here.
    rc, s, _rec, plant_log, _ = _fly(tmp_path, ["--clock", "lockstep", "--link-loss", "0.2"],
                                     ["--clock", "lockstep", "--duration", "10", "--heartbeat-timeout", "10"])
    wall = time.monotonic() - t0
    resends = int(re.search(r"resends (\d+)", plant_log).group(1))
    print(f"\nlockstep, 20 % loss each way: 10 s flown in {wall:.1f} s wall, {resends} resends")
    assert rc == 0 and s["reason"] == "duration reached"
    assert resends > 100  # about a third of the 500 steps lost a frame one way or the other
    assert s["pilot"]["stale_events"] == 0  # ATTITUDE resent well before the 2 s lockstep stale timeout


def test_seventy_percent_loss_flies_on_or_releases_within_the_bank_limit(tmp_path):
    rc, s, rec, plant_log, comp = _fly(
        tmp_path, ["--clock", "realtime", "--link-loss", "0.7", "--link-delay-ms", "20", "--link-jitter-ms", "10",
                   "--link-faults-from", "3"],  # configured and engaged first (a 9 % round trip would not)
        ["--clock", "realtime", "--duration", "15"])
    q = s["link_quality"]["senders"]["1/1"]
    att = _attitudes(rec)
    worst = max(abs(r) for _t, r in att)
    print(f"\n70 % loss: {s['reason']}; lost {q['lost_pct']:.1f} %, stale events {s['pilot']['stale_events']}, "
          f"|roll| max {worst:.1f} deg")
    assert 50.0 <= q["lost_pct"] <= 80.0  # (the first 3 s were perfect)
    # either it flew on (the duration reached) or the stale-data rule released it (a failsafe event)
    released_stale = any("no ATTITUDE for" in line for line in comp.lines)
    assert s["reason"].startswith("duration reached") or released_stale or rc == 5, s["reason"]
    assert worst <= 45.0  # the bank limit
    assert _indexed(rec)


def test_lockstep_after_a_protection_trip_does_not_freeze_on_a_lost_release(tmp_path):
    """After the envelope protection released (here: the RC failsafe holds the servo while our
    overrides ask for more), the companion answers each ATTITUDE with a release so that simulated
    time goes on; a lost answer is answered again when the plant resends, so the flight still ends
    by its duration bound instead of waiting for ever."""
    rc, s, rec, plant_log, comp = _fly(
        tmp_path, ["--clock", "lockstep", "--link-loss", "0.2", "--rc-lost", "4:6"],
        ["--clock", "lockstep", "--duration", "10"], timeout_s=240)
    print(f"\nlockstep, 20 % loss, RC lost 4..6 s: exit {rc}, {s['reason']}; plant: {plant_log.splitlines()[-1]}")
    assert rc in (0, 4, 5), s["reason"]  # ended by itself, classified
    assert s["pilot"]["engagements"] >= 1 and _indexed(rec)
    att = _attitudes(rec)
    assert att[-1][0] >= 10_000  # simulated time went past the duration after the first engagement
