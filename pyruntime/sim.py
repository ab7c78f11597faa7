"""The closed motion loop as one CasADi function, batched over time and over runs.

One motion period (the PIC's motion ISR, fig. 14) does, in order:

1. read the encoders (finite counts) and update odometry with the generated ``odometry``;
2. form the state estimate: the plant's true state (``feedback="state"``, the paper's
   simulations) or odometry pose plus encoder-differenced eta (``feedback="encoders"``);
3. evaluate the commanded law (mode + set-point, held over the chunk: zero-order hold);
4. apply the torque through the plant for one motion period (current loop inside in the
   ``motor`` plant);
5. move the ball (rolling, contact with the robot, walls, goal).

The step is ``loop(S, sp) -> (S_next, log)``; ``mapaccum`` strings n steps together and
``map`` runs several starts as one batch.  S, sp and each log column are the packed
layouts of pyruntime/layout.py (``state``, ``setpoint``, ``log``): mode LYAPUNOV (q_d),
CT_CASTER / CT_FRONT (p_d, p_d_dot, p_d_ddot; p_d advances with p_d_dot within a chunk),
or IDLE.
"""

from __future__ import annotations

import atexit
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass

import casadi as ca
import numpy as np

from pyruntime.interfaces import MotionRunner
from pyruntime.layout import CT_CASTER, CT_FRONT, LYAPUNOV, MODES, Layouts, Packed
from pyruntime.plant import Plant
from pyruntime.sensors import Encoders
from pyruntime.twins import Twins
from pyruntime.world import BallModel, Body, Goal, ball_step

FEEDBACKS = ("state", "encoders")


@dataclass
class World:
    size: tuple
    goal: Goal
    body: Body = Body()
    ball: BallModel = BallModel()


