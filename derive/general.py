"""The derivation for any wheeled robot of Campion's five classes, from its wheel list.

Campion, Bastin, d'Andrea-Novel (1996), the paper's ref. [22] (and [9]): each wheel's rolling
and no-slip constraints from the geometry; the rank of the no-slip constraints gives the
degree of mobility delta_m and of steerability delta_s; the null space Sigma(beta) gives the
mobility coordinates; castors without inertia, friction or motor are eliminated as in the
paper; Lagrange with multipliers projected on S(q) gives eq. 13 in general form,
M'(q) eta_dot + C'(q, eta) eta = B'(q) tau; then the Lyapunov law (eq. 14 generalised) and
computed torque on an output (eqs. 15-16 generalised), each with its proof.

All numbers are exact (rationals, exact angles), so every rank and identity below is decided
exactly: derive.checks.trig_reduce (normal form modulo sin^2 + cos^2 = 1) plus, for the
algebraic numbers that exact angles bring (sqrt(3) from 2 pi/3), reduction modulo their
minimal polynomials a^2 - k (the leading terms s^2, c^2, a^2 are coprime, so together they
are still a Groebner basis and the normal form is unique).
"""

from __future__ import annotations

import itertools
import random
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from .checks import DerivationError, Log, trig_reduce
from .robot import RobotFileError
from .wheels import WheelRobot, exact_robot

X, Y, PHI = sp.symbols("x y phi", real=True)

#: Campion's Table (1996, section III): the wheel sets of the five types, as predicates over
#: (number of fixed wheels N_f, number of centred steerable wheels N_c). The class found by the
#: rank analysis must be the one this table gives for the robot's wheel set.
CAMPION_TYPES = {
    (3, 0): ("no fixed and no centred steerable wheel (castors and Swedish wheels only)",
             lambda nf, nc: nf == 0 and nc == 0),
    (2, 0): ("fixed wheels on one common axle, no centred steerable wheel",
             lambda nf, nc: nf >= 1 and nc == 0),
    (2, 1): ("no fixed wheel, one centred steerable wheel", lambda nf, nc: nf == 0 and nc == 1),
    (1, 1): ("fixed wheels on one common axle and centred steerable wheels",
             lambda nf, nc: nf >= 1 and nc >= 1),
    (1, 2): ("no fixed wheel, two centred steerable wheels", lambda nf, nc: nf == 0 and nc == 2),
}


# --------------------------------------------------------------------------- exact decisions
def _algebraic(e):
    """Replace sqrt(k) (k rational) by dummies a_k; returns (expr, [(a_k, k)])."""
    rels, rep = {}, {}
    for p in e.atoms(sp.Pow):
        if p.base.is_Rational and p.exp.is_Rational and not p.exp.is_Integer:
            if p.exp.q != 2:
                raise DerivationError(f"algebraic number {p} (only square roots are supported)")
            a = rels.setdefault(p.base, sp.Dummy(f"sqrt{p.base}"))
            rep[p] = a**p.exp.p
    return e.xreplace(rep), [(a, k) for k, a in rels.items()]


def canon(e):
    """Exact normal form of a trig-rational expression with square roots (scalar or matrix)."""
    if hasattr(e, "shape"):
        return sp.Matrix(e).applyfunc(canon)
    e, rels = _algebraic(sp.sympify(e))
    num, den = sp.fraction(sp.together(trig_reduce(e)))
    den = trig_reduce(den)      # on the unit circle: sin^2 + cos^2 in a denominator is 1
    for a, k in rels:
        num = sp.rem(sp.expand(num), a**2 - k, a)
        den = sp.rem(sp.expand(den), a**2 - k, a)
    back = {a: sp.sqrt(k) for a, k in rels}
    return (sp.expand(num) / sp.expand(den)).xreplace(back) if num != 0 else sp.Integer(0)


def zero(e) -> bool:
    """e is identically zero (every entry of a matrix), decided exactly."""
    c = canon(e)
    return bool(c.is_zero_matrix) if hasattr(c, "shape") else c == 0


