"""Range analysis cross-check: the fixed-point input ranges in the manifest (from [limits] by
interval arithmetic) must contain what the simulated robot actually feeds the laws in the
ball experiments (motors, current loop, encoder odometry): the state and its estimate,
the torque, the odometry's wheel-angle increments ``dtheta``, the current reference
``i_ref`` and the measured current ``i_meas`` (every current period's sample: the log keeps
each motion period's smallest and largest)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import GENERATED, PAPER_TOML
from wmrio.contract import load_manifest


@pytest.fixture(scope="module")
def manifest():
    return load_manifest(GENERATED / "c")


def _range(manifest, func, arg):
    a = manifest[func].arg(arg)
    return np.array(a.min), np.array(a.max)


def _inside(name, v, lo, hi):
    assert np.all(v >= lo) and np.all(v <= hi), (name, v.min(axis=0), v.max(axis=0), lo, hi)


@pytest.mark.parametrize("scenario", ["ball", "moving-ball"])
def test_simulated_law_inputs_lie_inside_manifest_ranges(manifest, scenario):
    from derive.robot import load_robot
    from pyruntime.scenarios import named, run
    from pyruntime.twins import load_twins

    robot = load_robot(PAPER_TOML)
    res = run(named(scenario, robot), load_twins(robot), progress=False)
    lo, hi = _range(manifest, "computed_torque", "x")
    lo_l, hi_l = _range(manifest, "lyapunov", "x")
    for tr in res.traces:
        for key in ("x", "xhat"):          # true state and the odometry estimate fed to the laws
            _inside(key, tr[key], np.maximum(lo, lo_l), np.minimum(hi, hi_l))
        _inside("tau", tr["tau"], *_range(manifest, "torque_to_current", "tau"))
        _inside("dtheta", tr["dtheta"], *_range(manifest, "odometry", "dtheta"))
        _inside("i_ref", tr["i_ref"], *_range(manifest, "torque_to_current", "i_ref"))
        _inside("i_ref", tr["i_ref"], *_range(manifest, "current_loop", "i_ref"))
        for key in ("i_meas_min", "i_meas_max"):
            _inside(key, tr[key], *_range(manifest, "current_loop", "i_meas"))
        # the logged signals are live (a log of zeros would pass the range checks)
        assert np.abs(tr["dtheta"]).max() > 0
        assert np.abs(tr["i_ref"]).max() > 0.1
        assert np.all(tr["i_meas_min"][1:] <= tr["i_meas_max"][1:])
        assert (tr["i_meas_max"][1:] - tr["i_meas_min"][1:]).max() > 0
