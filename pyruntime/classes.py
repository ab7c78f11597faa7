"""The other wheel classes: step and circle scenarios on the ideal-torque plant.

pyruntime's ball behaviour, encoders, motor plant and SIL are the (2,0) class's (the paper's
robot, and any wheel list of class (2,0) whose q is the pose alone: ``load_class_twins``
returns None for those, and the paper's runtime runs them).  Every other robot derived from
a wheel list (docs/robot-classes.md) runs here:

* state x = [q; eta], q = (x, y, phi, steering angles in wheel order, then kept castor
  angles), tau in wheel order, drive before steer: every size from contract.json;
* plant: the generated ``dynamics`` twin, torque held over each motion period, RK4
  (``plant.torque_step``), true-state feedback (the paper's simulations);
* laws: the generated ``lyapunov`` (eq. 14 generalised) and, where static input-output
  linearisation exists, ``computed_torque`` (eqs. 15-16 generalised) on the robot's output
  point or pose, gains from the robot file;
* scenarios: ``step-lyapunov``, ``step-ct``, ``circle-lyapunov``, ``circle-ct`` (the paper's
  figs. 5, 7, 8, 9 with each class's state and output), and scenario files with ``[target]``.

The summary JSON gains per run the output (or pose) error e = target - y (heading wrapped),
``final_tracking_error`` = |e(T)| and ``max_tracking_error`` = max_t |e(t)| (2-norm over the
output's components: m for a point, m, m, rad for a pose); the summary gives their largest
over the runs.  A run whose torques leave the finite numbers has reached the law's singular
set (named in derivation.md): it is kept up to there, marked ``singular_at_s``, its final
values null, and listed in ``runs_singular``.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np

from pyruntime.plant import torque_step
from pyruntime.scenarios import CIRCLE_STARTS, Result, Scenario, ScenarioError, _progress
from pyruntime.twins import GeneratedMissingError, check_robot, generated_dir, load_functions
from wmrio.contract import Contract, ContractError, load_contract

#: The scenarios of the other classes (the paper's step and circle figures).
CLASS_NAMES = ("step-lyapunov", "step-ct", "circle-lyapunov", "circle-ct")
#: The laws of this runtime: generated twin and its gains' table in the robot file.
LAW_TWIN = {"lyapunov": "lyapunov", "ct": "computed_torque"}


@dataclass
class ClassTwins:
    """The generated twins of a robot of another class, checked against contract.json."""

    robot: object
    gen_dir: Path
    contract: Contract
    f: dict
    n_q: int          # x, y, phi, steering angles, kept castor angles
    pose_output: bool  # computed torque on the pose (class (3,0)) rather than a point
    label: str = ""   # "class (dm, ds)" from the derivation report

    @property
    def n_x(self) -> int:
        return self.contract["dynamics"].input("x").size

    @property
    def n_tau(self) -> int:
        return self.contract["dynamics"].input("tau").size

    @property
    def n_y(self) -> int:
        """The computed-torque output's size (output_point p)."""
        return self.contract["output_point"].output("p").size

    @property
    def laws(self) -> tuple:
        """The laws that exist for this robot: lyapunov, and ct where it is derived."""
        return tuple(k for k, twin in LAW_TWIN.items() if twin in self.f)

    @property
    def name(self) -> str:
        return self.contract.robot


def _class_label(gen: Path) -> str:
    """'class (dm, ds)' from derivation.md's first section ('' if it is not there)."""
    try:
        text = (gen / "derivation.md").read_text(encoding="utf-8")
    except OSError:
        return ""
    dm = re.search(r"degree of mobility delta_m \| (\d+)", text)
    ds = re.search(r"degree of steerability delta_s \| (\d+)", text)
    return f"class ({dm.group(1)},{ds.group(1)})" if dm and ds else ""