def generic_rank(A: sp.Matrix) -> int:
    """Rank for generic values of the symbols: the largest k with a k x k minor not identically 0."""
    rows, cols = A.shape
    for k in range(min(rows, cols), 0, -1):
        for ri in itertools.combinations(range(rows), k):
            for ci in itertools.combinations(range(cols), k):
                if not zero(A.extract(list(ri), list(ci)).det(method="berkowitz")):
                    return k
    return 0


def _rot(a):
    return sp.Matrix([[sp.cos(a), -sp.sin(a)], [sp.sin(a), sp.cos(a)]])


def _point_velocity(nu, p):
    """Body-frame velocity of the body point p for body twist nu = (v_x, v_y, omega)."""
    return sp.Matrix([nu[0] - nu[2] * p[1], nu[1] + nu[2] * p[0]])


def _row(n, p):
    """The no-slip row on nu: n . v_p = [n_x, n_y, n_y p_x - n_x p_y] nu."""
    return sp.Matrix([[n[0], n[1], n[1] * p[0] - n[0] * p[1]]])


@dataclass
class General:
    """Everything the report, the twins and the tests need for one wheel-list robot."""

    robot: WheelRobot
    log: Log
    delta_m: int = 0
    delta_s: int = 0
    basis: str = ""
    wheel_rows: list = field(default_factory=list)     # (index, type, [(name, latex)])
    q: sp.Matrix = None
    eta: sp.Matrix = None
    Sigma: sp.Matrix = None
    S: sp.Matrix = None
    S_full: sp.Matrix = None
    W: sp.Matrix = None            # spin rates of every wheel, omega = W eta
    tau: sp.Matrix = None
    tau_names: list = field(default_factory=list)
    T: sp.Expr = None
    M_prime: sp.Matrix = None
    C_prime: sp.Matrix = None
    B_prime: sp.Matrix = None
    n: sp.Matrix = None            # velocity terms of C' eta (Coriolis, centripetal)
    D: sp.Matrix = None            # friction part of C'
    P: sp.Matrix = None            # eq. 13 scaling (the paper's r (S^T M S)^-1, or I)
    scaling: str = ""
    M_r: sp.Matrix = None          # unscaled S^T M S
    B_r: sp.Matrix = None
    xdot: sp.Matrix = None
    bracket: str = ""
    bracket_det: tuple = ("", 0)
    lyap: dict = field(default_factory=dict)
    ct: dict = field(default_factory=dict)
    eliminated: list = field(default_factory=list)
    kept: list = field(default_factory=list)


def _fail(robot, i, key, why):
    return RobotFileError(f"{robot.path}: wheel[{i}].{key}: {why}")


