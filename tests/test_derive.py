"""Derivation (issue 2): symbolic checks, the twins against an independent Newton-Euler model,
closed loops from the 8 starts of figs. 8-9, validation errors, regenerate-and-diff."""

from __future__ import annotations

import json
import re
import subprocess
import tomllib

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from derive import controllers as ctl
from derive import dynamics as dyn
from derive import kinematics as kin
from derive.checks import is_zero
from derive.emit_casadi import to_casadi
from derive.functions import derive_all, generated_functions
from derive.robot import RobotFileError, parse_robot

from conftest import GENERATED, PAPER_TOML, ROOT


def robot_with(**robot_overrides):
    data = tomllib.loads(PAPER_TOML.read_text())
    data["robot"].update(robot_overrides)
    return parse_robot(data, "test.toml")


@pytest.fixture(scope="module")
def D():
    return derive_all()


def twins(robot) -> dict:
    return {f.name: to_casadi(f) for f in generated_functions(robot)}


# ---------------------------------------------------------------- symbolic facts -----------
#: The symbolic checks of the derivation, per step, as the derivation is written (the
#: derivation runs with symbolic parameters, so every robot file gets the same checks).
#: step -> (number of checks, which checks make it up, number of loop repeats).
CHECKS_PER_STEP = {
    "1. Constraints": (10, "eqs. 1a, 1b, 1c, 2a, 2b, 2c against the geometry (one loop, 6), "
                           "caster det r3 b, 2b = -(2a), A(q), Frobenius a.curl(a) = -1", 5),
    "2. Null space": (7, "A^T S = 0, rank S, printed S, bracket det, eq. 12, eq. 3, (1a)+(1b)", 0),
    "3. Lagrangian": (2, "printed M(q), printed B(q)", 0),
    "4. Euler-Lagrange with multiplier": (2, "C qdot = 0 at d = 0, eq. 6 component-wise", 0),
    "5. Projection and eq. 13": (13, "S^T A, S^T M S, S^T B, velocity terms n, A^T B, lateral "
                                     "force != 0, eq. 10, C' split, printed M', C', B' (one "
                                     "loop, 3), 5-DOF A5^T S5, 5-DOF eq. 13", 2),
    "6. Lyapunov law": (6, "M' > 0, V_dot = -eta^T Q eta, Q split, Q >= 0, printed eq. 14's "
                           "V_dot, printed eq. 14 can give V_dot > 0", 0),
    "6. Computed-torque law": (7, "B'', C'', det B'' = -l3, printed B''^-1 sign, error dynamics, "
                                  "printed B''^-1 fails them, eq. 16", 0),
}
N_CHECKS = sum(n for n, _, _ in CHECKS_PER_STEP.values())
CHECKS_WHY = "; ".join(f"{k}: {n} ({why})" for k, (n, why, _) in CHECKS_PER_STEP.items())


def _log_call_sites() -> int:
    """log.zero / log.true calls written in the derivation's modules (ast, not a run)."""
    import ast
    n = 0
    for mod in (kin, dyn, ctl):
        for node in ast.walk(ast.parse(open(mod.__file__, encoding="utf-8").read())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("zero", "true")
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == "log"):
                n += 1
    return n


def test_every_symbolic_check_is_run_once_and_passes(D):
    """The log holds exactly the checks the derivation is written with: a skipped,
    duplicated or silently dropped check changes the count. (The log raises at the first
    failure, so derive_all() returning means every check recorded passed.)"""
    got = {}
    for c in D.log.checks:
        got[c.step] = got.get(c.step, 0) + 1
    assert got == {k: n for k, (n, _, _) in CHECKS_PER_STEP.items()}, CHECKS_WHY
    assert len(D.log.checks) == N_CHECKS == 47, CHECKS_WHY
    loops = sum(extra for _, _, extra in CHECKS_PER_STEP.values())
    assert _log_call_sites() + loops == N_CHECKS, \
        f"log.zero/log.true call sites + loop repeats ({loops}) != {N_CHECKS}: {CHECKS_WHY}"
    assert all(c.passed for c in D.log.checks)
    assert len({(c.step, c.claim) for c in D.log.checks}) == N_CHECKS   # none recorded twice


