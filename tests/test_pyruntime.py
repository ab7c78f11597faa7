"""pyruntime against the generated twins: the paper's figures, the ball behaviour, the CLI.

The twins come from the checkout's generated/<robot>/ (``make derive``); WMR_GENERATED
may point at another generated/ folder.  Every output goes to tmp_path.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pyruntime import scenarios as S
from pyruntime.behaviour import TwoStage, heading_of
from pyruntime.controllers import FloatController
from pyruntime.sensors import Mirror, VisionModel
from pyruntime.twins import GeneratedMissingError, load_twins

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "robots" / "paper.toml"
GENERATED = os.environ.get("WMR_GENERATED")


def _run(name, robot, twins, **kw):
    sc = S.named(name, robot)
    return S.run(sc, twins, progress=False, **kw)


# ------------------------------------------------------------------ paper figures
def test_fig8_lyapunov_circle_reaches_invariant_set(robot, twins):
    """Fig. 8 / section 4: y and phi go to 0, x cannot be controlled (stays at its start)."""
    res = _run("circle-lyapunov", robot, twins)
    assert len(res.runs) == 8
    for r in res.runs:
        x0, xf = np.array(r["x0"]), np.array(r["final_state"])
        assert abs(xf[1]) < 1e-3 and abs(xf[2]) < 1e-3, xf
        assert abs(xf[0] - x0[0]) < 0.05, (x0, xf)
        assert np.all(np.abs(xf[3:5]) < 1e-3)


def test_fig9_ct_circle_output_point_at_target(robot, twins):
    """Fig. 9: every computed-torque run ends with the output point at the origin;
    the heading is not controlled (the eight runs end with different phi)."""
    res = _run("circle-ct", robot, twins)
    phis = []
    for r in res.runs:
        assert np.linalg.norm(r["final_output_point"]) < 1e-3, r
        xf = np.array(r["final_state"])
        # the axle midpoint sits l3 from the caster pivot, wherever the robot faces
        assert abs(np.linalg.norm(xf[0:2]) - robot.robot["l3"]) < 1e-3
        phis.append(math.atan2(math.sin(xf[2]), math.cos(xf[2])))
    assert np.ptp(phis) > 1.0


def test_fig5_fig7_steps(robot, twins):
    lyap = _run("step-lyapunov", robot, twins).runs[0]["final_state"]
    assert abs(lyap[1]) < 1e-3 and abs(lyap[2]) < 1e-3
    ct = _run("step-ct", robot, twins).runs[0]
    assert np.allclose(ct["final_output_point"], [1.0, 1.0], atol=1e-3)
    assert abs(ct["final_state"][2]) > 0.1  # "phi is hard to reach the desired angle"


def test_front_point_is_mirror_of_caster(twins, robot):
    ctl = FloatController(twins)
    x = np.array([0.3, -0.2, 0.7, 0.4, -0.1])
    l3 = robot.robot["l3"]
    h = np.array([-math.sin(x[2]), math.cos(x[2])])
    assert np.allclose(ctl.output_point(x, "caster"), x[0:2] - l3 * h)
    assert np.allclose(ctl.output_point(x, "front"), x[0:2] + l3 * h)


def test_motor_plant_ends_where_the_ideal_torque_plant_ends(robot, twins):
    """With the current loop (fig. 14) the motor plant's step response ends within 5 mm
    of the ideal-torque plant's."""
    sc = S.named("step-ct", robot)
    ideal = S.run(sc, twins, progress=False).runs[0]
    from dataclasses import replace
    motor = S.run(replace(sc, plant="motor"), twins, progress=False).runs[0]
    assert np.allclose(motor["final_output_point"], ideal["final_output_point"], atol=5e-3)


# ------------------------------------------------------------------ vision
def test_mirror_known_pixel_distance_pair():
    m = Mirror(h=0.6, rho_h=120.0)
    assert m.distance(60.0) == pytest.approx(0.6, rel=1e-12)   # alpha = 45 deg
    assert m.pixels(0.6) == pytest.approx(60.0, rel=1e-12)
    assert m.distance(85.0) == pytest.approx(0.6 * math.tan(math.radians(63.75)), rel=1e-12)
    for D in (0.4, 1.0, 2.5, 6.0):
        assert m.distance(m.pixels(D)) == pytest.approx(D, rel=1e-12)


