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
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from derive.robot import read_toml
from pyruntime.behaviour import BehaviourConfig, Command, TwoStage
from pyruntime.controllers import POINTS, make_controller
from pyruntime.plant import PLANTS, build_plant
from pyruntime.sensors import Encoders, Mirror, VisionModel
from pyruntime.sim import (CT_MODE, FEEDBACKS, IDLE, LYAPUNOV, ChunkRunner, World,
                           build_loop)
from pyruntime.twins import Twins
from pyruntime.world import BallModel, Body, make_goal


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
_FILE_KEYS = {"duration": None, "arena": {"size"}, "start": {"pose"},
              "ball": {"position", "velocity"}, "goal": {"a", "b"},
              # optional extensions (not in the contract; all have defaults)
              "seed": None, "plant": None, "feedback": None,
              "behaviour": {f.name for f in fields(BehaviourConfig)},
              "vision": {"latency", "rate_hz", "bearing_noise_deg", "radius_noise_px",
                         "mirror_height", "rho_horizon"},
              "physics": {"ball_decel", "ball_radius"}}
_REQUIRED = ("duration", "arena", "start", "ball", "goal")


def _vec(where, v, n):
    if not (isinstance(v, list) and len(v) == n and all(
            isinstance(e, (int, float)) and not isinstance(e, bool) and math.isfinite(e) for e in v)):
        raise ScenarioError(f"{where}: must be a list of {n} numbers")
    return tuple(float(e) for e in v)


def _num(where, v, positive=True):
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
        raise ScenarioError(f"{where}: must be a number")
    if positive and v <= 0:
        raise ScenarioError(f"{where}: must be > 0, got {v:g}")
    return float(v)


def parse_scenario(data: dict, path: str = "<scenario>", robot=None) -> Scenario:
    """Validate a scenario-file document (keys documented in the issue; a contract)."""
    for k in data:
        if k not in _FILE_KEYS:
            raise ScenarioError(f"{path}: unknown key {k!r} (expected one of {', '.join(_FILE_KEYS)})")
    for k in _REQUIRED:
        if k not in data:
            raise ScenarioError(f"{path}: missing {k!r}")
    for k, keys in _FILE_KEYS.items():
        if keys is None or k not in data:
            continue
        if not isinstance(data[k], dict):
            raise ScenarioError(f"{path}: [{k}] must be a table")
        for kk in data[k]:
            if kk not in keys:
                raise ScenarioError(f"{path}: {k}.{kk}: unknown key (expected one of {', '.join(sorted(keys))})")
    for k, keys in (("arena", ["size"]), ("start", ["pose"]), ("ball", ["position", "velocity"]),
                    ("goal", ["a", "b"])):
        for kk in keys:
            if kk not in data[k]:
                raise ScenarioError(f"{path}: {k}.{kk}: missing")
    duration = _num(f"{path}: duration", data["duration"])
    size = _vec(f"{path}: arena.size", data["arena"]["size"], 2)
    if min(size) <= 0:
        raise ScenarioError(f"{path}: arena.size: must be > 0")
    pose = _vec(f"{path}: start.pose", data["start"]["pose"], 3)
    bp = _vec(f"{path}: ball.position", data["ball"]["position"], 2)
    bv = _vec(f"{path}: ball.velocity", data["ball"]["velocity"], 2)
    a = _vec(f"{path}: goal.a", data["goal"]["a"], 2)
    b = _vec(f"{path}: goal.b", data["goal"]["b"], 2)
    phys = data.get("physics", {})
    bm = BallModel(decel=_num(f"{path}: physics.ball_decel", phys.get("ball_decel", 0.2), False),
                   radius=_num(f"{path}: physics.ball_radius", phys.get("ball_radius", 0.11)))
    W, H = size
    if abs(bp[0]) > W / 2 - bm.radius or abs(bp[1]) > H / 2 - bm.radius:
        raise ScenarioError(f"{path}: ball.position {list(bp)} is outside the arena "
                            f"(|x| <= {W / 2 - bm.radius:g}, |y| <= {H / 2 - bm.radius:g})")
    if abs(pose[0]) > W / 2 or abs(pose[1]) > H / 2:
        raise ScenarioError(f"{path}: start.pose {list(pose)} is outside the arena")
    try:
        make_goal(a, b, size)
    except ValueError as e:
        raise ScenarioError(f"{path}: {e}") from None
    plant = data.get("plant", "motor")
    if plant not in PLANTS:
        raise ScenarioError(f"{path}: plant: expected one of {', '.join(PLANTS)}, got {plant!r}")
    feedback = data.get("feedback", "encoders")
    if feedback not in FEEDBACKS:
        raise ScenarioError(f"{path}: feedback: expected one of {', '.join(FEEDBACKS)}, got {feedback!r}")
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ScenarioError(f"{path}: seed: must be an integer")
    beh = BehaviourConfig()
    for k, v in data.get("behaviour", {}).items():
        if k in ("approach_point", "push_point"):
            if v not in POINTS:
                raise ScenarioError(f"{path}: behaviour.{k}: expected one of {', '.join(POINTS)}")
        else:
            v = _num(f"{path}: behaviour.{k}", v)
        beh = replace(beh, **{k: v})
    vis = VisionModel(rate_hz=robot.rates["camera_hz"]) if robot else VisionModel()
    vd = data.get("vision", {})
    mirror = Mirror(h=_num(f"{path}: vision.mirror_height", vd.get("mirror_height", vis.mirror.h)),
                    rho_h=_num(f"{path}: vision.rho_horizon", vd.get("rho_horizon", vis.mirror.rho_h)))
    vis = replace(vis, mirror=mirror, **{k: _num(f"{path}: vision.{k}", vd[k], k == "rate_hz")
                                         for k in ("latency", "rate_hz", "bearing_noise_deg",
                                                   "radius_noise_px") if k in vd})
    if vis.latency < 0 or vis.bearing_noise_deg < 0 or vis.radius_noise_px < 0:
        raise ScenarioError(f"{path}: vision latency and noise must be >= 0")
    return Scenario(Path(path).stem, "ball", duration, [list(pose) + [0.0, 0.0]],
                    plant=plant, feedback=feedback, arena=size, ball_position=bp,
                    ball_velocity=bv, goal_a=a, goal_b=b, behaviour=beh, vision=vis,
                    ball_model=bm, seed=seed)


