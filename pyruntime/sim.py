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
``map`` runs several starts as one batch.  Set-point vector ``sp`` (7):
``[mode, a0..a5]`` with mode LYAPUNOV (q_d = a0..a2), CT_CASTER / CT_FRONT (p_d = a0,a1,
p_d_dot = a2,a3, p_d_ddot = a4,a5; p_d advances with p_d_dot within a chunk), or IDLE.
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

from pyruntime.plant import Plant
from pyruntime.sensors import Encoders
from pyruntime.twins import Twins
from pyruntime.world import BallModel, Body, Goal, ball_step

LYAPUNOV, CT_CASTER, CT_FRONT, IDLE = 0, 1, 2, 3
CT_MODE = {"caster": CT_CASTER, "front": CT_FRONT}
FEEDBACKS = ("state", "encoders")
N_LOG = 17  # x(5), x_hat(5), tau(2), ball(4), in_goal(1)


@dataclass
class Layout:
    """Slices of the loop state S."""

    n: int  # plant state size

    def __post_init__(self):
        n = self.n
        o = {}
        i = 0
        for name, k in (("xp", n), ("cs", 2), ("qhat", 3), ("cnt", 2), ("etahat", 2),
                        ("ball", 4), ("in_goal", 1), ("t", 1)):
            o[name] = slice(i, i + k)
            i += k
        self.sl = o
        self.size = i

    def pack(self, xp, ball=(0, 0, 0, 0), cs=(0, 0)) -> np.ndarray:
        S = np.zeros(self.size)
        S[self.sl["xp"]] = xp
        S[self.sl["cs"]] = cs
        S[self.sl["qhat"]] = xp[0:3]
        S[self.sl["etahat"]] = xp[3:5]
        S[self.sl["ball"]] = ball
        return S


@dataclass
class World:
    size: tuple
    goal: Goal
    body: Body = Body()
    ball: BallModel = BallModel()


def build_loop(twins: Twins, controller, plant: Plant, feedback: str = "state",
               encoders: Encoders = Encoders(), world: World | None = None,
               modes: tuple = (LYAPUNOV, CT_CASTER, CT_FRONT, IDLE)) -> tuple:
    """The one-period closed loop ``loop(S, sp) -> (S_next, log)`` and its Layout.

    ``modes`` lists the laws the loop can select (sp[0]); a single mode builds a loop
    with just that law (the fixed-law figures), which is smaller and faster.
    """
    if feedback not in FEEDBACKS:
        raise ValueError(f"unknown feedback {feedback!r} (expected one of {', '.join(FEEDBACKS)})")
    L = Layout(plant.n)
    sl = L.sl
    dt = plant.dt
    S = ca.SX.sym("S", L.size)
    sp = ca.SX.sym("sp", 7)
    xp, cs = S[sl["xp"]], S[sl["cs"]]
    mode, a, tl = sp[0], sp[1:7], S[sl["t"]]
    if feedback == "encoders":
        cpr = float(encoders.counts_per_rev)
        cnt = ca.floor(xp[5:7] * (cpr / (2 * math.pi)))
        dth = (cnt - S[sl["cnt"]]) * (2 * math.pi / cpr)
        qhat = twins.odometry(S[sl["qhat"]], dth)
        etahat = twins.eta_from_wheels()(dth / dt)
        xhat = ca.vertcat(qhat, etahat)
    else:  # the paper's simulations: the law sees the true state
        cnt, qhat, etahat = S[sl["cnt"]], xp[0:3], xp[3:5]
        xhat = xp[0:5]
    laws = {}
    if LYAPUNOV in modes:
        phi_d = xhat[2] + ca.atan2(ca.sin(a[2] - xhat[2]), ca.cos(a[2] - xhat[2]))
        laws[LYAPUNOV] = controller.symbolic_lyapunov(xhat, ca.vertcat(a[0], a[1], phi_d))
    pd = a[0:2] + a[2:4] * tl + 0.5 * a[4:6] * tl ** 2
    pdd = a[2:4] + a[4:6] * tl
    for m, point in ((CT_CASTER, "caster"), (CT_FRONT, "front")):
        if m in modes:
            laws[m] = controller.symbolic_computed_torque(xhat, pd, pdd, a[4:6], point)
    if len(modes) == 1:
        tau = laws.get(modes[0], ca.DM.zeros(2))
    else:
        tau = ca.DM.zeros(2)  # IDLE
        for m, law in laws.items():
            tau = ca.if_else(mode == m, law, tau)
    xp_n, cs_n = plant.step(xp, tau, cs)
    ball, in_goal = S[sl["ball"]], S[sl["in_goal"]]
    if world is not None:
        ball, in_goal = ball_step(ball, xp_n[0:5], dt, world.size, world.goal, world.body,
                                  world.ball, in_goal)
    S_n = ca.vertcat(xp_n, cs_n, qhat, cnt, etahat, ball, in_goal, tl + dt)
    log = ca.vertcat(xp_n[0:5], xhat, tau, ball, in_goal)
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


def _jit(f: ca.Function, size: int, batch: int) -> ca.Function:
    """Compile f: CasADi generates C from the same expression graph, gcc builds it, and
    ``ca.external`` loads it.  Numerically the same function as the VM (to rounding);
    only faster.  All files live in a private temporary folder, never the checkout."""
    S = ca.MX.sym("S", size, batch)
    sp = ca.MX.sym("sp", 7, batch)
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


class ChunkRunner:
    """Runs n motion periods with a held set-point in one CasADi call (cached per n)."""

    def __init__(self, loop: ca.Function, layout: Layout, batch: int = 1, jit: bool | None = None,
                 log_every: int = 1):
        self.log_every = log_every  # keep every k-th log column (cheaper to hand to numpy)
        self.loop = loop
        self.L = layout
        self.batch = batch
        self.jit = jit_available() if jit is None else jit
        self._cache = {}

    def fn(self, n: int) -> ca.Function:
        if n not in self._cache:
            acc = self.loop.mapaccum("acc", n)
            S0 = ca.MX.sym("S0", self.L.size)
            sp = ca.MX.sym("sp", 7)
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
                f = _jit(f, self.L.size, self.batch)
            self._cache[n] = f
        return self._cache[n]

    def run(self, S0, sp, n: int):
        """S0: (size,) or (size, batch); sp: (7,) or (7, batch) -> S_end, log (17, n*batch)."""
        St = self.L.sl["t"]
        S0 = np.array(S0, dtype=float)
        S0[St] = 0.0  # chunk-local time for the moving set-point
        S_end, log = self.fn(n)(S0, sp)
        return S_end.full(), log.full()
