"""Wheel-list robot files: the `[[wheel]]` schema, its plausibility ranges and validation.

A robot file may list its wheels (Campion, Bastin, d'Andrea-Novel 1996, the paper's ref. [9]
and [22]) instead of the paper's `l`, `l3`, `r` scalars. Conventions: body frame x to the
robot's right, y forward (phi = 0 faces world +y), angles counter-clockwise from body x.
Every number is kept exact (plain numbers rationalised from their decimal text, angles may be
exact expressions such as "2*pi/3") so that the class and rank decisions of derive.general
are exact.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import PurePath

import sympy as sp

from .robot import GAIN_LAWS, TABLES, Robot, RobotFileError, _check_keys, _check_value
from .robot import _in_range as _scalar_in_range

WHEEL_TYPES = ("fixed", "steerable", "castor", "swedish")

#: Plausibility ranges, the one place they are written. key -> (lo, hi, lo_open, unit, why).
#: Values outside are refused with one line naming file, wheel index and key.
WHEEL_RANGES = {
    "at": (-5.0, 5.0, False, "m", "a wheel within 5 m of the body origin"),
    "heading": (-2 * math.pi, 2 * math.pi, False, "rad", "one turn either way"),
    "r": (0.005, 1.0, False, "m", "wheel radius 5 mm .. 1 m"),
    "Iw": (0.0, 1.0, False, "kg m^2", "spin inertia incl. reflected rotor, <= 1 kg m^2"),
    "Is": (0.0, 1.0, False, "kg m^2", "steered part about its vertical axis, <= 1 kg m^2"),
    "offset": (0.0, 0.5, True, "m", "castor trail > 0 (0 is a centred steerable wheel), <= 0.5 m"),
    "roller": (-math.pi / 3, math.pi / 3, False, "rad",
               "roller angle within +-60 deg (the constraint divides by cos(roller))"),
    "c": (0.0, 10.0, False, "N m s/rad", "spin friction >= 0, <= 10"),
    "cs": (0.0, 10.0, False, "N m s/rad", "steering friction >= 0, <= 10"),
}
ROBOT_RANGES = {
    "M": (0.0, 1000.0, True, "kg", "mass > 0, <= 1000 kg"),
    "I0": (0.0, 1000.0, True, "kg m^2", "inertia about the body origin > 0, <= 1000 kg m^2"),
    "com": (-2.0, 2.0, False, "m", "centre of mass within 2 m of the body origin"),
    "c": (0.0, 10.0, False, "N m s/rad", "spin friction of driven wheels >= 0, <= 10"),
}
#: Which keys each wheel type takes (besides the common ones) and which it requires.
_COMMON = ("type", "at", "heading", "r", "Iw", "c", "drive")
_KEYS = {"fixed": _COMMON, "steerable": _COMMON + ("Is", "cs", "steer"),
         "castor": _COMMON + ("Is", "cs", "steer", "offset"), "swedish": _COMMON + ("roller",)}
_REQUIRED = {"fixed": ("type", "at", "heading", "r"), "steerable": ("type", "at", "heading", "r"),
             "castor": ("type", "at", "heading", "r", "offset"),
             "swedish": ("type", "at", "heading", "r", "roller")}
_ANGLE_NAMES = {"pi": sp.pi, "sqrt": sp.sqrt}


@dataclass(frozen=True)
class Wheel:
    """One wheel of the list, every value exact (SymPy Rational or exact angle expression)."""

    index: int
    type: str
    at: tuple           # (px, py), m: wheel centre, or the steering pivot (steerable, castor)
    heading: sp.Expr    # rad: rolling direction from body x (plus beta when steered)
    r: sp.Expr
    Iw: sp.Expr
    Is: sp.Expr
    offset: sp.Expr     # castor trail b
    roller: sp.Expr     # Swedish roller angle gamma
    c: sp.Expr
    cs: sp.Expr
    drive: bool
    steer: bool

    @property
    def steered(self) -> bool:
        """Has a steering angle beta (centred steerable or castor)."""
        return self.type in ("steerable", "castor")

    @property
    def kept(self) -> bool:
        """A castor whose angle stays in q: it has inertia, friction or a motor."""
        return self.type == "castor" and bool(self.Is or self.Iw or self.c or self.cs
                                              or self.drive or self.steer)

    def as_json(self) -> dict:
        """Floats (and the exact text) for robot.json."""
        return {"type": self.type, "at": [str(v) for v in self.at], "heading": str(self.heading),
                "r": float(self.r), "Iw": float(self.Iw), "Is": float(self.Is),
                "offset": float(self.offset), "roller": str(self.roller), "c": float(self.c),
                "cs": float(self.cs), "drive": self.drive, "steer": self.steer}


@dataclass(frozen=True)
class WheelRobot(Robot):
    """A Robot described by its wheel list; `robot` holds M, I0, com, c."""

    wheels: tuple
    output: dict        # {"point": (px, py)} exact, or {"pose": True}

    @property
    def output_dim(self) -> int:
        return 3 if "pose" in self.output else 2


def exact_number(where: str, v) -> sp.Rational:
    """A plain TOML number as the exact rational of its decimal text."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise RobotFileError(f"{where}: must be a finite number")
    return sp.Rational(repr(float(v))) if isinstance(v, float) else sp.Integer(v)


