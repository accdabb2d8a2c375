"""The live view: ``companion --live`` and ``tools replay --live`` serve what is recorded, to a client
that speaks the Foxglove WebSocket protocol (tools/live_client.py, not the server's own library).

Real processes throughout: plantsim and the companion over UDP in real time, the recording's writer
process serving WebSocket on loopback, the MCAP file read back. Timing is not asserted here (the
before/after figures of a stalled viewer come from ``python -m tools bench --only live``); counts,
bytes and schemas are.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections import Counter

import jsonschema
import pytest
from conftest import free_udp_port
from mcap.reader import make_reader
from procs import Proc

from companion.live import LiveServer, parse_live_address
from protocol import topics
from protocol.errors import ConfigError
from tools.live_client import FoxgloveClient, StalledClient

pytest.importorskip("foxglove")

RATE_HZ = 50.0


def _recorded(path) -> tuple[dict[str, list[tuple[int, bytes]]], dict[str, tuple[str, str, str, bytes]]]:
    """topic -> [(log time, bytes)] in file order, and topic -> (encoding, schema name, schema encoding, data)."""
    msgs: dict[str, list[tuple[int, bytes]]] = {}
    chans: dict[str, tuple[str, str, str, bytes]] = {}
    with open(path, "rb") as f:
        for sc, ch, m in make_reader(f).iter_messages(log_time_order=False):
            msgs.setdefault(ch.topic, []).append((m.log_time, m.data))
            chans[ch.topic] = (ch.message_encoding, sc.name if sc else "", sc.encoding if sc else "", sc.data if sc else b"")
    return msgs, chans


def _fly(tmp_path, duration_s: float, *extra: str) -> tuple[Proc, Proc, str, str]:
    port = free_udp_port()
    rec = str(tmp_path / "live.mcap")
    comp = Proc([sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "realtime",
                 "--rate", f"{RATE_HZ:g}", "--duration", f"{duration_s:g}", "--record", rec, "--live", "0", "--json",
                 *extra])
    i = comp.wait_line(r"live view on ws://", 30)
    m = re.search(r"ws://\S+", comp.lines[i])
    assert m is not None
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", "--clock", "realtime",
                  "--max-time", f"{duration_s + 30:g}", "--quiet"])
    return comp, plant, m.group(0), rec


def test_a_live_flight_serves_every_recorded_message_with_its_schema(tmp_path):
    comp, plant, url, rec = _fly(tmp_path, 8.0)
    try:
        with FoxgloveClient(url) as client:  # subscribes to every channel as it is advertised
            rc = comp.wait(90)
            time.sleep(0.3)
        summary = json.loads(comp.stdout())
    finally:
        plant.stop()
        comp.stop()
    assert rc == 0, "\n".join(comp.lines[-30:])
    assert client.error is None or "ConnectionClosed" in client.error, client.error
    recorded, chans = _recorded(rec)
    got: dict[str, list[tuple[int, bytes]]] = {}
    for m in client.messages:
        got.setdefault(m.topic, []).append((m.log_time_ns, m.data))
    assert {topics.rx_topic("ATTITUDE"), topics.CONTROL, topics.tx_topic("RC_CHANNELS_OVERRIDE"), topics.EVENTS,
            topics.RAW_RX, topics.RAW_TX} <= set(got)

    # the same topics, encodings and schemas as the file
    adv = client.advertised()
    assert set(adv) == set(chans)
    for topic, (enc, sname, senc, sdata) in chans.items():
        a = adv[topic]
        assert (a["encoding"], a["schemaName"], a["schemaEncoding"]) == (enc, sname, senc), topic
        if sdata:
            assert client.schema(topic) == json.loads(sdata), topic

    # the same messages (bytes and log times) as the recording over the interval the client saw each topic
    for topic, seen in got.items():
        lo, hi = seen[0][0], seen[-1][0]
        same_interval = [(t, d) for t, d in recorded[topic] if lo <= t <= hi]
        assert len(seen) == len(same_interval), (topic, len(seen), len(same_interval))
        assert seen == same_interval, topic

    # ATTITUDE and the controller's record arrive at the loop rate, while the flight flies
    for topic in (topics.rx_topic("ATTITUDE"), topics.CONTROL):
        seen = client.of(topic)
        span = (seen[-1].received_ns - seen[0].received_ns) / 1e9
        rate = (len(seen) - 1) / span
        print(f"{topic}: {len(seen)} messages over {span:.2f} s as received live: {rate:.1f} Hz")
        assert 0.8 * RATE_HZ < rate < 1.2 * RATE_HZ, (topic, rate)
        lag = sorted((m.received_ns - m.log_time_ns) / 1e6 for m in seen)
        print(f"{topic}: log time to received, p50 {lag[len(lag) // 2]:.1f} ms, max {lag[-1]:.1f} ms")

    # every JSON message validates against the schema the server advertised for it
    for topic, seen in got.items():
        if adv[topic]["encoding"] != "json":
            continue
        validator = jsonschema.Draft202012Validator(client.schema(topic))
        for _t, data in seen:
            validator.validate(json.loads(data))

    print(f"subscriptions repeated after the server called an advertised channel unknown: {client.resubscribed}")
    live = summary["recorder"]["live"]
    assert live["clients"] == 1 and live["logged"] == summary["recorder"]["written"]
    assert live["overflows"] == 0


def test_a_stalled_viewer_loses_messages_not_the_loop(tmp_path):
    """A viewer that subscribes and then reads nothing for 10 s: its queue overflows (counted), the loop
    ticks on, the recording loses nothing, and a reading viewer beside it keeps getting every message."""
    comp, plant, url, rec = _fly(tmp_path, 16.0)
    host, port = parse_live_address(url.removeprefix("ws://"))
    try:
        comp.wait_line(r"ENGAGED on", 30)
        stalled = StalledClient(host, port, [t for t in (topics.CONTROL, topics.RAW_RX, topics.RAW_TX,
                                                         topics.rx_topic("ATTITUDE"))])
        t_stall = time.time_ns()
        with FoxgloveClient(url, topics=[topics.CONTROL]) as reader:
            time.sleep(10.0)
            t_end = time.time_ns()
            stalled.close()  # then it vanishes without a closing handshake
            rc = comp.wait(90)
        summary = json.loads(comp.stdout())
    finally:
        plant.stop()
        comp.stop()
    assert rc == 0, "\n".join(comp.lines[-30:])
    rec_stats = summary["recorder"]
    live = rec_stats["live"]
    print(f"live: {live}")
    print(f"recorder: written {rec_stats['written']}, dropped {rec_stats['dropped']}")
    assert stalled.subscribed == 4
    # 10 s of a 50 Hz flight's topics (a few hundred kB) fit in loopback's socket buffers, so the
    # server's queue for the stalled viewer may or may not have overflowed: counted either way
    assert live["clients"] == 2 and live["offered"] > 0
    recorded, _ = _recorded(rec)
    ticks = [json.loads(d)["tick"] for t, d in recorded[topics.CONTROL]]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks))), "a tick is missing from the recording"
    during = [t for t, _d in recorded[topics.CONTROL] if t_stall <= t <= t_end]
    print(f"control records during the 10 s stall: {len(during)} ({len(during) / ((t_end - t_stall) / 1e9):.1f} Hz)")
    assert len(during) > 0.8 * RATE_HZ * (t_end - t_stall) / 1e9
    seen = [m.log_time_ns for m in reader.of(topics.CONTROL)]
    in_file = [t for t, _d in recorded[topics.CONTROL] if seen[0] <= t <= seen[-1]]
    assert seen == in_file, "the reading viewer lost messages because of the stalled one"


def test_a_stalled_viewer_overflows_its_own_queue_only():
    """Past what the socket buffers hold, a stalled viewer's queue overflows (counted); logging never
    waits for it, and a viewer that reads gets every message."""
    payload = b'{"pad":"' + b"x" * 1000 + b'"}'
    with LiveServer("127.0.0.1", 0, backlog=256) as srv:
        srv.channel("t", "json", "t", "jsonschema", b'{"type":"object"}')
        stalled = StalledClient("127.0.0.1", srv.port, ["t"])
        with FoxgloveClient(srv.url) as reader:
            while srv.stats.subscriptions < 2:
                time.sleep(0.01)
            worst = 0
            n = 8000  # 8 MB: more than loopback buffers take
            for i in range(n):
                t0 = time.perf_counter_ns()
                srv.log("t", payload, i)
                worst = max(worst, time.perf_counter_ns() - t0)
                if i % 100 == 99:
                    time.sleep(0.02)  # 5000 messages/s: the reading client keeps up
            assert reader.wait_for("t", n, 30)
            st = srv.summary()
        stalled.close()
    print(f"{n} messages of 1 kB, worst log() {worst / 1e3:.0f} us; {st}")
    assert st["overflows"] >= 1 and st["offered"] == n
    assert [m.log_time_ns for m in reader.of("t")] == list(range(n))


def test_replay_live_serves_a_recording_at_its_pace(tmp_path):
    """``tools replay FLIGHT.mcap --live 0 --speed 4`` serves every message of a recorded flight."""
    port = free_udp_port()
    rec = tmp_path / "lock.mcap"
    comp = Proc([sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "lockstep",
                 "--duration", "6", "--record", str(rec), "--quiet"])
    time.sleep(0.3)
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", "--clock", "lockstep",
                  "--quiet"])
    try:
        assert comp.wait(90) == 0
    finally:
        plant.stop()
    recorded, _ = _recorded(rec)
    span_s = (max(t for v in recorded.values() for t, _ in v) - min(t for v in recorded.values() for t, _ in v)) / 1e9
    rp = Proc([sys.executable, "-m", "tools", "replay", str(rec), "--live", "0", "--speed", "4", "--json", "--quiet"])
    i = rp.wait_line(r"serving .* on ws://", 30)
    m = re.search(r"ws://\S+", rp.lines[i])
    assert m is not None
    with FoxgloveClient(m.group(0)) as client:
        assert rp.wait(120) == 0, "\n".join(rp.lines)
    res = json.loads(rp.stdout())
    print(f"replay: {res['messages']} messages, {res['recorded_span_s']:.2f} s recorded in {res['wall_s']:.2f} s")
    assert res["messages"] == sum(len(v) for v in recorded.values())
    assert abs(res["wall_s"] - span_s / 4) < 0.25 * span_s / 4 + 0.5
    got = Counter(m.topic for m in client.messages)
    assert got == Counter({t: len(v) for t, v in recorded.items()})
    for topic, v in recorded.items():  # in log-time order, the same bytes
        assert [(m.log_time_ns, m.data) for m in client.of(topic)] == sorted(v, key=lambda x: x[0]), topic


def test_bad_live_addresses_are_refused_with_the_option_named(tmp_path):
    for bad in ("", "x", "70000", "host:", ":"):
        with pytest.raises(ConfigError, match="--live"):
            parse_live_address(bad)
    assert parse_live_address("8765") == ("127.0.0.1", 8765)
    assert parse_live_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_live_address("[::1]:9000") == ("::1", 9000)
    # --live without --record, and a port already served: exit 2 naming --live
    p = Proc([sys.executable, "-m", "companion.cli", "--live", "8765"])
    assert p.wait(30) == 2 and any("--live" in ln and "--record" in ln for ln in p.lines), p.lines
    with LiveServer("127.0.0.1", 0) as taken:
        p = Proc([sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{free_udp_port()}",
                  "--record", str(tmp_path / "x.mcap"), "--live", str(taken.port)])
        assert p.wait(30) == 2 and any("--live" in ln for ln in p.lines), p.lines
    p = Proc([sys.executable, "-m", "tools", "replay", str(tmp_path / "none.mcap"), "--live", "nope"])
    assert p.wait(30) == 2 and any("--live" in ln for ln in p.lines), p.lines
