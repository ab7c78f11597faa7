"""Benchmark: a Monte-Carlo campaign of ``ball`` runs under +-20 % on M and I0 and +-50 % on
c (the plant only; the controllers keep the nominal model), on a local Dask cluster, and
the per-run throughput a campaign multiplies.

Reports, from one process:

* throughput: the nominal ``ball`` run (median of BENCH_REPS in-process runs, simulated
  part and whole call; goal <= 0.4 s), and ``circle-ct`` (8 x 30 s batched) against a
  hand-written C loop of the same closed loop (RK4, one step per 1 ms, zero-order hold;
  compiled here with gcc -O2 and run beside it; goal: ratio <= 2), with their final states;
* the campaign: wall time and runs per second with 2 workers; the same campaign with 1
  worker (scaling 1 -> 2 = per-run wall_1 / per-run wall_2; goal >= 1.7); the cost per
  run (2 x wall / runs, cluster start-up included) against the single ``ball`` run (goal:
  within 1.2x); the success rate found.

The run count is BENCH_SWEEP_RUNS (default 1000; the 1-worker campaign uses a fifth of it,
at least 20); BENCH_SWEEP_RUNS=0 measures the throughput only.  Writes
bench/results/sweep.json.

On a shared machine the load moves between the 2-worker and the 1-worker campaign, so
BENCH_SWEEP_ROUNDS=R (with BENCH_SWEEP_RUNS=0, say) also measures scaling and cost per run
interleaved: a 1-worker and a 2-worker cluster kept up side by side, R rounds of [single
runs, BENCH_SWEEP_CHUNKS (6) chunks on 1 worker, twice that on 2], start-up excluded,
with wall and CPU seconds (the workers' process time, Dask's own work included);
written to bench/results/sweep_interleaved.json.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "bench" / "results" / "sweep.json"
INTERLEAVED = ROOT / "bench" / "results" / "sweep_interleaved.json"
CHUNK_RUNS = 8            # pyruntime.sweep.CHUNK (runs per Dask task)
SPEC = """base = "ball"
runs = {runs}
seed = 2026
controller = "float"
[vary]
"robot.M" = {{factor_uniform = [0.8, 1.2]}}
"robot.I0" = {{factor_uniform = [0.8, 1.2]}}
"robot.c" = {{factor_uniform = [0.5, 1.5]}}
"""


C_LOOP = r"""
/* circle-ct by hand: the computed-torque law (eqs. 15-16, caster pivot) at the motion
 * rate, held (ZOH) over one classic RK4 step of the ideal-torque plant (eq. 13, d = 0)
 * with the wheel angles (eq. 12); x[k] every log_every-th period is kept, as pyruntime logs. */
#include <math.h>
typedef struct { double M, I0, r, l, l3, Iw, c, kp0, kp1, kd0, kd1, dt; } P;

static void plant(const P *p, const double *x, const double *tau, double *d)
{
    double m11 = (p->M * p->r * p->r + 2 * p->Iw) / (p->M * p->r);
    double m22 = (p->I0 * p->r * p->r + 2 * p->Iw * p->l * p->l) / (p->I0 * p->r);
    double c11 = 2 * p->c / (p->M * p->r), c22 = 2 * p->c * p->l * p->l / (p->I0 * p->r);
    d[0] = -x[3] * sin(x[2]);
    d[1] = x[3] * cos(x[2]);
    d[2] = x[4];
    d[3] = ((tau[0] + tau[1]) / p->M - c11 * x[3]) / m11;
    d[4] = (p->l * (tau[0] - tau[1]) / p->I0 - c22 * x[4]) / m22;
    d[5] = (x[3] + p->l * x[4]) / p->r;
    d[6] = (x[3] - p->l * x[4]) / p->r;
}