def test_log_records_and_raises_on_a_failed_check():
    """A non-zero residual or a false fact is recorded as failed and raises."""
    from derive.checks import DerivationError, Log
    x = sp.Symbol("x")
    log = Log()
    log.zero("s", "sin^2 + cos^2 = 1", sp.sin(x) ** 2 + sp.cos(x) ** 2 - 1)
    with pytest.raises(DerivationError, match=r"s: sin = cos fails, residual"):
        log.zero("s", "sin = cos", sp.sin(x) - sp.cos(x))
    with pytest.raises(DerivationError, match="s: 1 > 2 fails"):
        log.true("s", "1 > 2", 1 > 2)
    assert [(c.claim, c.passed) for c in log.checks] == \
        [("sin^2 + cos^2 = 1", True), ("sin = cos", False), ("1 > 2", False)]


def test_derivation_report_counts_every_check_for_paper():
    """generated/paper/derivation.md (reproduced by the regenerate-and-diff test) lists
    every check of the derivation, all passed."""
    _assert_report_counts((GENERATED / "derivation.md").read_text(encoding="utf-8"))


def _assert_report_counts(report: str) -> None:
    assert f"## Checks ({N_CHECKS} of {N_CHECKS} passed)" in report, CHECKS_WHY
    rows = [line for line in report.splitlines()
            if line.startswith("| ") and line.rstrip().endswith(("| passed |", "| FAILED |"))]
    assert len(rows) == N_CHECKS and all(r.rstrip().endswith("| passed |") for r in rows), CHECKS_WHY
    for step, (n, _, _) in CHECKS_PER_STEP.items():
        assert sum(r.startswith(f"| {step} |") for r in rows) == n, (step, CHECKS_WHY)


def test_A_transpose_S_is_zero(D):
    A, S = D.kin.A, D.kin.S
    assert A.shape == (3, 1) and S.shape == (3, 2)
    assert is_zero(A.T * S)
    assert S.rank(simplify=True) == 2


def test_eq13_closed_forms_with_d_zero(D):
    """The printed closed forms of eq. 13, typed here from the paper, are reproduced exactly."""
    M, I0, Iw, c, r, l = dyn.M, dyn.I0, dyn.Iw, dyn.c, kin.r, kin.l
    Mp = sp.Matrix([[(M * r**2 + 2 * Iw) / (M * r), 0], [0, (I0 * r**2 + 2 * Iw * l**2) / (I0 * r)]])
    Cp = sp.Matrix([[2 * c / (M * r), 0], [0, 2 * c * l**2 / (I0 * r)]])
    Bp = sp.Matrix([[1 / M, 1 / M], [l / I0, -l / I0]])
    assert sp.simplify(D.dyn.M_prime.subs(dyn.d, 0) - Mp) == sp.zeros(2)
    assert sp.simplify(D.dyn.C_prime.subs(dyn.d, 0) - Cp) == sp.zeros(2)
    assert sp.simplify(D.dyn.B_prime - Bp) == sp.zeros(2)
    # and with d != 0 there are velocity (Coriolis) terms
    assert not is_zero(D.dyn.C_cor)


def test_lyapunov_Vdot_is_minus_quadratic_form(D):
    V_dot, Q, eta = D.ctl.V_dot, D.ctl.Q, kin.eta
    assert is_zero(V_dot + (eta.T * Q * eta)[0])
    assert is_zero(Q[0, 1]) and is_zero(Q[1, 0])
    # entries are sums of non-negative terms: check on a grid of phi as well as symbolically
    for i in range(2):
        assert sp.expand(Q[i, i]).is_nonnegative
        f = sp.lambdify([dyn.PHI] + sorted(Q[i, i].free_symbols - {dyn.PHI}, key=str), Q[i, i])
        nargs = len(Q[i, i].free_symbols - {dyn.PHI})
        rng = np.random.default_rng(0)
        for ph in np.linspace(-np.pi, np.pi, 13):
            assert f(ph, *rng.uniform(0.01, 2.0, nargs)) > 0


