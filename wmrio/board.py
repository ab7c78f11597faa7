"""The one strict reader of the board file (``firmware/board.toml``): the schema and the
plausible range of every value, written once. The firmware's generator reads every table;
the simulator reads the sensors (``pyruntime.board``) through the same validation.

A missing, unknown, mistyped or implausible key is one line naming the file, the key, the
range and the value (``BoardError``).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

#: table -> key -> (kind, lo, hi, meaning); kind "int", "float" or a tuple of allowed strings.
#: Bounds are inclusive.
SCHEMA = {
    "motion_board": {
        "part": (("PIC18F26K22",), None, None, "the motion controller's part (firmware/README.md)"),
        "fosc_hz": ("int", 1_000_000, 64_000_000, "oscillator: the PIC18's 64 MHz at most"),
    },
    "axis_board": {
        "part": (("PIC18F4431",), None, None, "the axis controller's part"),
        "fosc_hz": ("int", 1_000_000, 40_000_000, "oscillator: the 18F4431's 40 MHz at most"),
        "pwm_postscale": ("int", 1, 16, "PWM time-base postscaler (PTCON0 PTOPS)"),
    },
    "axis_link": {
        "baud": ("int", 1_200, 4_000_000, "axis-link bit rate"),
    },
    "encoder": {
        "lines": ("int", 1, 100_000, "encoder lines per motor turn"),
        "quadrature": ("int", 1, 4, "counts per line (x1, x2 or x4 decoding)"),
        "velocity_window": ("int", 1, 1000, "motion periods of the firmware's speed average"),
    },
    "adc": {
        "zero": ("int", 0, 65535, "ADC counts at 0 A"),
        "counts_per_amp": ("float", 1e-3, 1e6, "ADC counts per ampere"),
    },
    "link": {
        "baud": ("int", 1_200, 4_000_000, "PC-link bit rate"),
        "timeout_s": ("float", 1e-3, 60.0, "no valid command for this long stops the motors"),
        "telemetry_hz": ("float", 1e-2, 1e4, "telemetry frames per second"),
    },
}


class BoardError(ValueError):
    """A board file that cannot be used; the message is the one line the user sees."""


def _value(path, where, v, rule):
    kind, lo, hi, _ = rule
    if isinstance(kind, tuple):
        if v not in kind:
            raise BoardError(f"{path}: {where}: must be one of {', '.join(map(repr, kind))}, got {v!r}")
        return v
    ok = isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "int":
        ok = ok and isinstance(v, int)
    if not ok or (isinstance(v, int) and not -2**63 <= v < 2**63) or not math.isfinite(v) \
            or not lo <= v <= hi:
        raise BoardError(f"{path}: {where}: must be {'an integer' if kind == 'int' else 'a number'}"
                         f" in [{lo:g}, {hi:g}], got {v!r}")
    return int(v) if kind == "int" else float(v)


def parse_board_doc(doc: dict, path: str = "<board>") -> dict:
    """Every table and key of a board document, checked: {table: {key: value}}."""
    for table in SCHEMA:
        if not isinstance(doc.get(table), dict):
            raise BoardError(f"{path}: [{table}]: missing table")
    for table in doc:
        if table not in SCHEMA:
            raise BoardError(f"{path}: [{table}]: unknown table (expected one of {', '.join(SCHEMA)})")
    out = {}
    for table, keys in SCHEMA.items():
        t = doc[table]
        for k in t:
            if k not in keys:
                raise BoardError(f"{path}: {table}.{k}: unknown key (expected one of "
                                 f"{', '.join(keys)})")
        out[table] = {}
        for k, rule in keys.items():
            if k not in t:
                raise BoardError(f"{path}: {table}.{k}: missing ({rule[3]})")
            out[table][k] = _value(path, f"{table}.{k}", t[k], rule)
    if out["encoder"]["quadrature"] not in (1, 2, 4):
        raise BoardError(f"{path}: encoder.quadrature: must be 1, 2 or 4, got "
                         f"{out['encoder']['quadrature']}")
    return out


def load_board_doc(path: str | Path) -> dict:
    """Read and validate a board file (one-line BoardError on bad input)."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise BoardError(f"{p}: board file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise BoardError(f"{p}: cannot read ({type(e).__name__})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise BoardError(f"{p}: not valid TOML ({e})") from None
    return parse_board_doc(doc, str(p))
