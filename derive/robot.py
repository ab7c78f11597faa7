"""Robot description: read and validate a robot TOML file (the pipeline's only input)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path


class RobotFileError(ValueError):
    """A robot file that cannot be used; the message is the one line the user sees."""


# (table, key) -> expected kind: "pos" (> 0), "nonneg" (>= 0), "real", or ("vec", n, rule)
_SCALAR_RULES = {
    "robot": {"M": "pos", "I0": "pos", "r": "pos", "l": "pos", "l3": "l3",
              "Iw": "pos", "c": "nonneg", "d": "real"},
    "motor": {"R": "pos", "L": "pos", "Kt": "pos", "Ke": "pos", "N": "pos",
              "V_bus": "pos", "i_max": "pos"},
    "limits": {"v_max": "pos", "omega_max": "pos", "tau_max": "pos", "a_max": "pos",
               "arena": ("vec", 2, "pos"), "phi_max": "pos"},
    "rates": {"current_hz": "pos", "motion_hz": "pos", "camera_hz": "pos"},
}
#: The laws with gains in the file. Their sizes are the laws' (derive.functions checks them;
#: pyruntime checks them against contract.json).
GAIN_LAWS = ("lyapunov", "computed_torque")

_REASONS = {
    "pos": "must be > 0",
    "nonneg": "must be >= 0",
    "l3": "must be != 0: the computed-torque law divides by l3 (eq. 15, det B'' = -l3)",
}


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


def _check_value(where: str, v, rule) -> float | list:
    if isinstance(rule, tuple):
        _, n, inner = rule
        if not (isinstance(v, list) and len(v) == n and all(_is_number(e) for e in v)):
            raise RobotFileError(f"{where}: must be a list of {n} numbers")
        return [_check_value(where, e, inner) for e in v]
    if not _is_number(v):
        raise RobotFileError(f"{where}: must be a number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v):
        raise RobotFileError(f"{where}: must be finite")
    bad = ((rule == "pos" and v <= 0) or (rule == "nonneg" and v < 0)
           or (rule == "l3" and v == 0))
    if bad:
        raise RobotFileError(f"{where}: {_REASONS[rule]}, got {v:g}")
    return v


def _check_keys(where: str, table, expected) -> None:
    if not isinstance(table, dict):
        raise RobotFileError(f"{where}: must be a table")
    for k in table:
        if k not in expected:
            raise RobotFileError(f"{where}.{k}: unknown key (expected one of {', '.join(expected)})")
    for k in expected:
        if k not in table:
            raise RobotFileError(f"{where}.{k}: missing key")


def parse_robot(data: dict, path: str = "<robot>") -> Robot:
    """Validate a parsed robot TOML document and return a Robot."""
    if "wheel" in data:   # a [[wheel]] list instead of l, l3, r: its schema is derive.wheels
        from .wheels import parse_wheel_robot   # wheels builds on this module's checks
        return parse_wheel_robot(data, path)
    _check_keys(path, data, list(_SCALAR_RULES) + ["gains"])
    tables = {}
    for tname, rules in _SCALAR_RULES.items():
        _check_keys(f"{path}: {tname}", data[tname], list(rules))
        tables[tname] = {k: _check_value(f"{path}: {tname}.{k}", data[tname][k], rule)
                         for k, rule in rules.items()}
    _check_keys(f"{path}: gains", data["gains"], list(GAIN_LAWS))
    gains = {}
    for law in GAIN_LAWS:
        where = f"{path}: gains.{law}"
        _check_keys(where, data["gains"][law], ["Kp", "Kd"])
        gains[law] = {}
        for g in ("Kp", "Kd"):
            v = data["gains"][law][g]
            if not (isinstance(v, list) and v and all(_is_number(e) for e in v)):
                raise RobotFileError(f"{where}.{g}: must be a list of numbers (the diagonal)")
            if any(not (float(e) > 0 and math.isfinite(e)) for e in v):
                raise RobotFileError(f"{where}.{g}: not positive definite, every diagonal "
                                     f"entry must be > 0, got {v}")
            gains[law][g] = [float(e) for e in v]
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
