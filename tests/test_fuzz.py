"""Hostile input during a live lockstep flight: at least 10,000 datagrams at each process.

The flight goes on, the control output stays finite and within limits, every rejected input is
counted and recorded, and the MCAP file is valid.
"""

from __future__ import annotations

import json
import math
import re
import signal
import threading
import time

import jsonschema
from conftest import free_udp_port, udp_drops, wait_udp_drained
from mcap.reader import make_reader
from procs import companion, plant

from companion.loop import EXIT_PROTECTION
from protocol import topics
from tools.fuzz import send_hostile

N_HOSTILE = 10_000


def _fly_and_fuzz(tmp_path, *, fuzz_companion: bool):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    common = ["--clock", "lockstep", "--duration", "0", "--record", str(rec), "--controller", "pi", "--json"]
    if fuzz_companion:
        comp = companion(port, *common)
        time.sleep(0.3)
        pl = plant(port, "--clock", "lockstep")
        target, peer, tgt = port, 1, 255
    else:
        pl = plant(port, "--clock", "lockstep", connect=f"udpin:127.0.0.1:{port}")
        time.sleep(0.3)
        comp = companion(port, *common, connect=f"udpout:127.0.0.1:{port}")
        target, peer, tgt = port, 255, 1
    sent = {}
    try:
        comp.wait_line("ENGAGED", 30)
        th = threading.Thread(target=lambda: sent.update(send_hostile(
            "127.0.0.1", target, N_HOSTILE, rate_hz=4000, seed=7, peer_sysid=peer, target_sysid=tgt,
            flood_every=2000, flood_size=500)))
        th.start()
        th.join(120)
        if not fuzz_companion:
            # the storm's SET_MODE (FBWA, from the GCS id) takes the plane out of MANUAL and its
            # HEARTBEAT says so at once, so the companion releases and the lockstep flight stops
            # early, before SYS_STATUS (1 Hz of simulated time) falls due: ask for it, as a GCS
            # would; the plant answers every peer, the companion records it
            _request_sys_status(port)
        time.sleep(1.0)  # keep flying after the storm
        # and until the fuzzed process has read all of it: on a loaded machine a flood can wait in
        # its 4 MB receive buffer for seconds, and what is unread at SIGTERM is never counted
        assert wait_udp_drained(target, 30.0), "the fuzzed process did not read its input within 30 s"
        # what the kernel dropped at the fuzzed socket's full receive buffer (the floods are 500
        # datagrams back to back: how many depends on how busy the machine is), before it closes
        sent["kernel_dropped"] = udp_drops(target)
        comp.signal(signal.SIGTERM)
        rc = comp.wait(30)
        summary = json.loads(comp.stdout())
        summary["rc"] = rc
    finally:
        comp.stop()
        pl.stop()
    return rec, summary, sent, pl


def _request_sys_status(port: int, times: int = 3) -> None:
    from pymavlink import mavutil  # MAVLINK20 is set: conftest, and protocol imported above

    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250)
    try:
        for _ in range(times):
            gcs.mav.command_long_send(1, 1, 512, 0, 1, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE SYS_STATUS
            time.sleep(0.2)
    finally:
        gcs.close()


def _check_file(rec, summary):
    counts: dict[str, int] = {}
    outputs = []
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    with open(rec, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding != "json":
                continue
            doc = json.loads(message.data)
            if channel.topic == topics.CONTROL:
                outputs.append(doc["aileron_rad"])
            v = validators.get(schema.id)
            if v is None:
                v = validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            v.validate(doc)  # every JSON message against its own schema
    lim = math.radians(21.5)
    assert outputs and all(u is not None and math.isfinite(u) and abs(u) <= lim + 1e-12 for u in outputs)
    return counts


def test_companion_survives_hostile_input(tmp_path):
    rec, summary, sent, _pl = _fly_and_fuzz(tmp_path, fuzz_companion=True)
    assert summary["rc"] == 0, summary["reason"]
    assert _hostile_sent(sent) >= N_HOSTILE
    counts = _check_file(rec, summary)
    link = summary["link"]
    # what framing must reject (the oracle frames every datagram sent), less at most what the
    # kernel dropped under the floods (it never reached the process), never more
    assert _reached_lower_bound(sent) <= link["rejected"] <= sent["expected_rejected"]
    # every rejected input is in the recording, with its reason
    assert counts[topics.REJECTED_RX] == link["rejected"] == (
        link["bad_data"] + link["partial_dropped"] + link["unknown_id"])
    # frames of unknown ids are also kept as frames (they are well formed), under their own topic
    assert sum(v for k, v in counts.items() if k.startswith("mavlink/rx/UNKNOWN_")) == link["unknown_id"]
    # the flight went on through the storm: still engaged at the end, no failsafe
    assert summary["pilot"]["engagements"] == 1 and summary["pilot"]["stale_events"] == 0
    assert summary["pilot"]["attitude_invalid"] > 0  # NaN/inf ATTITUDE from the autopilot's id refused


def test_plant_survives_hostile_input(tmp_path):
    rec, summary, sent, pl = _fly_and_fuzz(tmp_path, fuzz_companion=False)
    # the storm's RC overrides come from the GCS id, so the plant obeys them: the surface no longer
    # follows the companion, whose servo check may rightly release (exit 4); nothing else may trip
    assert summary["rc"] in (0, EXIT_PROTECTION), summary["reason"]
    assert all(b["check"] == "servo" for b in summary["envelope"]["breaches"])
    assert (summary["rc"] == EXIT_PROTECTION) == bool(summary["envelope"]["breaches"])
    assert _hostile_sent(sent) >= N_HOSTILE
    _check_file(rec, summary)
    assert summary["pilot"]["engagements"] == 1 and summary["pilot"]["stale_events"] == 0
    # the plant counted what it refused, and told the GCS as it went (SYS_STATUS.errors_comm, as the
    # companion recorded it, rising through the storm)
    with open(rec, "rb") as f:
        errs = [json.loads(m.data)["errors_comm"] for _s, c, m in make_reader(f).iter_messages(
            topics=["mavlink/rx/SYS_STATUS"])]
    assert errs == sorted(errs) and errs[-1] > 1000
    # at exit: framing rejects (the oracle) + refused values; allow for kernel drops as above
    pl.wait(10)
    m = re.search(r"rejected (\d+)\)", "\n".join(pl.lines))
    assert m, pl.lines
    assert int(m.group(1)) >= _reached_lower_bound(sent)


def _hostile_sent(sent: dict) -> int:
    return sum(v for k, v in sent.items() if k not in ("send_error", "expected_rejected", "kernel_dropped"))


def _reached_lower_bound(sent: dict) -> float:
    """The fewest of the datagrams framing must reject that reached the process: all but what the
    kernel dropped (any datagram it dropped may have been one of them); where the drop count cannot
    be read, all but 5 %."""
    dropped = sent.get("kernel_dropped")
    return 0.95 * sent["expected_rejected"] if dropped is None else sent["expected_rejected"] - dropped
