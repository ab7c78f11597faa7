"""Emit the CasADi twins: one SX Function per generated function, saved with Function.save."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import sympy as sp

from .functions import GenFunction

# sympy -> CasADi names for lambdify; everything else in the expressions is + * ** and numbers.
_CASADI = {"sin": ca.sin, "cos": ca.cos, "Min": ca.fmin, "Max": ca.fmax}


def to_casadi(f: GenFunction) -> ca.Function:
    """Build the SX twin of f (inputs and outputs named and ordered as in the list)."""
    syms = [sym for a in f.inputs for sym in a.symbols]
    exprs = [e for o in f.outputs for e in o.exprs]
    fn = sp.lambdify(syms, exprs, modules=[_CASADI], cse=True)
    ins = [ca.SX.sym(a.name, len(a.symbols)) for a in f.inputs]
    flat = [ins[i][j] for i, a in enumerate(f.inputs) for j in range(len(a.symbols))]
    vals = fn(*flat)
    outs, k = [], 0
    for o in f.outputs:
        outs.append(ca.vertcat(*[ca.SX(v) for v in vals[k:k + len(o.exprs)]]))
        k += len(o.exprs)
    return ca.Function(f.name, ins, outs, [a.name for a in f.inputs], [o.name for o in f.outputs])


def write_casadi(functions: list[GenFunction], folder: Path) -> list[Path]:
    """Save every twin as folder/<name>.casadi; returns the paths written."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for f in functions:
        p = folder / f"{f.name}.casadi"
        to_casadi(f).save(str(p))
        paths.append(p)
    return paths
