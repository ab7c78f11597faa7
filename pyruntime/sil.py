"""SIL: the generated fixed-point C laws in closed loop with the float CasADi plant.

``--controller c`` runs, per motion period, the robot's side of fig. 14 as gcc-compiled
integer code: encoder counts -> ``wmr_odometry`` and a count-difference speed estimate ->
``wmr_lyapunov`` / ``wmr_computed_torque`` -> ``wmr_torque_to_current`` -> at every current
period an ADC sample of the motor current -> ``wmr_current_loop`` -> duty x V_bus.  The
plant (rigid body + motors) and the ball stay float: their step is the same CasADi
expression the float simulator uses, emitted as C by CasADi's ``CodeGenerator``.  The loop
itself is ``pyruntime/sil_loop.c``; everything (loop, CasADi C, ``wmr_control.c``) is one
shared library built by gcc into a cache folder outside the tracked files and loaded with
ctypes.  A whole run (or a whole hold between two vision frames) is one C call.

The PC side (behaviour, vision, ball filter, output points for the stage decisions) stays
float, as on the real system, where it runs on the PC of fig. 13.

Why the generated laws are called directly and not the firmware's motion loop
(firmware/src/fw_host_api.h ``wmr_fw_motion_step_io`` / ``wmr_fw_tick_io``): the firmware
has modes Lyapunov and computed torque on the *caster* point only, while the ``ball``
scenario pushes with the front point (pyruntime/README.md); and its host build keeps one
global instance per process.  sil_loop.c follows the firmware's order of operations.

Sensors (see README, "SIL"):

* encoders: ``floor(theta x counts/rad)`` of the plant's wheel angles, 52000 counts per
  wheel turn (500 lines x 4 x N, [encoder] of firmware/board.toml); the count increment
  per motion period gives dtheta (odometry format, rounding residual carried) and eta.
* current: a Hall sensor + 10-bit ADC, ``adc = clip(round(512 + 51.2 i), 0, 1023)``
  (+-10 A span, [adc] of firmware/board.toml), converted into i_meas's format.

Unit conversions use only the manifest's ``frac_bits`` and saturate to its ``min``/``max``.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from pyruntime.controllers import FloatController
from pyruntime.plant import PlantError, current_periods, ideal_step, motor_substep
from pyruntime.twins import Twins, generated_dir, project_root

HERE = Path(__file__).resolve().parent
LOOP_C = HERE / "sil_loop.c"
N_LOG, N_VIEW = 17, 23
CTYPE_RANGE = {"int16_t": (-2**15, 2**15 - 1), "int32_t": (-2**31, 2**31 - 1)}
_CT = {"int16_t": ctypes.c_int16, "int32_t": ctypes.c_int32}


class SilError(ValueError):
    """SIL cannot be built or run (one-line message)."""


# ----------------------------------------------------------------------------- formats
@dataclass(frozen=True)
class Fmt:
    """One element of one argument: integer range and frac bits (manifest)."""

    lo: int
    hi: int
    frac: int

    def to_int(self, v: float) -> int:
        """round(v 2^frac) half up, saturated to the range (as sil_to_fix)."""
        if not v == v:
            return self.lo
        return int(min(max(math.floor(math.ldexp(v, self.frac) + 0.5), self.lo), self.hi))

    def to_real(self, n: int) -> float:
        return math.ldexp(n, -self.frac)


class Manifest:
    """generated/<robot>/c/manifest.json, indexed: ``fmt(function, arg) -> [Fmt]``."""

    def __init__(self, c_dir: Path):
        path = c_dir / "manifest.json"
        if not path.is_file():
            raise SilError(f"{path} not found: run `make firmware` (renders generated/<robot>/c)")
        self.c_dir = c_dir
        self.data = json.loads(path.read_text())
        self.funcs = {f["name"]: f for f in self.data["functions"]}
        self.args = {}
        for f in self.data["functions"]:
            for a in f["inputs"] + f["outputs"]:
                clo, chi = CTYPE_RANGE[a["ctype"]]
                self.args[(f["name"], a["name"])] = (a["ctype"], [
                    Fmt(max(clo, math.ceil(mn * 2**fb - 1e-9)), min(chi, math.floor(mx * 2**fb + 1e-9)), fb)
                    for mn, mx, fb in zip(a["min"], a["max"], a["frac_bits"])])

    def fmt(self, func: str, arg: str) -> list:
        try:
            return self.args[(func, arg)][1]
        except KeyError:
            raise SilError(f"{self.c_dir}/manifest.json: no argument {func}.{arg}") from None

    def ctype(self, func: str, arg: str) -> str:
        return self.args[(func, arg)][0]

    def max_abs_error(self, func: str, out: str) -> list:
        for o in self.funcs[func]["outputs"]:
            if o["name"] == out:
                return o["max_abs_error"]
        raise SilError(f"manifest: no output {func}.{out}")

    def check_header(self) -> None:
        """The header's WMR_<F>_<A>_FRAC_i macros agree with the manifest (both generated)."""
        h = (self.c_dir / "wmr_control.h").read_text()
        for (func, arg), (_, fmts) in self.args.items():
            for i, f in enumerate(fmts):
                m = re.search(rf"#define WMR_{func.upper()}_{arg.upper()}_FRAC_{i} (\d+)\n", h)
                if not m or int(m.group(1)) != f.frac:
                    raise SilError(f"{self.c_dir}: wmr_control.h and manifest.json disagree on "
                                   f"{func}.{arg}[{i}]; re-run `make firmware`")


