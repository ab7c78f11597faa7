"""Scenarios: the paper's figures, the ball experiments, and user scenario files.

Named scenarios (``python -m pyruntime sim --scenario NAME``):

* ``step-lyapunov`` (fig. 5), ``step-ct`` (fig. 7): one step response each;
* ``circle-lyapunov`` (fig. 8), ``circle-ct`` (fig. 9): 8 starts on a 10 m circle, target
  the origin, run as one batch (CasADi ``map``);
* ``ball`` (figs. 15/16): ball first seen at bearing 122 deg, 85 px, pushed into the goal;
* ``moving-ball``: the ball rolls while the robot tracks it;
* ``ball-caster-push``: ``ball`` with the paper's output point (the caster pivot) also
  used for pushing: the evidence for the front output point (see README of pyruntime).

The figures use the ``ideal`` torque plant and true-state feedback, as the paper's
simulations do; the ball scenarios use the motor plant with its current loop (fig. 14)
and encoder odometry, as the experiment does.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pyruntime import sil_bounds as B
from pyruntime.behaviour import BehaviourConfig, Command, TwoStage
from pyruntime.board import Board, load_board
from pyruntime.controllers import FloatController
from pyruntime.interfaces import POINTS, Controller
from pyruntime.layout import CT_MODE, IDLE, LYAPUNOV
from pyruntime.plant import PLANTS, build_plant
from pyruntime.sensors import Mirror, VisionModel
from pyruntime.sil.controller import CController
from pyruntime.sil.runner import firmware_in_loop
from pyruntime.sim import FEEDBACKS, World
from pyruntime.twins import Twins
from pyruntime.world import BallModel, Body, WorldError, make_goal


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message is the one line the user sees."""


@dataclass
class Scenario:
    name: str
    kind: str                         # "step" | "circle" | "ball"
    duration: float
    x0: list                          # list of 5-vectors (one per run)
    law: str = "lyapunov"             # for step/circle: "lyapunov" | "ct"
    target: tuple = (0.0, 0.0, 0.0)   # q_d (lyapunov) or p_d (ct)
    plant: str = "ideal"
    feedback: str = "state"
    arena: tuple = (8.0, 6.0)
    ball_position: tuple = (0.0, 0.0)
    ball_velocity: tuple = (0.0, 0.0)
    goal_a: tuple = (-4.0, -1.0)
    goal_b: tuple = (-4.0, 1.0)
    behaviour: BehaviourConfig = field(default_factory=BehaviourConfig)
    vision: VisionModel = field(default_factory=VisionModel)
    ball_model: BallModel = field(default_factory=BallModel)
    body: Body = field(default_factory=Body)
    seed: int = 0
    tail: float = 1.0                 # s simulated after the ball enters the goal


CIRCLE_STARTS = [[10 * math.cos(k * math.pi / 4), 10 * math.sin(k * math.pi / 4), 0.0, 0.0, 0.0]
                 for k in range(8)]


def named(name: str, robot=None) -> Scenario:
    """The built-in scenarios."""
    vision = VisionModel(rate_hz=robot.rates["camera_hz"]) if robot else VisionModel()
    if name == "step-lyapunov":
        return Scenario(name, "step", 20.0, [[0.5, 1.0, 0.5, 0.0, 0.0]], "lyapunov", (0.0, 0.0, 0.0))
    if name == "step-ct":
        return Scenario(name, "step", 20.0, [[0.0, 0.0, 0.0, 0.0, 0.0]], "ct", (1.0, 1.0))
    if name == "circle-lyapunov":
        return Scenario(name, "circle", 30.0, CIRCLE_STARTS, "lyapunov", (0.0, 0.0, 0.0))
    if name == "circle-ct":
        return Scenario(name, "circle", 30.0, CIRCLE_STARTS, "ct", (0.0, 0.0))
    if name in ("ball", "ball-caster-push"):
        pose = (0.0, 0.0, 0.0)
        ball = vision.place(pose, 122.0, 85.0)  # fig. 16: bearing 122 deg, 85 px
        beh = BehaviourConfig(push_point="caster") if name == "ball-caster-push" else BehaviourConfig()
        return Scenario(name, "ball", 40.0 if name == "ball" else 25.0, [list(pose) + [0.0, 0.0]],
                        plant="motor", feedback="encoders", arena=(8.0, 6.0),
                        ball_position=tuple(ball), goal_a=(-4.0, -1.0), goal_b=(-4.0, 1.0),
                        behaviour=beh, vision=vision)
    if name == "moving-ball":
        return Scenario(name, "ball", 40.0, [[2.5, 1.5, math.pi / 2, 0.0, 0.0]],
                        plant="motor", feedback="encoders", arena=(8.0, 6.0),
                        ball_position=(1.5, -1.5), ball_velocity=(-0.4, 0.3),
                        goal_a=(-4.0, -1.0), goal_b=(-4.0, 1.0), vision=vision,
                        ball_model=BallModel(decel=0.05))
    raise ScenarioError(f"unknown scenario {name!r} (expected one of {', '.join(NAMES)})")


