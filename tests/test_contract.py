"""The contract (derive/functions.py -> generated/<robot>/contract.json, c/manifest.json) and
its one reader, wmrio.contract: consistent with the twins, the C and the README."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from wmrio.contract import ContractError, load_contract, load_manifest

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated" / "paper"


@pytest.fixture(scope="module")
def contract():
    return load_contract(GEN)


@pytest.fixture(scope="module")
def manifest():
    return load_manifest(GEN / "c")


def test_reader_needs_neither_sympy_nor_casadi():
    code = ("import sys, wmrio.contract as c; c.load_manifest('generated/paper/c'); "
            "c.load_contract('generated/paper'); "
            "print(sorted(m for m in ('sympy', 'casadi', 'numpy') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_twins_have_the_contract_shapes(contract):
    """Every function of the contract has a twin with its argument names and sizes."""
    assert {p.stem for p in (GEN / "casadi").glob("*.casadi")} == set(contract.functions)
    for f in contract.functions.values():
        fn = ca.Function.load(str(GEN / "casadi" / f"{f.name}.casadi"))
        assert fn.name_in() == [a.name for a in f.inputs], f.name
        assert fn.name_out() == [a.name for a in f.outputs], f.name
        assert [fn.numel_in(i) for i in range(fn.n_in())] == [a.size for a in f.inputs], f.name
        assert [fn.numel_out(i) for i in range(fn.n_out())] == [a.size for a in f.outputs], f.name


def test_manifest_matches_the_contract_and_its_integer_bounds_are_exact(contract, manifest):
    manifest.check_against(contract)
    assert [n for n, f in contract.functions.items() if f.fixed_point] == list(manifest.functions)
    for f in manifest.functions.values():
        for a in f.inputs + f.outputs:
            for fmt, mn, mx in zip(a.fmts, a.min, a.max):
                # min/max are the integer bounds divided by 2^frac; both fit a double exactly
                assert fmt.lo == mn * 2.0 ** fmt.frac and fmt.hi == mx * 2.0 ** fmt.frac, (f.name, a.name)


def test_rates_come_from_the_robot_file(contract):
    rates = tomllib.loads((ROOT / "robots" / "paper.toml").read_text())["rates"]
    assert contract.rate_hz("current_loop") == rates["current_hz"]
    assert contract.rate_hz("computed_torque") == rates["motion_hz"]
    assert contract.rate_hz("dynamics") is None


def test_eq12_matrices_are_the_wheel_geometry(contract):
    """omega = W eta with W = (1/r)[[1, l], [1, -l]] (eq. 12), and eta_from_wheels = W^-1."""
    geo = tomllib.loads((ROOT / "robots" / "paper.toml").read_text())["robot"]
    r, l = geo["r"], geo["l"]
    W = np.array([[1, l], [1, -l]]) / r
    ws = np.array(contract["wheel_speeds"].matrix)
    assert np.allclose(ws[:, 3:], W, rtol=1e-15) and not ws[:, :3].any()
    assert np.allclose(np.array(contract["eta_from_wheels"].matrix) @ W, np.eye(2), atol=1e-14)
    # and the twin is that matrix
    fn = ca.Function.load(str(GEN / "casadi" / "eta_from_wheels.casadi"))
    om = np.array([3.0, -1.25])
    assert np.allclose(np.array(fn(om)).ravel(), np.linalg.solve(W, om), rtol=1e-14)


def test_readme_contract_section_is_rendered_from_the_contract():
    res = subprocess.run([sys.executable, "-m", "wmrio", "readme", "--check"], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def _broken(tmp_path, edit):
    d = json.loads((GEN / "c" / "manifest.json").read_text())
    edit(d)
    (tmp_path / "manifest.json").write_text(json.dumps(d))
    return tmp_path


@pytest.mark.parametrize("edit,msg", [
    (lambda d: d["functions"][0]["inputs"][0].pop("int_min"), "has no 'int_min'"),
    (lambda d: d["functions"][0]["inputs"][0]["int_max"].pop(), "differ in length"),
    (lambda d: d["functions"][0]["inputs"][0].update(ctype="float"), "ctype 'float'"),
    (lambda d: d["functions"][0]["outputs"][0]["int_max"].__setitem__(0, 1 << 40), "not inside"),
])
def test_bad_manifest_is_one_line(tmp_path, edit, msg):
    with pytest.raises(ContractError, match=msg) as e:
        load_manifest(_broken(tmp_path, edit))
    assert "\n" not in str(e.value)


def test_missing_contract_says_what_to_run(tmp_path):
    with pytest.raises(ContractError, match="run `make derive`"):
        load_contract(tmp_path)


def test_parametric_plant_twin_is_the_nominal_one_at_the_file_values():
    """dynamics_param(x, tau, theta) at the robot file's theta equals dynamics(x, tau)."""
    geo = tomllib.loads((ROOT / "robots" / "paper.toml").read_text())["robot"]
    theta = [geo[k] for k in ("M", "I0", "Iw", "c", "d", "r", "l")]
    nominal = ca.Function.load(str(GEN / "casadi" / "dynamics.casadi"))
    param = ca.Function.load(str(GEN / "casadi" / "dynamics_param.casadi"))
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, tau = rng.normal(size=5) * [3, 3, 3, 1, 2], rng.normal(size=2)
        a, b = np.array(nominal(x, tau)).ravel(), np.array(param(x, tau, theta)).ravel()
        # the same exact expression evaluated in another order: a few ulps of |xdot|
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * (1 + np.abs(a).max()))
    # and theta really is an input: a heavier robot accelerates less under the same torque
    x0, tau0 = np.zeros(5), np.array([1.0, 1.0])
    heavy = list(theta)
    heavy[0] *= 2
    assert abs(float(param(x0, tau0, heavy)[3])) < abs(float(param(x0, tau0, theta)[3]))
