"""Every CLI's path arguments: an input that does not exist, and an output under a folder
that cannot be created (under /proc, or under a plain file), give exit 2 and one line on
stderr, with no traceback and nothing written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "robots" / "paper.toml")
SPEC = str(ROOT / "campaigns" / "ball-mismatch.toml")
CALIB = str(ROOT / "robots" / "omni-calib.toml")

# (argv with {bad_in} or {bad_out} in place of one path argument)
CASES = [
    ["-m", "derive", "{bad_in}", "--out", "{tmp}/o"],
    ["-m", "derive", PAPER, "--out", "{bad_out}"],
    ["-m", "derive.fixedpoint", "{bad_in}", "--out", "{tmp}/o"],
    ["-m", "derive.fixedpoint", PAPER, "--out", "{bad_out}"],
    ["-m", "derive.crosscheck", "{bad_in}"],
    ["-m", "pyruntime", "sim", "--scenario", "step-ct", "--robot", "{bad_in}"],
    ["-m", "pyruntime", "sim", "--scenario-file", "{bad_in}"],
    ["-m", "pyruntime", "sim", "--scenario", "step-ct", "--board", "{bad_in}"],
    ["-m", "pyruntime", "sim", "--scenario", "step-ct", "--json", "{bad_out}/s.json"],
    ["-m", "pyruntime", "sim", "--scenario", "step-ct", "--plot", "{bad_out}/s.png"],
    ["-m", "pyruntime", "sweep", "{bad_in}"],
    ["-m", "pyruntime", "sweep", SPEC, "--out", "{bad_out}"],
    ["-m", "pyruntime", "sweep", SPEC, "--robot", "{bad_in}", "--out", "{tmp}/o"],
    ["-m", "pyruntime", "detect", "{bad_in}"],
    ["-m", "pyruntime", "detect", "{bad_in}", "--calib", CALIB],
    ["-m", "pyruntime", "detect", str(ROOT / "robots" / "paper.toml"), "--calib", "{bad_in}"],
]


# an output path fails two ways: under /proc (cannot be created) and under a plain file
RUNS = [(a, o) for a in CASES for o in (["/proc/wmr-no/such", "FILE/sub"] if "{bad_out}" in " ".join(a)
                                        else ["/proc/wmr-no/such"])]


@pytest.mark.parametrize("argv,bad_out", RUNS, ids=[" ".join(a[1:4]) + (" in" if "{bad_in}" in a else f" out {o}")
                                                    for a, o in RUNS])
def test_bad_path_is_one_line_exit_2(tmp_path, argv, bad_out):
    plain = tmp_path / "plain-file"
    plain.write_text("x")
    out = bad_out.replace("FILE", str(plain))
    args = [a.format(bad_in=str(tmp_path / "missing.toml"), bad_out=out, tmp=tmp_path) for a in argv]
    before = sorted(p.name for p in tmp_path.iterdir())
    r = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (args, r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before     # nothing written
