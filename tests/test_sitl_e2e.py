"""End to end: plantsim and the companion as two processes over real UDP, lockstep, recorded to MCAP.

The figures are checked on the TRUE roll angle (what the plant sends in ATTITUDE) and, separately,
on the augmented output where a controller has one (docs/design.md section 4).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from strict_records import validate_strict

from companion.controller import ControllerKind, ControllerSpec, build_controller
from companion.references import ReferenceKind, reference_rad
from plantsim.dynamics import Simulation, SimulationConfig
from protocol import topics
from protocol.pwm import RcChannelMap
from protocol.recording import CONTROL_SCHEMA
from tools.logs.columns import read_flight
from tools.logs.metrics import control_arrays

STEP_DEG = 30.0


def _sitl(tmp_path_factory, controller: str, duration: float, *extra: str) -> dict:
    out = tmp_path_factory.mktemp(controller)
    cmd = [sys.executable, "-m", "tools", "sitl", "--controller", controller, "--duration", f"{duration:g}",
           "--amplitude", f"{STEP_DEG:g}", "--no-plot", "--json", "--out", str(out), "--timeout", "240", *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


@pytest.fixture(scope="module")
def pi_flight(tmp_path_factory):
    return _sitl(tmp_path_factory, "pi", 120.0)


@pytest.fixture(scope="module")
def ffc_thesis_flight(tmp_path_factory):
    return _sitl(tmp_path_factory, "pi-ffc-thesis", 60.0)


@pytest.fixture(scope="module")
def ffc_flight(tmp_path_factory):
    return _sitl(tmp_path_factory, "pi-ffc", 60.0)


def test_pi_true_roll_matches_thesis_table_3_2_1(pi_flight):
    # thesis Table 3.2.1 (MATLAB stepinfo of feedback(C G, 1)); 5 % for a discrete 50 Hz loop with
    # integer PWM against MATLAB's continuous response on its own time grid
    m = pi_flight["step"]["true_roll"]
    assert m["rise_time_s"] == pytest.approx(8.39, rel=0.05)
    assert m["settling_time_s"] == pytest.approx(17.61, rel=0.05)
    assert m["undershoot_pct"] == pytest.approx(35.72, rel=0.05)
    assert m["final_value"] == pytest.approx(1.0, abs=0.01)


def test_pi_recording_equals_offline_discrete_loop(pi_flight):
    """Every recorded sample equals an offline simulation of the same discrete loop (same PWM) to 1e-9."""
    flight = read_flight(pi_flight["mcap"])
    c = control_arrays(flight)
    cfg = flight.config
    ctl = build_controller(ControllerSpec(kind=ControllerKind(cfg["controller"]), model=cfg["model"],
                                          params=cfg["params"]), 1.0 / cfg["rate_hz"],
                           u_limit_rad=cfg["aileron_limit_rad"])
    ctl.reset(0.0)
    sim = Simulation(SimulationConfig(model=cfg["model"]), seed=0)
    rc = RcChannelMap()
    lim = cfg["aileron_limit_rad"]
    dt = 1.0 / cfg["rate_hz"]
    n = len(c["t_s"])
    roll = np.empty(n)
    pwm = np.empty(n, dtype=int)
    u = np.empty(n)
    # the first tick uses the plant's state at engage: still at rest (nothing was commanded before)
    obs = sim.observation
    for k in range(n):
        y = float(np.float32(obs.roll_measured_rad))  # ATTITUDE carries float32
        t_rel = round(k * dt * 1000) / 1000  # the companion's loop time: time_boot_ms / 1000
        r = reference_rad(ReferenceKind(cfg["reference"]), t_rel, cfg["amplitude_rad"],
                          start_s=cfg["reference_start_s"], bank_limit_rad=cfg["bank_limit_rad"])
        st = ctl.step(r, y)
        pwm[k] = rc.pwm_from_norm(st.u_rad / lim)
        u[k] = st.u_rad
        roll[k] = y
        obs = sim.step(rc.norm_from_pwm(int(pwm[k])) * math.radians(21.5), 0.0, dt)
    np.testing.assert_allclose(c["roll_rad"], roll, atol=1e-9, rtol=0)
    np.testing.assert_allclose(c["aileron_rad"], u, atol=1e-9, rtol=0)
    np.testing.assert_array_equal(c["aileron_pwm"].astype(int), pwm)
    np.testing.assert_allclose(c["t_s"], np.arange(n) * dt, atol=1e-9)


def test_pi_ffc_thesis_augmented_tracks_true_roll_does_not(ffc_thesis_flight):
    st = ffc_thesis_flight["step"]
    aug, true = st["augmented"], st["true_roll"]
    # thesis Table 4.4.1 (L = 100): settling min 0.9886, no undershoot, on the AUGMENTED output
    assert aug["settling_min"] == pytest.approx(0.9886, abs=0.01)
    assert aug["undershoot_pct"] < 0.5
    assert aug["final_value"] == pytest.approx(1.0, abs=0.01)
    # the aircraft's roll angle stays below 1 % of the step (analytically 0.0017 of it)
    assert abs(true["final_value"]) < 0.01


def test_pi_ffc_true_roll_tracks_without_steady_state_error(ffc_flight):
    m = ffc_flight["step"]["true_roll"]
    assert m["final_value"] == pytest.approx(1.0, abs=0.005)
    assert math.isfinite(m["settling_time_s"]) and m["settling_time_s"] < 60.0


def test_mcap_valid_schemas_and_counts_add_up(pi_flight):
    path = pi_flight["mcap"]
    counts: dict[str, int] = {}
    ticks_recorded = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        validators: dict[int, jsonschema.Draft202012Validator] = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding == "json":
                v = validators.get(schema.id)
                if v is None:
                    sc = json.loads(schema.data)
                    jsonschema.Draft202012Validator.check_schema(sc)
                    v = validators[schema.id] = jsonschema.Draft202012Validator(sc)
                doc = json.loads(message.data)
                v.validate(doc)
                if channel.topic == topics.CONTROL:
                    ticks_recorded.append(doc["tick"])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    comp = pi_flight["companion"]
    assert comp["recorder"]["dropped"] == 0 and comp["recorder"]["error"] is None
    ticks = comp["pilot"]["ticks"]
    # one control record per tick, numbered 1..N, and one override sent per tick (+1 release at exit)
    assert ticks_recorded == list(range(1, ticks + 1))
    assert counts["mavlink/tx/RC_CHANNELS_OVERRIDE"] == ticks + comp["pilot"]["releases"]
    # every ATTITUDE the companion received is in the file
    assert counts["mavlink/rx/ATTITUDE"] == comp["pilot"]["attitude_rx"]
    assert counts[topics.RAW_RX] == sum(v for k, v in counts.items() if k.startswith(topics.RX_PREFIX))
    assert counts[topics.RAW_TX] == sum(v for k, v in counts.items() if k.startswith(topics.TX_PREFIX))
    cfg = json.loads(meta[topics.CONFIG_METADATA]["config"])
    assert cfg["controller"] == "pi" and cfg["clock"] == "lockstep"
    desc = json.loads(meta[topics.CONTROLLER_METADATA]["describe"])
    assert {"A", "B", "C", "D", "dt_s"} <= set(desc)


def test_every_recorded_key_is_declared(pi_flight):
    """Every message of the flight validates against its schema admitting no undeclared key."""
    keys = validate_strict(pi_flight["mcap"])
    assert keys[topics.CONTROL] >= set(CONTROL_SCHEMA["required"]) | {"roll_rate_rad_s", "dry_run", "envelope"}
    assert "mavlink/rx/ATTITUDE" in keys and topics.EVENTS in keys


def test_wrong_sign_gain_is_reported_diverged_without_step_figures(tmp_path):
    """kp = -0.5 drives the roll away from the reference: the summary says so and quotes no rise,
    settling or overshoot (they would describe a response that never tracked)."""
    cmd = [sys.executable, "-m", "tools", "sitl", "--controller", "pi", "--param", "kp=-0.5", "--duration", "20",
           "--no-plot", "--out", str(tmp_path), "--timeout", "120"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    summary = json.loads((tmp_path / "summary.json").read_text())
    m = summary["step"]["true_roll"]
    assert m["verdict"] == "diverged", m
    assert "protection" in validate_strict(summary["mcap"])[topics.CONTROL]  # the releasing tick's record
    # released by the envelope (companion exit 4) before it ran far: the roll ends on the wrong side
    assert summary["companion_exit"] == 4
    assert m["rise_time_s"] is None and m["settling_time_s"] is None and m["final_value"] < 0
    line = next(x for x in p.stdout.splitlines() if "TRUE roll" in x)
    assert "DIVERGED" in line and "rise" not in line.split(";")[0] and "settling " not in line
