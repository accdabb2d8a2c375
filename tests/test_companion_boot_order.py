"""Boot order: the flight controller's serial device often appears after the companion starts. A
device path that is not there yet is waited for (not a bad option), bounded by --connect-timeout
(then exit 3, which the service unit restarts); a path that is there but cannot be opened stays a
bad option (exit 2, not restarted). Real processes, pseudo-terminals, the shipped unit file."""

from __future__ import annotations

import configparser
import sys
import time
from pathlib import Path

from nullmodem import NullModem
from procs import Proc

ROOT = Path(__file__).resolve().parents[1]


def _companion(*args: str) -> Proc:
    return Proc([sys.executable, "-m", "companion.cli", "--clock", "realtime", "--controller", "pi", *args])


def test_a_device_that_appears_later_is_opened_and_flown(tmp_path: Path) -> None:
    nm = NullModem(tmp_path / "ap", tmp_path / "ttyFC")
    nm.pull(1)  # the flight controller has not enumerated yet: no path
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"{tmp_path / 'ap'},921600",
                  "--max-time", "60", "--quiet"])
    comp = _companion("--connect", f"{tmp_path / 'ttyFC'},921600", "--duration", "0", "--connect-timeout", "60")
    try:
        i = comp.wait_line("not there", 20)
        time.sleep(1.0)
        assert comp.p.poll() is None  # still waiting, not exited
        nm.plug(1)
        try:
            comp.wait_line("ENGAGED on ENGAGE_OK", 30, start=i)
        except AssertionError as exc:  # say which side went quiet: the cable, the plant or the companion
            state = "running" if plant.p.poll() is None else f"exited {plant.p.returncode}"
            raise AssertionError(f"{exc}\nnull modem bytes ap->ttyFC {nm.bytes[0]}, ttyFC->ap {nm.bytes[1]}; "
                                 f"plant {state}; plant stderr:\n" + "\n".join(plant.lines[-20:])) from None
        comp.signal(15)
        assert comp.wait(20) == 0
    finally:
        comp.stop()
        plant.stop()
        nm.close()
    assert not any("Traceback" in ln for ln in comp.lines)


def test_a_device_that_never_appears_ends_with_status_3_naming_it(tmp_path: Path) -> None:
    dev = tmp_path / "serial" / "by-id" / "usb-ArduPilot_fmuv3-if00"
    comp = _companion("--connect", f"{dev},921600", "--connect-timeout", "2")
    try:
        rc = comp.wait(30)
        text = "\n".join(comp.lines) + comp.stdout()
    finally:
        comp.stop()
    assert rc == 3, text
    assert f"serial device {dev} never appeared" in text and "Traceback" not in text


def test_a_device_there_but_not_a_serial_port_is_a_bad_option(tmp_path: Path) -> None:
    notatty = tmp_path / "plain-file"
    notatty.write_text("x")
    comp = _companion("--connect", str(notatty), "--connect-timeout", "2")
    try:
        rc = comp.wait(30)
    finally:
        comp.stop()
    text = "\n".join(comp.lines)
    assert rc == 2 and "--connect" in text and str(notatty) in text, text


def test_the_service_unit_restarts_a_companion_that_waited_in_vain() -> None:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str  # type: ignore[assignment,method-assign]
    unit.read(ROOT / "docs" / "rollpilot-companion.service")
    svc = unit["Service"]
    assert svc["Restart"] in ("on-failure", "always")
    prevented = set(svc.get("RestartPreventExitStatus", "").split())
    assert "3" not in prevented  # no autopilot (the device never appeared) within connect-timeout
    assert "2" in prevented  # a bad option needs a person
    assert unit["Unit"].get("StartLimitIntervalSec") == "0"  # however many restarts it takes
