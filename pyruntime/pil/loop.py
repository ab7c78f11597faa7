"""The PIL lock-step: the motion image on gpsim, the host axes, the float motor plant.

Time is counted in current ticks (1/current_hz); tick j covers the image's instruction
cycles [t0 + j P_c, t0 + (j + 1) P_c) from t0, the cycle after the image started its
tick timer (Timer2), P_c = FW_MOTION_TICK_CYCLES / FW_MOTION_DIV. Host tick j, as the host
build runs a tick (firmware/src/fw_host_api.c): the axes' tick interrupt on the sensors of
the plant's state at the tick's start (encoder counters floor(theta x counts/rad) mod 2^16,
ADC counts), then their background on the axis-link bytes that arrived in the tick, then
one plant step of 1/current_hz with duty x V_bus held. Reply bytes an axis writes in its
tick interrupt go onto the image's axis-link UART at that tick's start.

gpsim is stopped (one break and resume each) only where the two sides must meet. The
bytes the image sent within a span between two stops are handed to the axes in the span's
last tick, which is exact when a request cannot have been complete before that tick. The
image sends one request per motion step (to both axes, 11 bytes at 160 cycles a byte: more
than a tick), at the step's start, whenever the step runs. So (exact, the default) each
motion period's first ``window`` (2) ticks end in a stop: a request begun in them cannot be
complete before the period's tick 1 (10 byte times from its first write). Outside those
windows a lasting break on the image's writes of SYNC to TXREG2 stops gpsim (gated by the
cycle counter, so that the on-time request's first write does not). While a request is
going out (a stop at its first write, a partial frame received, or TXSTA2's TRMT bit
clear at the window's stop), the next stop is the end of the first tick in which it can be
complete, then every tick until it is in. Stops also lie at each tick an axis sends its
reply (the axes' slots of fw_axis.c: each reply enters the UART at its tick's start) and
at a motion period's end when the caller has bytes for the next period's start (``period``'s
``next_quiet``: else gpsim runs on into the next period, and the host side ends the period
without it). ``every_tick`` stops at every tick (the reference the exact mode is checked
against); ``window=0`` stops at every request's first write instead of the windows;
``exact=False`` does without the TXREG2 stop (requests handed over at the span's end:
counted in ``inexact``).
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from pyruntime.fw_adapter import wmr_fw
from pyruntime.plant import current_periods, motor_substep
from pyruntime.sil.build import FW_FLAGS, SilError, _cc, firmware_config
from pyruntime.twins import Twins, project_root
from wmrio.contract import load_manifest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "pil"))
import session as gs  # noqa: E402  (tools/pil/session.py)

HERE = Path(__file__).resolve().parent
FW = ROOT / "firmware"


class PilInputError(ValueError):
    """PIL cannot run with what it was given (toolchain, image, options): exit 2."""


class PilRunError(RuntimeError):
    """The PIL run failed (gpsim crashed or hung, the image misbehaved): exit 1."""


# ----------------------------------------------------------------------------- checks
def check_toolchain() -> str:
    """The gpsim executable, else PilInputError saying to run make pil-toolchain."""
    exe = shutil.which("gpsim")
    if not exe:
        raise PilInputError("--controller pil needs gpsim and the PIC toolchain: run `make pil-toolchain`")
    return exe


def image_dir(twins: Twins) -> Path:
    """$WMR_PIL_IMAGE, else build/firmware/pic/motion of the checkout (make firmware)."""
    env = os.environ.get("WMR_PIL_IMAGE")
    return Path(env) if env else project_root(twins.robot) / "build" / "firmware" / "pic" / "motion"


def check_image(twins: Twins, board_path: Path, image: Path) -> Path:
    """The image folder if its .cod, .map and configuration are there and newer than every
    source they are built from; else PilInputError saying to run make firmware."""
    cod, mapf = image / "wmr_fw.cod", image / "wmr_fw.map"
    cfg = image.parent.parent / "gen" / "fw_config.h"
    for p in (cod, mapf, cfg):
        if not p.is_file():
            raise PilInputError(f"{p}: the motion image is missing: run `make firmware`")
    srcs = [*sorted((FW / "src").glob("*.[ch]")), *sorted((twins.gen_dir / "c").glob("*")),
            Path(board_path), Path(twins.robot.path)]
    newest = max(srcs, key=lambda p: p.stat().st_mtime)
    if newest.stat().st_mtime > cod.stat().st_mtime:
        raise PilInputError(f"{cod} is older than {newest.relative_to(ROOT) if newest.is_relative_to(ROOT) else newest}: "
                            "run `make firmware`")
    return image


def fw_config(image: Path) -> dict:
    """FW_* integers of the image's fw_config.h (build/firmware/gen, next to pic/)."""
    text = (image.parent.parent / "gen" / "fw_config.h").read_text()
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"#define (FW_\w+) (-?\d+)L?u?\b", text)}


