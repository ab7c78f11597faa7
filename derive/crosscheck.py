"""Independent numerical check of a wheel-list robot's twins (python -m derive.crosscheck).

A sympy.mechanics Kane's-method model is built from the wheel list alone, written differently
from derive.general: reference frames and points, every wheel (eliminated castors included) a
body with its own spin angle, the constraints as zero contact-point velocity (rolling and
no-slip) or, for a Swedish wheel, zero contact velocity along the roller axis. At random
states the constrained equations are solved as a KKT system (least squares, so redundant
constraints such as two wheels on one axle are allowed) and the body-frame and steering
accelerations are compared with those of the generated `dynamics` twin, which are taken by
CasADi's forward derivative along the twin's own x_dot. Tolerance |a - b| <= 1e-9 (1 + |b|).
Only the contract's layout is shared: q = (x, y, phi, steering angles, kept castor angles),
tau = the motors in wheel order, drive before steer.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp
from sympy.physics import mechanics as me

from .robot import RobotFileError, load_robot
from .wheels import WheelRobot


class CrossCheckError(RuntimeError):
    """The independent model cannot be evaluated at a state of the twin."""


def layout(robot: WheelRobot) -> tuple[list[str], list[str]]:
    """The contract's q names and tau names, from the wheel list."""
    q = ["x", "y", "phi"] + [f"beta_{w.index}" for w in robot.wheels if w.type == "steerable"]
    q += [f"beta_{w.index}" for w in robot.wheels if w.kept]
    tau = [f"tau_{w.index}_{k}" for w in robot.wheels for k, on in
           (("drive", w.drive), ("steer", w.steer)) if on]
    return q, tau


def load_twins(gen_dir: Path) -> dict:
    return {p.stem: ca.Function.load(str(p)) for p in (Path(gen_dir) / "casadi").glob("*.casadi")}


