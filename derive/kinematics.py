"""Constraints (eqs. 1a-2c), A(q) (eq. 4), non-holonomy, null space S(q) (eqs. 7, 9, 12)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .checks import Log, tsimp

t = sp.Symbol("t", real=True)
# Parameters (all lengths > 0). b is the caster trail, printed as "d" in eq. 2c; it is
# renamed here because `d` is the centre-of-mass offset of the robot file.
l, l3, r, r3, b = sp.symbols("l l_3 r r_3 b", positive=True)
x, y, phi, beta, theta1, theta2, theta3 = (
    sp.Function(n, real=True)(t) for n in ("x", "y", "phi", "beta", "theta_1", "theta_2", "theta_3"))
q = sp.Matrix([x, y, phi])
eta1, eta2 = sp.symbols("eta_1 eta_2", real=True)
eta = sp.Matrix([eta1, eta2])


@dataclass(frozen=True)
class Kinematics:
    """Results of section 2 up to eq. 12."""

    constraints: dict        # name -> printed constraint expression (= 0)
    A: sp.Matrix             # eq. 4, 3x1: A(q)^T qdot = 0
    S: sp.Matrix             # eq. 7, 3x2 null space, columns scaled to the paper's eta
    W: sp.Matrix             # eq. 12, [omega_R, omega_L] = W eta
    caster_free: dict        # theta3_dot, beta_dot solved from 1c, 2c
    holonomic_combination: sp.Expr  # the integrable combination of 1a and 1b


def _d(f):
    return sp.diff(f, t)


def _printed_constraints() -> dict:
    """Eqs. 1a-2c exactly as printed (caster trail d renamed b)."""
    xd, yd, pd = _d(x), _d(y), _d(phi)
    return {
        "1a": -xd * sp.sin(phi) + yd * sp.cos(phi) + l * pd - r * _d(theta1),
        "1b": xd * sp.sin(phi) - yd * sp.cos(phi) + l * pd + r * _d(theta2),
        "1c": (-xd * sp.sin(phi + beta) + yd * sp.cos(phi + beta) - l3 * pd * sp.sin(beta)
               + r3 * _d(theta3)),
        "2a": xd * sp.cos(phi) + yd * sp.sin(phi),
        "2b": -xd * sp.cos(phi) - yd * sp.sin(phi),
        "2c": (xd * sp.cos(phi + beta) + yd * sp.sin(phi + beta) + (b + l3 * sp.cos(beta)) * pd
               + b * _d(beta)),
    }


def _geometric_constraints() -> dict:
    """Rolling and no-slip conditions of the three contact points, from fig. 1's geometry."""
    fwd = sp.Matrix([-sp.sin(phi), sp.cos(phi)])      # forward direction (eta_1 axis)
    axle = sp.Matrix([sp.cos(phi), sp.sin(phi)])      # towards the right wheel
    p0 = sp.Matrix([x, y])
    w = sp.Matrix([-sp.sin(phi + beta), sp.cos(phi + beta)])   # caster wheel plane
    u = sp.Matrix([sp.cos(phi + beta), sp.sin(phi + beta)])    # caster axle
    right, left = p0 + l * axle, p0 - l * axle
    pivot = p0 - l3 * fwd                             # caster pivot, behind the axle
    contact = pivot - b * w                           # trailing contact point
    v = lambda p: _d(p)  # noqa: E731  velocity of a body-fixed point
    return {
        "1a": v(right).dot(fwd) - r * _d(theta1),
        "1b": -(v(left).dot(fwd) - r * _d(theta2)),
        "1c": v(contact).dot(w) + r3 * _d(theta3),
        "2a": v(p0).dot(axle),
        "2b": -v(p0).dot(axle),
        "2c": v(contact).dot(u),
    }


