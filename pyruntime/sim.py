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
    return ca.Function("loop", [S, sp], [S_n, log], ["S", "sp"], ["S_next", "log"]), L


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


def _jit(f: ca.Function, size: int, n_sp: int, batch: int) -> ca.Function:
    """Compile f: CasADi generates C from the same expression graph, gcc builds it, and
    ``ca.external`` loads it.  Numerically the same function as the VM (to rounding);
    only faster.  All files live in a private temporary folder, never the checkout."""
    S = ca.MX.sym("S", size, batch)
    sp = ca.MX.sym("sp", n_sp, batch)
    name = f"pyruntime_{f.name()}"
    g = ca.Function(name, [S, sp], f(S, sp))
    folder = _jit_dir()
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(g)
    cg.generate(folder + os.sep)
    so = os.path.join(folder, f"{name}.so")
    cc = shutil.which("gcc") or shutil.which("cc")
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", so, f"{name}.c", "-lm"],
                   check=True, cwd=folder, capture_output=True)
    return ca.external(name, so)


class ChunkRunner(MotionRunner):
    """Runs n motion periods with a held set-point in one CasADi call (cached per n)."""

    def __init__(self, loop: ca.Function, layout: Packed, layouts: Layouts, batch: int = 1,
                 jit: bool | None = None, log_every: int = 1):
        self.log_every = log_every  # keep every k-th log column (cheaper to hand to numpy)
        self.loop = loop
        self.L = layout
        self.SP = layouts.setpoint
        self.batch = batch
        self.jit = jit_available() if jit is None else jit
        self._cache = {}

    def prepare(self, n: int) -> None:
        self.fn(n)

    def fn(self, n: int) -> ca.Function:
        if n not in self._cache:
            acc = self.loop.mapaccum("acc", n)
            S0 = ca.MX.sym("S0", self.L.size)
            sp = ca.MX.sym("sp", self.SP.size)
            S_all, log = acc(S0, ca.repmat(sp, 1, n))
            k = self.log_every
            if k > 1:
                if n % k:
                    raise ValueError(f"chunk length {n} is not a multiple of log_every={k}")
                log = log[:, list(range(k - 1, n, k))]
            f = ca.Function(f"chunk{n}", [S0, sp], [S_all[:, -1], log])
            if self.batch > 1:
                f = f.map(self.batch)
            if self.jit:
                f = _jit(f, self.L.size, self.SP.size, self.batch)
            self._cache[n] = f
        return self._cache[n]

    def run(self, S0, sp, n: int):
        """S0: state (, batch); sp: setpoint (, batch) -> S_end, log (log rows, n*batch)."""
        S0 = np.array(S0, dtype=float)
        S0[self.L["t"]] = 0.0  # chunk-local time for the moving set-point
        S_end, log = self.fn(n)(S0, sp)
        return S_end.full(), log.full()
