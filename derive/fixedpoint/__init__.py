"""Lowering of the control laws to fixed-point C for the PIC18.

    SymPy exprs (derive.functions) --cse--> IR (ir.py; lower.py: ranges, Q formats,
    error bounds) --> C (emit.py, printed by cprinter.py), PIC18 assembly of the laws
    (asm16.py, asm32.py), both through templates/*.jinja, and the bit-exact model (model.py)

Entry point: `python -m derive.fixedpoint ROBOT.toml --out DIR [--check]`.
"""

from __future__ import annotations

from pathlib import Path

from .ir import FixedPointError, Program
from .lower import InSpec, OutSpec, lower_function

__all__ = ["FixedPointError", "InSpec", "OutSpec", "Program", "lower_function",
           "lower_robot", "render_robot", "command_for"]

REPO_ROOT = Path(__file__).resolve().parents[2]


def command_for(robot_path) -> str:
    """The command line named in the preamble (independent of --out, so reproducible)."""
    from wmrio.render import command_for as cmd
    return cmd("derive.fixedpoint", robot_path, REPO_ROOT)


def lower_robot(robot) -> list[Program]:
    """IR programs of every fixed-point function in derive.functions' single list."""
    from derive.functions import generated_functions
    return [lower_function(f, *f.specs())
            for f in generated_functions(robot) if f.fixed_point]


def render_robot(robot) -> tuple[list[Program], dict[str, str]]:
    from .emit import render
    programs = lower_robot(robot)
    return programs, render(robot.name, programs, command_for(robot.path))
