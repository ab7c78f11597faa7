"""Lower SymPy expressions to the fixed-point IR, with range and error analysis.

Pipeline per function: `sympy.cse` over all output expressions -> one IR value per
sub-expression, each with
  * an enclosure of its exact real value (interval.py, exact rationals),
  * the Q format that uses most of its container for that enclosure (plus its error),
  * the interval of integers the C can produce there (checked against the container,
    so the C cannot overflow; Frama-C Eva re-proves this on the C),
  * a proven bound on |computed - exact|, propagated op by op:
      add:   sum of operand bounds + 1/2 LSB per rounded term or inexact literal
      mul:   |a| e_b + |b| e_a + e_a e_b (+ |a| e_c for a quantised constant) + 1/2 LSB
      narrow: + 1/2 LSB (saturation never adds error: the exact range fits the format)
      min/max: max of the operand bounds (both are 1-Lipschitz)
      sin/cos: e_angle + sincos.SINCOS_ERR (|sin'| <= 1)
Products take int16 operands (32x16 when one side is an int32 value, so it need not be
narrowed); an int32 value is narrowed to int16 (rounded, saturated) only in front of a
multiply whose other operand is int32 too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import sympy

from ..functions import InSpec, OutSpec  # noqa: F401 (the contract's range types)
from . import sincos
from .interval import Interval, sin_interval
from .ir import CAP, C_RANGE, ArgSpec, FixedPointError, Op, Program, Term, Val, align

FRAC_MAX = 30
FRAC_MIN = -8


def _half_lsb(f: int) -> Fraction:
    return Fraction(1, 2) / Fraction(2) ** f


def _floor(x: Fraction) -> int:
    return x.__floor__()


def _ceil(x: Fraction) -> int:
    return x.__ceil__()


def _round(x: Fraction) -> int:
    return _floor(x + Fraction(1, 2))


def choose_frac(bits: int, mag: Fraction) -> int:
    """Largest frac (<= FRAC_MAX) with mag * 2^frac + 1 <= CAP[bits]."""
    cap = CAP[bits]
    if mag <= 0:
        return FRAC_MAX
    f = min(FRAC_MAX, math.floor(math.log2(cap / float(mag))) + 1)
    while f > FRAC_MIN and mag * Fraction(2) ** f + 1 > cap:
        f -= 1
    if f <= FRAC_MIN:
        raise FixedPointError(f"range {float(mag):g} does not fit an int{bits} container")
    return f


def _fraction(c) -> Fraction:
    if isinstance(c, sympy.Rational):
        return Fraction(int(c.p), int(c.q))
    if isinstance(c, sympy.Float):
        return Fraction(float(c))
    raise FixedPointError(f"not a numeric constant: {c}")


def _pow2_exponent(c: Fraction) -> int | None:
    """k if |c| == 2^k, else None."""
    n, d = abs(c.numerator), c.denominator
    if n & (n - 1) == 0 and d & (d - 1) == 0:
        return n.bit_length() - d.bit_length()
    return None


class _Lowering:
    def __init__(self, name: str, narrow16: bool = False, small16: bool = False,
                 hints: dict | None = None, sites: frozenset = frozenset(), k16: bool = False):
        self.name = name
        self.narrow16 = narrow16    # lossy int16 narrowing in front of constant products
        # int16 values: a sum, min/max or product is held in int16 when its range fits there
        # in a format no coarser than its finest int16 operand's (the sum cannot be more
        # precise than that operand anyway); products feeding such a sum round straight to
        # its format (`hints`, from the previous pass: product name -> wanted frac)
        self.small16 = small16
        self.hints = hints or {}
        # k16: a constant whose product is rounded straight to an int16 value takes the
        # format that makes the product's rounding shift exactly 16 (the high half: no bit
        # shifts on the PIC), if that is coarser than its own 15-bit format
        self.k16 = k16
        # products (numbered in the order the lowering reaches them, which narrowing does not
        # change) whose int32 operand is narrowed to int16 (lossy; chosen by lower_function)
        self.sites = sites
        self.n_products = 0
        self.wide_sites: list[int] = []
        self.wants: dict[str, int] = {}
        self._loads: dict[int, Op] = {}
        self._products: set[str] = set()
        self._add_items: dict[int, tuple] = {}
        self._shl_src: dict[str, tuple] = {}
        self.ops: list[Op] = []
        self.env: dict[sympy.Symbol, Val] = {}
        self._narrowed: dict[int, Val] = {}
        self._memo: dict[tuple, Val] = {}    # value numbering: same op, same operands
        self._n = 0

    # ---- helpers -------------------------------------------------------------------
    def _tmp(self) -> str:
        self._n += 1
        return f"t{self._n}"

    def _emit(self, op: Op) -> Val | None:
        d = op.dst
        if d is not None:
            lo, hi = C_RANGE[d.bits]
            if not (lo <= d.ilo <= d.ihi <= hi) or max(-d.ilo, d.ihi) > CAP[d.bits] + (d.bits == 16):
                raise FixedPointError(f"{self.name}: {d.name} integer range [{d.ilo}, {d.ihi}] "
                                      f"leaves its int{d.bits} container")
            op.note = (f"Q{d.frac}, [{float(d.rng.lo):.6g}, {float(d.rng.hi):.6g}], "
                       f"err <= {float(d.err):.3g}")
        self.ops.append(op)
        return d

    @staticmethod
    def _term(v: Val | Fraction, frac: int, neg: bool = False) -> tuple[Term, Fraction]:
        """v aligned to `frac`; returns the term and the rounding error it adds."""
        if isinstance(v, Fraction):
            x = -v if neg else v
            lit = _round(x * Fraction(2) ** frac)
            return Term(None, lit=lit), abs(Fraction(lit) / Fraction(2) ** frac - x)
        shift = v.frac - frac
        if shift > 31 or shift < -30:
            raise FixedPointError(f"alignment shift {shift} out of range for {v.name}")
        return Term(v, shift=shift, neg=neg), (_half_lsb(frac) if shift > 0 else Fraction(0))

    # ---- constructors --------------------------------------------------------------
    def load(self, arg: ArgSpec, i: int) -> Val:
        f = arg.frac[i]
        rng = Interval(Fraction(arg.ilo[i]) / Fraction(2) ** f, Fraction(arg.ihi[i]) / Fraction(2) ** f)
        v = Val(f"a_{arg.name}_{i}", arg.bits, f, arg.ilo[i], arg.ihi[i], rng, Fraction(0))
        op = Op("load", v, arg=arg.name, index=i, lo=arg.ilo[i], hi=arg.ihi[i])
        self._loads[id(v)] = op
        return self._emit(op)

    def _key(self, *parts) -> tuple:
        return tuple(id(p) if isinstance(p, Val) else p for p in parts)

    def add(self, items: list[tuple[int, Val | Fraction]]) -> Val:
        """sum(sign * item); items are values or exact constants."""
        key = self._key("add", *[x for it in sorted(items, key=lambda it: (
            it[0], id(it[1]) if isinstance(it[1], Val) else -1, str(it[1]))) for x in it])
        if key not in self._memo:
            self._memo[key] = self._add(items)
        return self._memo[key]

    def _terms_at(self, items, f: int) -> tuple:
        """The items as terms in format f: (terms, their rounding error, integer bounds of the
        sum, the lowest and highest bound of any partial sum in this order, 0 included)."""
        terms, rerr = [], Fraction(0)
        lo = hi = plo = phi = 0
        for sign, v in items:
            t, e = self._term(v, f, neg=sign < 0)
            terms.append(t)
            rerr += e
            tl, th = t.ibounds()
            lo, hi = lo + tl, hi + th
            plo, phi = min(plo, lo), max(phi, hi)
        return terms, rerr, (lo, hi), (plo, phi)

    def _add(self, items: list[tuple[int, Val | Fraction]]) -> Val:
        rng = Interval.point(0)
        err = Fraction(0)
        for sign, v in items:
            r = Interval.point(v) if isinstance(v, Fraction) else v.rng
            rng = rng + (r if sign > 0 else -r)
            err += 0 if isinstance(v, Fraction) else v.err
        vals = [v for _, v in items if isinstance(v, Val)]
        f = choose_frac(32, rng.mag + err)
        if vals:
            f = min(f, max(v.frac for v in vals))
        while True:
            terms, rerr, (lo, hi), (plo, phi) = self._terms_at(items, f)
            if C_RANGE[32][0] <= plo and phi <= C_RANGE[32][1] and max(-lo, hi) <= CAP[32]:
                break
            f -= 1
        if self.small16:
            small = self._add16(items, rng, err)
            if small is not None:
                return small
        d = Val(self._tmp(), 32, f, lo, hi, rng, err + rerr)
        self._add_items[id(d)] = (items, rng, err)
        return self._emit(Op("add", d, terms=tuple(terms)))

    def _add16(self, items, rng: Interval, err: Fraction, coarse: bool = False) -> Val | None:
        """The sum as an int16 value, if it fits one in a format no coarser than its
        finest int16 operand's (None otherwise). `coarse`: in the finest format int16 holds
        (each term rounded to it: the narrowing of an int32 sum of int16 values)."""
        f16 = [v.frac for _, v in items if isinstance(v, Val) and v.bits == 16]
        if not f16:
            return None
        try:
            f = min(max(f16), choose_frac(16, rng.mag + err + sum(
                (_half_lsb(v.frac - 1) for _, v in items if isinstance(v, Val)), Fraction(0))))
        except FixedPointError:
            return None
        if f < max(f16) and not coarse:
            return None
        terms, rerr, (lo, hi), (plo, phi) = self._terms_at(items, f)
        if max(-plo, phi) > CAP[16]:        # every partial sum fits int16 (C int may be 16 bits)
            return None
        name = self._tmp()
        for t in terms:
            if t.val is not None and t.val.name in self._products:
                self.wants[t.val.name] = max(self.wants.get(t.val.name, -99), f)
        return self._emit(Op("add", Val(name, 16, f, lo, hi, rng, err + rerr), terms=tuple(terms)))

    def narrow(self, v: Val) -> Val:
        if v.bits == 16:
            return v
        if id(v) in self._narrowed:
            return self._narrowed[id(v)]
        f = choose_frac(16, v.rng.mag + v.err)
        src = self._shl_src.get(v.name)
        if src is not None and v.frac - f == src[1]:
            # v is an int16 value shifted left by k and read in some format: narrowing by k
            # gives that int16 value's integer back, exactly (no code)
            d = Val(src[0].name, 16, f, src[0].ilo, src[0].ihi, v.rng, v.err)
            self._narrowed[id(v)] = d
            return d
        t, e = self._term(v, f)
        lo, hi = (max(min(x, 2**15 - 1), -2**15) for x in t.ibounds())
        d = Val(self._tmp(), 16, f, lo, hi, v.rng, v.err + e)
        self._narrowed[id(v)] = self._emit(Op("narrow", d, terms=(t,)))
        return d

    def _shl(self, v: Val, k: int) -> Val:
        """v * 2^k in a finer format (exact)."""
        d = Val(self._tmp(), 32, v.frac + k, v.ilo * 2**k, v.ihi * 2**k, v.rng, v.err)
        if v.bits == 16:
            self._shl_src[d.name] = (v, k)
        return self._emit(Op("add", d, terms=(Term(v, shift=-k),)))

    def _product(self, a: Val, b: Val | None, blit: int, bfrac: int, bint: tuple[int, int],
                 rng: Interval, err: Fraction) -> Val:
        site = self.n_products
        self.n_products += 1
        if a.bits == 32 and site in self.sites:
            # lossy: a's error grows by delta, the product's by delta (|b| + e_b)
            an = self.narrow(a)
            # |b| + e_b for a value; |c| + e_c <= |lit| / 2^fc + 2 e_c for a constant
            bmag = (b.rng.mag + b.err if b is not None
                    else Fraction(abs(blit) + 1) / Fraction(2) ** bfrac)
            err += (an.err - a.err) * bmag
            a = an
        if a.bits == 32 and choose_frac(16, a.rng.mag + a.err) >= a.frac:
            a = self.narrow(a)          # fits int16 without rounding: one 16x16 multiply
        kind = "mul16" if a.bits == 16 else "mul32x16"
        if kind == "mul32x16":
            self.wide_sites.append(site)
        pf = a.frac + bfrac
        f = choose_frac(32, rng.mag + err)
        if kind == "mul32x16" and pf - f < 15:
            # the 32x16 product rounds away >= 15 bits: move a into a finer format first
            k = 15 - (pf - f)
            while k > 0 and max(-a.ilo, a.ihi) * 2**k > CAP[32]:
                k -= 1
            if k > 0:
                a = self._shl(a, k)
                pf += k
        f = min(f, pf) if kind == "mul16" else min(f, pf - 15)
        while True:
            s = pf - f
            if s > (31 if kind == "mul16" else 45):
                f = pf - (31 if kind == "mul16" else 45)
                continue
            corners = [align(x * y, s) for x in (a.ilo, a.ihi) for y in bint]
            lo, hi = min(corners), max(corners)
            if max(-lo, hi) <= CAP[32]:
                break
            f -= 1
        self._products.add(f"t{self._n + 1}")
        h = self.hints.get(f"t{self._n + 1}")
        if self.small16 and kind == "mul16" and h is not None and h <= f and 0 < pf - h <= 31:
            # its one consumer is an int16 sum in Q(h): round straight to that format
            s16 = pf - h
            c16 = [align(x * y, s16) for x in (a.ilo, a.ihi) for y in bint]
            if max(-min(c16), max(c16)) <= CAP[16]:
                d = Val(self._tmp(), 16, h, min(c16), max(c16), rng, err + _half_lsb(h))
                return self._emit(Op(kind, d, a=a, b=b, blit=blit, shift=s16))
        d = Val(self._tmp(), 32, f, lo, hi, rng, err + (_half_lsb(f) if s > 0 else 0))
        if b is None and a.bits == 16 and blit > 0 and blit & (blit - 1) == 0:
            k = blit.bit_length() - 1 - s
            if k >= 0:                  # a * 2^k exactly (emit renders it as a shift)
                self._shl_src[d.name] = (a, k)
        return self._emit(Op(kind, d, a=a, b=b, blit=blit, shift=s))

    def scale(self, a: Val, c: Fraction) -> Val | Fraction:
        key = self._key("scale", a, c)
        if key not in self._memo:
            self._memo[key] = self._scale(a, c)
        return self._memo[key]

    def _scale(self, a: Val, c: Fraction) -> Val | Fraction:
        if c == 0:
            return Fraction(0)
        if c == 1:
            return a
        if c == -1:
            return self.add([(-1, a)])
        k = _pow2_exponent(c)
        if k is not None and FRAC_MIN <= a.frac - k <= FRAC_MAX:
            # multiply by 2^k: the same integer read in another Q format (no code)
            alias = Val(a.name, a.bits, a.frac - k, a.ilo, a.ihi,
                        a.rng.scale(abs(c)), a.err * abs(c))
            return alias if c > 0 else self.add([(-1, alias)])
        if (self.narrow16 and a.bits == 32
                and choose_frac(16, a.rng.mag + a.err) == a.frac - 1):
            # int16 loses one bit (its rounding error enters err below): one 16x16 multiply
            items = self._add_items.get(id(a)) if self.small16 else None
            if items is not None and all(v.bits == 16 for _, v in items[0] if isinstance(v, Val)):
                # a sum of int16 values: round each term to int16 instead (int16 code)
                if id(a) not in self._narrowed:
                    self._narrowed[id(a)] = self._add16(*items, coarse=True) or self.narrow(a)
                a = self._narrowed[id(a)]
            else:
                a = self.narrow(a)
        fc = choose_frac(16, abs(c))   # |c| 2^fc <= 32766, so |lit| <= 32766
        h = self.hints.get(f"t{self._n + 1}") if self.k16 and self.small16 else None
        if h is not None and a.bits == 16 and 0 < 16 + h - a.frac < fc:
            fc = 16 + h - a.frac
        lit = _round(c * Fraction(2) ** fc)
        ec = abs(c - Fraction(lit) / Fraction(2) ** fc)
        rng = a.rng.scale(c)
        err = a.rng.mag * ec + abs(c) * a.err + ec * a.err
        return self._product(a, None, lit, fc, (lit, lit), rng, err)

    def mul(self, a: Val, b: Val, square: bool = False) -> Val:
        key = self._key("mul", *sorted((a, b), key=id), square)
        if key not in self._memo:
            self._memo[key] = self._mul(a, b, square)
        return self._memo[key]

    def _mul(self, a: Val, b: Val, square: bool = False) -> Val:
        if a.bits == 32 and b.bits == 32 and a is not b:
            # narrow the side whose rounding costs less in the product
            cost_a = b.rng.mag * _half_lsb(choose_frac(16, a.rng.mag + a.err))
            cost_b = a.rng.mag * _half_lsb(choose_frac(16, b.rng.mag + b.err))
            if cost_a < cost_b:
                a, b = b, a
            b = self.narrow(b)
        elif a.bits == 32 and a is b:
            b = self.narrow(b)
        elif a.bits == 16 and b.bits == 32:
            a, b = b, a
        if square and a.bits == 16:
            b = a
        rng = a.rng.square() if square else a.rng * b.rng
        err = a.rng.mag * b.err + b.rng.mag * a.err + a.err * b.err
        return self._product(a, b, 0, b.frac, (b.ilo, b.ihi), rng, err)

    def minmax(self, kind: str, a: Val | Fraction, b: Val | Fraction) -> Val:
        if self.small16:
            tight = self._tight_load(kind, a, b)
            if tight is not None:
                return tight
        ra = Interval.point(a) if isinstance(a, Fraction) else a.rng
        rb = Interval.point(b) if isinstance(b, Fraction) else b.rng
        rng = ra.minimum(rb) if kind == "min" else ra.maximum(rb)
        vals = [v for v in (a, b) if isinstance(v, Val)]
        if self.small16:
            # a format wanted for this min/max (by its consumer) is wanted for its operands
            me = f"t{self._n + 1}"
            self._products.add(me)
            if me in self.hints:
                for v in vals:
                    if v.name in self._products:
                        self.wants[v.name] = max(self.wants.get(v.name, -99), self.hints[me])
        f = max(v.frac for v in vals)
        while True:
            ta, ea = self._term(a, f)
            tb, eb = self._term(b, f)
            (al, ah), (bl, bh) = ta.ibounds(), tb.ibounds()
            if max(-al, ah, -bl, bh) <= CAP[32]:
                break
            f -= 1
        lo, hi = (min(al, bl), min(ah, bh)) if kind == "min" else (max(al, bl), max(ah, bh))
        for v, t, (tl, th), (ol, oh) in ((a, ta, (al, ah), (bl, bh)), (b, tb, (bl, bh), (al, ah))):
            # proven not to act (v's integer is always the min/max): v's integer, no op; the
            # exact value is the min/max's (rng), within v's error of it (1-Lipschitz)
            if (isinstance(v, Val) and t.shift == 0 and not t.neg
                    and (th <= ol if kind == "min" else tl >= oh)):
                return Val(v.name, v.bits, v.frac, v.ilo, v.ihi, rng, v.err)
        err = max((0 if isinstance(a, Fraction) else a.err) + ea,
                  (0 if isinstance(b, Fraction) else b.err) + eb)
        bits = 32
        if (self.small16 and all(v.bits == 16 for v in vals)
                and max(-al, ah, -bl, bh) <= CAP[16] + 1 and f == max(v.frac for v in vals)):
            bits = 16
        d = Val(self._tmp(), bits, f, lo, hi, rng, err)
        return self._emit(Op(kind, d, terms=(ta, tb)))

    def _tight_load(self, kind: str, a, b) -> Val | None:
        """min/max of a loaded input and a constant is the same load with a tighter clamp:
        max(clip(x, lo, hi), c) = clip(x, max(lo, c), max(hi, c)), and likewise for min.
        (The first load is left to dead-code elimination if nothing else uses it.)"""
        if isinstance(a, Fraction):
            a, b = b, a
        if not (isinstance(a, Val) and isinstance(b, Fraction) and id(a) in self._loads):
            return None
        op = self._loads[id(a)]
        tb, eb = self._term(b, a.frac)
        if kind == "max":
            lo, hi = max(op.lo, tb.lit), max(op.hi, tb.lit)
        else:
            lo, hi = min(op.lo, tb.lit), min(op.hi, tb.lit)
        rb = Interval.point(b)
        rng = a.rng.minimum(rb) if kind == "min" else a.rng.maximum(rb)
        v = Val(self._tmp(), a.bits, a.frac, lo, hi, rng, max(a.err, eb))
        new = Op("load", v, arg=op.arg, index=op.index, lo=lo, hi=hi)
        self._loads[id(v)] = new
        return self._emit(new)

    def trig(self, kind: str, a: Val | Fraction) -> Val | Fraction:
        key = self._key(kind, a)
        if key not in self._memo:
            self._memo[key] = self._trig(kind, a)
        return self._memo[key]

    def _trig(self, kind: str, a: Val | Fraction) -> Val | Fraction:
        if isinstance(a, Fraction):    # constant argument: fold it exactly enough
            iv = sin_interval(Interval.point(a), 0 if kind == "sin" else 1)
            return (iv.lo + iv.hi) / 2
        if a.rng.mag + a.err >= sincos.ANGLE_LIMIT:
            raise FixedPointError(f"{self.name}: {kind} argument range {float(a.rng.lo):g}.."
                                  f"{float(a.rng.hi):g} exceeds +-8 rad; reduce the angle first")
        t, e = self._term(a, sincos.ANGLE_FRAC)
        rng = sin_interval(a.rng, 0 if kind == "sin" else 1)
        d = Val(self._tmp(), 32, sincos.OUT_FRAC, -2**sincos.OUT_FRAC, 2**sincos.OUT_FRAC, rng,
                a.err + e + sincos.SINCOS_ERR)
        return self._emit(Op(kind, d, terms=(t,)))

    # ---- SymPy -> IR -------------------------------------------------------------
    def expr(self, e: sympy.Expr) -> Val | Fraction:
        if e in self.env:
            return self.env[e]
        if e.is_Number:
            return _fraction(e)
        if isinstance(e, sympy.Symbol):
            raise FixedPointError(f"{self.name}: symbol {e} is not an input")
        if isinstance(e, sympy.Add):
            # SymPy distributes k*(a - b) into k*a - k*b: regroup terms by |k| so that
            # each constant is applied once (one multiply, one rounding)
            items, groups = [], {}
            for arg in e.args:
                c, rest = arg.as_coeff_Mul()
                if rest.is_Number:
                    items.append((1, self.expr(arg)))
                elif abs(c) == 1:
                    items.append((1 if c > 0 else -1, self.expr(rest)))
                else:
                    groups.setdefault(abs(c), []).append((1 if c > 0 else -1, rest))
            for k, members in groups.items():
                if len(members) == 1:
                    sign, rest = members[0]
                    items.append((1, self.expr(sign * k * rest)))
                    continue
                inner = [(sign, self.expr(rest)) for sign, rest in members]
                inner_c = sum((sg * v for sg, v in inner if isinstance(v, Fraction)), Fraction(0))
                inner_v = [(sg, v) for sg, v in inner if isinstance(v, Val)]
                if not inner_v:
                    items.append((1, _fraction(k) * inner_c))
                    continue
                if len(inner_v) == 1 and inner_c == 0:
                    summed = inner_v[0][1] if inner_v[0][0] > 0 else self.add(inner_v)
                else:
                    summed = self.add(inner_v + ([(1, inner_c)] if inner_c else []))
                items.append((1, self.scale(summed, _fraction(k))))
            consts = sum((v for _, v in items if isinstance(v, Fraction)), Fraction(0))
            vals = [(s, v) for s, v in items if isinstance(v, Val)]
            if not vals:
                return consts
            if len(vals) == 1 and vals[0][0] > 0 and consts == 0:
                return vals[0][1]
            return self.add(vals + ([(1, consts)] if consts != 0 else []))
        if isinstance(e, sympy.Mul):
            c, factors = e.as_coeff_mul()
            acc: Val | Fraction = _fraction(c)
            vals = []
            for fct in factors:
                v = self.expr(fct)
                if isinstance(v, Fraction):
                    acc = acc * v
                else:
                    vals.append(v)
            if not vals:
                return acc
            p = vals[0]
            for v in vals[1:]:
                p = self.mul(p, v)
            return self.scale(p, acc)
        if isinstance(e, sympy.Pow):
            base, n = e.args
            if not (n.is_Integer and int(n) >= 1):
                raise FixedPointError(f"{self.name}: {e}: only positive integer powers are "
                                      "supported (no run-time division; fold constants)")
            b = self.expr(base)
            if isinstance(b, Fraction):
                return b ** int(n)
            p = self.mul(b, b, square=True) if int(n) >= 2 else b
            for _ in range(int(n) - 2):
                p = self.mul(p, b)
            return p
        if isinstance(e, (sympy.sin, sympy.cos)):
            return self.trig("sin" if isinstance(e, sympy.sin) else "cos", self.expr(e.args[0]))
        if isinstance(e, (sympy.Min, sympy.Max)):
            kind = "min" if isinstance(e, sympy.Min) else "max"
            args = [self.expr(a) for a in e.args]
            acc = args[0]
            for v in args[1:]:
                if isinstance(acc, Fraction) and isinstance(v, Fraction):
                    acc = min(acc, v) if kind == "min" else max(acc, v)
                else:
                    acc = self.minmax(kind, acc, v)
            return acc
        raise NotImplementedError(
            f"{self.name}: cannot lower {type(e).__name__} ({e}) to fixed point; supported: "
            "+, *, integer powers, sin, cos, Min, Max of inputs and rational constants")

    def store(self, out: ArgSpec, i: int, v: Val | Fraction) -> None:
        if self.small16 and isinstance(v, Val) and v.name in self._products and out.bits == 16:
            self.wants[v.name] = max(self.wants.get(v.name, -99), out.frac[i])
        t, _ = self._term(v, out.frac[i])
        self._emit(Op("store", None, terms=(t,), arg=out.name, index=i, ctype=out.ctype,
                      lo=out.ilo[i], hi=out.ihi[i],
                      note=f"Q{out.frac[i]}, err <= {float(out.err[i]):.3g}"))


def _in_args(fn, in_specs: dict, fracs: dict) -> list[ArgSpec]:
    args = []
    for a in fn.inputs:
        if a.name not in in_specs:
            raise FixedPointError(f"{fn.name}: no range for input '{a.name}'")
        sp = in_specs[a.name]
        if len(sp.lo) != len(a.symbols) or len(sp.hi) != len(a.symbols):
            raise FixedPointError(f"{fn.name}.{a.name}: range has {len(sp.lo)} elements, "
                                  f"the argument {len(a.symbols)}")
        fr, ilo, ihi = [], [], []
        for i in range(len(a.symbols)):
            lo, hi = Fraction(sp.lo[i]), Fraction(sp.hi[i])
            f = fracs.get((a.name, i), choose_frac(sp.bits, max(abs(lo), abs(hi))))
            fr.append(f)
            ilo.append(_ceil(lo * Fraction(2) ** f))
            ihi.append(_floor(hi * Fraction(2) ** f))
        args.append(ArgSpec(a.name, sp.bits, fr, ilo, ihi, doc=getattr(a, "doc", "")))
    return args


def _out_format(sp: OutSpec, i: int, v: Val | Fraction) -> tuple[int, int, int, Fraction]:
    """(frac, ilo, ihi, error bound) for one output element: the finest format whose
    LSB is at least half the proven error (bound <= 2 LSB)."""
    rng = Interval.point(v) if isinstance(v, Fraction) else v.rng
    err0 = Fraction(0) if isinstance(v, Fraction) else v.err
    lo, hi = rng.lo, rng.hi
    clo = Fraction(sp.clamp_lo[i]) if sp.clamp_lo is not None else None
    chi = Fraction(sp.clamp_hi[i]) if sp.clamp_hi is not None else None
    lo_c, hi_c = (clo is not None and clo > lo), (chi is not None and chi < hi)
    lo, hi = (clo if lo_c else lo), (chi if hi_c else hi)
    if lo > hi:
        raise FixedPointError(f"empty output range [{float(lo)}, {float(hi)}]")
    vf = v.frac if isinstance(v, Val) else FRAC_MAX
    f = choose_frac(sp.bits, max(abs(lo), abs(hi)))
    while True:
        e = err0 + (_half_lsb(f) if f < vf else 0)
        if e <= 2 * Fraction(2) ** -f:
            break
        f -= 1
    scale = Fraction(2) ** f
    ilo = _ceil(lo * scale) if lo_c else _floor(lo * scale)
    ihi = _floor(hi * scale) if hi_c else _ceil(hi * scale)
    return f, ilo, ihi, e


def _has_division(e) -> bool:
    return any(isinstance(p, sympy.Pow) and p.exp.is_negative and not p.base.is_Number
               for p in sympy.preorder_traversal(e))


def _without_division(e: sympy.Expr) -> sympy.Expr:
    """Remove removable run-time divisions, exactly: e.g. (cos(a)^2 - 1)/sin(a) -> -sin(a).

    Rewrites cos^2 as 1 - sin^2 and cancels; anything still divided is left for the lowering
    to reject with an actionable error."""
    if not _has_division(e):
        return e
    w = sympy.Wild("w")
    r = sympy.cancel(sympy.expand(e).replace(sympy.cos(w) ** 2, 1 - sympy.sin(w) ** 2))
    return r if not _has_division(r) else e


def _count(exprs) -> int:
    return int(sum(sympy.count_ops(e) for e in exprs))


def _dead_code(ops: list[Op]) -> list[Op]:
    """Drop ops whose value nothing uses (stores are the roots)."""
    while True:
        used = set()
        for op in ops:
            used.update(t.val.name for t in op.terms if t.val is not None)
            used.update(v.name for v in (op.a, op.b) if v is not None)
        keep = [op for op in ops if op.dst is None or op.dst.name in used]
        if len(keep) == len(ops):
            return ops
        ops = keep


def _operands(op: Op) -> list[str]:
    return ([t.val.name for t in op.terms if t.val is not None]
            + [v.name for v in (op.a, op.b) if v is not None])


def _schedule(ops: list[Op]) -> list[Op]:
    """Each value computed just before its first use (depth first from the stores, in
    their order; operands in order), the stores last, in their order. Same values (every
    op is pure and every load comes before every store, so an output array that aliases
    an input is still read first), shorter live ranges: fewer registers for sdcc to save."""
    prod = {op.dst.name: op for op in ops if op.dst is not None}
    seen: set[int] = set()
    out: list[Op] = []

    def visit(op: Op) -> None:
        if id(op) in seen:
            return
        seen.add(id(op))
        for n in _operands(op):
            visit(prod[n])
        out.append(op)

    stores = [op for op in ops if op.kind == "store"]
    for st in stores:
        for n in _operands(st):
            visit(prod[n])
    return out + stores


_PREPARED: dict[int, tuple] = {}


def _prepared(fn) -> tuple:
    """(exprs, used symbols, cse replacements, reduced exprs) of fn, computed once per
    lower_function call (fn is immutable meanwhile)."""
    key = id(fn)
    if key not in _PREPARED or _PREPARED[key][0] is not fn:
        exprs = [_without_division(sympy.sympify(e)) for o in fn.outputs for e in o.exprs]
        used = set().union(*(sympy.sympify(e).free_symbols for e in exprs)) if exprs else set()
        repl, reduced = sympy.cse(exprs, order="canonical")
        _PREPARED.clear()
        _PREPARED[key] = (fn, (exprs, used, repl, reduced))
    return _PREPARED[key][1]


def _lower_once(fn, in_specs, out_specs, fracs, narrow16=False, small16=False, hints=None,
                sites=frozenset(), k16=False):
    low = _Lowering(fn.name, narrow16, small16, hints, sites, k16)
    inputs = _in_args(fn, in_specs, fracs)
    exprs, used, repl, reduced = _prepared(fn)
    unused = []
    for arg, a in zip(inputs, fn.inputs):
        if not any(s in used for s in a.symbols):
            unused.append(arg.name)
        for i, s in enumerate(a.symbols):
            if s in used:
                low.env[s] = low.load(arg, i)
    for sym, sub in repl:
        low.env[sym] = low.expr(sub)
    vals = [low.expr(e) for e in reduced]
    outputs, k, wanted = [], 0, {}
    for o in fn.outputs:
        if o.name not in out_specs:
            raise FixedPointError(f"{fn.name}: no format rule for output '{o.name}'")
        sp = out_specs[o.name]
        spec = ArgSpec(o.name, sp.bits, [], [], [], doc=getattr(o, "doc", ""))
        src = next((a for a in inputs if a.name == sp.feedback), None) if sp.feedback else None
        if sp.feedback and (src is None or src.bits != sp.bits or src.size != len(o.exprs)):
            raise FixedPointError(f"{fn.name}.{o.name}: feedback input '{sp.feedback}' missing "
                                  "or of another shape/container")
        for i in range(len(o.exprs)):
            v = vals[k + i]
            f, ilo, ihi, e = _out_format(sp, i, v)
            if src is not None:
                wanted[(src.name, i)] = f
                f, ilo, ihi = src.frac[i], src.ilo[i], src.ihi[i]
                vf = v.frac if isinstance(v, Val) else FRAC_MAX
                e = (0 if isinstance(v, Fraction) else v.err) + (_half_lsb(f) if f < vf else 0)
            spec.frac.append(f)
            spec.ilo.append(ilo)
            spec.ihi.append(ihi)
            spec.err.append(e)
        for i in range(len(o.exprs)):
            low.store(spec, i, vals[k + i])
        k += len(o.exprs)
        outputs.append(spec)
    low.ops = _schedule(_dead_code(low.ops))
    kinds = {}
    for op in low.ops:
        kinds[op.kind] = kinds.get(op.kind, 0) + 1
    stats = {"naive_ops": _count(exprs),
             "cse_ops": _count([s for _, s in repl] + list(reduced)),
             "cse_subexpressions": len(repl),
             "ir_ops": len(low.ops), "ir_kinds": dict(sorted(kinds.items()))}
    prog = Program(fn.name, getattr(fn, "doc", ""), inputs, outputs, low.ops, unused, stats)
    prog.wants = low.wants
    prog.wide_sites = low.wide_sites
    return prog, wanted


def _formats(prog: Program) -> tuple:
    return tuple((a.name, tuple(a.frac)) for a in list(prog.inputs) + list(prog.outputs))


#: Rough PIC18 instruction cycles per op (sdcc 4.2 pic16, MULWF multiplies, from the PIL
#: asm), only to rank lowerings of one function against each other.
def _cost(p: Program) -> int:
    c = 0
    for op in p.ops:
        w = op.dst.bits if op.dst is not None else 16
        if op.kind == "mul32x16":
            c += 150
        elif op.kind == "mul16" and op.b is None and w == 16:
            c += 38 + 3 * max(op.shift - 16, 0)      # inline MULLW, then s - 16 bit shifts
        elif op.kind == "mul16":
            c += (45 if op.b is None else 85) + (0 if w == 16 else 20)
        elif op.kind in ("sin", "cos"):
            c += 400
        elif op.kind in ("add", "narrow", "store"):
            c += sum((5 if w == 16 else 10) + (15 if t.shift else 0) for t in op.terms)
        else:
            c += 8 if w == 16 else 16
    return c


def _meets_bounds(p: Program) -> bool:
    """Every output bound <= 2 LSB of its format and <= 1 % of its range."""
    # 2^-f as an exact Fraction: f may be negative (FRAC_MIN), where 2**f is a float
    return all(e <= 2 / Fraction(2) ** f and e <= Fraction(ihi - ilo) / Fraction(2) ** f / 100
               for o in p.outputs for f, ilo, ihi, e in zip(o.frac, o.ilo, o.ihi, o.err))


def lower_function(fn, in_specs: dict[str, InSpec], out_specs: dict[str, OutSpec]) -> Program:
    """Lower one generated function (duck-typed GenFunction) to a checked IR Program.

    Lowered several ways: exactly as before (the reference), with int16 narrowing (one bit
    lost) of 32-bit operands of constant products, so they become single 16x16 products,
    and with that plus int16 values (`small16`: sums, min/max and constant products held in
    int16 where they fit; products round straight to their consumer's format). A variant
    is taken only if every input and output keeps the reference's Q format, every output
    bound is <= 2 LSB and <= 1 % of its range, and it is cheaper (fewer 32x16 products,
    then `_cost`)."""
    base = _lower_fixed(fn, in_specs, out_specs, False)
    best, mode = base, (False, False)
    n32 = lambda p: sum(op.kind == "mul32x16" for op in p.ops)

    def better(alt: Program, than: Program) -> bool:
        return (_formats(alt) == _formats(base) and _meets_bounds(alt)
                and (n32(alt), _cost(alt)) < (n32(than), _cost(than)))

    for m in ((True, False), (True, True), (True, True, True)):
        try:
            alt = _lower_fixed(fn, in_specs, out_specs, *m)
        except FixedPointError:
            continue
        if better(alt, best):
            best, mode = alt, m
    # then narrow 32x16 products' int32 operands to int16 (16x16 products), one product at a
    # time wherever every bound and Q format still holds: greedy, the products that alone
    # use least of the outputs' error budget first
    def slack_used(p: Program) -> Fraction:
        return max(e * Fraction(2) ** f / 2 for o in p.outputs for f, e in zip(o.frac, o.err))

    ranked = []
    for site in best.wide_sites:
        try:
            alt = _lower_fixed(fn, in_specs, out_specs, *mode, sites=frozenset({site}))
        except FixedPointError:
            continue
        if better(alt, best):
            ranked.append((slack_used(alt), site))
    sites: frozenset = frozenset()
    for _, site in sorted(ranked):
        try:
            alt = _lower_fixed(fn, in_specs, out_specs, *mode, sites=sites | {site})
        except FixedPointError:
            continue
        if better(alt, best):
            best, sites = alt, sites | {site}
    return best


def _lower_fixed(fn, in_specs, out_specs, narrow16: bool, small16: bool = False,
                 k16: bool = False, sites: frozenset = frozenset()) -> Program:
    fracs: dict = {}
    hints: dict = {}
    for _ in range(8):
        prog, wanted = _lower_once(fn, in_specs, out_specs, fracs, narrow16, small16, hints,
                                   sites, k16)
        cur = {(a.name, i): a.frac[i] for a in prog.inputs for i in range(a.size)}
        worse = {key: f for key, f in wanted.items() if f < cur[key]}
        if not worse and (not small16 or prog.wants == hints):
            return prog
        fracs.update(worse)
        if small16:
            hints = prog.wants
    raise FixedPointError(f"{fn.name}: feedback formats did not converge")