# ----------------------------------------------------------------------------- board
@dataclass(frozen=True)
class Board:
    """The robot's sensors as the SIL quantises them (defaults = firmware/board.toml)."""

    encoder_lines: int = 500
    quadrature: int = 4
    adc_bits: int = 10
    adc_zero: int = 512
    adc_counts_per_amp: float = 51.2

    def counts_per_wheel_rev(self, gear: float) -> float:
        return self.encoder_lines * self.quadrature * gear

    @property
    def i_range(self) -> float:
        """Current at full scale either way, A."""
        return self.adc_zero / self.adc_counts_per_amp


def load_board(root: Path) -> Board:
    """[encoder] and [adc] of firmware/board.toml when present (the board the firmware
    is built for), else the same defaults."""
    p = root / "firmware" / "board.toml"
    if not p.is_file():
        return Board()
    d = tomllib.loads(p.read_text())
    e, a = d.get("encoder", {}), d.get("adc", {})
    b = Board()
    return Board(int(e.get("lines", b.encoder_lines)), int(e.get("quadrature", b.quadrature)),
                 b.adc_bits, int(a.get("zero", b.adc_zero)),
                 float(a.get("counts_per_amp", b.adc_counts_per_amp)))


# ----------------------------------------------------------------------------- ctypes
class CFmt(ctypes.Structure):
    _fields_ = [("lo", ctypes.c_int32), ("hi", ctypes.c_int32), ("frac", ctypes.c_int32)]


#: sil_params_t's format fields: (C field, function, argument) in the struct's order
PARAM_FMTS = [
    ("ly_x", "lyapunov", "x"), ("ly_qd", "lyapunov", "q_d"), ("ly_kp", "lyapunov", "Kp"),
    ("ly_kd", "lyapunov", "Kd"), ("ly_tau", "lyapunov", "tau"),
    ("ct_x", "computed_torque", "x"), ("ct_pd", "computed_torque", "p_d"),
    ("ct_pdd", "computed_torque", "p_d_dot"), ("ct_pddd", "computed_torque", "p_d_ddot"),
    ("ct_kp", "computed_torque", "Kp"), ("ct_kd", "computed_torque", "Kd"),
    ("ct_tau", "computed_torque", "tau"),
    ("od_q", "odometry", "q"), ("od_dth", "odometry", "dtheta"), ("od_qn", "odometry", "q_next"),
    ("tc_tau", "torque_to_current", "tau"), ("tc_iref", "torque_to_current", "i_ref"),
    ("cl_iref", "current_loop", "i_ref"), ("cl_imeas", "current_loop", "i_meas"),
    ("cl_integ", "current_loop", "integ"), ("cl_duty", "current_loop", "duty"),
    ("cl_integn", "current_loop", "integ_next"),
]
_LENS = {"ly_x": 5, "ly_qd": 3, "ly_kp": 3, "ly_kd": 3, "ly_tau": 2, "ct_x": 5, "ct_pd": 2,
         "ct_pdd": 2, "ct_pddd": 2, "ct_kp": 2, "ct_kd": 2, "ct_tau": 2, "od_q": 3,
         "od_dth": 2, "od_qn": 3, "tc_tau": 2, "tc_iref": 2, "cl_iref": 2, "cl_imeas": 2,
         "cl_integ": 2, "cl_duty": 2, "cl_integn": 2}


