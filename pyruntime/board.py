"""The one reader of the board file (``firmware/board.toml``): the sensors as the robot
quantises them, for the float simulation and the SIL alike.

Only the keys read here are checked; other tables of the file (clock, PWM, link, further
boards) belong to the firmware and are left alone. A missing, unknown, mistyped or
implausible key in a table read here is one line naming the file, the key, the range and
the value (``BoardError``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

#: The checkout's board file, the default of ``--board``.
DEFAULT_BOARD = Path(__file__).resolve().parents[1] / "firmware" / "board.toml"

#: (table, key) -> (kind, lo, hi, meaning): the schema and plausibility range of every value
#: read here, written once. kind "int" or "float"; bounds inclusive.
SCHEMA = {
    "encoder": {
        "lines": ("int", 1, 100_000, "encoder lines per motor turn"),
        "quadrature": ("int", 1, 4, "counts per line (x1, x2 or x4 decoding)"),
        "velocity_window": ("int", 1, 1000, "motion periods of the firmware's speed average"),
    },
    "adc": {
        "zero": ("int", 0, 65535, "ADC counts at 0 A"),
        "counts_per_amp": ("float", 1e-3, 1e6, "ADC counts per ampere"),
    },
}
#: The PIC18F4431's ADC resolution (a property of the part, not of the board).
ADC_BITS = 10


class BoardError(ValueError):
    """A board file that cannot be used; the message is the one line the user sees."""


@dataclass(frozen=True)
class Board:
    """Encoder and current-sensor quantisation of the board."""

    path: str
    encoder_lines: int
    quadrature: int
    velocity_window: int
    adc_zero: int
    adc_counts_per_amp: float
    adc_bits: int = ADC_BITS

    def counts_per_wheel_rev(self, gear: float) -> float:
        """Encoder counts per wheel turn: lines x quadrature x gear ratio."""
        return self.encoder_lines * self.quadrature * gear

    @property
    def adc_max(self) -> int:
        return (1 << self.adc_bits) - 1

    @property
    def i_range(self) -> float:
        """Current at full scale either way, A."""
        return self.adc_zero / self.adc_counts_per_amp


def _value(path, where, v, kind, lo, hi):
    ok = isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "int":
        ok = ok and isinstance(v, int)
    if not ok or not math.isfinite(v) or not lo <= v <= hi:
        raise BoardError(f"{path}: {where}: must be {'an integer' if kind == 'int' else 'a number'}"
                         f" in [{lo:g}, {hi:g}], got {v!r}")
    return int(v) if kind == "int" else float(v)


def _tables(doc: dict) -> dict:
    """Where the tables read here live in the document (today: top level)."""
    return doc


def parse_board(doc: dict, path: str = "<board>") -> Board:
    """Validate the tables of a board document that the simulator reads."""
    top = _tables(doc)
    got = {}
    for table, keys in SCHEMA.items():
        t = top.get(table)
        if not isinstance(t, dict):
            raise BoardError(f"{path}: [{table}]: missing table")
        for k in t:
            if k not in keys:
                raise BoardError(f"{path}: {table}.{k}: unknown key (expected one of "
                                 f"{', '.join(keys)})")
        for k, (kind, lo, hi, _) in keys.items():
            if k not in t:
                raise BoardError(f"{path}: {table}.{k}: missing ({keys[k][3]})")
            got[(table, k)] = _value(path, f"{table}.{k}", t[k], kind, lo, hi)
    b = Board(str(path), got[("encoder", "lines")], got[("encoder", "quadrature")],
              got[("encoder", "velocity_window")], got[("adc", "zero")],
              got[("adc", "counts_per_amp")])
    if b.quadrature not in (1, 2, 4):
        raise BoardError(f"{path}: encoder.quadrature: must be 1, 2 or 4, got {b.quadrature}")
    if b.adc_zero > b.adc_max:
        raise BoardError(f"{path}: adc.zero: must be in [0, {b.adc_max}] ({b.adc_bits}-bit ADC), "
                         f"got {b.adc_zero}")
    return b


def load_board(path: str | Path = DEFAULT_BOARD) -> Board:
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
    return parse_board(doc, str(p))
