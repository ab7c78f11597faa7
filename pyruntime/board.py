"""The board as the simulator sees it: the sensors as the robot quantises them, for the
float simulation and the SIL alike. The file is read and checked whole by the one board
reader, ``wmrio.board`` (which the firmware's generator uses too)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from wmrio.board import SCHEMA, BoardError, load_board_doc, parse_board_doc  # noqa: F401 (re-exported)

#: The checkout's board file, the default of ``--board``.
DEFAULT_BOARD = Path(__file__).resolve().parents[1] / "firmware" / "board.toml"

#: The PIC18F4431's ADC resolution (a property of the part, not of the board).
ADC_BITS = 10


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


def parse_board(doc: dict, path: str = "<board>") -> Board:
    """Validate a board document (every table, wmrio.board) and keep the sensors."""
    b = parse_board_doc(doc, path)
    enc, adc = b["encoder"], b["adc"]
    board = Board(str(path), enc["lines"], enc["quadrature"], enc["velocity_window"],
                  adc["zero"], adc["counts_per_amp"])
    if board.adc_zero > board.adc_max:
        raise BoardError(f"{path}: adc.zero: must be in [0, {board.adc_max}] ({board.adc_bits}-bit "
                         f"ADC), got {board.adc_zero}")
    return board


def load_board(path: str | Path = DEFAULT_BOARD) -> Board:
    """Read and validate a board file (one-line BoardError on bad input)."""
    b = load_board_doc(path)
    return parse_board(b, str(path))