static void law(const P *p, const double *x, const double *pd, double *tau)
{
    double m11 = (p->M * p->r * p->r + 2 * p->Iw) / (p->M * p->r);
    double m22 = (p->I0 * p->r * p->r + 2 * p->Iw * p->l * p->l) / (p->I0 * p->r);
    double c11 = 2 * p->c / (p->M * p->r), c22 = 2 * p->c * p->l * p->l / (p->I0 * p->r);
    double s = sin(x[2]), co = cos(x[2]), e1 = x[3], e2 = x[4], l3 = p->l3;
    double px = x[0] + l3 * s, py = x[1] - l3 * co;
    double vx = -e1 * s + l3 * e2 * co, vy = e1 * co + l3 * e2 * s;
    double wx = -(-e2 * co * e1 - l3 * e2 * s * e2) + p->kp0 * (pd[0] - px) - p->kd0 * vx;
    double wy = -(-e2 * s * e1 + l3 * e2 * co * e2) + p->kp1 * (pd[1] - py) - p->kd1 * vy;
    double v1 = -s * wx + co * wy, v2 = (co * wx + s * wy) / l3;
    double a1 = m11 * v1 + c11 * e1, a2 = m22 * v2 + c22 * e2;
    tau[0] = (p->M * a1 + p->I0 * a2 / p->l) / 2;
    tau[1] = (p->M * a1 - p->I0 * a2 / p->l) / 2;
}