NAMES = ("step-lyapunov", "step-ct", "circle-lyapunov", "circle-ct", "ball", "moving-ball",
         "ball-caster-push")

# ----------------------------------------------------------------------------- files
@dataclass(frozen=True)
class Rule:
    """One value of the scenario-file format: its kind and plausibility range.

    kind "num" (a finite number in [lo, hi], or (lo, hi] with ``open_lo``), "int", "vec"
    (``n`` numbers, each in the range) or "choice" (one of ``choices``)."""

    kind: str
    lo: float = -math.inf
    hi: float = math.inf
    open_lo: bool = False
    n: int = 0
    choices: tuple = ()
    unit: str = ""

    def describe(self) -> str:
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        rng = f"{'(' if self.open_lo else '['}{self.lo:g}, {self.hi:g}]" + (f" {self.unit}" if self.unit else "")
        if self.kind == "vec":
            return f"a list of {self.n} numbers, each in {rng}"
        return f"{'an integer' if self.kind == 'int' else 'a number'} in {rng}"

    def _in(self, v) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return False
        if self.kind == "int" and not isinstance(v, int):
            return False
        if not math.isfinite(v):
            return False
        return (v > self.lo if self.open_lo else v >= self.lo) and v <= self.hi

    def check(self, path: str, key: str, v):
        ok = (v in self.choices if self.kind == "choice" and isinstance(v, str)
              else isinstance(v, list) and len(v) == self.n and all(self._in(e) for e in v)
              if self.kind == "vec" else self.kind != "choice" and self._in(v))
        if not ok:
            shown = repr(v)
            shown = shown if len(shown) <= 60 else shown[:57] + "..."
            raise ScenarioError(f"{path}: {key}: must be {self.describe()}, got {shown}")
        if self.kind == "vec":
            return tuple(float(e) for e in v)
        return v if self.kind in ("choice", "int") else float(v)


M = 1000.0  # m: the largest arena side or position considered plausible
#: The scenario-file format (a contract: keys documented in pyruntime/README.md), with the
#: plausibility range of every value, written once. None: a top-level value; a dict: a table.
SCHEMA = {
    "duration": Rule("num", 0.0, 86400.0, open_lo=True, unit="s"),  # at most one day
    "arena": {"size": Rule("vec", 0.0, M, open_lo=True, n=2, unit="m")},
    "start": {"pose": Rule("vec", -M, M, n=3, unit="m, m, rad")},
    "ball": {"position": Rule("vec", -M, M, n=2, unit="m"),
             "velocity": Rule("vec", -20.0, 20.0, n=2, unit="m/s")},
    "goal": {"a": Rule("vec", -M, M, n=2, unit="m"), "b": Rule("vec", -M, M, n=2, unit="m")},
    # optional (defaults below)
    "seed": Rule("int", 0, 2**63 - 1),
    "plant": Rule("choice", choices=PLANTS),
    "feedback": Rule("choice", choices=FEEDBACKS),
    "behaviour": {
        "standoff": Rule("num", 0.0, 100.0, open_lo=True, unit="m"),
        "arrive_tol": Rule("num", 0.0, 10.0, open_lo=True, unit="m"),
        "arrive_speed": Rule("num", 0.0, 10.0, open_lo=True, unit="m/s"),
        "turn_tol": Rule("num", 0.0, math.pi, open_lo=True, unit="rad"),
        "turn_rate_tol": Rule("num", 0.0, 100.0, open_lo=True, unit="rad/s"),
        "heading_threshold": Rule("num", 0.0, math.pi, open_lo=True, unit="rad"),
        "realign_dist": Rule("num", 0.0, 100.0, open_lo=True, unit="m"),
        "approach_point": Rule("choice", choices=POINTS),
        "push_point": Rule("choice", choices=POINTS),
        "margin": Rule("num", 0.0, 100.0, open_lo=True, unit="m"),
        "push_lead": Rule("num", 0.0, 100.0, open_lo=True, unit="m"),
    },
    "vision": {
        "latency": Rule("num", 0.0, 10.0, unit="s"),
        "rate_hz": Rule("num", 0.0, 1000.0, open_lo=True, unit="Hz"),
        "bearing_noise_deg": Rule("num", 0.0, 180.0, unit="deg"),
        "radius_noise_px": Rule("num", 0.0, 1000.0, unit="px"),
        "mirror_height": Rule("num", 0.0, 100.0, open_lo=True, unit="m"),
        "rho_horizon": Rule("num", 0.0, 10000.0, open_lo=True, unit="px"),
    },
    "physics": {
        "ball_decel": Rule("num", 0.0, 100.0, unit="m/s^2"),  # friction slows, never speeds up
        "ball_radius": Rule("num", 0.0, 10.0, open_lo=True, unit="m"),
    },
}
_REQUIRED = ("duration", "arena", "start", "ball", "goal")
#: A scenario file with ``[target]`` instead of ``[ball]``/``[goal]``: one step of the
#: computed-torque output from ``[start] pose`` (or, with ``law = "lyapunov"``, of the pose
#: under eq. 14), for any wheel class (docs/robot-classes.md).  Exactly one of ``point``
#: (a 2-element output point) and ``pose`` (the pose output of class (3,0), or q_d).
TARGET_SCHEMA = {
    "duration": SCHEMA["duration"],
    "start": SCHEMA["start"],
    "target": {"point": Rule("vec", -M, M, n=2, unit="m"),
               "pose": Rule("vec", -M, M, n=3, unit="m, m, rad"),
               "law": Rule("choice", choices=("ct", "lyapunov"))},
    "plant": SCHEMA["plant"],
    "feedback": SCHEMA["feedback"],
}
_TARGET_REQUIRED = ("duration", "start", "target")


