"""A new controller kind is one registry entry and one parameters record (companion.registry).

``tests/dummy_kind.py`` registers ``p-test`` (a P controller) and runs the real ``companion``
program; this test flies it: ``--help`` lists it, ``--param`` is checked against its record, and a
lockstep flight against plantsim (two processes, loopback UDP) records its parameters, its
description and its term on every tick.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import time

import pytest
from conftest import free_udp_port
from mcap.reader import make_reader
from procs import ENV, Proc, plant

from companion import registry
from protocol import topics

HERE = pathlib.Path(__file__).resolve().parent
DUMMY = [sys.executable, str(HERE / "dummy_kind.py")]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*DUMMY, *args], capture_output=True, text=True, timeout=60, env=ENV)


def test_help_lists_the_registered_kind_with_its_summary():
    p = _run("--help")
    assert p.returncode == 0, p.stderr
    assert "p-test" in p.stdout and "registered by a test" in p.stdout


@pytest.mark.parametrize(("param", "named"), [("nope=1", "nope"), ("kp=-1", "kp"), ("kp=nan", "kp")])
def test_param_is_checked_against_the_kinds_record(param, named):
    p = _run("--controller", "p-test", "--param", param, "--duration", "1")
    assert p.returncode == 2, p.stderr
    assert named in p.stderr


def test_register_refuses_a_taken_name():
    with pytest.raises(ValueError, match="already registered"):
        registry.register(registry.ENTRIES["pi"])


def test_the_registered_kind_flies_and_is_recorded(tmp_path):
    port = free_udp_port()
    rec = tmp_path / "p.mcap"
    comp = Proc([*DUMMY, "--connect", f"udpin:127.0.0.1:{port}", "--clock", "lockstep", "--duration", "10",
                 "--controller", "p-test", "--param", "kp=0.04", "--record", str(rec), "--quiet",
                 "--connect-timeout", "60"])
    time.sleep(0.3)
    pl = plant(port, "--clock", "lockstep", "--quiet")
    try:
        assert comp.wait(120) == 0, "\n".join(comp.lines[-20:])
    finally:
        pl.stop()
        comp.stop()
    control, meta = [], {}
    with open(rec, "rb") as f:
        reader = make_reader(f)
        for _s, _ch, m in reader.iter_messages(topics=[topics.CONTROL]):
            control.append(json.loads(m.data))
        for md in reader.iter_metadata():
            meta[md.name] = md.metadata
    stepped = [c for c in control if c.get("stepped")]
    assert len(stepped) > 100
    assert all(set(c["terms"]) == {"p", "saturated", "held"} for c in stepped)
    # the term is the kind's own output: kp times the error
    assert all(abs(c["terms"]["p"] - 0.04 * c["error_rad"]) < 1e-9 for c in stepped if not c["terms"]["held"])
    describe = json.loads(meta[topics.CONTROLLER_METADATA]["describe"])
    assert describe["kind"] == "p-test" and describe["params"] == {"kp": 0.04}
    config = json.loads(meta[topics.CONFIG_METADATA]["config"])
    assert config["controller"] == "p-test"
