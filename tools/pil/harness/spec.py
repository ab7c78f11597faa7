"""The manifest as the harness sees it: argument shapes, integer ranges, test vectors and
the memory each per-function PIL image needs (computed before anything is built)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wmrio.contract import ContractError, Manifest, load_contract
from wmrio.contract import load_manifest as read_manifest

CTYPES = {"int16_t": (2, -(1 << 15), (1 << 15) - 1), "int32_t": (4, -(1 << 31), (1 << 31) - 1),
          "int8_t": (1, -128, 127), "uint8_t": (1, 0, 255), "uint16_t": (2, 0, 65535)}


class HarnessError(Exception):
    """A one-line reason to stop (printed as `pil: <message>`, exit status 2)."""


@dataclass
class Arg:
    name: str
    ctype: str
    frac: list[int]
    lo: list[int]            # integer range of each element (manifest min/max in its Q format)
    hi: list[int]

    @property
    def size(self) -> int:
        return len(self.frac)

    @property
    def width(self) -> int:
        return CTYPES[self.ctype][0]

    @property
    def nbytes(self) -> int:
        return self.size * self.width

    @property
    def cmin(self) -> int:
        return CTYPES[self.ctype][1]

    @property
    def cmax(self) -> int:
        return CTYPES[self.ctype][2]


@dataclass
class Function:
    name: str
    c_symbol: str
    inputs: list[Arg]
    outputs: list[Arg]

    @property
    def in_bytes(self) -> int:
        return sum(a.nbytes for a in self.inputs)

    @property
    def out_bytes(self) -> int:
        return sum(a.nbytes for a in self.outputs)


def _arg(a) -> Arg:
    """A manifest argument (wmrio.contract) with its exact integer range, as written."""
    if a.ctype not in CTYPES:
        raise HarnessError(f"manifest: {a.name}: unsupported ctype {a.ctype!r}")
    return Arg(a.name, a.ctype, a.frac, a.int_min, a.int_max)


def load_manifest(path: Path) -> tuple[Manifest, list[Function]]:
    """The manifest (through wmrio.contract, the one reader) as the harness's Functions."""
    try:
        m = read_manifest(Path(path).parent)
    except ContractError as e:
        raise HarnessError(str(e)) from None
    fns = [Function(f.name, f.c_symbol, [_arg(a) for a in f.inputs], [_arg(a) for a in f.outputs])
           for f in m.functions.values()]
    if not fns:
        raise HarnessError(f"{path}: no functions")
    return m, fns


def function_rates(gen_dir: Path) -> dict[str, float]:
    """Rate in Hz of every fixed-point function, from contract.json (`rate`, `rates_hz`)."""
    try:
        c = load_contract(gen_dir)
    except ContractError as e:
        raise HarnessError(str(e)) from None
    return {n: c.rate_hz(n) for n, f in c.functions.items() if f.fixed_point and c.rate_hz(n)}


# ---- test vectors ----------------------------------------------------------------------

def vectors(fn: Function, n_random: int, seed: int) -> dict[str, np.ndarray]:
    """Rows of every input: edge cases first, then `n_random` uniform in-range rows.

    Edges: all elements at min / max / zero (zero clamped into range); each element alone at
    its min and its max (the others at zero); out of range: all at the container min / max,
    each element alone one LSB beyond its min and its max, and 16 random mixes of below / above /
    container ends (saturation on entry)."""
    rng = np.random.default_rng([seed, sum(map(ord, fn.name))])
    cols = [(a, k) for a in fn.inputs for k in range(a.size)]
    lo = np.array([a.lo[k] for a, k in cols], dtype=np.int64)
    hi = np.array([a.hi[k] for a, k in cols], dtype=np.int64)
    cmin = np.array([a.cmin for a, k in cols], dtype=np.int64)
    cmax = np.array([a.cmax for a, k in cols], dtype=np.int64)
    zero = np.clip(0, lo, hi)
    rows = [lo, hi, zero]
    for j in range(len(cols)):
        for v in (lo[j], hi[j]):
            r = zero.copy()
            r[j] = v
            rows.append(r)
    rows += [cmin, cmax]
    for j in range(len(cols)):
        for beyond in (max(int(cmin[j]), int(lo[j]) - 1), min(int(cmax[j]), int(hi[j]) + 1)):
            r = zero.copy()
            r[j] = beyond
            rows.append(r)
    for _ in range(16):
        below = rng.integers(cmin, np.maximum(lo, cmin) + 1)
        above = rng.integers(np.minimum(hi, cmax), cmax, endpoint=True)
        ends = np.where(rng.integers(0, 2, size=len(cols)) == 0, cmin, cmax)
        pick = rng.integers(0, 4, size=len(cols))
        inr = rng.integers(lo, hi, endpoint=True)
        rows.append(np.select([pick == 0, pick == 1, pick == 2], [below, above, ends], inr))
    edge = np.unique(np.vstack(rows), axis=0)       # dedupe (sorted; order does not matter)
    rand = rng.integers(lo, hi, size=(n_random, len(cols)), endpoint=True)
    allrows = np.vstack([edge, rand])
    out = {}
    c = 0
    for a in fn.inputs:
        out[a.name] = allrows[:, c:c + a.size]
        c += a.size
    return out