def _read(data: dict, path: str, schema: dict, required: tuple, whole: tuple) -> dict:
    """The values of a document checked against a schema, by dotted key (one-line
    ScenarioError): unknown keys refused, ``required`` present, every key of the tables
    in ``whole`` present."""
    for k in data:
        if k not in schema:
            raise ScenarioError(f"{path}: unknown key {k!r} (expected one of {', '.join(schema)})")
    for k in required:
        if k not in data:
            raise ScenarioError(f"{path}: missing {k!r}")
    got = {}
    for k, rule in schema.items():
        if k not in data:
            continue
        if isinstance(rule, Rule):
            got[k] = rule.check(path, k, data[k])
            continue
        if not isinstance(data[k], dict):
            raise ScenarioError(f"{path}: [{k}] must be a table")
        for kk in data[k]:
            if kk not in rule:
                raise ScenarioError(f"{path}: {k}.{kk}: unknown key (expected one of {', '.join(sorted(rule))})")
        for kk, r in rule.items():
            if kk in data[k]:
                got[f"{k}.{kk}"] = r.check(path, f"{k}.{kk}", data[k][kk])
            elif k in whole:
                raise ScenarioError(f"{path}: {k}.{kk}: missing")
    return got


def parse_target(data: dict, path: str = "<scenario>") -> Scenario:
    """A ``[target]`` document (TARGET_SCHEMA): a step scenario (one-line ScenarioError)."""
    got = _read(data, path, TARGET_SCHEMA, _TARGET_REQUIRED, ("start",))
    given = [k for k in ("point", "pose") if f"target.{k}" in got]
    if len(given) != 1:
        raise ScenarioError(f"{path}: [target]: give exactly one of point = [x, y] (an output "
                            f"point) and pose = [x, y, phi], got {' and '.join(given) or 'neither'}")
    law = got.get("target.law", "ct")
    if law == "lyapunov" and given[0] != "pose":
        raise ScenarioError(f"{path}: target.point: law = \"lyapunov\" steers the pose q_d: give "
                            f"pose = [x, y, phi]")
    pose = got["start.pose"]
    # the paper layout's state [q; eta] starts at rest; other classes re-size it (classes.py)
    return Scenario(Path(path).stem, "step", got["duration"], [list(pose) + [0.0, 0.0]], law,
                    got[f"target.{given[0]}"], plant=got.get("plant", "ideal"),
                    feedback=got.get("feedback", "state"))


