"""The Lyapunov law (eq. 14) with its V_dot <= 0 proof, and the computed-torque law on an
output point (eqs. 14'-16) with its error-dynamics proof."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .checks import Log, is_zero, trig_reduce, tsimp
from .dynamics import PHI, TO_STATE, Dynamics, X, Y, state
from .dynamics import I0, Iw, M, c, d, tau
from .kinematics import Kinematics, eta, eta1, eta2, l, l3, r

x_d, y_d, phi_d = sp.symbols("x_d y_d phi_d", real=True)
q_d = sp.Matrix([x_d, y_d, phi_d])
Kp_l = sp.Matrix(sp.symbols("k_p1:4", positive=True))
Kd_l = sp.Matrix(sp.symbols("k_d1:4", positive=True))
p_d = sp.Matrix(sp.symbols("xbar_d ybar_d", real=True))
p_d_dot = sp.Matrix(sp.symbols("xbar_d_dot ybar_d_dot", real=True))
p_d_ddot = sp.Matrix(sp.symbols("xbar_d_ddot ybar_d_ddot", real=True))
Kp_c = sp.Matrix(sp.symbols("kappa_p1:3", positive=True))
Kd_c = sp.Matrix(sp.symbols("kappa_d1:3", positive=True))
v1, v2 = sp.symbols("v_1 v_2", real=True)


@dataclass(frozen=True)
class Controllers:
    """Both torque laws as expressions in the plain state, and the objects of their proofs."""

    tau_lyapunov: sp.Matrix     # eq. 14 (sign-corrected), tau(x, q_d, Kp, Kd)
    V: sp.Expr                  # Lyapunov function of section 3.1
    V_dot: sp.Expr              # along the closed loop
    Q: sp.Matrix                # V_dot = -eta^T Q eta, Q diagonal and >= 0
    p_bar: sp.Matrix            # output point (caster pivot)
    B2: sp.Matrix               # B'' of eq. 14'
    C2: sp.Matrix               # C'' of eq. 14'
    B2inv: sp.Matrix            # B''^-1 (adjugate over det B'' = -l3)
    v_ct: sp.Matrix             # eq. 15
    tau_ct: sp.Matrix           # eq. 16, tau(x, p_d, p_d_dot, p_d_ddot, Kp, Kd)


def _along(f_expr, xdot):
    """Time derivative of the scalar f(state) along state_dot = xdot."""
    return (sp.Matrix([f_expr]).jacobian(state) * xdot)[0]


def derive_controllers(kin: Kinematics, dyn: Dynamics, log: Log) -> Controllers:
    """Step 6: both controllers and their symbolic proofs (section 3)."""
    S = kin.S.subs(TO_STATE)
    q_pl = sp.Matrix([X, Y, PHI])
    Mp, Cp, Bp = dyn.M_prime, dyn.C_prime, dyn.B_prime
    f_tau = lambda tau_expr: dyn.xdot.subs(dict(zip(tau, tau_expr)))  # noqa: E731 closed loop

    # --- 3.1 Lyapunov law -------------------------------------------------------------------
    step = "6. Lyapunov law"
    Kp, Kd = sp.diag(*Kp_l), sp.diag(*Kd_l)
    q_t = q_d - q_pl                       # q tilde (q_d constant)
    q_t_dot = -S * eta                     # d/dt q tilde
    V = (eta.T * Mp * eta)[0] / 2 + (q_t.T * Kp * q_t)[0] / 2
    log.true(step, "M' is constant and positive definite, so V is a Lyapunov candidate",
             not (Mp.free_symbols & set(state)) and all(
                 tsimp(Mp[i, i]).is_positive for i in range(2)) and is_zero(Mp[0, 1]))
    # Law: B' tau = S^T (Kp q~ + Kd dq~/dt) + C_cor(eta) eta. The Coriolis term (d != 0) is
    # cancelled; with d = 0 this is eq. 14 with the sign of the K_D term corrected.
    tau_lyap = Bp.inv() * (S.T * (Kp * q_t + Kd * q_t_dot) + dyn.C_cor * eta)
    V_dot = trig_reduce(_along(V, f_tau(tau_lyap)))
    Q = -sp.hessian(V_dot, eta) / 2
    log.zero(step, "V_dot = -eta^T Q eta exactly (no other terms)", V_dot + (eta.T * Q * eta)[0],
             r"\dot V + \eta^T Q \eta = 0")
    log.zero(step, "Q = C'_visc + S^T K_D S", Q - dyn.C_visc - S.T * Kd * S)
    Q = dyn.C_visc + S.T * Kd * S        # the same matrix, in its sum-of-squares form
    log.true(step, "Q is diagonal with entries >= 0 for all phi (so V_dot <= 0)",
             is_zero(Q[0, 1]) and is_zero(Q[1, 0]) and all(
                 sp.expand(Q[i, i]).is_nonnegative for i in range(2)),
             r"Q = " + sp.latex(Q))
    # The printed law B' tau = S^T (Kp q~ - Kd dq~/dt):
    tau_printed = Bp.inv() * (S.T * (Kp * q_t - Kd * q_t_dot))
    V_dot_p = trig_reduce(_along(V, f_tau(tau_printed)).subs(d, 0))
    excess = tsimp(V_dot_p - V_dot.subs(d, 0))
    log.zero(step, "printed eq. 14 gives V_dot = -eta^T C' eta + eta^T S^T K_D S eta",
             V_dot_p - (-(eta.T * dyn.C_visc * eta)[0] + (eta.T * S.T * Kd * S * eta)[0]))
    counter = V_dot_p.subs({c: 0, eta1: 0, eta2: 1})
    log.true(step, "printed eq. 14 can give V_dot > 0 (c = 0, eta = (0, 1): V_dot = k_d3)",
             tsimp(counter - Kd_l[2]) == 0 and counter.is_positive)
    log.differs("14", r"\mathbf{B}'\boldsymbol\tau = \mathbf{S}^T(\mathbf{K}_P\tilde{\mathbf q}"
                r" - \mathbf{K}_D\dot{\tilde{\mathbf q}})",
                r"\mathbf{B}'\boldsymbol\tau = \mathbf{S}^T(\mathbf{K}_P\tilde{\mathbf q}"
                r" + \mathbf{K}_D\dot{\tilde{\mathbf q}})\;(+\,C'_{cor}(\eta)\eta\text{ if }d\neq0)",
                "With q~ = q_d - q, dq~/dt = -S eta, so the printed sign gives "
                rf"$\dot V = -\eta^T C'\eta + \eta^T S^T K_D S\eta$ (excess over the corrected law: "
                rf"${sp.latex(excess)}$); with c = 0 and eta = (0, 1), $\dot V = k_{{d3}} > 0$. "
                r"The paper's own conclusion $\dot V = -\eta^T C'\eta - \dot{\tilde q}^T K_D"
                r"\dot{\tilde q}$ holds only with the + sign.")

    # --- 3.2 Computed-torque law --------------------------------------------------------------
    step = "6. Computed-torque law"
    p_bar = sp.Matrix([X + l3 * sp.sin(PHI), Y - l3 * sp.cos(PHI)])
    B2 = tsimp(p_bar.jacobian(q_pl) * S)
    log.zero(step, "d p_bar/dt = B'' eta with the printed B''",
             B2 - sp.Matrix([[-sp.sin(PHI), l3 * sp.cos(PHI)], [sp.cos(PHI), l3 * sp.sin(PHI)]]))
    C2eta = tsimp((B2 * eta).jacobian(q_pl) * S * eta)   # dB''/dt eta
    C2 = sp.Matrix([[-eta2 * sp.cos(PHI), -l3 * eta2 * sp.sin(PHI)],
                    [-eta2 * sp.sin(PHI), l3 * eta2 * sp.cos(PHI)]])
    log.zero(step, "dB''/dt eta = C'' eta with the printed C'' (phi_dot = eta2)", C2eta - C2 * eta)
    log.true(step, "det B'' = -l3: the law needs l3 != 0", tsimp(B2.det() + l3) == 0)
    B2inv = tsimp(B2.inv(method="ADJ"))   # adjugate / det: no division by sin or cos
    B2inv_printed = sp.Matrix([[sp.sin(PHI), -sp.cos(PHI)],
                               [-sp.cos(PHI) / l3, -sp.sin(PHI) / l3]])
    log.zero(step, "B'' times the printed B''^-1 is -I (the printed inverse has the wrong sign)",
             B2 * B2inv_printed + sp.eye(2))
    e = p_d - p_bar
    e_dot = p_d_dot - B2 * eta

    def ct(B2i):
        v = B2i * (-C2 * eta + p_d_ddot + sp.diag(*Kp_c) * e + sp.diag(*Kd_c) * e_dot)
        return v, Bp.inv() * (Mp * v + Cp * eta)

    def residual(tau_expr):
        f = f_tau(tau_expr)
        e_ddot = p_d_ddot - (B2 * eta).jacobian(state) * f
        return e_ddot + sp.diag(*Kd_c) * e_dot + sp.diag(*Kp_c) * e

    v_ct, tau_ct = ct(B2inv)
    log.zero(step, "closed loop: e_ddot + K_D e_dot + K_P e = 0 identically (e = p_d - p_bar)",
             residual(tau_ct))
    res_p = residual(ct(B2inv_printed)[1])
    log.true(step, "with the printed B''^-1 the error dynamics do not hold", not is_zero(res_p))
    log.differs("15 (printed B''^-1)", sp.latex(B2inv_printed).replace("PHI", r"\phi"),
                sp.latex(B2inv), "B'' B''^{-1}_{printed} = -I; with it the residual of "
                r"$\ddot e + K_D\dot e + K_P e$ is $" + sp.latex(trig_reduce(res_p.subs(
                    {p_d_ddot[0]: 0, p_d_ddot[1]: 0}))[0]) + r"\neq 0$ (first row, "
                r"$\ddot{\bar q}_d = 0$). The correct inverse is $\frac{1}{\det B''}\operatorname{adj}B''$"
                r" with $\det B'' = -l_3$.")
    log.differs("14 (second use)", r"\ddot{\bar q} = C''(q,\dot q)\eta + B''v \quad (14)",
                r"\ddot{\bar q} = C''(q,\dot q)\eta + B''v \quad (14')",
                "Numbering only: the label (14) is printed twice, first for the Lyapunov law and "
                "then for the output dynamics of section 3.2 (checked above: dB''/dt eta = C'' "
                "eta). This report calls the second one 14'.")
    # eq. 16 as printed (d = 0), with qdot = S eta, qddot = S v + dS/dt eta.
    qdot = S * eta
    qddot = S * sp.Matrix([v1, v2]) + (S * eta).jacobian(q_pl) * qdot
    R = sp.Matrix([[-sp.sin(PHI), sp.cos(PHI), l], [-sp.sin(PHI), sp.cos(PHI), -l]])
    Rd = sp.Matrix([[-eta2 * sp.cos(PHI), -eta2 * sp.sin(PHI), 0]] * 2)
    tau16 = (sp.Matrix([[M * r / 2, I0 * r / (2 * l)], [M * r / 2, -I0 * r / (2 * l)]])
             * sp.Matrix([v1, v2]) + c / r * R * qdot + Iw / r * Rd * qdot + Iw / r * R * qddot)
    mine16 = (Bp.inv() * (Mp * sp.Matrix([v1, v2]) + Cp * eta)).subs(d, 0)
    log.zero(step, "with d = 0, printed eq. 16 equals B'^-1 (M' v + C' eta)", tau16 - mine16)
    return Controllers(tau_lyapunov=tau_lyap, V=V, V_dot=V_dot, Q=Q, p_bar=p_bar, B2=B2, C2=C2, B2inv=B2inv,
                       v_ct=v_ct, tau_ct=tau_ct)
