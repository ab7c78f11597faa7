"""The derivation report (derivation.md): each step's equations, every check, the paper's errors."""

from __future__ import annotations

from pathlib import Path

import jinja2
import sympy as sp

from . import kinematics as kin
from .functions import Derivation, parameter_values
from .robot import Robot

TEMPLATES = Path(__file__).parent / "templates"


def environment() -> jinja2.Environment:
    """The one jinja environment of derive/ (strict, whitespace-controlled)."""
    return jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), undefined=jinja2.StrictUndefined,
                              trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)


def _tex(e) -> str:
    """LaTeX with time derivatives as dots and time arguments dropped: phi(t) -> phi."""
    if isinstance(e, sp.Basic):
        dots = {}
        for der in sorted(e.atoms(sp.Derivative), key=lambda a: -a.derivative_count):
            f, n = der.expr, der.derivative_count
            dots[der] = sp.Symbol(("\\ddot" if n == 2 else "\\dot") + "{" + _tex(f) + "}")
        e = e.xreplace(dots)
    return sp.latex(e).replace(r"{\left(t \right)}", "")


def _eq(lhs: str, rhs) -> str:
    return f"{lhs} = {_tex(rhs)}"


def sections(D: Derivation) -> list[dict]:
    """Equations of each step as (caption, LaTeX) pairs."""
    K, Y, C = D.kin, D.dyn, D.ctl
    th = sp.Derivative(kin.theta3, kin.t), sp.Derivative(kin.beta, kin.t)
    return [
        {"title": "1. Constraints (eqs. 1a-2c, 4)", "items": [
            *[(f"eq. {k}", _tex(v) + " = 0") for k, v in K.constraints.items()],
            ("caster rates fixed by 1c, 2c (so they do not restrict the chassis; b is the trail)",
             r",\quad ".join(_eq(_tex(s), K.caster_free[s]) for s in th)),
            ("constraint vector", _eq(r"A(q)", K.A)),
            ("the integrable combination of 1a and 1b", _tex(K.holonomic_combination) + r" = \text{const}"),
        ]},
        {"title": "2. Null space (eqs. 7, 9, 12)", "items": [
            ("null space", _eq("S(q)", K.S)), ("wheel speeds", _eq(r"\omega = W\eta,\; W", K.W))]},
        {"title": "3. Lagrangian of the bodies (centre of mass d ahead of the axle)", "items": [
            ("mass matrix", _eq("M(q)", Y.M_q)), ("input matrix", _eq("B(q)", Y.B_q))]},
        {"title": "4-5. Euler-Lagrange, projection, feedback linearisation, wheels (eqs. 6-13)", "items": [
            ("reduced mass matrix", _eq(r"S^T M S", Y.SMS)),
            ("velocity terms after projection", _eq(r"S^T(M\dot S + C S)\eta", Y.n)),
            ("eq. 13", r"M'\dot\eta + C'(\eta)\eta = B'\tau"),
            ("", _eq("M'", Y.M_prime)), ("", _eq("C'", Y.C_prime)), ("", _eq("B'", Y.B_prime)),
            ("Coriolis part (zero for d = 0)", _eq(r"C'_{cor}", Y.C_cor)),
        ]},
        {"title": "6a. Lyapunov law (section 3.1, eq. 14)", "items": [
            ("candidate", _eq("V", C.V)),
            ("law (sign-corrected; Coriolis cancelled)",
             r"B'\tau = S^T(K_P\tilde q + K_D\dot{\tilde q}) + C'_{cor}(\eta)\eta,\quad "
             r"\tilde q = q_d - q,\; \dot{\tilde q} = -S\eta"),
            ("along the closed loop", r"\dot V = -\eta^T Q\eta,\quad " + _eq("Q", C.Q)),
        ]},
        {"title": "6b. Computed-torque law (section 3.2, eqs. 15-16)", "items": [
            ("output point (caster pivot)", _eq(r"\bar q", C.p_bar)),
            ("", _eq("B''", C.B2)), ("", _eq("C''", C.C2)),
            ("law", r"v = B''^{-1}(-C''\eta + \ddot{\bar q}_d + K_P e + K_D\dot e),\quad "
                    r"\tau = B'^{-1}(M' v + C'\eta),\quad e = \bar q_d - \bar q"),
            ("", _eq(r"B''^{-1}", C.B2inv)),
        ]},
    ]


def render_report(D: Derivation, robot: Robot) -> str:
    """Markdown text of derivation.md for one robot."""
    num = parameter_values(robot)
    Y = D.dyn
    numeric = [(name, _tex(sp.N(m.xreplace(num), 6))) for name, m in
               (("M'", Y.M_prime), ("C'", Y.C_prime), ("B'", Y.B_prime))]
    return environment().get_template("derivation.md.jinja").render(
        robot=robot, source=Path(robot.path).name, sections=sections(D), checks=D.log.checks, differences=D.log.differences,
        numeric=numeric, n_passed=sum(c.passed for c in D.log.checks))
