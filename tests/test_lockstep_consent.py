"""Lockstep with the engage switch: simulated time moves while the companion is not engaged.

The plant advances one period per override after each ATTITUDE; a companion that sent nothing while
its switch read low would stop simulated time, so the switch could never read high again. It answers
each ATTITUDE with a release instead (the aircraft flies on without it, as in real time): the switch
moves on the plant's schedule, the companion engages, releases when it drops and engages again.
"""

from __future__ import annotations

import json
import time

from conftest import free_udp_port
from mcap.reader import make_reader
from procs import companion, plant

from protocol import topics


def test_engage_switch_in_lockstep_does_not_stop_simulated_time(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "lockstep", "--controller", "pi", "--duration", "10", "--engage-channel", "7",
                     "--connect-timeout", "60", "--record", str(rec), "--json")
    time.sleep(0.3)
    pl = plant(port, "--clock", "lockstep", "--rc-channel", "7=1900@2", "--rc-channel", "7=1100@6",
               "--rc-channel", "7=1900@8")
    try:
        assert comp.wait(90) == 0, "\n".join(comp.lines)
        summary = json.loads(comp.stdout())
    finally:
        comp.stop()
        pl.stop()
    assert summary["reason"].startswith("duration reached")
    assert summary["pilot"]["engagements"] == 2 and summary["pilot"]["consent_releases"] == 1
    engaged_at = []
    with open(rec, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=[topics.EVENTS]):
            ev = json.loads(m.data)
            if ev["kind"] == "mode" and ev["data"]["event"] == "ENGAGE_OK":
                engaged_at.append(m.publish_time)
    assert len(engaged_at) == 2
    att = []
    with open(rec, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=["mavlink/rx/ATTITUDE"]):
            att.append(json.loads(m.data)["time_boot_ms"])
    # simulated time went on from 0 through the switch's schedule (2 s high, 6 s low, 8 s high again)
    assert att[0] == 0 and max(att) >= 11_000
