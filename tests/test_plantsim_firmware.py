"""ArduPilot 4.6 and 4.7 as the plant presents them: parameter names, the ground-station id rule,
RC_OPTIONS bit 1 and RC_OVERRIDE_TIME; --param start values and their errors on a real process.

Oracles: ArduPilot's sources. 4.7 renamed SYSID_MYGCS/SYSID_THISMAV to MAV_GCS_SYSID/MAV_SYSID and
added MAV_GCS_SYSID_HI (``GCS::sysid_is_gcs``: a range when HI > MAV_GCS_SYSID, else the one id);
RC_OPTIONS bit 1 is ``IGNORE_OVERRIDES``; RC_OVERRIDE_TIME 0 disables overrides, -1 never times out
(``RC_Channel::has_override``).
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import free_udp_port  # noqa: E402
from procs import ENV  # noqa: E402

from plantsim.autopilot import Autopilot, AutopilotConfig
from protocol.codec import Codec
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.params import PARAMS, Firmware, ParamType, param_table

IGN = 65535


def wire(msg: MAVLinkMessage, src: int = 255, comp: int = 191) -> MAVLinkMessage:
    mav = dialect.MAVLink(None, srcSystem=src, srcComponent=comp)
    (frame,) = Codec(1, 1).feed(bytes(msg.pack(mav)))
    assert frame.ok and frame.msg is not None
    return frame.msg


def rc(ail: int) -> MAVLinkMessage:
    return dialect.MAVLink_rc_channels_override_message(1, 1, ail, IGN, IGN, IGN, IGN, IGN, IGN, IGN)


def plane(firmware: str = "4.7", **params: float) -> Autopilot:
    ap = Autopilot(AutopilotConfig(seed=0, firmware=Firmware(firmware), params=tuple(params.items())))
    ap.start(0.0)
    return ap


def servo1_after(ap: Autopilot, ail: int, src: int, seconds: float = 0.5) -> int:
    ap.handle(wire(rc(ail), src=src), 0.0)
    ap.advance_to(ap.time_us + int(seconds * 1e6), 0.0)
    return ap.servo_pwm()[0]


def test_parameter_names_per_version() -> None:
    names46 = {p.name for p in param_table("4.6")}
    names47 = {p.name for p in param_table("4.7")}
    assert {"SYSID_MYGCS", "SYSID_THISMAV"} <= names46
    assert not {"MAV_GCS_SYSID", "MAV_GCS_SYSID_HI", "MAV_SYSID"} & names46
    assert {"MAV_GCS_SYSID", "MAV_GCS_SYSID_HI", "MAV_SYSID"} <= names47
    assert not {"SYSID_MYGCS", "SYSID_THISMAV"} & names47
    common = {"RC_OPTIONS", "RC_OVERRIDE_TIME", "FS_SHORT_ACTN", "FS_SHORT_TIMEOUT",
              "FS_LONG_ACTN", "FS_LONG_TIMEOUT", "FS_GCS_ENABL", "THR_FAILSAFE", "THR_FS_VALUE"}  # fmt: skip
    assert common <= names46 and common <= names47
    assert PARAMS == param_table("4.7")  # the default


def test_defaults_are_ardupilots() -> None:
    ap = plane("4.7")
    p = ap.params
    assert (p.get("MAV_GCS_SYSID"), p.get("MAV_GCS_SYSID_HI"), p.get("MAV_SYSID")) == (255, 0, 1)
    assert p.get("RC_OVERRIDE_TIME") == 3.0 and p.get("RC_OPTIONS") == 0
    assert (p.get("FS_SHORT_TIMEOUT"), p.get("FS_LONG_TIMEOUT")) == (1.5, 5.0)
    assert (p.get("FS_SHORT_ACTN"), p.get("FS_LONG_ACTN"), p.get("FS_GCS_ENABL")) == (0, 0, 0)
    assert p.spec("RC_OPTIONS").type == ParamType.INT32
    assert plane("4.6").params.get("SYSID_MYGCS") == 255


@pytest.mark.parametrize(
    ("lo", "hi", "accepted", "refused"),
    [
        (255, 0, [255], [254, 250, 1]),  # HI below: one id
        (255, 255, [255], [254]),  # HI equal: one id
        (250, 255, [250, 253, 255], [249, 1]),  # a range
        (1, 255, [1, 42, 255], []),  # everything
    ],
)
def test_gcs_id_range_on_4_7(lo: int, hi: int, accepted: list[int], refused: list[int]) -> None:
    for src in accepted:
        ap = plane("4.7", MAV_GCS_SYSID=lo, MAV_GCS_SYSID_HI=hi)
        assert servo1_after(ap, 1700, src) == 1700, src
    for src in refused:
        ap = plane("4.7", MAV_GCS_SYSID=lo, MAV_GCS_SYSID_HI=hi)
        assert servo1_after(ap, 1700, src) == 1500, src
        assert ap.counters.overrides_ignored == 1


def test_4_6_has_one_gcs_id() -> None:
    ap = plane("4.6", SYSID_MYGCS=250)
    assert servo1_after(ap, 1700, 255) == 1500
    assert servo1_after(ap, 1700, 250) == 1700


@pytest.mark.parametrize("firmware", ["4.6", "4.7"])
def test_rc_options_bit_1_ignores_overrides(firmware: str) -> None:
    ap = plane(firmware, RC_OPTIONS=2)
    assert servo1_after(ap, 1700, 255) == 1500
    assert ap.counters.overrides_accepted == 1  # received from the GCS, then ignored
    assert ap.failsafe_state == 0  # the receiver is still there
    other = plane(firmware, RC_OPTIONS=1 << 5)  # another bit: overrides work
    assert servo1_after(other, 1700, 255) == 1700


def test_rc_override_time() -> None:
    ap = plane("4.7")  # default 3 s
    assert servo1_after(ap, 1700, 255, 2.9) == 1700
    ap.advance_to(ap.time_us + 200_000, 0.0)
    assert ap.servo_pwm()[0] < 1700  # timed out at 3 s: back to the receiver's trim
    ap.advance_to(ap.time_us + 1_000_000, 0.0)
    assert ap.servo_pwm()[0] == 1500
    assert servo1_after(plane("4.7", RC_OVERRIDE_TIME=0), 1700, 255) == 1500  # 0: disabled
    forever = plane("4.7", RC_OVERRIDE_TIME=-1)
    assert servo1_after(forever, 1700, 255, 60.0) == 1700  # -1: never times out


def test_sysid_parameter_sets_our_id() -> None:
    ap = plane("4.7", MAV_SYSID=7)
    assert ap.sysid == 7 and ap.heartbeat().get_type() == "HEARTBEAT"
    assert plane("4.6", SYSID_THISMAV=9).sysid == 9


# -- the real process ----------------------------------------------------------------------------
def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "plantsim.cli", *args],
        capture_output=True, text=True, env=ENV, timeout=60,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--param", "SYSID_MYGCS=200"], "ArduPilot 4.7 calls it MAV_GCS_SYSID"),
        (["--firmware", "4.6", "--param", "MAV_GCS_SYSID=200"], "4.6 calls it SYSID_MYGCS"),
        (["--param", "RC_OPTIOMS=2"], "did you mean RC_OPTIONS"),
        (["--param", "RC_OVERRIDE_TIME=-5"], "outside"),
        (["--param", "RC_OPTIONS"], "NAME=VALUE"),
        (["--firmware", "4.5"], "invalid choice"),
    ],
)
def test_bad_param_exits_2_with_the_option_named(args: list[str], words: str) -> None:
    port = free_udp_port()
    r = _run("--connect", f"udpout:127.0.0.1:{port}", "--max-time", "1", *args)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert words in r.stderr
    assert "--param" in r.stderr or "--firmware" in r.stderr


@pytest.mark.parametrize(
    ("firmware", "name"), [("4.6", "SYSID_MYGCS"), ("4.7", "MAV_GCS_SYSID")]
)
def test_param_start_values_over_udp(firmware: str, name: str) -> None:
    from pymavlink import mavutil

    import protocol.mavlink  # noqa: F401

    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=200)
    p = subprocess.Popen(
        [sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}",
         "--firmware", firmware, "--param", f"{name}=200", "--param", "RC_OPTIONS=2",
         "--max-time", "30", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    try:
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=20) is not None
        got = {}
        for want in (name, "RC_OPTIONS"):
            gcs.mav.param_request_read_send(1, 1, want.encode(), -1)
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert m is not None
            got[m.param_id] = m.param_value
        assert got == {name: 200.0, "RC_OPTIONS": 2.0}
        assert gcs.recv_match(type="PARAM_VALUE", blocking=False) is None
        # our id 200 is the ground station now, but RC_OPTIONS=2 ignores its overrides
        for _ in range(10):
            gcs.mav.rc_channels_override_send(1, 1, 1800, IGN, IGN, IGN, IGN, IGN, IGN, IGN)
        servo = None
        for _ in range(10):
            m = gcs.recv_match(type="SERVO_OUTPUT_RAW", blocking=True, timeout=2)
            servo = m.servo1_raw if m is not None else servo
        assert servo == 1500
    finally:
        p.terminate()
        p.wait(10)
        gcs.close()
