"""Lagrange with multipliers (eqs. 5-6), projection (eq. 8), feedback linearisation (eq. 10),
wheel dynamics (eqs. 11-12) giving M' eta_dot + C' eta = B' tau (eq. 13)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .checks import Log, is_zero, tsimp
from .kinematics import Kinematics, eta, eta1, eta2, l, phi, q, r, t, theta1, theta2, x, y

M, I0, Iw = sp.symbols("M I_0 I_w", positive=True)
c = sp.Symbol("c", nonnegative=True)
d = sp.Symbol("d", real=True)
lam = sp.Symbol("lambda", real=True)
D_R, D_L = sp.symbols("D_R D_L", real=True)
tau_R, tau_L = sp.symbols("tau_R tau_L", real=True)
tau = sp.Matrix([tau_R, tau_L])
# Plain (time-free) state symbols x = [x, y, phi, eta1, eta2] of the generated functions.
X, Y, PHI = sp.symbols("x y phi", real=True)
state = sp.Matrix([X, Y, PHI, eta1, eta2])
TO_STATE = {x: X, y: Y, phi: PHI}


@dataclass(frozen=True)
class Dynamics:
    """Eq. 13 and the pieces leading to it, for a general centre-of-mass offset d."""

    M_q: sp.Matrix       # eq. 6 mass matrix M(q), 3x3
    B_q: sp.Matrix       # eq. 6 input matrix B(q), 3x2
    SMS: sp.Matrix       # S^T M S, 2x2
    n: sp.Matrix         # S^T (M dS/dt + C S) eta: velocity terms after projection
    M_prime: sp.Matrix   # eq. 13
    C_prime: sp.Matrix   # eq. 13, C'(eta) with C'(eta) eta the velocity terms
    C_visc: sp.Matrix    # viscous part of C' (the paper's C')
    C_cor: sp.Matrix     # Coriolis part of C' (zero when d = 0)
    B_prime: sp.Matrix   # eq. 13
    xdot: sp.Matrix      # [S eta; M'^-1 (B' tau - C' eta)] in the plain state symbols


def _d(f):
    return sp.diff(f, t)


def derive_dynamics(kin: Kinematics, log: Log) -> Dynamics:
    """Steps 3-5: Lagrangian of the bodies, Euler-Lagrange with lambda, projection, eq. 13."""
    S, A, W = kin.S, kin.A, kin.W
    fwd = sp.Matrix([-sp.sin(phi), sp.cos(phi)])
    axle = sp.Matrix([sp.cos(phi), sp.sin(phi)])
    qd, qdd = _d(q), _d(_d(q))

    step = "3. Lagrangian"
    com = sp.Matrix([x, y]) + d * fwd                 # centre of mass, d ahead of the axle
    T = (M * _d(com).dot(_d(com)) + (I0 - M * d**2) * _d(phi)**2) / 2   # I0 about the origin
    M_q = tsimp(sp.hessian(T, qd))
    log.zero(step, "with d = 0, M(q) is the printed diag(M, M, I0)",
             M_q.subs(d, 0) - sp.diag(M, M, I0))
    # Generalised forces of the driving forces D along fwd at the wheel contacts (virtual work).
    B_q = sp.Matrix.hstack(*[(sp.Matrix([x, y]) + s * l * axle).jacobian(q).T * fwd for s in (1, -1)])
    B_q = tsimp(B_q)
    log.zero(step, "B(q) from virtual work equals the printed B(q)",
             B_q - sp.Matrix([[-sp.sin(phi)] * 2, [sp.cos(phi)] * 2, [l, -l]]))

    step = "4. Euler-Lagrange with multiplier"
    u = sp.Matrix([D_R, D_L])
    EL = sp.Matrix([_d(sp.diff(T, v)) - sp.diff(T, p) for v, p in zip(qd, q)])
    Cqd = tsimp(sp.expand(EL - M_q * qdd))      # C(q, qdot) qdot
    log.zero(step, "with d = 0, C(q, qdot) qdot = 0 (as printed after eq. 6)", Cqd.subs(d, 0))
    printed_6 = sp.Matrix([M * qdd[0] - lam * sp.cos(phi) + (D_R + D_L) * sp.sin(phi),
                           M * qdd[1] - lam * sp.sin(phi) - (D_R + D_L) * sp.cos(phi),
                           I0 * qdd[2] - l * (D_R - D_L)])
    log.zero(step, "with d = 0, eq. 6 component-wise: M xdd = lam cos phi - (D_R+D_L) sin phi, "
             "M ydd = lam sin phi + (D_R+D_L) cos phi, I0 phidd = l (D_R - D_L)",
             (EL - A * lam - B_q * u).subs(d, 0) - printed_6)
    log.differs("6 (third component) and 10", r"I_0\ddot\phi = I(D_R - D_L),\quad "
                r"\dot\eta_2 = \tfrac{I}{I_0}(D_R - D_L)",
                r"I_0\ddot\phi = l(D_R - D_L),\quad \dot\eta_2 = \tfrac{l}{I_0}(D_R - D_L)",
                "The moment arm of the wheel forces is the half-track l (third row of B(q), "
                "checked above from virtual work); the printed 'I' is not a quantity of the model. "
                "Eq. 13 prints B' with l, consistent with this correction.")

    step = "5. Projection and eq. 13"
    log.zero(step, "S^T A = 0: the multiplier term drops out of eq. 8", S.T * A)
    e1, e2 = sp.Function("eta_1", real=True)(t), sp.Function("eta_2", real=True)(t)
    et = sp.Matrix([e1, e2])
    on_S = {**dict(zip(qdd, _d(S * et))), **dict(zip(qd, S * et))}   # eq. 9 and its derivative
    proj = tsimp(sp.expand((S.T * (EL - B_q * u)).subs(on_S)))
    etad = _d(et)
    SMS = tsimp(proj.jacobian(etad))
    log.zero(step, "S^T M S = diag(M, I0) for every d", SMS - sp.diag(M, I0))
    log.zero(step, "S^T B = [[1, 1], [l, -l]]", tsimp(S.T * B_q) - sp.Matrix([[1, 1], [l, -l]]))
    n = tsimp(sp.expand(proj - SMS * etad + S.T * B_q * u))
    log.zero(step, "velocity terms n = S^T(M dS/dt + C S) eta = M d [-eta2^2, eta1 eta2]",
             n - M * d * sp.Matrix([-e2**2, e1 * e2]))
    # Feedback linearisation: S^T B u = S^T M S v + n gives eta_dot = v (eq. 10 with d = 0).
    # As printed (before eq. 10) it is not projected: B u = M S v + M dS/dt eta + C S eta.
    v_ = sp.Matrix(sp.symbols("v_1 v_2", real=True))
    rhs_fl = (M_q * S * v_ + M_q * _d(S * et) - M_q * S * etad + Cqd).subs(on_S).subs(d, 0)
    lateral = tsimp((A.T * rhs_fl)[0])
    log.zero(step, "A^T B = 0: B u has no lateral component", A.T * B_q)
    log.true(step, "A^T (M S v + M dS/dt eta + C S eta) = -M eta1 eta2 != 0 (d = 0): the "
             "unprojected feedback-linearising input is not in the range of B",
             is_zero(lateral + M * e1 * e2), rf"A^T(\cdot) = {sp.latex(lateral.subs({e1: eta1, e2: eta2}))}")
    log.differs("10 (the feedback-linearising input printed before it)",
                r"B(q)u = M(q)S(q)v + M(q)\Delta(q)\eta + C(q,\dot q)S(q)\eta",
                r"S^T B(q)u = S^T M S v + S^T(M\Delta\eta + C S\eta)",
                r"$A^TB = 0$ but $A^T(MSv + M\Delta\eta + CS\eta) = -M\eta_1\eta_2$: the printed "
                r"3-vector equation has no solution u whenever the robot turns while moving; the "
                r"lateral part is carried by the multiplier $\lambda$, so only the projection by "
                r"$S^T$ defines the input.")
    G = tsimp(SMS.inv() * S.T * B_q)
    log.zero(step, "eq. 10: eta_dot = [[1/M, 1/M], [l/I0, -l/I0]] [D_R, D_L] when n = 0",
             G - sp.Matrix([[1 / M, 1 / M], [l / I0, -l / I0]]))

    # Wheel dynamics (eq. 11): I_w omega_dot = tau - r D - c omega, omega = W eta (eq. 12).
    omega = W * et
    D = (tau - Iw * _d(omega) - c * omega) / r
    eq13 = sp.expand(r * SMS.inv() * (SMS * etad + n - S.T * B_q * D))   # scaled as the paper
    M_prime = tsimp(eq13.jacobian(etad))
    B_prime = tsimp(-eq13.jacobian(tau))
    Ceta = tsimp(eq13 - M_prime * etad + B_prime * tau)
    C_visc = tsimp(Ceta.subs(d, 0).jacobian(et))
    cor = tsimp(Ceta - C_visc * et)
    C_cor = tsimp(cor.jacobian(et) / 2)       # quadratic: C_cor(eta) eta = cor
    log.zero(step, "C'(eta) eta = (C_visc + C_cor(eta)) eta", (C_visc + C_cor) * et - Ceta)
    printed = {
        "M'": sp.diag((M * r**2 + 2 * Iw) / (M * r), (I0 * r**2 + 2 * Iw * l**2) / (I0 * r)),
        "C'": sp.diag(2 * c / (M * r), 2 * c * l**2 / (I0 * r)),
        "B'": sp.Matrix([[1 / M, 1 / M], [l / I0, -l / I0]]),
    }
    for name, mine in (("M'", M_prime), ("C'", C_visc + C_cor), ("B'", B_prime)):
        log.zero(step, f"with d = 0, {name} equals the printed closed form of eq. 13",
                 mine.subs(d, 0) - printed[name])

    # Independent route: wheels as bodies in a 5-DOF Lagrangian with constraints 1a, 1b, 2a.
    q5 = sp.Matrix([x, y, phi, theta1, theta2])
    T5 = T + Iw * (_d(theta1)**2 + _d(theta2)**2) / 2
    Q5 = sp.Matrix([0, 0, 0, tau_R - c * _d(theta1), tau_L - c * _d(theta2)])
    A5 = sp.Matrix([[kin.constraints[k] for k in ("1a", "1b", "2a")]]).jacobian(_d(q5)).T
    S5 = sp.Matrix.vstack(S, W)
    log.zero(step, "5-DOF route: A5^T S5 = 0 with S5 = [S; W]", A5.T * S5)
    EL5 = sp.Matrix([_d(sp.diff(T5, v)) - sp.diff(T5, p) for v, p in zip(_d(q5), q5)]) - Q5
    on_S5 = {**dict(zip(_d(_d(q5)), _d(S5 * et))), **dict(zip(_d(q5), S5 * et))}
    red5 = sp.expand((S5.T * EL5).subs(on_S5))
    log.zero(step, "5-DOF route gives the same eq. 13: r (S^T M S)^-1 S5^T (EL5 - Q5) = "
             "M' eta_dot + C' eta - B' tau", r * SMS.inv() * red5 - eq13)

    to_state = {e1: eta1, e2: eta2, **{k: v for k, v in TO_STATE.items()}}
    C_prime = (C_visc + C_cor).subs(to_state)
    eta_dot = tsimp(M_prime.inv() * (B_prime * tau - C_prime * eta))
    xdot = sp.Matrix.vstack((S * eta).subs(TO_STATE), eta_dot).subs(TO_STATE)
    assert not is_zero(B_prime.det())
    return Dynamics(M_q=M_q, B_q=B_q, SMS=SMS, n=n.subs(to_state), M_prime=M_prime,
                    C_prime=C_prime, C_visc=C_visc, C_cor=C_cor.subs(to_state),
                    B_prime=B_prime, xdot=xdot)