def load_class_twins(robot, generated: str | Path | None = None) -> ClassTwins | None:
    """The twins of a robot of another class; None for the (2,0) class with q = the pose
    (scalar robot files and such wheel lists: the paper's runtime, pyruntime.twins).

    The class follows from the wheel list and the contract: q has the steering angles and
    kept castor angles of the file, eta the rest of x; with neither, delta_s = 0 and
    delta_m = dim eta."""
    wheels = getattr(robot, "wheels", None)
    if wheels is None:
        return None
    n_q = 3 + sum(w.type == "steerable" for w in wheels) + sum(bool(w.kept) for w in wheels)
    gen = generated_dir(robot, generated)
    try:
        contract = load_contract(gen)
        n_x = contract["dynamics"].input("x").size
    except ContractError as e:
        raise GeneratedMissingError(f"{e} (ROBOT={robot.path})") from None
    check_robot(contract, robot)
    if n_q == 3 and n_x - n_q == 2:   # (delta_m, delta_s) = (2, 0), q = (x, y, phi)
        return None
    f = load_functions(contract, gen / "casadi")
    for need in ("dynamics", "output_point", "lyapunov"):
        if need not in f:
            raise GeneratedMissingError(f"{contract.path}: no function {need!r}; re-run `make derive`")
    if n_x <= n_q:
        raise GeneratedMissingError(f"{contract.path}: dynamics x[{n_x}] leaves no reduced "
                                    f"velocities after q[{n_q}] of {robot.path}; re-run `make derive`")
    for law in LAW_TWIN.values():
        if law in f:
            for key in ("Kp", "Kd"):
                robot.check_gain_size(law, key, contract[law].input(key).size)
    return ClassTwins(robot, gen, contract, f, n_q, "pose" in getattr(robot, "output", {}),
                      _class_label(gen))


# ----------------------------------------------------------------------------- scenarios
def _start(T: ClassTwins, pose) -> list:
    """A start state at rest: the pose, steering and castor angles zero, eta zero."""
    return [float(v) for v in pose[0:3]] + [0.0] * (T.n_x - 3)


def _shown(p: Path) -> str:
    """A path as the user typed it: relative to the working folder when inside it."""
    try:
        return str(p.relative_to(Path.cwd()))
    except ValueError:
        return str(p)


def _refuse_law(T: ClassTwins, name: str, instead: str = "run step-lyapunov or circle-lyapunov") -> None:
    if "ct" not in T.laws:
        raise ScenarioError(
            f"{name}: computed torque does not exist for {T.name} ({T.label or 'its class'}: no "
            f"static input-output linearisation, see {_shown(T.gen_dir / 'derivation.md')}); "
            f"{instead}")


def named(name: str, T: ClassTwins) -> Scenario:
    """The step and circle scenarios for a robot of another class (starts at rest)."""
    pose_y = T.pose_output
    if name == "step-lyapunov":
        return Scenario(name, "step", 20.0, [_start(T, (0.5, 1.0, 0.5))], "lyapunov", (0.0, 0.0, 0.0))
    if name == "step-ct":
        _refuse_law(T, name)
        return Scenario(name, "step", 20.0, [_start(T, (0.0, 0.0, 0.0))], "ct",
                        (1.0, 1.0, 0.5) if pose_y else (1.0, 1.0))
    if name == "circle-lyapunov":
        return Scenario(name, "circle", 30.0, [_start(T, s) for s in CIRCLE_STARTS], "lyapunov",
                        (0.0, 0.0, 0.0))
    if name == "circle-ct":
        _refuse_law(T, name)
        return Scenario(name, "circle", 30.0, [_start(T, s) for s in CIRCLE_STARTS], "ct",
                        (0.0, 0.0, 0.0) if pose_y else (0.0, 0.0))
    raise ScenarioError(f"{name}: not a scenario for {T.name} ({T.label or 'not class (2,0)'}; "
                        f"the ball behaviour is the (2,0) class's): expected one of "
                        f"{', '.join(CLASS_NAMES)}")


def for_class(sc: Scenario, T: ClassTwins) -> Scenario:
    """A scenario-file scenario re-sized for the robot (one-line ScenarioError if it cannot
    run on it): ``[target]`` files only; the start state at rest from ``[start] pose``."""
    if sc.kind == "ball":
        raise ScenarioError(f"{sc.name}: a ball scenario ([ball], [goal]) needs the (2,0) class's "
                            f"behaviour; {T.name} is {T.label or 'another class'}: give a [target] "
                            f"file instead (docs/robot-classes.md)")
    if sc.law == "ct":
        _refuse_law(T, sc.name, 'give [target] pose = [x, y, phi] with law = "lyapunov"')
        if len(sc.target) != T.n_y:
            want = "pose = [x, y, phi]" if T.pose_output else "point = [x, y]"
            raise ScenarioError(f"{sc.name}: the computed-torque target has {len(sc.target)} "
                                f"elements; {T.name} controls a {T.n_y}-element output "
                                f"(contract.json): give [target] {want}")
    return replace(sc, x0=[_start(T, x0) for x0 in sc.x0])


