"""Bit-exact Python model: evaluates the IR, op by op, exactly as the generated C does.

Why plain integers and not apytypes/fxpmath: every IR op has one precise C semantics
(round-half-up shift, saturation points, the 32x16 split product, the table sin), and
the model has to reproduce those bit for bit; with integers each op is one visible line
and there is no extra dependency to pin. Arrays are numpy int64 by default (vectorised
over test vectors; the range analysis bounds every intermediate by 2^46, so int64 is
exact integer arithmetic), or dtype=object for unbounded Python ints. With check=True
every value is also checked against the integer interval the analysis proved, so an
unsound range would fail here before Frama-C sees it.
"""

from __future__ import annotations

import numpy as np

from . import sincos
from .ir import FixedPointError, Program, Term, align


def _clip(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


def _term(env, t: Term, n: int, dtype):
    if t.val is None:
        return np.full(n, t.lit, dtype=dtype)
    x = align(env[t.val.name], t.shift)
    return -x if t.neg else x


def evaluate(prog: Program, inputs: dict, *, dtype=np.int64, check: bool = True) -> dict:
    """inputs: {arg name: int array of shape (n, len)}; returns {output name: (n, len)}."""
    arrays = {a.name: np.asarray(inputs[a.name]).astype(dtype).reshape(-1, a.size)
              for a in prog.inputs}
    n = next(iter(arrays.values())).shape[0] if arrays else 1
    out = {a.name: np.zeros((n, a.size), dtype=dtype) for a in prog.outputs}
    env: dict[str, np.ndarray] = {}
    for op in prog.ops:
        k = op.kind
        if k == "load":
            v = _clip(arrays[op.arg][:, op.index], op.lo, op.hi)
        elif k == "add":
            v = sum((_term(env, t, n, dtype) for t in op.terms), np.zeros(n, dtype=dtype))
        elif k == "narrow":
            v = _clip(_term(env, op.terms[0], n, dtype), -2**15, 2**15 - 1)
        elif k in ("mul16", "mul32x16"):
            b = env[op.b.name] if op.b is not None else op.blit
            v = align(env[op.a.name] * b, op.shift)
        elif k in ("min", "max"):
            f = np.minimum if k == "min" else np.maximum
            v = f(_term(env, op.terms[0], n, dtype), _term(env, op.terms[1], n, dtype))
        elif k in ("sin", "cos"):
            v = sincos.sin_q29(_term(env, op.terms[0], n, dtype), cosine=(k == "cos"))
            v = np.asarray(v).astype(dtype)
        elif k == "store":
            out[op.arg][:, op.index] = _clip(_term(env, op.terms[0], n, dtype), op.lo, op.hi)
            continue
        else:
            raise FixedPointError(f"unknown IR op {k}")
        if check and n and (np.min(v) < op.dst.ilo or np.max(v) > op.dst.ihi):
            raise FixedPointError(f"{prog.name}: {op.dst.name} = [{np.min(v)}, {np.max(v)}] "
                                  f"outside its proven range [{op.dst.ilo}, {op.dst.ihi}]")
        env[op.dst.name] = v
    return out


def to_real(prog: Program, outputs: dict) -> dict:
    """Integer outputs to real values (integer / 2^frac)."""
    return {a.name: np.asarray(outputs[a.name], dtype=np.float64) / np.exp2(a.frac)
            for a in prog.outputs}
