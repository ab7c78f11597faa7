"""The PIL loop with its plant side inside gpsim: gpsim stops only where the PC acts.

The lock-step loop (pyruntime/pil/loop.py) runs the axes and the motor plant in this
process, so gpsim must stop at least twice a motion period (the request's tick, the
replies' slots): 2.2 stops a period, 4.9x simulated time. Here the same plant side runs in
gpsim, as a module (pil_gpsim_module.cc, built with g++ against gpsim-dev's headers): the
same host axes library (libpilax) and plant library (libpilplant), tick for tick as the
lock-step loop runs them (loop.py's module docstring), with UART lines of its own on the
image's axis-link pins and on its PC-link receive pin. gpsim then stops only where the PC
side reads the image's bytes or must decide its next bytes: the runner hands a block of
periods (up to its next read) with the PC's bytes of each (``periods``), the module sends
each period's bytes from the period's first cycle, and one stop ends the block.

What the module did comes back through one shared-memory file (pil_shm.h, mirrored here
by ``Shm``; the module refuses a layout of another size): each tick's ADC counts, the
plant's state at each period's end, every axis-link byte each way with its tick, the
outage's counts and the bridges' changes, the image's writes of TXREG1 (the PC's bytes,
with their cycles) and its accesses of ms_rel (cycles per step), from the module's taps on
those registers: gpsim's own log of them, which the lock-step loop reads, saves the whole
processor's state at every access and cost more than the simulation. The records per
period are those of loop.Loop.period.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import math
import mmap
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from pyruntime.fw_adapter import wmr_fw
from pyruntime.pil.loop import (HERE, AxisOutage, Loop, PilInputError, PilRunError, _gcc_install, build_plant,
                                gs, image_timing, step_lengths)
from pyruntime.plant import motor_substep
from pyruntime.twins import Twins

GPSIM_INCLUDE = Path("/usr/include/gpsim")
NX_MAX, TICKS, PERIODS, BYTES, EVENTS = 32, 65536, 8192, 65536, 4096   # pil_shm.h
MAGIC = 0x314C4950
MOD = "AXM"                       # the module's name in the session
# the image's pins (tools/pil/session.py PINS): axis link (rx, tx), PC link rx
PIN_AX_RX, PIN_AX_TX = gs.PINS["AX"]
PIN_PC_RX = gs.PINS["PC"][0]

I64, U64, I32, U32, D = ctypes.c_int64, ctypes.c_uint64, ctypes.c_int32, ctypes.c_uint32, ctypes.c_double


class Shm(ctypes.Structure):
    """pil_shm_t of pil_shm.h, field for field."""
    _fields_ = [
        ("magic", U32), ("size", U32), ("t0", I64), ("pc", I64), ("div", I64), ("ax_bit", I64), ("pc_bit", I64),
        ("nx", I32), ("nv", I32), ("th0", I32), ("i0", I32), ("adc_max", I32), ("pad0", I32),
        ("counts_per_rad", D), ("adc_k", D), ("adc_zero", D), ("v_bus", D),
        ("cut_j0", I64), ("cut_j1", I64), ("cut_mask", I32), ("reply_len", I32), ("tap_tx", I32), ("tap_step", I32),
        ("axes_so", ctypes.c_char * 512), ("plant_so", ctypes.c_char * 512), ("xp0", D * NX_MAX),
        ("pcq_n", U64), ("pcq_cycle", I64 * BYTES), ("pcq_byte", ctypes.c_uint8 * BYTES),
        ("ticks", I64), ("xp", D * NX_MAX),
        ("adc", (ctypes.c_uint16 * 2) * TICKS), ("xp_end", (D * NX_MAX) * PERIODS),
        ("rx_n", U64), ("rx_tick", I64 * BYTES), ("rx_byte", ctypes.c_uint8 * BYTES),
        ("tx_n", U64), ("tx_tick", I64 * BYTES), ("tx_byte", ctypes.c_uint8 * BYTES),
        ("withheld", U64 * 2), ("replies_dropped", U64 * 2),
        ("ev_n", U64), ("ev", (I64 * 3) * EVENTS),
        ("pcb_n", U64), ("pcb_cycle", I64 * BYTES), ("pcb_byte", ctypes.c_uint8 * BYTES),
        ("pct_n", U64), ("pct_cycle", I64 * BYTES),
        ("st_n", U64), ("st", (I64 * 2) * BYTES), ("error", ctypes.c_char * 256),
    ]


@functools.lru_cache(maxsize=1)
def _glib_include() -> tuple[Path, ...]:
    """glib's include folders (gpsim's headers include glib.h): pkg-config's, else Debian's."""
    exe = shutil.which("pkg-config")
    if exe:
        r = subprocess.run([exe, "--cflags-only-I", "glib-2.0"], capture_output=True, text=True)
        dirs = tuple(Path(f[2:]) for f in r.stdout.split() if f.startswith("-I"))
        if r.returncode == 0 and dirs:
            return dirs
    return (Path("/usr/include/glib-2.0"), *Path("/usr/lib").glob("*/glib-2.0/include"))



def check_module_toolchain() -> str:
    """g++ and the headers the module is built against, else PilInputError (one line)."""
    gxx = shutil.which("g++")
    if not gxx or not (GPSIM_INCLUDE / "modules.h").is_file() or \
            not any((d / "glib.h").is_file() for d in _glib_include()):
        raise PilInputError("--controller pil builds a gpsim module, which needs g++, gpsim-dev and "
                            "libglib2.0-dev: run `make pil-toolchain`")
    return gxx


def build_module(build_dir: Path) -> Path:
    """libpilmod_<hash>.so: the gpsim module (pil_gpsim_module.cc), g++ against gpsim-dev's
    headers; one line when they or g++ are missing."""
    gxx = check_module_toolchain()
    glib = _glib_include()
    srcs = [HERE / "pil_gpsim_module.cc", HERE / "pil_shm.h"]
    flags = ["-O2", "-fPIC", "-shared", "-std=c++17", "-ffp-contract=off", "-I", str(GPSIM_INCLUDE),
             "-I", str(HERE), *(f"-I{p}" for p in glib)]
    h = hashlib.sha256(" ".join(flags).encode())
    for p in srcs:
        h.update(p.read_bytes())
    so = Path(build_dir) / f"libpilmod_{h.hexdigest()[:16]}.so"
    if so.is_file():
        return so
    tmp = Path(tempfile.mkdtemp(prefix="pilmod-"))
    try:
        return _gcc_install([*flags, str(srcs[0])], so, tmp, "the PIL gpsim module", cc=gxx)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class ModLoop(Loop):
    """The closed loop with the plant side in gpsim; loop.Loop's records, fewer stops.

    ``periods(outs)`` runs len(outs) motion periods, the PC's bytes ``outs[i]`` entering the
    PC UART at period i's first cycle, in one stop at the block's end."""

    def __init__(self, twins: Twins, board, image: Path, axes_so: Path, xp0, timeout: float = 30.0,
                 axis_outage: AxisOutage | None = None):
        self.cfg, self.div, self.Pc = image_timing(twins, image)
        cfg = self.cfg
        F, _ = motor_substep(twins)
        lay = twins.layouts
        self.nx, self.nw, self.ni = lay.n_x, lay.n_wheels, lay.n_i
        n = F.size1_in("x0")
        if n > NX_MAX or self.nw != 2:
            raise PilInputError("the in-gpsim plant side takes two wheels and at most 32 states")
        plant_so = build_plant(F, axes_so.parent)
        mod_so = build_module(axes_so.parent)
        for so in (axes_so, plant_so):
            if len(str(so).encode()) >= Shm.axes_so.size:
                raise PilInputError(f"{so}: the path is longer than the module takes ({Shm.axes_so.size - 1} bytes)")
        self.i_frac = self._i_ref_frac(twins)
        self.axes = None
        self.session = None
        self.axis_outage = axis_outage
        self.requests, self.request_ticks, self.replies = [], [], []
        self.ax_replies = 0
        self.inexact = 0              # bytes are handed over in the tick their stop bit fell in
        self.i_ref = [0] * self.ni
        self.j = self.k = 0
        self.wall = 0.0
        self.al_buf = b""
        self._rx_seen = self._tx_seen = self._ev_seen = self._pcb_seen = self._st_seen = 0
        self._st_acc = []             # (cycle, is_write) of every access of ms_rel
        self.pc_takes = []            # the cycle (from t0) each PC byte was taken by the line
        fd, path = tempfile.mkstemp(prefix="pil_shm_", dir=gs._shm())
        self._shm_path = Path(path)
        try:
            os.ftruncate(fd, ctypes.sizeof(Shm))
            self._mm = mmap.mmap(fd, ctypes.sizeof(Shm))
        finally:
            os.close(fd)
        self.shm = sh = Shm.from_buffer(self._mm)
        sh.magic, sh.size = MAGIC, ctypes.sizeof(Shm)
        sh.pc, sh.div = self.Pc, self.div
        cps = cfg["FW_FOSC_HZ"] // 4
        sh.ax_bit, sh.pc_bit = cps // cfg["FW_AL_BAUD"], cps // cfg["FW_UART_BAUD"]
        sh.nx, sh.nv = n, F.size1_in("p")
        sh.th0, sh.i0 = self.nx, self.nx + self.nw
        sh.counts_per_rad = board.counts_per_wheel_rev(twins.robot.motor["N"]) / (2 * math.pi)
        sh.adc_k, sh.adc_zero, sh.adc_max = board.adc_counts_per_amp, board.adc_zero, board.adc_max
        self.adc_k, self.adc_zero = board.adc_counts_per_amp, board.adc_zero
        sh.v_bus = twins.robot.motor["V_bus"]
        sh.cut_j0 = sh.cut_j1 = -1
        if axis_outage is not None:
            sh.cut_j0, sh.cut_j1 = axis_outage.j0, axis_outage.j1
            sh.cut_mask = sum(1 << a for a in axis_outage.axes)
        sh.reply_len = len(wmr_fw.al_reply(0, 0))
        sh.axes_so, sh.plant_so = str(axes_so).encode(), str(plant_so).encode()
        sh.xp0[:n] = [float(v) for v in xp0]
        self._xp = np.frombuffer(sh.xp, dtype=np.float64, count=n)
        self._xp_end = np.frombuffer(sh.xp_end, dtype=np.float64).reshape(PERIODS, NX_MAX)
        self._adc = np.frombuffer(sh.adc, dtype=np.uint16).reshape(TICKS, 2)
        self._rx_tick = np.frombuffer(sh.rx_tick, dtype=np.int64)
        self._rx_byte = np.frombuffer(sh.rx_byte, dtype=np.uint8)
        self._tx_tick = np.frombuffer(sh.tx_tick, dtype=np.int64)
        self._tx_byte = np.frombuffer(sh.tx_byte, dtype=np.uint8)
        try:
            syms = gs.image_run.gpsim_run.parse_map(str(image / "wmr_fw.map"))
            self.ms_rel = syms["_ms_rel"][0] if "_ms_rel" in syms else None
            setup = (f"module library {mod_so}", f"module load pil_axes {MOD}",
                     "node pil_ax_to_pic", "node pil_ax_from_pic", "node pil_pc_to_pic",
                     f"attach pil_ax_to_pic {PIN_AX_RX} {MOD}.TX",
                     f"attach pil_ax_from_pic {PIN_AX_TX} {MOD}.RX",
                     f"attach pil_pc_to_pic {PIN_PC_RX} {MOD}.PCTX")
            sh.tap_tx = gs.TXREG1
            sh.tap_step = -1 if self.ms_rel is None else self.ms_rel
            self.session = gs.Session(image, {}, timeout, env={"WMR_PIL_SHM": str(self._shm_path)}, setup=setup,
                                      log=False)
            sh.t0 = self.t0 = self.session.boot()
            out = self.session.cmd([f"{MOD}.start = 1"])
            self._check()
            bad = [ln for ln in out.splitlines() if ln.startswith("pil module:")]
            if bad:            # (it could not map the file, so it could not say it there)
                raise PilRunError(f"the PIL gpsim module: {bad[0][len('pil module:'):].strip()}")
            # both sides have it mapped: the file can go now, so that not even a run killed
            # by SIGKILL leaves it behind
            self._shm_path.unlink()
            self._shm_path = None
        except gs.SessionError as e:
            self.close()
            raise PilRunError(str(e)) from None
        except BaseException:
            self.close()
            raise

    def _check(self) -> None:
        err = self.shm.error.decode(errors="replace")
        if err:
            raise PilRunError(f"the PIL gpsim module: {err}")

    @property
    def xp(self) -> np.ndarray:
        """The plant's state at the last stop (a view: copy it to keep it)."""
        return self._xp

    def period(self, pc_out: bytes = b"", next_quiet: bool = False) -> dict:
        """One motion period (loop.Loop.period's interface; ``next_quiet`` is not needed)."""
        return self.periods([pc_out])[0]

    def periods(self, outs: list) -> list[dict]:
        """len(outs) motion periods in one stop at their end; each period's record."""
        t = time.perf_counter()
        sh, div, Pc = self.shm, self.div, self.Pc
        m = len(outs)
        if m > PERIODS // 2:
            raise PilRunError(f"internal: a block of {m} periods outgrows the shared rings")
        kick = False
        for i, b in enumerate(outs):
            c = self.t0 + (self.k + i) * div * Pc
            for v in b:
                q = sh.pcq_n
                if q - sh.pct_n >= BYTES:
                    raise PilRunError("internal: the PC's byte queue is full")
                sh.pcq_cycle[q % BYTES], sh.pcq_byte[q % BYTES] = c, v
                sh.pcq_n = q + 1
                kick = True
        end = self.t0 + (self.k + m) * div * Pc
        try:
            self.session.run_to(end, pre=(f"{MOD}.kick = 1",) if kick else ())
        except gs.SessionError as e:
            self.close()
            raise PilRunError(str(e)) from None
        self._check()
        if sh.ticks != (self.k + m) * div:
            raise PilRunError(f"the PIL gpsim module ran {sh.ticks} ticks, not {(self.k + m) * div}")
        recs = self._records(m)
        self._take_steps()
        n = sh.pct_n
        if n - len(self.pc_takes) > BYTES:
            raise PilRunError("internal: the PC line's ring wrapped between two stops")
        self.pc_takes += [sh.pct_cycle[i % BYTES] - self.t0 for i in range(len(self.pc_takes), n)]
        self.j = (self.k + m) * div
        self.k += m
        if self.axis_outage is not None:
            self._outage_counts()
        self.wall += time.perf_counter() - t
        return recs

    def _ring(self, ticks: np.ndarray, vals: np.ndarray, lo: int, n: int, before: int) -> tuple[list, int]:
        """(tick, bytes) of the ring entries from lo on whose tick is before `before`, in
        order, one group per run of a tick; and the count taken (a byte whose stop bit fell
        at the stop's own cycle belongs to the next block)."""
        if n - lo > BYTES:
            raise PilRunError("internal: an axis-link byte ring wrapped between two stops")
        if n == lo:
            return [], lo
        idx = np.arange(lo, n) % BYTES
        t = ticks[idx]
        k = int(np.searchsorted(t, before))     # the ticks are in order
        t, v = t[:k], vals[idx[:k]]
        cut = (np.flatnonzero(np.diff(t)) + 1).tolist()
        return [(int(t[a]), v[a:b].tobytes()) for a, b in zip([0, *cut], [*cut, len(t)])], lo + k

    def _records(self, m: int) -> list[dict]:
        """The records of periods k .. k + m - 1 from the shared memory (loop.Loop.period's)."""
        sh, div, k0 = self.shm, self.div, self.k
        # axis-link bytes from the image, in order, by the tick of their stop bit
        got = [0] * m
        i_ref_end = [None] * m
        p_done = 0
        end = (k0 + m) * div
        groups, self._rx_seen = self._ring(self._rx_tick, self._rx_byte, self._rx_seen, sh.rx_n, end)
        for j, b in groups:
            p = j // div - k0
            for q in range(p_done, min(p, m)):
                i_ref_end[q] = list(self.i_ref)
            p_done = max(p_done, min(p, m))
            for ta, seq, f in self._decode_al(b):
                self.requests.append((k0 + p, seq, f["mode"], tuple(f["i_ref"])))
                self.request_ticks.append(j)
                self.i_ref = list(f["i_ref"])
                got[p] += 1
        for q in range(p_done, m):
            i_ref_end[q] = list(self.i_ref)
        # the axes' replies, by the tick they went on the line
        groups, self._tx_seen = self._ring(self._tx_tick, self._tx_byte, self._tx_seen, sh.tx_n, end)
        for j, b in groups:
            for ta, seq, f in wmr_fw.al_decode_stream(b):
                self.replies.append((j // div, j, seq, ta & 1, f["enc"]))
                self.ax_replies += 1
        # the measured currents of each period's ticks, the state at each period's end
        idx = np.arange(k0 * div, (k0 + m) * div) % TICKS
        i_meas = ((self._adc[idx].astype(float) - self.adc_zero) / self.adc_k).reshape(m, div, 2)
        lo, hi = i_meas.min(axis=1), i_meas.max(axis=1)
        xp = self._xp_end[np.arange(k0, k0 + m) % PERIODS, :self._xp.size]
        sc = 1.0 / (1 << self.i_frac)
        return [{"xp": xp[p], "i_ref": [v * sc for v in i_ref_end[p]], "i_ref_int": i_ref_end[p],
                 "i_meas_min": lo[p], "i_meas_max": hi[p], "requests": got[p]} for p in range(m)]

    def step_cycles(self) -> list[int]:
        """Instruction cycles of each motion step so far (loop.step_lengths), from the
        module's tap on ms_rel."""
        if self.shm is not None:
            self._take_steps()
        return step_lengths(self._st_acc)

    def _take_steps(self) -> None:
        """The ms_rel accesses since the last stop, (cycle, is_write), into self._st_acc (the
        ring is read at every stop: a block's few periods are far fewer accesses than it holds)."""
        sh = self.shm
        n = sh.st_n
        if n - self._st_seen > BYTES:
            raise PilRunError("internal: the ms_rel ring wrapped between two stops")
        self._st_acc += [(int(c), bool(w)) for c, w in (sh.st[i % BYTES] for i in range(self._st_seen, n))]
        self._st_seen = n

    def pc_bytes(self) -> bytes:
        """The bytes the image wrote to its PC UART since the last call, up to the end of
        the last period done (the module's tap on TXREG1: its write cycles)."""
        sh, end = self.shm, self.t0 + self.j * self.Pc
        n = sh.pcb_n
        if n - self._pcb_seen > BYTES:
            raise PilRunError("internal: the PC byte ring wrapped between two reads")
        out = bytearray()
        i = self._pcb_seen
        while i < n and sh.pcb_cycle[i % BYTES] < end:
            out.append(sh.pcb_byte[i % BYTES])
            i += 1
        self._pcb_seen = i
        return bytes(out)

    def _outage_counts(self) -> None:
        ao, sh = self.axis_outage, self.shm
        ao.withheld = [int(v) for v in sh.withheld]
        ao.replies_dropped = [int(v) for v in sh.replies_dropped]
        for e in range(self._ev_seen, min(sh.ev_n, EVENTS)):
            j, a, on = sh.ev[e]
            ao.bridge.append((int(j), int(a), int(on)))
        self._ev_seen = min(sh.ev_n, EVENTS)

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None
        shm = getattr(self, "shm", None)
        if shm is not None:
            self.shm = None
            self._xp = self._xp.copy()
            self._xp_end = self._adc = self._rx_tick = self._rx_byte = self._tx_tick = self._tx_byte = None
            del shm
            try:
                self._mm.close()
            except BufferError:
                pass
        p = getattr(self, "_shm_path", None)
        if p is not None:
            p.unlink(missing_ok=True)
            self._shm_path = None