def test_vision_bearing_and_placement():
    v = VisionModel()
    pose = (1.0, -0.5, 0.4)
    ball = v.place(pose, 122.0, 85.0)
    b, rho = v.measure(pose, ball, rng=None)
    assert math.degrees(b) == pytest.approx(122.0) and rho == pytest.approx(85.0)
    # bearing 0 is straight ahead, (-sin phi, cos phi)
    ahead = np.array(pose[0:2]) + 1.0 * np.array([-math.sin(0.4), math.cos(0.4)])
    assert v.measure(pose, ahead, None)[0] == pytest.approx(0.0, abs=1e-12)
    assert v.measure(pose, np.array(pose[0:2]) + [0.05, 0.0], None) is None  # hidden


# ------------------------------------------------------------------ stage logic
def _stage_machine():
    return TwoStage(goal_a=(-4.0, -1.0), goal_b=(-4.0, 1.0), arena=(8.0, 6.0))


def test_stage_machine_follows_section_4():
    beh = _stage_machine()
    ball = np.array([-2.0, 0.0])           # goal centre (-4, 0): psi points along -x
    beh.start(0.0)
    far = [1.0, 1.0, 0.0, 0.0, 0.0]
    cmd = beh.update(0.0, far, (1.0, 0.75), (1.0, 1.25), ball, (0, 0), False)
    assert beh.stage == "approach" and cmd.law == "ct" and cmd.point == "caster"
    cand = ball - beh.cfg.standoff * np.array([-1.0, 0.0])
    assert np.allclose(cmd.p_d, cand)       # on the goal->ball line, behind the ball
    at = [cand[0], cand[1], 0.0, 0.0, 0.0]  # output point at the candidate, at rest
    beh.update(1.0, at, tuple(cand), tuple(cand), ball, (0, 0), False)
    assert beh.stage == "turn"
    psi = heading_of(np.array([-1.0, 0.0]))
    assert psi == pytest.approx(math.pi / 2)
    cmd = beh.update(1.1, at, tuple(cand), tuple(cand), ball, (0, 0), False)
    assert cmd.law == "lyapunov" and cmd.q_d[2] == pytest.approx(psi)   # turn by gamma
    turned = [cand[0], cand[1], psi, 0.0, 0.0]
    cmd = beh.update(2.0, turned, tuple(cand), tuple(cand), ball, (0, 0), False)
    assert beh.stage == "push" and cmd.law == "ct" and cmd.point == "front"
    dev = [cand[0], cand[1], psi + beh.cfg.heading_threshold * 1.5, 0.3, 0.0]
    beh.update(3.0, dev, tuple(cand), tuple(cand), ball, (0, 0), False)
    assert beh.stage == "turn"                 # Lyapunov re-called on heading error
    beh.update(4.0, turned, tuple(cand), tuple(cand), ball, (0, 0), False)
    assert beh.stage == "push"
    beh.update(5.0, turned, tuple(cand), tuple(cand), ball, (0, 0), True)
    assert beh.stage == "done"
    assert [e["stage"] for e in beh.events] == ["approach", "turn", "push", "turn", "push", "done"]


def test_ball_scenario_stage_sequence_and_goal(robot, twins):
    run = _run("ball", robot, twins).runs[0]
    assert run["ball_in_goal"] is True and run["t_goal"] > 0
    st = [e["stage"] for e in run["stages"]]
    assert st[:3] == ["approach", "turn", "push"] and st[-1] == "done"
    allowed = {"approach": {"turn", "done"}, "turn": {"push", "approach", "done"},
               "push": {"turn", "approach", "done"}}
    for a, b in zip(st, st[1:]):
        assert b in allowed[a], st
    ts = [e["t"] for e in run["stages"]]
    assert ts == sorted(ts)


def test_moving_ball_in_goal(robot, twins):
    run = _run("moving-ball", robot, twins).runs[0]
    assert run["ball_in_goal"] is True


