"""Monte-Carlo campaigns (pyruntime/sweep.py): spec validation, determinism over worker
counts, resume, model mismatch in the plant only, and the Wilson interval."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pyruntime import sweep as W

ROOT = Path(__file__).resolve().parents[1]
ROBOT = str(ROOT / "robots" / "paper.toml")
SPEC20 = """base = "step-ct"
runs = 20
seed = 7
controller = "float"
[vary]
"robot.M" = {factor_uniform = [0.7, 1.3]}
"robot.c" = {factor_normal = [1.0, 0.3]}
"start.pose" = {uniform = [[-0.5, -0.5, -0.3], [0.5, 0.5, 0.3]]}
"""


def _spec(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text,msg", [
    ('runs = 3\nseed = 1\n', "missing 'base'"),
    ('base = "ball"\nruns = 0\nseed = 1\n', "runs: must be an integer in [1, 1000000]"),
    ('base = "ball"\nruns = 3\nseed = 1\nspeed = 2\n', "unknown key 'speed'"),
    ('base = "ball"\nruns = 3\nseed = 1\ncontroller = "pid"\n', "controller: expected"),
    ('base = "ball"\nruns = 3\nseed = 1\n[vary]\n"robot.mass" = {uniform = [1, 2]}\n', 'vary."robot.mass": unknown parameter'),
    ('base = "ball"\nruns = 3\nseed = 1\n[vary]\n"robot.M" = {gauss = [1, 2]}\n', "unknown distribution 'gauss'"),
    ('base = "ball"\nruns = 3\nseed = 1\n[vary]\n"robot.M" = {uniform = [-5, 2]}\n', "outside [0.01, 10000] kg"),
    ('base = "ball"\nruns = 3\nseed = 1\n[vary]\n"ball.position" = {uniform = [[0, 0], [1]]}\n', "must be a list of 2 numbers"),
    ('base = "ball"\nruns = 3\nseed = 1\n[vary]\n"robot.M" = {uniform = [2, 1]}\n', "lo > hi"),
    ('base = "ball"\nruns = 3\nseed = 1\ncontroller = "c"\n[vary]\n"robot.M" = {factor_uniform = [0.9, 1.1]}\n', "plant parameters need controller"),
    ('base = "ball"\nruns = 3\nseed = 1\n[vary]\n"robot.M" = {factor_uniform = [0.9, nan]}\n', "must be a finite number"),
    ('base = "ball"\nruns = 3\nseed = 1\n[vary\n', "not valid TOML"),
])
def test_bad_spec_is_one_line_and_exit_2(tmp_path, text, msg):
    p = _spec(tmp_path, text)
    with pytest.raises(W.SweepError) as e:
        W.load_spec(p)
    assert msg in str(e.value) and "\n" not in str(e.value)
    res = subprocess.run([sys.executable, "-m", "pyruntime", "sweep", str(p), "--out",
                          str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "o").exists()


def test_base_that_is_neither_name_nor_file(tmp_path):
    spec = W.load_spec(_spec(tmp_path, 'base = "no-such"\nruns = 2\nseed = 1\n'))
    with pytest.raises(W.SweepError, match="neither a scenario name"):
        W.simulate(spec, 0, ROBOT, None)


def test_wilson_interval_known_values():
    """Wilson (1927) score interval, z = 1.96: 0/10 -> [0, 0.2775], 5/10 -> [0.2366, 0.7634]."""
    lo, hi = W.wilson(0, 10)
    assert lo == 0.0 and abs(hi - 0.2775) < 1e-4
    lo, hi = W.wilson(5, 10)
    assert abs(lo - 0.2366) < 1e-4 and abs(hi - 0.7634) < 1e-4
    lo, hi = W.wilson(100, 100)
    assert hi == 1.0 and abs(lo - 0.9630) < 1e-4


def test_draws_depend_on_seed_and_run_only(tmp_path):
    spec = W.load_spec(_spec(tmp_path, SPEC20))
    nom = {"robot.M": 20.0, "robot.c": 0.02, "start.pose": [0.0, 0.0, 0.0]}
    a = [W.draw(spec, r, nom) for r in range(20)]
    b = [W.draw(spec, r, nom) for r in reversed(range(20))][::-1]
    assert a == b
    assert len({v["robot.M"] for v, _ in a}) == 20                 # runs differ
    assert all(0.7 * 20 <= v["robot.M"] <= 1.3 * 20 for v, _ in a)
    assert all(v["robot.c"] >= 0 for v, _ in a)                    # truncated to the range


def test_mismatch_is_in_the_plant_only(tmp_path):
    """A heavier plant under the nominal controller ends elsewhere than the nominal run,
    and a draw equal to the nominal values reproduces a plain simulation bit for bit."""
    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.twins import load_twins
    robot = load_robot(ROBOT)
    twins = load_twins(robot)
    plain = S.run(S.named("step-ct", robot), twins, "float", progress=False)
    same = W.load_spec(_spec(tmp_path, 'base = "step-ct"\nruns = 1\nseed = 3\n[vary]\n'
                             '"robot.M" = {factor_uniform = [1.0, 1.0]}\n', "same.toml"))
    row, res = W.simulate(same, 0, ROBOT, None, keep=True)
    assert res.runs[0]["final_state"] == plain.runs[0]["final_state"]
    heavy = W.load_spec(_spec(tmp_path, 'base = "step-ct"\nruns = 1\nseed = 3\n[vary]\n'
                              '"robot.M" = {factor_uniform = [3.0, 3.0]}\n', "heavy.toml"))
    row_h, res_h = W.simulate(heavy, 0, ROBOT, None, keep=True)
    xh = np.asarray(res_h.traces[0]["x"])
    xn = np.asarray(plain.traces[0]["x"])
    assert row_h["robot.M"] == 3.0 * robot.robot["M"]
    assert np.abs(xh[:, 0:2] - xn[:, 0:2]).max() > 1e-3            # the plant did change
    assert row_h["max_torque_Nm"] > 0 and not row_h["failed"]


def _rows(out: Path):
    return pq.read_table(out / "runs.parquet").to_pylist()


def test_two_worker_cluster_equals_one_worker(tmp_path):
    """A 20-run spec on a 2-process LocalCluster gives the rows of a 1-worker cluster."""
    spec = W.load_spec(_spec(tmp_path, SPEC20))
    s2 = W.campaign(spec, tmp_path / "w2", ROBOT, workers=2, progress=False)
    s1 = W.campaign(spec, tmp_path / "w1", ROBOT, workers=1, progress=False)
    r1, r2 = _rows(tmp_path / "w1"), _rows(tmp_path / "w2")
    assert len(r1) == 20 and r1 == r2 and s1 == s2
    assert [r["run"] for r in r1] == list(range(20))
    assert not any(r["failed"] for r in r1), [r["error"] for r in r1 if r["failed"]]
    summary = json.loads((tmp_path / "w2" / "summary.json").read_text())
    assert summary["runs"] == 20 and 0 <= summary["success"] <= 20
    assert (tmp_path / "w2" / "success_rate_vs_robot.M.png").stat().st_size > 1000


def test_an_existing_cluster_gives_the_rows_of_one_worker_and_checks_versions(tmp_path, monkeypatch):
    """--scheduler: a campaign on a cluster it did not start (a 2-process cluster reached by
    its address) gives the rows of a 1-worker run; a client whose version differs from its
    workers' is refused in one line before any run."""
    from dask.distributed import LocalCluster
    spec = W.load_spec(_spec(tmp_path, SPEC20.replace("runs = 20", "runs = 12")))
    s1 = W.campaign(spec, tmp_path / "w1", ROBOT, workers=1, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=40) as cluster:
        sc = W.campaign(spec, tmp_path / "cl", ROBOT, scheduler=cluster.scheduler_address,
                        progress=False)
        assert _rows(tmp_path / "cl") == _rows(tmp_path / "w1") and sc == s1
        real, me = W.project_version, os.getpid()
        monkeypatch.setattr(W, "project_version",
                            lambda: "0.0-other" if os.getpid() == me else real())
        with pytest.raises(W.SweepError) as e:
            W.campaign(spec, tmp_path / "bad", ROBOT, scheduler=cluster.scheduler_address,
                       progress=False)
    assert "runs wmr-toolchain" in str(e.value) and "\n" not in str(e.value)
    assert not list((tmp_path / "bad").glob("chunks/*/chunk-*.json"))


