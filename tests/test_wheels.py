"""Wheel-list robots: schema and validation errors, Campion's classes, the paper robot as a
wheel list, the twins against an independent Kane's-method model, Lyapunov descent, and
regenerate-and-diff of every example."""

from __future__ import annotations

import subprocess
import tomllib
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from derive.crosscheck import crosscheck as kane_crosscheck
from derive.general import canon, generic_rank, zero
from derive.general_functions import derivation
from derive.robot import RobotFileError, load_robot, parse_robot

from conftest import GENERATED, ROOT

ROBOTS = ROOT / "robots"
#: Campion's table (1996): the class of each canonical example, typed from the paper's types.
EXAMPLES = {"paper-wheels": (2, 0), "omni3": (3, 0), "mecanum4": (3, 0), "tricycle": (1, 1),
            "steer21": (2, 1), "steer12": (1, 2)}


def twins_of(name: str) -> dict:
    folder = ROOT / "generated" / name / "casadi"
    return {p.stem: ca.Function.load(str(p)) for p in folder.glob("*.casadi")}


@pytest.fixture(scope="module", params=sorted(EXAMPLES))
def example(request):
    robot = load_robot(ROBOTS / f"{request.param}.toml")
    return request.param, robot, derivation(robot), twins_of(request.param)


# ---------------------------------------------------------------- classes -------------------
def test_class_is_campions(example):
    name, robot, G, _ = example
    assert (G.delta_m, G.delta_s) == EXAMPLES[name]
    assert all(c.passed for c in G.log.checks) and len(G.log.checks) >= 15


def test_state_and_tau_layout_reach_the_contract(example):
    """x = [q; eta], q = (x, y, phi, steering angles, kept castor angles); tau in wheel order,
    drive before steer; contract.json carries the shapes."""
    from wmrio.contract import load_contract
    name, robot, G, F = example
    steer = [f"beta_{w.index}" for w in robot.wheels if w.type == "steerable"]
    kept = [f"beta_{w.index}" for w in robot.wheels if w.kept]
    assert [str(s) for s in G.q] == ["x", "y", "phi", *steer, *kept]
    assert G.eta.rows == G.delta_m + G.delta_s
    want_tau = [f"tau_{w.index}_{k}" for w in robot.wheels for k, on in
                (("drive", w.drive), ("steer", w.steer)) if on]
    assert G.tau_names == want_tau
    spec = load_contract(ROOT / "generated" / name).functions
    n = G.q.rows + G.eta.rows
    assert spec["dynamics"].sizes == ((n, len(want_tau)), (n,))
    assert F["dynamics"].size_in(0) == (n, 1) and F["dynamics"].size_in(1) == (len(want_tau), 1)


def test_campion_rank_decisions_are_exact():
    """generic_rank/zero decide over exact numbers: sqrt(3) cancels, trig identities hold."""
    b = sp.Symbol("b", real=True)
    assert zero(sp.sqrt(3)**2 - 3 + sp.sin(b)**2 + sp.cos(b)**2 - 1)
    assert not zero(sp.sqrt(3) * sp.sin(b) - sp.sin(b))
    m = sp.Matrix([[sp.cos(b), sp.sin(b)], [2 * sp.cos(b), 2 * sp.sin(b)]])
    assert generic_rank(m) == 1 and generic_rank(sp.Matrix([[sp.cos(b), -sp.sin(b)], [sp.sin(b), sp.cos(b)]])) == 2
    assert canon(sp.sqrt(3) / 2 * sp.sqrt(3)) == sp.Rational(3, 2)