def parse_scenario(data: dict, path: str = "<scenario>", robot=None) -> Scenario:
    """Validate a scenario-file document against SCHEMA, or TARGET_SCHEMA when it has a
    ``[target]`` table (one-line ScenarioError)."""
    if "target" in data:
        return parse_target(data, path)
    got = _read(data, path, SCHEMA, _REQUIRED, _REQUIRED)
    duration = got["duration"]
    size = got["arena.size"]
    pose = got["start.pose"]
    bp, bv = got["ball.position"], got["ball.velocity"]
    a, b = got["goal.a"], got["goal.b"]
    bm = BallModel(decel=got.get("physics.ball_decel", BallModel.decel),
                   radius=got.get("physics.ball_radius", BallModel.radius))
    W, H = size
    if min(W, H) <= 2 * bm.radius:
        raise ScenarioError(f"{path}: arena.size {list(size)} leaves no room for a ball of "
                            f"radius {bm.radius:g} m")
    if abs(bp[0]) > W / 2 - bm.radius or abs(bp[1]) > H / 2 - bm.radius:
        raise ScenarioError(f"{path}: ball.position {list(bp)} is outside the arena "
                            f"(|x| <= {W / 2 - bm.radius:g}, |y| <= {H / 2 - bm.radius:g})")
    if abs(pose[0]) > W / 2 or abs(pose[1]) > H / 2:
        raise ScenarioError(f"{path}: start.pose {list(pose)} is outside the arena")
    try:
        make_goal(a, b, size)
    except WorldError as e:
        raise ScenarioError(f"{path}: {e}") from None
    beh = replace(BehaviourConfig(), **{k.split(".", 1)[1]: v for k, v in got.items()
                                         if k.startswith("behaviour.")})
    vis = VisionModel(rate_hz=robot.rates["camera_hz"]) if robot else VisionModel()
    mirror = Mirror(h=got.get("vision.mirror_height", vis.mirror.h),
                    rho_h=got.get("vision.rho_horizon", vis.mirror.rho_h))
    vis = replace(vis, mirror=mirror, **{k: got[f"vision.{k}"] for k in
                                         ("latency", "rate_hz", "bearing_noise_deg", "radius_noise_px")
                                         if f"vision.{k}" in got})
    if robot is not None and vis.rate_hz > robot.rates["motion_hz"]:
        raise ScenarioError(f"{path}: vision.rate_hz: must be in (0, {robot.rates['motion_hz']:g}] Hz "
                            f"(the motion rate of {robot.path}), got {vis.rate_hz:g}")
    return Scenario(Path(path).stem, "ball", duration, [list(pose) + [0.0, 0.0]],
                    plant=got.get("plant", "motor"), feedback=got.get("feedback", "encoders"),
                    arena=size, ball_position=bp, ball_velocity=bv, goal_a=a, goal_b=b,
                    behaviour=beh, vision=vis, ball_model=bm, seed=got.get("seed", 0))


