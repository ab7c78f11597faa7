"""The fixed-point IR: a linear list of typed integer operations.

It is the single source of every rendering: the C (emit.py, cprinter.py + templates), the
PIC18 assembly of the laws (asm16.py, asm32.py) and the bit-exact Python model (model.py). Each value `Val` is a C `const` local with a
container (int16/int32), a Q format (`frac`: real = integer / 2^frac), the interval of
integers the C can hold there (checked, so no operation can overflow), the enclosure of
the exact real value, and a proven bound on |computed - exact|.

Operation kinds (field use in brackets):
  load      dst = clamp(arg[index], lo, hi)                  [arg, index, lo, hi]
  add       dst = sum of aligned signed terms                [terms]
  narrow    dst = sat16(aligned term)  (int32 -> int16)      [terms[0]]
  mul16     dst = round(a * b / 2^shift), a, b int16         [a, b | blit, shift]
  mul32x16  dst = round(a * b / 2^shift), a int32, b int16   [a, b | blit, shift]
  min, max  dst = min/max of two aligned terms               [terms]
  sin, cos  dst = Q29 sin/cos of a Q27 angle term (int32)    [terms[0]]
  store     arg[index] = clamp(aligned term, lo, hi)         [arg, index, lo, hi, terms[0]]
A term is a value or an integer literal, aligned by a rounding right shift (shift > 0,
round half up) or an exact left shift (shift < 0), optionally negated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

from .interval import Interval

#: Largest |integer| an IR value may hold: int32 values keep one bit of headroom so the
#: sum of two never overflows and the 32x16 multiply can split them into two int16 halves.
CAP = {16: 2**15 - 1, 32: 2**30 - 1}
C_RANGE = {16: (-2**15, 2**15 - 1), 32: (-2**31, 2**31 - 1)}
CTYPE = {16: "int16_t", 32: "int32_t"}
KINDS = ("load", "add", "narrow", "mul16", "mul32x16", "min", "max", "sin", "cos", "store")


class FixedPointError(ValueError):
    """An expression or range the lowering cannot turn into proven fixed-point code."""


def rshr(x, s: int):
    """Rounding arithmetic right shift (round half up), as wmr_rshr32 in C."""
    return (x + (1 << (s - 1))) >> s if s > 0 else x


def align(x, shift: int):
    """Shift right with rounding (shift > 0) or left exactly (shift < 0)."""
    if shift > 0:
        return rshr(x, shift)
    if shift < 0:
        return x * (1 << -shift)
    return x


@dataclass(eq=False)
class Val:
    name: str
    bits: int
    frac: int
    ilo: int
    ihi: int
    rng: Interval          # enclosure of the exact real value
    err: Fraction          # |integer / 2^frac - exact| <= err

    @property
    def ctype(self) -> str:
        return CTYPE[self.bits]


@dataclass(frozen=True, eq=False)
class Term:
    val: Val | None
    lit: int = 0
    shift: int = 0
    neg: bool = False

    def ibounds(self) -> tuple[int, int]:
        if self.val is None:
            return self.lit, self.lit
        lo, hi = align(self.val.ilo, self.shift), align(self.val.ihi, self.shift)
        return (-hi, -lo) if self.neg else (lo, hi)


@dataclass(eq=False)
class Op:
    kind: str
    dst: Val | None
    terms: tuple[Term, ...] = ()
    a: Val | None = None
    b: Val | None = None
    blit: int = 0
    shift: int = 0
    arg: str = ""
    index: int = 0
    lo: int = 0
    hi: int = 0
    ctype: str = ""         # store: the output's C type
    note: str = ""          # one-line comment for the C (format, range, error)


@dataclass
class ArgSpec:
    """One argument as the manifest describes it (per element lists)."""
    name: str
    bits: int
    frac: list[int]
    ilo: list[int]
    ihi: list[int]
    doc: str = ""
    err: list[Fraction] = field(default_factory=list)   # outputs only

    @property
    def ctype(self) -> str:
        return CTYPE[self.bits]

    @property
    def size(self) -> int:
        return len(self.frac)


@dataclass
class Program:
    name: str
    doc: str
    inputs: list[ArgSpec]
    outputs: list[ArgSpec]
    ops: list[Op]
    unused_inputs: list[str]
    stats: dict

    @property
    def c_symbol(self) -> str:
        return f"wmr_{self.name}"


def fits(t: Term, lo: int, hi: int) -> bool:
    """The term's value is proven to lie in [lo, hi]."""
    tl, th = t.ibounds()
    return lo <= tl and th <= hi


def pos_first(terms, bits: int) -> tuple:
    """The terms with a non-negated one first (no negation in the rendering), if every
    partial sum in that order still fits the C type of `bits` (else as they are)."""
    if not terms or not terms[0].neg:
        return tuple(terms)
    i = next((i for i, t in enumerate(terms) if not t.neg), None)
    if i is None:
        return tuple(terms)
    order = (terms[i],) + tuple(terms[:i]) + tuple(terms[i + 1:])
    lo_c, hi_c = C_RANGE[bits]
    lo = hi = 0
    for t in order:
        tl, th = t.ibounds()
        lo, hi = lo + tl, hi + th
        if lo < lo_c or hi > hi_c:
            return tuple(terms)
    return order
