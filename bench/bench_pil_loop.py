"""Benchmark: the closed-loop PIL (``--controller pil``), wall time against simulated time.

``ball`` (20 s simulated) under pil as ``sim`` runs it, the float reference included: the
motion image on gpsim with the plant side (the host axes as compiled C, the motor plant)
inside gpsim as a module (pyruntime/pil/modloop.py, docs/pil-loop.md). Goal: 0.5x real
time or better (20 s in at most 40 s). Then the stepping against the lock-step loop
(pyruntime/pil/loop.py: the plant side in this process, two or more gpsim stops a motion
period), on BENCH_PIL_S (default 0.5) simulated seconds of step-ct, the two run one after
the other for BENCH_PIL_ROUNDS rounds (default 3) in this process, so that the machine's
load weighs on both alike: medians and their ratio. Also the pipe's costs
(tools/pil/session.py) and the load average, since 2 cores are shared. Writes
bench/results/pil-loop.json. ``make bench B=pil-loop``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "bench" / "results" / "pil-loop.json"
GOAL = 2.0     # wall / simulated at 0.5x real time


def gpsim_alone(session, image, seconds: float = 2.0) -> float:
    """Wall seconds per simulated second of gpsim alone on the image (no module, no PC
    frames: the image idles between its ticks), stopped every 5 periods as the loop is:
    the floor the machine sets at the time (its CPU steal varies: 0-20 % seen)."""
    s = session.Session(image, {}, log=False)
    try:
        c = s.boot()
        t = time.perf_counter()
        for _ in range(int(seconds * 200)):
            c += 5 * 16000
            s.run_to(c)
        return (time.perf_counter() - t) / seconds
    finally:
        s.close()


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "tools" / "pil"))
    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.board import load_board
    from pyruntime.pil import run as P
    from pyruntime.twins import load_twins
    import session
    import statistics
    robot = load_robot(ROOT / "robots" / "paper.toml")
    twins, board = load_twins(robot, os.environ.get("WMR_GENERATED")), load_board()
    load0 = os.getloadavg()
    ball = S.named("ball", robot)
    ctl0 = P.PilController(twins, board)
    alone = [gpsim_alone(session, ctl0.image)]
    t = time.perf_counter()
    res = P.run(ball, twins, board, progress=False)
    ball_wall = time.perf_counter() - t
    alone.append(gpsim_alone(session, ctl0.image))
    br = res.runs[0]
    # the run ends soon after the ball is in (scenarios.py), well before the scenario's limit
    ball_s = (br["periods"]["run"] + br["periods"]["status_drain"]) / robot.rates["motion_hz"]
    # the stepping against the lock-step loop, on step-ct, rounds one after the other
    sim_s = float(os.environ.get("BENCH_PIL_S", "0.5"))
    sc = replace(S.named("step-ct", robot), duration=sim_s, plant="motor", feedback="encoders")
    walls = {"module": [], "lock-step": []}
    figs = {}
    for _ in range(int(os.environ.get("BENCH_PIL_ROUNDS", "3"))):
        for stepping in walls:
            ctl = P.PilController(twins, board)
            ctl.stepping = stepping
            t = time.perf_counter()
            S.run_one(sc, twins, ctl, False, board)
            walls[stepping].append(time.perf_counter() - t)
            figs[stepping] = ctl.runners[-1].stats[0]
    med = {k: statistics.median(v) for k, v in walls.items()}
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        session.main([str(ctl.image)])
    loop = br["gpsim"]        # the PIL loop's own figures (run.py _finish)
    out = {
        "scenario": "ball", "simulated_s": round(ball_s, 3), "wall_s": round(ball_wall, 3),
        "wall_over_simulated": round(ball_wall / ball_s, 3), "goal_wall_over_simulated": GOAL,
        "goal_met": ball_wall / ball_s <= GOAL,
        "ball_in_goal": br.get("ball_in_goal"), "goal_time_s": br.get("t_goal"),
        "pil_loop_wall_over_simulated": loop["wall_over_simulated"],
        "stops_per_period": loop["stops_per_period"],
        "deadline_misses": br["deadline_misses"],
        "gpsim_alone_wall_over_simulated": [round(v, 3) for v in alone],
        "pil_loop_over_gpsim_alone": round(loop["wall_over_simulated"] / statistics.mean(alone), 2),
        "stepping": {"scenario": "step-ct", "simulated_s": sim_s, "rounds": len(walls["module"]),
                     "wall_s": {k: [round(x, 3) for x in v] for k, v in walls.items()},
                     "median_wall_over_simulated": {k: round(v / sim_s, 3) for k, v in med.items()},
                     "lock_step_over_module": round(med["lock-step"] / med["module"], 2),
                     "stops_per_period": {k: v["gpsim"]["stops_per_period"] for k, v in figs.items()},
                     "cycles_per_step": figs["module"]["cycles_per_step"]},
        "pipe": json.loads(buf.getvalue()),
        "load_average_1min": [round(load0[0], 2), round(os.getloadavg()[0], 2)], "cpus": os.cpu_count(),
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(out, indent=1) + "\n")
    st = out["stepping"]
    print(f"pil-loop: {ball_s:g} s of ball in {ball_wall:.1f} s wall, float reference included "
          f"({out['wall_over_simulated']:.2f}x simulated time, goal <= {GOAL:g}x: "
          f"{'met' if out['goal_met'] else 'not met'}; ball in goal at {out['goal_time_s']} s; gpsim alone "
          f"{'/'.join(f'{v:.2f}' for v in alone)}x, the loop {out['pil_loop_over_gpsim_alone']:.2f}x that); step-ct "
          f"{sim_s:g} s x {st['rounds']}: module {st['median_wall_over_simulated']['module']:.2f}x, lock-step "
          f"{st['median_wall_over_simulated']['lock-step']:.2f}x (ratio {st['lock_step_over_module']:.2f}); "
          f"load {out['load_average_1min']}; wrote {RESULT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