def load_scenario_file(path, robot=None) -> Scenario:
    """Read and validate a scenario TOML file (one-line ScenarioError on bad input)."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{p}: scenario file not found") from None
    except IsADirectoryError:
        raise ScenarioError(f"{p}: is a folder, not a scenario file") from None
    except OSError as e:
        raise ScenarioError(f"{p}: cannot read: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{p}: not valid TOML: {e}") from None
    return parse_scenario(data, str(p), robot)


# ----------------------------------------------------------------------------- work limit
#: A run is refused up front (unless forced) when its inputs promise more than this.
WORK_LIMIT = {"motion_periods": 5_000_000, "vision_frames": 200_000}
#: Throughput used for the estimate in the refusal (measured on a loaded 2-core machine:
#: ``ball`` 40 s, 40 000 periods, about 4 s under float).
PERIODS_PER_S = 10_000.0


def ticks(sc: Scenario, robot) -> dict:
    """The integer tick counts a run derives from its inputs (motion periods in all, per
    vision frame, of the latency): the runners use these, so a value that passed
    validation cannot overflow them."""
    dt = 1.0 / robot.rates["motion_hz"]
    return {"n_total": int(round(sc.duration / dt)),
            "frame": int(round(1.0 / (sc.vision.rate_hz * dt))),
            "latency": int(round(sc.vision.latency / dt))}


def work(sc: Scenario, robot) -> dict:
    """What a scenario asks for: motion periods (all runs) and vision frames."""
    n = sc.duration * robot.rates["motion_hz"] * len(sc.x0)
    frames = sc.duration * sc.vision.rate_hz if sc.kind == "ball" else 0.0
    return {"motion_periods": n, "vision_frames": frames}


def check_work(sc: Scenario, robot, force: bool = False) -> None:
    """ScenarioError with the estimated cost if the scenario is over the work limit."""
    w = work(sc, robot)
    over = [k for k, lim in WORK_LIMIT.items() if w[k] > lim]
    if over and not force:
        est = w["motion_periods"] / PERIODS_PER_S
        raise ScenarioError(
            f"{sc.name}: {w['motion_periods']:.3g} motion periods and {w['vision_frames']:.3g} vision "
            f"frames (about {est:.3g} s of computing) exceed the work limit "
            f"({', '.join(f'{k} <= {WORK_LIMIT[k]:.3g}' for k in over)}); pass --force to run it")


# ----------------------------------------------------------------------------- runs
@dataclass
class Result:
    scenario: Scenario
    runs: list          # JSON-ready dicts
    traces: list        # per run: dict of numpy arrays for plots
    wall_s_sim: float
    wall_s_build: float
    controller: str = "float"
    wall_s_float: float | None = None   # SIL: the float reference run's wall time
    sil: dict | None = None             # SIL: sensor models and deviation bounds

    def summary(self) -> dict:
        out = {"scenario": self.scenario.name, "runs": self.runs,
               "wall_s_sim": round(self.wall_s_sim, 6),
               "wall_s_build": round(self.wall_s_build, 6),
               "plant": self.scenario.plant, "feedback": self.scenario.feedback,
               "controller": self.controller}
        if self.wall_s_float is not None:
            out["wall_s_sim_float"] = round(self.wall_s_float, 6)
        if self.sil is not None:
            out["sil"] = self.sil
        return out


def _progress(total, desc, show):
    return tqdm(total=total, desc=desc, unit="s sim", disable=(None if show else True),
                leave=False, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]")


def setpoint(twins: Twins, cmd: Command) -> np.ndarray:
    """The packed set-point (layout ``setpoint``) for a command."""
    SP = twins.layouts.setpoint
    if cmd.law == "lyapunov":
        return SP.pack(mode=LYAPUNOV, q_d=cmd.q_d)
    if cmd.law == "ct":
        return SP.pack(mode=CT_MODE[cmd.point], p_d=cmd.p_d, p_d_dot=cmd.p_d_dot)
    return SP.pack(mode=IDLE)


def _fixed_command(sc: Scenario) -> Command:
    if sc.law == "lyapunov":
        return Command("lyapunov", q_d=tuple(sc.target))
    return Command("ct", "caster", p_d=tuple(sc.target[0:2]))


def make_controller(kind: str, twins: Twins, board: Board) -> Controller:
    """``float`` (CasADi twins) or ``c`` (the generated fixed-point C in a compiled
    closed loop, pyruntime/sil/)."""
    if kind == "float":
        return FloatController(twins)
    if kind == "c":
        return CController(twins, board)
    raise ScenarioError(f"unknown controller {kind!r} (expected 'float' or 'c')")


def _controller(controller, twins: Twins, board: Board) -> Controller:
    """A controller kind ("float", "c") or an already built controller object."""
    return make_controller(controller, twins, board) if isinstance(controller, str) else controller


def _board(board: Board | None) -> Board:
    return board if board is not None else load_board()


def run_fixed(sc: Scenario, twins: Twins, controller_kind="float",
              progress: bool = True, chunk_s: float = 1.0, log_every: int = 10,
              board: Board | None = None, plant_twins: Twins | None = None) -> Result:
    """step/circle: one law, fixed target, all starts as one batch.

    ``plant_twins``: the plant's model when it differs from the controllers' (campaigns)."""
    t0 = time.perf_counter()
    board = _board(board)
    ctl = _controller(controller_kind, twins, board)
    plant = build_plant(plant_twins or twins, sc.plant)
    LOG = twins.layouts.log
    mode = LYAPUNOV if sc.law == "lyapunov" else CT_MODE["caster"]
    nb = len(sc.x0)
    n_total = ticks(sc, twins.robot)["n_total"]
    n_chunk = max(1, min(n_total, int(round(chunk_s / plant.dt))))
    runner = ctl.motion_runner(plant, sc.feedback, board, batch=nb, log_every=log_every,
                               modes=(mode,))
    if runner.whole_run:
        n_chunk = n_total
    if n_total % n_chunk or n_chunk % log_every:
        raise ScenarioError(f"{sc.name}: duration {sc.duration:g} s is not a whole number of "
                            f"{n_chunk * plant.dt:g} s chunks")
    runner.prepare(n_chunk)
    L = runner.L
    lay = twins.layouts
    S = np.stack([lay.pack_state(L, plant.x0(x0)) for x0 in sc.x0], axis=1)
    sp = np.repeat(setpoint(twins, _fixed_command(sc))[:, None], nb, axis=1)
    build = time.perf_counter() - t0
    logs = []
    t1 = time.perf_counter()
    done = 0
    with _progress(sc.duration, sc.name, progress) as bar:
        moved = [0.0]

        def advance(s: float) -> None:
            bar.update(s)
            moved[0] += s

        if runner.whole_run:    # one call: a runner that can moves the bar as it goes
            runner.progress = lambda frac: advance(frac * sc.duration)
        while done < n_total:
            n = min(n_chunk, n_total - done)
            S, log = runner.run(S, sp, n)
            logs.append(log.reshape(log.shape[0], nb, n // log_every))
            done += n
            if not runner.whole_run:
                advance(n * plant.dt)
        runner.progress = None
        bar.update(max(0.0, done * plant.dt - moved[0]))   # what a runner did not report
    runner.close()
    wall = time.perf_counter() - t1
    log = np.concatenate(logs, axis=2)  # (log fields, nb, n_total / log_every)
    x0s = np.array(sc.x0, float).T     # prepend the start for the plots
    first = np.zeros((LOG.size, nb, 1))
    first[LOG["x"], :, 0] = x0s
    first[LOG["xhat"], :, 0] = x0s
    log = np.concatenate([first, log], axis=2)
    t = np.arange(0, n_total + 1, log_every) * plant.dt
    runs, traces = [], []
    for j in range(nb):
        xf = L.get(S[:, j], "xp")[0:lay.n_x]
        runs.append({"x0": [float(v) for v in sc.x0[j]], "final_state": [float(v) for v in xf],
                     "final_output_point": [float(v) for v in ctl.output_point(xf)]})
        traces.append(_trace(LOG, log[:, j, :], t))
    return Result(sc, runs, traces, wall, build)


def _trace(LOG, log: np.ndarray, t: np.ndarray) -> dict:
    """The per-run trace: every log field by name, time along the first axis."""
    tr = {"t": t}
    for name, _ in LOG.fields:
        tr[name] = LOG.get(log, name).T
    return tr


class BallFilter:
    """Alpha-beta filter on the ball's world position, fed at the vision frame times."""

    def __init__(self, alpha=0.5, beta=0.1):
        self.alpha, self.beta = alpha, beta
        self.p = None
        self.v = np.zeros(2)
        self.t = 0.0

    def update(self, t, z):
        z = np.asarray(z, float)
        if self.p is None:
            self.p, self.t = z.copy(), t
            return
        dt = max(t - self.t, 1e-6)
        pred = self.p + self.v * dt
        r = z - pred
        self.p = pred + self.alpha * r
        self.v = self.v + self.beta / dt * r
        self.t = t

    def at(self, t):
        return self.p + self.v * (t - self.t), self.v.copy()


