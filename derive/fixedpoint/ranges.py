"""Input ranges and output formats of the fixed-point functions, from the robot file.

One rule per argument name (the names of derive.functions). Ranges, in SI units:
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

from fractions import Fraction

from .ir import FixedPointError
from .lower import InSpec, OutSpec


def _f(x) -> Fraction:
    return Fraction(x).limit_denominator(10**9) if isinstance(x, float) else Fraction(x)


def _sym(v):
    v = [_f(e) for e in v]
    return tuple(-e for e in v), tuple(v)


def input_spec(robot, fn_name: str, arg: str) -> InSpec:
    L = robot.limits
    w, h = (_f(a) / 2 for a in L["arena"])
    phi, v, om, a = _f(L["phi_max"]), _f(L["v_max"]), _f(L["omega_max"]), _f(L["a_max"])
    r, l = _f(robot.robot["r"]), _f(robot.robot["l"])
    i_max = _f(robot.motor["i_max"]) * Fraction(11, 10)
    if arg in ("Kp", "Kd"):
        if fn_name not in robot.gains:
            raise FixedPointError(f"{fn_name}.{arg}: no [gains.{fn_name}] in the robot file")
        g = robot.gains[fn_name][arg]
        return InSpec(16, tuple(Fraction(0) for _ in g), tuple(4 * _f(e) for e in g),
                      "gain, [0, 4 x robot file]")
    dth = 2 * (v + l * om) / (r * _f(robot.rates["motion_hz"]))
    table = {
        "x": (32, [w, h, phi, v, om], "state [x, y, phi, eta1, eta2]"),
        "q_d": (32, [w, h, phi], "desired pose [x, y, phi]"),
        "q": (32, [w, h, phi], "pose [x, y, phi]"),
        "p_d": (32, [w, h], "desired point"),
        "p_d_dot": (16, [v, v], "desired velocity, +-v_max"),
        "p_d_ddot": (16, [a, a], "desired acceleration, +-a_max"),
        "dtheta": (16, [dth, dth], "wheel-angle increments over one motion period"),
        "tau": (16, [_f(L["tau_max"])] * 2, "wheel torques, +-tau_max"),
        "i_ref": (16, [i_max, i_max], "current reference, +-1.1 i_max"),
        "i_meas": (16, [i_max, i_max], "measured current, +-1.1 i_max"),
        "integ": (16, [Fraction(1), Fraction(1)], "PI integrator state, [-1, 1]"),
    }
    if arg not in table:
        raise FixedPointError(f"{fn_name}.{arg}: no input range rule; add one in "
                              "derive/fixedpoint/ranges.py")
    bits, mags, doc = table[arg]
    lo, hi = _sym(mags)
    return InSpec(bits, lo, hi, doc)


def output_spec(robot, fn_name: str, arg: str, size: int) -> OutSpec:
    L = robot.limits
    if arg == "tau":
        lo, hi = _sym([_f(L["tau_max"])] * size)
        return OutSpec(16, lo, hi, doc="saturated at +-tau_max")
    if arg == "duty":
        lo, hi = _sym([Fraction(1)] * size)
        return OutSpec(16, lo, hi, doc="fraction of V_bus, saturated at [-1, 1]")
    if arg == "i_ref":
        lo, hi = _sym([_f(robot.motor["i_max"]) * Fraction(11, 10)] * size)
        return OutSpec(16, lo, hi, doc="saturated at +-1.1 i_max")
    if arg == "q_next":
        return OutSpec(32, feedback="q", doc="same format and range as q (fed back)")
    if arg == "integ_next":
        return OutSpec(16, feedback="integ", doc="same format and range as integ (fed back)")
    raise FixedPointError(f"{fn_name}.{arg}: no output format rule; add one in "
                          "derive/fixedpoint/ranges.py")


def specs_for(robot, fn) -> tuple[dict, dict]:
    ins = {a.name: input_spec(robot, fn.name, a.name) for a in fn.inputs}
    outs = {o.name: output_spec(robot, fn.name, o.name, len(o.exprs)) for o in fn.outputs}
    return ins, outs