# ---------------------------------------------------------------- the paper as a wheel list --
def test_paper_wheels_twins_equal_the_scalar_twins():
    """Both are exact expressions of the same numbers, so they agree to rounding: 1e-12
    relative to the output's size (float64 evaluation of differently arranged formulas)."""
    a, b = twins_of("paper-wheels"), twins_of("paper")
    # dynamics_param takes the scalar file's parameter vector [M, I0, Iw, c, d, r, l]: it has
    # no wheel-list counterpart; every other twin must be there and equal.
    assert set(a) == set(b) - {"dynamics_param"}
    rng = np.random.default_rng(7)
    for name in sorted(a):
        fa, fb = a[name], b[name]
        assert fa.name_in() == fb.name_in() and fa.name_out() == fb.name_out()
        for i in range(fb.n_in()):
            assert fa.size_in(i) == fb.size_in(i)
        for _ in range(100):
            args = [rng.uniform(-3, 3, fb.size_in(i)[0]) for i in range(fb.n_in())]
            ra = np.concatenate([np.array(v).ravel() for v in fa.call(args)])
            rb = np.concatenate([np.array(v).ravel() for v in fb.call(args)])
            assert np.max(np.abs(ra - rb)) <= 1e-12 * max(1.0, np.max(np.abs(rb))), name


# ---------------------------------------------------------------- independent route (Kane) ---
def test_twins_match_kane(example):
    """|a - b| <= 1e-9 (1 + |b|) for body and steering accelerations at random states
    (derive.crosscheck: sympy.mechanics Kane model from the wheel list; the eliminated castors
    are in it with random angles and must not matter)."""
    name, robot, G, F = example
    worst = kane_crosscheck(robot, ROOT / "generated" / name, samples=20, seed=11)
    assert worst <= 1.0, (name, worst)


@pytest.mark.parametrize("name,change", [
    ("omni3", lambda r: replace(r, robot={**r.robot, "I0": r.robot["I0"] * 1.01})),
    ("steer21", lambda r: replace(r, wheels=(replace(r.wheels[0], Is=r.wheels[0].Is * sp.Rational(101, 100)),
                                              *r.wheels[1:]))),
    ("tricycle", lambda r: replace(r, wheels=(r.wheels[0], replace(r.wheels[1], c=sp.Rational(2, 1000)),
                                               r.wheels[2]))),
], ids=["omni3-I0", "steer21-Is", "tricycle-c"])
def test_kane_check_fails_on_a_wrong_model(name, change):
    """The check is live: the generated twins against the Kane model of a robot that differs
    by 1 % in I0 or in one steered part's Is, or by one passive wheel's friction, exceed the
    tolerance (|a - b| > 1e-9 (1 + |b|)) at some state."""
    robot = load_robot(ROBOTS / f"{name}.toml")
    worst = kane_crosscheck(change(robot), ROOT / "generated" / name, samples=5, seed=11)
    assert worst > 1.0, (name, worst)


# ---------------------------------------------------------------- Lyapunov descent ----------
def test_lyapunov_descent_in_closed_loop(example):
    """V = eta^T M' eta / 2 + q~^T Kp q~ / 2 never increases along a closed-loop run of the
    twins (CasADi cvodes, tolerances 1e-10, so V may rise by at most ~1e-8 between samples)."""
    name, robot, G, F = example
    n = G.q.rows + G.eta.rows
    x = ca.SX.sym("x", n)
    g = robot.gains["lyapunov"]
    qd = [0.3, -0.2, 0.1]
    ode = F["dynamics"](x, F["lyapunov"](x, qd, g["Kp"], g["Kd"]))
    syms = list(G.q) + list(G.eta)
    Mp = sp.lambdify(syms, G.M_prime, "numpy")
    rng = np.random.default_rng(3)
    x0 = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-0.5, 0.5, G.q.rows - 3),
                         rng.uniform(-0.3, 0.3, G.eta.rows)])
    ts = np.linspace(0, 3.0, 31)
    I = ca.integrator("I", "cvodes", {"x": x, "ode": ode}, 0, ts[1:], {"abstol": 1e-10, "reltol": 1e-10})
    X = np.hstack([x0[:, None], np.array(I(x0=x0)["xf"])])
    V = []
    for k in range(X.shape[1]):
        xs = X[:, k]
        e = xs[G.q.rows:]
        qt = np.array(qd) - xs[:3]
        V.append(0.5 * e @ np.array(Mp(*xs), dtype=float) @ e + 0.5 * qt @ (np.array(g["Kp"]) * qt))
    V = np.array(V)
    assert np.all(np.diff(V) <= 1e-8 * (1 + V[:-1])), (name, V)
    assert V[-1] < V[0]


# ---------------------------------------------------------------- validation -----------------
def _paper_wheels():
    return tomllib.loads((ROBOTS / "paper-wheels.toml").read_text())


