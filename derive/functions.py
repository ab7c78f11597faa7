"""THE list of generated functions: name, inputs, outputs, SymPy expressions with the robot's
numbers substituted. The CasADi emitter, the fixed-point lowering, the manifest and the tests
all iterate over it; adding a function means adding one entry here."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from . import controllers as ctl
from . import dynamics as dyn
from . import kinematics as kin
from .checks import DerivationError, Log
from .robot import Robot


@dataclass(frozen=True)
class Arg:
    """One input argument: a vector of scalar symbols."""

    name: str
    symbols: tuple
    doc: str


@dataclass(frozen=True)
class Out:
    """One output argument: a vector of expressions in the input symbols."""

    name: str
    exprs: tuple
    doc: str


@dataclass(frozen=True)
class GenFunction:
    """A generated function; fixed_point marks the ones lowered to C for the PIC."""

    name: str
    doc: str
    inputs: tuple
    outputs: tuple
    fixed_point: bool


@dataclass(frozen=True)
class Derivation:
    """Symbolic results of all steps (general parameters) and the log of their checks."""

    kin: kin.Kinematics
    dyn: dyn.Dynamics
    ctl: ctl.Controllers
    log: Log


@lru_cache(maxsize=1)
def derive_all() -> Derivation:
    """Run steps 1-6 once, with symbolic parameters (robot-independent)."""
    log = Log()
    k = kin.derive_kinematics(log)
    dy = dyn.derive_dynamics(k, log)
    co = ctl.derive_controllers(k, dy, log)
    return Derivation(k, dy, co, log)


def exact(v: float) -> sp.Rational:
    """The decimal value written in the robot file, as an exact rational."""
    return sp.Rational(repr(float(v)))


def parameter_values(robot: Robot) -> dict:
    """Map the derivation's parameter symbols to the robot file's values (exact)."""
    p = robot.robot
    return {dyn.M: exact(p["M"]), dyn.I0: exact(p["I0"]), kin.r: exact(p["r"]),
            kin.l: exact(p["l"]), kin.l3: exact(p["l3"]), dyn.Iw: exact(p["Iw"]),
            dyn.c: exact(p["c"]), dyn.d: exact(p["d"])}


def current_pi_gains(robot: Robot) -> tuple[sp.Rational, sp.Rational]:
    """Discrete PI gains (duty per A, duty per A per sample) of the current loop (fig. 14).

    Pole-zero cancellation of the winding 1/(L s + R): Kp = L wc / V_bus, Ki = R wc / V_bus,
    with crossover wc = 2 pi f_current / 20 (a twentieth of the sampling rate).
    """
    m, fs = robot.motor, robot.rates["current_hz"]
    wc = 2 * math.pi * fs / 20
    return exact(m["L"] * wc / m["V_bus"]), exact(m["R"] * wc / m["V_bus"] / fs)


def _vec(prefix: str, n: int) -> tuple:
    return tuple(sp.Symbol(f"{prefix}_{i}", real=True) for i in range(n))


def _clamp(e, lo, hi):
    return sp.Min(sp.Max(e, lo), hi)


def generated_functions(robot: Robot) -> list[GenFunction]:
    """The single list of generated functions for one robot."""
    D = derive_all()
    num = parameter_values(robot)
    S = tuple(dyn.state)
    x_arg = Arg("x", S, "state [x, y, phi, eta1, eta2] (eta1 forward speed, eta2 = phi_dot)")
    tau_arg = Arg("tau", tuple(dyn.tau), "wheel torques [tau_R, tau_L], N m")

    def n(m):
        out = tuple(sp.sympify(e).xreplace(num) for e in m)
        for e in out:   # run-time division would be a singularity (and is banned on the PIC)
            bad = [p for p in e.atoms(sp.Pow) if p.exp.is_negative and p.base.free_symbols]
            if bad:
                raise DerivationError(f"generated expression divides by {bad[0].base}")
        return out

    fs = []
    fs.append(GenFunction(
        "dynamics", "x_dot = [S eta; M'^-1 (B' tau - C' eta)] (eqs. 9, 13)",
        (x_arg, tau_arg), (Out("xdot", n(D.dyn.xdot), "state derivative"),), False))
    fs.append(GenFunction(
        "output_point", "caster pivot (x + l3 sin phi, y - l3 cos phi) (section 3.2)",
        (x_arg,), (Out("p", n(D.ctl.p_bar), "output point, m"),), False))
    fs.append(GenFunction(
        "lyapunov", "Lyapunov law, eq. 14 with the K_D sign corrected",
        (x_arg, Arg("q_d", tuple(ctl.q_d), "desired pose [x_d, y_d, phi_d]"),
         Arg("Kp", tuple(ctl.Kp_l), "diagonal of K_P"), Arg("Kd", tuple(ctl.Kd_l), "diagonal of K_D")),
        (Out("tau", n(D.ctl.tau_lyapunov), "wheel torques [tau_R, tau_L], N m"),), True))
    fs.append(GenFunction(
        "computed_torque", "computed-torque law on the caster pivot, eqs. 15-16",
        (x_arg, Arg("p_d", tuple(ctl.p_d), "desired output point, m"),
         Arg("p_d_dot", tuple(ctl.p_d_dot), "its velocity, m/s"),
         Arg("p_d_ddot", tuple(ctl.p_d_ddot), "its acceleration, m/s^2"),
         Arg("Kp", tuple(ctl.Kp_c), "diagonal of K_P, 1/s^2"),
         Arg("Kd", tuple(ctl.Kd_c), "diagonal of K_D, 1/s")),
        (Out("tau", n(D.ctl.tau_ct), "wheel torques [tau_R, tau_L], N m"),), True))

    # Odometry: wheel-angle increments -> eta dt through eq. 12 inverted, midpoint heading.
    q_in, dth = _vec("q", 3), _vec("dtheta", 2)
    ds, dphi = n(D.kin.W.inv() * sp.Matrix(dth))
    phi_m = q_in[2] + dphi / 2
    fs.append(GenFunction(
        "odometry", "pose update from wheel-angle increments (eq. 12 inverted, midpoint rule)",
        (Arg("q", q_in, "pose [x, y, phi]"), Arg("dtheta", dth, "wheel-angle increments [R, L], rad")),
        (Out("q_next", (q_in[0] - ds * sp.sin(phi_m), q_in[1] + ds * sp.cos(phi_m), q_in[2] + dphi),
             "pose after one motion period"),), True))

    m = robot.motor
    i_max = exact(m["i_max"])
    tau_in = _vec("tau", 2)
    fs.append(GenFunction(
        "torque_to_current", "current reference tau / (N Kt), limited to +-i_max (fig. 14)",
        (Arg("tau", tau_in, "wheel torques [tau_R, tau_L], N m"),),
        (Out("i_ref", tuple(_clamp(t_ / (exact(m["N"]) * exact(m["Kt"])), -i_max, i_max)
                            for t_ in tau_in), "current references, A"),), True))
    kp, ki = current_pi_gains(robot)
    i_ref, i_meas, integ = _vec("i_ref", 2), _vec("i_meas", 2), _vec("integ", 2)
    err = [_clamp(a, -i_max, i_max) - b for a, b in zip(i_ref, i_meas)]
    integ_next = tuple(_clamp(s_ + ki * e, -1, 1) for s_, e in zip(integ, err))
    fs.append(GenFunction(
        "current_loop", "PI current control per wheel, clamped integrator (anti-windup), fig. 14",
        (Arg("i_ref", i_ref, "current references, A"), Arg("i_meas", i_meas, "measured currents, A"),
         Arg("integ", integ, "integrator states, duty")),
        (Out("duty", tuple(_clamp(kp * e + s_, -1, 1) for e, s_ in zip(err, integ_next)),
             "PWM duty, fraction of V_bus"),
         Out("integ_next", integ_next, "next integrator states, duty")), True))
    return fs