def check_run(sc: Scenario, T: ClassTwins, controller: str = "float") -> None:
    """This runtime's scope: float laws, ideal-torque plant, true-state feedback."""
    if controller != "float":
        raise ScenarioError(f"--controller {controller}: no fixed-point C is generated for "
                            f"{T.name} ({T.label or 'another class'}); use --controller float")
    if sc.plant != "ideal":
        raise ScenarioError(f"{sc.name}: plant {sc.plant!r}: {T.name} runs on the ideal-torque "
                            f"plant only (the motor plant is the (2,0) class's)")
    if sc.feedback != "state":
        raise ScenarioError(f"{sc.name}: feedback {sc.feedback!r}: {T.name} has no encoder "
                            f"odometry in pyruntime; use feedback state")
    if sc.law not in T.laws:
        _refuse_law(T, sc.name)
    n_r = 3 if sc.law == "lyapunov" else T.n_y
    if len(sc.target) != n_r or any(len(x0) != T.n_x for x0 in sc.x0):
        raise ScenarioError(f"{sc.name}: needs start states x[{T.n_x}] and a {n_r}-element "
                            f"target for {T.name} (contract.json)")


# ----------------------------------------------------------------------------- the loop
def _unwrapped(ref, phi, k: int):
    """ref with element k moved to within pi of phi (the twins expect no 2 pi jump)."""
    return ca.vertcat(*[phi + ca.atan2(ca.sin(ref[i] - phi), ca.cos(ref[i] - phi)) if i == k
                        else ref[i] for i in range(ref.numel())])


def build_loop(T: ClassTwins, law: str) -> ca.Function:
    """One motion period ``loop(x, r) -> (x_next, tau)``: the law at x (target r held), then
    the ideal-torque plant over the period."""
    g = T.robot.gains[LAW_TWIN[law]]
    x = ca.SX.sym("x", T.n_x)
    if law == "lyapunov":
        r = ca.SX.sym("q_d", 3)
        tau = T.f["lyapunov"](x, _unwrapped(r, x[2], 2), g["Kp"], g["Kd"])
    else:
        r = ca.SX.sym("p_d", T.n_y)
        rr = _unwrapped(r, x[2], 2) if T.pose_output else r
        z = ca.DM.zeros(T.n_y)
        tau = T.f["computed_torque"](x, rr, z, z, g["Kp"], g["Kd"])
    dt = 1.0 / T.robot.rates["motion_hz"]
    xn = torque_step(T.f["dynamics"], dt)(x, tau)
    return ca.Function("loop", [x, r], [xn, tau], ["x", "r"], ["x_next", "tau"])


def output_of(T: ClassTwins, law: str) -> ca.Function:
    """The tracked output y(x): the pose for lyapunov, the generated output_point for ct."""
    x = ca.SX.sym("x", T.n_x)
    y = x[0:3] if law == "lyapunov" else T.f["output_point"](x)
    return ca.Function("y", [x], [y])


