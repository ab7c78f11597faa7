"""``python -m pyruntime sim --scenario NAME [--robot R] [--json PATH] [--plot PATH]``.

Library code raises; only this module turns an exception into one line and an exit code.
Outputs are rendered in memory first and then written atomically (temp file + rename),
so a failed run leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

EXIT_USAGE, EXIT_INPUT = 2, 1


class CliError(Exception):
    pass


def write_atomic(path: str | Path, data: bytes) -> None:
    """Write data to path via a temporary file in the same folder and os.replace."""
    p = Path(path)
    if not p.parent.is_dir():
        raise CliError(f"{p}: folder {p.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m pyruntime",
                                 description="Simulate the robot against its generated CasADi twins.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sim", help="run one scenario")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--scenario", metavar="NAME", help="built-in scenario name")
    g.add_argument("--scenario-file", metavar="PATH", help="TOML scenario file")
    s.add_argument("--robot", default="robots/paper.toml", help="robot file (default %(default)s)")
    s.add_argument("--generated", metavar="DIR", default=None,
                   help="folder holding <robot>/casadi (default: generated/ next to robots/)")
    s.add_argument("--json", metavar="PATH", help="write the summary JSON here")
    s.add_argument("--plot", metavar="PATH", help="write the PNG figure here")
    s.add_argument("--plant", choices=("ideal", "motor"), help="override the scenario's plant")
    s.add_argument("--feedback", choices=("state", "encoders"),
                   help="override the scenario's feedback (true state or encoder odometry)")
    s.add_argument("--controller", choices=("float", "c"), default="float",
                   help="float = CasADi twins; c = the generated fixed-point C in closed loop "
                        "(SIL, needs gcc), run together with float: the summary gains "
                        "max_path_deviation_m per run and --plot draws both paths")
    s.add_argument("--no-progress", action="store_true", help="hide progress bars")
    w = sub.add_parser("sweep", help="Monte-Carlo campaign on Dask (see pyruntime/sweep.py)")
    w.add_argument("spec", metavar="SPEC.toml", help="campaign spec: base, runs, seed, controller, [vary]")
    w.add_argument("--scheduler", metavar="ADDRESS", help="existing Dask scheduler (tcp://HOST:PORT); "
                   "default: a local cluster of worker processes")
    w.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: cores)")
    w.add_argument("--out", metavar="DIR", default="out/sweep", help="results folder (default %(default)s)")
    w.add_argument("--robot", default="robots/paper.toml", help="robot file (default %(default)s)")
    w.add_argument("--generated", metavar="DIR", default=None, help="folder holding <robot>/casadi")
    w.add_argument("--replay", type=int, metavar="RUN", help="re-run one run with its drawn parameters")
    w.add_argument("--plot", metavar="PATH", help="with --replay: write its PNG figure here")
    w.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    from pyruntime.vision_cli import register  # the PC side: detect, virtual-robot, pc (set args.run)
    register(sub)
    return ap


def sweep_main(args) -> int:
    """``sweep``: one line and exit 2 for a bad spec or path, 1 for an internal error."""
    from derive.robot import RobotFileError
    from pyruntime import sweep as W
    from pyruntime.scenarios import ScenarioError
    from pyruntime.twins import GeneratedMissingError
    try:
        if args.workers is not None and not 1 <= args.workers <= 256:
            raise W.SweepError(f"--workers {args.workers}: must be in 1..256")
        spec = W.load_spec(args.spec)
        if args.replay is not None:
            if args.plot and not Path(args.plot).parent.is_dir():
                raise W.SweepError(f"{args.plot}: folder {Path(args.plot).parent} does not exist")
            row, res = W.replay(spec, args.replay, args.robot, args.generated)
            if args.plot:
                from pyruntime.plots import render
                write_atomic(args.plot, render(res))
            print(json.dumps(row))
            return 0
        s = W.campaign(spec, Path(args.out), args.robot, args.generated, args.scheduler,
                       args.workers, progress=not args.no_progress)
    except (W.SweepError, RobotFileError, ScenarioError, GeneratedMissingError, CliError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    lo, hi = s["success_rate_wilson95"]
    print(f"sweep {spec.base}: {s['runs']} runs, success {s['success']} ({s['success_rate']:.1%}, "
          f"95 % CI {lo:.1%}-{hi:.1%}), {s['failed_runs']} failed; wrote {args.out}/runs.parquet, "
          f"summary.json and plots")
    return 0



def main(argv=None) -> int:
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:  # argparse already printed its one-line usage error
        return int(e.code or 0)
    if args.cmd == "sweep":
        return sweep_main(args)
    if getattr(args, "run", None):
        return args.run(args)
    # imports after parsing: `--help` stays fast; wall_s_sim excludes them anyway
    from dataclasses import replace

    from derive.robot import RobotFileError, load_robot
    from pyruntime import scenarios as S
    from pyruntime.sil import SilError
    from pyruntime.twins import GeneratedMissingError, load_twins
    try:
        robot = load_robot(args.robot)
        sc = (S.named(args.scenario, robot) if args.scenario
              else S.load_scenario_file(args.scenario_file, robot))
        if args.plant:
            sc = replace(sc, plant=args.plant)
        if args.feedback:
            sc = replace(sc, feedback=args.feedback)
        twins = load_twins(robot, args.generated)
        for p in (args.json, args.plot):
            if p and not Path(p).parent.is_dir():
                raise CliError(f"{p}: folder {Path(p).parent} does not exist")
        res = S.run(sc, twins, args.controller, progress=not args.no_progress)
        blobs = []
        if args.json:
            blobs.append((args.json, (json.dumps(res.summary(), indent=2) + "\n").encode()))
        if args.plot:
            from pyruntime.plots import render
            blobs.append((args.plot, render(res)))
        for path, data in blobs:
            write_atomic(path, data)
    except (RobotFileError, S.ScenarioError, GeneratedMissingError, CliError, SilError,
            ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INPUT
    run0 = res.runs[0]
    msg = f"{sc.name}: {len(res.runs)} run(s), {res.wall_s_sim:.2f} s wall"
    if "ball_in_goal" in run0:
        msg += f", ball in goal: {run0['ball_in_goal']}"
        if run0["t_goal"] is not None:
            msg += f" at t = {run0['t_goal']:.2f} s"
    if args.controller == "c":
        dev = max(r["max_path_deviation_m"] for r in res.runs)
        msg += f" (controller c; float reference {res.wall_s_float:.2f} s"
        if "ball_in_goal" in run0:
            msg += f", ball in goal: {run0['float']['ball_in_goal']}"
        msg += f"); max path deviation c vs float {dev:.4f} m"
    for p in (args.json, args.plot):
        if p:
            msg += f"\n  wrote {p}"
    print(msg)
    return 0
