"""THE contract: the list of generated functions with their arguments' shapes, the
fixed-point range and format of every argument, and the rate each function runs at, with
the robot's numbers substituted into the SymPy expressions. The CasADi emitter, the
fixed-point lowering, the manifest, ``contract.json`` (read by every consumer through
``wmrio.contract``) and the tests all iterate over it; adding a function means adding one
entry here.

Fixed-point input ranges, in SI units (from the robot file's ``[limits]``):
  positions x, y, p_d, q_d[0:2], q[0:2]  +-arena/2
  heading phi, q_d[2], q[2]              +-phi_max
  eta1, p_d_dot                          +-v_max
  eta2                                   +-omega_max
  p_d_ddot                               +-a_max
  Kp, Kd                                 [0, 4 x the robot file's gain]
  dtheta (per motion period)             +-2 (v_max + l omega_max) / (r motion_hz)
                                         (twice the largest wheel increment: slip margin)
  tau (input)                            +-tau_max
  i_ref, i_meas                          +-1.1 i_max
  integ                                  [-1, 1]
Outputs: tau saturates at +-tau_max, duty at [-1, 1]; q_next and integ_next take the
format and range of q and integ (they are fed back); i_ref saturates at +-1.1 i_max.
Containers: int32 for positions/pose (sub-mm resolution over the arena), int16 otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import sympy as sp

from . import controllers as ctl
from . import dynamics as dyn
from . import kinematics as kin
from .checks import DerivationError, Log
from .robot import Robot


#: Rates a function can run at: the robot file's ``[rates]`` key of each, or None (plant).
RATES = {"plant": None, "motion": "motion_hz", "current": "current_hz", "camera": "camera_hz"}


@dataclass(frozen=True)
class InSpec:
    """Fixed-point input: container bits and the real range of each element."""

    bits: int
    lo: tuple
    hi: tuple
    doc: str = ""


@dataclass(frozen=True)
class OutSpec:
    """Fixed-point output: container bits, optional saturation range, optional feedback.

    `feedback` names the input this output is fed back into on the next call (odometry's
    pose, the PI integrator): it then gets that input's Q format and range.
    """

    bits: int
    clamp_lo: tuple | None = None
    clamp_hi: tuple | None = None
    feedback: str | None = None
    doc: str = ""


@dataclass(frozen=True)
class Arg:
    """One input argument: a vector of scalar symbols, and its fixed-point range."""

    name: str
    symbols: tuple
    doc: str
    spec: InSpec | None = None

    @property
    def size(self) -> int:
        return len(self.symbols)


@dataclass(frozen=True)
class Out:
    """One output argument: a vector of expressions in the input symbols, and its format."""

    name: str
    exprs: tuple
    doc: str
    spec: OutSpec | None = None

    @property
    def size(self) -> int:
        return len(self.exprs)


@dataclass(frozen=True)
class GenFunction:
    """A generated function; fixed_point marks the ones lowered to C for the PIC."""

    name: str
    doc: str
    inputs: tuple
    outputs: tuple
    fixed_point: bool
    rate: str

    def specs(self) -> tuple[dict, dict]:
        """{input name: InSpec}, {output name: OutSpec} for the fixed-point lowering."""
        return {a.name: a.spec for a in self.inputs}, {o.name: o.spec for o in self.outputs}

    def signature(self) -> str:
        """``name(a[n], ...) -> b[m], ...`` (as wmrio.contract.FunctionSpec prints it)."""
        ins = ", ".join(f"{a.name}[{a.size}]" for a in self.inputs)
        outs = ", ".join(f"{o.name}[{o.size}]" for o in self.outputs)
        return f"{self.name}({ins}) -> {outs}"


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


def _f(x) -> Fraction:
    return Fraction(x).limit_denominator(10**9) if isinstance(x, float) else Fraction(x)


def _sym(bits: int, mags, doc: str) -> InSpec:
    """An input range symmetric about 0: +-mags elementwise."""
    v = tuple(_f(e) for e in mags)
    return InSpec(bits, tuple(-e for e in v), v, doc)


def _sat(bits: int, mags, doc: str) -> OutSpec:
    """An output saturated at +-mags elementwise."""
    v = tuple(_f(e) for e in mags)
    return OutSpec(bits, tuple(-e for e in v), v, doc=doc)


def _gain(robot: Robot, law: str, key: str, symbols: tuple, doc: str) -> InSpec:
    robot.check_gain_size(law, key, len(symbols))
    g = robot.gains[law][key]
    return InSpec(16, tuple(Fraction(0) for _ in g), tuple(4 * _f(e) for e in g),
                  f"{doc}; gain, [0, 4 x robot file]")


def _vec(prefix: str, n: int) -> tuple:
    return tuple(sp.Symbol(f"{prefix}_{i}", real=True) for i in range(n))


def _clamp(e, lo, hi):
    return sp.Min(sp.Max(e, lo), hi)


def generated_functions(robot: Robot) -> list[GenFunction]:
    """The single list of generated functions for one robot (shapes, ranges, rates)."""
    if getattr(robot, "wheels", None):   # a wheel list: the general derivation's list
        from .general_functions import general_functions   # it builds on this module
        return general_functions(robot)
    D = derive_all()
    num = parameter_values(robot)
    L = robot.limits
    w, h = (_f(a) / 2 for a in L["arena"])
    phi, v, om, acc = _f(L["phi_max"]), _f(L["v_max"]), _f(L["omega_max"]), _f(L["a_max"])
    tau_max, i_lim = _f(L["tau_max"]), _f(robot.motor["i_max"]) * Fraction(11, 10)
    r_, l_ = _f(robot.robot["r"]), _f(robot.robot["l"])
    dth_max = 2 * (v + l_ * om) / (r_ * _f(robot.rates["motion_hz"]))

    S = tuple(dyn.state)
    x_doc = "state [x, y, phi, eta1, eta2] (eta1 forward speed, eta2 = phi_dot)"
    x_arg = Arg("x", S, x_doc, _sym(32, [w, h, phi, v, om], x_doc))
    tau_arg = Arg("tau", tuple(dyn.tau), "wheel torques [tau_R, tau_L], N m")
    tau_out = _sat(16, [tau_max] * 2, "saturated at +-tau_max")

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
        (x_arg, tau_arg), (Out("xdot", n(D.dyn.xdot), "state derivative"),), False, "plant"))
    theta = (dyn.M, dyn.I0, dyn.Iw, dyn.c, dyn.d, kin.r, kin.l)
    keep = {k: v for k, v in num.items() if k not in theta}
    fs.append(GenFunction(
        "dynamics_param", "eqs. 9, 13 with the parameters as an input: the plant of model-mismatch "
        "campaigns (the controllers keep the nominal numbers)",
        (x_arg, tau_arg, Arg("theta", theta, "parameters [M, I0, Iw, c, d, r, l] (SI units)")),
        (Out("xdot", tuple(sp.sympify(e).xreplace(keep) for e in D.dyn.xdot), "state derivative"),),
        False, "plant"))
    fs.append(GenFunction(
        "output_point", "caster pivot (x + l3 sin phi, y - l3 cos phi) (section 3.2)",
        (x_arg,), (Out("p", n(D.ctl.p_bar), "output point, m"),), False, "motion"))
    eta = sp.Matrix(S[3:5])
    fs.append(GenFunction(
        "wheel_speeds", "wheel angular speeds [omega_R, omega_L] = W eta (eq. 12)",
        (x_arg,), (Out("omega", n(D.kin.W * eta), "wheel speeds, rad/s"),), False, "plant"))
    om_in = _vec("omega", 2)
    fs.append(GenFunction(
        "eta_from_wheels", "reduced velocities eta = W^-1 [omega_R, omega_L] (eq. 12 inverted)",
        (Arg("omega", om_in, "wheel speeds [omega_R, omega_L], rad/s"),),
        (Out("eta", n(D.kin.W.inv() * sp.Matrix(om_in)), "[eta1, eta2]: m/s, rad/s"),),
        False, "motion"))
    fs.append(GenFunction(
        "lyapunov", "Lyapunov law, eq. 14 with the K_D sign corrected",
        (x_arg, Arg("q_d", tuple(ctl.q_d), "desired pose [x_d, y_d, phi_d]",
                    _sym(32, [w, h, phi], "desired pose [x, y, phi]")),
         Arg("Kp", tuple(ctl.Kp_l), "diagonal of K_P", _gain(robot, "lyapunov", "Kp", ctl.Kp_l, "diagonal of K_P")),
         Arg("Kd", tuple(ctl.Kd_l), "diagonal of K_D", _gain(robot, "lyapunov", "Kd", ctl.Kd_l, "diagonal of K_D"))),
        (Out("tau", n(D.ctl.tau_lyapunov), "wheel torques [tau_R, tau_L], N m", tau_out),),
        True, "motion"))
    fs.append(GenFunction(
        "computed_torque", "computed-torque law on the caster pivot, eqs. 15-16",
        (x_arg, Arg("p_d", tuple(ctl.p_d), "desired output point, m", _sym(32, [w, h], "desired point")),
         Arg("p_d_dot", tuple(ctl.p_d_dot), "its velocity, m/s",
             _sym(16, [v, v], "desired velocity, +-v_max")),
         Arg("p_d_ddot", tuple(ctl.p_d_ddot), "its acceleration, m/s^2",
             _sym(16, [acc, acc], "desired acceleration, +-a_max")),
         Arg("Kp", tuple(ctl.Kp_c), "diagonal of K_P, 1/s^2",
             _gain(robot, "computed_torque", "Kp", ctl.Kp_c, "diagonal of K_P, 1/s^2")),
         Arg("Kd", tuple(ctl.Kd_c), "diagonal of K_D, 1/s",
             _gain(robot, "computed_torque", "Kd", ctl.Kd_c, "diagonal of K_D, 1/s"))),
        (Out("tau", n(D.ctl.tau_ct), "wheel torques [tau_R, tau_L], N m", tau_out),),
        True, "motion"))

    # Odometry: wheel-angle increments -> eta dt through eq. 12 inverted, midpoint heading.
    q_in, dth = _vec("q", 3), _vec("dtheta", 2)
    ds, dphi = n(D.kin.W.inv() * sp.Matrix(dth))
    phi_m = q_in[2] + dphi / 2
    fs.append(GenFunction(
        "odometry", "pose update from wheel-angle increments (eq. 12 inverted, midpoint rule)",
        (Arg("q", q_in, "pose [x, y, phi]", _sym(32, [w, h, phi], "pose [x, y, phi]")),
         Arg("dtheta", dth, "wheel-angle increments [R, L], rad",
             _sym(16, [dth_max, dth_max], "wheel-angle increments over one motion period"))),
        (Out("q_next", (q_in[0] - ds * sp.sin(phi_m), q_in[1] + ds * sp.cos(phi_m), q_in[2] + dphi),
             "pose after one motion period",
             OutSpec(32, feedback="q", doc="same format and range as q (fed back)")),),
        True, "motion"))

    fs += motor_functions(robot, 2, "wheel torques [tau_R, tau_L], N m")
    return check_functions(fs)


def check_functions(fs: list[GenFunction]) -> list[GenFunction]:
    """Every function runs at a known rate; fixed-point ones have a range for every argument."""
    for f in fs:
        if f.rate not in RATES:
            raise DerivationError(f"{f.name}: unknown rate {f.rate!r}")
        if f.fixed_point and any(a.spec is None for a in f.inputs + f.outputs):
            raise DerivationError(f"{f.name}: a fixed-point function needs a range for every argument")
    return fs


def motor_functions(robot: Robot, n: int, tau_doc: str) -> list[GenFunction]:
    """torque_to_current and current_loop for n motors, current_loop_1 for one (the axis
    controller's; fig. 14), from [motor] and [limits]."""
    m = robot.motor
    L = robot.limits
    tau_max, i_lim = _f(L["tau_max"]), _f(m["i_max"]) * Fraction(11, 10)
    fs = []
    i_max = exact(m["i_max"])
    tau_in = _vec("tau", n)
    fs.append(GenFunction(
        "torque_to_current", "current reference tau / (N Kt), limited to +-i_max (fig. 14)",
        (Arg("tau", tau_in, tau_doc,
             _sym(16, [tau_max] * n, "wheel torques, +-tau_max")),),
        (Out("i_ref", tuple(_clamp(t_ / (exact(m["N"]) * exact(m["Kt"])), -i_max, i_max)
                            for t_ in tau_in), "current references, A",
             _sat(16, [i_lim] * n, "saturated at +-1.1 i_max")),), True, "motion"))
    kp, ki = current_pi_gains(robot)
    fs.append(_current_loop("current_loop", "PI current control per wheel, clamped integrator "
                            "(anti-windup), fig. 14", n, kp, ki, i_max, i_lim, "s"))
    fs.append(_current_loop("current_loop_1", "PI current control of one wheel (an axis "
                            "controller, fig. 14): current_loop for one motor", 1, kp, ki, i_max,
                            i_lim, ""))
    return fs


def _current_loop(name: str, doc: str, n: int, kp, ki, i_max, i_lim, pl: str) -> GenFunction:
    """PI current loop of n motors (fig. 14): duty = clamp(Kp e + integ_next), integ_next =
    clamp(integ + Ki e) with e = clamp(i_ref, +-i_max) - i_meas; elementwise, so one motor's
    function is any motor's part of the n-motor one."""
    i_ref, i_meas, integ = _vec("i_ref", n), _vec("i_meas", n), _vec("integ", n)
    err = [_clamp(a, -i_max, i_max) - b for a, b in zip(i_ref, i_meas)]
    integ_next = tuple(_clamp(s_ + ki * e, -1, 1) for s_, e in zip(integ, err))
    return GenFunction(
        name, doc,
        (Arg("i_ref", i_ref, f"current reference{pl}, A",
             _sym(16, [i_lim] * n, "current reference, +-1.1 i_max")),
         Arg("i_meas", i_meas, f"measured current{pl}, A",
             _sym(16, [i_lim] * n, "measured current, +-1.1 i_max")),
         Arg("integ", integ, f"integrator state{pl}, duty", _sym(16, [1] * n, "PI integrator state, [-1, 1]"))),
        (Out("duty", tuple(_clamp(kp * e + s_, -1, 1) for e, s_ in zip(err, integ_next)),
             "PWM duty, fraction of V_bus", _sat(16, [1] * n, "fraction of V_bus, saturated at [-1, 1]")),
         Out("integ_next", integ_next, f"next integrator state{pl}, duty",
             OutSpec(16, feedback="integ", doc="same format and range as integ (fed back)"))),
        True, "current")


def _linear_matrix(f: GenFunction):
    """The constant matrix of a function that is linear in its only input, else None."""
    if len(f.inputs) != 1 or len(f.outputs) != 1:
        return None
    J = sp.Matrix(f.outputs[0].exprs).jacobian(sp.Matrix(f.inputs[0].symbols))
    rest = sp.Matrix(f.outputs[0].exprs) - J * sp.Matrix(f.inputs[0].symbols)
    if J.free_symbols or any(sp.simplify(e) != 0 for e in rest):
        return None
    return [[float(e) for e in J.row(i)] for i in range(J.rows)]


def contract(robot: Robot, funcs: list[GenFunction], command: str) -> dict:
    """contract.json: every generated function's argument shapes and rate (wmrio.contract).

    A function linear in its one input with constant coefficients (eq. 12's wheel speeds
    and their inverse) also carries its matrix, so consumers without CasADi (the firmware's
    generator) take eq. 12 from here instead of re-typing r/2 and r/(2l)."""
    def args(xs):
        return [{"name": a.name, "shape": [a.size], "doc": a.doc} for a in xs]
    out = {"robot": robot.name, "generated_by": f"{command} (do not edit)",
           "rates_hz": {k: robot.rates[v] for k, v in RATES.items() if v is not None},
           "functions": []}
    for f in funcs:
        d = {"name": f.name, "doc": f.doc, "rate": f.rate, "fixed_point": f.fixed_point,
             "inputs": args(f.inputs), "outputs": args(f.outputs)}
        mat = _linear_matrix(f)
        if mat is not None:
            d["matrix"] = mat
        out["functions"].append(d)
    return out