def load_scenario_file(path, robot=None) -> Scenario:
    """Read and validate a scenario TOML file (one-line ScenarioError on bad input)."""
    return parse_scenario(read_toml(path, ScenarioError), str(Path(path)), robot)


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
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="s sim", disable=(None if show else True),
                leave=False, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]")


def _sp_for(law: str, target, point: str = "caster") -> np.ndarray:
    sp = np.zeros(7)
    if law == "lyapunov":
        sp[0] = LYAPUNOV
        sp[1:4] = target
    else:
        sp[0] = CT_MODE[point]
        sp[1:3] = target[0:2]
    return sp


def _controller(controller, twins: Twins):
    """A controller kind ("float", "c") or an already built controller object."""
    return make_controller(controller, twins) if isinstance(controller, str) else controller


def run_fixed(sc: Scenario, twins: Twins, controller_kind="float",
              progress: bool = True, chunk_s: float = 1.0, log_every: int = 10,
              jit: bool | None = None, plant_twins: Twins | None = None) -> Result:
    """step/circle: one law, fixed target, all starts as one batch.

    ``plant_twins``: the plant's model when it differs from the controllers' (campaigns)."""
    t0 = time.perf_counter()
    ctl = _controller(controller_kind, twins)
    plant = build_plant(plant_twins or twins, sc.plant)
    mode = LYAPUNOV if sc.law == "lyapunov" else CT_MODE["caster"]
    nb = len(sc.x0)
    n_total = int(round(sc.duration / plant.dt))
    n_chunk = max(1, min(n_total, int(round(chunk_s / plant.dt))))
    if n_total % n_chunk or n_chunk % log_every:
        raise ScenarioError(f"{sc.name}: duration {sc.duration:g} s is not a whole number of "
                            f"{n_chunk * plant.dt:g} s chunks")
    if hasattr(ctl, "chunk_runner"):  # SIL: the whole closed loop in C (pyruntime/sil.py)
        runner = ctl.chunk_runner(plant, sc.feedback, batch=nb, log_every=log_every)
        n_chunk = n_total  # one C call per run
    else:
        loop, L = build_loop(twins, ctl, plant, sc.feedback, modes=(mode,))
        runner = ChunkRunner(loop, L, batch=nb, jit=jit, log_every=log_every)
        runner.fn(n_chunk)
    L = runner.L
    S = np.stack([L.pack(plant.x0(x0)) for x0 in sc.x0], axis=1)
    sp = np.repeat(_sp_for(sc.law, sc.target)[:, None], nb, axis=1)
    build = time.perf_counter() - t0
    logs = []
    t1 = time.perf_counter()
    done = 0
    with _progress(sc.duration, sc.name, progress) as bar:
        while done < n_total:
            n = min(n_chunk, n_total - done)
            S, log = runner.run(S, sp, n)
            logs.append(log.reshape(log.shape[0], nb, n // log_every))
            done += n
            bar.update(n * plant.dt)
    wall = time.perf_counter() - t1
    log = np.concatenate(logs, axis=2)  # (17, nb, n_total / log_every)
    x0s = np.array(sc.x0, float).T[:, :, None]  # prepend the start for the plots
    log = np.concatenate([np.concatenate([x0s, x0s, np.zeros((7, nb, 1))]), log], axis=2)
    t = np.arange(0, n_total + 1, log_every) * plant.dt
    runs, traces = [], []
    for j in range(nb):
        xf = S[L.sl["xp"], j][0:5]
        runs.append({"x0": [float(v) for v in sc.x0[j]], "final_state": [float(v) for v in xf],
                     "final_output_point": [float(v) for v in ctl.output_point(xf)]})
        traces.append({"t": t, "x": log[0:5, j, :].T, "tau": log[10:12, j, :].T})
    return Result(sc, runs, traces, wall, build)


def _cmd_sp(cmd: Command) -> np.ndarray:
    sp = np.zeros(7)
    if cmd.law == "lyapunov":
        sp[0] = LYAPUNOV
        sp[1:4] = cmd.q_d
    elif cmd.law == "ct":
        sp[0] = CT_MODE[cmd.point]
        sp[1:3] = cmd.p_d
        sp[3:5] = cmd.p_d_dot
    else:
        sp[0] = IDLE
    return sp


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


def run_ball(sc: Scenario, twins: Twins, controller_kind="float",
             progress: bool = True, plant_twins: Twins | None = None) -> Result:
    """Ball scenarios: motion loop batched between vision frames, behaviour per frame."""
    t0 = time.perf_counter()
    rb = twins.robot
    ctl = _controller(controller_kind, twins)
    plant = build_plant(plant_twins or twins, sc.plant)
    goal = make_goal(sc.goal_a, sc.goal_b, sc.arena)
    world = World(sc.arena, goal, sc.body, sc.ball_model)
    enc = Encoders(counts_per_rev=4 * 500 * rb.motor["N"])
    if hasattr(ctl, "chunk_runner"):  # SIL: the motion loop in C (pyruntime/sil.py)
        runner = ctl.chunk_runner(plant, sc.feedback, world,
                                  points=(sc.behaviour.approach_point, sc.behaviour.push_point))
    else:
        loop, L = build_loop(twins, ctl, plant, sc.feedback, enc, world)
        runner = ChunkRunner(loop, L, jit=False)  # chunk lengths vary: VM, no compile per n
    L = runner.L
    rng = np.random.default_rng(sc.seed)
    vis = sc.vision
    beh = TwoStage(sc.goal_a, sc.goal_b, sc.arena, sc.behaviour, sc.body, sc.ball_model.radius)
    dt = plant.dt
    n_total = int(round(sc.duration / dt))
    x0 = sc.x0[0]
    S = L.pack(plant.x0(x0), ball=list(sc.ball_position) + list(sc.ball_velocity))
    # history per tick (index k = state after k periods); tick 0 is the start
    logs = [np.concatenate([x0, x0, [0, 0], sc.ball_position, sc.ball_velocity, [0]])[:, None]]
    frame_period = 1.0 / vis.rate_hz
    filt = BallFilter()
    sp = _cmd_sp(Command("lyapunov", q_d=tuple(x0[0:3])))  # hold until the first frame
    frames = []  # (t_capture, bearing, rho) actually seen
    started = False
    k = 0
    j = 0
    t_goal = None
    wall_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    history = logs[0]
    hist_list = [history]
    with _progress(sc.duration, sc.name, progress) as bar:
        while k < n_total:
            kc = int(round(j * frame_period / dt))
            kd = max(int(round((j * frame_period + vis.latency) / dt)), k)
            if kd > k:
                n = min(kd, n_total) - k
                S, log = runner.run(S, sp, n)
                hist_list.append(log)
                k += n
                bar.update(n * dt)
                if t_goal is None and log[16, -1] > 0.5:
                    first = int(np.argmax(log[16] > 0.5))
                    t_goal = (k - n + first + 1) * dt
                if t_goal is not None and k * dt >= t_goal + sc.tail:
                    break
                if k >= n_total:
                    break
            # frame j delivered at tick k: measurement of the world at capture tick kc
            hist = np.concatenate(hist_list, axis=1) if len(hist_list) > 1 else hist_list[0]
            hist_list = [hist]
            cap = hist[:, kc]
            meas = vis.measure(cap[0:3], cap[12:14], rng)
            if meas is not None:
                frames.append((kc * dt, meas[0], meas[1]))
                filt.update(kc * dt, vis.to_world(cap[5:8], meas[0], meas[1]))
            j += 1
            if filt.p is None:
                continue
            xhat = S[L.sl["qhat"]].ravel().tolist() + S[L.sl["etahat"]].ravel().tolist() \
                if sc.feedback == "encoders" else S[L.sl["xp"]].ravel()[0:5].tolist()
            if not started:
                beh.start(k * dt)
                started = True
            ball_est, ball_vel = filt.at(k * dt)
            cmd = beh.update(k * dt, xhat, ctl.output_point(xhat, sc.behaviour.approach_point),
                             ctl.output_point(xhat, sc.behaviour.push_point), ball_est, ball_vel,
                             in_goal=bool(S[L.sl["in_goal"]][0] > 0.5))
            sp = _cmd_sp(cmd)
    wall = time.perf_counter() - t1
    hist = np.concatenate(hist_list, axis=1)
    t = np.arange(hist.shape[1]) * dt
    xf = S[L.sl["xp"]].ravel()[0:5]
    in_goal = bool(S[L.sl["in_goal"]][0] > 0.5)
    runs = [{"x0": [float(v) for v in x0], "final_state": [float(v) for v in xf],
             "final_output_point": [float(v) for v in ctl.output_point(xf)],
             "ball_in_goal": in_goal, "t_goal": (round(t_goal, 6) if t_goal is not None else None),
             "stages": beh.events,
             "final_ball": [float(v) for v in S[L.sl["ball"]].ravel()[0:2]]}]
    fr = np.array(frames) if frames else np.zeros((0, 3))
    traces = [{"t": t, "x": hist[0:5].T, "xhat": hist[5:10].T, "tau": hist[10:12].T,
               "ball": hist[12:14].T, "frames_t": fr[:, 0], "bearing": fr[:, 1],
               "rho": fr[:, 2], "distance": np.asarray(vis.mirror.distance(fr[:, 2])),
               "goal": (sc.goal_a, sc.goal_b), "arena": sc.arena, "stages": beh.events,
               "body": sc.body, "ball_radius": sc.ball_model.radius,
               "push_point": sc.behaviour.push_point}]
    return Result(sc, runs, traces, wall, wall_build)


def run_one(sc: Scenario, twins: Twins, controller="float", progress: bool = True,
            plant_twins: Twins | None = None) -> Result:
    """One controller (kind or object)."""
    if sc.kind == "ball":
        return run_ball(sc, twins, controller, progress, plant_twins=plant_twins)
    return run_fixed(sc, twins, controller, progress, plant_twins=plant_twins)


def run(sc: Scenario, twins: Twins, controller_kind: str = "float", progress: bool = True,
        plant_twins: Twins | None = None) -> Result:
    """``float``: the CasADi twins.  ``c``: the fixed-point C in closed loop (SIL), and
    the float run of the same scenario as its reference (pyruntime/sil.py).
    ``plant_twins`` (float only): a plant model other than the controllers' nominal one."""
    if plant_twins is not None and plant_twins is not twins:
        if controller_kind != "float":
            raise ScenarioError("a plant other than the nominal model needs controller float")
        return run_one(sc, twins, controller_kind, progress, plant_twins=plant_twins)
    if controller_kind == "c":
        from pyruntime.sil import run_with_reference
        return run_with_reference(sc, twins, progress, run_one)
    return run_one(sc, twins, controller_kind, progress)
