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
    from pyruntime.vision_cli import register  # the PC side: detect (sets args.run)
    register(sub)
    return ap



def main(argv=None) -> int:
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:  # argparse already printed its one-line usage error
        return int(e.code or 0)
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
