"""Drive the SIL library through ctypes: the parameter block, one call per run or hold.

``sil_params_t``'s ctypes mirror is built from the same field list the header is
rendered from (``build.param_fields``); the set-point, log and view are the packed layouts
of ``pyruntime/layout.py``. Sizes are checked against the library at load.
"""

from __future__ import annotations

import ctypes
import math
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from pyruntime.board import Board
from pyruntime.fw_adapter import wmr_fw
from pyruntime.interfaces import MotionRunner
from pyruntime.layout import Layouts, Packed
from pyruntime.plant import current_periods
from pyruntime.sil.build import SilError, fmt_field, param_fields
from pyruntime.twins import Twins
from wmrio.contract import Fmt, Manifest

_CT = {"int16_t": ctypes.c_int16, "int32_t": ctypes.c_int32, "double": ctypes.c_double}


class CFmt(ctypes.Structure):
    _fields_ = [("lo", ctypes.c_int32), ("hi", ctypes.c_int32), ("frac", ctypes.c_int32)]


_CT["sil_fmt_t"] = CFmt


def params_struct(manifest: Manifest, lay: Layouts) -> type:
    """The ctypes mirror of sil_params_t (same field list as the rendered header)."""
    fields = [(name, _CT[ct] * n if n is not None else _CT[ct])
              for name, ct, n, _ in param_fields(manifest, lay)]
    return type("CParams", (ctypes.Structure,), {"_fields_": fields})


_LIBS: dict = {}


class SilLib:
    """ctypes view of one SIL library: the loop and the generated wmr_* functions."""

    def __init__(self, so: Path, manifest: Manifest, lay: Layouts):
        if so not in _LIBS:
            _LIBS[so] = ctypes.CDLL(str(so))
        self.lib = lib = _LIBS[so]
        self.manifest = manifest
        self.layouts = lay
        self.CParams = params_struct(manifest, lay)
        for fn, want, what in ((lib.sil_params_size, ctypes.sizeof(self.CParams), "sil_params_t"),
                               (lib.sil_log_size, lay.log.size * 8, "sil_log_t"),
                               (lib.sil_setpoint_size, lay.setpoint.size * 8, "sil_setpoint_t"),
                               (lib.sil_view_size, lay.view.size * 8, "sil_view_t")):
            fn.restype = ctypes.c_size_t
            if fn() != want:
                raise SilError(f"{so}: {what} is {fn()} bytes, the Python layout {want}: "
                               "pyruntime/layout.py and the library disagree")
        lib.sil_new.restype = ctypes.c_void_p
        lib.sil_new.argtypes = [ctypes.POINTER(self.CParams), ctypes.POINTER(ctypes.c_double),
                                ctypes.POINTER(ctypes.c_double), ctypes.c_double]
        lib.sil_free.argtypes = [ctypes.c_void_p]
        lib.sil_run.restype = ctypes.c_int32
        lib.sil_run.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_int32,
                                ctypes.c_int32, ctypes.POINTER(ctypes.c_double)]
        lib.sil_view.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)]
        lib.sil_to_fix.restype = ctypes.c_int32
        lib.sil_to_fix.argtypes = [ctypes.c_double, ctypes.POINTER(CFmt)]
        lib.sil_fw_status.restype = ctypes.c_int32
        lib.sil_fw_status.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32)]
        lib.sil_requant.restype = ctypes.c_int32
        lib.sil_requant.argtypes = [ctypes.c_int64, ctypes.c_int32, ctypes.POINTER(CFmt)]

    # --- the generated functions, one call per vector (for tests) -------------------
    def call(self, func: str, **inputs) -> dict:
        """``wmr_<func>`` on integer inputs (by argument name) -> {output: [int]}."""
        f = self.manifest[func]
        fn = getattr(self.lib, f.c_symbol)
        fn.restype = None
        bufs = []
        for a in f.inputs:
            v = list(inputs[a.name])
            if len(v) != a.size:
                raise SilError(f"{func}.{a.name}: {a.size} values expected")
            bufs.append((_CT[a.ctype] * a.size)(*v))
        outs = [(_CT[a.ctype] * a.size)() for a in f.outputs]
        fn(*bufs, *outs)
        return {a.name: list(o) for a, o in zip(f.outputs, outs)}

    def to_fix(self, v: float, fmt: Fmt) -> int:
        return self.lib.sil_to_fix(v, ctypes.byref(CFmt(fmt.lo, fmt.hi, fmt.frac)))

    def requant(self, v: int, from_frac: int, fmt: Fmt) -> int:
        return self.lib.sil_requant(v, from_frac, ctypes.byref(CFmt(fmt.lo, fmt.hi, fmt.frac)))


def firmware_in_loop(plant: str, feedback: str) -> bool:
    """The robot's side runs as the host firmware when the loop is the robot's: motor plant
    (currents for the axes' loops) and encoder feedback (the firmware's odometry)."""
    return plant == "motor" and feedback == "encoders"


