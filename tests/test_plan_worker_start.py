"""The plan controller's solver process: a fork of a single-threaded flight process, else exec'd; either flies alike.

In a fresh process (one thread, as the companion is when it builds its controller) the worker is
a :class:`companion._fork.ForkedChild`; with ``WORKER_START = "exec"``, or once the process has a
second thread, it is ``python -m companion._plan_worker``. Property: a lockstep (synchronous) flight
of a step against the exact model gives the same ailerons to the bit with each worker, since
both run the same code on the same messages.
"""

from __future__ import annotations

import json
import subprocess
import sys

# companion first: it sets one BLAS thread before numpy loads (protocol.process), as the flight
# processes do; numpy first would start OpenBLAS's pool, and the process would not fork
_FLY = """\
import companion.plan_control as pc
import hashlib, json, math, sys, threading, time
import numpy as np
from companion._fork import ForkedChild
from companion.design.models import THESIS_ROLL_DEN, THESIS_ROLL_NUM
from companion.planner import model_zoh

mode = sys.argv[1]
if mode == "exec":
    pc.WORKER_START = "exec"
elif mode == "threaded":
    threading.Thread(target=time.sleep, args=(30,), daemon=True).start()
dt, amp = 0.02, math.radians(30.0)
ctrl = pc.build_plan_controller(pc.PlanParams(), THESIS_ROLL_NUM, THESIS_ROLL_DEN, dt, math.radians(21.5))
ctrl.synchronous = True
forked = isinstance(ctrl._proc, ForkedChild)
ad, bd, c = model_zoh(THESIS_ROLL_NUM, THESIS_ROLL_DEN, dt, 0.0495)
x = np.zeros(ad.shape[0])
ref = lambda s: amp if s >= 1.0 else 0.0
us = []
for k in range(1000):
    t = k * dt
    s = ctrl.step(ref(t), float(c @ x), ref(t + ctrl.lead_s), ahead=lambda d, tk=t: ref(tk + d))
    us.append(s.u_rad)
    x = ad @ x + bd * s.u_rad
solves = ctrl.solver_stats()["solves"]
ctrl.close()
print(json.dumps({"forked": forked, "solves": solves, "u": hashlib.sha256(np.array(us).tobytes()).hexdigest(),
                  "returncode": ctrl._proc.returncode}))
"""


def _fly(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _FLY, mode], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_forked_worker_plans_as_an_execd_one() -> None:
    fork, execd, threaded = _fly("fork"), _fly("exec"), _fly("threaded")
    assert fork["forked"] and not execd["forked"] and not threaded["forked"]
    assert fork["solves"] >= 1 and fork["solves"] == execd["solves"] == threaded["solves"]
    assert fork["u"] == execd["u"] == threaded["u"]
    # closed: each worker saw its stdin end and exited cleanly
    assert fork["returncode"] == execd["returncode"] == threaded["returncode"] == 0
