"""Property-based fuzz of the scenario-file format (``--scenario-file``): random valid
documents drawn from the schema, and random mutations of the shipped ``scenarios/*.toml``
(values replaced by nan, +-inf, 0, negatives, 1e+-308, strings, lists, tables; keys
deleted or duplicated; files truncated). Each is accepted, or rejected with one line
(exit 2 through the CLI, nothing written); never a traceback or partial output."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pyruntime import cli
from pyruntime import scenarios as S

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "scenarios").glob("*.toml"))
ROBOT = ROOT / "robots" / "paper.toml"
FUZZ = settings(max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

BAD_VALUES = [math.nan, math.inf, -math.inf, 0, 0.0, -1.0, -5, 1e308, -1e308, 1e-308, "x", "",
              [1.0, 2.0], [], [[1.0]], {"a": 1.0}, True, 2**70]


def _toml_value(v) -> str:
    """TOML text for a value (tomllib has no writer; strings, numbers, lists, tables)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(e) for e in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(e)}" for k, e in v.items()) + "}"
    raise TypeError(v)


def _dumps(doc: dict) -> str:
    top = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [f"[{k}]\n" + "".join(f"{kk} = {_toml_value(vv)}\n" for kk, vv in v.items())
              for k, v in doc.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n" + "".join(tables)


def _check(tmp_path: Path, text: str, robot) -> None:
    """Accepted (a Scenario within the work limit's arithmetic), or one ScenarioError line;
    through the CLI a rejection is exit 2, one line, nothing written."""
    f = tmp_path / "fuzz.toml"
    f.write_text(text, encoding="utf-8")
    try:
        sc = S.load_scenario_file(f, robot)
    except S.ScenarioError as e:
        msg = str(e)
        assert msg and "\n" not in msg and str(f) in msg, msg
        out = tmp_path / "o.json"
        rc = cli.main(["sim", "--scenario-file", str(f), "--robot", str(ROBOT), "--json", str(out),
                       "--no-progress"])
        assert rc == 2 and not out.exists()
        return
    assert 0 < sc.duration <= 86400 and all(math.isfinite(v) for v in sc.x0[0])
    w = S.work(sc, robot)
    assert all(math.isfinite(v) and v >= 0 for v in w.values())
    assert all(n >= 0 for n in S.ticks(sc, robot).values())   # the runners' integer arithmetic


def _rule_value(rule: S.Rule):
    if rule.kind == "choice":
        return st.sampled_from(rule.choices)
    if rule.kind == "int":
        return st.integers(int(max(rule.lo, 0)), int(min(rule.hi, 2**31)))
    num = st.floats(rule.lo, rule.hi, exclude_min=rule.open_lo, allow_nan=False, allow_infinity=False)
    if rule.kind == "vec":
        return st.lists(num, min_size=rule.n, max_size=rule.n)
    return num


@st.composite
def valid_docs(draw):
    """Documents drawn from SCHEMA: every required key, a random subset of the optional."""
    doc = {}
    for k, rule in S.SCHEMA.items():
        required = k in ("duration", "arena", "start", "ball", "goal")
        if not required and not draw(st.booleans()):
            continue
        if isinstance(rule, S.Rule):
            doc[k] = draw(_rule_value(rule))
        else:
            doc[k] = {kk: draw(_rule_value(r)) for kk, r in rule.items()
                      if required or draw(st.booleans())}
    return doc


@pytest.fixture(scope="module")
def robot():
    from derive.robot import load_robot
    return load_robot(ROBOT)


@FUZZ
@given(doc=valid_docs())
def test_random_valid_scenario_documents(tmp_path, robot, doc):
    _check(tmp_path, _dumps(doc), robot)


@st.composite
def mutations(draw):
    path = draw(st.sampled_from(SHIPPED))
    text = path.read_text(encoding="utf-8")
    doc = tomllib.loads(text)
    kind = draw(st.sampled_from(["replace", "delete", "duplicate", "truncate", "new-key"]))
    if kind == "truncate":
        return text[:draw(st.integers(0, len(text)))]
    if kind == "duplicate":
        lines = [ln for ln in text.splitlines() if "=" in ln]
        i = draw(st.integers(0, len(text.splitlines())))
        out = text.splitlines()
        out.insert(i, draw(st.sampled_from(lines)))
        return "\n".join(out) + "\n"
    keys = [(k, None) for k in doc] + [(k, kk) for k, v in doc.items() if isinstance(v, dict) for kk in v]
    k, kk = draw(st.sampled_from(keys))
    if kind == "delete":
        if kk is None:
            del doc[k]
        else:
            del doc[k][kk]
    elif kind == "new-key":
        if isinstance(doc[k], dict):
            doc[k][draw(st.sampled_from(["x", "extra", "duration"]))] = 1.0
        else:
            doc["unknown_key"] = 1.0
    else:
        bad = draw(st.sampled_from(BAD_VALUES))
        if kk is None:
            doc[k] = bad
        elif draw(st.booleans()) and isinstance(doc[k][kk], list) and doc[k][kk]:
            v = list(doc[k][kk])
            v[draw(st.integers(0, len(v) - 1))] = bad
            doc[k][kk] = v
        else:
            doc[k][kk] = bad
    return _dumps(doc)


@FUZZ
@given(text=mutations())
def test_mutated_shipped_scenarios(tmp_path, robot, text):
    _check(tmp_path, text, robot)


def test_fuzz_strategies_reach_both_outcomes(tmp_path, robot):
    """The shipped files are accepted and a known-bad mutation is rejected (so the
    properties above are exercised on both branches)."""
    for p in SHIPPED:
        S.load_scenario_file(p, robot)
    with pytest.raises(S.ScenarioError, match="duration"):
        S.parse_scenario({**tomllib.loads(SHIPPED[0].read_text()), "duration": 1e308}, "x.toml", robot)
