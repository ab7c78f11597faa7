"""derive.checks.trig_reduce / is_zero, the decision procedure behind every symbolic check,
on known identities and non-identities (including ones a numeric test at one point, or
with a float tolerance, gets wrong)."""

from __future__ import annotations

import math

import pytest
import sympy as sp

from derive.checks import is_zero, trig_reduce

a, b, x, l = sp.symbols("a b x l", real=True)
t = sp.Symbol("t")
phi = sp.Function("phi")(t)
s, c = sp.sin, sp.cos

IDENTITIES = {
    "pythagoras": s(a) ** 2 + c(a) ** 2 - 1,
    "pythagoras, scaled and squared": (l * s(a) ** 2 + l * c(a) ** 2) ** 2 - l ** 2,
    "double angle, sine": s(2 * a) - 2 * s(a) * c(a),
    "double angle, cosine": c(2 * a) - (c(a) ** 2 - s(a) ** 2),
    "angle sum": s(a + b) - (s(a) * c(b) + c(a) * s(b)),
    "angle difference": c(a - b) - (c(a) * c(b) + s(a) * s(b)),
    "product to sum": s(a) * s(b) - (c(a - b) - c(a + b)) / 2,
    "product of rotations": (sp.Matrix([[c(a), -s(a)], [s(a), c(a)]])
                             * sp.Matrix([[c(b), -s(b)], [s(b), c(b)]])
                             - sp.Matrix([[c(a + b), -s(a + b)], [s(a + b), c(a + b)]])),
    "rational (removable division)": (1 - c(a) ** 2) / s(a) - s(a),
    "fourth powers": s(a) ** 4 - c(a) ** 4 - (s(a) ** 2 - c(a) ** 2),
    "time derivative (chain rule)": (sp.diff(s(phi) ** 2, t) - 2 * s(phi) * c(phi) * sp.diff(phi, t)),
    "functions of t": s(phi) ** 2 + c(phi) ** 2 - 1,
    # float evaluation of this one gives ~1e4 at most points (cancellation of 1e20 terms)
    "large cancelling terms": 10 ** 20 * (s(x) ** 2 + c(x) ** 2) - 10 ** 20,
}

NON_IDENTITIES = {
    # zero at x = pi/4, where a one-point numeric test might probe
    "sin - cos": s(x) - c(x),
    "sin^2 - cos^2": s(x) ** 2 - c(x) ** 2,
    # zero at x = 0 (and at every multiple of pi)
    "sin 2x - 2 sin x": s(2 * x) - 2 * s(x),
    "wrong-sign double angle": c(2 * x) - (s(x) ** 2 - c(x) ** 2),
    # within 1e-30 of zero everywhere: any float tolerance calls it zero
    "tiny offset": s(x) ** 2 + c(x) ** 2 - 1 + sp.Rational(1, 10 ** 30),
    "tiny symbolic term": s(x) ** 2 + c(x) ** 2 - 1 + x / 10 ** 30,
    "wrong sign of a product": s(a + b) - (s(a) * c(b) - c(a) * s(b)),
    "one entry of a matrix": sp.Matrix([[s(a) ** 2 + c(a) ** 2 - 1, 0], [0, sp.Rational(1, 7)]]),
    "derivative dropped": sp.diff(s(phi) ** 2, t) - 2 * s(phi) * c(phi),
}


@pytest.mark.parametrize("name", list(IDENTITIES))
def test_identity_is_zero(name):
    assert is_zero(IDENTITIES[name]), f"{name}: {trig_reduce(IDENTITIES[name])}"


@pytest.mark.parametrize("name", list(NON_IDENTITIES))
def test_non_identity_is_not_zero(name):
    assert not is_zero(NON_IDENTITIES[name]), name


def test_one_point_numeric_checks_would_be_wrong():
    """The non-identities above vanish at the points a naive test would pick."""
    at = {"sin - cos": math.pi / 4, "sin^2 - cos^2": math.pi / 4, "sin 2x - 2 sin x": 0.0}
    for name, x0 in at.items():
        assert abs(float(NON_IDENTITIES[name].subs(x, x0))) < 1e-15, name
    assert float(NON_IDENTITIES["tiny offset"].subs(x, 0.3).evalf(15)) < 1e-15
    assert abs(float(IDENTITIES["large cancelling terms"].subs(x, sp.Float(0.3, 15)).evalf(15))) > 0


def test_canonical_form():
    """Remainders modulo sin^2 + cos^2 - 1 are unique: sin^2 is written 1 - cos^2."""
    assert sp.expand(trig_reduce(s(a) ** 2) - (1 - c(a) ** 2)) == 0
    assert sp.expand(trig_reduce(s(a) ** 3) - (s(a) - s(a) * c(a) ** 2)) == 0
    assert trig_reduce(sp.Integer(0)) == 0 and trig_reduce(sp.Rational(3, 2)) == sp.Rational(3, 2)
    assert trig_reduce(sp.zeros(2)).is_zero_matrix
