"""The derivation report (derivation.md) of a wheel-list robot, class section first."""

from __future__ import annotations

from pathlib import Path

import sympy as sp

from .general_functions import derivation
from .general import CAMPION_TYPES
from .report import environment
from .wheels import WheelRobot


def _tex(e) -> str:
    return sp.latex(e)


def _eq(lhs: str, rhs) -> str:
    return f"{lhs} = {_tex(rhs)}"


def eta_names(G) -> str:
    """eta's elements with their meaning: mobility coordinates, then steering rates."""
    steer = [str(b) for b in G.q[3:3 + G.delta_s]]
    parts = [str(e) for e in G.eta[:G.delta_m]]
    parts += [f"{e} = d{b}/dt" for e, b in zip(G.eta[G.delta_m:], steer)]
    return ", ".join(parts) + f" (mobility: {G.basis})"


def render_general_report(robot: WheelRobot) -> str:
    """Markdown text of derivation.md for a wheel-list robot."""
    G = derivation(robot)
    L, C = G.lyap, G.ct
    wheel_items = []
    for i, t, items in G.wheel_rows:
        for name, tex in items:
            wheel_items.append((f"wheel {i} ({t}), {name}", tex))
    sections = [
        {"title": "1. Constraints (body frame, v_x, v_y, omega the body twist)", "items": wheel_items},
        {"title": "2. Mobility basis, null space, non-holonomy", "items": [
            ("admissible body twists", _eq(r"\Sigma(\beta)", G.Sigma)),
            ("null space, dq/dt = S(q) eta", _eq("S(q)", G.S)),
            ("spin rates of all wheels, omega = W eta", _eq("W", G.W)),
            ("non-holonomy: " + G.bracket, _eq(*G.bracket_det)),
        ]},
        {"title": "3-5. Lagrange with multipliers, projection, eq. 13 generalised", "items": [
            ("kinetic energy (chassis, wheel spins, steered parts)", _eq("T", G.T)),
            ("reduced dynamics", r"M'(q)\dot\eta + C'(q,\eta)\eta = B'(q)\tau"),
            ("", _eq("M'", G.M_prime)), ("", _eq("C'", G.C_prime)), ("", _eq("B'", G.B_prime)),
        ]},
        {"title": "6a. Lyapunov law (eq. 14 generalised)", "items": [
            ("candidate", _eq("V", L["V"])),
            ("law (allocation: " + L["alloc"] + ")",
             r"B'\tau = S_p^T(K_P\tilde q + K_D\dot{\tilde q}) + P\,n(q,\eta) - \tfrac12\dot M'\eta,"
             r"\quad \tilde q = q_d - (x, y, \phi),\; \dot{\tilde q} = -S_p\eta"),
            ("along the closed loop", r"\dot V = -\eta^T Q\eta \le 0,\quad " + _eq("Q", L["Q"])),
        ]},
    ]
    if C["exists"]:
        sections.append({"title": "6b. Computed torque (eqs. 15-16 generalised)", "items": [
            ("output", _eq("y", C["h"])), ("", _eq("B''", C["B2"])),
            ("law", r"v = B''^{+}(\ddot y_d + K_D\dot e + K_P e - \dot B''\eta),\quad "
                    r"\tau = \mathrm{alloc}(B_r)(M_r v + n + D_r\eta),\quad e = y_d - y"),
            (f"decoupling: {C['dec']} (singular set: {C['singular']})", _eq(C["dec"].replace("det", r"\det"), C["det"])),
        ]})
    else:
        sections.append({"title": "6b. Computed torque (eqs. 15-16 generalised)", "items": [
            ("output", _eq("y", C["h"])), ("", _eq("B''", C["B2"]))]})
    wheels = [{"index": w.index, "type": w.type, "at": [float(a) for a in w.at],
               "heading_tex": sp.latex(w.heading), "r": float(w.r), "Iw": float(w.Iw),
               "Is": float(w.Is), "offset": float(w.offset), "roller_tex": sp.latex(w.roller),
               "drive": w.drive, "steer": w.steer} for w in robot.wheels]
    ct_status = (f"exists; {C['dec']} singular set: {C['singular']}; allocation: {C['alloc']} "
                 f"(singular with B', see the Lyapunov law)"
                 if C["exists"] else "does not exist (static input-output linearisation fails, see 6b)")
    return environment().get_template("general/derivation.md.jinja").render(
        robot=robot, source=Path(robot.path).name, G=G, sections=sections, wheels=wheels,
        campion=CAMPION_TYPES[(G.delta_m, G.delta_s)][0],
        q_names=", ".join(str(s) for s in G.q), eta_names=eta_names(G),
        nx=G.q.rows + G.eta.rows, tau_names=", ".join(G.tau_names),
        eliminated=", ".join(map(str, G.eliminated)) or "none",
        kept=", ".join(map(str, G.kept)) or "none", lyap_alloc=f"{L['alloc']}; {L['singular']}", ct_status=ct_status,
        checks=G.log.checks, n_passed=sum(c.passed for c in G.log.checks))
