"""Benchmark: ``circle-ct`` (fig. 9), 8 starts x 30 s, pyruntime vs scipy.

Same closed loop on both sides: the computed-torque law (eq. 15-16, caster output point,
gains from the robot file) evaluated at motion_hz with zero-order hold on the ideal-torque
rigid-body plant (eq. 13).  pyruntime runs the generated CasADi twins, batched with
``mapaccum`` over time and ``map`` over the 8 starts; the reference is a hand-written
numpy model integrated by ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-10, atol 1e-12)
over every hold period, the 8 runs stacked into one 40-state ODE (scipy's fastest way
to run them).  Final states must agree to 1e-6.  Writes bench/results/pyruntime.json.

One of the paper's eight starts, (0, -10) facing the origin, sits exactly on the unstable
equilibrium of the computed-torque zero dynamics (trailing output point, driving straight
at the target: alpha = 0 repels).  Rounding alone decides when it turns round, so its
final heading is not reproducible between any two integrators (even CasADi RK4 with 1 vs
8 sub-steps differ there by 9e-4, and by 1e-12 on the other runs).  Such runs are listed
under "ill_conditioned_runs"; for them only the output point (asymptotically stable) is
compared.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "bench" / "results" / "pyruntime.json"


def numpy_closed_loop(robot):
    """Hand-written reference: eq. 13 plant and eq. 15-16 law, vectorised over runs."""
    p = robot.robot
    M, I0, r, l, l3, Iw, c = (p[k] for k in ("M", "I0", "r", "l", "l3", "Iw", "c"))
    Kp = np.array(robot.gains["computed_torque"]["Kp"])[:, None]
    Kd = np.array(robot.gains["computed_torque"]["Kd"])[:, None]
    m11, m22 = (M * r**2 + 2 * Iw) / (M * r), (I0 * r**2 + 2 * Iw * l**2) / (I0 * r)
    c11, c22 = 2 * c / (M * r), 2 * c * l**2 / (I0 * r)

    def f(_t, z, tau):
        X = z.reshape(5, -1)
        phi, e1, e2 = X[2], X[3], X[4]
        d = np.empty_like(X)
        d[0] = -e1 * np.sin(phi)
        d[1] = e1 * np.cos(phi)
        d[2] = e2
        d[3] = ((tau[0] + tau[1]) / M - c11 * e1) / m11
        d[4] = (l * (tau[0] - tau[1]) / I0 - c22 * e2) / m22
        return d.ravel()

    def law(z, pd):
        X = z.reshape(5, -1)
        x, y, phi, e1, e2 = X
        s, co = np.sin(phi), np.cos(phi)
        p_ = np.vstack([x + l3 * s, y - l3 * co])
        pdot = np.vstack([-e1 * s + l3 * e2 * co, e1 * co + l3 * e2 * s])
        w = -np.vstack([-e2 * co * e1 - l3 * e2 * s * e2, -e2 * s * e1 + l3 * e2 * co * e2]) \
            + Kp * (pd[:, None] - p_) + Kd * (0 - pdot)
        # B''^-1 (eq. 15; the printed inverse has the wrong sign, det B'' = -l3)
        v1 = -s * w[0] + co * w[1]
        v2 = (co * w[0] + s * w[1]) / l3
        a1, a2 = m11 * v1 + c11 * e1, m22 * v2 + c22 * e2   # M' v + C' eta = B' tau
        return np.vstack([(M * a1 + I0 * a2 / l) / 2, (M * a1 - I0 * a2 / l) / 2])

    return f, law


def run_scipy(robot, x0s, duration, method="DOP853", rtol=1e-10, atol=1e-12):
    from scipy.integrate import solve_ivp
    f, law = numpy_closed_loop(robot)
    dt = 1.0 / robot.rates["motion_hz"]
    z = np.array(x0s, float).T.ravel()  # (5, nb) row-major
    pd = np.zeros(2)
    for _ in range(int(round(duration / dt))):
        tau = law(z, pd)
        z = solve_ivp(f, (0.0, dt), z, args=(tau,), method=method, rtol=rtol, atol=atol).y[:, -1]
    return z.reshape(5, -1).T


def _on_unstable_equilibrium(x0, target) -> bool:
    """At rest, heading exactly at the target: the trailing point's repelling alpha = 0."""
    h = np.array([-math.sin(x0[2]), math.cos(x0[2])])
    d = np.asarray(target[0:2]) - np.asarray(x0[0:2])
    return abs(h[0] * d[1] - h[1] * d[0]) < 1e-9 * np.linalg.norm(d) and h @ d > 0


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT))
    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.twins import load_twins
    robot = load_robot(ROOT / "robots" / "paper.toml")
    twins = load_twins(robot, os.environ.get("WMR_GENERATED"))
    sc = S.named("circle-ct", robot)
    reps = int(os.environ.get("BENCH_REPS", "5"))
    t_cas, res = [], None
    for _ in range(reps):
        res = S.run(sc, twins, progress=False)
        t_cas.append(res.wall_s_sim)
    cas_final = np.array([r["final_state"] for r in res.runs])
    t_sp, sp_final = [], None
    for _ in range(max(1, min(reps, int(os.environ.get("BENCH_SCIPY_REPS", "3"))))):
        t0 = time.perf_counter()
        sp_final = run_scipy(robot, sc.x0, sc.duration)
        t_sp.append(time.perf_counter() - t0)
    cas_pt = np.array([r["final_output_point"] for r in res.runs])
    l3 = robot.robot["l3"]
    sp_pt = np.stack([sp_final[:, 0] + l3 * np.sin(sp_final[:, 2]),
                      sp_final[:, 1] - l3 * np.cos(sp_final[:, 2])], axis=1)
    ill = [j for j, x0 in enumerate(sc.x0) if _on_unstable_equilibrium(x0, sc.target)]
    per_run = np.max(np.abs(cas_final - sp_final), axis=1)
    well = [j for j in range(len(sc.x0)) if j not in ill]
    err = float(max(np.max(per_run[well]), np.max(np.abs(cas_pt - sp_pt))))
    med_c, med_s = statistics.median(t_cas), statistics.median(t_sp)
    out = {"benchmark": "circle-ct 8 x 30 s, motion loop at %g Hz, ZOH, ideal torque"
                        % robot.rates["motion_hz"],
           "pyruntime_casadi_s_median": med_c, "pyruntime_casadi_s": t_cas,
           "scipy_solve_ivp_s_median": med_s, "scipy_solve_ivp_s": t_sp,
           "speedup_median": med_s / med_c, "max_abs_final_state_diff": err,
           "final_state_diff_per_run": per_run.tolist(), "ill_conditioned_runs": ill,
           "agree_1e-6": err < 1e-6, "target_speedup": 50.0}
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    tmp = RESULT.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=2) + "\n")
    os.replace(tmp, RESULT)
    print(f"circle-ct 8x30 s: pyruntime {med_c:.3f} s, scipy {med_s:.2f} s, "
          f"speedup {med_s / med_c:.1f}x, max |final state diff| {err:.2e} -> {RESULT}")
    return 0 if err < 1e-6 else 1


if __name__ == "__main__":
    sys.exit(main())
