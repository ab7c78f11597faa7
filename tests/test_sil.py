"""SIL (--controller c): the generated fixed-point C in closed loop with the float plant.

The bound (pyruntime/sil_bounds.py, pyruntime/README.md "SIL"):

    path bound = 2 ||g||_1 |d| + n_periods |e_q|

* eps, the per-wheel torque perturbation: manifest max_abs_error of tau (computed torque
  0.0482 N m, the larger law) + N Kt (half an ADC step 1/(2 x 51.2) A + torque_to_current's
  1.3e-4 A + half an i_meas LSB) = 0.0561 N m with the motor plant;
* |d| <= max over [-eps, eps]^2 of |(J dtau)_1, l3 (J dtau)_2| = 0.0998 m/s^2, J =
  d eta_dot / d tau of the generated dynamics: the output point's acceleration error;
* ||g||_1 = 1/Kp = 1 s^2: L-inf gain of e'' + Kd e' + Kp e = d (critically damped);
* x2: the axle point follows the output point at l3 (heading tilt <= p / l3);
* odometry C vs float: <= max_abs_error(q_next) per motion period, accumulated (encoders).

With the firmware in the loop (motor plant, encoder feedback: the host firmware's motion
controller and two axis controllers over the axis link) the output point's error also
takes the responses, on the float trace, to the axis link's 2 motion periods of delay, to
the speed window's extra lag ((W - 1) / 2 periods) and to the Q16 set-points.

Paper robot, ball (40 s, motor, encoders): 0.275 m without the firmware terms, 0.314 m
with them.  It holds while the float run stays in
the fixed-point ranges and both runs take the same stage decisions (checked below); the
circle starts are outside the ranges (float tau up to 18 N m, speed 3.7 m/s), so for them
the tests bound the end state (end_bounds) and not the path.

Everything is built into tmp_path; skipped only if gcc is missing.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pyruntime import scenarios as S
from pyruntime import sil_bounds as B
from pyruntime.board import load_board
from pyruntime.layout import CT_CASTER
from pyruntime.sil.controller import CController

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "robots" / "paper.toml"

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="SIL needs gcc (or cc) to build the fixed-point C")


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("sil_build")


@pytest.fixture(scope="module")
def ctl(twins, build_dir):
    return CController(twins, load_board(), build_dir=build_dir)


@pytest.fixture(scope="module")
def lib(ctl):
    return ctl.library("ideal")


def _sil(name, robot, twins, build_dir):
    return S.run_with_reference(S.named(name, robot), twins, progress=False, build_dir=build_dir)


@pytest.fixture(scope="module")
def ball(robot, twins, build_dir):
    return _sil("ball", robot, twins, build_dir)


# ------------------------------------------------------------------ closed loop
def test_ball_scores_under_c_and_float(ball):
    run = ball.runs[0]
    assert run["ball_in_goal"] and run["t_goal"] is not None, run["stages"]
    assert run["float"]["ball_in_goal"]
    assert ball.controller == "c" and ball.summary()["controller"] == "c"


def _g_abs(Kp, Kd, t):
    r = np.roots([1.0, Kd, Kp])
    if abs(r[0] - r[1]) < 1e-9:                      # double pole: g = t e^{p t}
        return np.abs(t * np.exp(r[0].real * t))
    return np.abs(((np.exp(r[0] * t) - np.exp(r[1] * t)) / (r[0] - r[1])).real)


def _independent_firmware_terms(twins, board, J, trace) -> float:
    """The firmware terms of the bound, recomputed: the float trace's torque 2 ms earlier
    minus now, and its speed (W - 1)/2 ms earlier minus now, as output-point accelerations
    (J; Kd_max x (|d eta1| + l3 |d eta2|)), each convolved with the pointwise largest |g|
    (Riemann sum on the log's step), plus ||g||_1 (Kp + Kd + 1) 2^-17 of the Q16 set-points."""
    rb = twins.robot
    T = 1.0 / rb.rates["motion_hz"]
    l3 = rb.robot["l3"]
    Kp, Kd = rb.gains["computed_torque"]["Kp"], rb.gains["computed_torque"]["Kd"]
    t = np.asarray(trace["t"])
    h = t[1] - t[0]
    tg = np.arange(len(t)) * h
    g = np.maximum.reduce([_g_abs(p, v, tg) for p, v in zip(Kp, Kd)])

    def late(v, lag):
        return np.array([np.interp(t - lag, t, v[:, k]) - v[:, k] for k in range(v.shape[1])]).T

    a = late(np.asarray(trace["tau"]), 2 * T) @ J.T
    a1 = np.hypot(a[:, 0], l3 * a[:, 1])
    de = late(np.asarray(trace["x"])[:, 3:5], (board.velocity_window - 1) * T / 2)
    a2 = max(Kd) * (np.abs(de[:, 0]) + l3 * np.abs(de[:, 1]))
    resp = sum(np.max(np.convolve(ak, g)[:len(t)]) * h for ak in (a1, a2))
    return float(resp + (max(Kp) + max(Kd) + 1) * 2.0 ** -17 / max(Kp))


def _independent_path_bound(twins, manifest_json: dict, board, duration: float,
                            float_trace=None) -> float:
    """The README's path bound recomputed without pyruntime.sil_bounds: the manifest as
    JSON, J by a central difference of the dynamics twin (affine in tau: exact to
    rounding), ||g||_1 by integrating |impulse response| of 1/(s^2 + Kd s + Kp) from its
    closed form (trapezoid, step 1e-4 s over 60 s: error < 1e-8 relative)."""
    rb = twins.robot
    fn = {f["name"]: f for f in manifest_json["functions"]}

    def err(func, out):
        return next(o["max_abs_error"] for o in fn[func]["outputs"] if o["name"] == out)

    lsb_meas = max(2.0 ** -fb for fb in next(a["frac_bits"] for a in fn["current_loop"]["inputs"]
                                             if a["name"] == "i_meas"))
    current = rb.motor["N"] * rb.motor["Kt"] * (0.5 / board.adc_counts_per_amp
                                                + max(err("torque_to_current", "i_ref")) + lsb_meas / 2)
    eps = max(max(err(law, "tau")) for law in ("lyapunov", "computed_torque")) + current
    x0 = np.zeros(5)
    J = np.zeros((2, 2))
    for k in range(2):
        h = np.zeros(2)
        h[k] = 1e-3
        J[:, k] = (np.asarray(twins.dynamics(x0, h)).ravel()[3:5]
                   - np.asarray(twins.dynamics(x0, -h)).ravel()[3:5]) / 2e-3
    l3 = rb.robot["l3"]
    d = max(math.hypot(*(J @ np.array([s0, s1]) * [1.0, l3]))
            for s0 in (-eps, eps) for s1 in (-eps, eps))
    t = np.arange(0.0, 60.0, 1e-4)
    g1 = 0.0
    for Kp, Kd in zip(rb.gains["computed_torque"]["Kp"], rb.gains["computed_torque"]["Kd"]):
        r = np.roots([1.0, Kd, Kp])
        if abs(r[0] - r[1]) < 1e-9:                      # double pole: g = t e^{p t}
            g = t * np.exp(r[0].real * t)
        else:
            g = ((np.exp(r[0] * t) - np.exp(r[1] * t)) / (r[0] - r[1])).real
        g1 = max(g1, float(np.trapezoid(np.abs(g), t)))
    e_q = err("odometry", "q_next")
    n = round(duration * rb.rates["motion_hz"])
    fw = 0.0 if float_trace is None else _independent_firmware_terms(twins, board, J, float_trace)
    return 2 * (g1 * d + fw) + n * math.hypot(e_q[0], e_q[1])


def test_ball_path_deviation_under_an_independently_computed_bound(ball, twins, ctl):
    run = ball.runs[0]
    sc = ball.scenario
    from conftest import GENERATED
    float_tr = S.run_one(sc, twins, "float", progress=False).traces[0]
    assert ball.sil["firmware_in_loop"] is True
    want = _independent_path_bound(twins, json.loads((GENERATED / "c" / "manifest.json").read_text()),
                                   ctl.board, sc.duration, float_tr)
    # the firmware's delays and speed window widen the bound
    no_fw = _independent_path_bound(twins, json.loads((GENERATED / "c" / "manifest.json").read_text()),
                                    ctl.board, sc.duration)
    assert no_fw < want
    # the conditions of the bound: float inside the fixed-point ranges, same decisions
    assert run["float_within_fixed_point_ranges"]
    assert [e["stage"] for e in run["stages"]] == [e["stage"] for e in run["float"]["stages"]]
    # JSON rounds to 1e-6 m; the recomputation agrees to < 1e-8 relative (see its docstring)
    assert run["path_bound_m"] == pytest.approx(want, abs=1e-6)
    assert 0 < run["max_path_deviation_m"] <= run["path_bound_m"], run
    summary = json.loads(json.dumps(ball.summary()))
    assert summary["runs"][0]["max_path_deviation_m"] == run["max_path_deviation_m"]


def test_l1_gain_is_the_worst_case_gain_of_the_error_dynamics():
    """||g||_1 is what a worst-case disturbance achieves: d(t) = sign g(T - t) drives
    e'' + Kd e' + Kp e = d to e(T) = ||g||_1 (up to the tail beyond T and the Euler step)."""
    for Kp, Kd in ((1.0, 2.0), (1.0, 0.5), (4.0, 1.0)):
        T, h = 40.0, 1e-3
        t = np.arange(0.0, T, h)
        r = np.roots([1.0, Kd, Kp])
        g = (t * np.exp(r[0].real * t) if abs(r[0] - r[1]) < 1e-9 else
             ((np.exp(r[0] * t) - np.exp(r[1] * t)) / (r[0] - r[1])).real)
        dist = np.sign(g[::-1])
        e, v = 0.0, 0.0
        for dk in dist:                      # semi-implicit Euler, O(h) error
            v += h * (dk - Kd * v - Kp * e)
            e += h * v
        assert e == pytest.approx(B.l1_gain(Kp, Kd), rel=5e-3), (Kp, Kd)


def test_bound_parts_from_their_sources(twins, ctl):
    """eps from the manifest and the ADC, |d| from J of the generated dynamics, 1/Kp."""
    man = ctl.manifest
    rb = twins.robot
    e_ct = max(B.max_abs_error(man, "computed_torque", "tau"))
    eps = B.torque_eps(man, ctl.board, "computed_torque", "motor", rb.motor)
    assert eps == pytest.approx(e_ct + rb.motor["N"] * rb.motor["Kt"] * (
        0.5 / 51.2 + max(B.max_abs_error(man, "torque_to_current", "i_ref")) + 0.5 * 2**-12))
    assert B.torque_eps(man, ctl.board, "computed_torque", "ideal", rb.motor) == e_ct
    J = B.accel_jacobian(twins)
    p = rb.robot
    # eta1_dot = (tau_R + tau_L) / (r (M + 2 Iw / r^2)) of eq. 13: J from the twin agrees
    assert J[0, 0] == pytest.approx(1 / (p["r"] * (p["M"] + 2 * p["Iw"] / p["r"] ** 2)), rel=1e-9)
    assert B.l1_gain(1.0, 2.0) == 1.0
    assert B.l1_gain(1.0, 0.5) > 1.0                  # oscillating loops amplify more


def test_circle_ct_ends_as_under_float(robot, twins, build_dir):
    res = _sil("circle-ct", robot, twins, build_dir)
    eb = res.sil["end_bounds"]
    assert len(res.runs) == 8
    for run in res.runs:
        pc, pf = np.array(run["final_output_point"]), np.array(run["float"]["final_output_point"])
        assert np.linalg.norm(pc - pf) <= eb["ct_output_point_m"], run
        assert np.all(np.abs(run["final_state"][3:5]) < 1e-2)      # at rest
        # the paper's 10 m starts leave the fixed-point ranges (saturated C vs unsaturated
        # twin): the path bound does not apply and the summary says so
        assert run["float_within_fixed_point_ranges"] is False and run["path_bound_m"] is None


def test_circle_lyapunov_ends_as_under_float(robot, twins, build_dir):
    res = _sil("circle-lyapunov", robot, twins, build_dir)
    eb = res.sil["end_bounds"]
    for run in res.runs:
        xc, xf = np.array(run["final_state"]), np.array(run["float"]["final_state"])
        x0 = np.array(run["x0"])
        assert abs(xc[1] - xf[1]) <= eb["lyapunov_forward_m"], run   # y -> 0 (forward at phi 0)
        assert abs(math.remainder(xc[2] - xf[2], 2 * math.pi)) <= eb["lyapunov_heading_rad"]
        # x is not controllable (section 4): it stays; a heading error over the run's travel
        assert abs(xc[0] - xf[0]) <= eb["lyapunov_heading_rad"] * abs(x0[1]) + 1e-9
        assert np.all(np.abs(xc[3:5]) < 1e-2)


def test_cli_controller_c_json_and_plot(tmp_path, python):
    env = dict(os.environ, WMR_SIL_BUILD=str(tmp_path / "build"))
    out, png = tmp_path / "s.json", tmp_path / "s.png"
    r = subprocess.run([python, "-m", "pyruntime", "sim", "--scenario", "step-ct", "--controller", "c",
                        "--json", str(out), "--plot", str(png), "--no-progress"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert d["controller"] == "c" and "max_path_deviation_m" in d["runs"][0]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "max path deviation" in r.stdout


# ------------------------------------------------------------------ the C pieces
@pytest.fixture(scope="module")
def programs(robot):
    from derive.fixedpoint import lower_robot
    return {p.name: p for p in lower_robot(robot)}


@pytest.mark.parametrize("name", ["lyapunov", "computed_torque", "odometry",
                                  "torque_to_current", "current_loop"])
def test_ctypes_wrappers_are_bit_exact(name, lib, programs):
    """The SIL library's wmr_* (through the ctypes wrappers) == derive's bit-exact model."""
    from derive.fixedpoint import model, vectors
    prog = programs[name]
    rng = np.random.default_rng(5)
    vecs = vectors.concat(vectors.random_inputs(prog, 40, rng),
                          vectors.out_of_range_inputs(prog, 10, rng))
    want = model.evaluate(prog, vecs, check=False)
    n = len(next(iter(vecs.values())))
    for i in range(n):
        got = lib.call(name, **{a.name: [int(v) for v in vecs[a.name][i]] for a in prog.inputs})
        for a in prog.outputs:
            assert got[a.name] == [int(v) for v in want[a.name][i]], (name, i)


def test_conversions_round_half_up_and_saturate_to_the_manifest(lib, ctl):
    f = ctl.manifest.fmt("computed_torque", "p_d_dot")[0]       # Q13 in [-2, 2]
    assert (f.lo, f.hi, f.frac) == (-16384, 16384, 13)
    for v, n in ((0.0, 0), (1.0, 8192), (0.5 / 8192, 1), (-0.5 / 8192, 0), (-1.5 / 8192, -1),
                 (2.5, 16384), (-7.0, -16384), (float("nan"), -16384)):
        assert lib.to_fix(v, f) == n == f.to_int(v), v
    g = ctl.manifest.fmt("torque_to_current", "tau")[0]         # Q12 in [-4, 4]
    assert lib.requant(-96, 5, g) == -96 * 2**7                 # Q5 -> Q12 exact
    assert lib.requant(200, 5, g) == 16384                      # saturates at 4 N m
    assert lib.requant(3, 13, ctl.manifest.fmt("computed_torque", "tau")[0]) == 0


def test_loop_calls_the_law_on_the_quantised_state(twins, ctl, lib):
    """One motion period (ideal plant, true-state feedback): the logged torque is exactly
    wmr_computed_torque of the state rounded into its formats."""
    from pyruntime.plant import build_plant
    plant = build_plant(twins, "ideal")
    runner = ctl.motion_runner(plant, "state", ctl.board)
    lay = twins.layouts
    x0 = [0.3, -0.2, 0.4, 0.5, -0.3]
    S0 = lay.pack_state(runner.L, plant.x0(x0))
    sp = lay.setpoint.pack(mode=CT_CASTER, p_d=[1.0, 1.0], p_d_dot=[0.1, 0.0])  # to (1, 1)
    _, log = runner.run(S0, sp, 1)
    man = ctl.manifest

    def fx(arg, vals):
        return [f.to_int(v) for f, v in zip(man.fmt("computed_torque", arg), vals)]

    rb = twins.robot
    tau = lib.call("computed_torque", x=fx("x", x0), p_d=fx("p_d", [1.0, 1.0]),
                   p_d_dot=fx("p_d_dot", [0.1, 0.0]), p_d_ddot=fx("p_d_ddot", [0, 0]),
                   Kp=fx("Kp", rb.gains["computed_torque"]["Kp"]),
                   Kd=fx("Kd", rb.gains["computed_torque"]["Kd"]))["tau"]
    frac = man.fmt("computed_torque", "tau")[0].frac
    assert list(lay.log.get(log, "tau")[:, 0]) == [t / 2**frac for t in tau]
    assert list(lay.log.get(log, "xhat")[:, 0]) == [
        f.to_real(n) for f, n in zip(man.fmt("computed_torque", "x"), fx("x", x0))]
    runner.close()


def test_c_layout_header_matches_the_python_layouts(ctl, lib, twins):
    """The rendered sil_layout.h and the library agree with pyruntime/layout.py (the
    library checks the sizes at load; this checks the rendered names and sizes)."""
    from pyruntime.sil.build import render_header
    h = render_header(ctl.manifest, twins.layouts)
    for P in (twins.layouts.setpoint, twins.layouts.log, twins.layouts.view):
        assert f"#define SIL_{P.name.upper()}_SIZE {P.size}\n" in h
        for name, n in P.fields:
            assert f"    double {name}[{n}];\n" in h
    assert lib.lib.sil_log_size() == 8 * twins.layouts.log.size


def test_path_deviation_is_a_path_distance():
    t = np.linspace(0, 1, 1001)
    a = np.stack([t, 0 * t], axis=1)
    assert B.path_deviation(a, a[::-1]) == 0.0                   # same path, other timing
    assert B.sync_deviation(a, a[::-1]) == pytest.approx(1.0)
    assert B.path_deviation(a, a + [0, 0.1]) == pytest.approx(0.1)


@pytest.mark.parametrize("name", ["step-ct", "step-lyapunov"])
def test_step_responses_in_range_stay_under_the_bound(name, robot, twins, build_dir):
    """Figs. 5 and 7 stay inside the fixed-point ranges: the path bound applies."""
    res = _sil(name, robot, twins, build_dir)
    run = res.runs[0]
    assert run["float_within_fixed_point_ranges"]
    assert run["max_path_deviation_m"] <= run["path_bound_m"], run


@pytest.mark.parametrize("name", ["step-ct", "step-lyapunov"])
def test_step_responses_through_the_firmware_stay_under_the_bound(name, robot, twins, build_dir):
    """Figs. 5 and 7 on the robot's configuration (motor plant, encoders): the firmware runs
    them (SET_MODE 2 / 1 over the serial link, both axes over the axis link) and the path
    stays within the bound with the firmware's terms."""
    from dataclasses import replace
    sc = replace(S.named(name, robot), plant="motor", feedback="encoders")
    res = S.run_with_reference(sc, twins, progress=False, build_dir=build_dir)
    run = res.runs[0]
    assert res.sil["firmware_in_loop"] is True
    assert res.sil["path_bound"]["delay_bound_m"] > 0 and res.sil["path_bound"]["window_bound_m"] > 0
    assert run["float_within_fixed_point_ranges"]
    assert 0 < run["max_path_deviation_m"] <= run["path_bound_m"], run


def test_c_log_carries_the_odometry_and_current_loop_inputs(ball, ctl):
    """The C loop logs what it fed wmr_odometry and wmr_current_loop (by name, from the
    generated header): whole LSBs of their formats, inside their manifest ranges, live."""
    tr = ball.traces[0]
    man = ctl.manifest
    for key, func, arg in (("dtheta", "odometry", "dtheta"), ("i_meas_min", "current_loop", "i_meas"),
                           ("i_meas_max", "current_loop", "i_meas"),
                           ("i_ref", "torque_to_current", "i_ref")):
        v = tr[key][1:]
        for k, f in enumerate(man.fmt(func, arg)):
            n = v[:, k] * 2.0 ** f.frac
            assert np.array_equal(n, np.round(n)), key                 # whole LSBs
            assert n.min() >= f.lo and n.max() <= f.hi, key
        assert np.abs(v).max() > 0, key
    assert np.all(tr["i_meas_min"][1:] <= tr["i_meas_max"][1:])


# ------------------------------------------------------------------ firmware in the loop
def test_firmware_in_the_loop_link_is_clean_and_batches_run_in_threads(twins, ctl):
    """Motor plant + encoders: the host firmware runs the loop. Every command frame
    arrives (SET_POSE at boot, SET_MODE, one set-point per motion period), every axis reply
    to every request is taken (no timeouts, no stale or bad axis-link frames), no motion
    step is late; the robot goes towards its set-point; two runs in two threads (one
    firmware instance each) give exactly what they give in one thread."""
    from pyruntime.plant import build_plant
    plant = build_plant(twins, "motor")
    lay = twins.layouts
    starts = ([0.0, 0.0, 0.0, 0.0, 0.0], [0.2, -0.1, 0.5, 0.0, 0.0])
    sp = np.repeat(lay.setpoint.pack(mode=CT_CASTER, p_d=[0.6, 0.3], p_d_dot=[0.0, 0.0])[:, None], 2, axis=1)
    n = 3000
    logs, status = [], []
    for threads in (2, 1):
        runner = ctl.motion_runner(plant, "encoders", ctl.board, batch=2)
        runner.threads = threads
        S0 = np.stack([lay.pack_state(runner.L, plant.x0(x0)) for x0 in starts], axis=1)
        _, log = runner.run(S0, sp, n)
        logs.append(log)
        status.append(runner.firmware_status())
        runner.close()
    assert np.array_equal(logs[0], logs[1])
    assert status[0] == status[1]
    for st in status[0]:
        assert st["rx_frames"] == n + 2, st
        for k in ("rx_bad_header", "rx_bad_crc", "rx_truncated", "rx_bad_msg", "rx_overflow",
                  "motion_late", "motion_skipped", "link_timeouts", "axis_timeouts_r",
                  "axis_timeouts_l", "axis_stale", "axis_tx_dropped", "axis_rx_bad",
                  "axis_link_bad_r", "axis_link_bad_l"):
            assert st[k] == 0, (k, st)
    x = lay.log.get(logs[0], "x")            # (n_x, n) per run: columns run-major
    for j, x0 in enumerate(starts):          # e(t) = (1 + t) e^-t e(0) at Kp = 1, Kd = 2: 0.2 at 3 s
        pe = [np.asarray(ctl.output_point(xk)).ravel()[:2] - [0.6, 0.3] for xk in (x0, x[:, (j + 1) * n - 1])]
        assert np.linalg.norm(pe[1]) < 0.3 * np.linalg.norm(pe[0]), pe
    # without the firmware (true-state feedback) there is nothing to report
    runner = ctl.motion_runner(plant, "state", ctl.board)
    runner.run(lay.pack_state(runner.L, plant.x0(starts[0])), sp[:, 0], 10)
    assert runner.firmware_status() == [None]
    runner.close()


def test_firmware_in_the_loop_refuses_a_board_other_than_its_file(twins, build_dir):
    """The firmware's scales come from the board file (gen_config.py): a Board changed in
    memory would quantise the sensors one way and convert them another; refused in one line."""
    from dataclasses import replace
    from pyruntime.plant import build_plant
    from pyruntime.sil.build import SilError
    ctl2 = CController(twins, replace(load_board(), encoder_lines=5), build_dir=build_dir)
    with pytest.raises(SilError, match="differs from it"):
        ctl2.motion_runner(build_plant(twins, "motor"), "encoders")
    ctl2.motion_runner(build_plant(twins, "ideal"), "state").close()   # direct laws: fine


def test_front_point_through_the_firmware_set_mode_3(twins, ctl):
    """ct_front on the firmware path is SET_MODE 3: in closed loop the point l3 ahead of the
    axle goes to the set-point (the caster point does not: it ends 2 l3 away)."""
    from pyruntime.layout import CT_FRONT
    from pyruntime.plant import build_plant
    plant = build_plant(twins, "motor")
    lay = twins.layouts
    runner = ctl.motion_runner(plant, "encoders", ctl.board)
    x0, target = [0.0, 0.0, 0.0, 0.0, 0.0], np.array([0.6, 0.3])
    sp = lay.setpoint.pack(mode=CT_FRONT, p_d=list(target), p_d_dot=[0.0, 0.0])
    _, log = runner.run(lay.pack_state(runner.L, plant.x0(x0)), sp, 4000)
    assert runner.firmware_status()[0]["rx_bad_msg"] == 0       # mode 3 accepted
    runner.close()
    x = lay.log.get(log, "x")[:, -1]
    e0 = np.linalg.norm(np.asarray(ctl.output_point(x0, "front")).ravel()[:2] - target)
    e_front = np.linalg.norm(np.asarray(ctl.output_point(x, "front")).ravel()[:2] - target)
    e_caster = np.linalg.norm(np.asarray(ctl.output_point(x, "caster")).ravel()[:2] - target)
    assert e_front < 0.15 * e0                    # (1 + t) e^-t = 0.09 at 4 s (Kp 1, Kd 2)
    assert e_caster > 1.5 * twins.robot.robot["l3"]
