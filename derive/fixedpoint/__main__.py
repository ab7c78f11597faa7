"""CLI: python -m derive.fixedpoint ROBOT.toml --out DIR [--check] (exit codes: derive.cli)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from derive import cli
from derive.robot import RobotFileError, load_robot

from . import FixedPointError, render_robot
from wmrio.render import diff_dir, write_dir


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m derive.fixedpoint",
        description="Generate fixed-point C for the robot's control laws.",
        epilog="Exit status: 0 on success; 2 for bad input (robot file, a value outside its "
               "range, flag, DIR not writable, laws that do not fit the fixed-point formats); "
               "3 if a symbolic check fails; 1 with --check when DIR differs, or for an "
               "internal error (one line that says so).")
    ap.add_argument("robot", help="robot TOML file")
    ap.add_argument("--out", required=True, type=Path, help="output folder, e.g. generated/paper/c")
    ap.add_argument("--check", action="store_true",
                    help="compare with the folder instead of writing; exit 1 on a difference")
    args = ap.parse_args(argv)
    return cli.run("derive.fixedpoint", lambda: _main(args))


def _main(args) -> int:
    robot = load_robot(args.robot)
    if not args.check:
        cli.probe_output_dir(args.out)            # before the lowering, which takes a while
    try:
        _, files = render_robot(robot)
    except (FixedPointError, NotImplementedError) as e:
        # the robot's numbers give laws that the fixed-point formats cannot hold
        raise RobotFileError(f"{args.robot}: {cli.one_line(e)}") from None
    if args.check:
        d = diff_dir(files, args.out)
        if d:
            print(d)
            return 1
        return 0
    try:
        write_dir(files, args.out)
    except OSError as e:
        raise cli.OutputError(f"{args.out}: cannot write: {e.strerror or e}") from None
    return 0


if __name__ == "__main__":
    sys.exit(main())
