"""PC side of the firmware: the link protocol in Python and a ctypes wrapper of the host
build (libwmr_fw.so), for tests and the SIL simulator. Standard library only.

Protocol (firmware/README.md): 0xA5 | LEN | ID | SEQ | payload | CRC-32 (zlib.crc32 of
LEN..payload, little-endian). Reals are Q16.16 in int32; duty is Q15 in int16.
"""

from __future__ import annotations

import ctypes
import functools
import struct
import subprocess
import zlib
from pathlib import Path

SYNC = 0xA5
Q16 = 1 << 16
FIRMWARE_DIR = Path(__file__).resolve().parent.parent

MODE_IDLE, MODE_LYAPUNOV, MODE_COMPUTED_TORQUE, MODE_FRONT = 0, 1, 2, 3
FLAG_MOTORS_ON, FLAG_LINK_TIMEOUT, FLAG_MOTION_LATE, FLAG_BRIDGE_R, FLAG_BRIDGE_L = 1, 2, 4, 8, 16
AXIS_ID_WHEEL, AXIS_ID_REVERSE = 1, 2
EV_CURRENT, EV_RELEASE, EV_MOTION_START, EV_MOTION_END = 1, 2, 3, 4

# id: (name, struct format of the payload, field names with their lengths)
MESSAGES = {
    0x01: ("SET_MODE", "<B", [("mode", 1)]),
    0x02: ("LYAP_SETPOINT", "<3i", [("q_d", 3)]),
    0x03: ("CT_SETPOINT", "<6i", [("p_d", 2), ("p_d_dot", 2), ("p_d_ddot", 2)]),
    0x04: ("LYAP_GAINS", "<6i", [("Kp", 3), ("Kd", 3)]),
    0x05: ("CT_GAINS", "<4i", [("Kp", 2), ("Kd", 2)]),
    0x06: ("SET_POSE", "<3i", [("q", 3)]),
    0x07: ("HEARTBEAT", "<", []),
    0x08: ("GET_STATUS", "<", []),
    0x81: ("TELEMETRY", "<IBBBB3i2i2i2i2h", [("tick", 1), ("mode", 1), ("flags", 1), ("last_seq", 1),
                                             ("reserved", 1), ("q", 3), ("eta", 2), ("i_meas", 2),
                                             ("i_ref", 2), ("duty", 2)]),
    0x82: ("STATUS", "<19I", [(n, 1) for n in (
        "rx_frames", "rx_bad_header", "rx_bad_crc", "rx_truncated", "rx_bad_msg", "rx_noise",
        "rx_overflow", "tx_dropped", "motion_late", "motion_skipped", "current_overrun",
        "link_timeouts", "axis_timeouts_r", "axis_timeouts_l", "axis_stale", "axis_tx_dropped",
        "axis_rx_bad", "axis_link_bad_r", "axis_link_bad_l")]),
}
ID = {name: i for i, (name, _, _) in MESSAGES.items()}
COMMANDS = [i for i in MESSAGES if i < 0x80]
STATUS_FIELDS = [n for n, _ in MESSAGES[0x82][2]]


def q16(v: float) -> int:
    return int(round(v * Q16))


def encode(msg_id: int, seq: int = 0, **fields) -> bytes:
    """Frame bytes of one message; fields by name, vectors as sequences of ints."""
    _, fmt, names = MESSAGES[msg_id]
    flat = []
    for name, n in names:
        v = fields[name]
        flat.extend([v] if n == 1 else list(v))
    payload = struct.pack(fmt, *flat)
    body = bytes([len(payload), msg_id, seq & 0xFF]) + payload
    return bytes([SYNC]) + body + struct.pack("<I", zlib.crc32(body))


def decode_payload(msg_id: int, payload: bytes) -> dict:
    _, fmt, names = MESSAGES[msg_id]
    flat = list(struct.unpack(fmt, payload))
    out, k = {}, 0
    for name, n in names:
        out[name] = flat[k] if n == 1 else flat[k:k + n]
        k += n
    return out


def decode_stream(data: bytes, ids=None) -> list[tuple[int, int, dict]]:
    """Every valid frame in data (ids: the accepted message ids), same rules as the firmware."""
    ids = set(MESSAGES if ids is None else ids)
    out, i = [], 0
    while i + 3 <= len(data):
        if data[i] != SYNC:
            i += 1
            continue
        n, mid = data[i + 1], data[i + 2]
        if mid not in ids or struct.calcsize(MESSAGES[mid][1]) != n or i + 8 + n > len(data):
            i += 1
            continue
        body = data[i + 1:i + 4 + n]
        if zlib.crc32(body) != struct.unpack_from("<I", data, i + 4 + n)[0]:
            i += 1
            continue
        out.append((mid, data[i + 3], decode_payload(mid, data[i + 4:i + 4 + n])))
        i += 8 + n
    return out


