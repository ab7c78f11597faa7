"""Every example wheel class in pyruntime's closed loop (ideal-torque plant, 1 kHz zero-order
hold, RK4): computed-torque steps follow the linear error law within a sampled-data bound,
the Lyapunov function never rises beyond the hold's bound, ``[target]`` scenario files run
and bad ones are refused with one line, and the (2,0) class keeps the paper's runtime."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm

from derive.general_functions import derivation
from derive.robot import load_robot
from pyruntime import classes as C
from pyruntime import cli
from pyruntime import scenarios as S
from pyruntime.twins import load_twins

from conftest import ROOT

ROBOTS = ROOT / "robots"
#: The examples of docs/robot-classes.md; paper-wheels is class (2,0): the paper's runtime.
EXAMPLES = ("paper-wheels", "omni3", "mecanum4", "tricycle", "steer21", "steer12")
CT_EXAMPLES = ("paper-wheels", "omni3", "mecanum4", "steer21")   # static linearisation exists
T_STEP = 6.0   # s: short runs (a few seconds of computing per class)


def _robot(name):
    return load_robot(ROBOTS / f"{name}.toml")


def _closed_loop(name, scenario, duration):
    """(robot, x trace, tau trace (None on the paper runtime), t, scenario), every period logged."""
    robot = _robot(name)
    T = C.load_class_twins(robot)
    if T is None:   # class (2,0): the paper's runtime, its own named scenarios
        tw = load_twins(robot)
        sc = replace(S.named(scenario, robot), duration=duration)
        res = S.run_fixed(sc, tw, "float", progress=False, log_every=1)
        tr = res.traces[0]
        return robot, tr["x"], None, tr["t"], sc, tw.output_point
    sc = replace(C.named(scenario, T), duration=duration)
    res = C.run(sc, T, progress=False, log_every=1)
    tr = res.traces[0]
    return robot, tr["x"], tr["tau"], tr["t"], sc, T.f["output_point"]


def test_routing_by_class():
    """The (2,0) examples keep the paper's runtime; every other class gets this one, with
    the sizes of its contract."""
    assert C.load_class_twins(_robot("paper-wheels")) is None
    assert C.load_class_twins(load_robot(ROBOTS / "paper.toml")) is None
    for name in set(EXAMPLES) - {"paper-wheels"}:
        T = C.load_class_twins(_robot(name))
        spec = json.loads((ROOT / "generated" / name / "contract.json").read_text())
        dyn = next(f for f in spec["functions"] if f["name"] == "dynamics")
        assert (T.n_x, T.n_tau) == (dyn["inputs"][0]["shape"][0], dyn["inputs"][1]["shape"][0])
        assert ("ct" in T.laws) == (name in CT_EXAMPLES)


# ------------------------------------------------------------------ computed torque ----------
def _linear_response(kp, kd, t):
    """The unit step-from-rest response phi(t) of e'' + kd e' + kp e = 0 (e(0) = 1, e'(0) = 0)
    on the uniform grid t, its first two derivatives, and the L1 norm of the impulse
    response of 1/(s^2 + kd s + kp) (over 40 s, step 0.01 s): exact transition matrices."""
    A = np.array([[0.0, 1.0], [-kp, -kd]])

    def orbit(z, h, n):
        F, out = expm(A * h), [np.asarray(z, float)]
        for _ in range(n - 1):
            out.append(F @ out[-1])
        return np.array(out)

    Z = orbit([1.0, 0.0], t[1] - t[0], len(t))
    g = orbit([0.0, 1.0], 0.01, 4001)[:, 0]
    return Z[:, 0], Z[:, 1], -kp * Z[:, 0] - kd * Z[:, 1], float(np.sum(np.abs(g)) * 0.01)


@pytest.mark.parametrize("name", CT_EXAMPLES)
def test_ct_step_follows_the_linear_error_law(name):
    """Under computed torque each output error component is e_i(t) = e_i(0) phi_i(t), with
    phi_i the gains' step-from-rest response (the robot starts at rest, so e'(0) = 0).

    Bound on the simulation's deviation: the law's acceleration command v = -Kp e - Kd e'
    is held over a period dt, so the applied command differs from v(t) by at most
    dt sup|v'| = dt |e_i(0)| sup|kp phi' + kd phi''|; through the error dynamics (impulse
    response g) that moves e_i by at most that times integral |g|. The RK4 error at
    dt = 1 ms is orders below. The test passes only if the twins linearise the output."""
    robot, x, _, t, sc, h = _closed_loop(name, "step-ct", T_STEP)
    dt = 1.0 / robot.rates["motion_hz"]
    y = np.array(h.map(x.shape[0])(x.T)).T
    e = np.asarray(sc.target)[None, :] - y
    if e.shape[1] == 3:
        e[:, 2] = (e[:, 2] + math.pi) % (2 * math.pi) - math.pi
    g = robot.gains["computed_torque"]
    assert np.all(np.abs(e[0]) > 0.4)                       # a real step on every component
    for i, (kp, kd) in enumerate(zip(g["Kp"], g["Kd"])):
        phi, dphi, ddphi, l1 = _linear_response(kp, kd, t)
        bound = dt * abs(e[0, i]) * np.max(np.abs(kp * dphi + kd * ddphi)) * l1
        dev = np.max(np.abs(e[:, i] - e[0, i] * phi))
        assert dev <= bound, (name, i, dev, bound)
        assert abs(e[-1, i]) <= abs(e[0, i] * phi[-1]) + bound   # converged as the gains say
    # the files are critically damped at 1 rad/s: (1 + 6) e^-6 = 1.74 % of the step is left
    # after 6 s, plus the hold bound 2 dt = 0.2 %
    assert np.linalg.norm(e[-1]) < 0.02 * np.linalg.norm(e[0])


# ------------------------------------------------------------------ Lyapunov descent ---------
@pytest.mark.parametrize("name", EXAMPLES)
def test_lyapunov_V_non_increasing_in_closed_loop(name):
    """V = eta^T M'(q) eta / 2 + q~^T Kp q~ / 2 (M' from the derivation, not from pyruntime)
    along pyruntime's closed loop of step-lyapunov (3 s, every period).

    The continuous law gives V_dot = -eta^T Q eta <= 0 exactly; the torque held over a period
    adds eta^T B'(q) (tau_k - tau(x(t))), so per period V may rise by at most
    dt max|eta| |B'(q_k)|_2 |tau_{k+1} - tau_k| (first order in dt), plus float64 rounding of
    V (1e-12 (1 + V)). V must also fall overall."""
    robot, x, tau, t, sc, _ = _closed_loop(name, "step-lyapunov", 3.0)
    G = derivation(robot)
    nq = G.q.rows
    syms = list(G.q) + list(G.eta)
    Mp = sp.lambdify(syms, G.M_prime, "numpy")
    Bp = sp.lambdify(syms, G.B_prime, "numpy")
    lyap = load_twins(robot).lyapunov if tau is None else C.load_class_twins(robot).f["lyapunov"]
    g = robot.gains["lyapunov"]
    if tau is None:   # the paper runtime logs the torque of the period ending at each sample
        tau = np.array(lyap.map(x.shape[0])(x.T, np.repeat(np.array(sc.target)[:, None], x.shape[0], 1),
                                            g["Kp"], g["Kd"])).T
    Kp = np.array(g["Kp"])
    qt = np.asarray(sc.target)[None, :] - x[:, :3]
    eta = x[:, nq:]
    V = np.array([0.5 * eta[k] @ np.array(Mp(*x[k]), float) @ eta[k] + 0.5 * qt[k] @ (Kp * qt[k])
                  for k in range(len(x))])
    dt = 1.0 / robot.rates["motion_hz"]
    dV = np.diff(V)
    dtau = np.linalg.norm(np.diff(tau, axis=0), axis=1)
    dtau = np.concatenate([dtau[1:], dtau[-1:]])   # tau change over the period after x_k
    eta_max = np.maximum(np.linalg.norm(eta[:-1], axis=1), np.linalg.norm(eta[1:], axis=1))
    B_norm = np.array([np.linalg.norm(np.array(Bp(*x[k]), float), 2) for k in range(len(x) - 1)])
    allowed = dt * eta_max * B_norm * dtau + 1e-12 * (1 + V[:-1])
    assert np.all(dV <= allowed), (name, np.max(dV - allowed))
    assert V[-1] < 0.99 * V[0], (name, V[0], V[-1])


# ------------------------------------------------------------------ scenario files ------------
def _sim(tmp_path, *args):
    out = tmp_path / "o.json"
    png = tmp_path / "o.png"
    rc = cli.main(["sim", *args, "--json", str(out), "--plot", str(png), "--no-progress"])
    return rc, out, png


def test_target_file_runs_on_each_output(tmp_path, capsys):
    """[target] point on a point robot, pose on a (3,0) pose robot, lyapunov on a robot
    without computed torque: JSON with the tracking errors, and a PNG."""
    for robot, text in (("steer21", "[target]\npoint = [0.5, 0.5]\n"),
                        ("omni3", "[target]\npose = [0.5, -0.5, 0.5]\n"),
                        ("tricycle", '[target]\npose = [0.3, 0.5, 0.0]\nlaw = "lyapunov"\n')):
        f = tmp_path / f"{robot}.toml"
        f.write_text(f"duration = 8.0\n[start]\npose = [0.0, 0.0, 0.0]\n{text}", encoding="utf-8")
        rc, out, png = _sim(tmp_path, "--scenario-file", str(f), "--robot", str(ROBOTS / f"{robot}.toml"))
        assert rc == 0, capsys.readouterr().err
        s = json.loads(out.read_text())
        assert s["robot"] == robot and s["runs"][0]["target"] == tomllib_target(f)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        if robot != "tricycle":   # computed torque: (1 + 8) e^-8 = 0.3 % of the step is left
            assert s["final_tracking_error"] < 0.005 * s["max_tracking_error"]
        else:                     # Lyapunov on a (1,1) robot: V falls, the pose need not arrive
            assert s["final_tracking_error"] < s["max_tracking_error"]


def tomllib_target(f):
    import tomllib
    t = tomllib.loads(f.read_text())["target"]
    return t.get("point", t.get("pose"))


@pytest.mark.parametrize("robot, text, words", [
    ("omni3", "[target]\npoint = [1.0, 1.0]\n", "give [target] pose"),
    ("steer21", "[target]\npose = [1.0, 1.0, 0.0]\n", "give [target] point"),
    ("tricycle", "[target]\npoint = [1.0, 1.0]\n", "computed torque does not exist"),
    ("omni3", "[target]\npoint = [1.0, 1.0]\npose = [1.0, 1.0, 0.0]\n", "exactly one of"),
    ("omni3", "[target]\nposition = [1.0, 1.0]\n", "target.position: unknown key"),
    ("omni3", "[target]\npose = [1.0, 1.0, nan]\n", "target.pose: must be"),
    ("omni3", '[target]\npoint = [1.0, 1.0]\nlaw = "lyapunov"\n', "steers the pose"),
    ("omni3", "[target]\npose = [1.0, 1.0, 0.0]\n[goal]\na = [0.0, 1.0]\n", "unknown key 'goal'"),
    ("paper", "[target]\npose = [1.0, 1.0, 0.0]\n", "give [target] point"),
])
def test_bad_target_file_one_line_exit_2(tmp_path, capsys, robot, text, words):
    f = tmp_path / "bad.toml"
    f.write_text(f"duration = 2.0\n[start]\npose = [0.0, 0.0, 0.0]\n{text}", encoding="utf-8")
    rc, out, png = _sim(tmp_path, "--scenario-file", str(f), "--robot", str(ROBOTS / f"{robot}.toml"))
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists() and not png.exists()
    assert len(err.strip().splitlines()) == 1 and words in err, err


@pytest.mark.parametrize("args, words", [
    (["--scenario", "ball"], "not a scenario for omni3"),
    (["--scenario", "step-ct", "--plant", "motor"], "ideal-torque plant only"),
    (["--scenario", "step-ct", "--controller", "c"], "no fixed-point C"),
    (["--scenario-file", str(ROOT / "scenarios" / "corner-kick.toml")], "needs the (2,0) class"),
])
def test_other_class_scope_refused_in_one_line(tmp_path, capsys, args, words):
    rc, out, _ = _sim(tmp_path, *args, "--robot", str(ROBOTS / "omni3.toml"))
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists() and len(err.strip().splitlines()) == 1 and words in err, err


def test_singular_runs_are_reported_not_hidden():
    """steer21's computed torque is singular where cos beta_0 = 0 (derivation.md): a start
    that must drive its output sideways reaches it; the run is kept up to there and named."""
    T = C.load_class_twins(_robot("steer21"))
    sc = replace(C.named("circle-ct", T), x0=[C.named("circle-ct", T).x0[3]], duration=13.0)
    res = C.run(sc, T, progress=False)
    run = res.runs[0]
    assert run["singular_at_s"] is not None and run["final_tracking_error"] is None
    assert res.summary()["runs_singular"] == [0]
    x = res.traces[0]["x"]
    assert abs(math.cos(x[-1, 3])) < 0.1     # beta_0 near +-pi/2 when the torques blew up


def test_missing_generated_one_line(tmp_path, capsys):
    rc, out, _ = _sim(tmp_path, "--scenario", "step-ct", "--robot", str(ROBOTS / "steer21.toml"),
                      "--generated", str(tmp_path / "none"))
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists() and len(err.strip().splitlines()) == 1 and "make derive" in err, err