def derive_general(robot: WheelRobot) -> General:
    """Steps 1-6 for a wheel list: class, S(q), eq. 13, both laws with their proofs."""
    G = General(robot=robot, log=Log())
    log = G.log
    R = exact_robot(robot)
    wheels = robot.wheels
    beta = {w.index: sp.Symbol(f"beta_{w.index}", real=True) for w in wheels if w.steered}
    steer_w = [w for w in wheels if w.type == "steerable"]
    kept = [w for w in wheels if w.kept]
    G.kept = [w.index for w in kept]
    G.eliminated = [w.index for w in wheels if w.type == "castor" and not w.kept]

    def u_of(w):
        """Rolling direction of wheel w in the body frame (heading + beta for steered wheels)."""
        u0 = sp.Matrix([sp.cos(w.heading), sp.sin(w.heading)])
        return _rot(beta[w.index]) * u0 if w.steered else u0

    def n_of(w):
        u = u_of(w)
        return sp.Matrix([-u[1], u[0]])

    # ---- 1. constraints ------------------------------------------------------------------
    step = "1. Constraints and class"
    nu = sp.Matrix(sp.symbols("v_x v_y omega", real=True))
    for w in wheels:
        u, n, p = u_of(w), n_of(w), w.at
        vp = _point_velocity(nu, p)
        wsp = sp.Symbol(rf"\omega_{{{w.index}}}")
        items = []
        if w.type == "swedish":
            d = sp.Matrix([sp.cos(w.heading + w.roller), sp.sin(w.heading + w.roller)])
            items.append(("roller", sp.latex(sp.expand(vp.dot(d))) + " = " +
                          sp.latex(w.r * sp.cos(w.roller) * wsp)))
        else:
            items.append(("rolling", sp.latex(sp.expand(vp.dot(u))) + " = " + sp.latex(w.r * wsp)))
            ns = sp.expand(vp.dot(n))
            if w.type == "castor":
                bd = sp.Symbol(rf"\dot\beta_{{{w.index}}}")
                ns = ns - w.offset * (nu[2] + bd)
            items.append(("no-slip", sp.latex(ns) + " = 0"))
        G.wheel_rows.append((w.index, w.type, items))

    # No-slip rows of fixed and centred steerable wheels restrict the chassis (C1*).
    rows = [(w, _row(n_of(w), w.at)) for w in wheels if w.type in ("fixed", "steerable")]
    C1 = sp.Matrix.vstack(*[rw for _, rw in rows]) if rows else sp.zeros(0, 3)
    rank_c = generic_rank(C1) if rows else 0
    if rank_c == 3:
        for k in range(1, len(rows) + 1):
            if generic_rank(sp.Matrix.vstack(*[rw for _, rw in rows[:k]])) == 3:
                w = rows[k - 1][0]
                raise _fail(robot, w.index, "heading", "with the wheels before it, the no-slip "
                            "constraints have rank 3: the robot cannot move (delta_m = 0)")
    Cs = sp.Matrix.vstack(*[rw for w, rw in rows if w.type == "steerable"]) if steer_w else None
    G.delta_m, G.delta_s = 3 - rank_c, (generic_rank(Cs) if steer_w else 0)
    if len(steer_w) != G.delta_s:
        raise _fail(robot, steer_w[-1].index, "at", f"{len(steer_w)} centred steerable wheels but "
                    f"only {G.delta_s} independent steering directions: the steering angles would "
                    f"have to be coordinated (not one of Campion's five classes)")
    cls = (G.delta_m, G.delta_s)
    if cls not in CAMPION_TYPES:
        w = rows[-1][0]
        raise _fail(robot, w.index, "at", f"(delta_m, delta_s) = {cls} allows only a rotation about "
                    f"one point, not one of Campion's five classes (fixed wheels off one common axle?)")
    nf = sum(w.type == "fixed" for w in wheels)
    log.true(step, f"rank of the fixed and steerable no-slip constraints = {rank_c}, "
             f"delta_m = 3 - {rank_c} = {G.delta_m}", True)
    log.true(step, f"rank of the steerable wheels' constraints: delta_s = {G.delta_s}", True)
    log.true(step, f"class ({G.delta_m},{G.delta_s}) is Campion's type for this wheel set: "
             f"{CAMPION_TYPES[cls][0]} ({nf} fixed, {len(steer_w)} centred steerable)",
             CAMPION_TYPES[cls][1](nf, len(steer_w)))

    # ---- 2. mobility basis Sigma(beta_s), S(q) ----------------------------------------------
    step = "2. Null space"
    if G.delta_m == 3:
        Sigma = sp.eye(3)
        G.basis = "body-frame velocity of the origin and turn rate: eta = (v_x, v_y, phi_dot)"
    elif G.delta_m == 2:
        w0, r0 = next((w, rw) for w, rw in rows if not zero(rw))
        u0, n0, k = u_of(w0), n_of(w0), r0[2]
        Sigma = sp.Matrix([[u0[0], -k * n0[0]], [u0[1], -k * n0[1]], [0, 1]])
        where = "its rolling direction" if w0.type == "fixed" else "its rolling direction heading + beta"
        G.basis = (f"eta_1: speed of the body origin along wheel {w0.index}'s rolling direction "
                   f"({where}), eta_2 = phi_dot"
                   + ("; the paper's (forward speed, phi_dot)" if w0.type == "fixed" and zero(k)
                      and list(u0) == [0, 1] else ""))
    else:
        Sigma = None
        for (wa, ra), (wb, rb) in itertools.combinations(rows, 2):
            cr = ra.T.cross(rb.T)
            if not zero(cr):
                Sigma = cr
                break
        ref = steer_w[0]
        spd = canon(u_of(ref).dot(_point_velocity(Sigma, ref.at)))
        if spd.free_symbols or spd == 0:
            G.basis = (f"eta_1 scales the body twist Sigma(beta) = n_{wa.index} x n_{wb.index} "
                       f"(cross product of two no-slip rows): the rotation about the "
                       f"instantaneous centre; Sigma vanishes where those two wheel axles coincide")
        else:
            Sigma = Sigma / spd
            G.basis = (f"eta_1: speed of wheel {ref.index}'s centre along its rolling direction "
                       f"(body twist Sigma(beta) from the cross product of the no-slip rows of "
                       f"wheels {wa.index} and {wb.index}, scaled)")
    Sigma = canon(Sigma)
    log.true(step, "C1*(beta) Sigma(beta) = 0: Sigma spans the admissible body twists",
             zero(C1 * Sigma) if rows else True)
    log.true(step, f"rank Sigma = delta_m = {G.delta_m}", generic_rank(Sigma) == G.delta_m)
    G.Sigma = Sigma
    dm, ds = G.delta_m, G.delta_s
    eta = sp.Matrix(sp.symbols(f"eta_1:{dm + ds + 1}", real=True))
    eta_m, eta_s = eta[:dm, :], eta[dm:, :]
    twist = Sigma * eta_m                      # body twist (v_x, v_y, omega)
    q = sp.Matrix([X, Y, PHI] + [beta[w.index] for w in steer_w] + [beta[w.index] for w in kept])
    G.q, G.eta = q, eta
    rows_q = [*(_rot(PHI) * twist[:2, :]), twist[2]]
    rows_q += list(eta_s)
    for w in kept:    # castor no-slip: n . v_pivot - b (omega + beta_dot) = 0
        rows_q.append(canon(n_of(w).dot(_point_velocity(twist, w.at)) / w.offset - twist[2]))
    S = canon(sp.Matrix(rows_q).jacobian(eta))
    G.S = S

    def spin(w):
        vp = _point_velocity(twist, w.at)
        if w.type == "swedish":
            d = sp.Matrix([sp.cos(w.heading + w.roller), sp.sin(w.heading + w.roller)])
            return vp.dot(d) / (w.r * sp.cos(w.roller))
        return vp.dot(u_of(w)) / w.r
    G.W = canon(sp.Matrix([spin(w) for w in wheels]).jacobian(eta))

    # Non-holonomy: rank of S's columns and their Lie brackets (the accessibility distribution).
    fields_ = [S[:, j] for j in range(S.cols)]
    names = [f"s_{j + 1}" for j in range(S.cols)]
    rng = random.Random(0)
    pt = {s: sp.Rational(rng.randint(-900, 900), 1000) for s in q}
    def num_rank(cols):   # proposes columns only; the final determinant is decided exactly
        return np.linalg.matrix_rank(np.array(sp.Matrix.hstack(*cols).xreplace(pt).evalf(),
                                              dtype=float), tol=1e-9)
    chosen, chosen_n = [], []
    frontier = list(zip(fields_, names))
    depth = 0
    while True:
        for f, nm in frontier:
            if len(chosen) < len(q) and num_rank(chosen + [f]) > len(chosen):
                chosen.append(f)
                chosen_n.append(nm)
        if len(chosen) == len(q) or depth == 3:
            break
        depth += 1
        new = []
        for (f, nf_), (g, ng) in itertools.product(frontier, list(zip(fields_, names))):
            br = canon(g.jacobian(q) * f - f.jacobian(q) * g)
            if not zero(br):
                new.append((br, f"[{nf_}, {ng}]"))   # [f, g] = (dg/dq) f - (df/dq) g
        frontier = new
    bdet = canon(sp.Matrix.hstack(*chosen).det(method="berkowitz")) if len(chosen) == len(q) else 0
    G.bracket_det = (rf"\det[{', '.join(chosen_n)}]", bdet)
    full = len(chosen) == len(q) and bdet != 0
    if len(q) == S.cols:
        G.bracket = (f"S(q) has rank {S.cols} = dim q: no kinematic constraint remains on q "
                     f"(the rolling constraints only fix the wheel spin rates)")
        log.true(step, "rank S = dim q: the wheels leave every direction of q free", full)
    else:
        G.bracket = (f"det[{', '.join(chosen_n)}] is not identically zero: the Lie brackets of "
                     f"S's columns span all {len(q)} directions of q while S spans {S.cols}, so the "
                     f"constraints on q are not integrable (non-holonomic)")
        log.true(step, f"rank of the Lie-bracket distribution = dim q = {len(q)} > rank S = "
                 f"{S.cols}: non-holonomic", full)
        if not full:
            raise DerivationError("the Lie-bracket rank is below dim q: some constraint is holonomic")

    # ---- 3-5. Lagrange with multipliers, projection --------------------------------------
    step = "3-5. Lagrange, projection, eq. 13"
    inertial = [w for w in wheels if w.Iw or w.c or w.drive]
    theta = [sp.Symbol(f"theta_{w.index}", real=True) for w in inertial]
    Q = sp.Matrix(list(q) + theta)
    Qd = sp.Matrix([sp.Symbol(f"{s}_dot", real=True) for s in Q])
    S_full = sp.Matrix.vstack(S, *[G.W[w.index, :] for w in inertial]) if inertial else S
    G.S_full = S_full
    nu_q = sp.Matrix([*(_rot(PHI).T * Qd[:2, :]), Qd[2]])      # body twist from qdot
    bd = {w.index: Qd[list(Q).index(beta[w.index])] for w in wheels if w.steered and
          beta[w.index] in Q}
    th = dict(zip([w.index for w in inertial], Qd[len(q):]))
    A_rows = []
    for w in wheels:
        vp = _point_velocity(nu_q, w.at)
        if w.type in ("fixed", "steerable"):
            A_rows.append(vp.dot(n_of(w)))
        if w.kept:
            A_rows.append(vp.dot(n_of(w)) - w.offset * (Qd[2] + bd[w.index]))
        if w.index in th:
            if w.type == "swedish":
                d = sp.Matrix([sp.cos(w.heading + w.roller), sp.sin(w.heading + w.roller)])
                A_rows.append(vp.dot(d) - w.r * sp.cos(w.roller) * th[w.index])
            else:
                A_rows.append(vp.dot(u_of(w)) - w.r * th[w.index])
    A = sp.Matrix(A_rows).jacobian(Qd) if A_rows else sp.zeros(0, len(Q))
    log.true(step, f"A(q) S(q) = 0 for the {A.rows} constraints on (q, wheel spins): the "
             f"multipliers drop out of the projection", zero(A * S_full) if A_rows else True)
    M_, I0, com = R["M"], R["I0"], R["com"]
    vcom = Qd[:2, :] + Qd[2] * sp.Matrix([[0, -1], [1, 0]]) * _rot(PHI) * sp.Matrix(com)
    T_ch = (M_ * vcom.dot(vcom) + (I0 - M_ * (com[0]**2 + com[1]**2)) * Qd[2]**2) / 2
    T = T_ch
    T += sum(w.Iw * th[w.index]**2 for w in inertial) / 2
    T += sum(w.Is * (Qd[2] + bd[w.index])**2 for w in wheels if w.steered and w.index in bd) / 2
    G.T = T
    Mf = sp.hessian(T, Qd)
    h = (Mf * Qd).jacobian(Q) * Qd - sp.Matrix([sp.diff(T, s) for s in Q])
    # generalised forces: drive torque on the spin, steer torque on beta; viscous friction
    act = []
    for w in wheels:
        if w.drive:
            act.append((th[w.index], f"tau_{w.index}_drive"))
        if w.steer:
            act.append((bd[w.index], f"tau_{w.index}_steer"))
    G.tau = sp.Matrix([sp.Symbol(nm, real=True) for _, nm in act])
    G.tau_names = [nm for _, nm in act]
    Bf = sp.zeros(len(Q), len(act))
    for j, (v, _) in enumerate(act):
        Bf[list(Qd).index(v), j] = 1
    cf = sp.zeros(len(Q), len(Q))
    for w in inertial:
        k = list(Qd).index(th[w.index])
        cf[k, k] = w.c
    for w in wheels:
        if w.index in bd:
            k = list(Qd).index(bd[w.index])
            cf[k, k] = w.cs
    on = dict(zip(Qd, S_full * eta))
    M_r = canon(S_full.T * Mf.xreplace(on) * S_full)
    qdot = S * eta
    Sdot_eta = (S_full * eta).jacobian(q) * qdot
    nvec = canon(S_full.T * (Mf * Sdot_eta + h).xreplace(on))
    D_r = canon(S_full.T * cf * S_full)
    B_r = canon(S_full.T * Bf)
    log.true(step, "M' = S^T M S does not depend on (x, y, phi) (invariance of the chassis)",
             not (M_r.free_symbols & {X, Y, PHI}))
    log.true(step, "n(q, eta) = S^T (M dS/dt eta + C S eta) does not depend on (x, y, phi)",
             not (nvec.free_symbols & {X, Y, PHI}))
    C_cor = canon(nvec.jacobian(eta) / 2)
    log.true(step, "C'_cor(q, eta) eta = n: the velocity terms are quadratic in eta",
             zero(C_cor * eta - nvec))
    rb = generic_rank(B_r)
    if rb < len(eta):
        w = next((w for w in wheels if not w.drive), wheels[0])   # the first motor to add
        raise _fail(robot, w.index, "drive", f"the motors ({', '.join(G.tau_names) or 'none'}) "
                    f"cannot command the reduced velocities: rank B' = {rb} < {len(eta)} = dim eta")
    log.true(step, f"rank B'(q) = {rb} = dim eta: the motors command every reduced velocity", True)
    # eq. 13 scaling: the paper multiplies by r (S^T M_chassis S)^-1; kept where it keeps M'
    # and the friction matrix symmetric (else the unscaled projection).
    Sp = S[:3, :]
    Nch = canon(Sp.T * sp.hessian(T_ch, Qd[:3, :]).xreplace(on) * Sp)
    drv = [w for w in wheels if w.drive]
    P = sp.eye(len(eta))
    G.scaling = "unscaled: M' = S^T M S (no scaling keeps M' symmetric)"
    if ds == 0 and not Nch.free_symbols and Nch.det() != 0 and drv:
        Pc = drv[0].r * Nch.inv()
        if zero(Pc * M_r - (Pc * M_r).T) and zero(Pc * D_r - (Pc * D_r).T):
            P = Pc
            G.scaling = (f"as the paper (eq. 13 multiplied by r (S^T M_chassis S)^-1, r of wheel "
                         f"{drv[0].index}), which keeps M' symmetric")
    G.P, G.M_r, G.B_r, G.n, G.D = P, M_r, B_r, nvec, D_r
    G.M_prime = canon(P * M_r)
    G.C_prime = canon(P * (D_r + C_cor))
    G.B_prime = canon(P * B_r)
    log.true(step, "M' is symmetric", zero(G.M_prime - G.M_prime.T))
    log.true(step, "M' is positive definite: S^T M S where the chassis block of M is > 0 "
             "(M > 0, I0 - M|com|^2 > 0), Sigma has full column rank (a mobility eta moves the "
             "chassis) and every centred steerable wheel has Is > 0 (a steering eta moves Is)",
             generic_rank(Sigma) == dm and all(w.Is > 0 for w in steer_w)
             and R["I0"] - M_ * (com[0]**2 + com[1]**2) > 0)
    eta_dot = M_r.LUsolve(B_r * G.tau - nvec - D_r * eta)
    G.xdot = sp.Matrix.vstack(qdot, eta_dot)

    _lyapunov(G, Sp, P, M_r, B_r, nvec, D_r)
    _computed_torque(G, Sp, M_r, B_r, nvec, D_r)
    return G


