"""Benchmark: SIL speed, ``circle-ct`` 8 starts x 30 s with the fixed-point C laws at the
robot's rates (motion loop 1 kHz, current loop 10 kHz: ``--plant motor``, encoder feedback).

The whole closed loop is one C call per run (pyruntime/sil/sil_loop.c + the CasADi C of the
motor plant step + generated/<robot>/c/wmr_control.c + the host firmware, one gcc library):
with the motor plant and encoders the firmware runs it, per current period encoder counters
and ADC counts -> one tick of the motion controller and both axis controllers (axis-link
frames between them) -> duty -> RK4 step of the plant; the ideal plant calls the laws
directly.  Baseline, same run: the
float batch of pyruntime (the same scenario through CasADi mapaccum/map, gcc-compiled,
laws = float twins).  Library build time is excluded from both (reported separately).
Medians over BENCH_REPS runs (default 5).  Also records the ``ball`` SIL deviation.
Writes bench/results/sil.json.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "bench" / "results" / "sil.json"
TARGET_S = 1.0


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT))
    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.board import load_board
    from pyruntime.sil.controller import CController
    from pyruntime.sil.runner import sil_threads
    from pyruntime.twins import load_twins
    robot = load_robot(ROOT / "robots" / "paper.toml")
    twins = load_twins(robot, os.environ.get("WMR_GENERATED"))
    reps = int(os.environ.get("BENCH_REPS", "5"))
    sc = replace(S.named("circle-ct", robot), plant="motor", feedback="encoders")
    board = load_board()
    ctl = CController(twins, board)
    t0 = time.perf_counter()
    ctl.library("motor")
    build_s = time.perf_counter() - t0
    t_c, t_f, res_c, res_f = [], [], None, None
    for _ in range(reps):
        res_c = S.run_one(sc, twins, ctl, progress=False)
        t_c.append(res_c.wall_s_sim)
        res_f = S.run_one(sc, twins, "float", progress=False)
        t_f.append(res_f.wall_s_sim)
    # the C loop alone, one thread: CPU seconds (less sensitive to a loaded machine)
    import numpy as np
    from pyruntime.plant import build_plant
    plant = build_plant(twins, "motor")
    sp = np.repeat(S.setpoint(twins, S._fixed_command(sc))[:, None], len(sc.x0), axis=1)
    n_total = round(sc.duration * robot.rates["motion_hz"])
    cpu_1, wall_1 = [], []
    for _ in range(reps):
        runner = ctl.motion_runner(plant, sc.feedback, board, batch=len(sc.x0), log_every=10)
        runner.threads = 1
        S0 = np.stack([twins.layouts.pack_state(runner.L, plant.x0(x0)) for x0 in sc.x0], axis=1)
        w0, p0 = time.perf_counter(), time.process_time()
        runner.run(S0, sp, n_total)
        wall_1.append(time.perf_counter() - w0)
        cpu_1.append(time.process_time() - p0)
        runner.close()
    ideal = replace(sc, plant="ideal")
    t_ci = [S.run_one(ideal, twins, ctl, progress=False).wall_s_sim for _ in range(reps)]
    med_c, med_f, med_ci = statistics.median(t_c), statistics.median(t_f), statistics.median(t_ci)
    end_dev = [float(sum((a - b) ** 2 for a, b in zip(rc["final_output_point"], rf["final_output_point"])) ** 0.5)
               for rc, rf in zip(res_c.runs, res_f.runs)]
    ball = S.run_with_reference(S.named("ball", robot), twins, progress=False, board=board)
    brun = ball.runs[0]
    n_motion = len(sc.x0) * round(sc.duration * robot.rates["motion_hz"])
    out = {
        "benchmark": (f"SIL circle-ct {len(sc.x0)} x {sc.duration:g} s, fixed-point C laws: motion "
                      f"{robot.rates['motion_hz']:g} Hz, current loop {robot.rates['current_hz']:g} Hz "
                      "(motor plant, encoder + ADC quantisation), whole loop in C"),
        "sil_s_median": med_c, "sil_s": t_c,
        "float_batch_s_median": med_f, "float_batch_s": t_f,
        "ratio_float_over_sil": med_f / med_c,
        "sil_threads": sil_threads(),
        "sil_1thread_wall_s_median": statistics.median(wall_1), "sil_1thread_wall_s": wall_1,
        "sil_1thread_cpu_s_median": statistics.median(cpu_1), "sil_1thread_cpu_s": cpu_1,
        "sil_ideal_plant_s_median": med_ci, "sil_ideal_plant_s": t_ci,
        "sil_library_build_s": build_s,
        "motion_periods": n_motion,
        "current_periods": n_motion * round(robot.rates["current_hz"] / robot.rates["motion_hz"]),
        "target_s": TARGET_S, "target_met": med_c < TARGET_S,
        "end_output_point_c_vs_float_m": end_dev,
        "ball": {"ball_in_goal_c": brun["ball_in_goal"], "t_goal_c": brun["t_goal"],
                 "ball_in_goal_float": brun["float"]["ball_in_goal"],
                 "t_goal_float": brun["float"]["t_goal"],
                 "max_path_deviation_m": brun["max_path_deviation_m"],
                 "max_sync_deviation_m": brun["max_sync_deviation_m"],
                 "path_bound_m": brun["path_bound_m"],
                 "sil_s": ball.wall_s_sim, "float_s": ball.wall_s_float},
        "cpu_count": os.cpu_count(), "loadavg_1min": os.getloadavg()[0],
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(out, indent=2) + "\n")
    print(f"SIL circle-ct 8 x 30 s at 1 kHz / 10 kHz: {med_c:.3f} s (target < {TARGET_S:g} s), "
          f"float batch {med_f:.3f} s, ratio {med_f / med_c:.2f}; 1 thread {statistics.median(wall_1):.3f} s "
          f"wall, {statistics.median(cpu_1):.3f} s CPU; ideal plant {med_ci:.3f} s; "
          f"ball: deviation {brun['max_path_deviation_m']:.4f} m <= {brun['path_bound_m']} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