class CParams(ctypes.Structure):
    _fields_ = [(n, CFmt * _LENS[n]) for n, _, _ in PARAM_FMTS] + [
        ("ly_Kp", ctypes.c_double * 3), ("ly_Kd", ctypes.c_double * 3),
        ("ct_Kp", ctypes.c_double * 2), ("ct_Kd", ctypes.c_double * 2),
        ("dt", ctypes.c_double), ("counts_per_rad", ctypes.c_double),
        ("eta_per_count", (ctypes.c_double * 2) * 2), ("adc_counts_per_amp", ctypes.c_double),
        ("v_bus", ctypes.c_double), ("adc_zero", ctypes.c_int32), ("adc_max", ctypes.c_int32),
        ("n_sub", ctypes.c_int32), ("plant_motor", ctypes.c_int32), ("n_xp", ctypes.c_int32),
        ("feedback_encoders", ctypes.c_int32)]


# ----------------------------------------------------------------------------- build
def build_dir_default(twins: Twins) -> Path:
    """$WMR_SIL_BUILD, else build/sil in the checkout (git-ignored, like build/firmware)."""
    env = os.environ.get("WMR_SIL_BUILD")
    return Path(env) if env else project_root(twins.robot) / "build" / "sil"


def c_dir_default(twins: Twins) -> Path:
    """generated/<robot>/c next to the twins' casadi/ folder."""
    return generated_dir(twins.robot, twins.folder.parent.parent) / "c"


def linear_wheel_speeds(twins: Twins, n: int = 50, tol: float = 1e-12) -> ca.Function:
    """omega = W eta with the constant W of eq. 12, when the generated wheel speeds are
    exactly that (checked at random states); else the general twins.wheel_speeds().

    The general form is a least-squares solve with sin/cos of phi (twins.py); it equals
    W eta to rounding, and the constant form saves most of the plant step's time, which
    at 10 kHz is most of the SIL's time."""
    ws = twins.wheel_speeds()
    x = ca.SX.sym("x", 5)
    W = np.array(ca.Function("W", [x], [ca.jacobian(ws(x), x[3:5])])(np.zeros(5)))
    rng = np.random.default_rng(0)
    for _ in range(n):
        xv = rng.uniform(-3, 3, 5)
        if np.max(np.abs(np.asarray(ws(xv)).ravel() - W @ xv[3:5])) > tol * (1 + np.abs(xv).max()):
            return ws
    return ca.Function("wheel_speeds_linear", [x], [ca.mtimes(ca.DM(W), x[3:5])], ["x"], ["omega"])