def _alloc(B: sp.Matrix):
    """tau = alloc(B) w with B alloc(B) = I: the inverse, or the minimum-norm right inverse."""
    if B.rows == B.cols:
        return canon(B.inv(method="ADJ")), "inverse"
    return canon(B.T * (B * B.T).inv(method="ADJ")), "pseudo-inverse B^T (B B^T)^-1 (minimum-norm torques)"


def singular_set(B: sp.Matrix) -> str:
    """Where alloc(B) fails: det B = 0 (square) or det(B B^T) = 0, decided exactly."""
    name, det = (r"\det B'", B.det(method="berkowitz")) if B.rows == B.cols else (
        r"\det(B' B'^T)", (B * B.T).det(method="berkowitz"))
    det = canon(det)
    if not det.free_symbols:
        return f"${name} = {sp.latex(det)}$, constant: no singular configuration"
    return f"${name} = {sp.latex(det)}$: singular where it vanishes"


def _lyapunov(G: General, Sp, P, M_r, B_r, nvec, D_r) -> None:
    """Eq. 14 generalised: B' tau = S^T (Kp q~ + Kd dq~/dt) + P n - dM'/dt eta / 2; V_dot proof."""
    log, eta, q = G.log, G.eta, G.q
    step = "6a. Lyapunov law"
    q_d = sp.Matrix(sp.symbols("x_d y_d phi_d", real=True))
    Kp = sp.Matrix(sp.symbols("k_p1:4", positive=True))
    Kd = sp.Matrix(sp.symbols("k_d1:4", positive=True))
    qt = q_d - q[:3, :]
    qt_dot = -Sp * eta
    Mp = G.M_prime
    Mp_dot = sp.zeros(*Mp.shape)
    for s, v in zip(q, G.S * eta):
        Mp_dot += sp.diff(Mp, s) * v
    w = Sp.T * (sp.diag(*Kp) * qt + sp.diag(*Kd) * qt_dot) + P * nvec - Mp_dot * eta / 2
    Bp = G.B_prime
    Al, how = _alloc(Bp)
    log.true(step, f"B' alloc(B') = I with alloc = {how}", zero(Bp * Al - sp.eye(Bp.rows)))
    tau = Al * w
    V = (eta.T * Mp * eta)[0] / 2 + (qt.T * sp.diag(*Kp) * qt)[0] / 2
    # V_dot along the closed loop, with M' eta_dot = P (B_r tau - n - D_r eta) (eq. 13):
    Vdot = ((eta.T * P * (B_r * tau - nvec - D_r * eta))[0] + (eta.T * Mp_dot * eta)[0] / 2
            + (qt.T * sp.diag(*Kp) * qt_dot)[0])
    Qm = canon(P * D_r + Sp.T * sp.diag(*Kd) * Sp)
    log.true(step, "V_dot = -eta^T Q eta exactly, Q = P S^T C_f S + S^T K_D S",
             zero(Vdot + (eta.T * Qm * eta)[0]))
    log.true(step, "Q is symmetric, and positive semi-definite: C_f = diag(friction) >= 0 and "
             "K_D > 0 make both terms Gram matrices (P > 0 commutes into a similar PSD matrix)",
             zero(Qm - Qm.T) and all(w.c >= 0 and w.cs >= 0 for w in G.robot.wheels))
    G.lyap = {"tau": tau, "V": V, "Q": Qm, "alloc": how, "singular": singular_set(Bp), "q_d": q_d, "Kp": Kp, "Kd": Kd,
              "Mp_dot": Mp_dot, "w": w}


