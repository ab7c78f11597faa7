"""Rigorous real intervals on exact rationals (the range analysis of the lowering).

Every bound is a `fractions.Fraction`, so +, - and * are exact. sin and cos are the only
transcendental enclosures: they use mpmath at 40 digits and widen each endpoint by 1e-30,
and they include +-1 whenever an extremum might lie inside the interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import mpmath

_CTX = mpmath.mp.clone() if hasattr(mpmath.mp, "clone") else mpmath.mp
_PAD = Fraction(1, 10**30)


def _mp_fraction(x) -> Fraction:
    """An mpf as an exact Fraction (mpf values are binary, so this is exact)."""
    sign, man, exp, _ = mpmath.mpf(x)._mpf_
    if not man and exp:
        raise ValueError(f"not a finite number: {x}")
    return (-1) ** sign * Fraction(int(man)) * (Fraction(2) ** int(exp))


with mpmath.workdps(40):
    PI = _mp_fraction(mpmath.pi)          # pi to ~130 bits
PI_LO, PI_HI = PI - _PAD, PI + _PAD       # a rigorous enclosure of pi


@dataclass(frozen=True)
class Interval:
    lo: Fraction
    hi: Fraction

    def __post_init__(self):
        if self.lo > self.hi:
            raise ValueError(f"empty interval [{self.lo}, {self.hi}]")

    @staticmethod
    def point(v) -> "Interval":
        v = Fraction(v)
        return Interval(v, v)

    @property
    def mag(self) -> Fraction:
        """max |x| over the interval."""
        return max(abs(self.lo), abs(self.hi))

    def __add__(self, o: "Interval") -> "Interval":
        return Interval(self.lo + o.lo, self.hi + o.hi)

    def __neg__(self) -> "Interval":
        return Interval(-self.hi, -self.lo)

    def __sub__(self, o: "Interval") -> "Interval":
        return self + (-o)

    def __mul__(self, o: "Interval") -> "Interval":
        c = (self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
        return Interval(min(c), max(c))

    def scale(self, c: Fraction) -> "Interval":
        return self * Interval.point(c)

    def square(self) -> "Interval":
        """x*x with the same x: never negative (tighter than self * self)."""
        if self.lo >= 0:
            return Interval(self.lo ** 2, self.hi ** 2)
        if self.hi <= 0:
            return Interval(self.hi ** 2, self.lo ** 2)
        return Interval(Fraction(0), self.mag ** 2)

    def minimum(self, o: "Interval") -> "Interval":
        return Interval(min(self.lo, o.lo), min(self.hi, o.hi))

    def maximum(self, o: "Interval") -> "Interval":
        return Interval(max(self.lo, o.lo), max(self.hi, o.hi))

    def intersect(self, o: "Interval") -> "Interval":
        return Interval(max(self.lo, o.lo), min(self.hi, o.hi))

    def widen(self, e: Fraction) -> "Interval":
        return Interval(self.lo - e, self.hi + e)

    def outward(self, bits: int = 96) -> "Interval":
        """Round the bounds outward to multiples of 2^-bits (keeps Fractions small)."""
        q = 2**bits
        return Interval(Fraction((self.lo * q).__floor__(), q), Fraction((self.hi * q).__ceil__(), q))


def _sin_point(x: Fraction) -> tuple[Fraction, Fraction]:
    with mpmath.workdps(40):
        s = _mp_fraction(mpmath.sin(mpmath.mpf(x.numerator) / x.denominator))
    return s - _PAD, s + _PAD


def _may_contain(iv: Interval, phase: Fraction) -> bool:
    """Could phase + 2 pi k lie in iv for some integer k (conservatively)?"""
    # k range from floats, widened by one on each side, then checked with exact bounds
    k0 = math.floor((float(iv.lo) - float(phase)) / (2 * math.pi)) - 1
    k1 = math.ceil((float(iv.hi) - float(phase)) / (2 * math.pi)) + 1
    for k in range(k0, k1 + 1):
        p_lo = phase + 2 * k * (PI_LO if k >= 0 else PI_HI)
        p_hi = phase + 2 * k * (PI_HI if k >= 0 else PI_LO)
        if p_hi >= iv.lo and p_lo <= iv.hi:
            return True
    return False


def sin_interval(iv: Interval, phase_quarters: int = 0) -> Interval:
    """Enclosure of sin(x + phase_quarters * pi/2) for x in iv (cos is phase 1)."""
    one = Fraction(1)
    if iv.hi - iv.lo >= 2 * PI_LO:
        return Interval(-one, one)
    shift = phase_quarters * PI / 2
    shifted = Interval(iv.lo + shift, iv.hi + shift)
    lo_pair = _sin_point(shifted.lo)
    hi_pair = _sin_point(shifted.hi)
    lo = min(lo_pair[0], hi_pair[0])
    hi = max(lo_pair[1], hi_pair[1])
    # widen by the error of `shift` (PI is not exact)
    slack = abs(Fraction(phase_quarters, 2)) * (PI_HI - PI_LO) * 2
    lo, hi = lo - slack, hi + slack
    if _may_contain(shifted.widen(slack), PI / 2):
        hi = one
    if _may_contain(shifted.widen(slack), -PI / 2):
        lo = -one
    return Interval(max(lo, -one), min(hi, one)).outward()