def derive_kinematics(log: Log) -> Kinematics:
    """Steps 1-2: constraints, A(q), non-holonomy, S(q), wheel speeds (eqs. 1-4, 7, 9, 12)."""
    step = "1. Constraints"
    cons = _printed_constraints()
    geo = _geometric_constraints()
    for k in cons:
        log.zero(step, f"eq. {k} equals the contact-point velocity condition from the geometry",
                 sp.expand(sp.expand_trig(cons[k] - geo[k])),
                 rf"\text{{({k}) printed}} - \text{{({k}) geometric}} = 0")

    # The caster equations are linear in (theta3_dot, beta_dot) with an invertible
    # coefficient matrix, so they fix those two rates and restrict nothing else.
    free = sp.Matrix([_d(theta3), _d(beta)])
    J = sp.Matrix([cons["1c"], cons["2c"]]).jacobian(free)
    log.true(step, "eqs. 1c, 2c have det d(1c,2c)/d(theta3_dot, beta_dot) = r3 b != 0: "
             "they only determine the caster's rates", tsimp(J.det() - r3 * b) == 0,
             sp.latex(sp.Eq(sp.Symbol(r"\det J_{caster}"), J.det())))
    sol = sp.solve([cons["1c"], cons["2c"]], list(free), dict=True)[0]

    qd = _d(q)
    log.zero(step, "eq. 2b = -(2a): the two no-slip conditions are dependent",
             cons["2a"] + cons["2b"])
    A = sp.Matrix([cons["2a"]]).jacobian(qd).T
    log.zero(step, "A(q) of eq. 4 is [cos phi, sin phi, 0]^T",
             A - sp.Matrix([sp.cos(phi), sp.sin(phi), 0]))

    # Non-holonomy (Frobenius): the 1-form a = A^T dq is integrable iff a . curl(a) = 0.
    X, Y, P = sp.symbols("X Y P", real=True)
    a = A.subs(phi, P)
    curl = sp.Matrix([sp.diff(a[2], Y) - sp.diff(a[1], P), sp.diff(a[0], P) - sp.diff(a[2], X),
                      sp.diff(a[1], X) - sp.diff(a[0], Y)])
    frob = tsimp(a.dot(curl))
    log.true(step, "a . curl(a) = -1 != 0: eq. 4 admits no integrating factor (non-holonomic)",
             frob == -1, rf"a\cdot(\nabla\times a) = {sp.latex(frob)}")

    # Step 2: null space of A^T, denominators cleared, columns ordered as in the paper.
    step = "2. Null space"
    basis = (A.T.subs(phi, P)).nullspace()
    cols = []
    for vec in basis:
        den = sp.lcm([sp.fraction(sp.together(e))[1] for e in vec])
        vec = tsimp(vec * den)
        vec = vec / sp.sqrt(sp.trigsimp(vec.dot(vec)))
        cols.append(tsimp(vec))
    cols.sort(key=lambda c: c[2] != 0)  # translation first, rotation second, as eta_1, eta_2
    S = sp.Matrix.hstack(*cols).subs(P, phi)
    if S[1, 0].subs(phi, 0) < 0:        # orient eta_1 forward, along (-sin phi, cos phi)
        S[:, 0] = -S[:, 0]
    log.zero(step, "A^T S = 0 (eq. 7)", A.T * S)
    log.true(step, "rank S = 2", S.rank(simplify=True) == 2)
    log.zero(step, "S(q) equals the printed S(q)",
             S - sp.Matrix([[-sp.sin(phi), 0], [sp.cos(phi), 0], [0, 1]]))

    # Lie bracket of the two admissible directions leaves span(S): the motion reaches all of q.
    s1, s2 = S[:, 0].subs(phi, P), S[:, 1].subs(phi, P)
    Jq = lambda f: f.jacobian([X, Y, P])  # noqa: E731
    bracket = Jq(s2) * s1 - Jq(s1) * s2
    det = tsimp(sp.Matrix.hstack(s1, s2, bracket).det())
    log.true(step, "det[s1, s2, [s1, s2]] != 0: the distribution is not involutive "
             "(same conclusion as Frobenius)", det != 0 and det.is_constant(),
             rf"\det[s_1, s_2, [s_1,s_2]] = {sp.latex(det)}")

    # eq. 12: wheel speeds from eqs. 1a, 1b with qdot = S eta.
    sub = dict(zip(qd, S * eta))
    w_sol = sp.solve([cons["1a"].subs(sub), cons["1b"].subs(sub)], [_d(theta1), _d(theta2)])
    W = tsimp(sp.Matrix([w_sol[_d(theta1)], w_sol[_d(theta2)]]).jacobian(eta))
    log.zero(step, "eq. 12: [omega_R, omega_L] = (1/r)[[1, l], [1, -l]] eta", W - sp.Matrix([[1, l], [1, -l]]) / r)
    log.zero(step, "eq. 3 (wheel speeds from qdot) equals eq. 12 under qdot = S eta",
             (sp.Matrix([[-sp.sin(phi), sp.cos(phi), l], [-sp.sin(phi), sp.cos(phi), -l]]) / r * S) - W)
    # (1a) + (1b) = 2 l phi_dot - r (theta1_dot - theta2_dot): an exact differential.
    hol = sp.expand(cons["1a"] + cons["1b"])
    log.zero(step, "(1a)+(1b) = d/dt[2 l phi - r (theta1 - theta2)]: this combination is holonomic",
             hol - _d(2 * l * phi - r * (theta1 - theta2)))
    return Kinematics(constraints=cons, A=A, S=S, W=W, caster_free=sol,
                      holonomic_combination=2 * l * phi - r * (theta1 - theta2))