def image_timing(twins: Twins, image: Path) -> tuple[dict, int, int]:
    """The image's FW_* configuration, its current ticks per motion period (checked against
    the robot file's) and its cycles per current tick; the toolchain checked first."""
    check_toolchain()
    cfg = fw_config(image)
    div = cfg["FW_MOTION_DIV"]
    if div != current_periods(twins):
        raise PilInputError(f"{image}: the image has {div} current ticks per motion period, "
                            f"the robot file {current_periods(twins)}: run `make firmware`")
    return cfg, div, cfg["FW_MOTION_TICK_CYCLES"] // div


def step_lengths(accesses) -> list[int]:
    """Cycles of each motion step from the accesses of ms_rel, (cycle, is_write) in order:
    fw_motion_step writes it first and ms_publish reads it last, so a step runs from a
    write to the last read before the next write (interrupts inside it included)."""
    out, start, last = [], None, None
    for c, w in accesses:
        if w:
            if start is not None and last is not None:
                out.append(last - start)
            start, last = c, None
        elif start is not None:
            last = c
    return out


# ----------------------------------------------------------------------------- host axes
def _gcc_install(args: list[str], so: Path, tmp: Path, what: str, cc: str | None = None) -> Path:
    """gcc (or `cc`) ARGS -o tmp/<so> -lm, then the library copied in beside ``so`` and renamed onto
    it (atomic: a concurrent build of the same hash is harmless); one line on failure."""
    so.parent.mkdir(parents=True, exist_ok=True)
    out = tmp / so.name
    r = subprocess.run([cc or _cc(), *args, "-o", str(out), "-lm"], capture_output=True, text=True)
    if r.returncode:
        raise SilError(f"{Path(cc or 'gcc').name} failed building {what}: {(r.stderr.strip().splitlines() or ['?'])[0]}")
    fd, part = tempfile.mkstemp(prefix=f".{so.name}.", dir=so.parent)
    os.close(fd)
    shutil.copyfile(out, part)
    os.replace(part, so)
    return so