def kane_model(robot):
    """sympy.mechanics model from the wheel list, written differently from derive.general:
    frames and points, every wheel (eliminated castors included) a body with its spin angle,
    the constraints as zero contact-point velocity (rolling, no-slip) or, for a Swedish wheel,
    zero contact velocity along the roller axis. Returns lambdified (M, f, J, Jdot_u)."""
    N = me.ReferenceFrame("N")
    x, y, phi = me.dynamicsymbols("x y phi")
    vx, vy, w = me.dynamicsymbols("vx vy w")
    B = N.orientnew("B", "Axis", [phi, N.z])
    O = me.Point("O")
    O.set_vel(N, vx * B.x + vy * B.y)
    B.set_ang_vel(N, w * N.z)
    q, u = [x, y, phi], [vx, vy, w]
    kd = [x.diff() - (vx * sp.cos(phi) - vy * sp.sin(phi)),
          y.diff() - (vx * sp.sin(phi) + vy * sp.cos(phi)), phi.diff() - w]
    p = robot.robot
    M, I0, (cx, cy) = p["M"], p["I0"], p["com"]
    Gc = O.locatenew("G", cx * B.x + cy * B.y)
    Gc.v2pt_theory(O, N, B)
    bodies = [me.RigidBody("chassis", Gc, B, M, (me.inertia(B, 0, 0, I0 - M * (cx**2 + cy**2)), Gc))]
    loads, cons, taus = [], [], []
    tau_syms = {}
    for wh in robot.wheels:
        i = wh.index
        h = float(wh.heading)
        P = O.locatenew(f"P{i}", float(wh.at[0]) * B.x + float(wh.at[1]) * B.y)
        P.v2pt_theory(O, N, B)
        carrier = B
        if wh.steered:
            b, ub = me.dynamicsymbols(f"b{i} ub{i}")
            q.append(b); u.append(ub); kd.append(b.diff() - ub)
            carrier = B.orientnew(f"F{i}", "Axis", [b, B.z])
            carrier.set_ang_vel(B, ub * B.z)
            bodies.append(me.RigidBody(f"steer{i}", P, carrier, 0, (me.inertia(carrier, 0, 0, float(wh.Is)), P)))
        roll = sp.cos(h) * carrier.x + sp.sin(h) * carrier.y
        axle = N.z.cross(roll)        # positive spin about it moves the centre along `roll`
        C = P.locatenew(f"C{i}", -float(wh.offset) * roll) if wh.type == "castor" else P
        if C is not P:
            C.v2pt_theory(P, N, carrier)
        th, ut = me.dynamicsymbols(f"th{i} ut{i}")
        q.append(th); u.append(ut); kd.append(th.diff() - ut)
        Wf = carrier.orientnew(f"W{i}", "Axis", [th, axle])
        Wf.set_ang_vel(carrier, ut * axle)
        bodies.append(me.RigidBody(f"wheel{i}", C, Wf, 0, (float(wh.Iw) * (axle | axle), C)))
        v_contact = C.vel(N) + Wf.ang_vel_in(N).cross(-float(wh.r) * N.z)
        if wh.type == "swedish":
            g = float(wh.roller)
            cons.append(v_contact.dot(sp.cos(h + g) * B.x + sp.sin(h + g) * B.y))
        else:
            cons += [v_contact.dot(roll), v_contact.dot(axle)]
        loads.append((Wf, -float(wh.c) * ut * axle))
        loads.append((carrier, float(wh.c) * ut * axle))
        if wh.drive:
            t = tau_syms[f"tau_{i}_drive"] = sp.Symbol(f"tau_{i}_drive")
            loads += [(Wf, t * axle), (carrier, -t * axle)]
        if wh.steer or (wh.steered and wh.cs):
            t = tau_syms.setdefault(f"tau_{i}_steer", sp.Symbol(f"tau_{i}_steer")) if wh.steer else 0
            loads += [(carrier, (t - float(wh.cs) * ub) * B.z), (B, -(t - float(wh.cs) * ub) * B.z)]
    # merge loads on the same frame (KanesMethod takes one torque per frame)
    merged = {}
    for fr, vec in loads:
        merged[fr] = merged.get(fr, 0 * N.z) + vec
    kane = me.KanesMethod(N, q_ind=q, u_ind=u, kd_eqs=kd)
    kane.kanes_equations(bodies, list(merged.items()))
    Mm, f = kane.mass_matrix, kane.forcing
    J = sp.Matrix(cons).jacobian(u)
    qdot = sp.Matrix([sp.solve(e, s.diff())[0] for e, s in zip(kd, q)])
    Jdu = (J * sp.Matrix(u)).jacobian(q) * qdot
    tl = [tau_syms[k] for k in sorted(tau_syms)]
    sub = {s.diff(): sp.Symbol(f"d_{s}") for s in q + u}
    args = (q, u, tl)
    mk = lambda e: sp.lambdify(args, sp.Matrix(e).xreplace(sub), "numpy")  # noqa: E731
    return {"M": mk(Mm), "f": mk(f), "J": mk(J), "Jdu": mk(Jdu), "q": q, "u": u,
            "tau": sorted(tau_syms)}


def twin_body_accel(F, n_q):
    """From the twins only: body-frame accelerations and steering accelerations along xdot."""
    x = ca.SX.sym("x", F["dynamics"].size_in(0)[0])
    tau = ca.SX.sym("tau", F["dynamics"].size_in(1)[0])
    xd = F["dynamics"](x, tau)
    phi = x[2]
    g = ca.vertcat(ca.cos(phi) * xd[0] + ca.sin(phi) * xd[1], -ca.sin(phi) * xd[0] + ca.cos(phi) * xd[1],
                   xd[2:n_q])
    return ca.Function("acc", [x, tau], [g, ca.jtimes(g, x, xd)])




