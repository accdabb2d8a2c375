"""``companion --config FILE``: every option as a key, the command line wins, unknown keys named."""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import replace

import pytest
from procs import ENV

from companion.cli import build_parser, config_from_args, parse_args
from companion.config_file import option_keys
from protocol.errors import ConfigError


def _write(tmp_path, text):
    p = tmp_path / "companion.toml"
    p.write_text(text)
    return str(p)


def test_every_option_is_a_key_and_the_command_line_wins(tmp_path):
    path = _write(tmp_path, '''
connect = "/dev/serial/by-id/usb-ArduPilot-if00"
baud = 921600
rate = 100
engage-channel = 7
engage_threshold = 1700
dry-run = true
output = "manual-control"
param = ["kp=0.2", "ki=0.01"]
duration = 30
''')
    args = parse_args(["--config", path, "--rate", "50", "--param", "kp=0.3"])
    cfg = config_from_args(args)
    assert cfg.connect.endswith("if00") and cfg.baud == 921600
    assert cfg.rate_hz == 50.0  # the command line wins
    assert cfg.engage_channel == 7 and cfg.engage_threshold_pwm == 1700 and cfg.dry_run
    assert cfg.output.value == "manual-control" and cfg.duration_s == 30
    assert cfg.params == {"kp": 0.3, "ki": 0.01}  # repeatable: file first, then the command line
    assert cfg.config_file == path


def test_keys_cover_every_long_option():
    keys = option_keys(build_parser())
    for must in ("connect", "baud", "sysid", "rate", "controller", "engage-channel", "dry-run", "output",
                 "gcs-timeout", "flow-control", "record", "signing-key-file", "stale-timeout"):
        assert must in keys
    assert "config" not in keys and "help" not in keys


@pytest.mark.parametrize("text, words", [
    ("rat = 50", ["unknown key 'rat'", "did you mean 'rate'"]),
    ("[link]\nconnect = 'x'", ["unknown key 'link'"]),
    ("dry-run = 1", ["'dry-run' is a flag"]),
    ("rate = [1, 2]", ["'rate' takes one value"]),
    ("rate = = 3", ["not valid TOML"]),
])
def test_bad_files_name_the_key(tmp_path, text, words):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        parse_args(["--config", path])
    for w in words:
        assert w in str(e.value)
    assert str(e.value).startswith("--config")


def test_process_exits_2_naming_key_and_print_config_round_trips(tmp_path):
    path = _write(tmp_path, "engage-chanel = 7\n")
    r = subprocess.run([sys.executable, "-m", "companion.cli", "--config", path], capture_output=True, text=True,
                       env=ENV, timeout=60)
    assert r.returncode == 2 and "unknown key 'engage-chanel'" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "companion.cli", "--print-config"], capture_output=True, text=True,
                       env=ENV, timeout=60)
    assert r.returncode == 0
    # uncomment every key with a value: the file parses back to the defaults
    body = "\n".join(ln[2:] for ln in r.stdout.splitlines() if re.match(r"^# [a-z-]+ = ", ln))
    p2 = _write(tmp_path, body)
    assert config_from_args(parse_args(["--config", p2])) == replace(config_from_args(parse_args([])), config_file=p2)