def build_axes(twins: Twins, board_path: Path, build_dir: Path | None = None) -> Path:
    """libpilax_<hash>.so: pil_axes.c + the host build of fw_axis.c, fw_alink.c, hal_host.c
    and the generated laws, configured for this robot and board (gen_config.py)."""
    c_dir = twins.gen_dir / "c"
    build_dir = Path(build_dir) if build_dir else project_root(twins.robot) / "build" / "pil-loop"
    tmp = Path(tempfile.mkdtemp(prefix="pilax-"))
    try:
        gen = tmp / "gen"
        cfg = firmware_config(twins, Path(board_path), c_dir, gen)
        srcs = [HERE / "pil_axes.c", FW / "src" / "fw_axis.c", FW / "src" / "fw_alink.c", FW / "src" / "hal_host.c",
                c_dir / "wmr_control.c"]
        flags = [f for f in FW_FLAGS if f not in ("-flto", "-fvisibility=hidden")] + ["-shared"]
        h = hashlib.sha256(" ".join(flags).encode())
        for p in [*srcs, *cfg, *sorted((FW / "src").glob("*.h")), *sorted(c_dir.glob("*.h"))]:
            h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
        so = build_dir / f"libpilax_{h.hexdigest()[:16]}.so"
        if so.is_file():
            return so
        return _gcc_install([*flags, "-I", str(FW / "src"), "-I", str(gen), "-I", str(c_dir),
                             *map(str, srcs)], so, tmp, "the PIL axes")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def build_plant(F, build_dir: Path) -> Path:
    """libpilplant_<hash>.so: CasADi's C of the motor plant's step (motor_substep's F, as
    ``pil_plant(xp, V) -> xf``), gcc-built without FMA contraction; the same operations in
    the same order as CasADi's own evaluation of F (bit-identical: test_pil_loop.py). One
    ctypes call costs ~10 us against ~80 us for a call of F from Python (measured)."""
    x, v = ca.SX.sym("x", F.size1_in("x0")), ca.SX.sym("V", F.size1_in("p"))
    G = ca.Function("pil_plant", [x, v], [F(x0=x, p=v)["xf"]])
    tmp = Path(tempfile.mkdtemp(prefix="pilplant-"))
    try:
        cg = ca.CodeGenerator("pil_plant.c")
        cg.add(G)
        cg.generate(str(tmp) + os.sep)
        src = tmp / "pil_plant.c"
        flags = ["-O2", "-fPIC", "-shared", "-ffp-contract=off"]
        h = hashlib.sha256((" ".join(flags) + "\0").encode() + src.read_bytes())
        so = Path(build_dir) / f"libpilplant_{h.hexdigest()[:16]}.so"
        if so.is_file():
            return so
        return _gcc_install([*flags, str(src)], so, tmp, "the PIL plant")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class Plant:
    """The motor plant's step through libpilplant (build_plant): xp in place, V held."""

    def __init__(self, F, so: Path, xp0):
        D = ctypes.c_double
        self.n, nv = F.size1_in("x0"), F.size1_in("p")
        self._lib = ctypes.CDLL(str(so))
        self._f = self._lib.pil_plant
        self._f.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._f.restype = ctypes.c_int
        self._x, self._v, self._y = (D * self.n)(), (D * nv)(), (D * self.n)()
        P = ctypes.POINTER(D)
        self._arg = (P * 2)(ctypes.cast(self._x, P), ctypes.cast(self._v, P))
        self._res = (P * 1)(ctypes.cast(self._y, P))
        # work arrays: the generated function's (its sz_iw, sz_w) are far smaller than these
        self._iw = (ctypes.c_longlong * 256)()
        self._w = (D * 4096)()
        self.xp = np.frombuffer(self._x, dtype=np.float64)   # the state, in place
        self.xp[:] = xp0

    def step(self, V) -> None:
        self._v[:] = V
        if self._f(self._arg, self._res, self._iw, self._w, 0):
            raise PilRunError("the plant step failed")
        ctypes.memmove(self._x, self._y, 8 * self.n)


U16x2, I16x2, I32x2, U8x2 = ctypes.c_uint16 * 2, ctypes.c_int16 * 2, ctypes.c_int32 * 2, ctypes.c_uint8 * 2


class Axes:
    """The two host axis controllers (pil_axes.c) of one run."""

    def __init__(self, so: Path):
        self.lib = lib = ctypes.CDLL(str(so))
        vp = ctypes.c_void_p
        lib.pil_ax_new.restype = vp
        lib.pil_ax_free.argtypes = [vp]
        lib.pil_ax_isr.restype = ctypes.c_uint8
        lib.pil_ax_isr.argtypes = [vp, U16x2, U16x2, I16x2]
        lib.pil_ax_poll.argtypes = [vp, ctypes.c_char_p, ctypes.c_uint32]
        lib.pil_ax_tx.restype = ctypes.c_uint32
        lib.pil_ax_tx.argtypes = [vp, ctypes.POINTER(ctypes.c_uint8), ctypes.c_uint32]
        lib.pil_ax_cut.argtypes = [vp, ctypes.c_uint8, ctypes.c_uint8]
        lib.pil_ax_peek.argtypes = [vp, U8x2, I16x2, I32x2, U16x2]
        lib.pil_ax_tx_wait.restype = ctypes.c_uint8
        lib.pil_ax_tx_wait.argtypes = [vp]
        self.h = lib.pil_ax_new()
        if not self.h:
            raise MemoryError("pil_ax_new failed")
        self._out = (ctypes.c_uint8 * 256)()
        self._duty = I16x2()

    def isr(self, qei, adc) -> tuple[list[int], int]:
        en = self.lib.pil_ax_isr(self.h, U16x2(*qei), U16x2(*adc), self._duty)
        return list(self._duty), en

    def poll(self, data: bytes) -> None:
        self.lib.pil_ax_poll(self.h, data, len(data))

    def tx(self) -> bytes:
        n = self.lib.pil_ax_tx(self.h, self._out, 256)
        return bytes(self._out[:n])

    def tx_wait(self) -> int:
        """Ticks until the next reply goes out (0: none pending)."""
        return self.lib.pil_ax_tx_wait(self.h)

    def cut(self, k: int, cut: bool) -> None:
        self.lib.pil_ax_cut(self.h, k, 1 if cut else 0)

    def peek(self) -> dict:
        on, duty, integ, bad = U8x2(), I16x2(), I32x2(), U16x2()
        self.lib.pil_ax_peek(self.h, on, duty, integ, bad)
        return {"on": list(on), "duty": list(duty), "integ": list(integ), "link_bad": list(bad)}

    def close(self) -> None:
        if self.h:
            self.lib.pil_ax_free(self.h)
            self.h = None