def _casadi_functions(twins: Twins, plant: str, world) -> list:
    """The float parts of the loop as CasADi functions: plant step and ball step."""
    omega_of = linear_wheel_speeds(twins)
    if plant == "ideal":
        F = ideal_step(twins, omega_of=omega_of)
        xp = ca.SX.sym("xp", 7)
        u = ca.SX.sym("tau", 2)
        fp = ca.Function("sil_plant", [xp, u], [F(xp, u)], ["xp", "tau"], ["xp_next"])
    elif plant == "motor":
        F, _ = motor_substep(twins, omega_of=omega_of)
        xp = ca.SX.sym("xp", 9)
        u = ca.SX.sym("V", 2)
        fp = ca.Function("sil_plant", [xp, u], [F(x0=xp, p=u)["xf"]], ["xp", "V"], ["xp_next"])
    else:
        raise PlantError(f"unknown plant {plant!r}")
    ball = ca.SX.sym("ball", 4)
    g = ca.SX.sym("in_goal", 1)
    xb = ca.SX.sym("xp", xp.numel())
    if world is not None:
        from pyruntime.world import ball_step
        dt = 1.0 / twins.robot.rates["motion_hz"]
        bn, gn = ball_step(ball, xb[0:5], dt, world.size, world.goal, world.body, world.ball, g)
    else:
        bn, gn = ball, g
    fb = ca.Function("sil_ball", [ball, xb, g], [bn, gn], ["ball", "xp", "in_goal"],
                     ["ball_next", "in_goal_next"])
    return [fp, fb]


def _cc() -> str:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise SilError("SIL needs gcc (or cc) on PATH to build the fixed-point C")
    return cc


def build_library(twins: Twins, plant: str, world=None, c_dir: Path | None = None,
                  build_dir: Path | None = None) -> Path:
    """Emit the CasADi C, then gcc sil_loop.c + sil_casadi.c + wmr_control.c into one .so.

    Content-addressed (hash of every source and flag): an existing library is reused, a
    new one is built in a private temporary folder and renamed into place atomically.
    """
    c_dir = Path(c_dir) if c_dir else c_dir_default(twins)
    build_dir = Path(build_dir) if build_dir else build_dir_default(twins)
    cc = _cc()
    flags = ["-O2", "-fno-math-errno", "-fPIC", "-shared", "-std=c99", "-D_DEFAULT_SOURCE"]
    tmp = Path(tempfile.mkdtemp(prefix="sil-"))
    try:
        cg = ca.CodeGenerator("sil_casadi.c", {"with_header": True})
        for f in _casadi_functions(twins, plant, world):
            cg.add(f)
        cg.generate(str(tmp) + os.sep)
        h = hashlib.sha256()
        srcs = [LOOP_C, tmp / "sil_casadi.c", tmp / "sil_casadi.h", c_dir / "wmr_control.c",
                c_dir / "wmr_control.h", c_dir / "wmr_fixed.h"]
        for p in srcs:
            h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
        h.update(" ".join(flags).encode())
        so = build_dir / f"libsil_{h.hexdigest()[:16]}.so"
        if so.is_file():
            return so
        build_dir.mkdir(parents=True, exist_ok=True)
        out = tmp / so.name
        subprocess.run([cc, *flags, "-I", str(tmp), "-I", str(c_dir), "-o", str(out), str(LOOP_C),
                        str(tmp / "sil_casadi.c"), str(c_dir / "wmr_control.c"), "-lm"],
                       check=True, cwd=tmp, capture_output=True, text=True)
        fd, part = tempfile.mkstemp(prefix=f".{so.name}.", dir=build_dir)
        os.close(fd)
        shutil.copyfile(out, part)
        os.replace(part, so)
        return so
    except subprocess.CalledProcessError as e:
        first = (e.stderr or "").strip().splitlines()
        raise SilError(f"gcc failed building the SIL library: {first[0] if first else e}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


_LIBS: dict = {}


class SilLib:
    """ctypes view of one SIL library: the loop and the generated wmr_* functions."""

    def __init__(self, so: Path, manifest: Manifest):
        if so not in _LIBS:
            _LIBS[so] = ctypes.CDLL(str(so))
        self.lib = lib = _LIBS[so]
        self.manifest = manifest
        lib.sil_params_size.restype = ctypes.c_size_t
        if lib.sil_params_size() != ctypes.sizeof(CParams):
            raise SilError(f"{so}: sil_params_t is {lib.sil_params_size()} bytes, ctypes "
                           f"mirror {ctypes.sizeof(CParams)}: sil.py and sil_loop.c disagree")
        lib.sil_new.restype = ctypes.c_void_p
        lib.sil_new.argtypes = [ctypes.POINTER(CParams), ctypes.POINTER(ctypes.c_double),
                                ctypes.POINTER(ctypes.c_double), ctypes.c_double]
        lib.sil_free.argtypes = [ctypes.c_void_p]
        lib.sil_run.restype = ctypes.c_int32
        lib.sil_run.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_int32,
                                ctypes.c_int32, ctypes.POINTER(ctypes.c_double)]
        lib.sil_view.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)]
        lib.sil_to_fix.restype = ctypes.c_int32
        lib.sil_to_fix.argtypes = [ctypes.c_double, ctypes.POINTER(CFmt)]
        lib.sil_requant.restype = ctypes.c_int32
        lib.sil_requant.argtypes = [ctypes.c_int64, ctypes.c_int32, ctypes.POINTER(CFmt)]

    # --- the generated functions, one call per vector (for tests) -------------------
    def call(self, func: str, **inputs) -> dict:
        """``wmr_<func>`` on integer inputs (by argument name) -> {output: [int]}."""
        f = self.manifest.funcs[func]
        fn = getattr(self.lib, f["c_symbol"])
        fn.restype = None
        bufs = []
        for a in f["inputs"]:
            n = len(a["frac_bits"])
            v = list(inputs[a["name"]])
            if len(v) != n:
                raise SilError(f"{func}.{a['name']}: {n} values expected")
            bufs.append((_CT[a["ctype"]] * n)(*v))
        outs = [(_CT[a["ctype"]] * len(a["frac_bits"]))() for a in f["outputs"]]
        fn(*bufs, *outs)
        return {a["name"]: list(o) for a, o in zip(f["outputs"], outs)}

    def to_fix(self, v: float, fmt: Fmt) -> int:
        return self.lib.sil_to_fix(v, ctypes.byref(CFmt(fmt.lo, fmt.hi, fmt.frac)))

    def requant(self, v: int, from_frac: int, fmt: Fmt) -> int:
        return self.lib.sil_requant(v, from_frac, ctypes.byref(CFmt(fmt.lo, fmt.hi, fmt.frac)))