# ---- axis link (firmware/src/fw_alink.h): 0x5A | TA | SEQ | payload | CRC-32 ----------------
AL_SYNC, AL_REQ, AL_REP = 0x5A, 0x40, 0x80
AL_REQ_FMT, AL_REP_FMT = "<hh", "<BHhhHH"
AL_REP_FIELDS = ("flags", "enc", "i_meas", "duty", "overruns", "link_bad")


def _al_frame(ta: int, seq: int, payload: bytes) -> bytes:
    body = bytes([ta, seq & 0xFF]) + payload
    return bytes([AL_SYNC]) + body + struct.pack("<I", zlib.crc32(body))


def al_request(seq: int, mode: int, i_ref: tuple[int, int]) -> bytes:
    """Master -> both axes (one frame): bridge mode (0 off, 1 on: TA = AL_REQ | mode) and
    each wheel's i_ref (right, left) in current_loop's format."""
    return _al_frame(AL_REQ | (mode & 1), seq, struct.pack(AL_REQ_FMT, i_ref[0], i_ref[1]))


def al_reply(axis: int, seq: int, flags=1, enc=0, i_meas=0, duty=0, overruns=0, link_bad=0) -> bytes:
    """Axis -> master, answering the request with this SEQ."""
    return _al_frame(AL_REP | axis, seq, struct.pack(AL_REP_FMT, flags, enc & 0xFFFF, i_meas, duty,
                                                     overruns & 0xFFFF, link_bad & 0xFFFF))


def al_decode_stream(data: bytes) -> list[tuple[int, int, dict]]:
    """Every valid axis-link frame in data: (TA, SEQ, fields), the firmware's rules."""
    out, i = [], 0
    while i + 2 <= len(data):
        ta = data[i + 1]
        n = 18 if ta in (AL_REP, AL_REP | 1) else 11 if ta in (AL_REQ, AL_REQ | 1) else 0
        if data[i] != AL_SYNC or not n or i + n > len(data) or \
                zlib.crc32(data[i + 1:i + n - 4]) != struct.unpack_from("<I", data, i + n - 4)[0]:
            i += 1
            continue
        if ta & AL_REP:
            f = dict(zip(AL_REP_FIELDS, struct.unpack(AL_REP_FMT, data[i + 3:i + n - 4])))
        else:
            i_r, i_l = struct.unpack(AL_REQ_FMT, data[i + 3:i + n - 4])
            f = {"mode": ta & 1, "i_ref": (i_r, i_l)}
        out.append((ta, data[i + 2], f))
        i += n
    return out


def build(out: Path, targets=("lib",), **make_vars) -> Path:
    """make -C firmware <targets> O=out (against generated/<robot>/c). Returns out."""
    args = ["make", "-s", "-C", str(FIRMWARE_DIR), *targets, f"O={out}"]
    args += [f"{k}={v}" for k, v in make_vars.items()]
    subprocess.run(args, check=True, capture_output=True, text=True)
    return Path(out)


class Status(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint32) for n in STATUS_FIELDS]


class Peek(ctypes.Structure):
    _fields_ = [("tick", ctypes.c_uint32), ("now", ctypes.c_uint32), ("mode", ctypes.c_uint8),
                ("motors_on", ctypes.c_uint8), ("timed_out", ctypes.c_uint8),
                ("pwm_enable", ctypes.c_uint8), ("q", ctypes.c_int32 * 3),
                ("eta", ctypes.c_int32 * 2), ("i_meas", ctypes.c_int32 * 2),
                ("i_ref", ctypes.c_int32 * 2), ("duty", ctypes.c_int16 * 2),
                ("link_age", ctypes.c_uint16), ("tau", ctypes.c_int32 * 2),
                ("axis_on", ctypes.c_uint8 * 2), ("axis_duty", ctypes.c_int16 * 2),
                ("axis_link_bad", ctypes.c_uint16 * 2), ("axis_integ", ctypes.c_int32 * 2)]


U16x2 = ctypes.c_uint16 * 2
I16x2 = ctypes.c_int16 * 2
I32x2 = ctypes.c_int32 * 2