def exact_angle(where: str, v) -> sp.Expr:
    """A number (rationalised) or an exact expression in pi and sqrt, such as "2*pi/3"."""
    if isinstance(v, str):
        # parse_expr evaluates Python: accept only numbers, + - * / ( ), pi and sqrt
        if not re.fullmatch(r"(?:[0-9.+\-*/() eE]|pi|sqrt)*", v):
            raise RobotFileError(f"{where}: must be a number or an expression in pi, sqrt, got {v!r}")
        try:
            e = sp.parse_expr(v, local_dict=dict(_ANGLE_NAMES), global_dict={"Integer": sp.Integer,
                              "Rational": sp.Rational, "Float": sp.Float, "Symbol": sp.Symbol})
        except Exception:   # parse_expr raises many types; the user sees one line
            raise RobotFileError(f"{where}: not an angle expression: {v!r}") from None
        if not isinstance(e, sp.Expr) or e.free_symbols or not e.is_real:
            raise RobotFileError(f"{where}: must be a number or an expression in pi, sqrt, got {v!r}")
        return sp.nsimplify(e, rational=True) if e.has(sp.Float) else e
    return exact_number(where, v)


def _in_range(where: str, key: str, v: sp.Expr, table: dict) -> None:
    lo, hi, lo_open, unit, why = table[key]
    fv = float(v)
    if fv < lo or fv > hi or (lo_open and fv <= lo):
        raise RobotFileError(f"{where}: {fv:g} {unit} is out of the plausible range "
                             f"{'(' if lo_open else '['}{lo:g}, {hi:g}] ({why})")


def _flag(where: str, v) -> bool:
    if not isinstance(v, bool):
        raise RobotFileError(f"{where}: must be true or false")
    return v


def parse_wheel(path: str, i: int, w, c_robot: sp.Expr) -> Wheel:
    """Validate one `[[wheel]]` table (index i, 0-based as in the file's order)."""
    where = f"{path}: wheel[{i}]"
    if not isinstance(w, dict):
        raise RobotFileError(f"{where}: must be a table")
    t = w.get("type")
    if t not in WHEEL_TYPES:
        raise RobotFileError(f"{where}.type: unknown wheel type {t!r} (expected one of "
                             f"{', '.join(WHEEL_TYPES)})")
    for k in w:
        if k not in _KEYS[t]:
            if t == "swedish" and k == "offset":
                raise RobotFileError(f"{where}.offset: a Swedish wheel has no offset (only castors "
                                     f"trail their pivot; the rollers take the side slip)")
            raise RobotFileError(f"{where}.{k}: unknown key for a {t} wheel (expected one of "
                                 f"{', '.join(_KEYS[t])})")
    for k in _REQUIRED[t]:
        if k not in w:
            raise RobotFileError(f"{where}.{k}: missing key")
    at = w["at"]
    if not (isinstance(at, list) and len(at) == 2):
        raise RobotFileError(f"{where}.at: must be a list of 2 numbers [px, py]")
    at = tuple(exact_angle(f"{where}.at", e) for e in at)   # numbers or exact ("sqrt(3)/10")
    for e in at:
        _in_range(f"{where}.at", "at", e, WHEEL_RANGES)
    vals = {"heading": exact_angle(f"{where}.heading", w["heading"])}
    _in_range(f"{where}.heading", "heading", vals["heading"], WHEEL_RANGES)
    drive = _flag(f"{where}.drive", w.get("drive", False))
    steer = _flag(f"{where}.steer", w.get("steer", False))
    defaults = {"Iw": 0, "Is": 0, "offset": 0, "roller": 0, "cs": 0, "c": c_robot if drive else 0}
    for k in ("r", "Iw", "Is", "offset", "roller", "c", "cs"):
        if k in w:
            conv = exact_angle if k == "roller" else exact_number
            vals[k] = conv(f"{where}.{k}", w[k])
            _in_range(f"{where}.{k}", k, vals[k], WHEEL_RANGES)
        else:
            vals[k] = sp.sympify(defaults[k])
    if steer and vals["Is"] == 0:
        raise RobotFileError(f"{where}.Is: must be > 0 with steer = true (the steering motor "
                             f"would drive a part without inertia)")
    if t == "steerable" and not steer and vals["Is"] == 0:
        raise RobotFileError(f"{where}.Is: a centred steerable wheel without a steering motor "
                             f"needs Is > 0, else its angle has no dynamics (use a castor)")
    return Wheel(index=i, type=t, at=at, drive=drive, steer=steer, **vals)