def make_params(twins: Twins, manifest: Manifest, board: Board, plant: str,
                feedback: str) -> CParams:
    rb = twins.robot
    P = CParams()
    for field, func, arg in PARAM_FMTS:
        fm = manifest.fmt(func, arg)
        arr = getattr(P, field)
        if len(fm) != len(arr):
            raise SilError(f"manifest: {func}.{arg} has {len(fm)} elements, the SIL loop {len(arr)}")
        for i, f in enumerate(fm):
            arr[i] = CFmt(f.lo, f.hi, f.frac)
    if manifest.fmt("lyapunov", "x") != manifest.fmt("computed_torque", "x"):
        raise SilError("manifest: lyapunov.x and computed_torque.x differ in format; the SIL "
                       "loop forms one state estimate for both")
    g = rb.gains
    P.ly_Kp[:] = g["lyapunov"]["Kp"]
    P.ly_Kd[:] = g["lyapunov"]["Kd"]
    P.ct_Kp[:] = g["computed_torque"]["Kp"]
    P.ct_Kd[:] = g["computed_torque"]["Kd"]
    P.dt = 1.0 / rb.rates["motion_hz"]
    cpr = board.counts_per_wheel_rev(rb.motor["N"])
    P.counts_per_rad = cpr / (2 * math.pi)
    # eta = W^-1 omega (eq. 12, from the twins); omega_j = counts_j / counts_per_rad / dt
    ef = twins.eta_from_wheels()
    for j in range(2):
        col = np.asarray(ef(np.eye(2)[:, j])).ravel() / (P.counts_per_rad * P.dt)
        for i in range(2):
            P.eta_per_count[i][j] = float(col[i])
    P.adc_counts_per_amp = board.adc_counts_per_amp
    P.adc_zero = board.adc_zero
    P.adc_max = 2**board.adc_bits - 1
    P.v_bus = rb.motor["V_bus"]
    P.n_sub = current_periods(twins)
    P.plant_motor = 1 if plant == "motor" else 0
    P.n_xp = 9 if plant == "motor" else 7
    P.feedback_encoders = 1 if feedback == "encoders" else 0
    return P