def test_computed_torque_error_dynamics_symbolic(D):
    f = D.dyn.xdot.subs(dict(zip(dyn.tau, D.ctl.tau_ct)))
    p = D.ctl.p_bar
    e = ctl.p_d - p
    e_dot = ctl.p_d_dot - p.jacobian(dyn.state) * f
    e_ddot = ctl.p_d_ddot - (p.jacobian(dyn.state) * f).jacobian(dyn.state) * f
    res = e_ddot + sp.diag(*ctl.Kd_c) * e_dot + sp.diag(*ctl.Kp_c) * e
    assert is_zero(res)


def test_paper_differences_are_recorded(D):
    eqs = {df.eq.split()[0] for df in D.log.differences}
    assert {"14", "15"} <= eqs
    assert any("10" in df.eq for df in D.log.differences)


# ---------------------------------------------------------------- numeric twins ------------
def newton_euler_eta_dot(p: dict, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Independent model: chassis (CoM d ahead of the axle) and two wheels, Newton-Euler.

    Unknowns [eta1_dot, eta2_dot, D_R, D_L, Lambda]: forward accelerations, wheel ground
    forces along the heading and the total lateral (no-slip) force.
    """
    M, I0, r, l, Iw, c, d = (p[k] for k in ("M", "I0", "r", "l", "Iw", "c", "d"))
    phi, e1, e2 = x[2], x[3], x[4]
    f = np.array([-np.sin(phi), np.cos(phi)])
    e = np.array([np.cos(phi), np.sin(phi)])
    Ic = I0 - M * d**2
    wR, wL = (e1 + l * e2) / r, (e1 - l * e2) / r
    # CoM acceleration = a1 f + a2 (e2_dot) e + known terms:  (p0 accel) + d * f_ddot
    # p0_ddot = e1_dot f - e1 e2 e ;  f_ddot = -e2_dot e - e2^2 f
    A = np.zeros((5, 5)); b = np.zeros(5)
    # Newton along f and e: M c_ddot . f = D_R + D_L ; M c_ddot . e = Lambda
    A[0] = [M, 0, -1, -1, 0]; b[0] = M * d * e2**2
    A[1] = [0, -M * d, 0, 0, -1]; b[1] = M * e1 * e2
    # Euler about the CoM: Ic phi_ddot = l (D_R - D_L) + d Lambda
    A[2] = [0, Ic, -l, l, -d]
    # wheels: Iw w_dot = tau - r D - c w, with w_dot from eq. 12
    A[3] = [Iw / r, Iw * l / r, r, 0, 0]; b[3] = tau[0] - c * wR
    A[4] = [Iw / r, -Iw * l / r, 0, r, 0]; b[4] = tau[1] - c * wL
    return np.linalg.solve(A, b)[:2]


@pytest.mark.parametrize("d", [0.0, 0.06, -0.04])
def test_dynamics_matches_newton_euler(d):
    robot = robot_with(d=d)
    F = twins(robot)["dynamics"]
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = np.concatenate([rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi, 1),
                            rng.uniform(-2, 2, 1), rng.uniform(-6, 6, 1)])
        tau = rng.uniform(-4, 4, 2)
        xd = np.array(F(x, tau)).ravel()
        ne = newton_euler_eta_dot(robot.robot, x, tau)
        np.testing.assert_allclose(xd[:3], [-x[3] * np.sin(x[2]), x[3] * np.cos(x[2]), x[4]], atol=1e-12)
        np.testing.assert_allclose(xd[3:], ne, rtol=1e-10, atol=1e-10)


def test_checked_in_twins_load_with_contract_signatures():
    sig = {"dynamics": (["x", "tau"], ["xdot"]), "output_point": (["x"], ["p"]),
           "lyapunov": (["x", "q_d", "Kp", "Kd"], ["tau"]),
           "computed_torque": (["x", "p_d", "p_d_dot", "p_d_ddot", "Kp", "Kd"], ["tau"])}
    sizes = {"x": 5, "tau": 2, "xdot": 5, "p": 2, "q_d": 3, "p_d": 2, "p_d_dot": 2, "p_d_ddot": 2}
    for name, (ins, outs) in sig.items():
        f = ca.Function.load(str(GENERATED / "casadi" / f"{name}.casadi"))
        assert f.name_in() == ins and f.name_out() == outs
        for i, n in enumerate(ins):
            want = sizes.get(n, 3 if name == "lyapunov" else 2)
            assert f.size_in(i) == (want, 1)
    p = ca.Function.load(str(GENERATED / "casadi" / "output_point.casadi"))
    np.testing.assert_allclose(np.array(p([1.0, 2.0, 0.3, 0, 0])).ravel(),
                               [1 + 0.25 * np.sin(0.3), 2 - 0.25 * np.cos(0.3)])


def test_Vdot_nonpositive_on_twins(paper_robot):
    """V_dot from CasADi AD of the generated twins, at random states: never positive."""
    F = twins(paper_robot)
    p = paper_robot.robot
    Mp = np.diag([(p["M"] * p["r"]**2 + 2 * p["Iw"]) / (p["M"] * p["r"]),
                  (p["I0"] * p["r"]**2 + 2 * p["Iw"] * p["l"]**2) / (p["I0"] * p["r"])])
    x = ca.SX.sym("x", 5); qd = ca.SX.sym("qd", 3); kp = ca.SX.sym("kp", 3); kd = ca.SX.sym("kd", 3)
    qt = qd - x[:3]
    V = 0.5 * ca.mtimes([x[3:].T, Mp, x[3:]]) + 0.5 * ca.sum1(kp * qt**2)
    xdot = F["dynamics"](x, F["lyapunov"](x, qd, kp, kd))
    Vdot = ca.Function("Vdot", [x, qd, kp, kd], [ca.jtimes(V, x, xdot)])
    rng = np.random.default_rng(2)
    for _ in range(200):
        v = float(Vdot(rng.uniform(-5, 5, 5), rng.uniform(-5, 5, 3), rng.uniform(0.01, 2, 3),
                       rng.uniform(0.01, 2, 3)))
        assert v <= 1e-12


# ---------------------------------------------------------------- closed loops (figs. 8-9) --
def circle_starts():
    return [np.array([10 * np.cos(a), 10 * np.sin(a), 0.0, 0.0, 0.0])
            for a in np.arange(8) * np.pi / 4]


def closed_loop(F, law: str, robot, T: float):
    x = ca.SX.sym("x", 5)
    g = robot.gains[law]
    if law == "lyapunov":
        tau = F["lyapunov"](x, [0, 0, 0], g["Kp"], g["Kd"])
    else:
        tau = F["computed_torque"](x, [0, 0], [0, 0], [0, 0], g["Kp"], g["Kd"])
    I = ca.integrator("I", "cvodes", {"x": x, "ode": F["dynamics"](x, tau)}, 0, T,
                      {"abstol": 1e-10, "reltol": 1e-10})
    return [np.array(I(x0=x0)["xf"]).ravel() for x0 in circle_starts()]


def test_fig8_lyapunov_drives_y_and_phi_to_zero(paper_robot):
    F = twins(paper_robot)
    for x0, xf in zip(circle_starts(), closed_loop(F, "lyapunov", paper_robot, 60.0)):
        assert abs(xf[1]) < 0.05 and abs(xf[2]) < 0.02, (x0, xf)
        assert abs(xf[3]) < 0.02 and abs(xf[4]) < 0.02


def test_fig9_computed_torque_drives_output_point_to_target(paper_robot):
    F = twins(paper_robot)
    for x0, xf in zip(circle_starts(), closed_loop(F, "computed_torque", paper_robot, 30.0)):
        p = np.array(F["output_point"](xf)).ravel()
        assert np.linalg.norm(p) < 1e-3, (x0, xf)


# ---------------------------------------------------------------- validation ---------------
BAD = [
    (lambda d: d["robot"].pop("M"), "robot.M: missing key"),
    (lambda d: d["robot"].update(mass=3.0), "robot.mass: unknown key"),
    (lambda d: d["robot"].update(r="0.07"), "robot.r: must be a number, got str"),
    (lambda d: d["robot"].update(r=True), "robot.r: must be a number, got bool"),
    (lambda d: d["robot"].update(r=[0.07]), "robot.r: must be a number, got list"),
    (lambda d: d["robot"].update(r={"v": 0.07}), "robot.r: must be a number, got dict"),
    (lambda d: d["robot"].update(M=0.0), "robot.M: value must be in [0.01, 10000] kg"),
    (lambda d: d["robot"].update(M=1e308), "robot.M: value must be in [0.01, 10000] kg"),
    (lambda d: d["robot"].update(M=float("nan")), "robot.M: value must be in [0.01, 10000] kg"),
    (lambda d: d["robot"].update(M=10**400), "robot.M: value must be in [0.01, 10000] kg"),
    (lambda d: d["robot"].update(I0=-1.0), "robot.I0: value must be in [1e-08, 1e+06] kg m^2"),
    (lambda d: d["robot"].update(I0=float("inf")), "robot.I0: value must be in [1e-08, 1e+06] kg m^2"),
    (lambda d: d["robot"].update(r=-0.1), "robot.r: value must be in [0.001, 10] m"),
    (lambda d: d["robot"].update(r=1e308), "robot.r: value must be in [0.001, 10] m"),
    (lambda d: d["robot"].update(d=1e308), "robot.d: value must be in [-100, 100] m"),
    (lambda d: d["robot"].update(d=float("-inf")), "robot.d: value must be in [-100, 100] m"),
    (lambda d: d["robot"].update(l=1e-300), "robot.l: value must be in [0.001, 100] m"),
    (lambda d: d["robot"].update(l3=0.0), "robot.l3: |value| must be in [0.001, 100] m"),
    (lambda d: d["robot"].update(d=0.5), "robot.I0: must be >= M d^2 = 5 kg m^2"),
    (lambda d: d["motor"].update(V_bus=1e6), "motor.V_bus: value must be in [1, 1000] V"),
    (lambda d: d["limits"].update(arena=[24.0]), "limits.arena: must be a list of 2 numbers, got list of 1"),
    (lambda d: d["limits"].update(arena=[24.0, float("nan")]), "limits.arena: value must be in [0.01, 10000] m"),
    (lambda d: d["rates"].update(motion_hz=1e-300), "rates.motion_hz: value must be in [1, 100000] Hz"),
    (lambda d: d["gains"]["lyapunov"].update(Kp=[1.0, 0.0, 1.0]), "gains.lyapunov.Kp[1]: value must be in [1e-06, 1e+06]"),
    (lambda d: d["gains"]["computed_torque"].update(Kd=[1.0, -2.0]), "gains.computed_torque.Kd[1]: value must be in [1e-06, 1e+06]"),
    (lambda d: d["gains"]["computed_torque"].update(Kp=[1.0]), "gains.computed_torque: Kp and Kd must have the same length"),
    (lambda d: d["gains"]["computed_torque"].update(Kp=3.0), "gains.computed_torque.Kp: must be a non-empty list"),
    (lambda d: d["motor"].pop("Kt"), "motor.Kt: missing key"),
    (lambda d: d.update(robot=1.0), "bad.toml: robot: must be a table, got float"),
]


def _toml_value(v) -> str:
    """One TOML value (the test's own writer: tomllib reads only)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)                      # nan, inf, -inf and 1e+308 are TOML floats
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(e) for e in v) + "]"
    return "{" + ", ".join(f"{k} = {_toml_value(e)}" for k, e in v.items()) + "}"


SECTIONS = ("robot", "motor", "limits", "rates", "gains", "gains.lyapunov", "gains.computed_torque")


def _dump_toml(d: dict) -> str:
    """A robot document as TOML: its known tables as [sections], anything else inline."""
    out = []
    def table(prefix, t):
        if prefix:
            out.append(f"[{prefix}]")
        subs = []
        for k, v in t.items():
            name = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict) and name in SECTIONS:
                subs.append((name, v))
            else:
                out.append(f"{k} = {_toml_value(v)}")
        for name, v in subs:
            table(name, v)
    table("", d)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("mutate,message", BAD, ids=[m for _, m in BAD])