def _points(ctl, n_x: int, a: str, b: str):
    """x -> (output point a, output point b) in one CasADi call where the controller gives
    them symbolically (the same twins), else two calls."""
    if not hasattr(ctl, "symbolic_output_point"):
        return lambda x: (ctl.output_point(x, a), ctl.output_point(x, b))
    import casadi as ca
    x = ca.SX.sym("x", n_x)
    f = ca.Function("points", [x], [ca.vertcat(ctl.symbolic_output_point(x, a),
                                               ctl.symbolic_output_point(x, b))])
    n_p = f.size1_out(0) // 2
    buf, call = f.buffer()
    xin, out = np.zeros(n_x), np.zeros(2 * n_p)
    buf.set_arg(0, memoryview(xin))
    buf.set_res(0, memoryview(out))

    def points(xv):
        xin[:] = xv
        call()      # evaluates into out; buf (which call points to) lives in points.keep
        return out[0:n_p].copy(), out[n_p:].copy()
    points.keep = (f, buf, xin, out)
    return points


def run_ball(sc: Scenario, twins: Twins, controller_kind="float",
             progress: bool = True, board: Board | None = None,
             plant_twins: Twins | None = None) -> Result:
    """Ball scenarios: motion loop batched between vision frames, behaviour per frame."""
    t0 = time.perf_counter()
    board = _board(board)
    ctl = _controller(controller_kind, twins, board)
    plant = build_plant(plant_twins or twins, sc.plant)
    lay, LOG = twins.layouts, twins.layouts.log
    goal = make_goal(sc.goal_a, sc.goal_b, sc.arena)
    world = World(sc.arena, goal, sc.body, sc.ball_model)
    ctl.check_points((sc.behaviour.approach_point, sc.behaviour.push_point))
    runner = ctl.motion_runner(plant, sc.feedback, board, world, varying_chunks=True)
    runner.prepare(1)   # compiled (or loaded) before the clock starts, as run_fixed does
    L = runner.L
    rng = np.random.default_rng(sc.seed)
    vis = sc.vision
    beh = TwoStage(sc.goal_a, sc.goal_b, sc.arena, sc.behaviour, sc.body, sc.ball_model.radius)
    dt = plant.dt
    n_total = ticks(sc, twins.robot)["n_total"]
    x0 = sc.x0[0]
    S = lay.pack_state(L, plant.x0(x0), ball=list(sc.ball_position) + list(sc.ball_velocity))
    # history per tick (index k = state after k periods); tick 0 is the start
    start = LOG.pack(x=x0, xhat=x0, ball=list(sc.ball_position) + list(sc.ball_velocity))
    frame_period = 1.0 / vis.rate_hz
    filt = BallFilter()
    sp = setpoint(twins, Command("lyapunov", q_d=tuple(x0[0:3])))  # hold until the first frame
    frames = []  # (t_capture, bearing, rho) actually seen
    started = False
    k = 0
    j = 0
    t_goal = None
    points = _points(ctl, lay.n_x, sc.behaviour.approach_point, sc.behaviour.push_point)
    wall_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    hist = np.empty((LOG.size, n_total + 1))    # filled up to column k
    hist[:, 0] = start
    with _progress(sc.duration, sc.name, progress) as bar:
        while k < n_total:
            kc = int(round(j * frame_period / dt))
            kd = max(int(round((j * frame_period + vis.latency) / dt)), k)
            if kd > k:
                n = min(kd, n_total) - k
                S, log = runner.run(S, sp, n)
                S = np.asarray(S).ravel()
                hist[:, k + 1:k + n + 1] = log
                k += n
                bar.update(n * dt)
                g = LOG.get(log, "in_goal")[0]
                if t_goal is None and g[-1] > 0.5:
                    t_goal = (k - n + int(np.argmax(g > 0.5)) + 1) * dt
                if t_goal is not None and k * dt >= t_goal + sc.tail:
                    break
                if k >= n_total:
                    break
            # frame j delivered at tick k: measurement of the world at capture tick kc
            cap = hist[:, kc]
            meas = vis.measure(LOG.get(cap, "x")[0:3], LOG.get(cap, "ball")[0:2], rng)
            if meas is not None:
                frames.append((kc * dt, meas[0], meas[1]))
                filt.update(kc * dt, vis.to_world(LOG.get(cap, "xhat")[0:3], meas[0], meas[1]))
            j += 1
            if filt.p is None:
                continue
            xhat = np.concatenate([L.get(S, "qhat"), L.get(S, "etahat")]).tolist() \
                if sc.feedback == "encoders" else L.get(S, "xp")[0:lay.n_x].tolist()
            if not started:
                beh.start(k * dt)
                started = True
            ball_est, ball_vel = filt.at(k * dt)
            p_approach, p_push = points(xhat)
            cmd = beh.update(k * dt, xhat, p_approach, p_push, ball_est, ball_vel,
                             in_goal=bool(L.get(S, "in_goal")[0] > 0.5))
            sp = setpoint(twins, cmd)
    runner.close()
    wall = time.perf_counter() - t1
    hist = hist[:, 0:k + 1]
    t = np.arange(hist.shape[1]) * dt
    xf = L.get(S, "xp")[0:lay.n_x]
    in_goal = bool(L.get(S, "in_goal")[0] > 0.5)
    runs = [{"x0": [float(v) for v in x0], "final_state": [float(v) for v in xf],
             "final_output_point": [float(v) for v in ctl.output_point(xf)],
             "ball_in_goal": in_goal, "t_goal": (round(t_goal, 6) if t_goal is not None else None),
             "stages": beh.events,
             "final_ball": [float(v) for v in L.get(S, "ball")[0:2]]}]
    fr = np.array(frames) if frames else np.zeros((0, 3))
    tr = _trace(LOG, hist, t)
    tr["ball"] = tr["ball"][:, 0:2]
    tr.update({"frames_t": fr[:, 0], "bearing": fr[:, 1],
               "rho": fr[:, 2], "distance": np.asarray(vis.mirror.distance(fr[:, 2])),
               "goal": (sc.goal_a, sc.goal_b), "arena": sc.arena, "stages": beh.events,
               "body": sc.body, "ball_radius": sc.ball_model.radius,
               "push_point": sc.behaviour.push_point})
    return Result(sc, runs, [tr], wall, wall_build)