def tracking_error(T: ClassTwins, law: str, y: np.ndarray, target) -> np.ndarray:
    """e = target - y per sample (rows), the heading component wrapped into [-pi, pi)."""
    e = np.asarray(target, float)[None, :] - y
    if law == "lyapunov" or T.pose_output:
        e[:, 2] = (e[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return e


@dataclass
class ClassResult(Result):
    """A Result of another class: the summary adds the robot, its class and the errors."""

    class_info: dict = field(default_factory=dict)

    def summary(self) -> dict:
        out = super().summary()
        out.update(self.class_info)
        ok = [r for r in self.runs if "singular_at_s" not in r]
        out["final_tracking_error"] = max((r["final_tracking_error"] for r in ok), default=None)
        out["max_tracking_error"] = max((r["max_tracking_error"] for r in ok), default=None)
        out["runs_singular"] = [j for j, r in enumerate(self.runs) if "singular_at_s" in r]
        return out


def run(sc: Scenario, T: ClassTwins, controller: str = "float", progress: bool = True,
        chunk_s: float = 1.0, log_every: int = 10) -> ClassResult:
    """A step or circle scenario: all starts as one batch (CasADi mapaccum, map).

    Per run the traces hold ``t``, ``x`` (rows: samples every ``log_every`` periods, the
    start first), ``tau`` (the law at that x, held over the next period), ``y`` (the
    tracked output), ``e`` = target - y and ``err`` = |e|."""
    check_run(sc, T, controller)
    t0 = time.perf_counter()
    loop = build_loop(T, sc.law)
    dt = 1.0 / T.robot.rates["motion_hz"]
    n_total = int(round(sc.duration / dt))
    n_chunk = max(1, min(n_total, int(round(chunk_s / dt))))
    if n_total % n_chunk or n_chunk % log_every:
        raise ScenarioError(f"{sc.name}: duration {sc.duration:g} s is not a whole number of "
                            f"{n_chunk * dt:g} s chunks of {log_every} motion periods")
    nb = len(sc.x0)
    fns = {}

    def chunk(n):
        if n not in fns:
            acc = loop.mapaccum("acc", n)
            x0 = ca.MX.sym("x0", T.n_x)
            r = ca.MX.sym("r", loop.numel_in(1))
            X, U = acc(x0, ca.repmat(r, 1, n))
            keep = list(range(log_every - 1, n, log_every))     # x after those periods
            held = list(range(0, n, log_every))                  # tau at the logged x
            fn = ca.Function(f"chunk{n}", [x0, r], [X[:, -1], X[:, keep], U[:, held]])
            fns[n] = fn.map(nb) if nb > 1 else fn
        return fns[n]

    X = np.array(sc.x0, float).T                      # (n_x, nb)
    r = np.repeat(np.array(sc.target, float)[:, None], nb, axis=1)
    xs, us = [X[:, :, None]], []
    build = time.perf_counter() - t0
    t1 = time.perf_counter()
    done = 0
    with _progress(sc.duration, sc.name, progress) as bar:
        while done < n_total:
            n = min(n_chunk, n_total - done)
            Xe, Xl, Ul = (np.asarray(v) for v in chunk(n)(X, r))
            X = Xe.reshape(T.n_x, nb)
            xs.append(Xl.reshape(T.n_x, nb, -1))
            us.append(Ul.reshape(T.n_tau, nb, -1))
            done += n
            bar.update(n * dt)
    wall = time.perf_counter() - t1
    xlog = np.concatenate(xs, axis=2)                 # (n_x, nb, samples), the start first
    ulog = np.concatenate(us, axis=2)
    ulog = np.concatenate([ulog, ulog[:, :, -1:]], axis=2)  # tau[k]: the law at x[k]; last repeated
    t = np.arange(xlog.shape[2]) * log_every * dt
    yf = output_of(T, sc.law)
    runs, traces = [], []
    for j in range(nb):
        xj, uj = xlog[:, j, :].T, ulog[:, j, :].T
        bad = ~np.all(np.isfinite(xj), axis=1) | ~np.all(np.isfinite(uj), axis=1)
        k = int(np.argmax(bad)) if bad.any() else len(t)   # first sample past the singular set
        xj, uj, tj = xj[:k], uj[:k], t[:k]
        y = np.asarray(yf.map(k)(xj.T)).T.reshape(k, -1)
        e = tracking_error(T, sc.law, y, sc.target)
        en = np.linalg.norm(e, axis=1)
        run = {"x0": [float(v) for v in sc.x0[j]], "target": [float(v) for v in sc.target]}
        if bad.any():   # the law's torques left the finite numbers: its singular set
            run.update({"singular_at_s": round(float(t[k]), 6), "final_state": None,
                        "final_output": None, "final_error": None, "final_tracking_error": None,
                        "max_tracking_error": float(en.max()) if k else None})
        else:
            run.update({"final_state": [float(v) for v in xj[-1]],
                        "final_output": [float(v) for v in y[-1]],
                        "final_error": [float(v) for v in e[-1]],
                        "final_tracking_error": float(en[-1]), "max_tracking_error": float(en.max())})
        runs.append(run)
        traces.append({"t": tj, "x": xj, "tau": uj, "y": y, "e": e, "err": en})
    out = ("pose (x, y, phi)" if sc.law == "lyapunov" else
           T.contract["output_point"].doc.split(": ", 1)[-1])
    info = {"robot": T.name, "class": T.label, "law": LAW_TWIN[sc.law], "tracked": out,
            "state": T.contract["dynamics"].input("x").doc,
            "tau": T.contract["dynamics"].input("tau").doc}
    return ClassResult(sc, runs, traces, wall, build, class_info=info)