def test_bad_robot_file_gives_one_line_error(tmp_path, python, mutate, message):
    data = tomllib.loads(PAPER_TOML.read_text())
    mutate(data)
    with pytest.raises(RobotFileError, match=re.escape(message)):
        parse_robot(data, "bad.toml")
    f = tmp_path / "bad.toml"
    f.write_text(_dump_toml(data))
    out = tmp_path / "out"
    res = subprocess.run([python, "-m", "derive", str(f), "--out", str(out)], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in res.stderr
    assert not out.exists() or not any(out.iterdir())


def test_gain_size_is_checked_against_the_law(tmp_path, python):
    """The gain sizes are the laws' (the contract), checked when the functions are built."""
    data = tomllib.loads(PAPER_TOML.read_text())
    data["gains"]["computed_torque"].update(Kp=[1.0, 1.0, 1.0], Kd=[1.0, 1.0, 1.0])
    parse_robot(data, "bad.toml")          # the file's own schema does not know the law
    f = tmp_path / "bad.toml"
    f.write_text(_dump_toml(data))
    out = tmp_path / "out"
    res = subprocess.run([python, "-m", "derive", str(f), "--out", str(out)], cwd=ROOT,
                         capture_output=True, text=True)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert "gains.computed_torque.Kp: must be a list of 2 numbers" in lines[0]
    assert not out.exists() or not any(out.iterdir())


def test_malformed_toml_and_missing_file(tmp_path, python):
    f = tmp_path / "broken.toml"
    f.write_text("[robot\nM = 1\n")
    for path in (f, tmp_path / "nope.toml"):
        res = subprocess.run([python, "-m", "derive", str(path), "--out", str(tmp_path / "o")],
                             cwd=ROOT, capture_output=True, text=True)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------- regenerate-and-diff -------
def test_generated_paper_is_reproduced_byte_for_byte(python):
    res = subprocess.run([python, "-m", "derive", str(PAPER_TOML), "--out", str(GENERATED), "--check"],
                         cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_cli_derives_offset_robot_with_every_check_and_coriolis_terms(tmp_path, python):
    """d != 0 (robots/offset.toml): the CLI derives, checks and emits; the twins carry the
    Coriolis terms (eta2^2 drives eta1 with no torque)."""
    out = tmp_path / "offset"
    res = subprocess.run([python, "-m", "derive", str(ROOT / "robots" / "offset.toml"), "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    report = (out / "derivation.md").read_text()
    _assert_report_counts(report)
    F = ca.Function.load(str(out / "casadi" / "dynamics.casadi"))
    xd = np.array(F([0, 0, 0, 0, 2.0], [0, 0])).ravel()
    p = robot_with(d=0.05).robot
    assert xd[3] == pytest.approx(p["M"] * p["d"] * 4.0 * p["r"]**2 / (p["M"] * p["r"]**2 + 2 * p["Iw"]))