# ----------------------------------------------------------------------------- faults
class AxisOutage:
    """Fault: the axis link of some axes cut over the ticks [j0, j1): the image's request
    bytes do not reach them, nor do their replies reach the image; records what was
    withheld and each axis's bridge (fw_ax.on) at every change, tick by tick."""

    def __init__(self, j0: int, j1: int, axes: tuple):
        self.j0, self.j1, self.axes = j0, j1, tuple(axes)
        self.withheld = [0, 0]          # request bytes kept from each axis
        self.replies_dropped = [0, 0]   # reply frames kept from the image
        self.bridge = []                # (tick, axis, on) at each change of an axis's bridge
        self._on = [None, None]
        self._cut = False

    def rx(self, j: int, axes: "Axes", data: bytes) -> None:
        """Before tick j's background: the cut set (or lifted) for the bytes of tick j."""
        cut = self.j0 <= j < self.j1
        if cut != self._cut:
            for a in self.axes:
                axes.cut(a, cut)
            self._cut = cut
        if cut:
            for a in self.axes:
                self.withheld[a] += len(data)

    def isr(self, j: int, axes: "Axes", reply: bytes) -> bytes:
        """After tick j's interrupt: the bridges recorded; the reply bytes that reach the image."""
        for a, on in enumerate(axes.peek()["on"]):
            if on != self._on[a]:
                self.bridge.append((j, a, on))
                self._on[a] = on
        if not reply or not self.j0 <= j < self.j1:
            return reply
        n = len(wmr_fw.al_reply(0, 0))
        out = b""
        for i in range(0, len(reply), n):   # whole 18-byte replies (pil_ax_tx: the axes' ring)
            fr = reply[i:i + n]
            if fr[0] == wmr_fw.AL_SYNC and (fr[1] & 1) in self.axes:
                self.replies_dropped[fr[1] & 1] += 1
            else:
                out += fr
        return out