def crosscheck(robot: WheelRobot, gen_dir: Path, samples: int = 20, seed: int = 0) -> float:
    """Largest |a - b| / (1e-9 (1 + |b|)) over random states: <= 1 passes."""
    F = load_twins(gen_dir)
    K = kane_model(robot)
    qn, tau_names = layout(robot)
    nq = len(qn)
    n_eta = F["dynamics"].size_in(0)[0] - nq
    acc = twin_body_accel(F, nq)
    order = [tau_names.index(t) for t in K["tau"]]
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(samples):
        xs = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi, nq - 2),
                             rng.uniform(-1, 1, n_eta)])
        tau = rng.uniform(-2, 2, len(tau_names))
        vel, a_twin = (np.array(v).ravel() for v in acc(xs, tau))
        # Kane state: q (eliminated castor angles random), u: known body/steer rates, rest solved
        qv, uv, known = [], [None] * len(K["u"]), {}
        for s in K["q"]:
            n = str(s)[:-3] if str(s).endswith("(t)") else str(s)
            key = {"x": "x", "y": "y", "phi": "phi"}.get(n, "beta_" + n[1:] if n.startswith("b") else None)
            qv.append(xs[qn.index(key)] if key in qn else rng.uniform(-np.pi, np.pi))
        for j, s in enumerate(K["u"]):
            n = str(s)[:-3]
            if n in ("vx", "vy", "w"):
                known[j] = vel[("vx", "vy", "w").index(n)]
            elif n.startswith("ub") and f"beta_{n[2:]}" in qn:
                known[j] = vel[qn.index(f"beta_{n[2:]}")]
        J = np.array(K["J"](qv, [0] * len(uv), [0] * len(tau)), dtype=float)
        kn = sorted(known)
        un = [j for j in range(len(uv)) if j not in known]
        rhs = -J[:, kn] @ np.array([known[j] for j in kn])
        sol, *_ = np.linalg.lstsq(J[:, un], rhs, rcond=None)
        full = np.zeros(len(uv)); full[kn] = [known[j] for j in kn]; full[un] = sol
        if np.max(np.abs(J @ full)) > 1e-10:
            raise CrossCheckError("the twin's velocities violate a contact constraint")
        tk = tau[order]
        Mm = np.array(K["M"](qv, full, tk), dtype=float)
        f = np.array(K["f"](qv, full, tk), dtype=float).ravel()
        Jd = np.array(K["Jdu"](qv, full, tk), dtype=float).ravel()
        nc = J.shape[0]
        KKT = np.block([[Mm, -J.T], [J, np.zeros((nc, nc))]])
        z, *_ = np.linalg.lstsq(KKT, np.concatenate([f, -Jd]), rcond=None)
        if np.max(np.abs(KKT @ z - np.concatenate([f, -Jd]))) > 1e-9:
            raise CrossCheckError("the constrained Kane equations have no solution")
        udot = z[:len(uv)]
        idx = [list(map(lambda s: str(s)[:-3], K["u"])).index(n) for n in ("vx", "vy", "w")]
        idx += [list(map(lambda s: str(s)[:-3], K["u"])).index(f"ub{b[5:]}") for b in qn[3:]]
        a_kane = udot[idx]
        worst = max(worst, float(np.max(np.abs(a_twin - a_kane) / (1e-9 * (1 + np.abs(a_kane))))))
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m derive.crosscheck", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robot", metavar="ROBOT.toml")
    ap.add_argument("--gen", metavar="DIR", type=Path, help="generated folder (default generated/<robot>)")
    ap.add_argument("--samples", type=int, default=50)
    a = ap.parse_args(argv)
    try:
        robot = load_robot(a.robot)
        if not getattr(robot, "wheels", None):
            raise RobotFileError(f"{a.robot}: no [[wheel]] list (the scalar file has tests/test_derive.py)")
        gen = a.gen or Path(__file__).resolve().parents[1] / "generated" / robot.name
        worst = crosscheck(robot, gen, a.samples)
    except RobotFileError as e:
        print(f"crosscheck: {e}", file=sys.stderr)
        return 2
    except CrossCheckError as e:
        print(f"crosscheck: {a.robot}: {e}", file=sys.stderr)
        return 1
    ok = worst <= 1.0
    print(f"crosscheck: {robot.name}: {a.samples} states, max |a - b| / (1e-9 (1 + |b|)) = "
          f"{worst:.3g}: {'passed' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
