"""The derive CLIs' exit codes with faults injected in a subprocess: a failed symbolic
check gives 3, an internal error 1, an unwritable --out 2 before any derivation, each with
one stderr line and nothing written in --out."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import PAPER_TOML, ROOT

#: Make exactly one check of the real derivation fail: its residual replaced by 1, so
#: Log.zero's own test (is_zero) rejects it and raises DerivationError as it would.
FAIL_ONE_CHECK = """
import sympy as sp
import derive.checks as C
_zero = C.Log.zero
def zero(self, step, claim, residual, latex=""):
    return _zero(self, step, claim, sp.Integer(1) if claim == "A^T S = 0 (eq. 7)" else residual, latex)
C.Log.zero = zero
"""
#: An unexpected bug inside the pipeline (not a bad input, not a failed check).
INTERNAL_BUG = """
import derive.functions as F
def boom(*a, **k):
    raise ZeroDivisionError("injected")
F.generated_functions = boom
"""
#: Any derivation at all: exits 99, so a probe that comes too late is seen.
NO_DERIVATION = """
import os, derive.functions as F
def never(*a, **k):
    os._exit(99)
F.derive_all.cache_clear()
F.derive_all = never
F.generated_functions = never
"""
CLIS = {"derive": "derive.__main__", "derive.fixedpoint": "derive.fixedpoint.__main__"}


def run_cli(prelude: str, cli: str, *args: str) -> subprocess.CompletedProcess:
    code = (prelude + f"\nimport sys\nfrom {CLIS[cli]} import main\n"
            f"sys.exit(main({list(args)!r}))\n")
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.mark.parametrize("cli", list(CLIS))
def test_failed_check_exits_3_one_line_nothing_written(cli, tmp_path):
    out = tmp_path / "out"
    res = run_cli(FAIL_ONE_CHECK, cli, str(PAPER_TOML), "--out", str(out))
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 3, res.stderr
    assert len(lines) == 1 and "symbolic check failed: 2. Null space: A^T S = 0 (eq. 7) fails" in lines[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []


def test_failed_check_leaves_an_existing_out_unchanged(tmp_path):
    out = tmp_path / "out"
    (out / "casadi").mkdir(parents=True)
    (out / "casadi" / "old.casadi").write_text("old\n")
    (out / "derivation.md").write_text("old report\n")
    before = _snapshot(out)
    res = run_cli(FAIL_ONE_CHECK, "derive", str(PAPER_TOML), "--out", str(out))
    assert res.returncode == 3 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]     # no staging folder left


@pytest.mark.parametrize("cli", list(CLIS))
def test_internal_error_exits_1_one_line(cli, tmp_path):
    out = tmp_path / "out"
    res = run_cli(INTERNAL_BUG, cli, str(PAPER_TOML), "--out", str(out))
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 1, res.stderr
    assert len(lines) == 1 and "internal error" in lines[0] and "ZeroDivisionError: injected" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("cli", list(CLIS))
@pytest.mark.parametrize("where", ["under_a_file", "is_a_file", "proc"])
def test_unwritable_out_exits_2_before_any_derivation(cli, where, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    out = {"under_a_file": f / "out", "is_a_file": f, "proc": "/proc/wmr-out"}[where]
    res = run_cli(NO_DERIVATION, cli, str(PAPER_TOML), "--out", str(out))
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, (res.returncode, res.stderr)        # 99: derived first
    assert len(lines) == 1 and str(out) in lines[0] and "cannot" in lines[0]
    assert f.read_text() == "x"


@pytest.mark.parametrize("cli", list(CLIS))
def test_bad_robot_file_is_refused_before_any_derivation(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER_TOML.read_text().replace("r = 0.075 ", "r = 1e308 "))
    res = run_cli(NO_DERIVATION, cli, str(bad), "--out", str(tmp_path / "out"))
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert f"{bad}: robot.r: value must be in [0.001, 10] m" in lines[0] and "got 1e+308" in lines[0]
    assert not (tmp_path / "out").exists()


def test_docs_range_table_is_the_schemas():
    """docs/exit-codes.md carries the RANGES table of derive/robot.py, unchanged."""
    from derive.robot import ranges_markdown
    assert ranges_markdown() in (ROOT / "docs" / "exit-codes.md").read_text(encoding="utf-8"), \
        "refresh the table: python -c 'from derive.robot import ranges_markdown; print(ranges_markdown())'"
