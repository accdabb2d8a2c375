"""Protection and its way back, against a scripted autopilot over real UDP (companion in realtime).

A breach puts the companion in PROTECTED: channel released, no override but releases, and no
re-engagement until the autopilot leaves MANUAL and comes back; --max-reengagements bounds the
automatic re-engagements after link failsafes; a wild ATTITUDE is told from a missing one.
"""

from __future__ import annotations

import math
import threading

from scripted_autopilot import ScriptedAutopilot

from companion.config import CompanionConfig
from companion.loop import EXIT_PROTECTION, run
from protocol import ids


def _fly(ap: ScriptedAutopilot, **kw):
    cfg = CompanionConfig(connect=f"udpout:127.0.0.1:{ap.port}", controller="pi", duration_s=0,
                          heartbeat_timeout_s=kw.pop("heartbeat_timeout_s", 1.0), **kw)
    stop = threading.Event()
    box: dict = {}
    logs: list[str] = []
    t = threading.Thread(target=lambda: box.setdefault("res", run(cfg, stop=stop, log=logs.append)), daemon=True)
    t.start()
    return stop, t, box, logs


def _driving(ap, since: int = 0) -> list[int]:
    """Roll-channel values other than a release, among the overrides from index ``since``."""
    return [ap.chan(m, 1) for _t, m in ap.overrides[since:] if ap.chan(m, 1) != 0]


def test_breach_releases_and_only_a_mode_cycle_reengages():
    with ScriptedAutopilot() as ap:
        stop, t, box, logs = _fly(ap)
        try:
            assert ap.wait_for(lambda: len(ap.overrides) > 10)
            ap.roll = math.radians(70.0)  # past the default --max-bank 60 deg
            assert ap.wait_for(lambda: ap.overrides and ap.chan(ap.overrides[-1][1], 1) == 0, 3.0)
            ap.roll = 0.0
            n = len(ap.overrides)
            # fresh ATTITUDE in MANUAL is not enough: no override but releases
            assert not ap.wait_for(lambda: _driving(ap, n), 1.5)
            ap.mode = ids.PlaneMode.FBWA
            assert ap.wait_for(lambda: any("PROTECTED -> STANDBY" in s for s in logs), 3.0)
            ap.mode = ids.PlaneMode.MANUAL
            assert ap.wait_for(lambda: _driving(ap, n), 3.0), "an explicit new engagement flies again"
        finally:
            stop.set()
            t.join(10)
    res = box["res"]
    assert res.exit_code == EXIT_PROTECTION
    assert res.pilot.counters.protection_trips == 1 and res.pilot.counters.engagements == 2
    (b,) = res.pilot.breaches
    assert b.check.value == "bank" and b.values["roll_deg"] > 60
    assert any("ENGAGED -> PROTECTED on BREACH" in s for s in logs)


def test_reengagement_limit_after_link_failsafes():
    with ScriptedAutopilot() as ap:
        stop, t, box, logs = _fly(ap, max_reengagements=1)
        try:
            for _ in range(2):  # the first loss re-engages automatically, the second does not
                assert ap.wait_for(lambda: len(_driving(ap)) > 10)
                ap.send_heartbeat = False
                n = len(ap.overrides)
                assert ap.wait_for(lambda n=n: 0 in [ap.chan(m, 1) for _t, m in ap.overrides[n:]], 5.0)
                ap.send_heartbeat = True
                n = len(ap.overrides)
                got = ap.wait_for(lambda n=n: len(_driving(ap, n)) > 10, 4.0)
                if _ == 0:
                    assert got, "first failsafe: re-engages when the link is back"
            assert not got, "second failsafe: more than --max-reengagements 1, stays released"
            assert any("-> PROTECTED on REENGAGE_LIMIT" in s for s in logs)
        finally:
            stop.set()
            t.join(10)
    res = box["res"]
    assert res.exit_code == EXIT_PROTECTION and res.pilot.counters.reengagements == 1


def test_wild_attitude_is_told_from_a_missing_one():
    with ScriptedAutopilot() as ap:
        stop, t, box, logs = _fly(ap)
        try:
            assert ap.wait_for(lambda: len(ap.overrides) > 10)
            ap.roll = 7.0  # [rad]: out of +-pi, as an unwrapped angle would be
            assert ap.wait_for(lambda: any("failsafe" in s for s in logs), 5.0)
        finally:
            stop.set()
            t.join(10)
    res = box["res"]
    assert res.pilot.counters.attitude_invalid > 0
    fs = [s for s in logs if "failsafe" in s]
    assert "wild values" in fs[0] and "roll 7.0 rad" in fs[0], fs
    assert any("wild ATTITUDE" in s for s in logs)


def test_no_engagement_within_connect_timeout_exits_3():
    # an autopilot that answers but never goes to MANUAL: --connect-timeout bounds the wait
    with ScriptedAutopilot(mode=ids.PlaneMode.FBWA) as ap:
        cfg = CompanionConfig(connect=f"udpout:127.0.0.1:{ap.port}", controller="pi", connect_timeout_s=1.5)
        res = run(cfg, log=lambda s: None)
    assert res.exit_code == 3 and res.reason.startswith("no engagement within --connect-timeout 1.5 s")
    assert not ap.overrides or all(ap.chan(m, 1) == 0 for _t, m in ap.overrides)
