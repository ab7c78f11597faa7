"""The one place where the PC program and the virtual robot meet the firmware's host API.

Everything firmware-specific goes through here: the protocol (ids, Q16.16 reals, framing
from firmware/host/wmr_fw.py: ``encode``, ``decode_stream``), the modes, and the host build
``libwmr_fw.so`` (``wmr_fw_tick_io``: the whole firmware at the current rate, encoders and
ADC in, duty out; ``wmr_fw_rx`` / ``wmr_fw_tx``: the serial link's bytes).  If the
firmware's host API changes, this module changes and nothing else.
"""

from __future__ import annotations

import ctypes
import importlib.util
import json
import math
import struct
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("wmr_fw", ROOT / "firmware" / "host" / "wmr_fw.py")
wmr_fw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wmr_fw)

ID = wmr_fw.ID
MODE_IDLE, MODE_LYAPUNOV, MODE_COMPUTED_TORQUE = (wmr_fw.MODE_IDLE, wmr_fw.MODE_LYAPUNOV,
                                                  wmr_fw.MODE_COMPUTED_TORQUE)
# computed torque for the point l3 ahead of the axle (the pushing point)
MODE_COMPUTED_TORQUE_FRONT = wmr_fw.MODE_FRONT
TELEMETRY, STATUS = 0x81, 0x82
q16 = wmr_fw.q16
Q16 = wmr_fw.Q16


class FirmwareError(RuntimeError):
    """The host firmware cannot be built or loaded (one-line message)."""


def frame(name: str, seq: int, **fields) -> bytes:
    """One PC->PIC frame by message name; reals in SI units, converted to Q16.16."""
    conv = {k: ([q16(x) for x in v] if isinstance(v, (list, tuple)) else v) for k, v in fields.items()}
    return wmr_fw.encode(ID[name], seq, **conv)


class StreamDecoder:
    """Frames from a byte stream that arrives in pieces, with the firmware parser's rules
    (firmware/src/fw_proto.c fw_parser_poll; wmr_fw.decode_stream's, kept incremental):
    bytes before a SYNC are noise; a SYNC whose LEN is not its id's payload length (or whose
    id is not in ``ids``) is a bad header; a whole candidate whose CRC-32 fails is a bad
    CRC; each of these drops one byte and the search goes on. ``counts`` keeps the tallies;
    each stretch of dropped bytes between two good frames is one corrupt frame; ``spans``
    keeps each frame's [start, end) offset in the stream, when asked."""

    def __init__(self, ids=(TELEMETRY, STATUS), spans: bool = False):
        self.sizes = {mid: struct.calcsize(wmr_fw.MESSAGES[mid][1]) for mid in ids}
        self.buf, self.pos = b"", 0          # bytes not yet consumed, and the offset of buf[0]
        self.counts = {"frames": 0, "bad_header": 0, "bad_crc": 0, "noise": 0}
        self.corrupt_frames = 0
        self._dropping = False
        self.spans = [] if spans else None

    @property
    def dropped_bytes(self) -> int:
        c = self.counts
        return c["noise"] + c["bad_header"] + c["bad_crc"]

    def _drop(self, what: str, n: int = 1) -> None:
        """n bytes thrown away; a new stretch of dropped bytes counts one corrupt frame."""
        if n:
            self.counts[what] += n
            if not self._dropping:
                self._dropping = True
                self.corrupt_frames += 1

    def feed(self, data: bytes) -> list[tuple[int, int, dict]]:
        """(id, seq, fields) of each frame completed by data."""
        b, i, out = self.buf + bytes(data), 0, []
        while i < len(b):
            j = b.find(wmr_fw.SYNC, i)
            if j < 0:
                self._drop("noise", len(b) - i)
                i = len(b)
                break
            self._drop("noise", j - i)
            i = j
            if len(b) - i < 3:
                break
            n, mid = b[i + 1], b[i + 2]
            if self.sizes.get(mid) != n:
                self._drop("bad_header")
                i += 1
                continue
            if len(b) - i < 8 + n:
                break                               # unfinished: wait for more bytes
            if zlib.crc32(b[i + 1:i + 4 + n]) != struct.unpack_from("<I", b, i + 4 + n)[0]:
                self._drop("bad_crc")
                i += 1
                continue
            out.append((mid, b[i + 3], wmr_fw.decode_payload(mid, b[i + 4:i + 4 + n])))
            if self.spans is not None:
                self.spans.append((self.pos + i, self.pos + i + 8 + n))
            self.counts["frames"] += 1
            self._dropping = False
            i += 8 + n
        self.buf, self.pos = b[i:], self.pos + i
        return out


