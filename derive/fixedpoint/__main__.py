"""CLI: python -m derive.fixedpoint ROBOT.toml --out DIR [--check]."""

from __future__ import annotations

import argparse
import sys

from derive.robot import RobotFileError, load_robot

from . import FixedPointError, render_robot
from wmrio.render import diff_dir, write_dir


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m derive.fixedpoint",
                                 description="Generate fixed-point C for the robot's control laws.")
    ap.add_argument("robot", help="robot TOML file")
    ap.add_argument("--out", required=True, help="output folder, e.g. generated/paper/c")
    ap.add_argument("--check", action="store_true",
                    help="compare with the folder instead of writing; exit 1 on a difference")
    args = ap.parse_args(argv)
    try:
        _, files = render_robot(load_robot(args.robot))
    except (RobotFileError, FixedPointError, NotImplementedError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.check:
        d = diff_dir(files, args.out)
        if d:
            print(d)
            return 1
        return 0
    write_dir(files, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
