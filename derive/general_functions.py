"""The list of generated functions for a wheel-list robot (derive.general), in the contract's
form (derive.functions.GenFunction): state x = [q; eta], q = (x, y, phi, steering angles in
wheel order, then kept castor angles), tau = the motors in wheel order, each wheel's drive
torque before its steer torque. Shapes reach contract.json from here; nothing downstream
hard-codes them. These functions are CasADi twins only (fixed_point = False): fixed-point C
for the general classes is not generated.
"""

from __future__ import annotations

import sympy as sp

from .functions import Arg, GenFunction, Out, _vec, check_functions, motor_functions
from .general import General, _rot, derive_general
from .wheels import WheelRobot

_CACHE: dict = {}


def derivation(robot: WheelRobot) -> General:
    """derive_general, once per robot description."""
    key = repr(robot)
    if key not in _CACHE:
        if len(_CACHE) >= 8:            # a few robots per process (tests, benchmarks)
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = derive_general(robot)
    return _CACHE[key]


def state_doc(G: General) -> str:
    """The state's layout, for the contract and the report."""
    names = [str(s) for s in G.q] + [str(s) for s in G.eta]
    return f"state [{', '.join(names)}] (q then eta; eta: {G.basis})"


def general_functions(robot: WheelRobot) -> list[GenFunction]:
    """dynamics, output_point, wheel_speeds, [eta_from_wheels, odometry], lyapunov,
    [computed_torque], torque_to_current, current_loop for one wheel-list robot."""
    G = derivation(robot)
    q, eta, m = G.q, G.eta, G.tau.rows
    x_arg = Arg("x", tuple(q) + tuple(eta), state_doc(G))
    tau_doc = f"motor torques [{', '.join(G.tau_names)}], N m"
    tau_arg = Arg("tau", tuple(G.tau), tau_doc)
    fs = [GenFunction("dynamics", "x_dot = [S(q) eta; M'^-1 (B' tau - C' eta)] (eqs. 9, 13 generalised)",
                      (x_arg, tau_arg), (Out("xdot", tuple(G.xdot), "state derivative"),), False, "plant")]
    yname = "pose (x, y, phi)" if "pose" in robot.output else "output point, m"
    fs.append(GenFunction("output_point", f"computed-torque output y = h(q): {G.ct['output']}",
                          (x_arg,), (Out("p", tuple(G.ct["h"]), yname),), False, "motion"))
    driven = [w.index for w in robot.wheels if w.drive]
    Wd = G.W.extract(driven, list(range(eta.rows)))
    fs.append(GenFunction("wheel_speeds", f"spin rates of the driven wheels {driven} = W eta (eq. 12 generalised)",
                          (x_arg,), (Out("omega", tuple(Wd * eta), "wheel speeds, rad/s"),), False, "plant"))
    if not Wd.free_symbols and Wd.rank() == eta.rows:
        Wp = Wd.inv() if Wd.rows == Wd.cols else (Wd.T * Wd).inv() * Wd.T
        om = _vec("omega", len(driven))
        fs.append(GenFunction(
            "eta_from_wheels", "eta = W^+ omega (eq. 12 inverted; least squares when over-determined)",
            (Arg("omega", om, f"spin rates of the driven wheels {driven}, rad/s"),),
            (Out("eta", tuple(Wp * sp.Matrix(om)), "reduced velocities eta"),), False, "motion"))
    L = G.lyap
    fs.append(GenFunction(
        "lyapunov", f"Lyapunov law, eq. 14 generalised (allocation: {L['alloc']})",
        (x_arg, Arg("q_d", tuple(L["q_d"]), "desired pose [x_d, y_d, phi_d]"),
         Arg("Kp", tuple(L["Kp"]), "diagonal of K_P over (x, y, phi)"),
         Arg("Kd", tuple(L["Kd"]), "diagonal of K_D over (x, y, phi)")),
        (Out("tau", tuple(L["tau"]), tau_doc),), False, "motion"))
    C = G.ct
    if C["exists"]:
        fs.append(GenFunction(
            "computed_torque", f"computed torque on {C['output']}, eqs. 15-16 generalised "
            f"(allocation: {C['alloc']})",
            (x_arg, Arg("p_d", tuple(C["y_d"]), "desired output"),
             Arg("p_d_dot", tuple(C["yd_d"]), "its velocity"),
             Arg("p_d_ddot", tuple(C["ydd_d"]), "its acceleration"),
             Arg("Kp", tuple(C["Kp"]), "diagonal of K_P, 1/s^2"),
             Arg("Kd", tuple(C["Kd"]), "diagonal of K_D, 1/s")),
            (Out("tau", tuple(C["tau"]), tau_doc),), False, "motion"))
    if any(f.name == "eta_from_wheels" for f in fs) and not G.Sigma.free_symbols:
        # pose increment over one period: d eta = W^+ dtheta, midpoint heading (as the paper's)
        q_in, dth = _vec("q", 3), _vec("dtheta", len(driven))
        de = Wp * sp.Matrix(dth)
        tw = G.Sigma * de[:G.delta_m, :]
        dp = _rot(q_in[2] + tw[2] / 2) * tw[:2, :]
        fs.append(GenFunction(
            "odometry", "pose update from wheel-angle increments (eq. 12 inverted, midpoint rule)",
            (Arg("q", q_in, "pose [x, y, phi]"),
             Arg("dtheta", dth, f"angle increments of the driven wheels {driven}, rad")),
            (Out("q_next", (q_in[0] + dp[0], q_in[1] + dp[1], q_in[2] + tw[2]),
                 "pose after one motion period"),), False, "motion"))
    fs += [GenFunction(f.name, f.doc, f.inputs, f.outputs, False, f.rate)
           for f in motor_functions(robot, m, tau_doc)]
    return check_functions(fs)