# ----------------------------------------------------------------------------- lock-step
class Loop:
    """One closed loop: gpsim session + host axes + motor plant, advanced period by period.

    ``period(pc_out) -> dict`` runs one motion period: the PC's bytes ``pc_out`` enter the
    PC UART at its start; returns the period's record (true state at its end, the i_ref of
    the request the image sent in it, measured-current range, AX bytes)."""

    def __init__(self, twins: Twins, board, image: Path, axes_so: Path, xp0, timeout: float = 30.0,
                 axis_cut: tuple = (), exact: bool = True, every_tick: bool = False,
                 window: int = 2, axis_outage: AxisOutage | None = None):
        self.cfg, self.div, self.Pc = image_timing(twins, image)
        cfg = self.cfg
        self.F, _ = motor_substep(twins)
        self.plant = Plant(self.F, build_plant(self.F, axes_so.parent), xp0)
        lay = twins.layouts
        self.nx, self.nw, self.ni = lay.n_x, lay.n_wheels, lay.n_i
        self.counts_per_rad = board.counts_per_wheel_rev(twins.robot.motor["N"]) / (2 * math.pi)
        self.adc_k, self.adc_zero, self.adc_max = board.adc_counts_per_amp, board.adc_zero, board.adc_max
        self.v_bus = twins.robot.motor["V_bus"]
        self.i_frac = self._i_ref_frac(twins)
        self.axes = Axes(axes_so)
        self.session = None
        try:
            # the motion step's start (fw_motion_step writes ms_rel) and end (ms_publish reads
            # it last) in gpsim's log: cycles per step without stopping the simulation
            syms = gs.image_run.gpsim_run.parse_map(str(image / "wmr_fw.map"))
            self.ms_rel = syms["_ms_rel"][0] if "_ms_rel" in syms else None
            self.session = gs.Session(image, {"PC": cfg["FW_UART_BAUD"], "AX": cfg["FW_AL_BAUD"]}, timeout,
                                      watch=() if self.ms_rel is None else (self.ms_rel,),
                                      break_tx=exact and not every_tick,
                                      gate_tx=exact and not every_tick and window > 0, peek_tx=True)
            self.t0 = self.session.boot()
        except gs.SessionError as e:
            self.close()
            raise PilRunError(str(e)) from None
        self.exact = exact           # stop at the image's first write of each request (TXREG2)
        self.every_tick = every_tick  # stop at every tick (the reference)
        # exact: the first `window` ticks of each period are a window in which a write of
        # TXREG2 does not stop gpsim (the on-time request's), ended by a stop; 0: no window
        self.window = window if exact and not every_tick else 0
        if self.window > 1 and (window - 1) * self.Pc > (len(wmr_fw.al_request(0, 0, (0, 0))) - 1) * \
                10 * (cfg["FW_FOSC_HZ"] // 4) // cfg["FW_AL_BAUD"]:
            raise PilInputError(f"window={window}: a request begun in the window could be complete before "
                                "its last tick")
        self.request_ticks = []      # the tick in which each request of self.requests came in
        self.j = 0                   # host ticks done (boundary j reached by gpsim too)
        self.k = 0                   # motion periods done
        self.al_buf = b""
        self.requests = []           # (period, seq, mode, (i_ref right, left)) of every request seen
        self.i_ref = [0] * self.ni   # the latest request's i_ref (format's integers)
        self.inexact = 0             # requests whose completing tick the stops did not pin down
        # one AX byte takes 10 bit times (8N1)
        self.tx_writes = 0           # writes of SYNC to TXREG2 stopped at
        self.req_len = len(wmr_fw.al_request(0, 0, (0, 0)))
        self.byte_cycles = 10 * (cfg["FW_FOSC_HZ"] // 4) // cfg["FW_AL_BAUD"]
        if (self.req_len - 1) * self.byte_cycles < self.Pc:
            raise PilInputError(f"{image}: a request ({self.req_len} bytes at {cfg['FW_AL_BAUD']} baud) is "
                                "shorter than a current tick: its completing tick cannot be pinned")
        self.ax_replies = 0
        self.replies = []            # (period, tick, seq, axis, enc) of every reply put on the link
        self.tx_first = None         # a request going out: its first write's cycle (or a lower bound)
        self._isr_done = False       # tick self.j's interrupt has run (its duty: self._duty)
        self._duty = None
        self._rx_tick = b""          # axis-link bytes of tick self.j so far
        self._span = None            # gpsim ran ahead of the host: (last tick, bytes, start cycle, hit)
        self._quiet = False          # the caller said the next period brings no PC bytes
        self.wall = 0.0
        for k in axis_cut:
            self.axes.cut(k, True)
        self.axis_outage = axis_outage   # fault hook (AxisOutage), else None

    @staticmethod
    def _i_ref_frac(twins: Twins) -> int:
        m = load_manifest(twins.gen_dir / "c")
        fr = {f.frac for f in m.fmt("current_loop", "i_ref")}
        if len(fr) != 1:
            raise PilInputError("manifest: the wheels' i_ref formats differ; the axis link carries one")
        return fr.pop()

    @property
    def xp(self) -> np.ndarray:
        """The plant's state (a view: copy it to keep it)."""
        return self.plant.xp

    # sensors of the plant's state (pyruntime/sil/sil_loop.c fw_sensors)
    def _sensors(self):
        th = self.xp[self.nx:self.nx + self.nw]
        cnt = [int(math.floor(v * self.counts_per_rad)) for v in th]
        i = self.xp[self.nx + self.nw:self.nx + self.nw + self.ni]
        adc = [min(max(int(math.floor(v * self.adc_k + self.adc_zero + 0.5)), 0), self.adc_max) for v in i]
        return [c & 0xFFFF for c in cnt], adc

    def _isr(self):
        """Host tick interrupt of tick self.j: duty, and the reply bytes to inject now."""
        qei, adc = self._sensors()
        duty, _ = self.axes.isr(qei, adc)
        self._adc.append(adc)
        if self.axis_outage is not None:
            return duty, self.axis_outage.isr(self.j, self.axes, self.axes.tx())
        return duty, self.axes.tx()

    def _tick_rest(self, duty, rx: bytes):
        """Background of tick self.j on rx, then the plant over the tick."""
        if self.axis_outage is not None:
            self.axis_outage.rx(self.j, self.axes, rx)
        self.axes.poll(rx)
        self.plant.step([d * self.v_bus / 32768.0 for d in duty])
        self.j += 1

    def _decode_al(self, data: bytes) -> list:
        """The complete requests in the axis-link bytes so far (wmr_fw's al_* codec): (TA,
        SEQ, fields) each; the bytes after the last one are kept for the next call."""
        self.al_buf += data
        fr = wmr_fw.al_decode_stream(self.al_buf)
        if fr:
            ta, seq, f = fr[-1]
            last = (wmr_fw.al_request(seq, f["mode"], f["i_ref"]) if not ta & wmr_fw.AL_REP else b"")
            i = self.al_buf.rfind(last) if last else -1
            self.al_buf = self.al_buf[i + len(last):] if i >= 0 else self.al_buf[-32:]
        elif len(self.al_buf) > 64:
            self.al_buf = self.al_buf[-32:]
        return [(ta, seq, f) for ta, seq, f in fr if not ta & wmr_fw.AL_REP]

    def period(self, pc_out: bytes = b"", next_quiet: bool = False) -> dict:
        """One motion period (ticks div k .. div (k + 1)); see the class docstring.
        ``next_quiet``: the next period's pc_out is empty, so gpsim may run past this
        period's end without a stop there (the host side still ends at it)."""
        t = time.perf_counter()
        s, div, Pc = self.session, self.div, self.Pc
        end = (self.k + 1) * div
        self._adc = []
        got = 0                       # requests completed in this period
        if pc_out and (self._span is not None or s.cycle != self.t0 + self.j * Pc):
            raise PilRunError("internal: PC bytes for a period gpsim has already entered "
                              "(the previous period was said to be followed by a quiet one)")
        send = {"PC": pc_out} if pc_out else {}
        try:
            while self.j < end:
                if not self._isr_done:      # the tick interrupt of tick self.j
                    self._duty, reply = self._isr()
                    self._isr_done = True
                    if reply:
                        if self._span is not None:   # cannot happen: a stop is at every due reply
                            raise PilRunError("internal: an axis reply fell inside a span")
                        send["AX"] = send.get("AX", b"") + reply
                        for ta, seq, f in wmr_fw.al_decode_stream(reply):
                            self.replies.append((self.k, self.j, seq, ta & 1, f["enc"]))
                        self.ax_replies += 1
                if self._span is None:
                    self._span = self._run_span(send, end + div if next_quiet else end)
                    send = {}
                last, rx, c0, hit, lb = self._span
                if self.j < last:            # the span's ticks before its last
                    self._tick_rest(self._duty, self._rx_tick)
                    self._rx_tick = b""
                    self._isr_done = False
                    continue
                self._span = None
                got += self._take(rx, last, c0, lb, hit)
                if hit:                      # stopped inside tick last at a write of SYNC
                    continue
                self._tick_rest(self._duty, self._rx_tick)
                self._rx_tick = b""
                self._isr_done = False
        except gs.SessionError as e:
            self.close()
            raise PilRunError(str(e)) from None
        self.k += 1
        self.wall += time.perf_counter() - t
        a = np.array(self._adc, float)
        i_meas = (a - self.adc_zero) / self.adc_k
        return {"xp": self.xp.copy(), "i_ref": [v / (1 << self.i_frac) for v in self.i_ref],
                "i_meas_min": i_meas.min(axis=0), "i_meas_max": i_meas.max(axis=0), "requests": got}

    def periods(self, outs: list) -> list[dict]:
        """len(outs) motion periods, the PC's bytes outs[i] at period i's start (a stop at a
        period's end only before a period with PC bytes, and at the block's end); each
        period's record, with the latest request's i_ref as integers (``i_ref_int``)."""
        recs = []
        for i, o in enumerate(outs):
            recs.append(self.period(o, next_quiet=i + 1 < len(outs) and outs[i + 1] == b""))
            recs[-1]["i_ref_int"] = list(self.i_ref)
        return recs

    def _run_span(self, send: dict, horizon: int) -> tuple:
        """Run gpsim from the host's position (tick self.j, its interrupt done) to the next
        stop: the tick a reply is due, the horizon (the period's end, or the next one's when
        the next period is quiet), the end of the next window; while a request is going out,
        the end of the first tick in which it can be complete and then every tick; else
        (exact) also the image's next write of SYNC to TXREG2 outside the windows.
        Returns (the span's last tick, its axis-link bytes, its start cycle, hit, lb): lb is
        the earliest cycle at which a request's first write in the span that did not stop
        it can have come (with the windows: at or after the window's start)."""
        s, div, Pc, j = self.session, self.div, self.Pc, self.j
        stop = j + 1 if self.every_tick else horizon
        w = self.axes.tx_wait()
        if w:
            stop = min(stop, j + w)
        gate = None
        if self.window:
            m = j // div if j % div < self.window else j // div + 1   # the window not yet ended
            stop = min(stop, m * div + self.window)
            gate = (self.t0 + m * div * Pc, self.t0 + (m * div + self.window) * Pc)
        if self.tx_first is not None:
            stop = min(stop, max(self._earliest_tick(self.tx_first), j) + 1)
        c0 = s.cycle
        # TXSTA2 is read where a request can have begun without a stop: in a window
        rx = s.run_to(self.t0 + stop * Pc, send, gate,
                      peek=gate is None or (c0 < gate[1] and self.t0 + stop * Pc > gate[0]))
        last = (s.cycle - self.t0) // Pc if s.hit else stop - 1   # the tick gpsim stopped in
        if s.hit:
            self.tx_writes += 1
        return last, rx, c0, s.hit, c0 if gate is None else max(c0, gate[0])

    def _take(self, rx: bytes, last: int, c0: int, lb: int, hit: bool) -> int:
        """The bytes of a span that ended in tick `last`: handed to the axes in that tick;
        the requests completed in it are recorded (exact or not); returns their number.
        Then whether a request is going out (a partial frame received, the transmitter
        busy, or a stop at a write of SYNC) and the earliest its first write can have been."""
        self._rx_tick += rx
        got = 0
        S = self.t0 + last * self.Pc
        for ta, seq, f in (self._decode_al(rx) if rx else []):
            self.requests.append((self.k, seq, f["mode"], tuple(f["i_ref"])))
            self.request_ticks.append(last)
            self.i_ref = list(f["i_ref"])
            # exact when it cannot have been complete before the span's last tick: the span
            # began in that tick, or its first write (exact at a stop on it, else a lower
            # bound: the request was going out before the span, or began in it) cannot
            # give a completion before it
            first = self.tx_first if self.tx_first is not None else lb
            if not (c0 >= S or self._earliest_tick(first) >= last):
                self.inexact += 1
            self.tx_first = None
            got += 1
        busy = self.session.tx_busy      # None: not read (no write can have begun unseen)
        if hit:
            if self.tx_first is None:     # (else a byte 0x5A inside the request going out)
                self.tx_first = self.session.cycle
        elif gs.SYNC in self.al_buf or busy:
            if self.tx_first is None:
                self.tx_first = lb
        elif busy is False:
            # idle: none going out, unless its first write was less than a byte time ago
            # (the shift register may not have taken the byte yet)
            if self.tx_first is None or self.session.cycle - self.tx_first >= self.byte_cycles:
                self.tx_first = None
        elif got:
            self.tx_first = None
        return got

    def _earliest_tick(self, first: int) -> int:
        """The first tick in which the request whose first byte the image wrote at cycle
        `first` can be complete: its req_len bytes take req_len byte times on the wire
        from that write, so not before req_len - 1 of them (a byte's margin)."""
        return (first + (self.req_len - 1) * self.byte_cycles - self.t0) // self.Pc

    def step_cycles(self) -> list[int]:
        """Instruction cycles of each motion step logged so far, from its write of ms_rel to
        its last read of it (interrupts inside the step included): the step's run time."""
        if self.session:
            self.session._read_log()          # the log so far
        return step_lengths((c, k == "Wrote") for c, pc, k, a, v in
                            (self.session.accesses if self.session else []))

    def pc_bytes(self) -> bytes:
        """The bytes the image wrote to its PC UART since the last call, up to the end of
        the last period done (gpsim may have run past it)."""
        try:
            return self.session.pc_bytes(before=self.t0 + self.j * self.Pc)
        except gs.SessionError as e:
            self.close()
            raise PilRunError(str(e)) from None

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None
        self.axes.close()
