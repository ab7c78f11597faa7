"""Property-based fuzz of the robot file (hypothesis): random valid documents drawn from
derive.robot.RANGES, and mutations of robots/paper.toml (nan, +-inf, 0, negatives,
1e+-308, strings, lists, tables, deleted or duplicated keys, truncation). parse_robot
(fast) sees many; the CLIs see a handful. Every outcome is an accepted robot or one
RobotFileError line naming the file; the CLIs exit 0 or 2 with one line, never a
traceback, never partial output."""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from derive.robot import GAIN_LAWS, RANGES, SHAPES, SIGNED, RobotFileError, load_robot, parse_robot

from conftest import PAPER_TOML, ROOT

PAPER_TEXT = PAPER_TOML.read_text(encoding="utf-8")
PAPER = tomllib.loads(PAPER_TEXT)
GAIN_SIZES = {law: len(PAPER["gains"][law]["Kp"]) for law in GAIN_LAWS}
ODD = [math.nan, math.inf, -math.inf, 0, 0.0, -1.0, -1e-3, 1e308, -1e308, 1e-308, 10 ** 400,
       "1.0", "", True, [], [1.0, 2.0], {"v": 1.0}]


def in_range(key: str):
    """A value inside RANGES[key]: log-uniform over a positive range, else uniform."""
    lo, hi, _, _ = RANGES[key]
    if lo > 0:
        v = st.floats(math.log(lo), math.log(hi)).map(lambda e: min(max(math.exp(e), lo), hi))
    else:
        v = st.floats(lo, hi)
    if key in SIGNED:
        v = st.tuples(v, st.booleans()).map(lambda p: -p[0] if p[1] else p[0])
    return v


@st.composite
def valid_documents(draw):
    doc = {}
    for key in RANGES:
        table, name = key.split(".")
        if table == "gains":
            continue
        v = st.lists(in_range(key), min_size=SHAPES[key], max_size=SHAPES[key]) if key in SHAPES \
            else in_range(key)
        doc.setdefault(table, {})[name] = draw(v)
    doc["gains"] = {law: {g: draw(st.lists(in_range(f"gains.{g}"), min_size=n, max_size=n))
                          for g in ("Kp", "Kd")} for law, n in GAIN_SIZES.items()}
    return doc


def _paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))
        elif isinstance(v, list):
            for i in range(len(v)):
                yield prefix + (k, i)


PATHS = list(_paths(PAPER))


def _set(doc, path, value):
    for k in path[:-1]:
        doc = doc[k]
    if value is _DELETE:
        del doc[path[-1]]
    else:
        doc[path[-1]] = value


_DELETE = object()


@st.composite
def mutated_documents(draw):
    doc = tomllib.loads(PAPER_TEXT)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        value = draw(st.one_of(st.sampled_from(ODD), st.just(_DELETE), st.floats(),
                               st.integers(-10 ** 30, 10 ** 30), st.text(max_size=5)))
        if isinstance(path[-1], int) and value is _DELETE:
            value = math.nan
        try:
            _set(doc, path, value)
        except (KeyError, TypeError, IndexError):
            pass                                      # an earlier mutation removed the parent
    if draw(st.booleans()):
        table = draw(st.sampled_from(["robot", "motor", "limits", "rates"]))
        if isinstance(doc.get(table), dict):
            doc[table][draw(st.sampled_from(["M", "spare", "Kt_2"]))] = 1.0
    return doc


def assert_one_line_rejection(e: RobotFileError, path: str) -> None:
    msg = str(e)
    assert "\n" not in msg and msg.startswith(path) and len(msg) < 400, msg


def _in(key: str, v) -> bool:
    lo, hi, _, _ = RANGES[key]
    return lo <= (abs(v) if key in SIGNED else v) <= hi


@settings(max_examples=150, deadline=None)
@given(valid_documents())
def test_valid_documents_are_accepted(doc):
    """Every document inside the ranges is accepted, unless I0 < M d^2 (then that line)."""
    try:
        r = parse_robot(doc, "fuzz.toml")
    except RobotFileError as e:
        assert_one_line_rejection(e, "fuzz.toml")
        p = doc["robot"]
        assert "robot.I0: must be >= M d^2" in str(e) and p["I0"] < p["M"] * p["d"] ** 2
        return
    assert all(math.isfinite(v) for t in (r.robot, r.motor, r.rates) for v in t.values())


@settings(max_examples=800, deadline=None)
@given(mutated_documents())
def test_mutated_documents_accept_or_one_line(doc):
    try:
        r = parse_robot(doc, "fuzz.toml")
    except RobotFileError as e:
        assert_one_line_rejection(e, "fuzz.toml")
        return
    for key in RANGES:                       # accepted: every value really is in its range
        table, name = key.split(".")
        if table == "gains":
            assert all(_in(key, v) for law in GAIN_LAWS for v in r.gains[law][name])
        else:
            v = getattr(r, table)[name]
            assert all(_in(key, e) for e in (v if isinstance(v, list) else [v])), key