def parse_wheel_robot(data: dict, path: str) -> WheelRobot:
    """Validate a robot file with a `[[wheel]]` list and an `[output]` table."""
    tables = ["robot", "wheel", "output", "motor", "limits", "rates", "gains"]
    _check_keys(path, data, tables)
    rt = data["robot"]
    if not isinstance(rt, dict):
        raise RobotFileError(f"{path}: robot: must be a table")
    for k in rt:
        if k not in ROBOT_RANGES:
            raise RobotFileError(f"{path}: robot.{k}: unknown key with a wheel list (expected one "
                                 f"of {', '.join(ROBOT_RANGES)}; l, l3, r belong to the scalar form)")
    for k in ("M", "I0", "c"):
        if k not in rt:
            raise RobotFileError(f"{path}: robot.{k}: missing key")
    robot = {}
    for k in ("M", "I0", "c"):
        v = exact_number(f"{path}: robot.{k}", rt[k])
        _in_range(f"{path}: robot.{k}", k, v, ROBOT_RANGES)
        robot[k] = v
    com = rt.get("com", [0, 0])
    if not (isinstance(com, list) and len(com) == 2):
        raise RobotFileError(f"{path}: robot.com: must be a list of 2 numbers [cx, cy]")
    robot["com"] = tuple(exact_number(f"{path}: robot.com", e) for e in com)
    for e in robot["com"]:
        _in_range(f"{path}: robot.com", "com", e, ROBOT_RANGES)
    if robot["I0"] - robot["M"] * (robot["com"][0]**2 + robot["com"][1]**2) <= 0:
        raise RobotFileError(f"{path}: robot.I0: must exceed M |com|^2 (inertia about the centre "
                             f"of mass would not be positive)")
    wl = data["wheel"]
    if not (isinstance(wl, list) and wl):
        raise RobotFileError(f"{path}: wheel: must be a list of [[wheel]] tables")
    wheels = tuple(parse_wheel(path, i, w, robot["c"]) for i, w in enumerate(wl))
    ot = data["output"]
    if not isinstance(ot, dict) or set(ot) not in ({"point"}, {"pose"}):
        raise RobotFileError(f"{path}: output: must have exactly one of point = [px, py] or pose = true")
    if "pose" in ot:
        if ot["pose"] is not True:
            raise RobotFileError(f"{path}: output.pose: must be true (or give point = [px, py])")
        output = {"pose": True}
    else:
        p = ot["point"]
        if not (isinstance(p, list) and len(p) == 2):
            raise RobotFileError(f"{path}: output.point: must be a list of 2 numbers [px, py]")
        output = {"point": tuple(exact_number(f"{path}: output.point", e) for e in p)}
    other = {}
    for tname in ("motor", "limits", "rates"):   # the scalar file's tables, ranges and all
        keys = TABLES[tname]
        _check_keys(f"{path}: {tname}", data[tname], keys)
        other[tname] = {k: _check_value(f"{path}: {tname}.{k}", f"{tname}.{k}", data[tname][k])
                        for k in keys}
    gains = _parse_gains(data["gains"], path)
    floats = {"M": float(robot["M"]), "I0": float(robot["I0"]), "c": float(robot["c"]),
              "com": [float(e) for e in robot["com"]]}
    wr = WheelRobot(name=_stem(path), path=str(path), robot=floats, motor=other["motor"],
                    limits=other["limits"], rates=other["rates"], gains=gains, wheels=wheels,
                    output=output)
    for law, n in (("lyapunov", 3), ("computed_torque", wr.output_dim)):
        for k in ("Kp", "Kd"):   # over (x, y, phi), and over the output's dimension
            wr.check_gain_size(law, k, n)
    return wr


def exact_robot(wr: WheelRobot) -> dict:
    """M, I0, c, com as exact numbers (the file's decimal text)."""
    return {"M": sp.Rational(repr(wr.robot["M"])), "I0": sp.Rational(repr(wr.robot["I0"])),
            "c": sp.Rational(repr(wr.robot["c"])),
            "com": tuple(sp.Rational(repr(e)) for e in wr.robot["com"])}


def _stem(path: str) -> str:
    return PurePath(path).stem


def _parse_gains(g, path: str) -> dict:
    _check_keys(f"{path}: gains", g, list(GAIN_LAWS))
    out = {}
    for law in GAIN_LAWS:
        where = f"{path}: gains.{law}"
        _check_keys(where, g[law], ["Kp", "Kd"])
        out[law] = {}
        for k in ("Kp", "Kd"):
            v = g[law][k]
            if not (isinstance(v, list) and v):
                raise RobotFileError(f"{where}.{k}: must be a non-empty list of numbers (the diagonal)")
            out[law][k] = [_scalar_in_range(f"{where}.{k}[{i}]", f"gains.{k}", e)
                           for i, e in enumerate(v)]
    return out