def check_state_size(sc: Scenario, twins: Twins) -> None:
    """The scenario's start states and computed-torque target have the robot's sizes
    (contract.json).  This runtime is the (2,0) class's; pyruntime/classes.py runs the
    other wheel classes."""
    c = twins.contract
    n_x = c["dynamics"].input("x").size
    n_p = c["computed_torque"].input("p_d").size
    if any(len(x0) != n_x for x0 in sc.x0):
        raise ScenarioError(
            f"{sc.name}: written for the state x[{len(sc.x0[0])}]; {c.path.parent.name} has "
            f"x[{n_x}] (contract.json)")
    if sc.law == "ct" and sc.kind != "ball" and len(sc.target) != n_p:
        raise ScenarioError(
            f"{sc.name}: the computed-torque target has {len(sc.target)} elements; "
            f"{c.path.parent.name} controls a {n_p}-element output point (contract.json): "
            f"give [target] point = [x, y]")


def run_one(sc: Scenario, twins: Twins, controller="float", progress: bool = True,
            board: Board | None = None, plant_twins: Twins | None = None) -> Result:
    """One controller (kind or object); ``plant_twins``: a plant model other than the
    controllers' nominal one (float only)."""
    if sc.kind == "ball":
        return run_ball(sc, twins, controller, progress, board, plant_twins=plant_twins)
    return run_fixed(sc, twins, controller, progress, board=board, plant_twins=plant_twins)