def _text_mutations():
    lines = PAPER_TEXT.splitlines(keepends=True)
    keyed = [i for i, s in enumerate(lines) if "=" in s and not s.startswith("#")]
    return st.one_of(
        st.integers(0, len(PAPER_TEXT)).map(lambda n: PAPER_TEXT[:n]),               # truncated
        st.sampled_from(keyed).map(lambda i: "".join(lines[:i + 1] + lines[i:])),    # duplicated key
        st.sampled_from(keyed).map(lambda i: "".join(lines[:i] + lines[i + 1:])),    # deleted key
        st.tuples(st.sampled_from(keyed), st.sampled_from(["nan", "inf", "-inf", "1e308", "1e-308",
                                                          "-0.0", '"x"', "[1, 2]", "{a = 1}", "",
                                                          "0x10", "1e400", "true"]))
        .map(lambda p: "".join(lines[:p[0]] + [lines[p[0]].split("=")[0] + "= " + p[1] + "\n"]
                               + lines[p[0] + 1:])),
    )


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_text_mutations())
def test_mutated_files_accept_or_one_line(text):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "fuzz.toml"
        f.write_text(text, encoding="utf-8")
        try:
            load_robot(f)
        except RobotFileError as e:
            assert_one_line_rejection(e, str(f))


# ------------------------------------------------------------------ through the CLIs -------
CLI_CASES = {
    "r = 1e308": ("r = 0.075 ", "r = 1e308 "),
    "d = 1e308": ("d = 0.0 ", "d = 1e308 "),
    "M = 1e308": ("M = 20.0 ", "M = 1e308 "),
    "l = 1e-300": ("l = 0.2 ", "l = 1e-300 "),
    "nan": ("Iw = 0.0105 ", "Iw = nan "),
    "inf": ("tau_max = 4.0 ", "tau_max = inf "),
    "duplicated key": ("c = 0.02 ", "c = 0.02\nc = 0.02 "),
    "truncated": (PAPER_TEXT, PAPER_TEXT[:len(PAPER_TEXT) // 2]),
    "a table for a number": ("N = 26.0 ", "N = {v = 26.0} "),
}


def _run(module, robot, out):
    return subprocess.run([sys.executable, "-m", module, str(robot), "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True)


@pytest.mark.parametrize("module", ["derive", "derive.fixedpoint"])
@pytest.mark.parametrize("case", list(CLI_CASES))
def test_cli_refuses_bad_files_with_one_line(module, case, tmp_path):
    old, new = CLI_CASES[case]
    assert old in PAPER_TEXT
    f = tmp_path / "bad.toml"
    f.write_text(PAPER_TEXT.replace(old, new, 1), encoding="utf-8")
    res = _run(module, f, tmp_path / "out")
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert str(f) in lines[0] and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


def _toml(doc) -> str:
    out = []
    for table in ("robot", "motor", "limits", "rates"):
        out.append(f"[{table}]")
        out += [f"{k} = {v!r}" for k, v in doc[table].items()]
    for law, g in doc["gains"].items():
        out.append(f"[gains.{law}]")
        out += [f"{k} = {v!r}" for k, v in g.items()]
    return "\n".join(out) + "\n"


@settings(max_examples=2, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(valid_documents())
def test_cli_on_random_valid_documents(tmp_path, doc):
    """Valid documents through both CLIs: success with every output, or (fixed point
    only: the numbers give laws the fixed-point formats cannot hold) one line and exit 2."""
    with tempfile.TemporaryDirectory(dir=tmp_path) as d:
        f = Path(d) / "fuzz.toml"
        f.write_text(_toml(doc), encoding="utf-8")
        p = doc["robot"]
        accepted = p["I0"] >= p["M"] * p["d"] ** 2
        for module, outputs in (("derive", ["casadi", "contract.json", "derivation.md", "robot.json"]),
                                ("derive.fixedpoint", ["wmr_control.c", "wmr_control.h", "manifest.json"])):
            out = Path(d) / module
            res = _run(module, f, out)
            lines = res.stderr.strip().splitlines()
            assert "Traceback" not in res.stderr and res.returncode in (0, 2), res.stderr
            if res.returncode == 0:
                assert accepted and all((out / o).exists() for o in outputs), res.stderr
            else:
                assert len(lines) == 1 and str(f) in lines[0], res.stderr
                assert not out.exists()
                assert not accepted or module == "derive.fixedpoint", res.stderr


def test_negative_q_formats_lower_without_an_internal_error(tmp_path):
    """The fuzz's falsifying robot (negative Q formats: 2^-f was once a float denominator):
    derive.fixedpoint succeeds or refuses in one line with exit 2, never exit 1."""
    res = _run("derive.fixedpoint", ROOT / "tests" / "data" / "negative-frac.toml", tmp_path / "c")
    assert res.returncode in (0, 2), res.stderr
    assert "internal error" not in res.stderr and "Traceback" not in res.stderr