void circle(const P *p, int nb, const double *x0, const double *pd, long n, int log_every,
            double *xf, double *log)
{
    for (int j = 0; j < nb; j++) {
        double x[7] = {x0[5 * j], x0[5 * j + 1], x0[5 * j + 2], x0[5 * j + 3], x0[5 * j + 4], 0, 0};
        double tau[2], k1[7], k2[7], k3[7], k4[7], y[7], h = p->dt;
        for (long k = 0; k < n; k++) {
            law(p, x, pd, tau);
            plant(p, x, tau, k1);
            for (int i = 0; i < 7; i++) y[i] = x[i] + h / 2 * k1[i];
            plant(p, y, tau, k2);
            for (int i = 0; i < 7; i++) y[i] = x[i] + h / 2 * k2[i];
            plant(p, y, tau, k3);
            for (int i = 0; i < 7; i++) y[i] = x[i] + h * k3[i];
            plant(p, y, tau, k4);
            for (int i = 0; i < 7; i++) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
            if ((k + 1) % log_every == 0)
                for (int i = 0; i < 5; i++) log[((long)j * (n / log_every) + k / log_every) * 5 + i] = x[i];
        }
        for (int i = 0; i < 7; i++) xf[7 * j + i] = x[i];
    }
}
"""


def c_loop(robot, folder):
    """The hand-written C loop, compiled with the flags pyruntime's JIT uses (gcc -O2)."""
    import ctypes
    import shutil
    import subprocess
    src = Path(folder) / "circle.c"
    so = Path(folder) / "circle.so"
    src.write_text(C_LOOP)
    cc = shutil.which("gcc") or shutil.which("cc")
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(so), str(src), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    dbl = ctypes.POINTER(ctypes.c_double)

    class P(ctypes.Structure):
        _fields_ = [(k, ctypes.c_double) for k in
                    ("M", "I0", "r", "l", "l3", "Iw", "c", "kp0", "kp1", "kd0", "kd1", "dt")]
    p = robot.robot
    Kp, Kd = robot.gains["computed_torque"]["Kp"], robot.gains["computed_torque"]["Kd"]
    par = P(p["M"], p["I0"], p["r"], p["l"], p["l3"], p["Iw"], p["c"], Kp[0], Kp[1], Kd[0], Kd[1],
            1.0 / robot.rates["motion_hz"])
    lib.circle.argtypes = [ctypes.POINTER(P), ctypes.c_int, dbl, dbl, ctypes.c_long, ctypes.c_int, dbl, dbl]
    lib.circle.restype = None

    def run(x0s, target, duration, log_every=10):
        x0 = np.ascontiguousarray(np.array(x0s, float).ravel())
        pd = np.array(target[0:2], float)
        n = int(round(duration * robot.rates["motion_hz"]))
        nb = len(x0s)
        xf = np.zeros(nb * 7)
        log = np.zeros(nb * (n // log_every) * 5)
        t0 = time.perf_counter()
        lib.circle(ctypes.byref(par), nb, x0.ctypes.data_as(dbl), pd.ctypes.data_as(dbl), n,
                   log_every, xf.ctypes.data_as(dbl), log.ctypes.data_as(dbl))
        return time.perf_counter() - t0, xf.reshape(nb, 7)
    return run


def throughput(robot, twins, reps: int) -> dict:
    """The nominal ball run, and circle-ct against the hand-written C loop, interleaved."""
    from pyruntime import scenarios as S
    ball, ball_sim, cas, cl = [], [], [], []
    sc_b, sc_c = S.named("ball", robot), S.named("circle-ct", robot)
    res_b = S.run(sc_b, twins, "float", progress=False)        # compiles (or loads) the loop
    S.run(sc_c, twins, "float", progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        run_c = c_loop(robot, tmp)
        for _ in range(reps):
            t0 = time.perf_counter()
            res_b = S.run(sc_b, twins, "float", progress=False)
            ball.append(time.perf_counter() - t0)
            ball_sim.append(res_b.wall_s_sim)
            res_c = S.run(sc_c, twins, "float", progress=False)
            cas.append(res_c.wall_s_sim)
            t, xf = run_c(sc_c.x0, sc_c.target, sc_c.duration)
            cl.append(t)
    fs = np.array([r["final_state"] for r in res_c.runs])
    diff = np.abs(fs - xf[:, 0:5]).max(axis=1)
    m = statistics.median
    return {
        "ball_s_median": round(m(ball), 4), "ball_sim_s_median": round(m(ball_sim), 4),
        "ball_s": [round(v, 4) for v in ball], "ball_goal_s": 0.4,
        "ball_in_goal": res_b.runs[0]["ball_in_goal"], "ball_t_goal": res_b.runs[0]["t_goal"],
        "circle_ct_s_median": round(m(cas), 4), "circle_ct_s": [round(v, 4) for v in cas],
        "c_loop_s_median": round(m(cl), 4), "c_loop_s": [round(v, 4) for v in cl],
        "circle_ct_vs_c_loop": round(m(cas) / m(cl), 3), "circle_ct_vs_c_loop_goal": 2.0,
        "circle_ct_vs_c_loop_final_state_diff": [float(f"{v:.3g}") for v in diff],
    }


def interleaved(robot, twins, robot_path: str, rounds: int, chunks: int) -> dict:
    """Scaling and cost per run with the machine's load shared fairly: a 1-worker and a
    2-worker LocalCluster kept up side by side (each warmed by one chunk per worker: the
    loop loaded, imports done), then rounds of [single in-process ball runs, `chunks`
    chunks on 1 worker, 2 x `chunks` on 2 workers]; start-up excluded; medians over rounds."""
    from dask.distributed import Client, LocalCluster
    from pyruntime import scenarios as S
    from pyruntime import sweep as W
    env = {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "WMR_SIL_THREADS")}
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "spec.toml"
        p.write_text(SPEC.format(runs=CHUNK_RUNS * (1 + 3 * chunks) * rounds + 16))
        spec = W.load_spec(p)
        clusters = {w: LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                    dashboard_address=None, env=env, silence_logs=40) for w in (1, 2)}
        clients = {w: Client(c) for w, c in clusters.items()}
        try:
            nxt = iter(range(spec.chunks()))
            for w, cl in clients.items():     # warm-up, not timed
                cl.gather([cl.submit(W.run_chunk, spec, next(nxt), robot_path, None, pure=False)
                           for _ in range(w)])
            per = {"single_s": [], "worker1_s_per_run": [], "worker2_s_per_run": [],
                   "single_cpu_s": [], "worker1_cpu_s_per_run": [], "worker2_cpu_s_per_run": []}
            sc = S.named("ball", robot)
            for _ in range(rounds):
                one, cpu = [], []
                for _ in range(3):
                    t0, c0 = time.perf_counter(), time.process_time()
                    S.run(sc, twins, "float", progress=False)
                    one.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                per["single_s"].append(statistics.median(one))
                per["single_cpu_s"].append(statistics.median(cpu))
                for w in (1, 2):
                    ks = [next(nxt) for _ in range(w * chunks)]
                    c0 = clients[w].run(time.process_time)
                    t0 = time.perf_counter()
                    rows = clients[w].gather([clients[w].submit(W.run_chunk, spec, k, robot_path, None,
                                                                pure=False) for k in ks])
                    wall = time.perf_counter() - t0
                    c1 = clients[w].run(time.process_time)
                    n = sum(len(r) for r in rows)
                    per[f"worker{w}_s_per_run"].append(wall / n)
                    per[f"worker{w}_cpu_s_per_run"].append(sum(c1[a] - c0[a] for a in c1) / n)
        finally:
            for c in clients.values():
                c.close()
            for c in clusters.values():
                c.close()
    sc1, sc2, one = per["worker1_s_per_run"], per["worker2_s_per_run"], per["single_s"]
    m = statistics.median
    return {
        "rounds": rounds, "runs_per_round_1_worker": chunks * CHUNK_RUNS,
        "runs_per_round_2_workers": 2 * chunks * CHUNK_RUNS,
        **{k: [round(v, 4) for v in vs] for k, vs in per.items()},
        "scaling_1_to_2_per_round": [round(a / b, 3) for a, b in zip(sc1, sc2)],
        "scaling_1_to_2_median": round(m([a / b for a, b in zip(sc1, sc2)]), 3),
        "cost_ratio_2_workers_vs_single_per_round": [round(2 * b / o, 3) for b, o in zip(sc2, one)],
        "cost_ratio_2_workers_vs_single_median": round(m([2 * b / o for b, o in zip(sc2, one)]), 3),
        "cost_ratio_1_worker_vs_single_median": round(m([a / o for a, o in zip(sc1, one)]), 3),
        "cpu_cost_ratio_2_workers_vs_single_median": round(m([b / o for b, o in zip(
            per["worker2_cpu_s_per_run"], per["single_cpu_s"])]), 3),
        "cpu_per_run_1_vs_2_workers_median": round(m([a / b for a, b in zip(
            per["worker1_cpu_s_per_run"], per["worker2_cpu_s_per_run"])]), 3),
        "load_average": os.getloadavg(),
    }


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT))
    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime import sweep as W
    from pyruntime.twins import load_twins
    runs = int(os.environ.get("BENCH_SWEEP_RUNS", "1000"))
    runs1 = max(20, runs // 5)
    reps = int(os.environ.get("BENCH_REPS", "5"))
    robot_path = str(ROOT / "robots" / "paper.toml")
    robot = load_robot(robot_path)
    twins = load_twins(robot)
    thr = throughput(robot, twins, reps)
    print(json.dumps(thr, indent=2), flush=True)
    res = {"throughput": thr, "load_average_before": os.getloadavg()}
    rounds = int(os.environ.get("BENCH_SWEEP_ROUNDS", "0"))
    if rounds > 0:      # separate file: the campaign figures of sweep.json stay as measured
        inter = interleaved(robot, twins, robot_path, rounds, int(os.environ.get("BENCH_SWEEP_CHUNKS", "6")))
        inter["throughput"] = thr
        INTERLEAVED.write_text(json.dumps(inter, indent=2) + "\n")
        print(json.dumps(inter, indent=2))
    if runs <= 0:
        return 0 if rounds > 0 else _write(res)
    single = thr["ball_s"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        out = {}
        for workers, n in ((2, runs), (1, runs1)):
            p = tmp / f"spec{workers}.toml"
            p.write_text(SPEC.format(runs=n))
            spec = W.load_spec(p)
            t0 = time.perf_counter()
            summary = W.campaign(spec, tmp / f"out{workers}", robot_path, workers=workers,
                                 progress=sys.stderr.isatty() or bool(os.environ.get("BENCH_PROGRESS")))
            out[workers] = (time.perf_counter() - t0, n, summary)
    (w2, n2, s2), (w1, n1, _) = out[2], out[1]
    per_run_2 = w2 / n2 * 2            # worker-seconds per run
    res.update({
        "runs": n2, "workers": 2, "wall_s": round(w2, 3), "runs_per_s": round(n2 / w2, 3),
        "runs_1_worker": n1, "wall_s_1_worker": round(w1, 3),
        "scaling_1_to_2": round((w1 / n1) / (w2 / n2), 3), "scaling_goal": 1.7,
        "single_sim_s_median": round(statistics.median(single), 4),
        "cost_per_run_worker_s": round(per_run_2, 4),
        "cost_ratio_vs_single_sim": round(per_run_2 / statistics.median(single), 3),
        "cost_ratio_goal": 1.2,
        "success_rate": s2["success_rate"], "success_rate_wilson95": s2["success_rate_wilson95"],
        "t_goal_quantiles_s": s2.get("t_goal_quantiles_s"),
        "load_average": os.getloadavg(),
        "note": "cluster start-up included in wall_s; cost per run = 2 x wall / runs",
    })
    return _write(res)


def _write(res: dict) -> int:
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