def test_caster_push_point_cannot_push(robot, twins):
    """The paper's output point for pushing: the robot backs up to the target, so the
    front never drives the ball to the goal (the reason for the front point)."""
    run = _run("ball-caster-push", robot, twins).runs[0]
    assert run["ball_in_goal"] is False


# ------------------------------------------------------------------ random scenario files
def _random_scenario(rng) -> str:
    W, H = float(rng.uniform(6, 10)), float(rng.uniform(5, 8))
    side = rng.choice(["left", "right", "bottom", "top"])
    half_mouth = float(rng.uniform(0.75, 1.0))
    if side in ("left", "right"):
        c = float(rng.uniform(-H / 2 + 1.2, H / 2 - 1.2))
        xg = -W / 2 if side == "left" else W / 2
        a, b = [xg, c - half_mouth], [xg, c + half_mouth]
    else:
        c = float(rng.uniform(-W / 2 + 1.2, W / 2 - 1.2))
        yg = -H / 2 if side == "bottom" else H / 2
        a, b = [c - half_mouth, yg], [c + half_mouth, yg]
    m = 1.0
    while True:
        ball = rng.uniform([-W / 2 + m, -H / 2 + m], [W / 2 - m, H / 2 - m])
        start = rng.uniform([-W / 2 + m, -H / 2 + m], [W / 2 - m, H / 2 - m])
        if np.linalg.norm(ball - start) > 1.0:
            break
    phi = float(rng.uniform(-math.pi, math.pi))
    v = rng.uniform(-0.3, 0.3, 2)
    return (f"duration = 60.0\n[arena]\nsize = [{W}, {H}]\n[start]\n"
            f"pose = [{start[0]}, {start[1]}, {phi}]\n[ball]\nposition = [{ball[0]}, {ball[1]}]\n"
            f"velocity = [{v[0]}, {v[1]}]\n[goal]\na = {a}\nb = {b}\n")


def test_nine_of_ten_random_scenario_files_score(robot, twins, tmp_path):
    rng = np.random.default_rng(20240611)
    ok = []
    for i in range(10):
        p = tmp_path / f"random{i}.toml"
        p.write_text(_random_scenario(rng))
        sc = S.load_scenario_file(p, robot)
        ok.append(S.run(sc, twins, progress=False).runs[0]["ball_in_goal"])
    assert sum(ok) >= 9, ok


# ------------------------------------------------------------------ command line
def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    gen = ["--generated", GENERATED] if GENERATED else []
    return subprocess.run([sys.executable, "-m", "pyruntime", "sim", *args, *gen,
                           "--robot", str(ROBOT), "--no-progress"],
                          cwd=cwd, env=env, capture_output=True, text=True)


