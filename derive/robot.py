"""Robot description: read and validate a robot TOML file (the pipeline's only input)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path


class RobotFileError(ValueError):
    """A robot file that cannot be used; the message is the one line the user sees."""


#: The scalar schema of the robot file with each value's plausible range, written once:
#: "table.key" -> (lo, hi, unit, reason), the closed interval [lo, hi]. The bounds span a
#: 10 g micro-robot to a 10 t vehicle; a value outside is a typo or a unit slip (mm for
#: m, g for kg), and the lower bounds keep every value well inside the float and 1e-9
#: rational resolution the derivation and the fixed-point lowering work with.
#: To add a key: add a row here (and to the robot files); parse_robot needs no change.
RANGES: dict[str, tuple[float, float, str, str]] = {
    "robot.M": (1e-2, 1e4, "kg", "10 g micro-robot to a 10 t vehicle"),
    "robot.I0": (1e-8, 1e6, "kg m^2", "M (size/2)^2 for sizes of 2 mm to 20 m at the masses of robot.M"),
    "robot.r": (1e-3, 10.0, "m", "wheel radius: 1 mm to 10 m"),
    "robot.l": (1e-3, 100.0, "m", "half the wheel track: a length of the robot"),
    "robot.l3": (1e-3, 100.0, "m", "|l3|, caster pivot behind (> 0) or ahead of the axle; "
                 "the computed-torque law divides by l3 (eq. 15, det B'' = -l3)"),
    "robot.Iw": (1e-10, 1e4, "kg m^2", "wheel plus reflected rotor inertia: 0.2 g wheel of 1 mm radius to a 10 t vehicle's"),
    "robot.c": (0.0, 1e3, "N m s/rad", "viscous friction at the wheel: none (0) to a heavy gearbox's"),
    "robot.d": (-100.0, 100.0, "m", "centre of mass ahead (> 0) or behind the axle: within the robot"),
    "motor.R": (1e-3, 1e3, "ohm", "terminal resistance: large traction motor to a micro-motor"),
    "motor.L": (1e-8, 1.0, "H", "terminal inductance: coreless micro-motor to a large wound motor"),
    "motor.Kt": (1e-5, 100.0, "N m/A", "torque constant: micro-motor to a large torque motor"),
    "motor.Ke": (1e-5, 100.0, "V s/rad", "back-EMF constant, equal to Kt in SI units"),
    "motor.N": (0.1, 1e4, "", "gear ratio: 10:1 overdrive to multi-stage gearheads"),
    "motor.V_bus": (1.0, 1e3, "V", "bus voltage: one cell to a traction battery"),
    "motor.i_max": (1e-3, 1e3, "A", "current limit: micro-motor to a traction motor"),
    "limits.v_max": (1e-3, 100.0, "m/s", "forward speed bound: 1 mm/s to 360 km/h"),
    "limits.omega_max": (1e-3, 1e3, "rad/s", "turn-rate bound"),
    "limits.tau_max": (1e-5, 1e5, "N m", "wheel torque bound"),
    "limits.a_max": (1e-3, 1e3, "m/s^2", "acceleration bound: up to 100 g"),
    "limits.arena": (1e-2, 1e4, "m", "each side of the arena: 1 cm to 10 km"),
    "limits.phi_max": (1e-2, 1e3, "rad", "heading bound: up to 160 turns either way"),
    "rates.current_hz": (1.0, 1e6, "Hz", "current-loop rate: up to 1 MHz PWM-synchronous sampling"),
    "rates.motion_hz": (1.0, 1e5, "Hz", "motion-loop rate"),
    "rates.camera_hz": (1e-2, 1e4, "Hz", "camera frame rate: one frame per 100 s to a high-speed camera"),
    "gains.Kp": (1e-6, 1e6, "", "each diagonal entry: > 0 (positive definite), closed-loop "
                 "bandwidths of 1 mHz to 1 kHz at the masses above"),
    "gains.Kd": (1e-6, 1e6, "", "each diagonal entry: > 0 (positive definite)"),
}
#: Keys whose value is a list of a fixed length (each element in the key's range).
SHAPES = {"limits.arena": 2}
#: Keys whose range is for the magnitude (the sign is free, 0 excluded by the range).
SIGNED = {"robot.l3"}
#: The laws with gains in the file. Their sizes are the laws' (derive.functions checks them;
#: pyruntime checks them against contract.json).
GAIN_LAWS = ("lyapunov", "computed_torque")


def _tables() -> dict[str, list[str]]:
    """{table: [keys]} of the scalar tables, in the order of RANGES."""
    t: dict[str, list[str]] = {}
    for k in RANGES:
        table, key = k.split(".")
        if table != "gains":
            t.setdefault(table, []).append(key)
    return t


TABLES = _tables()


def range_text(key: str) -> str:
    """'[lo, hi] unit' (or '|key| in ...') of a RANGES row, as the error messages print it."""
    lo, hi, unit, _ = RANGES[key]
    return f"[{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")


@dataclass(frozen=True)
class Robot:
    """Validated robot description: parameters of eqs. 1-16, motor, limits, rates, gains."""

    name: str
    path: str
    robot: dict
    motor: dict
    limits: dict
    rates: dict
    gains: dict  # {"lyapunov": {"Kp": [..3], "Kd": [..3]}, "computed_torque": {...2}}

    def check_gain_size(self, law: str, key: str, n: int) -> None:
        """The law takes n gains for `key` (its contract); one line naming file and key if not."""
        if len(self.gains[law][key]) != n:
            raise RobotFileError(f"{self.path}: gains.{law}.{key}: must be a list of {n} "
                                 f"numbers (the diagonal), got {len(self.gains[law][key])}")

    @property
    def params(self) -> dict:
        """The eq. 13 parameters M, I0, r, l, l3, Iw, c, d as floats."""
        return dict(self.robot)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _in_range(where: str, key: str, v) -> float:
    """v as a float if it is a number inside RANGES[key]; one line naming it otherwise."""
    if not _is_number(v):
        raise RobotFileError(f"{where}: must be a number, got {type(v).__name__}")
    lo, hi, _, reason = RANGES[key]
    mag = abs(v) if key in SIGNED else v
    # compared before float(): a TOML integer may be too large for a float
    if not (lo <= mag <= hi):
        what = "|value|" if key in SIGNED else "value"
        shown = f"{v:g}" if isinstance(v, float) else str(v) if len(str(v)) <= 20 else \
            f"an integer of {len(str(abs(v)))} digits"
        raise RobotFileError(f"{where}: {what} must be in {range_text(key)} ({reason}), got {shown}")
    return float(v)


def _check_value(where: str, key: str, v) -> float | list:
    if key in SHAPES:
        n = SHAPES[key]
        if not (isinstance(v, list) and len(v) == n):
            raise RobotFileError(f"{where}: must be a list of {n} numbers, got "
                                 f"{type(v).__name__}{f' of {len(v)}' if isinstance(v, list) else ''}")
        return [_in_range(where, key, e) for e in v]
    return _in_range(where, key, v)


def _check_keys(where: str, table, expected) -> None:
    if not isinstance(table, dict):
        raise RobotFileError(f"{where}: must be a table, got {type(table).__name__}")
    for k in table:
        if k not in expected:
            raise RobotFileError(f"{where}.{k}: unknown key (expected one of {', '.join(expected)})")
    for k in expected:
        if k not in table:
            raise RobotFileError(f"{where}.{k}: missing key")


def _check_consistency(path: str, t: dict) -> None:
    """Relations between values that no single range can express."""
    p = t["robot"]
    if p["I0"] < p["M"] * p["d"] ** 2:
        raise RobotFileError(
            f"{path}: robot.I0: must be >= M d^2 = {p['M'] * p['d'] ** 2:g} kg m^2 (the inertia "
            f"about the axle midpoint includes the centre of mass's, d from it), got {p['I0']:g}")


def parse_robot(data: dict, path: str = "<robot>") -> Robot:
    """Validate a parsed robot TOML document and return a Robot."""
    if "wheel" in data:   # a [[wheel]] list instead of l, l3, r: its schema is derive.wheels
        from .wheels import parse_wheel_robot   # wheels builds on this module's checks
        return parse_wheel_robot(data, path)
    _check_keys(path, data, list(TABLES) + ["gains"])
    tables = {}
    for tname, keys in TABLES.items():
        _check_keys(f"{path}: {tname}", data[tname], keys)
        tables[tname] = {k: _check_value(f"{path}: {tname}.{k}", f"{tname}.{k}", data[tname][k])
                         for k in keys}
    _check_consistency(path, tables)
    _check_keys(f"{path}: gains", data["gains"], list(GAIN_LAWS))
    gains = {}
    for law in GAIN_LAWS:
        where = f"{path}: gains.{law}"
        _check_keys(where, data["gains"][law], ["Kp", "Kd"])
        gains[law] = {}
        for g in ("Kp", "Kd"):
            v = data["gains"][law][g]
            if not (isinstance(v, list) and v):
                raise RobotFileError(f"{where}.{g}: must be a non-empty list of numbers (the diagonal), "
                                     f"got {type(v).__name__}")
            gains[law][g] = [_in_range(f"{where}.{g}[{i}]", f"gains.{g}", e) for i, e in enumerate(v)]
    for law in GAIN_LAWS:
        if len(gains[law]["Kp"]) != len(gains[law]["Kd"]):
            raise RobotFileError(f"{path}: gains.{law}: Kp and Kd must have the same length")
    return Robot(name=Path(path).stem, path=str(path), robot=tables["robot"],
                 motor=tables["motor"], limits=tables["limits"], rates=tables["rates"],
                 gains=gains)


def read_toml(path: str | Path, error: type[Exception] = RobotFileError) -> dict:
    """Parse a TOML file; unreadable or malformed input raises `error` with one line."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise error(f"{p}: cannot read: {e.strerror}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{p}: not valid TOML: {e}") from None


def load_robot(path: str | Path) -> Robot:
    """Read and validate a robot TOML file; raises RobotFileError with a one-line message."""
    return parse_robot(read_toml(path), str(path))


def ranges_markdown() -> str:
    """The RANGES table as Markdown rows (docs/exit-codes.md holds a copy; a test compares)."""
    rows = ["| key | range | unit | why |", "|---|---|---|---|"]
    for key, (lo, hi, unit, reason) in RANGES.items():
        shown = f"gains.<law>.{key.split('.')[1]}[i]" if key.startswith("gains.") else key
        rng = f"[{lo:g}, {hi:g}]"
        if key in SIGNED:
            rng = f"\\|value\\| in {rng}"
        if key in SHAPES:
            rng = f"each of {SHAPES[key]}: {rng}"
        rows.append(f"| `{shown}` | {rng} | {unit} | {reason.replace('|', chr(92) + '|')} |")
    return "\n".join(rows) + "\n"