def build_loop(twins: Twins, controller, plant: Plant, feedback: str = "state",
               encoders: Encoders | None = None, world: World | None = None,
               modes: tuple | None = None) -> tuple:
    """The one-period closed loop ``loop(S, sp) -> (S_next, log)`` and its state layout.

    ``modes`` lists the laws the loop can select (setpoint ``mode``; None: all); a single
    mode builds a loop with just that law (the fixed-law figures), smaller and faster.
    ``encoders`` (the board's resolution) is needed for encoder feedback.
    """
    if feedback not in FEEDBACKS:
        raise ValueError(f"unknown feedback {feedback!r} (expected one of {', '.join(FEEDBACKS)})")
    if feedback == "encoders" and encoders is None:
        raise ValueError("encoder feedback needs the board's encoder resolution")
    modes = tuple(range(len(MODES))) if modes is None else tuple(modes)
    lay: Layouts = twins.layouts
    SP, LOG = lay.setpoint, lay.log
    L = lay.state(plant.n)
    dt = plant.dt
    nx, nq, nw = lay.n_x, lay.n_q, lay.n_wheels
    S = ca.SX.sym("S", L.size)
    sp = ca.SX.sym("sp", SP.size)
    xp, cs, tl = S[L["xp"]], S[L["cs"]], S[L["t"]]
    mode = SP.get(sp, "mode")[0]
    theta = xp[nx:nx + nw]
    if feedback == "encoders":
        cpr = float(encoders.counts_per_rev)
        cnt = ca.floor(theta * (cpr / (2 * math.pi)))
        dth = (cnt - S[L["cnt"]]) * (2 * math.pi / cpr)
        qhat = twins.odometry(S[L["qhat"]], dth)
        etahat = twins.eta_from_wheels(dth / dt)
        xhat = ca.vertcat(qhat, etahat)
    else:  # the paper's simulations: the law sees the true state, odometry is not run
        cnt, qhat, etahat = S[L["cnt"]], xp[0:nq], xp[nq:nx]
        dth = ca.DM.zeros(nw)
        xhat = xp[0:nx]
    laws = {}
    if LYAPUNOV in modes:
        q_d = SP.get(sp, "q_d")
        phi_d = xhat[2] + ca.atan2(ca.sin(q_d[2] - xhat[2]), ca.cos(q_d[2] - xhat[2]))
        laws[LYAPUNOV] = controller.symbolic_lyapunov(xhat, ca.vertcat(q_d[0], q_d[1], phi_d))
    p0, v0, a0 = SP.get(sp, "p_d"), SP.get(sp, "p_d_dot"), SP.get(sp, "p_d_ddot")
    pd = p0 + v0 * tl + 0.5 * a0 * tl ** 2
    pdd = v0 + a0 * tl
    for m, point in ((CT_CASTER, "caster"), (CT_FRONT, "front")):
        if m in modes:
            laws[m] = controller.symbolic_computed_torque(xhat, pd, pdd, a0, point)
    n_tau = LOG.n("tau")
    if len(modes) == 1:
        tau = laws.get(modes[0], ca.DM.zeros(n_tau))
    else:
        tau = ca.DM.zeros(n_tau)  # IDLE
        for m, law in laws.items():
            tau = ca.if_else(mode == m, law, tau)
    xp_n, cs_n, i_ref, i_lo, i_hi = plant.step(xp, tau, cs)
    ball, in_goal = S[L["ball"]], S[L["in_goal"]]
    if world is not None:
        ball, in_goal = ball_step(ball, xp_n[0:nx], dt, world.size, world.goal, world.body,
                                  world.ball, in_goal)
    parts = {"xp": xp_n, "cs": cs_n, "qhat": qhat, "cnt": cnt, "etahat": etahat, "ball": ball,
             "in_goal": in_goal, "t": tl + dt}
    S_n = ca.vertcat(*[parts[name] for name, _ in L.fields])
    logged = {"x": xp_n[0:nx], "xhat": xhat, "tau": tau, "ball": ball, "in_goal": in_goal,
              "dtheta": dth, "i_ref": i_ref, "i_meas_min": i_lo, "i_meas_max": i_hi}
    log = ca.vertcat(*[logged[name] for name, _ in LOG.fields])
    return ca.Function("loop", [S, sp], [S_n, log], ["S", "sp"], ["S_next", "log"],
                       {"cse": True}), L


def jit_available() -> bool:
    """CasADi's JIT needs a C compiler on PATH (gcc or cc)."""
    return shutil.which("gcc") is not None or shutil.which("cc") is not None


_JIT_DIR = []


def _jit_dir() -> str:
    """A private temporary folder for the JIT's C and .so files (never the checkout)."""
    if not _JIT_DIR:
        _JIT_DIR.append(tempfile.mkdtemp(prefix="pyruntime-jit-"))
        atexit.register(shutil.rmtree, _JIT_DIR[0], True)
    return _JIT_DIR[0]


#: Block lengths of a loop run in chunks of varying length (ball scenarios: one chunk per
#: vision frame): n periods = sum of the blocks of n's binary digits (at most 512 each), so a
#: handful of compiled functions serve every chunk length.
BLOCKS = tuple(2 ** k for k in range(10))
CFLAGS = ("-O2", "-shared", "-fPIC")
_SO = {}


def jit_cache_dir() -> str:
    """Where compiled loops are kept between processes: $WMR_JIT_CACHE, else
    ~/.cache/wmr-toolchain/jit; WMR_JIT_CACHE=off keeps them in a private temporary folder."""
    d = os.environ.get("WMR_JIT_CACHE")
    if d == "off":
        return _jit_dir()
    d = d or os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"),
                          "wmr-toolchain", "jit")
    try:
        os.makedirs(d, exist_ok=True)
    except OSError:
        return _jit_dir()
    return d


