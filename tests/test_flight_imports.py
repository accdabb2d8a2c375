"""The flight processes import only what they fly with; the flight's controllers equal python-control's.

A real lockstep flight (companion and plantsim as two processes over UDP) is run through a
wrapper that calls each program's ``main`` and then reports what is in ``sys.modules``:
neither process may have loaded python-control or matplotlib, nor scipy at all (the realisation
writes out scipy.signal's formulas; the matrix exponential, the balancing and the Riccati equation
are numpy's, in protocol.expm and companion.design._linalg: scipy.linalg's import alone cost each
flight process about 0.11 CPU s), nor HiGHS, which ``plan`` runs in a solver process of its own. Every
kind the registry lists is also built as the CLI builds it, in one process with both CLIs
imported, with its model check, and that process must not have loaded scipy either. The second
half checks that those formulas give the discrete controllers that python-control and
scipy.signal build, to 1e-9.
"""

from __future__ import annotations

import json
import os
import sys
import time

import control as ct
import numpy as np
import pytest
import scipy.signal as sig
from conftest import free_udp_port
from procs import Proc

from companion.controller import ControllerKind, ControllerSpec, build_controller, closed_form
from companion.design.models import F16_ROLL_DEN, F16_ROLL_NUM, Model
from companion.design.realise import DiscretisationMethod, discretise, tf2ss
from companion.registry import ENTRIES, LINEAR_KINDS
from tools.design.compensators import pi_ffc_closed_form
from tools.design.ffc import ffc_closed_form, ffc_split
from tools.design.models import f16_roll_tf, roll_tf
from tools.design.realise import realisation_ss, zoh_plant
from tools.design.twodof import two_dof_closed_form

FORBIDDEN = ("control", "matplotlib", "foxglove", "websockets", "highspy", "scipy")
"""Top-level packages neither flight process may load."""

# Runs a program's main(argv), then writes one JSON line of sys.modules facts to stdout.
_WRAPPER = f"FORBIDDEN = {FORBIDDEN!r}\n" + """\
import json, sys
from importlib import import_module
main = import_module(sys.argv[1]).main
rc = main(sys.argv[2:])
mods = sorted(sys.modules)
print(json.dumps({"rc": rc, "n_modules": len(mods),
                  "forbidden": [m for m in mods if m.split(".")[0] in FORBIDDEN]}))
"""


def _wrapped(module: str, *args: str) -> Proc:
    return Proc([sys.executable, "-c", _WRAPPER, module, *args])


def _facts(proc: Proc) -> dict:
    out = proc.stdout().strip().splitlines()
    assert out, "no report on stdout; stderr:\n" + "\n".join(proc.lines[-20:])
    return json.loads(out[-1])


@pytest.mark.parametrize("controller", ["ff-2dof", "pi-ffc-2dof", "pi-ffc-thesis", "plan"])
def test_a_lockstep_flight_imports_neither_control_nor_matplotlib_nor_scipy_nor_the_live_view(tmp_path, controller):
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = _wrapped("companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "lockstep",
                    "--duration", "20", "--controller", controller, "--record", str(rec), "--quiet")
    time.sleep(0.3)
    pl = _wrapped("plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", "--clock", "lockstep", "--quiet")
    try:
        assert comp.wait(60) == 0, "\n".join(comp.lines[-20:])
        c = _facts(comp)
        pl.stop()
        p = _facts(pl)
    finally:
        pl.stop()
        comp.stop()
    assert c["rc"] == 0 and c["forbidden"] == [], c
    assert p["forbidden"] == [], p
    assert rec.stat().st_size > 0


# Imports both CLIs, then builds every registry kind for each built-in model it flies as the
# companion's CLI does (its parsed config, build_controller), with the model check the pilot builds
# beside it (plan's own is left to the lockstep flights above: each shadow starts a solver process),
# and the plant's simulation of each model; then reports the forbidden modules loaded.
_BUILD_ALL = f"FORBIDDEN = {FORBIDDEN!r}\n" + """\
import json, sys
import companion.cli, plantsim.cli
from companion.cli import config_from_args, parse_args
from companion.controller import build_controller
from companion.model_check import ModelCheck, expected_settling_s
from companion.registry import ENTRIES
from plantsim.dynamics import Simulation, SimulationConfig
from protocol.modelfile import BUILTIN_MODEL_NAMES
built = []
for kind, e in ENTRIES.items():
    for model in e.models or BUILTIN_MODEL_NAMES:
        config = config_from_args(parse_args(["--controller", kind, "--model", model]))
        make = lambda: build_controller(config.controller_spec(), config.period_s, u_limit_rad=config.aileron_limit_rad)
        c = make()
        c.step(0.1, 0.0)
        if kind != "plan":
            ModelCheck(make, config.model, config.period_s)
            expected_settling_s(make, config.model, config.period_s)
        built.append(f"{kind}@{model}")
        del c
for model in BUILTIN_MODEL_NAMES:
    Simulation(SimulationConfig(model=model), seed=1).step(0.01, 0.0, 0.02)
print(json.dumps({"built": built, "forbidden": sorted(m for m in sys.modules if m.split(".")[0] in FORBIDDEN)}))
"""