def _mut(f):
    d = _paper_wheels()
    f(d)
    return d


BAD = [
    (lambda d: d["wheel"][1].update(type="mecanum"), "wheel[1].type: unknown wheel type"),
    (lambda d: d["wheel"][0].update(type="swedish", roller=0.0, offset=0.1),
     "wheel[0].offset: a Swedish wheel has no offset"),
    (lambda d: d["wheel"][2].update(steer=True, Is=0.0), "wheel[2].Is: must be > 0 with steer = true"),
    (lambda d: d["wheel"].append({"type": "fixed", "at": [0.0, 0.3], "heading": 0.0, "r": 0.05}),
     "wheel[3].at: (delta_m, delta_s) = (1, 0) allows only a rotation about one point"),
    (lambda d: d["wheel"].extend([{"type": "fixed", "at": [0.0, 0.3], "heading": 0.0, "r": 0.05},
                                  {"type": "fixed", "at": [0.3, 0.3], "heading": 0.0, "r": 0.05}]),
     "wheel[4].heading: with the wheels before it, the no-slip constraints have rank 3: the robot "
     "cannot move"),
    (lambda d: d["wheel"][1].update(drive=False), "wheel[1].drive: the motors (tau_0_drive) cannot command"),
    (lambda d: d["wheel"][0].update(r=3.0), "wheel[0].r: 3 m is out of the plausible range"),
    (lambda d: d["wheel"][2].update(offset=-0.1), "wheel[2].offset: -0.1 m is out of the plausible range"),
    (lambda d: d["wheel"][0].update(heading="pi/x"), "wheel[0].heading: must be a number or an expression"),
    (lambda d: d["wheel"][0].pop("r"), "wheel[0].r: missing key"),
    (lambda d: d["robot"].update(l=0.2), "robot.l: unknown key with a wheel list"),
    (lambda d: d["gains"]["lyapunov"].update(Kp=[1.0, 1.0]), "gains.lyapunov.Kp: must be a list of 3"),
]