def _compile(make, names: list, n_in: tuple, ident: str) -> list:
    """Compile the functions ``make()`` (named ``names``, inputs of sizes n_in, dense) into
    one shared library and load each with ``ca.external``.  CasADi generates C from the
    same expression graphs and gcc builds it: numerically the VM's functions (to rounding),
    only faster.  The library is named by a hash of ``ident`` (what determines the graphs:
    the loop's serialisation and the chunking), this file, the compiler, its flags and
    CasADi's version, so a loop compiled before, in this process or an earlier one, is
    loaded, not compiled again."""
    cc = shutil.which("gcc") or shutil.which("cc")
    with open(__file__, "rb") as fh:
        me = hashlib.sha256(fh.read()).hexdigest()
    key = hashlib.sha256("\0".join([ident, me, cc, *CFLAGS, ca.__version__]).encode()).hexdigest()[:24]
    if key not in _SO:
        so = os.path.join(jit_cache_dir(), f"pyruntime_{key}.so")
        if not os.path.isfile(so):
            cg = ca.CodeGenerator(f"pyruntime_{key}.c", {"with_header": False})
            for f, name in zip(make(), names):
                args = [ca.MX.sym(f"a{i}", n, f.size2_in(i)) for i, n in enumerate(n_in)]
                cg.add(ca.Function(name, args, f(*args)))
            c = os.path.join(_jit_dir(), f"pyruntime_{key}.c")
            with open(c, "w") as fh:
                fh.write(cg.dump())
            part = f"{so}.{os.getpid()}.part"
            try:
                subprocess.run([cc, *CFLAGS, "-o", part, c, "-lm"], check=True, capture_output=True)
                os.replace(part, so)     # atomic: a concurrent compile of the same key is harmless
            finally:
                if os.path.exists(part):
                    os.unlink(part)
        _SO[key] = so
    return [ca.external(name, _SO[key]) for name in names]


