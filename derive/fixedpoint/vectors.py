"""Test vectors for a Program: random in-range, edges, and out-of-range (saturation)."""

from __future__ import annotations

import numpy as np

from .ir import C_RANGE, Program


def _bounds(prog: Program):
    return [(a, np.array(a.ilo, dtype=np.int64), np.array(a.ihi, dtype=np.int64))
            for a in prog.inputs]


def random_inputs(prog: Program, n: int, rng: np.random.Generator) -> dict:
    """Uniform integers over the manifest range of every element."""
    return {a.name: rng.integers(lo, hi + 1, size=(n, a.size)) for a, lo, hi in _bounds(prog)}


def edge_inputs(prog: Program, rng: np.random.Generator, corners: int = 512) -> dict:
    """Range ends and zero: all-min, all-max, all-zero (clamped into range), then random
    corners (each element at its min, max or zero)."""
    out = {}
    for a, lo, hi in _bounds(prog):
        zero = np.clip(0, lo, hi)
        pick = rng.integers(0, 3, size=(corners, a.size))
        rows = np.where(pick == 0, lo, np.where(pick == 1, hi, zero))
        out[a.name] = np.vstack([lo, hi, zero, rows])
    return out


def out_of_range_inputs(prog: Program, n: int, rng: np.random.Generator) -> dict:
    """Beyond the manifest range in both directions, up to the container limits."""
    out = {}
    for a, lo, hi in _bounds(prog):
        cmin, cmax = C_RANGE[a.bits]
        below = rng.integers(cmin, np.minimum(lo, cmax) + 1, size=(n, a.size))
        above = rng.integers(np.maximum(hi, cmin), cmax, size=(n, a.size), endpoint=True)
        ext = rng.choice(np.array([cmin, cmax]), size=(n, a.size))
        pick = rng.integers(0, 3, size=(n, a.size))
        out[a.name] = np.where(pick == 0, below, np.where(pick == 1, above, ext))
    return out


def concat(*sets: dict) -> dict:
    return {k: np.vstack([s[k] for s in sets]) for k in sets[0]}


def to_real(prog: Program, inputs: dict) -> dict:
    return {a.name: np.asarray(inputs[a.name], dtype=np.float64) / np.exp2(a.frac)
            for a in prog.inputs}