def _dump(d: dict) -> str:
    """TOML text for the mutated documents of BAD (tables, arrays of tables, scalars, lists)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(val(e) for e in v) + "]"
        return repr(v)
    out = []
    for k, t in d.items():
        if k == "wheel":
            for wt in t:
                out.append("[[wheel]]")
                out += [f"{a} = {val(b)}" for a, b in wt.items()]
        elif k == "gains":
            for law, g in t.items():
                out.append(f"[gains.{law}]")
                out += [f"{a} = {val(b)}" for a, b in g.items()]
        else:
            out.append(f"[{k}]")
            out += [f"{a} = {val(b)}" for a, b in t.items()]
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("mutate,message", BAD, ids=[m for _, m in BAD])
def test_bad_wheel_file_one_line_exit_2(tmp_path, python, mutate, message):
    data = _mut(mutate)
    f = tmp_path / "bad.toml"
    f.write_text(_dump(data))
    out = tmp_path / "out"
    res = subprocess.run([python, "-m", "derive", str(f), "--out", str(out)], cwd=ROOT,
                         capture_output=True, text=True)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and message in lines[0] and str(f) in lines[0], lines
    assert not out.exists() or not any(out.iterdir())


def test_underactuated_example_is_refused(python, tmp_path):
    res = subprocess.run([python, "-m", "derive", str(ROBOTS / "omni3-underactuated.toml"), "--out",
                          str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "wheel[2].drive: the motors" in res.stderr
    assert "rank B' = 2 < 3 = dim eta" in res.stderr


def test_schema_keeps_the_scalar_file(paper_robot):
    assert not getattr(paper_robot, "wheels", None)
    with pytest.raises(RobotFileError, match="robot.l: unknown key"):
        parse_robot(_mut(lambda d: d["robot"].update(l=0.2)), "x.toml")


# ---------------------------------------------------------------- regenerate-and-diff --------
@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_generated_example_is_reproduced(python, name):
    res = subprocess.run([python, "-m", "derive", str(ROBOTS / f"{name}.toml"), "--out",
                          str(ROOT / "generated" / name), "--check"], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_paper_outputs_untouched(python):
    res = subprocess.run([python, "-m", "derive", str(ROOT / "robots" / "paper.toml"), "--out",
                          str(GENERATED), "--check"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


# ---------------------------------------------------------------- computed torque ------------
@pytest.mark.parametrize("name", [n for n in sorted(EXAMPLES) if n not in ("tricycle", "steer12")])
def test_computed_torque_error_follows_the_linear_law(name):
    """On the twins in closed loop, each output error obeys e'' + Kd e' + Kp e = 0: with the
    critically damped gains of the files (Kp = 1, Kd = 2), e(t) = (e0 + (e0' + e0) t) e^-t.
    Tolerance: cvodes at 1e-10 gives errors well below 1e-6 over 3 s."""
    robot = load_robot(ROBOTS / f"{name}.toml")
    G, F = derivation(robot), twins_of(name)
    g = robot.gains["computed_torque"]
    assert g["Kp"] == [1.0] * len(g["Kp"]) and g["Kd"] == [2.0] * len(g["Kd"])
    k = len(g["Kp"])
    n = G.q.rows + G.eta.rows
    x = ca.SX.sym("x", n)
    yd = [0.2, -0.1, 0.05][:k]
    tau = F["computed_torque"](x, yd, [0] * k, [0] * k, g["Kp"], g["Kd"])
    y = F["output_point"](x)
    ydot = ca.jtimes(y, x, F["dynamics"](x, tau))
    out = ca.Function("y", [x], [y, ydot])
    rng = np.random.default_rng(5)
    x0 = np.concatenate([rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, G.q.rows - 3),
                         rng.uniform(-0.2, 0.2, G.eta.rows)])
    ts = np.linspace(0, 3.0, 7)
    I = ca.integrator("I", "cvodes", {"x": x, "ode": F["dynamics"](x, tau)}, 0, ts[1:],
                      {"abstol": 1e-11, "reltol": 1e-11})
    X = np.hstack([x0[:, None], np.array(I(x0=x0)["xf"])])
    y0, yd0 = (np.array(v).ravel() for v in out(x0))
    e0, ed0 = np.array(yd) - y0, -yd0
    for t, xs in zip(ts, X.T):
        e = np.array(yd) - np.array(out(xs)[0]).ravel()
        np.testing.assert_allclose(e, (e0 + (ed0 + e0) * t) * np.exp(-t), atol=1e-6)


def test_no_computed_torque_where_static_linearisation_fails():
    for name in ("tricycle", "steer12"):
        G = derivation(load_robot(ROBOTS / f"{name}.toml"))
        assert not G.ct["exists"] and "dynamic extension" in G.ct["why"]
        assert "computed_torque" not in twins_of(name)
        assert "does not exist" in (ROOT / "generated" / name / "derivation.md").read_text()


def test_offset_com_wheel_list_equals_the_scalar_offset_robot():
    """robots/offset.toml (d = 0.05) written as a wheel list (com = [0, 0.05]): the general
    path's Coriolis terms, its eq. 13 scaling and its Lyapunov cancellation give the same twins
    as the scalar path (1e-12 relative, as for the paper robot)."""
    from derive.emit_casadi import to_casadi
    from derive.functions import generated_functions
    data = tomllib.loads((ROBOTS / "paper-wheels.toml").read_text())
    data["robot"]["com"] = [0.0, 0.05]
    wl = parse_robot(data, "offset-wheels.toml")
    sc = load_robot(ROBOTS / "offset.toml")
    a = {f.name: to_casadi(f) for f in generated_functions(wl)}
    b = {f.name: to_casadi(f) for f in generated_functions(sc)}
    rng = np.random.default_rng(8)
    for name in ("dynamics", "lyapunov", "computed_torque"):
        for _ in range(100):
            args = [rng.uniform(-3, 3, b[name].size_in(i)[0]) for i in range(b[name].n_in())]
            ra = np.concatenate([np.array(v).ravel() for v in a[name].call(args)])
            rb = np.concatenate([np.array(v).ravel() for v in b[name].call(args)])
            assert np.max(np.abs(ra - rb)) <= 1e-12 * max(1.0, np.max(np.abs(rb))), name