def _computed_torque(G: General, Sp, M_r, B_r, nvec, D_r) -> None:
    """Eqs. 15-16 generalised on the output y = h(q), where static linearisation exists."""
    log, eta, q, robot = G.log, G.eta, G.q, G.robot
    step = "6b. Computed torque"
    if "pose" in robot.output:
        h = q[:3, :]
        G.ct["output"] = "the pose (x, y, phi)"
    else:
        p = sp.Matrix(robot.output["point"])
        h = sp.Matrix([X, Y]) + _rot(PHI) * p
        G.ct["output"] = f"the body point ({float(p[0]):g}, {float(p[1]):g}) m"
    k = h.rows
    B2 = canon(h.jacobian(q[:3, :]) * Sp)
    G.ct["h"], G.ct["B2"] = h, B2
    rk = generic_rank(B2)
    if rk < k:
        why = (f"the output's velocity B''(q) eta = (dh/dq) S eta involves only the "
               f"{G.delta_m} mobility coordinate(s): the steering rates move no body point, so "
               f"rank B'' = {rk} < {k} = dim y and the decoupling matrix B'' M'^-1 B' has rank "
               f"{rk}. The steering torques reach y only at its third derivative: no static "
               f"feedback decouples the output (Campion et al.: static input-output "
               f"linearisation needs delta_m >= dim y). Use dynamic extension (steering angles "
               f"as states, their rates as new inputs).")
        log.true(step, f"rank B'' = {rk} < dim y = {k}: static input-output linearisation does not "
                 f"exist", True)
        G.ct.update(exists=False, why=why)
        return
    if B2.cols == k:
        B2i = canon(B2.inv(method="ADJ"))
        det = canon(B2.det(method="berkowitz"))
        dec = ("det B''", det)
    else:
        BB = B2 * B2.T
        B2i = canon(B2.T * BB.inv(method="ADJ"))
        det = canon(BB.det(method="berkowitz"))
        dec = ("det(B'' B''^T)", det)
    log.true(step, "B'' B''^+ = I", zero(B2 * B2i - sp.eye(k)))
    sing = ("none: it is the constant " + sp.latex(det)) if not det.free_symbols else (
        "where " + sp.latex(det) + " = 0")
    log.true(step, f"decoupling matrix B'' M'^-1 B' has rank dim y = {k} (B'' full row rank, "
             f"M'^-1 B' full row rank); {dec[0]} is not identically zero", det != 0)
    kpc = sp.Matrix(sp.symbols(f"kappa_p1:{k + 1}", positive=True))
    kdc = sp.Matrix(sp.symbols(f"kappa_d1:{k + 1}", positive=True))
    y_d = sp.Matrix(sp.symbols(f"ybar_d1:{k + 1}", real=True))
    yd_d = sp.Matrix(sp.symbols(f"ybar_d_dot1:{k + 1}", real=True))
    ydd_d = sp.Matrix(sp.symbols(f"ybar_d_ddot1:{k + 1}", real=True))
    qdot = G.S * eta
    B2dot_eta = (B2 * eta).jacobian(q) * qdot
    e, e_dot = y_d - h, yd_d - B2 * eta
    v = B2i * (ydd_d + sp.diag(*kdc) * e_dot + sp.diag(*kpc) * e - B2dot_eta)
    Al, how = _alloc(B_r)
    tau = Al * (M_r * v + nvec + D_r * eta)
    # closed loop: M_r eta_dot = B_r tau - n - D_r eta  =>  eta_dot = v; y_ddot = B'' v + dB''/dt eta
    log.true(step, "with this tau, eq. 13 gives eta_dot = v exactly (B' alloc(B') = I)",
             zero(B_r * Al - sp.eye(B_r.rows)))
    res = ydd_d - (B2 * v + B2dot_eta) + sp.diag(*kdc) * e_dot + sp.diag(*kpc) * e
    log.true(step, "closed loop: e_ddot + K_D e_dot + K_P e = 0 identically (e = y_d - y)", zero(res))
    G.ct.update(exists=True, tau=tau, v=v, B2inv=B2i, det=det, dec=dec[0], singular=sing,
                alloc=how, Kp=kpc, Kd=kdc, y_d=y_d, yd_d=yd_d, ydd_d=ydd_d, square=B2.cols == k)
