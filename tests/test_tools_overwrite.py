"""Every tool that writes a file refuses an existing one without ``--overwrite`` (exit 2, the option and
the path named, the file untouched), and replaces it with ``--overwrite``. Real files, each command's
``main(argv)``; one row also as a user runs it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tools.__main__ import main as tools_main
from tools.logs._synthetic import write_synthetic_flight

OLD = b"a previous file, not to be lost\n"


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("ow")
    good = write_synthetic_flight(str(d / "good.mcap"), duration_s=4.0).path
    tlog = d / "good.tlog"
    assert tools_main(["tlog", "export", good, str(tlog), "--quiet"]) == 0
    return {"mcap": good, "tlog": str(tlog)}


def _run(argv):
    try:
        return tools_main(argv)
    except SystemExit as exc:  # argparse's parser.error
        return exc.code


# (argv with {mcap} {tlog} {old} {dir}, the option the refusal names); {old} is an existing file,
# {dir} a directory holding a previous output named by the third field
REFUSED = [
    ("tlog export {mcap} {old}", "OUT.tlog", None),
    ("tlog import {tlog} {old}", "OUT.mcap", None),
    ("recover {mcap} {old}", "FIXED.mcap", None),
    ("analyze {mcap} --out {dir} --quiet", "--out", "analysis.json"),
    ("analyze {mcap} --out {dir} --quiet", "--out", "roll.png"),
    ("identify {mcap} --out {old} --no-plot", "--out", None),
    ("identify {mcap} --out {dir}/m.toml", "--out (its plot", "m.png"),
    ("identify {mcap} --out {dir}/m.toml --plot {old}", "--plot", None),
    ("layout --picture {mcap} {old}", "--picture", None),
    ("layout --write {old}", "--write", None),
    ("design pi --out {dir}", "--out", "report.md"),
    ("soak --minutes 1 --out {dir}", "--out", "soak.mcap"),
]


@pytest.mark.parametrize(("row", "option", "inside"), REFUSED, ids=[f"{r} [{i}]" for r, _, i in REFUSED])
def test_an_existing_output_is_refused_without_overwrite(row, option, inside, flight, tmp_path, capsys):
    old = tmp_path / "old.out"
    old.write_bytes(OLD)
    d = tmp_path / "d"
    d.mkdir()
    victim = d / inside if inside else old
    victim.write_bytes(OLD)
    argv = [w.format(mcap=flight["mcap"], tlog=flight["tlog"], old=old, dir=d) for w in row.split()]
    rc = _run(argv)
    _out, err = capsys.readouterr()
    assert rc == 2, (row, err[-2000:])
    assert option in err and str(victim) in err and "--overwrite" in err, err[-2000:]
    assert "Traceback" not in err
    assert victim.read_bytes() == OLD


@pytest.mark.parametrize("row", ["tlog export {mcap} {old} --quiet", "tlog import {tlog} {old} --quiet",
                                 "recover {mcap} {old} --quiet", "analyze {mcap} --out {dir} --quiet"])
def test_overwrite_replaces_it(row, flight, tmp_path, capsys):
    old = tmp_path / "old.out"
    old.write_bytes(OLD)
    d = tmp_path / "d"
    d.mkdir()
    (d / "analysis.json").write_bytes(OLD)
    argv = [w.format(mcap=flight["mcap"], tlog=flight["tlog"], old=old, dir=d) for w in row.split()]
    assert _run([*argv, "--overwrite"]) == 0, capsys.readouterr().err[-2000:]
    victim = d / "analysis.json" if "analyze" in row else old
    assert victim.read_bytes() != OLD and victim.stat().st_size > 0


def test_a_new_output_needs_no_flag(flight, tmp_path):
    assert _run(["recover", flight["mcap"], str(tmp_path / "new.mcap"), "--quiet"]) == 0


def test_refused_as_a_user_runs_it(flight, tmp_path):
    old = tmp_path / "old.tlog"
    old.write_bytes(OLD)
    p = subprocess.run([sys.executable, "-m", "tools", "tlog", "export", flight["mcap"], str(old)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "already exists" in p.stderr and "--overwrite" in p.stderr, p.stderr[-2000:]
    assert "Traceback" not in p.stderr and old.read_bytes() == OLD