class CChunkRunner:
    """Drop-in for sim.ChunkRunner: ``run(S, sp, n) -> (S_end, log)`` on the C loop.

    The C keeps its own state (integers of the laws, counts, integrators) between calls;
    ``S`` is read only at the first call (start state).  The returned S is the Layout
    view of the C state (real values) that the scenario runners read.
    """

    def __init__(self, lib: SilLib, params: CParams, layout, batch: int = 1, log_every: int = 1,
                 threads: int | None = None):
        self.lib, self.P, self.L = lib, params, layout
        self.batch, self.log_every = batch, log_every
        self.threads = threads if threads is not None else sil_threads()
        self._h = None

    def _start(self, S) -> None:
        sl = self.L.sl
        self._h = []
        for j in range(self.batch):
            col = S[:, j] if S.ndim == 2 else S
            xp = np.zeros(9)
            xp[0:self.L.n] = col[sl["xp"]]
            ball = np.ascontiguousarray(col[sl["ball"]], float)
            h = self.lib.lib.sil_new(ctypes.byref(self.P), _dp(xp), _dp(ball),
                                     float(col[sl["in_goal"]][0]))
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

    def _view(self, h) -> np.ndarray:
        v = np.zeros(N_VIEW)
        self.lib.lib.sil_view(h, _dp(v))
        sl = self.L.sl
        S = np.zeros(self.L.size)
        S[sl["xp"]] = v[0:self.L.n]
        S[sl["cs"]] = v[9:11]
        S[sl["qhat"]] = v[11:14]
        S[sl["cnt"]] = v[14:16]
        S[sl["etahat"]] = v[16:18]
        S[sl["ball"]] = v[18:22]
        S[sl["in_goal"]] = v[22]
        return S

    def run(self, S0, sp, n: int):
        S0 = np.asarray(S0, float)
        if self._h is None:
            self._start(S0)
        if n % self.log_every:
            raise ValueError(f"chunk length {n} is not a multiple of log_every={self.log_every}")
        sp = np.asarray(sp, float)
        cols = n // self.log_every
        sps = [np.ascontiguousarray(sp[:, j] if sp.ndim == 2 else sp) for j in range(self.batch)]
        logs = [np.zeros((cols, N_LOG)) for _ in range(self.batch)]

        def one(j):
            # ctypes drops the GIL for the call; each run has its own sil_t, and neither
            # wmr_control.c (host build) nor CasADi's C keeps static state: runs are independent
            return self.lib.lib.sil_run(self._h[j], _dp(sps[j]), n, self.log_every, _dp(logs[j]))

        workers = min(self.batch, self.threads)
        if workers > 1:
            from concurrent.futures import ThreadPoolExecutor
            with ThreadPoolExecutor(workers) as ex:
                got = list(ex.map(one, range(self.batch)))
        else:
            got = [one(j) for j in range(self.batch)]
        assert got == [cols] * self.batch
        Ss = [self._view(h) for h in self._h]
        S = np.stack(Ss, axis=1) if S0.ndim == 2 else Ss[0]
        return S, np.concatenate([lg.T for lg in logs], axis=1)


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
    assert a.dtype == np.float64 and a.flags["C_CONTIGUOUS"]
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class CController(FloatController):
    """``--controller c``: the laws run in the C loop; this object is the PC's view.

    Inherits the float output points (the PC computes them from the telemetered state
    estimate for the stage decisions) and the front-point symmetry check; the motion
    loop itself comes from :meth:`chunk_runner`.
    """

    name = "c"

    def __init__(self, twins: Twins, c_dir: Path | None = None, build_dir: Path | None = None):
        super().__init__(twins)
        self.c_dir = Path(c_dir) if c_dir else c_dir_default(twins)
        self.build_dir = build_dir
        self.manifest = Manifest(self.c_dir)
        self.manifest.check_header()
        self.board = load_board(project_root(twins.robot))

    def library(self, plant: str, world=None) -> SilLib:
        so = build_library(self.twins, plant, world, self.c_dir, self.build_dir)
        return SilLib(so, self.manifest)

    def chunk_runner(self, plant, feedback: str, world=None, batch: int = 1,
                     log_every: int = 1, points=()) -> CChunkRunner:
        from pyruntime.sim import Layout
        for p in points:
            self._check_point(p)
        lib = self.library(plant.kind, world)
        P = make_params(self.twins, self.manifest, self.board, plant.kind, feedback)
        return CChunkRunner(lib, P, Layout(plant.n), batch, log_every)