def test_resume_after_a_killed_campaign_redoes_no_finished_chunk(tmp_path):
    # 64 runs are 8 chunks, so the kill lands mid-campaign even when a loaded machine hands
    # the client several finished chunks at once (with 3 chunks, CI once saw all 3 written
    # between two polls)
    p = _spec(tmp_path, SPEC20.replace("runs = 20", "runs = 64"))
    out = tmp_path / "camp"
    spec = W.load_spec(p)
    cdir = out / "chunks" / spec.text_hash
    proc = subprocess.Popen([sys.executable, "-m", "pyruntime", "sweep", str(p), "--out", str(out),
                             "--workers", "1", "--no-progress"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 300 and not list(cdir.glob("chunk-*.json")):
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    kept = {f.name: f.stat().st_mtime_ns for f in cdir.glob("chunk-*.json")}
    assert kept and len(kept) < spec.chunks(), "kill the campaign while it runs"
    assert not (out / "runs.parquet").exists()
    W.campaign(spec, out, ROBOT, workers=1, progress=False)
    assert {f.name: f.stat().st_mtime_ns for f in cdir.glob("chunk-*.json") if f.name in kept} == kept
    assert len(list(cdir.glob("chunk-*.json"))) == spec.chunks()
    fresh = tmp_path / "fresh"
    W.campaign(spec, fresh, ROBOT, workers=1, progress=False)
    assert _rows(out) == _rows(fresh)


def test_replay_gives_the_row_of_the_campaign(tmp_path):
    p = _spec(tmp_path, SPEC20.replace("runs = 20", "runs = 3"))
    spec = W.load_spec(p)
    out = tmp_path / "o"
    W.campaign(spec, out, ROBOT, workers=1, progress=False)
    png = tmp_path / "replay.png"
    res = subprocess.run([sys.executable, "-m", "pyruntime", "sweep", str(p), "--replay", "2",
                          "--plot", str(png)], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    row = json.loads(res.stdout.strip().splitlines()[-1])
    assert row == _rows(out)[2]
    assert png.stat().st_size > 1000


def test_a_draw_outside_the_arena_is_a_failed_run_not_a_crash(tmp_path):
    spec = W.load_spec(_spec(tmp_path, 'base = "ball"\nruns = 1\nseed = 1\n[vary]\n'
                             '"ball.position" = {uniform = [[30.0, 0.0], [40.0, 0.0]]}\n'))
    row, res = W.simulate(spec, 0, ROBOT, None, keep=True)
    assert row["failed"] and "outside the arena" in row["error"] and res is None


def test_a_campaign_over_the_work_limit_is_refused_with_its_cost(tmp_path):
    p = _spec(tmp_path, 'base = "ball"\nruns = 1000000\nseed = 1\n')
    res = subprocess.run([sys.executable, "-m", "pyruntime", "sweep", str(p), "--out",
                          str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert "over the campaign limit" in lines[0] and "h of computing" in lines[0] and "--force" in lines[0]
    assert not (tmp_path / "o").exists()


def test_parametric_plant_carries_theta_and_matches_the_nominal_plant():
    """The campaigns' plant (dynamics_param, theta and the motor numbers as constant plant
    states) keeps those states exactly, and at the nominal values follows the nominal plant:
    the graphs differ only in where constants are folded, a few ulp per step, which the
    exponentially stable step-ct loop does not grow (1e-12 m is ~1e4 ulp of 1 m)."""
    from dataclasses import replace

    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.plant import MOTOR_PARAMS, build_plant
    from pyruntime.twins import load_twins
    robot = load_robot(ROBOT)
    twins = load_twins(robot)
    theta = tuple(float(robot.robot[k]) for k in W.THETA)
    pt = replace(twins, plant_theta=theta)
    sc = S.named("step-ct", robot)
    a = S.run(sc, twins, progress=False)
    b = S.run_one(sc, twins, "float", progress=False, plant_twins=pt)
    xa, xb = np.asarray(a.traces[0]["x"]), np.asarray(b.traces[0]["x"])
    assert xa.shape == xb.shape and np.abs(xa - xb).max() <= 1e-12
    heavy = replace(twins, plant_theta=(2 * theta[0],) + theta[1:],
                    robot=replace(robot, motor={**robot.motor, "R": 0.5}))
    p1, p2 = build_plant(heavy, "motor"), build_plant(pt, "motor")
    assert p1.step is p2.step                   # one graph for every parameter value
    x0 = np.array(p1.x0([0.0, 0.0, 0.3, 0.1, 0.2]))
    assert tuple(x0[-len(p1.p0):]) == (2 * theta[0],) + theta[1:] + tuple(
        0.5 if k == "R" else robot.motor[k] for k in MOTOR_PARAMS)
    xn = np.asarray(p1.step(x0, [1.0, -0.5], [0.0, 0.0])[0]).ravel()
    assert np.array_equal(xn[-len(p1.p0):], x0[-len(p1.p0):])   # constant states stay put
    assert np.abs(xn[0:5] - x0[0:5]).max() > 0


def test_compiled_blocks_equal_the_vm_chunk():
    """A chunk of varying length run as compiled binary blocks (37 = 32 + 4 + 1) gives the
    VM's one-function chunk: the same operations in C (gcc -O2, no fast-math)."""
    import shutil

    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.board import load_board
    from pyruntime.controllers import FloatController
    from pyruntime.plant import build_plant
    from pyruntime.sim import ChunkRunner, World
    from pyruntime.twins import load_twins
    from pyruntime.world import make_goal
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler")
    robot = load_robot(ROBOT)
    twins = load_twins(robot)
    sc = S.named("ball", robot)
    plant = build_plant(twins, "motor")
    world = World(sc.arena, make_goal(sc.goal_a, sc.goal_b, sc.arena), sc.body, sc.ball_model)
    r = FloatController(twins).motion_runner(plant, "encoders", load_board(), world, varying_chunks=True)
    vm = ChunkRunner(r.loop, r.L, twins.layouts, jit=False, varying=True)
    S0 = twins.layouts.pack_state(r.L, plant.x0(sc.x0[0]), ball=[1.0, 0.5, -0.3, 0.2])
    sp = S.setpoint(twins, S.Command("ct", "caster", p_d=(2.0, 1.0), p_d_dot=(0.1, 0.0)))
    Sa, la = r.run(S0, sp, 37)
    Sb, lb = vm.run(S0, sp, 37)
    assert la.shape == lb.shape == (r.loop.size1_out(1), 37)
    assert np.abs(np.ravel(Sa) - np.ravel(Sb)).max() <= 1e-12
    assert np.abs(la - lb).max() <= 1e-12


def test_bound_buffers_give_the_compiled_chunk_through_dms():
    """A batched fixed-length chunk run on numpy memory bound to the compiled function's
    buffers (column-major layout done by hand) gives exactly what the same function returns
    through CasADi's DM call: same code, same inputs, so bit-identical."""
    import shutil

    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.board import load_board
    from pyruntime.controllers import FloatController
    from pyruntime.plant import build_plant
    from pyruntime.twins import load_twins
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler")
    robot = load_robot(ROBOT)
    twins = load_twins(robot)
    sc = S.named("circle-ct", robot)
    plant = build_plant(twins, sc.plant)
    nb = 3
    r = FloatController(twins).motion_runner(plant, sc.feedback, load_board(), batch=nb,
                                             log_every=10, modes=(S.CT_MODE["caster"],))
    assert r.jit, "the compiled path is what this checks"
    lay = twins.layouts
    S0 = np.stack([lay.pack_state(r.L, plant.x0(x0)) for x0 in sc.x0[:nb]], axis=1)
    S0[:, 1] += 0.01 * np.arange(S0.shape[0])     # the columns must not be interchangeable
    S0[r.L["t"]] = 0.0                             # as run() sets it: chunk-local time
    sp = np.repeat(S.setpoint(twins, S._fixed_command(sc))[:, None], nb, axis=1)
    sp[:, 2] *= 1.1
    Sa, la = r.run(S0, sp, 200)
    Sd, ld = r.fn(200)(S0, sp)
    assert Sa.shape == (r.L.size, nb) and la.shape == (r.loop.size1_out(1), 20 * nb)
    assert np.array_equal(Sa, Sd.full()) and np.array_equal(la, ld.full())
    assert not np.array_equal(la[:, :20], la[:, 20:40])
