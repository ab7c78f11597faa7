"""Property-based fuzz (hypothesis) of the input formats beside the robot and scenario files
(which have their own): the board file, the wheel-list robot file, the campaign spec and
the camera calibration.
Mutations of the shipped files (values replaced by nan, +-inf, 0, negatives, 1e+-308,
strings, lists, tables; keys deleted; the text truncated or a key duplicated) must be
accepted or refused with one line of the format's own error naming the file, never with
another exception."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from derive.robot import RobotFileError, load_robot, parse_robot
from pyruntime.sweep import SweepError, load_spec, parse_spec
from pyruntime.vision import CalibrationError, load_calibration, parse_calibration
from wmrio.board import BoardError, load_board_doc, parse_board_doc

ROOT = Path(__file__).resolve().parents[1]
ODD = [math.nan, math.inf, -math.inf, 0, 0.0, -1.0, -1e-3, 1e308, -1e308, 1e-308, 10 ** 400,
       "1.0", "", True, [], [1.0, 2.0], {"v": 1.0}]
DELETE = object()
WHEEL_FILES = ["paper-wheels", "omni3", "mecanum4", "tricycle", "steer21", "steer12"]
FORMATS = {
    "board": ([ROOT / "firmware" / "board.toml"], parse_board_doc, load_board_doc, BoardError),
    "wheel list": ([ROOT / "robots" / f"{n}.toml" for n in WHEEL_FILES], parse_robot, load_robot,
                   RobotFileError),
    "campaign spec": ([ROOT / "campaigns" / "ball-mismatch.toml"],
                      lambda d, p: parse_spec(d, p), load_spec, SweepError),
    "camera calibration": ([ROOT / "robots" / "omni-calib.toml"], parse_calibration,
                           load_calibration, CalibrationError),
}


def _paths(d, prefix=()):
    items = d.items() if isinstance(d, dict) else enumerate(d)
    for k, v in items:
        yield prefix + (k,)
        if isinstance(v, (dict, list)):
            yield from _paths(v, prefix + (k,))


def _set(doc, path, value):
    for k in path[:-1]:
        doc = doc[k]
    if value is DELETE:
        del doc[path[-1]]
    else:
        doc[path[-1]] = value


def _one_line(err, path):
    msg = str(err)
    assert "\n" not in msg and msg.strip(), msg
    assert str(path) in msg or Path(path).name in msg, msg


@pytest.mark.parametrize("fmt", FORMATS)
def test_shipped_files_are_accepted(fmt):
    files, _, load, _ = FORMATS[fmt]
    for f in files:
        load(f)


@pytest.mark.parametrize("fmt", FORMATS)
def test_mutated_documents_are_accepted_or_refused_in_one_line(fmt):
    files, parse, _, error = FORMATS[fmt]
    docs = [(f, tomllib.loads(f.read_text())) for f in files]

    @settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.data())
    def run(data):
        f, base = data.draw(st.sampled_from(docs))
        doc = copy.deepcopy(base)
        for _ in range(data.draw(st.integers(1, 3))):
            paths = list(_paths(doc))
            if not paths:
                break
            path = data.draw(st.sampled_from(paths))
            v = data.draw(st.sampled_from(ODD + [DELETE]))
            _set(doc, path, v if v is DELETE else copy.deepcopy(v))
        try:
            parse(doc, str(f))
        except error as e:
            _one_line(e, f)
    run()


@pytest.mark.parametrize("fmt", FORMATS)
def test_truncated_or_duplicated_text_is_refused_in_one_line(fmt, tmp_path):
    files, _, load, error = FORMATS[fmt]
    texts = [(f, f.read_text()) for f in files]

    @settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.data())
    def run(data):
        f, text = data.draw(st.sampled_from(texts))
        lines = text.splitlines(keepends=True)
        if data.draw(st.booleans()):
            text = text[:data.draw(st.integers(0, len(text)))]
        else:       # a key = value line written twice: TOML forbids it
            kv = [ln for ln in lines if "=" in ln and not ln.lstrip().startswith(("#", "["))]
            ln = data.draw(st.sampled_from(kv))
            i = lines.index(ln)
            text = "".join(lines[:i + 1] + [ln] + lines[i + 1:])
        p = tmp_path / f.name
        p.write_text(text)
        try:
            load(p)
        except error as e:
            _one_line(e, p)
    run()