# ----------------------------------------------------------------------------- c vs float
def path_deviation(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between two paths (N x 2 point sequences): the symmetric Hausdorff
    distance of the sampled curves.  A point's distance to the other path is measured to
    its nearest sample, which over-estimates the distance to the curve by at most half a
    sample spacing (<= 1.2 mm at 1 kHz and 2.3 m/s; 12 mm with the fixed scenarios' 10 ms
    log)."""
    from scipy.spatial import cKDTree
    a = np.asarray(a, float)[:, 0:2]
    b = np.asarray(b, float)[:, 0:2]
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(max(da.max(), db.max()))


def sync_deviation(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance at equal time (over the common length)."""
    n = min(len(a), len(b))
    return float(np.max(np.hypot(a[:n, 0] - b[:n, 0], a[:n, 1] - b[:n, 1])))


def run_with_reference(sc, twins: Twins, progress: bool = True, run_one=None,
                       build_dir: Path | None = None):
    """The scenario under c and under float (same scenario, same seed), with per-run
    ``max_path_deviation_m`` (path_deviation of the axle-midpoint paths) and
    ``max_sync_deviation_m``; the float paths are kept in the traces as ``x_float``."""
    from pyruntime import scenarios as S
    from pyruntime import sil_bounds as B
    run_one = run_one or S.run_one
    ctl = CController(twins, build_dir=build_dir)
    res_c = run_one(sc, twins, ctl, progress)
    res_f = run_one(sc, twins, "float", progress)
    bound = B.path_bound(twins, ctl.manifest, ctl.board, sc.plant, sc.feedback, sc.duration)
    laws = ("lyapunov", "computed_torque") if sc.kind == "ball" else \
        (("lyapunov",) if sc.law == "lyapunov" else ("computed_torque",))
    for rc, rf, tc, tf in zip(res_c.runs, res_f.runs, res_c.traces, res_f.traces):
        rc["max_path_deviation_m"] = round(path_deviation(tc["x"], tf["x"]), 6)
        rc["max_sync_deviation_m"] = round(sync_deviation(tc["x"], tf["x"]), 6)
        ok = all(B.in_range(ctl.manifest, tf, law) for law in laws)
        rc["float_within_fixed_point_ranges"] = ok
        rc["path_bound_m"] = round(bound["path_bound_m"], 6) if ok else None
        rc["float"] = {k: rf[k] for k in ("final_state", "final_output_point", "ball_in_goal",
                                          "t_goal", "stages") if k in rf}
        tc["x_float"] = tf["x"]
        if "ball" in tf:
            tc["ball_float"] = tf["ball"]
    res_c.controller = "c"
    res_c.wall_s_float = res_f.wall_s_sim
    b = ctl.board
    res_c.sil = {
        "laws": "generated/<robot>/c called directly (pyruntime/sil_loop.c), not the firmware's loop",
        "encoder_counts_per_wheel_rev": b.counts_per_wheel_rev(twins.robot.motor["N"]),
        "adc": {"bits": b.adc_bits, "zero_counts": b.adc_zero,
                "counts_per_amp": b.adc_counts_per_amp, "range_A": round(b.i_range, 6)},
        "path_bound": {k: round(v, 9) for k, v in bound.items()},
        "end_bounds": {k: round(v, 9) for k, v in
                       B.end_bounds(twins, ctl.manifest, ctl.board, sc.plant).items()},
    }
    return res_c
