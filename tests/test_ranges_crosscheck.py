"""Issue 4, range analysis cross-check: the fixed-point input ranges in the manifest (from
[limits] by interval arithmetic) must contain what the simulated robot actually feeds the laws
in the ball experiments (motors, current loop, encoder odometry)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import GENERATED, PAPER_TOML


@pytest.fixture(scope="module")
def manifest():
    return json.loads((GENERATED / "c" / "manifest.json").read_text())


def _input_range(manifest, func, arg):
    f = next(f for f in manifest["functions"] if f["name"] == func)
    a = next(a for a in f["inputs"] if a["name"] == arg)
    return np.array(a["min"]), np.array(a["max"])


@pytest.mark.parametrize("scenario", ["ball", "moving-ball"])
def test_simulated_law_inputs_lie_inside_manifest_ranges(manifest, scenario):
    from derive.robot import load_robot
    from pyruntime.scenarios import named, run
    from pyruntime.twins import load_twins

    robot = load_robot(PAPER_TOML)
    res = run(named(scenario, robot), load_twins(robot), progress=False)
    lo, hi = _input_range(manifest, "computed_torque", "x")
    lo_l, hi_l = _input_range(manifest, "lyapunov", "x")
    for tr in res.traces:
        for key in ("x", "xhat"):          # true state and the odometry estimate fed to the laws
            X = tr[key]
            assert np.all(X >= np.maximum(lo, lo_l)) and np.all(X <= np.minimum(hi, hi_l)), (
                key, X.min(axis=0), X.max(axis=0), lo, hi)
        tau_lo, tau_hi = _input_range(manifest, "torque_to_current", "tau")
        assert np.all(tr["tau"] >= tau_lo) and np.all(tr["tau"] <= tau_hi)
