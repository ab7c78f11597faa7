"""Benchmark: a Monte-Carlo campaign of ``ball`` runs under +-20 % on M and I0 and +-50 % on
c (the plant only; the controllers keep the nominal model), on a local Dask cluster.

Reports, from one process: wall time and runs per second with 2 workers; the same campaign
with 1 worker (scaling 1 -> 2 = wall_1 / wall_2; goal >= 1.7); the cost per run against
single `sim`-style runs in this process (median of BENCH_REPS nominal ``ball`` runs,
in-process, imports excluded; goal: within 1.2x); the success rate found. The run count
is BENCH_SWEEP_RUNS (default 1000; the 1-worker campaign uses a fifth of it, at least 20).
Writes bench/results/sweep.json.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "bench" / "results" / "sweep.json"
SPEC = """base = "ball"
runs = {runs}
seed = 2026
controller = "float"
[vary]
"robot.M" = {{factor_uniform = [0.8, 1.2]}}
"robot.I0" = {{factor_uniform = [0.8, 1.2]}}
"robot.c" = {{factor_uniform = [0.5, 1.5]}}
"""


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
    single = []
    for _ in range(reps):
        t0 = time.perf_counter()
        S.run(S.named("ball", robot), twins, "float", progress=False)
        single.append(time.perf_counter() - t0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        out = {}
        for workers, n in ((2, runs), (1, runs1)):
            p = tmp / f"spec{workers}.toml"
            p.write_text(SPEC.format(runs=n))
            spec = W.load_spec(p)
            t0 = time.perf_counter()
            summary = W.campaign(spec, tmp / f"out{workers}", robot_path, workers=workers,
                                 progress=sys.stderr.isatty())
            out[workers] = (time.perf_counter() - t0, n, summary)
    (w2, n2, s2), (w1, n1, _) = out[2], out[1]
    per_run_2 = w2 / n2 * 2            # worker-seconds per run
    res = {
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
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
