"""The pilot tells a controller that counts them the periods the realtime loop skipped after an overrun.

A controller (``pi``, wrapped) declares ``counts_missed``; one of its steps sleeps five periods, so
the loop skips at least three; the pilot calls its ``skip`` before the next step with the periods
skipped since the last one (the loop's count is the oracle; no time is asserted). ``plan``'s own
``skip`` (its model advanced with the held aileron) is tests/test_planner.py's.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from scripted_autopilot import ScriptedAutopilot

from companion.config import CompanionConfig
from companion.controller import build_controller
from companion.loop import run


class _Counting:
    counts_missed = True

    def __init__(self, inner: Any, period_s: float) -> None:
        self._inner = inner
        self._period_s = period_s
        self.steps = 0
        self.skips: list[tuple[int, int]] = []  # (the step it came before, periods)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def skip(self, n: int) -> None:
        self.skips.append((self.steps, n))

    def step(self, *a: Any, **kw: Any) -> Any:
        self.steps += 1
        if self.steps == 30:
            time.sleep(5 * self._period_s)  # an overrun of whole periods
        return self._inner.step(*a, **kw)


def test_the_pilot_passes_the_skipped_periods_to_the_controller() -> None:
    with ScriptedAutopilot() as ap:
        cfg = CompanionConfig(connect=f"udpout:127.0.0.1:{ap.port}", controller="pi", duration_s=0,
                              heartbeat_timeout_s=1.0)
        ctl = _Counting(build_controller(cfg.controller_spec(), cfg.period_s, u_limit_rad=cfg.aileron_limit_rad),
                        cfg.period_s)
        stop = threading.Event()
        box: dict[str, Any] = {}
        t = threading.Thread(target=lambda: box.setdefault("res", run(cfg, stop=stop, log=lambda s: None,
                                                                      controller=ctl)), daemon=True)
        t.start()
        try:
            assert ap.wait_for(lambda: ctl.steps > 60)
        finally:
            stop.set()
            t.join(10)
    res = box["res"]
    missed = res.timing.missed_deadlines
    told = sum(n for _k, n in ctl.skips)
    assert any(k == 30 and n >= 3 for k, n in ctl.skips), ctl.skips  # before the step after the slow one
    assert 3 <= told <= missed, (told, missed, ctl.skips)
