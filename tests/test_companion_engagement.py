"""Engagement and release against a scripted autopilot over real UDP (companion in realtime)."""

from __future__ import annotations

import math
import threading

from scripted_autopilot import ScriptedAutopilot

from companion.config import CompanionConfig
from companion.loop import run
from protocol import ids


def _fly(ap: ScriptedAutopilot, **kw):
    cfg = CompanionConfig(connect=f"udpout:127.0.0.1:{ap.port}", controller="pi", duration_s=kw.pop("duration_s", 0),
                          heartbeat_timeout_s=kw.pop("heartbeat_timeout_s", 1.0), **kw)
    stop = threading.Event()
    box = {}
    logs: list[str] = []
    t = threading.Thread(target=lambda: box.setdefault("res", run(cfg, stop=stop, log=logs.append)), daemon=True)
    t.start()
    return stop, t, box, logs


def _roll_values(ap, ch=1):
    return [ap.chan(m, ch) for _t, m in ap.overrides]


def test_engages_only_in_manual_and_releases_on_mode_change():
    with ScriptedAutopilot(mode=ids.PlaneMode.FBWA) as ap:
        stop, t, box, logs = _fly(ap)
        try:
            assert ap.wait_for(lambda: any(m.get_type() == "PARAM_REQUEST_READ" for m in ap.received))
            assert not ap.wait_for(lambda: ap.overrides, 1.0), "must not override outside MANUAL"
            ap.mode = ids.PlaneMode.MANUAL
            assert ap.wait_for(lambda: len(ap.overrides) > 20)
            m = ap.overrides[-1][1]
            assert 1100 <= ap.chan(m, 1) <= 1900
            assert all(ap.chan(m, c) == 65535 for c in range(2, 19))  # channels we do not drive
            assert m.target_system == 1 and m.get_srcSystem() == 255
            ap.mode = ids.PlaneMode.FBWA
            assert ap.wait_for(lambda: 0 in _roll_values(ap))
            n = len(ap.overrides)
            assert not ap.wait_for(lambda: len(ap.overrides) > n, 0.5), "no overrides after release"
        finally:
            stop.set()
            t.join(10)
    assert any("MODE_LEFT" in s for s in logs)


def test_mapped_channel_and_reversal_are_used():
    with ScriptedAutopilot(params={"RCMAP_ROLL": 2, "RC2_REVERSED": 1, "RC2_TRIM": 1520}) as ap:
        stop, t, box, _ = _fly(ap, amplitude_rad=math.radians(10), reference_start_s=0.0)
        try:
            assert ap.wait_for(lambda: len(ap.overrides) > 30)
        finally:
            stop.set()
            t.join(10)
        vals = [ap.chan(m, 2) for _t, m in ap.overrides if ap.chan(m, 2) not in (0, 65535)]
        assert vals and all(ap.chan(m, 1) == 65535 for _t, m in ap.overrides)
        # positive roll demand with roll 0 gives positive aileron; reversed channel: below trim
        assert vals[-1] < 1520
        assert ap.wait_for(lambda: ap.chan(ap.overrides[-1][1], 2) == 0, 2.0)  # released on exit


def test_heartbeat_loss_fails_safe_then_reengages():
    with ScriptedAutopilot() as ap:
        stop, t, box, logs = _fly(ap)
        try:
            assert ap.wait_for(lambda: len(ap.overrides) > 10)
            ap.send_heartbeat = False
            assert ap.wait_for(lambda: 0 in _roll_values(ap), 5.0)
            ap.send_heartbeat = True
            n = len(ap.overrides)
            assert ap.wait_for(lambda: len(ap.overrides) > n + 10, 10.0), "re-engages when the link is back"
        finally:
            stop.set()
            t.join(10)
    assert any("heartbeat" in s for s in logs)


def test_attitude_loss_fails_safe():
    with ScriptedAutopilot() as ap:
        stop, t, box, logs = _fly(ap)
        try:
            assert ap.wait_for(lambda: len(ap.overrides) > 10)
            ap.send_attitude = False
            assert ap.wait_for(lambda: 0 in _roll_values(ap), 5.0)
        finally:
            stop.set()
            t.join(10)
        res = box["res"]
        assert res.pilot.counters.stale_events >= 1 and res.pilot.counters.held_ticks >= 1
    assert any("no ATTITUDE" in s for s in logs)


def test_stop_releases_channel():
    with ScriptedAutopilot() as ap:
        stop, t, box, _ = _fly(ap)
        assert ap.wait_for(lambda: len(ap.overrides) > 10)
        stop.set()
        t.join(10)
        assert ap.wait_for(lambda: _roll_values(ap)[-1] == 0, 2.0)
        assert box["res"].pilot.mode.value == "STOPPED"
