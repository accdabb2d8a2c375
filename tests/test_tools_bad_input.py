"""Every tool command turns bad input into a clear error: exit status 2, the option (or file) named,
never a traceback. One table, run through each command's ``main(argv)``; a few rows also through
``python -m tools`` as a user runs them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tools.__main__ import main as tools_main
from tools.logs._synthetic import write_synthetic_flight


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    good = write_synthetic_flight(str(d / "good.mcap"), duration_s=4.0).path
    blob = open(good, "rb").read()
    (d / "empty.mcap").write_bytes(b"")
    (d / "one.mcap").write_bytes(b"\x89")
    (d / "cut.mcap").write_bytes(blob[: len(blob) // 2])  # a writer that was killed: no summary
    (d / "text.mcap").write_bytes(b"hello, not a recording\n")
    (d / "empty.tlog").write_bytes(b"")
    (d / "one.tlog").write_bytes(b"x")
    (d / "junk.tlog").write_bytes(b"\x00" * 8 + b"hello world, not mavlink")
    (d / "adir").mkdir()
    (d / "afile").write_text("x")
    return {"good": good, **{p.name.replace(".", "_"): str(p) for p in d.iterdir()}, "missing": str(d / "missing.mcap"),
            "out": str(d / "out.mcap"), "newdir": str(d / "new"),
            "spec": str(Path(__file__).resolve().parents[1] / "tools" / "campaign" / "example.toml"), "nodir": str(d / "no" / "such" / "dir" / "o.tlog")}


# (argv with {name} placeholders, text the error must contain)
TABLE = [
    # sitl: checked before anything starts, by the companion's own rules
    ("sitl --rate 0", "--rate"),
    ("sitl --rate nan", "--rate"),
    ("sitl --rate 5000", "--rate"),
    ("sitl --rate abc", "--rate"),
    ("sitl --amplitude 200", "--amplitude"),
    ("sitl --duration -1", "--duration"),
    ("sitl --duration nan", "--duration"),
    ("sitl --timeout 0", "--timeout"),
    ("sitl --noise-deg -1", "--noise-deg"),
    ("sitl --seed -1", "--seed"),
    ("sitl --param kp", "--param"),
    ("sitl --param kp=abc", "--param"),
    ("sitl --param zz=1", "--param zz"),
    ("sitl --controller pi --param beta=0.5", "--param beta"),
    ("sitl --controller nope", "--controller"),
    ("sitl --out {afile}", "--out"),
    ("sitl --gain-scale -1", "--gain-scale"),
    ("sitl --gain-scale nan", "--gain-scale"),
    ("sitl --rate 1500", "--rate"),
    # campaign: the scheduler's address and the directory, before anything starts
    ("campaign {spec} --out {newdir} --scheduler notanaddress", "--scheduler"),
    ("campaign {spec} --out {newdir} --scheduler http://127.0.0.1:8786", "--scheduler"),
    ("campaign {spec} --out {newdir} --scheduler 127.0.0.1:0", "--scheduler"),
    ("campaign {spec} --out {afile}", "--out"),
    ("campaign {spec} --out {newdir} --workers 0", "--workers"),
    ("campaign {missing} --out {newdir}", "missing.mcap"),
    # chaos: a directory that holds no campaign
    ("chaos {adir}", "results.jsonl"),
    ("chaos {missing}", "results.jsonl"),
    # soak, identify, layout
    ("soak --minutes -1", "--minutes"),
    ("soak --rate 0", "--rate"),
    ("soak --out {afile}", "--out"),
    ("identify {missing} --out {newdir}/m.toml", "missing.mcap"),
    ("identify {good} --out {newdir}/m.toml --order 9", "--order"),
    ("layout --picture {missing} {newdir}/p.png", "--picture"),
    # design
    ("design pi --samples 5", "--samples"),
    ("design pi --samples 100000000000", "--samples"),
    ("design pi --seed -1", "--seed"),
    ("design pi --out {afile}", "--out"),
    ("design nope", "step"),
    # analyze
    ("analyze {empty_mcap}", "empty.mcap: not an MCAP file"),
    ("analyze {one_mcap}", "one.mcap: not an MCAP file"),
    ("analyze {text_mcap}", "text.mcap: not an MCAP file"),
    ("analyze {cut_mcap}", "recover"),
    ("analyze {adir}", "is a directory"),
    ("analyze {missing}", "missing.mcap: no such file"),
    ("analyze {good} --out {afile}", "--out"),
    # replay
    ("replay {empty_mcap} --offline", "empty.mcap: not an MCAP file"),
    ("replay {one_mcap} --offline", "one.mcap: not an MCAP file"),
    ("replay {cut_mcap} --offline", "recover"),
    ("replay {adir} --offline", "directory"),
    ("replay {missing} --offline", "missing.mcap"),
    ("replay {good} --offline --param kp", "--param"),
    ("replay {good} --to udpout:127.0.0.1:9 --speed 0", "--speed"),
    ("replay {good} --to udpout:127.0.0.1:9 --wait-peer -1", "--wait-peer"),
    ("replay {good} --to udpout:127.0.0.1:9 --param kp=1", "--param"),
    ("replay {good} --offline --to udpout:127.0.0.1:9", "--to"),
    # tlog
    ("tlog export {empty_mcap} {out}", "empty.mcap: not an MCAP file"),
    ("tlog export {one_mcap} {out}", "one.mcap: not an MCAP file"),
    ("tlog export {cut_mcap} {out}", "recover"),
    ("tlog export {missing} {out}", "missing.mcap"),
    ("tlog export {good} {adir}", "adir"),
    ("tlog export {good} {nodir}", "o.tlog"),
    ("tlog export {good} {good}", "input file"),
    ("tlog import {empty_tlog} {out}", "empty.tlog: empty file"),
    ("tlog import {one_tlog} {out}", "one.tlog: no tlog record"),
    ("tlog import {junk_tlog} {out}", "no MAVLink start byte"),
    ("tlog import {adir} {out}", "adir"),
    ("tlog import {missing} {out}", "missing.mcap"),
    ("tlog import {junk_tlog} {junk_tlog}", "input file"),
    ("tlog frobnicate", "export,import"),
    # recover
    ("recover {empty_mcap} {out}", "empty.mcap: not an MCAP file"),
    ("recover {one_mcap} {out}", "one.mcap: not an MCAP file"),
    ("recover {text_mcap} {out}", "text.mcap: not an MCAP file"),
    ("recover {adir} {out}", "adir"),
    ("recover {missing} {out}", "missing.mcap"),
    ("recover {good} {adir}", "adir"),
    ("recover {good} {good}", "input file"),
    # the entry point
    ("frobnicate", "unknown command"),
]


def _argv(row: str, files: dict[str, str]) -> list[str]:
    return [w.format(**files) if w.startswith("{") else w for w in row.split()]


@pytest.mark.parametrize(("row", "expect"), TABLE, ids=[r for r, _ in TABLE])
def test_bad_input_exits_2_naming_the_option(row, expect, files, capsys):
    try:
        rc = tools_main(_argv(row, files))
    except SystemExit as exc:  # argparse's own errors: usage and status 2
        rc = exc.code
    out, err = capsys.readouterr()
    assert rc == 2, (row, rc, err[-2000:])
    assert expect in err, (row, err[-2000:])
    assert "Traceback" not in out + err


@pytest.mark.parametrize("row", ["sitl --rate 0", "analyze {empty_mcap}", "tlog import {one_tlog} {out}",
                                 "replay {one_mcap} --offline", "recover {empty_mcap} {out}"])
def test_bad_input_as_a_user_runs_it(row, files):
    p = subprocess.run([sys.executable, "-m", "tools", *_argv(row, files)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr and "error" in p.stderr, p.stderr[-2000:]


def test_sitl_stops_at_once_when_the_plant_refuses(files, capsys):
    """A plant that exits at start (here: a lockstep step below its 1 ms floor, past sitl's own check)
    ends the run at once with the plant's status, not after the companion's connect timeout."""
    import argparse

    from tools.sitl import SitlError, build_parser, run_sitl

    args: argparse.Namespace = build_parser().parse_args(["--rate", "1500", "--duration", "1", "--no-plot",
                                                          "--out", files["newdir"] + "-plant", "--timeout", "120"])
    with pytest.raises(SitlError, match="plant exited with status 2") as info:
        run_sitl(args, log=lambda _m: None)
    assert info.value.status == 2


@pytest.mark.parametrize(("argv", "expect"), [(["--duration", "-1"], "--duration"),
                                              (["--duration", "nan"], "--duration"),
                                              (["--connect-timeout", "-1"], "--connect-timeout")])
def test_companion_bad_input_exits_2_naming_the_option(argv, expect, capsys):
    from companion.cli import main as companion_main

    try:
        rc = companion_main(["--connect", "udpin:127.0.0.1:14999", *argv])
    except SystemExit as exc:
        rc = exc.code
    _out, err = capsys.readouterr()
    assert rc == 2 and expect in err and "Traceback" not in err, err[-2000:]
