"""Symbolic checks: every derivation step records what it proved, for the report and the tests."""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp


class DerivationError(RuntimeError):
    """A symbolic check that must hold did not: the model or a law is wrong."""


@dataclass(frozen=True)
class Check:
    """One symbolic check: what was claimed, the residual that had to vanish, and the outcome."""

    step: str
    claim: str
    latex: str
    passed: bool


@dataclass(frozen=True)
class Difference:
    """A printed equation of the paper that fails its check, with the corrected form."""

    eq: str
    printed: str
    correct: str
    evidence: str


@dataclass
class Log:
    """Checks and paper differences collected along the derivation."""

    checks: list[Check] = field(default_factory=list)
    differences: list[Difference] = field(default_factory=list)

    def zero(self, step: str, claim: str, residual, latex: str = "") -> None:
        """Record that `residual` is identically zero (a matrix: every entry); raise otherwise."""
        ok = is_zero(residual)
        self.checks.append(Check(step, claim, latex, ok))
        if not ok:
            raise DerivationError(f"{step}: {claim} fails, residual {trig_reduce(residual)}")

    def true(self, step: str, claim: str, cond: bool, latex: str = "") -> None:
        """Record a boolean fact established symbolically; raise if it is false."""
        self.checks.append(Check(step, claim, latex, bool(cond)))
        if not cond:
            raise DerivationError(f"{step}: {claim} fails")

    def differs(self, eq: str, printed, correct, evidence: str) -> None:
        """Record a printed equation that is wrong; its check must show a non-zero residual."""
        self.differences.append(Difference(eq, _tex(printed), _tex(correct), evidence))


def _tex(e) -> str:
    return e if isinstance(e, str) else sp.latex(e)


def trig_reduce(expr):
    """Canonical form of a rational function of sines and cosines (scalar or matrix).

    sympy.simplify is heuristic and slow on the controller residuals (minutes). This is a
    decision procedure instead: expand angle sums, write sin(a), cos(a) as s_a, c_a, and
    take the polynomial remainder of the numerator modulo s_a^2 + c_a^2 - 1 in s_a. The
    remainder is unique in the basis {1, s_a} over polynomials in c_a, so a residual is
    identically zero exactly when its reduced numerator is the zero polynomial.
    """
    if hasattr(expr, "shape"):
        return sp.Matrix(expr).applyfunc(trig_reduce)
    num, den = sp.fraction(sp.together(sp.expand_trig(sp.sympify(expr))))
    num = sp.expand(num)
    args = sorted({f.args[0] for f in num.atoms(sp.sin, sp.cos)}, key=sp.default_sort_key)
    subs, rels = {}, []
    for i, a in enumerate(args):
        s_, c_ = sp.Dummy(f"s{i}"), sp.Dummy(f"c{i}")
        subs.update({sp.sin(a): s_, sp.cos(a): c_})
        rels.append((s_, c_))
    poly = sp.expand(num.xreplace(subs))
    for s_, c_ in rels:
        poly = sp.expand(sp.rem(poly, s_**2 + c_**2 - 1, s_))
    back = {v: k for k, v in subs.items()}
    return poly.xreplace(back) / den


def is_zero(expr) -> bool:
    """True when expr (scalar or matrix) is identically zero, decided by trig_reduce."""
    r = trig_reduce(expr)
    return bool(r.is_zero_matrix) if hasattr(r, "is_zero_matrix") else r == 0