def test_every_kind_built_as_the_cli_builds_it_imports_no_scipy():
    proc = Proc([sys.executable, "-c", _BUILD_ALL])
    assert proc.wait(120) == 0, "\n".join(proc.lines[-20:])
    facts = _facts(proc)
    assert facts["forbidden"] == [], facts
    kinds = {b.split("@")[0] for b in facts["built"]}
    assert kinds == set(ENTRIES) and {"ff-2dof", "plan"} <= kinds, facts["built"]


# --- the flight's realisation against python-control and scipy.signal -------------------------

DT = 0.02
Z = np.exp(1j * np.array([0.001, 0.01, 0.1, 0.5, 1.0, 2.0, 3.0]))  # points on the unit circle


def _frd(a, b, c, d, z):
    n = a.shape[0]
    return np.array([c @ np.linalg.solve(zz * np.eye(n) - a, b) + d if n else d for zz in z])


def _design_closed_form(kind: ControllerKind, model: str, p: dict[str, float]):
    """The same controller from the python-control side of the design layer."""
    g = roll_tf(model)
    if kind is ControllerKind.PI:
        return {"u": np.array([p["kp"], p["ki"]])}, np.array([1.0, 0.0])
    if kind is ControllerKind.PI_FFC_THESIS:
        cf = ffc_closed_form([p["kp"], p["ki"]], [1.0, 0.0], ffc_split(g, (p["a1"], p["a2"]), (p["b1"], p["b2"])), p["L"])
        return {"u": cf["u"], "w": cf["w"]}, cf["den"]
    if kind in (ControllerKind.PI_FFC, ControllerKind.FF_2DOF, ControllerKind.PLAN):
        # ff-2dof's and plan's closed form: their feedback, pi-ffc's K
        cf = pi_ffc_closed_form(p["kp"], p["ki"], g, p["beta"])
        return {"u": cf["u"], "w": cf["w"]}, cf["den"]
    if kind is ControllerKind.PID:
        from tools.design.pid import pid_tf

        # K from python-control, scaled to the registry's denominator s (tf s + 1); the set-point
        # weighting is F = (b kp s + ki)(tf s + 1) / num(K), and with it (as closed_form writes it)
        # den = den(K) num(K), u = num(K)^2, u_r = num(K) (num(F) - num(K))
        c = pid_tf(p["kp"], p["ki"], p["kd"], p["tf_s"])
        scale = p["tf_s"] / float(c.den[0][0][0])
        k_num, k_den = scale * np.asarray(c.num[0][0], float), scale * np.asarray(c.den[0][0], float)
        f_num = np.polymul([p["b"] * p["kp"], p["ki"]], [p["tf_s"], 1.0])
        return ({"u": np.polymul(k_num, k_num), "u_r": np.polymul(k_num, np.polysub(f_num, k_num))},
                np.polymul(k_den, k_num))
    from tools.design.twodof import TwoDOFParams

    cf = two_dof_closed_form(TwoDOFParams(**p), g)
    return {"u": cf["u"], "u_r": cf["u_r"], "w": cf["w"], "w_r": cf["w_r"]}, cf["den"]


def _tustin(num, den, z):
    # Tustin's definition: H_d(z) = H(s) at s = (2/T)(z - 1)/(z + 1), H evaluated by python-control.
    # (Not sample_system(tf): its tf -> ss -> tf round trip loses 3e-4 at 0.05 rad/s on the
    # 7th-order thesis FFC, measured; the realisation here agrees with the definition to 1e-14.)
    return np.asarray(ct.tf(num, den)(2.0 / DT * (z - 1.0) / (z + 1.0))).ravel()