def telemetry_clock_hz(rates: dict) -> float:
    """Rate of TELEMETRY's tick: the firmware counts finished motion steps."""
    return float(rates["motion_hz"])


def telemetry_si(f: dict) -> dict:
    """TELEMETRY fields in SI units: q [m, m, rad], eta [m/s, rad/s], currents [A]."""
    return {"tick": f["tick"], "mode": f["mode"], "flags": f["flags"],
            "q": [v / Q16 for v in f["q"]], "eta": [v / Q16 for v in f["eta"]],
            "i_meas": [v / Q16 for v in f["i_meas"]], "i_ref": [v / Q16 for v in f["i_ref"]]}


class HostFirmware:
    """The host-built firmware with its board: encoders, ADC, PWM duty."""

    def __init__(self, build_dir: str | Path | None = None, robot: str | Path | None = None):
        out = Path(build_dir or ROOT / "build" / "firmware")
        lib = out / "libwmr_fw.so"
        robot = Path(robot or ROOT / "robots" / "paper.toml").resolve()
        gen = ROOT / "generated" / robot.stem / "c"
        try:   # make rebuilds only what changed (firmware sources, generated C)
            wmr_fw.build(out, targets=("lib",), ROBOT=robot, GEN=gen)
        except Exception as e:   # make's own message is long; one line here
            raise FirmwareError(f"cannot build the host firmware into {out} "
                                f"(run `make firmware`): {type(e).__name__}") from None
        self.fw = wmr_fw.Firmware(lib, own=True)   # an instance of its own: robots in threads
        self.board = json.loads((out / "gen" / "board.json").read_text())
        b = self.board
        self.counts_per_rad = b["encoder_counts_per_wheel_rev"] / (2 * math.pi)
        self.adc_zero, self.adc_per_amp = b["adc_zero_counts"], b["adc_counts_per_amp"]
        self.adc_max = (1 << b["adc_bits"]) - 1
        self.duty_scale = 1.0 / (1 << b["duty_frac_bits"])
        # argument buffers reused per call (the loop runs at the current rate in Python)
        self._qei, self._adc, self._duty = wmr_fw.U16x2(), wmr_fw.U16x2(), wmr_fw.I16x2()
        self._txbuf = (ctypes.c_uint8 * 4096)()
        self._tick_io = self.fw.f["tick_io"]

    def set_encoders(self, theta) -> None:
        """Wheel angles [rad] -> the free-running 16-bit counters (held until the next call)."""
        for k in (0, 1):
            self._qei[k] = int(math.floor(theta[k] * self.counts_per_rad)) & 0xFFFF

    def tick(self, i_r: float, i_l: float) -> tuple[float, float]:
        """One current period: armature currents [A] -> duty fractions (0 when off)."""
        z, g, top = self.adc_zero + 0.5, self.adc_per_amp, self.adc_max
        self._adc[0] = min(top, max(0, int(math.floor(z + g * i_r))))
        self._adc[1] = min(top, max(0, int(math.floor(z + g * i_l))))
        if not self._tick_io(self._qei, self._adc, self._duty):
            return 0.0, 0.0
        return self._duty[0] * self.duty_scale, self._duty[1] * self.duty_scale

    def rx(self, data: bytes) -> None:
        self.fw.rx(data)

    def tx(self) -> bytes:
        n = self.fw.f["tx"](self._txbuf, len(self._txbuf))
        return bytes(self._txbuf[:n])

    def status(self) -> dict:
        return self.fw.status()

    def peek(self) -> dict:
        return self.fw.peek()