class Firmware:
    """One firmware instance in a loaded libwmr_fw.so: the library's default instance, or
    with ``own=True`` an instance of its own (wmr_fw_create), which can run in a thread
    next to other instances."""

    def __init__(self, lib_path: str | Path, own: bool = False):
        self.lib = lib = ctypes.CDLL(str(lib_path))
        u8p, u32 = ctypes.POINTER(ctypes.c_uint8), ctypes.c_uint32
        sig = {
            "reset": (None, []), "tick": (None, []), "run": (None, [u32]),
            "set_sensors": (None, [U16x2, U16x2]), "get_pwm": (ctypes.c_uint8, [I16x2]),
            "tick_io": (ctypes.c_uint8, [U16x2, U16x2, I16x2]),
            "motion_step_io": (None, [U16x2, I32x2]),
            "rx": (u32, [ctypes.c_char_p, u32]), "tx": (u32, [u8p, u32]),
            "link_idle": (None, []),
            "status": (None, [ctypes.POINTER(Status)]),
            "peek": (None, [ctypes.POINTER(Peek)]), "msgs_handled": (u32, []),
            "sim_set_motion_cost": (None, [u32]), "trace_enable": (None, [ctypes.c_uint8]),
            "trace": (u32, [ctypes.POINTER(u32), u8p, u32]),
            "proto_roundtrip": (u32, [ctypes.c_char_p, u32, ctypes.c_uint8, u8p]),
            "state_save": (None, [ctypes.c_void_p]), "state_load": (None, [ctypes.c_void_p]),
            "axis_cut": (None, [ctypes.c_uint8, ctypes.c_uint8]),
            "axis_set_id": (None, [ctypes.c_uint8, ctypes.c_uint8]),
        }
        lib.wmr_fw_state_size.restype, lib.wmr_fw_state_size.argtypes = u32, []
        lib.wmr_fw_create.restype, lib.wmr_fw_create.argtypes = ctypes.c_void_p, []
        lib.wmr_fw_destroy.restype, lib.wmr_fw_destroy.argtypes = None, [ctypes.c_void_p]
        self.handle = lib.wmr_fw_create() if own else None
        if own and not self.handle:
            raise MemoryError("wmr_fw_create failed")
        self.f = {}
        for name, (res, args) in sig.items():
            if own:
                f = getattr(lib, "wmr_fwi_" + name)
                f.restype, f.argtypes = res, [ctypes.c_void_p, *args]
                self.f[name] = functools.partial(f, self.handle)
            else:
                f = getattr(lib, "wmr_fw_" + name)
                f.restype, f.argtypes = res, args
                self.f[name] = f
        self.reset()

    def close(self):
        """Free an own instance (the default one lives as long as the library)."""
        if self.handle:
            self.lib.wmr_fw_destroy(self.handle)
            self.handle = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def reset(self):
        self.f["reset"]()

    def set_sensors(self, qei=(0, 0), adc=(512, 512)):
        self.f["set_sensors"](U16x2(*(v & 0xFFFF for v in qei)), U16x2(*adc))

    def tick(self):
        self.f["tick"]()

    def run(self, ticks: int):
        self.f["run"](ticks)

    def pwm(self) -> tuple[list[int], int]:
        d = I16x2()
        en = self.f["get_pwm"](d)
        return list(d), en

    def tick_io(self, qei, adc) -> tuple[list[int], int]:
        d = I16x2()
        en = self.f["tick_io"](U16x2(*(v & 0xFFFF for v in qei)), U16x2(*adc), d)
        return list(d), en

    def motion_step_io(self, qei) -> list[int]:
        out = I32x2()
        self.f["motion_step_io"](U16x2(*(v & 0xFFFF for v in qei)), out)
        return list(out)

    def rx(self, data: bytes):
        self.f["rx"](data, len(data))

    def send(self, msg_id: int, seq: int = 0, **fields):
        self.rx(encode(msg_id, seq, **fields))

    def axis_cut(self, axis: int, cut: bool = True):
        """The request bus to one axis is cut (its watchdog must switch its bridge off)."""
        self.f["axis_cut"](axis, 1 if cut else 0)

    def axis_set_id(self, axis: int, id_bits: int):
        """Strap pins of one axis (AXIS_ID_WHEEL, AXIS_ID_REVERSE), read as at its reset."""
        self.f["axis_set_id"](axis, id_bits)

    def link_idle(self):
        self.f["link_idle"]()

    def tx(self) -> bytes:
        buf = (ctypes.c_uint8 * 65536)()
        n = self.f["tx"](buf, len(buf))
        return bytes(buf[:n])

    def status(self) -> dict:
        s = Status()
        self.f["status"](ctypes.byref(s))
        return {n: getattr(s, n) for n in STATUS_FIELDS}

    def peek(self) -> dict:
        p = Peek()
        self.f["peek"](ctypes.byref(p))
        return {n: (list(getattr(p, n)) if isinstance(getattr(p, n), ctypes.Array) else getattr(p, n))
                for n, _ in Peek._fields_}

    def set_motion_cost(self, ticks: int):
        self.f["sim_set_motion_cost"](ticks)

    def trace_enable(self, on: bool = True):
        self.f["trace_enable"](1 if on else 0)

    def trace(self, max_events: int = 1 << 16) -> list[tuple[int, int]]:
        ticks = (ctypes.c_uint32 * max_events)()
        evs = (ctypes.c_uint8 * max_events)()
        n = self.f["trace"](ticks, evs, max_events)
        return list(zip(ticks[:n], evs[:n]))

    def roundtrip(self, frame: bytes, to_firmware: bool = True) -> bytes:
        out = (ctypes.c_uint8 * 96)()
        n = self.f["proto_roundtrip"](frame, len(frame), 0 if to_firmware else 1, out)
        return bytes(out[:n])

    def save(self) -> ctypes.Array:
        buf = ctypes.create_string_buffer(self.lib.wmr_fw_state_size())
        self.f["state_save"](buf)
        return buf

    def load(self, buf):
        self.f["state_load"](buf)
