"""sin/cos by table lookup with linear interpolation, and its proven error bound.

Method: the angle, in radians as a Q27 int32 (|a| < 8 rad, plus pi/2 for cos), is
reduced to [-pi, pi] by at most two conditional +-2 pi steps, folded to [0, pi/2] by
sin(-t) = -sin(t) and sin(pi - t) = sin(t), and looked up in a 404-entry Q29 int32 table
of sin(i / 256), i = 0..403 (1.6 KB), with linear interpolation on the next 15 bits of
the angle (one 32x16 product). The result is an int32 Q29 value: +-1 is exact, and the
error (~2e-6, interpolation-dominated) is 25x below what a Q15 result could reach.
No multiply by 1/(2 pi) is needed because the table step is a power of two in radians.

The same steps are written once in C (templates/wmr_control.c.jinja) and once in Python
(`sin_q29` below); the bit-exact tests compare the two on every table segment.
"""

from __future__ import annotations

from fractions import Fraction

import mpmath
import numpy as np

from .interval import PI, _mp_fraction

ANGLE_FRAC = 27                      # Q27 radians at the input of the core
OUT_FRAC = 29                        # Q29 result (int32)
STEP_BITS = 8                        # table step 2^-8 rad
INTERP_BITS = 15                     # interpolation fraction, Q15
_LOW_BITS = ANGLE_FRAC - STEP_BITS - INTERP_BITS   # 4 angle bits dropped (truncated)
TABLE_LEN = 404                      # covers idx + 1 for t <= pi/2


def _round_half_up(x: Fraction) -> int:
    return (x + Fraction(1, 2)).__floor__()


PI_Q = _round_half_up(PI * 2**ANGLE_FRAC)
TWO_PI_Q = _round_half_up(2 * PI * 2**ANGLE_FRAC)
HALF_PI_Q = _round_half_up(PI / 2 * 2**ANGLE_FRAC)
ANGLE_LIMIT = Fraction(8)            # |angle| the core accepts (before the cos +pi/2)


def _table() -> tuple[list[int], Fraction]:
    """Q29 entries of sin(i / 256) and the largest |entry/2^29 - sin(i/256)|, rounded up."""
    entries, worst = [], Fraction(0)
    with mpmath.workdps(40):
        for i in range(TABLE_LEN):
            s = _mp_fraction(mpmath.sin(mpmath.mpf(i) / 2**STEP_BITS))
            q = _round_half_up(s * 2**OUT_FRAC)
            entries.append(q)
            worst = max(worst, abs(Fraction(q, 2**OUT_FRAC) - s))
    return entries, worst + Fraction(1, 10**30)


TABLE, TABLE_ERR = _table()
assert PI_Q - HALF_PI_Q <= HALF_PI_Q and (HALF_PI_Q >> (ANGLE_FRAC - STEP_BITS)) + 1 < TABLE_LEN


def _const_err() -> Fraction:
    # two +-2pi reductions, one fold (pi - t) and, for cos, the +pi/2 shift
    return (2 * abs(Fraction(TWO_PI_Q, 2**ANGLE_FRAC) - 2 * PI)
            + abs(Fraction(PI_Q, 2**ANGLE_FRAC) - PI)
            + abs(Fraction(HALF_PI_Q, 2**ANGLE_FRAC) - PI / 2) + Fraction(1, 10**30))


#: Proven bound on |sin_q29(a)/2^29 - sin(a/2^27)| (and the same for cos):
#: table quantisation + interpolation h^2/8 + interpolation rounding + dropped angle bits
#: + quantised pi constants.
SINCOS_ERR = (TABLE_ERR + Fraction(1, 8) * Fraction(1, 2**STEP_BITS) ** 2
              + Fraction(1, 2**(OUT_FRAC + 1)) + Fraction(1, 2**(ANGLE_FRAC - _LOW_BITS))
              + _const_err())

_TABLE_NP = np.array(TABLE, dtype=np.int64)


def sin_q29(a, cosine: bool = False):
    """Bit-exact model of wmr_sin_q29 / wmr_cos_q29 on int arrays (Q27 in, Q29 out)."""
    t = np.asarray(a, dtype=object if np.asarray(a).dtype == object else np.int64)
    if cosine:
        t = t + HALF_PI_Q
    for _ in range(2):
        t = np.where(t > PI_Q, t - TWO_PI_Q, np.where(t < -PI_Q, t + TWO_PI_Q, t))
    neg = t < 0
    t = np.where(neg, -t, t)
    t = np.where(t > HALF_PI_Q, PI_Q - t, t)
    idx = (t >> (ANGLE_FRAC - STEP_BITS)).astype(np.int64)
    frac = (t >> _LOW_BITS) & (2**INTERP_BITS - 1)
    lo = _TABLE_NP[idx]
    d = _TABLE_NP[idx + 1] - lo          # wmr_mul32x16_rshr(d, frac, 15) in C (exact rounding)
    y = lo + ((d * frac + 2**(INTERP_BITS - 1)) >> INTERP_BITS)
    return np.where(neg, -y, y)