def n_vectors(v: dict[str, np.ndarray]) -> int:
    return len(next(iter(v.values())))


# ---- memory budget (before building) ---------------------------------------------------

@dataclass(frozen=True)
class Device:
    name: str
    rom: int                  # bytes of program memory
    ram: int                  # bytes of general-purpose RAM
    stack: int                # bytes of it taken by libsdcc's software stack
    bank: int = 256           # an array must not straddle a bank


PIC18F4520 = Device("PIC18F4520", rom=32768, ram=1536, stack=256)
PIC18F4431 = Device("PIC18F4431", rom=16384, ram=768, stack=128)

# what the harness adds besides the vector tables and the law: its own code (copy loops,
# timer, batch hand-off) and the libsdcc helpers it pulls in (generic-pointer get/put,
# crt0i); RAM: locals, compiler registers, the law's scratch
HARNESS_ROM_RESERVE = 3072
HARNESS_RAM_RESERVE = 160
BUF_LIMIT = 240               # bytes of one batch buffer (one bank, minus sdcc's own data)


@dataclass
class Plan:
    fn: Function
    n: int
    batch: int
    table_bytes: int
    ram_bytes: int


def plan(fn: Function, n: int, dev: Device = PIC18F4520, law_rom: int | None = None) -> Plan:
    """Sizes of fn's PIL image; HarnessError if it cannot fit `dev`.

    ROM: the vector tables (n rows of every input, in __code) + reserve (+ the law's code,
    when known). RAM: one call's arguments + a batch buffer of outputs and cycle counts +
    reserve + the software stack."""
    table = n * fn.in_bytes
    rom_need = table + HARNESS_ROM_RESERVE + (law_rom or 0)
    if rom_need > dev.rom:
        what = f"{table} B of vector tables ({n} vectors x {fn.in_bytes} B)"
        if law_rom:
            what += f" + {law_rom} B of law code"
        raise HarnessError(f"{fn.name}: does not fit {dev.name}: {what} + {HARNESS_ROM_RESERVE} B "
                           f"harness = {rom_need} B > {dev.rom} B of ROM")
    per_row = fn.out_bytes + 2
    for a in fn.inputs + fn.outputs:
        if a.nbytes > dev.bank:
            raise HarnessError(f"{fn.name}: argument {a.name} ({a.nbytes} B) does not fit one "
                               f"{dev.bank}-byte RAM bank of the {dev.name}")
    if fn.out_bytes > BUF_LIMIT:
        raise HarnessError(f"{fn.name}: one call's outputs ({fn.out_bytes} B) exceed the "
                           f"{BUF_LIMIT}-byte batch buffer of the {dev.name}")
    batch = max(1, min(n, BUF_LIMIT // fn.out_bytes, BUF_LIMIT // 2))
    ram = (fn.in_bytes + fn.out_bytes + batch * per_row + HARNESS_RAM_RESERVE + dev.stack)
    if ram > dev.ram:
        raise HarnessError(f"{fn.name}: does not fit {dev.name}: {fn.in_bytes + fn.out_bytes} B of "
                           f"arguments + {batch * per_row} B batch buffer + {HARNESS_RAM_RESERVE} B "
                           f"harness + {dev.stack} B stack = {ram} B > {dev.ram} B of RAM")
    return Plan(fn, n, batch, table, ram)
