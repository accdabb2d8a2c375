"""The companion against ArduPilot 4.6 and 4.7 parameter sets on real processes: it reads whichever
ground station id parameter the plant has, checks its own id and the override rules, and refuses
(exit 6, the parameter and the fix named, recorded as data, nothing sent) when overrides would be
ignored or dropped; a refusal fixed on the autopilot is picked up.

Oracles: ArduPilot's rules as the plant implements them (``GCS::sysid_is_gcs``, RC_OPTIONS bit 1,
RC_OVERRIDE_TIME 0), and the plant's own count of accepted overrides in its exit line.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time

import pytest
from conftest import free_udp_port
from mcap.reader import make_reader
from procs import companion, plant
from scripted_autopilot import ScriptedAutopilot

from companion.config import CompanionConfig
from companion.loop import EXIT_REFUSED, run
from protocol import topics


def _read(path):
    with open(path, "rb") as f:
        return [(c.topic, json.loads(m.data) if c.message_encoding == "json" else None)
                for _s, c, m in make_reader(f).iter_messages()]


def _fly(plant_args, comp_args, tmp_path, timeout_s=40):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "lockstep", "--controller", "pi", "--record", str(rec), *comp_args)
    time.sleep(0.3)
    pl = plant(port, "--clock", "lockstep", *plant_args)
    try:
        code = comp.wait(timeout_s)
    finally:
        comp.stop()
        pl.stop()
    overrides = int(re.search(r"overrides (\d+)", "\n".join(pl.lines)).group(1))
    return code, comp.lines, _read(rec), overrides


@pytest.mark.parametrize("firmware, param", [("4.6", "SYSID_MYGCS"), ("4.7", "MAV_GCS_SYSID")])
def test_flies_either_version(tmp_path, firmware, param):
    code, lines, msgs, overrides = _fly(["--firmware", firmware], ["--duration", "3"], tmp_path)
    assert code == 0, "\n".join(lines)
    (cfg,) = [d["data"] for t, d in msgs if t == topics.EVENTS and d["kind"] == "config"]
    assert cfg["gcs_param"] == param and cfg["gcs_lo"] == 255 and cfg["sysid"] == 255
    assert overrides >= 150  # 3 s at 50 Hz, each accepted by the plant


def test_own_id_inside_the_4_7_range(tmp_path):
    code, lines, msgs, overrides = _fly(["--param", "MAV_GCS_SYSID=245", "--param", "MAV_GCS_SYSID_HI=255"],
                                        ["--duration", "2", "--sysid", "250"], tmp_path)
    assert code == 0, "\n".join(lines)
    assert overrides >= 100


@pytest.mark.parametrize("firmware, plant_args, comp_args, param, words", [
    ("4.7", ["--param", "RC_OPTIONS=2"], [], "RC_OPTIONS", "set RC_OPTIONS=0"),
    ("4.6", ["--param", "RC_OVERRIDE_TIME=0"], [], "RC_OVERRIDE_TIME", "set RC_OVERRIDE_TIME=3"),
    ("4.7", [], ["--sysid", "200"], "MAV_GCS_SYSID", "--sysid 255"),
    ("4.6", [], ["--sysid", "200"], "SYSID_MYGCS", "SYSID_MYGCS=200"),
])
def test_refusals_exit_6_naming_the_parameter(tmp_path, firmware, plant_args, comp_args, param, words):
    code, lines, msgs, overrides = _fly(["--firmware", firmware, *plant_args],
                                        ["--duration", "3", "--connect-timeout", "3", *comp_args], tmp_path)
    assert code == EXIT_REFUSED, "\n".join(lines)
    refused = [ln for ln in lines if "refused:" in ln]
    assert refused and param in refused[0] and words in refused[0], lines
    ev = [d["data"] for t, d in msgs if t == topics.EVENTS and d["kind"] == "refused"]
    assert ev and ev[0]["param"] == param and words in ev[0]["fix"]
    assert not any(t == "mavlink/tx/RC_CHANNELS_OVERRIDE" for t, _ in msgs)  # nothing was sent
    assert overrides == 0
    assert not any("Traceback" in ln for ln in lines)


def test_a_refusal_fixed_on_the_autopilot_is_picked_up():
    with ScriptedAutopilot(params={"RC_OPTIONS": 2}) as ap:
        cfg = CompanionConfig(connect=f"udpout:127.0.0.1:{ap.port}", controller="pi", duration_s=0,
                              amplitude_rad=math.radians(5))
        stop = threading.Event()
        logs: list[str] = []
        box = {}
        t = threading.Thread(target=lambda: box.setdefault("res", run(cfg, stop=stop, log=logs.append)), daemon=True)
        t.start()
        try:
            assert ap.wait_for(lambda: any("refused" in s for s in logs), 10)
            assert not ap.wait_for(lambda: ap.overrides, 1.0)
            ap.params["RC_OPTIONS"] = 0  # fixed from the ground station
            assert ap.wait_for(lambda: len(ap.overrides) > 10, 10), logs
        finally:
            stop.set()
            t.join(10)
    assert any("no longer hold" in s for s in logs)
    assert box["res"].exit_code == 0