def scenario_laws(sc: Scenario) -> tuple[str, ...]:
    """The laws a scenario runs: both in a ball scenario (turns and approach, push), else its
    own; the path bound holds when the float run stays within their fixed-point ranges."""
    if sc.kind == "ball":
        return ("lyapunov", "computed_torque")
    return ("lyapunov",) if sc.law == "lyapunov" else ("computed_torque",)


def run_with_reference(sc: Scenario, twins: Twins, progress: bool = True,
                       build_dir: Path | None = None, board: Board | None = None) -> Result:
    """The scenario under c and under float (same scenario, same seed), with per-run
    ``max_path_deviation_m`` (path_deviation of the axle-midpoint paths) and
    ``max_sync_deviation_m``; the float paths are kept in the traces as ``x_float``."""
    board = _board(board)
    ctl = CController(twins, board, build_dir=build_dir)
    res_c = run_one(sc, twins, ctl, progress, board)
    res_f = run_one(sc, twins, "float", progress, board)
    fw_loop = firmware_in_loop(sc.plant, sc.feedback)
    bound = B.path_bound(twins, ctl.manifest, board, sc.plant, sc.feedback, sc.duration)
    laws = scenario_laws(sc)
    for rc, rf, tc, tf in zip(res_c.runs, res_f.runs, res_c.traces, res_f.traces):
        rc["max_path_deviation_m"] = round(B.path_deviation(tc["x"], tf["x"]), 6)
        rc["max_sync_deviation_m"] = round(B.sync_deviation(tc["x"], tf["x"]), 6)
        ok = all(B.in_range(ctl.manifest, tf, law) for law in laws)
        rc["float_within_fixed_point_ranges"] = ok
        if fw_loop:   # the axis link's delays and the speed window, on this run's float trace
            bound = B.path_bound(twins, ctl.manifest, board, sc.plant, sc.feedback, sc.duration, tf)
        rc["path_bound_m"] = round(bound["path_bound_m"], 6) if ok else None
        rc["float"] = {k: rf[k] for k in ("final_state", "final_output_point", "ball_in_goal",
                                          "t_goal", "stages") if k in rf}
        tc["x_float"] = tf["x"]
        if "ball" in tf:
            tc["ball_float"] = tf["ball"]
    res_c.controller = "c"
    res_c.wall_s_float = res_f.wall_s_sim
    res_c.sil = {
        "laws": ("the host firmware: motion controller + two axis controllers over the axis link "
                 "(pyruntime/sil/sil_loop.c)") if fw_loop else
                "generated/<robot>/c called directly (pyruntime/sil/sil_loop.c), not the firmware's loop",
        "firmware_in_loop": fw_loop,
        "encoder_counts_per_wheel_rev": board.counts_per_wheel_rev(twins.robot.motor["N"]),
        "adc": {"bits": board.adc_bits, "zero_counts": board.adc_zero,
                "counts_per_amp": board.adc_counts_per_amp, "range_A": round(board.i_range, 6)},
        "path_bound": {k: round(v, 9) for k, v in bound.items()},
        "end_bounds": {k: round(v, 9) for k, v in
                       B.end_bounds(twins, ctl.manifest, board, sc.plant).items()},
    }
    return res_c


def run(sc: Scenario, twins: Twins, controller_kind: str = "float", progress: bool = True,
        board: Board | None = None, plant_twins: Twins | None = None) -> Result:
    """``float``: the CasADi twins.  ``c``: the fixed-point C in closed loop (SIL), and
    the float run of the same scenario as its reference.  ``board``: the board file's
    sensors (default: firmware/board.toml of the checkout).  ``plant_twins`` (float
    only): a plant model other than the controllers' nominal one."""
    check_state_size(sc, twins)
    if plant_twins is not None and plant_twins is not twins:
        if controller_kind != "float":
            raise ScenarioError("a plant other than the nominal model needs controller float")
        return run_one(sc, twins, controller_kind, progress, board, plant_twins=plant_twins)
    if controller_kind == "c":
        return run_with_reference(sc, twins, progress, board=board)
    return run_one(sc, twins, controller_kind, progress, board)
