"""Benchmark: the closed-loop PIL (``--controller pil``), wall time against simulated time.

``step-ct`` for BENCH_PIL_S simulated seconds (default 2) under pil: the motion image on
gpsim in lock-step with the motor plant and the host axes (pyruntime/pil, docs/pil-loop.md),
without the float reference run. Also the pipe's costs (tools/pil/session.py: a command's
round trip, a stop and resume, one motion period in one stop) and the machine's load
average, since 2 cores are shared. Then ``variants``: the stepping's variants on the same
image, side by side in this process (one gpsim each, their periods interleaved, so that
the machine's load weighs on all alike): the default; the stop at every request's first
write (``window=0``) and at every period's end, as before; the same with the command files
on the default temporary folder instead of tmpfs; a stop at every tick. The image runs
without PC frames there (no law), which leaves the stepping as in a run. Goal (not met):
0.5x real time or better. Writes bench/results/pil-loop.json. ``make bench B=pil-loop``.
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


def variants(twins, board, image, axes_so, n: int) -> dict:
    """ms per motion period of each stepping variant, their periods interleaved (median,
    and the ratio to the default's), with stops per period."""
    import random
    import statistics
    import numpy as np
    import session
    from pyruntime.pil.loop import Loop
    kinds = {"default": ({}, True, True), "txreg2_break_period_end_stops": ({"window": 0}, False, True),
             "same_on_default_tmp": ({"window": 0}, False, False), "every_tick": ({"every_tick": True}, False, True)}
    loops, quiet, ts = {}, {}, {}
    shm = session._shm
    try:
        for name, (kw, q, on_shm) in kinds.items():
            session._shm = shm if on_shm else (lambda: None)
            loops[name] = Loop(twins, board, image, axes_so, np.zeros(9), **kw)
            quiet[name], ts[name] = q, []
        session._shm = shm
        for lp in loops.values():
            for _ in range(20):
                lp.period(b"", next_quiet=False)
        b0 = {k: lp.session.breaks for k, lp in loops.items()}
        w0 = {k: (lp.wall, lp.session.wall_run) for k, lp in loops.items()}
        load0 = os.getloadavg()[0]
        for i in range(n):
            for name in random.sample(list(loops), len(loops)):
                t = time.perf_counter()
                loops[name].period(b"", next_quiet=quiet[name] and i < n - 1)
                ts[name].append(time.perf_counter() - t)
        out = {name: {"ms_per_period": round(1e3 * statistics.median(v), 3),
                      "stops_per_period": round((loops[name].session.breaks - b0[name]) / n, 2),
                      # inside run_to (the pipe, gpsim's work) and the rest (plant, axes, Python)
                      "gpsim_ms_per_period": round(1e3 * (loops[name].session.wall_run - w0[name][1]) / n, 3),
                      "host_ms_per_period": round(1e3 * ((loops[name].wall - w0[name][0])
                                                          - (loops[name].session.wall_run - w0[name][1])) / n, 3)}
               for name, v in ts.items()}
        for name in out:
            out[name]["over_default"] = round(out[name]["ms_per_period"] / out["default"]["ms_per_period"], 2)
        out["periods"], out["load_average_1min"] = n, [round(load0, 2), round(os.getloadavg()[0], 2)]
        return out
    finally:
        session._shm = shm
        for lp in loops.values():
            lp.close()


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "tools" / "pil"))
    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.board import load_board
    from pyruntime.pil import run as P
    from pyruntime.twins import load_twins
    import session
    robot = load_robot(ROOT / "robots" / "paper.toml")
    twins, board = load_twins(robot, os.environ.get("WMR_GENERATED")), load_board()
    sim_s = float(os.environ.get("BENCH_PIL_S", "2"))
    sc = replace(S.named("step-ct", robot), duration=sim_s, plant="motor", feedback="encoders")
    ctl = P.PilController(twins, board)
    load0 = os.getloadavg()
    t = time.perf_counter()
    res = S.run_one(sc, twins, ctl, False, board)
    wall = time.perf_counter() - t
    run = ctl.runners[-1].stats[0]   # the PIL figures (P.run merges them into the JSON)
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        session.main([str(ctl.image)])
    var = variants(twins, board, ctl.image, ctl.axes_so, int(os.environ.get("BENCH_PIL_VARIANT_PERIODS", "200")))
    out = {
        "scenario": "step-ct", "simulated_s": sim_s, "wall_s": round(wall, 3),
        "wall_over_simulated": round(wall / sim_s, 3), "goal_wall_over_simulated": GOAL,
        "goal_met": wall / sim_s <= GOAL,
        "wall_per_period_ms": run["gpsim"]["wall_per_period_ms"],
        "stops_per_period": run["gpsim"]["stops_per_period"],
        "cycles_per_step": run["cycles_per_step"], "deadline_misses": run["deadline_misses"],
        "pipe": json.loads(buf.getvalue()),
        "variants": var,
        "load_average_1min": [round(load0[0], 2), round(os.getloadavg()[0], 2)], "cpus": os.cpu_count(),
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"pil-loop: {sim_s:g} s of step-ct in {wall:.1f} s wall ({out['wall_over_simulated']:.1f}x simulated "
          f"time, goal <= {GOAL:g}x: {'met' if out['goal_met'] else 'not met'}); "
          f"{out['wall_per_period_ms']:.1f} ms per motion period, {out['stops_per_period']:.1f} stops; "
          f"load {out['load_average_1min']}; variants (ms per period, interleaved): "
          + ", ".join(f"{k} {v['ms_per_period']:.2f} ({v['stops_per_period']:g} stops)"
                      for k, v in var.items() if isinstance(v, dict))
          + f"; wrote {RESULT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
