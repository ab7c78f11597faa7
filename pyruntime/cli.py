"""``python -m pyruntime sim --scenario NAME [--robot R] [--board B] [--json PATH] [--plot PATH]``.

Library code raises; only this module turns an exception into one line and an exit code:
0 success, 2 bad input of any kind (file, value, flag, a path that cannot be read or
written), 1 an unexpected internal error (one line saying so). Outputs are rendered in
memory first and written atomically (``wmrio.render.write_bytes``) into folders checked writable
before the run starts, so a failed run leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

from derive.robot import RobotFileError, load_robot
from pyruntime import classes as C
from pyruntime import scenarios as S
from pyruntime import sweep as W
from pyruntime.board import DEFAULT_BOARD, BoardError, load_board
from pyruntime.plant import PlantError
from pyruntime.pil import run as P
from pyruntime.pil.loop import PilInputError, PilRunError
from pyruntime.plots import render
from pyruntime.sil.build import SilError
from pyruntime.twins import GeneratedMissingError, load_twins
from pyruntime.vision_cli import register as register_pc_side
from pyruntime.world import WorldError
from wmrio.render import write_bytes

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT = 0, 1, 2
#: Errors that mean bad input (exit 2); any other exception is internal (exit 1).
INPUT_ERRORS = (RobotFileError, S.ScenarioError, BoardError, GeneratedMissingError, PlantError,
                WorldError, PilInputError)


class CliError(Exception):
    """Bad command-line input (a path that cannot be written, ...): exit 2."""


def check_writable(path: str | Path) -> None:
    """CliError unless `path` can be written atomically (its folder exists and takes a file)."""
    p = Path(path)
    if p.is_dir():
        raise CliError(f"{p}: is a folder, not an output file")
    if not p.parent.is_dir():
        raise CliError(f"{p}: folder {p.parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise CliError(f"{p}: folder {p.parent} is not writable ({e.strerror})") from None


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2)."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="python -m pyruntime",
                 description="Simulate the robot against its generated CasADi twins.")
    sub = ap.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    s = sub.add_parser("sim", help="run one scenario")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--scenario", metavar="NAME", help="built-in scenario name")
    g.add_argument("--scenario-file", metavar="PATH", help="TOML scenario file")
    s.add_argument("--robot", default="robots/paper.toml", help="robot file (default %(default)s)")
    s.add_argument("--board", metavar="PATH", default=str(DEFAULT_BOARD),
                   help="board file: encoder and ADC resolution (default: firmware/board.toml "
                        "of this checkout)")
    s.add_argument("--generated", metavar="DIR", default=None,
                   help="folder holding <robot>/casadi (default: generated/ next to robots/)")
    s.add_argument("--json", metavar="PATH", help="write the summary JSON here")
    s.add_argument("--plot", metavar="PATH", help="write the PNG figure here")
    s.add_argument("--plant", choices=("ideal", "motor"), help="override the scenario's plant")
    s.add_argument("--feedback", choices=("state", "encoders"),
                   help="override the scenario's feedback (true state or encoder odometry)")
    s.add_argument("--controller", choices=("float", "c", "pil"), default="float",
                   help="float = CasADi twins; c = the generated fixed-point C in closed loop "
                        "(SIL, needs gcc), run together with float: the summary gains "
                        "max_path_deviation_m per run and --plot draws both paths; pil = the "
                        "motion-controller image (make firmware) on gpsim in closed loop, with the "
                        "motor plant and encoders (docs/pil-loop.md), also run with float")
    s.add_argument("--link-outage", metavar="T0:T1",
                   help="pil: the PC link is cut both ways from T0 to T1 s of simulated time")
    s.add_argument("--link-byte-errors", metavar="RATE",
                   help="pil: each byte on the PC link (both ways) is corrupted with probability RATE "
                        "(seeded); the JSON's link_byte_errors: what was hit against the image's STATUS "
                        "counts and the PC reader's")
    s.add_argument("--axis-link-outage", metavar="T0:T1[:AXIS]",
                   help="pil: the axis link to AXIS (0 or 1; both when left out) is cut both ways from "
                        "T0 to T1 s of simulated time; the JSON's axis_outage")
    s.add_argument("--force", action="store_true",
                   help="run even when the scenario is over the work limit")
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
    w.add_argument("--force", action="store_true", help="run even when the campaign is over the work limit")
    register_pc_side(sub)  # detect, virtual-robot, pc (pyruntime/vision_cli.py; set args.run)
    return ap


def sweep_main(args) -> int:
    """``sweep``: a campaign, or ``--replay`` of one run (errors: see main)."""
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise W.SweepError(f"--workers {args.workers}: must be in 1..256")
    spec = W.load_spec(args.spec)
    if args.replay is not None:
        if args.plot:
            check_writable(args.plot)
        row, res = W.replay(spec, args.replay, args.robot, args.generated)
        if args.plot:
            write_bytes(args.plot, render(res))
        print(json.dumps(row))
        return EXIT_OK
    s = W.campaign(spec, Path(args.out), args.robot, args.generated, args.scheduler,
                   args.workers, progress=not args.no_progress, force=args.force)
    lo, hi = s["success_rate_wilson95"]
    print(f"sweep {spec.base}: {s['runs']} runs, success {s['success']} ({s['success_rate']:.1%}, "
          f"95 % CI {lo:.1%}-{hi:.1%}), {s['failed_runs']} failed; wrote {args.out}/runs.parquet, "
          f"summary.json and plots")
    return EXIT_OK


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def _write(args, res) -> None:
    """The JSON summary and the PNG, rendered in memory, written atomically."""
    blobs = []
    if args.json:
        blobs.append((args.json, (json.dumps(res.summary(), indent=2) + "\n").encode()))
    if args.plot:
        blobs.append((args.plot, render(res)))
    for path, data in blobs:
        try:
            write_bytes(path, data)
        except OSError as e:
            raise CliError(f"{path}: cannot write ({e.strerror})") from None


def _sim_class(args, robot, ctw) -> tuple:
    """A robot of another wheel class (pyruntime/classes.py): step and circle scenarios."""
    sc = (C.named(args.scenario, ctw) if args.scenario
          else C.for_class(S.load_scenario_file(args.scenario_file, robot), ctw))
    if args.plant:
        sc = replace(sc, plant=args.plant)
    if args.feedback:
        sc = replace(sc, feedback=args.feedback)
    C.check_run(sc, ctw, args.controller)
    S.check_work(sc, robot, args.force)
    for p in (args.json, args.plot):
        if p:
            check_writable(p)
    res = C.run(sc, ctw, args.controller, progress=not args.no_progress)
    _write(args, res)
    return sc, res


def _sim(args) -> tuple:
    robot = load_robot(args.robot)
    board = load_board(args.board)
    ctw = C.load_class_twins(robot, args.generated)   # None: the (2,0) class's runtime below
    if ctw is not None:
        if args.controller == "pil":
            raise PilInputError("--controller pil runs the differential-drive (2,0) robot's image only")
        return _sim_class(args, robot, ctw)
    sc = (S.named(args.scenario, robot) if args.scenario
          else S.load_scenario_file(args.scenario_file, robot))
    if args.plant:
        sc = replace(sc, plant=args.plant)
    if args.feedback:
        sc = replace(sc, feedback=args.feedback)
    S.check_work(sc, robot, args.force)
    for p in (args.json, args.plot):
        if p:
            check_writable(p)
    if args.controller == "pil":
        # the image needs the motor plant and encoders: the default under pil
        sc = replace(sc, plant=args.plant or "motor", feedback=args.feedback or "encoders")
        outage = P.parse_outage(args.link_outage) if args.link_outage else None
        errs = P.parse_byte_errors(args.link_byte_errors) if args.link_byte_errors else None
        ax_out = P.parse_axis_outage(args.axis_link_outage) if args.axis_link_outage else None
        twins = load_twins(robot, args.generated)
        res = P.run(sc, twins, board, progress=not args.no_progress, outage=outage, byte_errors=errs,
                    axis_outage=ax_out)
        _write(args, res)
        return sc, res
    if args.link_outage:
        raise CliError("--link-outage needs --controller pil")
    if args.link_byte_errors:
        raise CliError("--link-byte-errors needs --controller pil")
    if args.axis_link_outage:
        raise CliError("--axis-link-outage needs --controller pil")
    twins = load_twins(robot, args.generated)
    res = S.run(sc, twins, args.controller, progress=not args.no_progress, board=board)
    _write(args, res)
    return sc, res


def main(argv=None) -> int:
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:  # argparse already printed its one-line error (or --help)
        return int(e.code or 0)
    if getattr(args, "run", None):  # detect, virtual-robot, pc (pyruntime/vision_cli.py)
        return args.run(args)
    try:
        if args.cmd == "sweep":
            return sweep_main(args)
        sc, res = _sim(args)
    except INPUT_ERRORS + (CliError, W.SweepError) as e:
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return EXIT_INPUT
    except (SilError, PilRunError) as e:
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return EXIT_INTERNAL
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return EXIT_INTERNAL
    except Exception as e:  # noqa: BLE001 - the one place that turns a bug into one line
        print(f"internal error: {type(e).__name__}: {_one_line(e)}", file=sys.stderr)
        return EXIT_INTERNAL
    run0 = res.runs[0]
    msg = f"{sc.name}: {len(res.runs)} run(s), {res.wall_s_sim:.2f} s wall"
    if isinstance(res, C.ClassResult):
        s = res.summary()
        if s["final_tracking_error"] is not None:
            msg += (f", {s['law']} on {s['tracked']}: final tracking error "
                    f"{s['final_tracking_error']:.3g}, max {s['max_tracking_error']:.3g}")
        if s["runs_singular"]:
            msg += f", runs {s['runs_singular']} reached the law's singular set"
    if "ball_in_goal" in run0:
        msg += f", ball in goal: {run0['ball_in_goal']}"
        if run0["t_goal"] is not None:
            msg += f" at t = {run0['t_goal']:.2f} s"
    if args.controller == "pil":
        r0 = res.runs[0]
        msg += (f" (controller pil: {r0['gpsim']['wall_per_period_ms']:.1f} ms wall per motion period, "
                f"{r0['gpsim']['wall_over_simulated']:.1f}x simulated time; deadline misses "
                f"{r0['deadline_misses']}; max path deviation pil vs float "
                f"{max(r['max_path_deviation_m'] for r in res.runs):.4f} m)")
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
    return EXIT_OK