@pytest.mark.parametrize("model", [m.value for m in Model])
@pytest.mark.parametrize("kind", LINEAR_KINDS)
def test_flight_controller_equals_python_control_tustin(kind, model):
    # oracle 1: the closed form from the python-control design functions, Tustin by definition,
    # frequency responses on the unit circle to 1e-9 (relative)
    spec = ControllerSpec(kind, model=model)
    r = build_controller(spec, DT).realisation
    outputs, den = _design_closed_form(kind, model, spec.effective_params())
    for name in ("u", "w"):
        if name not in outputs:
            continue
        row = r.outputs.index(name)
        if kind in (ControllerKind.PI_FFC_2DOF, ControllerKind.PID):
            # inputs [r, y]: y -> out is -num/den; r -> out is (num + num_r)/den
            want_r = _tustin(np.polyadd(outputs[name], outputs[f"{name}_r"]), den, Z)
            got_r = _frd(r.a, r.b[:, 0], r.c[row], r.d[row, 0], Z)
            got_y = _frd(r.a, r.b[:, 1], r.c[row], r.d[row, 1], Z)
            np.testing.assert_allclose(got_r, want_r, rtol=1e-9, atol=1e-12, err_msg=f"{name} from r")
            np.testing.assert_allclose(got_y, -_tustin(outputs[name], den, Z), rtol=1e-9, atol=1e-12,
                                       err_msg=f"{name} from y")
        else:
            got = _frd(r.a, r.b[:, 0], r.c[row], r.d[row, 0], Z)
            np.testing.assert_allclose(got, _tustin(outputs[name], den, Z), rtol=1e-9, atol=1e-12, err_msg=name)
    # oracle 2: python-control's own discretisation of the same continuous realisation, to 1e-9
    sys_d = ct.sample_system(realisation_ss(r), DT, method="tustin")
    for got, want in zip((r.a, r.b, r.c, r.d), ct.ssdata(sys_d), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * max(1.0, float(np.abs(want).max())))


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_closed_form_equals_the_python_control_design_functions(kind):
    # oracle: the ct.TransferFunction-taking design functions; same polynomials to 1e-12
    spec = ControllerSpec(kind)
    outputs, den = closed_form(spec)
    want, want_den = _design_closed_form(kind, "thesis-roll", spec.effective_params())
    np.testing.assert_allclose(den, want_den, rtol=1e-12)
    for name, num in want.items():
        np.testing.assert_allclose(outputs[name], num, rtol=1e-12, atol=1e-15, err_msg=name)


def test_tf2ss_and_discretise_are_scipy_signal():
    # oracle: scipy.signal.tf2ss and cont2discrete. tf2ss and Tustin are their formulas written out
    # and evaluated the same way: bit for bit. ZOH's exponential is protocol.expm's, not scipy's:
    # to its tolerance against scipy's, 1e-14 of the largest entry (tests/test_expm.py)
    cf = pi_ffc_closed_form(0.5, 0.034, roll_tf("thesis-roll"), 0.5)
    nums = np.vstack([np.concatenate([np.zeros(len(cf["den"]) - len(cf[k])), cf[k]]) for k in ("u", "w", "e_aug")])
    mine = tf2ss(nums, cf["den"])
    theirs = sig.tf2ss(nums, cf["den"])
    for m, t in zip(mine, theirs, strict=True):
        np.testing.assert_array_equal(m, t)
    for method in DiscretisationMethod:
        got = discretise(mine, DT, method)
        want = sig.cont2discrete(theirs, DT, method=method.value)[:4]
        for m, t in zip(got, want, strict=True):
            if method is DiscretisationMethod.TUSTIN:
                np.testing.assert_array_equal(m, t)
            else:
                assert np.abs(m - t).max() <= 1e-14 * np.abs(t).max()


def test_zoh_plant_equals_python_control_zoh():
    # oracle: python-control's sample_system(ss(G), dt, "zoh"): the same matrices to 1e-12
    g = roll_tf("thesis-roll")
    got = zoh_plant(g, DT)
    want = ct.ssdata(ct.sample_system(ct.ss(g), DT, method="zoh"))
    for m, w in zip(got, want, strict=True):
        np.testing.assert_allclose(m, w, rtol=1e-12, atol=1e-15)


def test_f16_roll_constants_are_the_state_space_computation():
    # oracle: f16_roll_tf() (python-control ss2tf of eq. 2.3.1-2.3.4); the stored constants to 1e-12
    g = f16_roll_tf()
    np.testing.assert_allclose(F16_ROLL_NUM, g.num[0][0], rtol=1e-12)
    np.testing.assert_allclose(F16_ROLL_DEN, g.den[0][0], rtol=1e-12)


def test_a_flight_needs_no_live_extra(tmp_path):
    """Without foxglove-sdk (the 'live' extra) a recorded flight flies; --live exits 2 and says what to install."""
    shadow = tmp_path / "no_live"
    (shadow / "foxglove").mkdir(parents=True)
    (shadow / "foxglove" / "__init__.py").write_text("raise ImportError('foxglove-sdk is not installed here')\n")
    env = {"PYTHONPATH": os.pathsep.join([str(shadow), os.environ.get("PYTHONPATH", "")])}
    port = free_udp_port()
    comp = Proc([sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", "lockstep",
                 "--duration", "5", "--record", str(tmp_path / "f.mcap"), "--quiet"], env=env)
    time.sleep(0.3)
    pl = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", "--clock", "lockstep",
               "--quiet"], env=env)
    try:
        assert comp.wait(60) == 0, "\n".join(comp.lines[-20:])
    finally:
        pl.stop()
        comp.stop()
    live = Proc([sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{free_udp_port()}",
                 "--record", str(tmp_path / "g.mcap"), "--live", "0"], env=env)
    assert live.wait(30) == 2
    assert any("--live" in ln and "rollpilot[live]" in ln for ln in live.lines), live.lines