def test_cli_writes_summary_json_and_png(tmp_path):
    j, png = tmp_path / "s.json", tmp_path / "s.png"
    r = _cli("--scenario", "step-ct", "--json", str(j), "--plot", str(png), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    d = json.loads(j.read_text())
    assert d["scenario"] == "step-ct" and isinstance(d["wall_s_sim"], float)
    run = d["runs"][0]
    assert len(run["x0"]) == 5 and len(run["final_state"]) == 5
    assert len(run["final_output_point"]) == 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_scenario_file_ball_keys(tmp_path):
    f = tmp_path / "case.toml"
    f.write_text("duration = 40.0\n[arena]\nsize = [8.0, 6.0]\n[start]\npose = [1.0, 0.0, 1.57]\n"
                 "[ball]\nposition = [-1.0, 0.5]\nvelocity = [0.0, 0.0]\n"
                 "[goal]\na = [-4.0, -1.0]\nb = [-4.0, 1.0]\n")
    j = tmp_path / "case.json"
    r = _cli("--scenario-file", str(f), "--json", str(j), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    run = json.loads(j.read_text())["runs"][0]
    assert run["ball_in_goal"] is True and isinstance(run["t_goal"], float)
    assert all(set(e) == {"t", "stage"} for e in run["stages"])


@pytest.mark.parametrize("args,needle", [
    (["--scenario", "nope"], "unknown scenario"),
    (["--scenario-file", "bad.toml"], "not valid TOML"),
    (["--scenario-file", "outside.toml"], "outside the arena"),
    (["--scenario-file", "nogoal.toml"], "not a segment on the arena boundary"),
    (["--scenario-file", "missing.toml"], "missing"),
])
def test_cli_bad_input_one_line_nothing_written(tmp_path, args, needle):
    good = ("duration = 10.0\n[arena]\nsize = [8.0, 6.0]\n[start]\npose = [0.0, 0.0, 0.0]\n"
            "[ball]\nposition = [1.0, 1.0]\nvelocity = [0.0, 0.0]\n[goal]\na = [-4.0, -1.0]\nb = [-4.0, 1.0]\n")
    (tmp_path / "bad.toml").write_text("duration = = 3\n")
    (tmp_path / "outside.toml").write_text(good.replace("position = [1.0, 1.0]", "position = [5.0, 1.0]"))
    (tmp_path / "nogoal.toml").write_text(good.replace("a = [-4.0, -1.0]", "a = [-3.0, -1.0]"))
    (tmp_path / "missing.toml").write_text(good.replace("[goal]\na = [-4.0, -1.0]\nb = [-4.0, 1.0]\n", ""))
    before = set(os.listdir(tmp_path))
    r = _cli(*args, "--json", "o.json", "--plot", "o.png", cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert set(os.listdir(tmp_path)) == before


def test_missing_generated_folder_says_make_derive(tmp_path, robot):
    with pytest.raises(GeneratedMissingError, match="make derive"):
        load_twins(robot, tmp_path / "generated")
    r = subprocess.run([sys.executable, "-m", "pyruntime", "sim", "--scenario", "ball",
                        "--robot", str(ROBOT), "--generated", str(tmp_path / "none")],
                       cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       capture_output=True, text=True)
    assert r.returncode == 2 and "make derive" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------ structure
def _pyruntime_import_graph():
    """{module: {imported pyruntime modules}} from the ast of every pyruntime module, and
    the function-level imports of pyruntime modules (a lazy import dodging a circle)."""
    import ast
    pkg = ROOT / "pyruntime"
    mods = {}
    for p in pkg.rglob("*.py"):
        rel = p.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        mods[name] = ast.parse(p.read_text(encoding="utf-8"))
    graph, lazy = {}, []
    for name, tree in mods.items():
        deps = set()
        top = set(id(n) for n in tree.body)
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            found = [t for t in targets if t in mods]
            deps.update(found)
            if found and id(node) not in top:
                lazy.append((name, found))
        graph[name] = deps - {name}
    return graph, lazy


def test_pyruntime_imports_run_one_way():
    """No import circle among pyruntime's modules, and no function-level import of one."""
    graph, lazy = _pyruntime_import_graph()
    assert {"pyruntime.scenarios", "pyruntime.sil.controller", "pyruntime.controllers"} <= set(graph)
    assert lazy == [], lazy
    state = {}

    def visit(m, path):
        state[m] = "open"
        for d in sorted(graph[m]):
            if state.get(d) == "open":
                raise AssertionError("import circle: " + " -> ".join(path + [m, d]))
            if d not in state:
                visit(d, path + [m])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    # the simulator's lower layers do not reach up to the orchestration
    for low in ("pyruntime.twins", "pyruntime.sim", "pyruntime.controllers", "pyruntime.layout"):
        assert "pyruntime.scenarios" not in graph[low] and "pyruntime.cli" not in graph[low]


def test_import_graph_check_sees_a_circle():
    """The check above is live: a module graph with a back edge is reported."""
    graph, _ = _pyruntime_import_graph()
    assert "pyruntime.sim" in graph["pyruntime.controllers"]
    graph["pyruntime.sim"] = graph["pyruntime.sim"] | {"pyruntime.controllers"}
    seen, stack = set(), set()

    def cyclic(m):
        stack.add(m)
        for d in graph[m]:
            if d in stack or (d not in seen and cyclic(d)):
                return True
        stack.discard(m)
        seen.add(m)
        return False

    assert cyclic("pyruntime.controllers")


def test_controllers_implement_the_interface(twins, robot):
    from pyruntime.interfaces import Controller, MotionRunner
    from pyruntime.plant import build_plant
    from pyruntime.board import load_board
    ctl = S.make_controller("float", twins, load_board())
    assert isinstance(ctl, Controller)
    runner = ctl.motion_runner(build_plant(twins, "ideal"), "state", load_board(), modes=(0,))
    assert isinstance(runner, MotionRunner) and runner.whole_run is False
    from pyruntime.sil.controller import CController
    assert issubclass(CController, Controller)


# ------------------------------------------------------------------ eq. 12 from the contract
def test_wheel_speeds_twin_is_eq12(twins, robot):
    """The generated wheel_speeds is the rolling constraint: omega = (eta1 +- l eta2) / r,
    and the generated odometry maps it back to the kinematic rows of dynamics; the
    generated eta_from_wheels inverts it. (Independent of the contract's matrix.)"""
    import casadi as ca
    p = robot.robot
    rng = np.random.default_rng(3)
    for _ in range(10):
        x = rng.uniform(-2, 2, 5)
        om = np.asarray(twins.wheel_speeds(x)).ravel()
        assert om == pytest.approx([(x[3] + p["l"] * x[4]) / p["r"],
                                    (x[3] - p["l"] * x[4]) / p["r"]], rel=1e-12, abs=1e-12)
        assert np.asarray(twins.eta_from_wheels(om)).ravel() == pytest.approx(x[3:5], abs=1e-12)
        dth = ca.SX.sym("dth", 2)
        J = ca.Function("J", [dth], [ca.jacobian(twins.odometry(x[0:3], dth), dth)])(np.zeros(2))
        qdot = np.asarray(twins.dynamics(x, np.zeros(2))).ravel()[0:3]
        assert np.asarray(J).dot(om) == pytest.approx(qdot, abs=1e-12)
    assert twins.matrix("wheel_speeds") @ np.r_[0, 0, 0, 1.0, 0] == pytest.approx([1 / p["r"]] * 2)


def test_twins_are_checked_against_the_contract(robot, tmp_path):
    """A contract whose matrix or shapes disagree with the twins is refused (one line)."""
    import shutil
    src = ROOT / "generated" / robot.name
    gen = tmp_path / "gen" / robot.name
    shutil.copytree(src / "casadi", gen / "casadi")
    doc = json.loads((src / "contract.json").read_text())
    ws = next(f for f in doc["functions"] if f["name"] == "wheel_speeds")
    ws["matrix"][0][3] *= 1.001
    (gen / "contract.json").write_text(json.dumps(doc))
    with pytest.raises(GeneratedMissingError, match="differs from its matrix"):
        load_twins(robot, tmp_path / "gen")
    ws["matrix"][0][3] /= 1.001
    ws["outputs"][0]["shape"] = [3]
    (gen / "contract.json").write_text(json.dumps(doc))
    with pytest.raises(GeneratedMissingError, match="contract.json says"):
        load_twins(robot, tmp_path / "gen")


def test_gain_sizes_are_checked_against_the_contract(robot):
    """A robot whose computed-torque gains have 3 entries, where the contract's law takes
    Kp[2]: refused when the twins are loaded (one line naming file and key; exit 2 in the
    CLI, as every RobotFileError)."""
    from dataclasses import replace
    from derive.robot import RobotFileError
    gains = {**robot.gains, "computed_torque": {"Kp": [1.0, 1.0, 1.0], "Kd": [2.0, 2.0, 2.0]}}
    with pytest.raises(RobotFileError, match=r"gains\.computed_torque\.Kp: must be a list of 2 "):
        load_twins(replace(robot, gains=gains), GENERATED)


# ------------------------------------------------------------------ board file
def test_board_reader_reads_the_checkout_board():
    from pyruntime.board import DEFAULT_BOARD, load_board
    b = load_board()
    assert Path(b.path) == DEFAULT_BOARD == ROOT / "firmware" / "board.toml"
    import tomllib
    doc = tomllib.loads(DEFAULT_BOARD.read_text())
    assert (b.encoder_lines, b.quadrature, b.adc_zero, b.adc_counts_per_amp) == (
        doc["encoder"]["lines"], doc["encoder"]["quadrature"], doc["adc"]["zero"],
        doc["adc"]["counts_per_amp"])


@pytest.mark.parametrize("edit,needle", [
    (("lines = 500", "lines = 0"), "encoder.lines: must be an integer in [1, 100000], got 0"),
    (("lines = 500", "lines = 5.5"), "encoder.lines"),
    (("quadrature = 4", "quadrature = 3"), "encoder.quadrature"),
    (("counts_per_amp = 51.2", "counts_per_amp = -1.0"), "adc.counts_per_amp"),
    (("counts_per_amp = 51.2", "counts_per_amp = 51.2\nbogus = 1"), "adc.bogus: unknown key"),
    (("zero = 512", ""), "adc.zero: missing"),
    (("[adc]", "[adc_renamed]"), "[adc]: missing table"),
])
def test_bad_board_file_one_line_exit_2(tmp_path, edit, needle):
    board = (ROOT / "firmware" / "board.toml").read_text()
    assert edit[0] in board
    f = tmp_path / "board.toml"
    f.write_text(board.replace(edit[0], edit[1], 1))
    r = _cli("--scenario", "step-ct", "--board", str(f), "--json", "o.json", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and str(f) in lines[0], r.stderr
    assert not (tmp_path / "o.json").exists()


def test_one_board_reader_for_simulator_and_firmware(tmp_path):
    """An unknown table, or a bad value in a table only the firmware uses, is refused in one
    line by the simulator and by the firmware's generator alike (one reader, wmrio.board)."""
    from pyruntime.board import BoardError, load_board
    good = (ROOT / "firmware" / "board.toml").read_text()
    for text, needle in ((good + "\n[axis]\npwm_hz = 20000\n", "[axis]: unknown table"),
                         (good.replace("fosc_hz = 64000000", "fosc_hz = 640000000"),
                          "motion_board.fosc_hz: must be an integer in")):
        f = tmp_path / "board.toml"
        f.write_text(text)
        with pytest.raises(BoardError, match=re.escape(needle)):
            load_board(f)
        r = subprocess.run([sys.executable, str(ROOT / "firmware" / "tools" / "gen_config.py"),
                            "--robot", str(ROOT / "robots" / "paper.toml"), "--board", str(f),
                            "--manifest", str(ROOT / "generated" / "paper" / "c" / "manifest.json"),
                            "--out", str(tmp_path / "gen")], capture_output=True, text=True)
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "gen").exists()


def test_float_simulation_uses_the_board_encoder_resolution(robot, twins):
    """A coarser encoder on the board makes the float run's odometry coarser."""
    from dataclasses import replace
    from pyruntime.board import load_board
    sc = replace(S.named("step-ct", robot), plant="motor", feedback="encoders", duration=2.0)
    fine = load_board()
    coarse = replace(fine, encoder_lines=5)
    a = S.run(sc, twins, progress=False, board=fine).traces[0]["dtheta"]
    b = S.run(sc, twins, progress=False, board=coarse).traces[0]["dtheta"]
    step = 2 * math.pi / coarse.counts_per_wheel_rev(robot.motor["N"])
    q = np.abs(b[1:]) / step
    assert np.allclose(q, np.round(q), atol=1e-9)          # whole counts of the coarse encoder
    assert not np.allclose(a, b)


# ------------------------------------------------------------------ bad input: exit 2, one line
_GOOD = ("duration = 10.0\n[arena]\nsize = [8.0, 6.0]\n[start]\npose = [0.0, 0.0, 0.0]\n"
         "[ball]\nposition = [1.0, 1.0]\nvelocity = [0.0, 0.0]\n[goal]\na = [-4.0, -1.0]\nb = [-4.0, 1.0]\n")


@pytest.mark.parametrize("text,needle", [
    (_GOOD.replace("duration = 10.0", "duration = 1e308"), "duration: must be a number in (0, 86400] s, got 1e+308"),
    (_GOOD + "[vision]\nlatency = 1e308\n", "vision.latency: must be a number in [0, 10] s"),
    (_GOOD + "[physics]\nball_decel = -1.0\n", "physics.ball_decel: must be a number in [0, 100]"),
    (_GOOD.replace("duration = 10.0", "duration = nan"), "duration"),
    (_GOOD.replace("duration = 10.0", 'duration = "10"'), "duration"),
    (_GOOD + "[vision]\nrate_hz = 5000.0\n", "vision.rate_hz"),
])
def test_implausible_scenario_values_one_line_exit_2(tmp_path, text, needle):
    f = tmp_path / "case.toml"
    f.write_text(text)
    r = _cli("--scenario-file", str(f), "--json", "o.json", "--plot", "o.png", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "case.toml" in lines[0], r.stderr
    assert sorted(os.listdir(tmp_path)) == ["case.toml"]


@pytest.mark.parametrize("args,needle", [
    (["--scenario-file", "nothere.toml"], "not found"),
    (["--scenario-file", "."], "is a folder"),
    (["--scenario", "step-ct", "--plot", "nodir/o.png"], "does not exist"),
    (["--scenario", "step-ct", "--json", "ro/o.json"], "not writable"),
    (["--scenario", "step-ct", "--plot", "/proc/o.png"], "not writable"),   # even for root
    (["--scenario", "step-ct", "--board", "nothere.toml"], "board file not found"),
    (["--scenario", "step-ct", "--plant", "bogus"], "invalid choice"),
])
def test_bad_paths_and_flags_one_line_exit_2(tmp_path, args, needle):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK) and "ro/o.json" in args:
            pytest.skip("running as a user who can write a read-only folder (root)")
        r = _cli(*args, cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], r.stderr
        assert sorted(os.listdir(tmp_path)) == ["ro"] and os.listdir(ro) == []
    finally:
        ro.chmod(0o755)


def test_work_limit_refuses_with_the_estimate_unless_forced(robot):
    from dataclasses import replace
    sc = replace(S.named("ball", robot), duration=86400.0)
    with pytest.raises(S.ScenarioError, match=r"8\.64e\+07 motion periods .* pass --force"):
        S.check_work(sc, robot)
    S.check_work(sc, robot, force=True)
    S.check_work(S.named("ball", robot), robot)          # the shipped scenarios are within it
    assert S.work(S.named("circle-ct", robot), robot)["motion_periods"] == 8 * 30 * 1000


def test_cli_over_work_limit_exit_2(tmp_path):
    f = tmp_path / "long.toml"
    f.write_text(_GOOD.replace("duration = 10.0", "duration = 80000.0"))
    r = _cli("--scenario-file", str(f), cwd=tmp_path)
    assert r.returncode == 2 and "--force" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_readme_lists_every_scenario_value_with_its_range():
    """pyruntime/README.md's table is the schema's (one row per key, same range text)."""
    text = (ROOT / "pyruntime" / "README.md").read_text()
    rows = {}
    for k, r in S.SCHEMA.items():
        for kk, rr in ([(None, r)] if isinstance(r, S.Rule) else r.items()):
            rows[k if kk is None else f"{k}.{kk}"] = rr.describe()
    section = text.split("### Scenario-file values", 1)[1].split("\n## ", 1)[0]
    table = [ln for ln in section.splitlines() if ln.startswith("| `")]
    got = {ln.split("`")[1]: ln.split("|")[2].strip() for ln in table}
    assert got == rows


def test_scenario_schema_covers_every_behaviour_setting():
    from dataclasses import fields
    from pyruntime.behaviour import BehaviourConfig
    assert set(S.SCHEMA["behaviour"]) == {f.name for f in fields(BehaviourConfig)}


def test_other_wheel_classes_get_one_line_not_a_crash(tmp_path):
    """A robot of another Campion class (omni3: x[6], tau[3]) under the ball scenario, which
    is the (2,0) class's: exit 2 and one line naming the scenarios it has, no output written
    (its step and circle scenarios: tests/test_classes_sim.py)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "pyruntime", "sim", "--scenario", "ball",
                        "--robot", str(ROOT / "robots" / "omni3.toml"), "--json", "o.json",
                        "--no-progress"], cwd=tmp_path, env=env, capture_output=True, text=True)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "class (3,0)" in lines[0] and "step-ct" in lines[0] and not (tmp_path / "o.json").exists()