def make_params(lib: SilLib, twins: Twins, board: Board, plant: str, feedback: str):
    """sil_params_t for one run: formats from the manifest, gains from the robot file,
    sensors from the board, eq. 12's eta_from_wheels matrix from the contract."""
    rb, man, lay = twins.robot, lib.manifest, twins.layouts
    P = lib.CParams()
    for f in man.functions.values():
        for a in f.inputs + f.outputs:
            arr = getattr(P, fmt_field(f.name, a.name))
            for i, fm in enumerate(a.fmts):
                arr[i] = CFmt(fm.lo, fm.hi, fm.frac)
    if man.fmt("lyapunov", "x") != man.fmt("computed_torque", "x"):
        raise SilError("manifest: lyapunov.x and computed_torque.x differ in format; the SIL "
                       "loop forms one state estimate for both")
    for law in ("lyapunov", "computed_torque"):
        for key in ("Kp", "Kd"):
            getattr(P, f"gain_{law}_{key}")[:] = rb.gains[law][key]
    P.dt = 1.0 / rb.rates["motion_hz"]
    P.counts_per_rad = board.counts_per_wheel_rev(rb.motor["N"]) / (2 * math.pi)
    # eta = E omega (eq. 12, contract matrix); omega_j = counts_j / counts_per_rad / dt
    E = twins.matrix("eta_from_wheels") / (P.counts_per_rad * P.dt)
    ne, nw = E.shape
    for i in range(ne):
        for j in range(nw):
            P.eta_per_count[i * nw + j] = float(E[i, j])
    P.adc_counts_per_amp = board.adc_counts_per_amp
    P.adc_zero = board.adc_zero
    P.adc_max = board.adc_max
    P.v_bus = rb.motor["V_bus"]
    P.n_sub = current_periods(twins)
    P.plant_motor = 1 if plant == "motor" else 0
    P.n_xp = lay.plant_size(plant)
    P.feedback_encoders = 1 if feedback == "encoders" else 0
    P.firmware = 1 if firmware_in_loop(plant, feedback) else 0
    return P


def sil_threads() -> int:
    """Runs of a batch evaluated in parallel: $WMR_SIL_THREADS, else the CPU count."""
    env = os.environ.get("WMR_SIL_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise SilError(f"WMR_SIL_THREADS={env!r}: expected an integer") from None
    return os.cpu_count() or 1


def _dp(a: np.ndarray):
    if not (a.dtype == np.float64 and a.flags["C_CONTIGUOUS"]):
        raise SilError("internal: a SIL buffer is not a contiguous float64 array")
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class CChunkRunner(MotionRunner):
    """The motion loop in C: ``run(S, sp, n) -> (S_end, log)`` as the float runner.

    The C keeps its own state (integers of the laws, counts, integrators) between calls;
    ``S`` is read only at the first call (start state).  The returned S is the state
    layout filled from the C's view (real values) that the scenario runners read.
    """

    whole_run = True

    def __init__(self, lib: SilLib, params, layout: Packed, batch: int = 1, log_every: int = 1,
                 threads: int | None = None):
        self.lib, self.P, self.L = lib, params, layout
        self.V, self.LOG, self.SP = lib.layouts.view, lib.layouts.log, lib.layouts.setpoint
        self.batch, self.log_every = batch, log_every
        self.threads = threads if threads is not None else sil_threads()
        self._h = None

    def _start(self, S) -> None:
        L, V = self.L, self.V
        self._h = []
        for j in range(self.batch):
            col = S[:, j] if S.ndim == 2 else S
            xp = np.zeros(V.n("xp"))
            xp[0:L.n("xp")] = L.get(col, "xp")
            ball = np.ascontiguousarray(L.get(col, "ball"), float)
            h = self.lib.lib.sil_new(ctypes.byref(self.P), _dp(xp), _dp(ball),
                                     float(L.get(col, "in_goal")[0]))
            if not h:
                raise SilError("sil_new failed (CasADi work sizes or plant size mismatch)")
            self._h.append(h)

    def close(self) -> None:
        for h in self._h or ():
            self.lib.lib.sil_free(h)
        self._h = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def firmware_status(self) -> list:
        """Per run, the firmware's STATUS counters ({name: count}), or None for a run
        without the firmware in the loop."""
        out = []
        for h in self._h or ():
            buf = (ctypes.c_uint32 * len(wmr_fw.STATUS_FIELDS))()
            n = self.lib.lib.sil_fw_status(h, buf)
            out.append(dict(zip(wmr_fw.STATUS_FIELDS, buf[:n])) if n else None)
        return out

    def _view(self, h) -> np.ndarray:
        L, V = self.L, self.V
        v = np.zeros(V.size)
        self.lib.lib.sil_view(h, _dp(v))
        return L.pack(xp=V.get(v, "xp")[0:L.n("xp")], cs=V.get(v, "integ"),
                      qhat=V.get(v, "qhat"), cnt=V.get(v, "cnt"), etahat=V.get(v, "etahat"),
                      ball=V.get(v, "ball"), in_goal=V.get(v, "in_goal"))

    def run(self, S0, sp, n: int):
        S0 = np.asarray(S0, float)
        if self._h is None:
            self._start(S0)
        if n % self.log_every:
            raise SilError(f"chunk length {n} is not a multiple of log_every={self.log_every}")
        sp = np.asarray(sp, float)
        cols = n // self.log_every
        sps = [np.ascontiguousarray(sp[:, j] if sp.ndim == 2 else sp) for j in range(self.batch)]
        logs = [np.zeros((cols, self.LOG.size)) for _ in range(self.batch)]

        def one(j):
            # ctypes drops the GIL for the call; each run has its own sil_t, and neither
            # wmr_control.c (host build) nor CasADi's C keeps static state: runs are independent
            return self.lib.lib.sil_run(self._h[j], _dp(sps[j]), n, self.log_every, _dp(logs[j]))

        workers = min(self.batch, self.threads)
        if workers > 1:
            with ThreadPoolExecutor(workers) as ex:
                got = list(ex.map(one, range(self.batch)))
        else:
            got = [one(j) for j in range(self.batch)]
        if got != [cols] * self.batch:
            raise SilError(f"internal: sil_run logged {got} columns, expected {cols}")
        Ss = [self._view(h) for h in self._h]
        S = np.stack(Ss, axis=1) if S0.ndim == 2 else Ss[0]
        return S, np.concatenate([lg.T for lg in logs], axis=1)