class ChunkRunner(MotionRunner):
    """Runs n motion periods with a held set-point in one CasADi call (cached per n).

    ``varying``: the chunk lengths vary from call to call (one chunk per vision frame);
    compiled, n periods run as the binary blocks of n (``BLOCKS``, one library for all),
    so no length needs a compile of its own; without the JIT, one VM function per n."""

    def __init__(self, loop: ca.Function, layout: Packed, layouts: Layouts, batch: int = 1,
                 jit: bool | None = None, log_every: int = 1, varying: bool = False):
        self.log_every = log_every  # keep every k-th log column (cheaper to hand to numpy)
        self.loop = loop
        self.L = layout
        self.SP = layouts.setpoint
        self.batch = batch
        self.jit = jit_available() if jit is None else jit
        self.varying = varying
        if varying and log_every != 1:
            raise ValueError("chunks of varying length log every period (log_every=1)")
        self._cache = {}
        self._blocks = None
        self._buf = None

    def prepare(self, n: int) -> None:
        if self.varying and self.jit:
            self.blocks()
        else:
            self.fn(n)

    def _chunk(self, n: int) -> ca.Function:
        """n periods -> (S after n, log every log_every-th period), not compiled."""
        k = self.log_every
        if n % k:
            raise ValueError(f"chunk length {n} is not a multiple of log_every={k}")
        step = self.loop
        if k > 1:   # k periods unrolled -> the last log column only (the others never formed)
            S0 = ca.SX.sym("S0", self.L.size)
            sp = ca.SX.sym("sp", self.SP.size)
            S_k = S0
            for _ in range(k):
                S_k, log_k = self.loop(S_k, sp)
            step = ca.Function("block", [S0, sp], [S_k, log_k], {"cse": True})
        acc = step.mapaccum("acc", n // k)
        S0 = ca.MX.sym("S0", self.L.size)
        sp = ca.MX.sym("sp", self.SP.size)
        S_all, log = acc(S0, ca.repmat(sp, 1, n // k))
        f = ca.Function(f"chunk{n}", [S0, sp], [S_all[:, -1], log])
        return f.map(self.batch) if self.batch > 1 else f

    def fn(self, n: int) -> ca.Function:
        if n not in self._cache:
            if self.jit:
                f, = _compile(lambda: [self._chunk(n)], [f"pyruntime_chunk{n}"],
                              (self.L.size, self.SP.size),
                              f"{self._ident()} chunk {n} log_every {self.log_every} batch {self.batch}")
            else:
                f = self._chunk(n)
            self._cache[n] = f
        return self._cache[n]

    def blocks(self) -> dict:
        """The compiled block functions by length (varying chunks)."""
        if self._blocks is None:
            fs = _compile(lambda: [self._chunk(b) for b in BLOCKS],
                          [f"pyruntime_block{b}" for b in BLOCKS], (self.L.size, self.SP.size),
                          f"{self._ident()} blocks {BLOCKS} batch {self.batch}")
            self._blocks = dict(zip(BLOCKS, fs))
        return self._blocks

    def _run_bound(self, S0: np.ndarray, sp, n: int):
        """One compiled chunk on numpy memory bound to its buffers: DM results cost more to
        hand to numpy (``.full()``) than the chunk takes to run (measured on circle-ct)."""
        key = ("buffer", n)
        if key not in self._cache:
            self._cache[key] = self.fn(n).buffer()
        buf, call = self._cache[key]
        nb = self.batch
        # CasADi's dense matrices are column-major: a C-ordered (cols, rows) array is the
        # (rows, cols) matrix in memory, so each is passed as the transpose of what it holds
        S_in = np.ascontiguousarray(S0.reshape(self.L.size, nb).T)
        sp_in = np.ascontiguousarray(np.broadcast_to(np.asarray(sp, dtype=float).reshape(
            self.SP.size, -1), (self.SP.size, nb)).T)
        S_out = np.empty((nb, self.L.size))
        log = np.empty(((n // self.log_every) * nb, self.loop.size1_out(1)))
        buf.set_arg(0, memoryview(S_in))
        buf.set_arg(1, memoryview(sp_in))
        buf.set_res(0, memoryview(S_out))
        buf.set_res(1, memoryview(log))
        call()
        return S_out.T, log.T

    def _ident(self) -> str:
        """What the compiled chunks are built from: the loop's serialised graph (hashed)."""
        if "ident" not in self._cache:
            self._cache["ident"] = hashlib.sha256(self.loop.serialize().encode()).hexdigest()
        return self._cache["ident"]

    def run(self, S0, sp, n: int):
        """S0: state (, batch); sp: setpoint (, batch) -> S_end, log (log rows, n*batch)."""
        S0 = np.array(S0, dtype=float)
        S0[self.L["t"]] = 0.0  # chunk-local time for the moving set-point
        if not self.jit:
            S_end, log = self.fn(n)(S0, sp)
            return S_end.full(), log.full()
        if not self.varying:
            return self._run_bound(S0, sp, n)
        if self.batch > 1:
            raise ValueError("chunks of varying length run one start at a time (batch=1)")
        if self._buf is None:   # numpy memory bound to the compiled blocks (no DM copies)
            self._buf = {b: f.buffer() for b, f in self.blocks().items()}
        top = BLOCKS[-1]
        parts = [top] * (n // top) + [b for b in reversed(BLOCKS[:-1]) if (n % top) & b]
        S = np.ascontiguousarray(S0.ravel())
        S_next = np.empty_like(S)
        spv = np.ascontiguousarray(np.asarray(sp, dtype=float).ravel())
        log = np.empty((n, self.loop.size1_out(1)))  # column-major log: one row per period
        off = 0
        for b in parts:    # S keeps its chunk-local time from block to block
            buf, call = self._buf[b]
            buf.set_arg(0, memoryview(S))
            buf.set_arg(1, memoryview(spv))
            buf.set_res(0, memoryview(S_next))
            buf.set_res(1, memoryview(log[off:off + b]))
            call()
            S, S_next = S_next, S
            off += b
        return S, log.T
