"""pyruntime against the generated twins: the paper's figures, the ball behaviour, the CLI.

The twins come from the checkout's generated/<robot>/ (``make derive``); WMR_GENERATED
may point at another generated/ folder.  Every output goes to tmp_path.
"""

from __future__ import annotations

import json
import math
import os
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


def test_motor_plant_tracks_ideal_torque(robot, twins):
    """With the current loop (fig. 14) the motor plant follows the ideal-torque plant."""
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


def test_ten_random_scenario_files(robot, twins, tmp_path):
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


def test_cli_json_and_plot_contract(tmp_path):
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
    assert r.returncode != 0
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
    assert r.returncode != 0 and "make derive" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
