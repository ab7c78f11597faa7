"""Monte-Carlo campaigns: ``python -m pyruntime sweep SPEC.toml [--scheduler ADDRESS]
[--workers N] [--out DIR] [--replay RUN --plot F]``.

The spec (TOML, a contract)::

    base = "ball"             # a scenario name or a scenario file
    runs = 1000
    seed = 1
    controller = "float"      # or "c"
    [vary]
    "robot.M" = {factor_uniform = [0.8, 1.2]}
    "ball.position" = {uniform = [[-2.0, -1.0], [2.0, 1.0]]}

Model mismatch as on a real robot: the drawn robot and motor parameters change the PLANT
only (the generated ``dynamics_param`` twin with the drawn theta, and the motor equation
with the drawn values); the controllers keep the nominal generated laws. Every run draws
its parameters and its scenario seed from ``(seed, run)`` alone, and runs are cut into
chunks of ``CHUNK`` runs whatever the worker count, so a campaign gives the same rows on
one worker, on N or on a cluster. Chunks are Dask tasks (``dask.distributed``); finished
chunks are kept in ``DIR/chunks/<spec hash>/`` and a resumed campaign does not redo them.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from derive.robot import RANGES, load_robot
from pyruntime import scenarios as S
from pyruntime.board import load_board
from pyruntime.controllers import FloatController
from pyruntime.twins import load_twins
from wmrio.render import write_bytes, write_text

CHUNK = 8                 # runs per Dask task: its few ms of overhead small against 8 runs of 0.1-1 s
MAX_RUNS = 1_000_000
SPEC_KEYS = ("base", "runs", "seed", "controller", "vary")
DISTS = ("factor_uniform", "factor_normal", "uniform", "normal", "choice")
RESAMPLE = 100            # draws outside a parameter's physical range are redrawn (truncation)


class SweepError(ValueError):
    """A spec or campaign that cannot run; the message is the one line the user sees."""


# ----------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class Param:
    """A parameter a campaign may vary: where it acts, its size, its physical range."""

    name: str
    where: str            # "theta" (plant rigid body), "motor" (plant motor), "scenario", "vision"
    key: str | int
    size: int
    lo: float
    hi: float
    unit: str


#: The plant's rigid-body parameters are the dynamics_param twin's theta, in its order
#: (generated/<robot>/contract.json: theta = [M, I0, Iw, c, d, r, l]); r and l are not
#: variable: the plant's wheel speeds (eq. 12) and the encoders use the nominal geometry.
THETA = ("M", "I0", "Iw", "c", "d", "r", "l")


def _robot_param(name: str, where: str, key) -> Param:
    """A robot-file parameter with the robot file's own plausibility range (derive.robot)."""
    lo, hi, unit, _ = RANGES[name]
    return Param(name, where, key, 1, lo, hi, unit)


def _scenario_param(name: str, where: str, key) -> Param:
    """A scenario-file parameter with the scenario file's own range (scenarios.SCHEMA)."""
    table, k = name.split(".")
    rule = S.SCHEMA[table][k]
    return Param(name, where, key, rule.n or 1, rule.lo, rule.hi, rule.unit)


PARAMS = {p.name: p for p in (
    *(_robot_param(f"robot.{k}", "theta", i) for i, k in enumerate(THETA[:5])),
    *(_robot_param(f"motor.{k}", "motor", k) for k in ("R", "L", "Kt", "Ke")),
    _scenario_param("ball.position", "scenario", "ball_position"),
    _scenario_param("ball.velocity", "scenario", "ball_velocity"),
    _scenario_param("start.pose", "scenario", "start_pose"),
    *(_scenario_param(f"vision.{k}", "vision", k)
      for k in ("latency", "bearing_noise_deg", "radius_noise_px")),
)}


@dataclass(frozen=True)
class Spec:
    """A validated campaign spec."""

    path: str
    base: str
    runs: int
    seed: int
    controller: str
    vary: tuple           # ((Param, dist, args), ...) in file order
    text_hash: str

    def chunks(self) -> int:
        return -(-self.runs // CHUNK)


def _num(where, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or \
            (isinstance(v, int) and not -2**63 <= v < 2**63) or not math.isfinite(v):
        raise SweepError(f"{where}: must be a finite number, got {v!r}")
    return float(v)


def _bound(where, p: Param, v):
    """One bound of an absolute distribution: a number (size 1) or a list of p.size."""
    if p.size == 1:
        return np.array([_num(where, v)])
    if not (isinstance(v, list) and len(v) == p.size):
        raise SweepError(f"{where}: must be a list of {p.size} numbers")
    return np.array([_num(where, e) for e in v])


def _dist(where: str, p: Param, d) -> tuple:
    if not (isinstance(d, dict) and len(d) == 1):
        raise SweepError(f"{where}: must be one of {{{', '.join(k + ' = ...' for k in DISTS)}}}")
    (kind, args), = d.items()
    if kind not in DISTS:
        raise SweepError(f"{where}: unknown distribution {kind!r} (expected one of {', '.join(DISTS)})")
    if kind == "choice":
        if not (isinstance(args, list) and args):
            raise SweepError(f"{where}.choice: must be a non-empty list")
        vals = [_bound(f"{where}.choice[{i}]", p, a) for i, a in enumerate(args)]
        for v in vals:
            _in_range(where, p, v)
        return kind, vals
    if not (isinstance(args, list) and len(args) == 2):
        raise SweepError(f"{where}.{kind}: must be a list of 2 entries")
    if kind.startswith("factor_"):
        if p.where in ("scenario",):
            raise SweepError(f"{where}.{kind}: a factor needs a nominal scalar; use uniform/normal")
        a, b = (_num(f"{where}.{kind}[{i}]", v) for i, v in enumerate(args))
        if kind == "factor_uniform" and not 0 <= a <= b <= 100:
            raise SweepError(f"{where}.factor_uniform: need 0 <= lo <= hi <= 100, got {args}")
        if kind == "factor_normal" and not (0 < a <= 100 and 0 <= b <= 10):
            raise SweepError(f"{where}.factor_normal: need mean in (0, 100] and sd in [0, 10], got {args}")
        return kind, (a, b)
    a, b = (_bound(f"{where}.{kind}[{i}]", p, v) for i, v in enumerate(args))
    if kind == "uniform":
        if np.any(a > b):
            raise SweepError(f"{where}.uniform: lo > hi")
        _in_range(where, p, a)
        _in_range(where, p, b)
    else:
        if np.any(b < 0):
            raise SweepError(f"{where}.normal: sd must be >= 0")
        _in_range(where, p, a)
    return kind, (a, b)


def _in_range(where, p: Param, v) -> None:
    v = np.atleast_1d(v)
    if np.any(v < p.lo) or np.any(v > p.hi):
        raise SweepError(f"{where}: {v.tolist()} outside [{p.lo:g}, {p.hi:g}] {p.unit}")


def parse_spec(data: dict, path: str = "<spec>", text: str = "") -> Spec:
    """Validate a spec document (keys: base, runs, seed, controller, [vary])."""
    for k in data:
        if k not in SPEC_KEYS:
            raise SweepError(f"{path}: unknown key {k!r} (expected one of {', '.join(SPEC_KEYS)})")
    for k in ("base", "runs", "seed"):
        if k not in data:
            raise SweepError(f"{path}: missing {k!r}")
    if not isinstance(data["base"], str) or not data["base"]:
        raise SweepError(f"{path}: base: must be a scenario name or a scenario file path")
    runs, seed = data["runs"], data["seed"]
    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
        raise SweepError(f"{path}: runs: must be an integer in [1, {MAX_RUNS}], got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise SweepError(f"{path}: seed: must be an integer in [0, 2^63), got {seed!r}")
    controller = data.get("controller", "float")
    if controller not in ("float", "c"):
        raise SweepError(f"{path}: controller: expected \"float\" or \"c\", got {controller!r}")
    vary = data.get("vary", {})
    if not isinstance(vary, dict):
        raise SweepError(f"{path}: [vary] must be a table")
    out = []
    for name, d in vary.items():
        if name not in PARAMS:
            raise SweepError(f"{path}: vary.\"{name}\": unknown parameter (expected one of "
                             f"{', '.join(PARAMS)})")
        p = PARAMS[name]
        if controller == "c" and p.where in ("theta", "motor"):
            raise SweepError(f"{path}: vary.\"{name}\": plant parameters need controller = "
                             "\"float\" (the SIL loop's plant is compiled with the nominal numbers)")
        out.append((p, *_dist(f"{path}: vary.\"{name}\"", p, d)))
    h = hashlib.sha256(text.encode() or json.dumps(data, sort_keys=True, default=str).encode())
    return Spec(path, data["base"], runs, seed, controller, tuple(out), h.hexdigest()[:16])


def load_spec(path) -> Spec:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except (OSError, UnicodeDecodeError) as e:
        raise SweepError(f"{p}: cannot read ({e.strerror or type(e).__name__})") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{p}: not valid TOML ({e})") from None
    return parse_spec(data, str(p), text)


# ----------------------------------------------------------------------------- draws
def draw(spec: Spec, run: int, nominal: dict) -> tuple[dict, int]:
    """The parameters of one run and its scenario seed, from (seed, run) alone."""
    rng = np.random.default_rng([spec.seed, run])
    vals = {}
    for p, kind, args in spec.vary:
        nom = np.atleast_1d(np.asarray(nominal[p.name], float))
        for _ in range(RESAMPLE):
            if kind == "factor_uniform":
                v = nom * rng.uniform(*args)
            elif kind == "factor_normal":
                v = nom * rng.normal(*args)
            elif kind == "uniform":
                v = rng.uniform(args[0], args[1])
            elif kind == "normal":
                v = rng.normal(args[0], args[1])
            else:
                v = args[int(rng.integers(len(args)))]
            if np.all(v >= p.lo) and np.all(v <= p.hi):
                break
        else:
            raise SweepError(f"{spec.path}: vary.\"{p.name}\": {RESAMPLE} draws in a row fell "
                             f"outside [{p.lo:g}, {p.hi:g}] {p.unit}")
        vals[p.name] = float(v[0]) if p.size == 1 else [float(e) for e in v]
    return vals, int(rng.integers(0, 2**31 - 1))


# ----------------------------------------------------------------------------- one run
@lru_cache(maxsize=4)
def _setup(robot_path: str, generated: str | None):
    """Robot, nominal twins (with the parametric plant twin) and the float controller,
    loaded once per worker process; the controller keeps its motion loops from run to run."""
    robot = load_robot(robot_path)
    twins = load_twins(robot, generated)
    if "dynamics_param" not in twins.f:
        raise SweepError(f"{twins.folder / 'dynamics_param.casadi'} not found: run `make derive` first")
    return robot, twins, _ReusingController(twins)


class _ReusingController(FloatController):
    """The float controller whose motion loops are built once per plant step and reused:
    a campaign's runs share one parametric plant (the drawn values are its initial
    constant states), so a worker builds, and compiles, each loop once."""

    def __init__(self, twins):
        super().__init__(twins)
        self._runners = {}

    def motion_runner(self, plant, feedback, board, world=None, **kw):
        key = (id(plant.step), plant.n, feedback, repr(world), repr(board), repr(sorted(kw.items())))
        hit = self._runners.get(key)
        if hit is None or hit[0] is not plant.step:
            hit = self._runners[key] = (plant.step, super().motion_runner(plant, feedback, board,
                                                                          world, **kw))
        return hit[1]


@lru_cache(maxsize=1)
def _board():
    """The board file (firmware/board.toml), read once per worker process."""
    return load_board()


def _base(spec: Spec, robot):
    if spec.base in S.NAMES:
        return S.named(spec.base, robot)
    base = Path(spec.base)
    if not base.is_absolute():
        base = Path(spec.path).resolve().parent / base
    if not base.is_file():
        raise SweepError(f"{spec.path}: base: {spec.base!r} is neither a scenario name "
                         f"({', '.join(S.NAMES)}) nor a file")
    return S.load_scenario_file(base, robot)


def nominal_values(robot, sc) -> dict:
    """The nominal value of every variable parameter (the factor distributions' base)."""
    nom = {f"robot.{k}": robot.robot[k] for k in THETA}
    nom.update({f"motor.{k}": robot.motor[k] for k in ("R", "L", "Kt", "Ke")})
    nom.update({"ball.position": list(sc.ball_position), "ball.velocity": list(sc.ball_velocity),
                "start.pose": list(sc.x0[0][0:3]), "vision.latency": sc.vision.latency,
                "vision.bearing_noise_deg": sc.vision.bearing_noise_deg,
                "vision.radius_noise_px": sc.vision.radius_noise_px})
    return nom


def apply(spec: Spec, robot, twins, sc, vals: dict, seed: int):
    """(scenario, plant twins) of one run: the drawn values in the plant and scenario only.

    Drawn plant values give twins with ``plant_theta`` and the drawn [motor] numbers: the
    parametric plant (one graph for every run, the values as its constant states)."""
    theta = [float(robot.robot[k]) for k in THETA]
    motor = dict(robot.motor)
    kw = {}
    vis = {}
    for name, v in vals.items():
        p = PARAMS[name]
        if p.where == "theta":
            theta[p.key] = v
        elif p.where == "motor":
            motor[p.key] = v
        elif p.where == "vision":
            vis[p.key] = v
        elif p.key == "start_pose":
            kw["x0"] = [list(v) + [0.0, 0.0]] * len(sc.x0)
        else:
            kw[p.key] = tuple(v)
    sc = replace(sc, seed=seed, vision=replace(sc.vision, **vis), **kw)
    W, H = sc.arena
    rb = sc.ball_model.radius
    if abs(sc.ball_position[0]) > W / 2 - rb or abs(sc.ball_position[1]) > H / 2 - rb:
        raise SweepError(f"drawn ball.position {list(sc.ball_position)} is outside the arena")
    if any(abs(x0[0]) > W / 2 or abs(x0[1]) > H / 2 for x0 in sc.x0):
        raise SweepError(f"drawn start.pose {sc.x0[0][0:3]} is outside the arena")
    if theta == [float(robot.robot[k]) for k in THETA] and motor == robot.motor:
        return sc, twins        # the nominal plant, bit for bit a plain simulation
    return sc, replace(twins, robot=replace(robot, motor=motor), plant_theta=tuple(theta))


def outcome(sc, res, robot) -> dict:
    """The row of one run: ball outcome or tracking errors, torque use, c-vs-float deviation."""
    run, tr = res.runs[0], res.traces[0]
    tau = np.asarray(tr["tau"], float)
    t = np.asarray(tr["t"], float)
    tau_max = float(robot.limits["tau_max"])
    sat = np.any(np.abs(tau) >= tau_max * (1 - 1e-9), axis=1)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    row = {"max_torque_Nm": float(np.abs(tau).max()) if tau.size else 0.0,
           "saturation_s": float(sat.sum() * dt)}
    if sc.kind == "ball":
        ball = np.asarray(tr["ball"], float)
        a, b = np.asarray(sc.goal_a), np.asarray(sc.goal_b)
        ab = b - a
        s = np.clip(((ball - a) @ ab) / (ab @ ab), 0.0, 1.0)
        closest = np.hypot(*(ball - (a + s[:, None] * ab)).T)
        row.update(ball_in_goal=bool(run["ball_in_goal"]), t_goal=run["t_goal"],
                   closest_ball_goal_m=float(closest.min()))
    else:
        x = np.asarray(tr["x"], float)
        if sc.law == "lyapunov":
            err = np.hypot(x[:, 0] - sc.target[0], x[:, 1] - sc.target[1])
        else:   # the caster pivot (output point) against p_d, section 3.2
            l3 = float(robot.robot["l3"])
            px, py = x[:, 0] + l3 * np.sin(x[:, 2]), x[:, 1] - l3 * np.cos(x[:, 2])
            err = np.hypot(px - sc.target[0], py - sc.target[1])
        row.update(final_error_m=float(err[-1]), max_error_m=float(err.max()))
    if "max_path_deviation_m" in run:
        row["max_path_deviation_m"] = run["max_path_deviation_m"]
    return row


def simulate(spec: Spec, run: int, robot_path: str, generated: str | None, keep=False):
    """Run `run` of the campaign: (row, Result if keep)."""
    import contextlib
    import io

    robot, twins, ctl = _setup(robot_path, generated)
    sc0 = _base(spec, robot)
    vals, seed = draw(spec, run, nominal_values(robot, sc0))
    row = {"run": run, **vals}
    try:
        sc, plant = apply(spec, robot, twins, sc0, vals, seed)
        if len(sc.x0) > 1:      # one run = one start (the circle's 8 starts would be 8 runs)
            sc = replace(sc, x0=[sc.x0[run % len(sc.x0)]])
        with contextlib.redirect_stderr(io.StringIO()):
            if spec.controller == "float":     # the worker's controller, loops reused
                S.check_state_size(sc, twins)
                res = S.run_one(sc, twins, ctl, progress=False, board=_board(),
                                plant_twins=plant)
            else:
                res = S.run(sc, twins, spec.controller, progress=False, plant_twins=plant)
        row.update(outcome(sc, res, robot), failed=False, error="")
    except Exception as e:   # a run that breaks is a result of the campaign, not a crash
        res = None
        row.update(failed=True, error=f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
    return row, (res if keep else None)


def run_chunk(spec: Spec, k: int, robot_path: str, generated: str | None) -> list[dict]:
    """Chunk k: runs [k CHUNK, (k + 1) CHUNK), one after another (the Dask task)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "WMR_SIL_THREADS"):
        os.environ[var] = "1"
    return [simulate(spec, r, robot_path, generated)[0]
            for r in range(k * CHUNK, min((k + 1) * CHUNK, spec.runs))]


def project_version() -> str:
    """What a worker must share with the client: the package version and the twins' contract."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        v = version("wmr-toolchain")
    except PackageNotFoundError:
        v = "unknown"
    c = Path(__file__).resolve().parents[1] / "generated" / "paper" / "contract.json"
    h = hashlib.sha256(c.read_bytes()).hexdigest()[:12] if c.is_file() else "none"
    src = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(Path(__file__).parent.glob("*.py"))))
    return f"{v}+{h}+{src.hexdigest()[:12]}"


# ----------------------------------------------------------------------------- campaign
def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate k/n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def success(row: dict, kind: str) -> bool:
    """Ball scenarios: ball in goal. Step/circle: final tracking error within 5 cm."""
    if row["failed"]:
        return False
    return bool(row["ball_in_goal"]) if kind == "ball" else row["final_error_m"] <= 0.05


def summarize(spec: Spec, rows: list[dict], kind: str) -> dict:
    ok = [success(r, kind) for r in rows]
    k, n = sum(ok), len(rows)
    out = {"spec": spec.path, "base": spec.base, "runs": n, "seed": spec.seed,
           "controller": spec.controller, "varied": [p.name for p, _, _ in spec.vary],
           "success": k, "success_rate": k / n if n else None,
           "success_rate_wilson95": list(wilson(k, n)), "failed_runs": sum(r["failed"] for r in rows),
           "success_means": "ball in goal" if kind == "ball" else "final tracking error <= 0.05 m"}
    if kind == "ball":
        tg = np.array([r["t_goal"] for r in rows if not r["failed"] and r["t_goal"] is not None])
        out["t_goal_quantiles_s"] = ({str(q): float(np.quantile(tg, q)) for q in (0.05, 0.25, 0.5, 0.75, 0.95)}
                                     if tg.size else None)
        key = lambda r: (success(r, kind), -(r.get("closest_ball_goal_m") or 0.0))  # noqa: E731
    else:
        key = lambda r: (success(r, kind), -(r.get("final_error_m") or 0.0))  # noqa: E731
    worst = sorted(rows, key=key)[:5]
    out["worst_runs"] = [{k_: v for k_, v in r.items()} for r in worst]
    out["replay"] = f"python -m pyruntime sweep {spec.path} --replay RUN --plot replay.png"
    return out


def plots(spec: Spec, rows: list[dict], kind: str) -> dict[str, bytes]:
    """success_rate_vs_<param>.png per varied element, and t_goal_histogram.png."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figs = {}
    ok = np.array([success(r, kind) for r in rows], float)
    for p, _, _ in spec.vary:
        for i in range(p.size):
            v = np.array([r[p.name] if p.size == 1 else r[p.name][i] for r in rows], float)
            label = p.name if p.size == 1 else f"{p.name}[{i}]"
            edges = np.unique(np.quantile(v, np.linspace(0, 1, 11)))
            fig, ax = plt.subplots(figsize=(6, 4))
            if len(edges) > 1:
                idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, len(edges) - 2)
                mids, rate, lo, hi = [], [], [], []
                for b in range(len(edges) - 1):
                    m = idx == b
                    if m.any():
                        kk, nn = int(ok[m].sum()), int(m.sum())
                        w = wilson(kk, nn)
                        mids.append(0.5 * (edges[b] + edges[b + 1]))
                        rate.append(kk / nn)
                        lo.append(kk / nn - w[0])
                        hi.append(w[1] - kk / nn)
                ax.errorbar(mids, rate, yerr=[lo, hi], fmt="o-", capsize=3)
            ax.set_ylim(-0.05, 1.05)
            ax.set_xlabel(f"{label} [{p.unit}]")
            ax.set_ylabel("success rate (95 % Wilson)")
            ax.set_title(f"{spec.base}: success vs {label} ({len(rows)} runs)")
            ax.grid(alpha=0.3)
            fig.tight_layout()
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=100)
            plt.close(fig)
            figs[f"success_rate_vs_{label.replace('[', '_').replace(']', '')}.png"] = buf.getvalue()
    if kind == "ball":
        tg = [r["t_goal"] for r in rows if not r["failed"] and r["t_goal"] is not None]
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.hist(tg, bins=30)
        ax.set_xlabel("t_goal [s]")
        ax.set_ylabel("runs")
        ax.set_title(f"{spec.base}: time to goal ({len(tg)} of {len(rows)} runs scored)")
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        plt.close(fig)
        figs["t_goal_histogram.png"] = buf.getvalue()
    return figs


def write_parquet(rows: list[dict], path: Path) -> None:
    """runs.parquet: one row per run (vector parameters as list columns), atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "run", k))
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


#: A campaign is refused up front (unless forced) when its runs promise more motion periods
#: than this: 10^4 ball runs, about a day of computing on one core at scenarios.PERIODS_PER_S.
CAMPAIGN_PERIODS = 1_000_000_000


def check_work(spec: Spec, robot, force: bool = False) -> None:
    """SweepError with the estimated cost if the campaign is over its work limit."""
    sc = _base(spec, robot)
    S.check_work(sc, robot, force)             # one run must be within the run limit
    w = S.work(replace(sc, x0=sc.x0[:1]), robot)["motion_periods"] * spec.runs
    if w > CAMPAIGN_PERIODS and not force:
        raise SweepError(f"{spec.path}: {spec.runs} runs of {sc.name} are {w:.3g} motion periods "
                         f"(about {w / S.PERIODS_PER_S / 3600:.3g} h of computing on one core), "
                         f"over the campaign limit of {CAMPAIGN_PERIODS:.3g}; pass --force to run it")


def campaign(spec: Spec, out: Path, robot_path: str, generated: str | None = None,
             scheduler: str | None = None, workers: int | None = None,
             progress: bool = True, force: bool = False) -> dict:
    """Run (or resume) the campaign on Dask; write runs.parquet, summary.json and plots."""
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm
    robot, _, _ = _setup(robot_path, generated)
    check_work(spec, robot, force)
    kind = _base(spec, robot).kind
    cdir = out / "chunks" / spec.text_hash
    try:        # the output folder must be writable before any run starts
        cdir.mkdir(parents=True, exist_ok=True)
        probe = cdir / ".write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise SweepError(f"{out}: cannot write ({e.strerror or type(e).__name__})") from None
    rows: dict[int, list] = {}
    for k in range(spec.chunks()):
        f = cdir / f"chunk-{k:06d}.json"
        if f.is_file():
            try:
                rows[k] = json.loads(f.read_text())
            except json.JSONDecodeError:
                f.unlink()          # a chunk file is written atomically; a bad one is redone
    todo = [k for k in range(spec.chunks()) if k not in rows]
    done_runs = sum(len(v) for v in rows.values())
    bar = tqdm(total=spec.runs, initial=done_runs, desc="runs", unit="run", disable=not progress)

    def tally():
        rs = [r for v in rows.values() for r in v]
        bar.set_postfix(ok=sum(success(r, kind) for r in rs), failed=sum(r["failed"] for r in rs))
    tally()
    if todo:
        env = {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                "WMR_SIL_THREADS")}
        cluster = None
        if scheduler:
            client = Client(scheduler)
            mine = project_version()
            theirs = client.run(project_version)
            bad = {w: v for w, v in theirs.items() if v != mine}
            if bad:
                client.close()
                w, v = next(iter(bad.items()))
                raise SweepError(f"worker {w} runs wmr-toolchain {v}, this client {mine}: start the "
                                 "workers with `dask worker ADDRESS` from this project's venv")
        else:
            n = workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, env=env, silence_logs=40)
            client = Client(cluster)
        try:
            futs = {client.submit(run_chunk, spec, k, robot_path, generated, pure=False): k for k in todo}
            for fut in as_completed(futs):
                k = futs[fut]
                rows[k] = fut.result()
                write_text(cdir / f"chunk-{k:06d}.json", json.dumps(rows[k]) + "\n")
                bar.update(len(rows[k]))
                tally()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    bar.close()
    all_rows = [r for k in sorted(rows) for r in rows[k]]
    write_parquet(all_rows, out / "runs.parquet")
    summary = summarize(spec, all_rows, kind)
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    for name, data in plots(spec, all_rows, kind).items():
        write_bytes(out / name, data)
    return summary


def replay(spec: Spec, run: int, robot_path: str, generated: str | None = None):
    """Re-run one run of the campaign with its drawn parameters: (row, Result)."""
    if not 0 <= run < spec.runs:
        raise SweepError(f"--replay {run}: the campaign has runs 0..{spec.runs - 1}")
    row, res = simulate(spec, run, robot_path, generated, keep=True)
    if res is None:
        raise SweepError(f"run {run} failed: {row['error']}")
    return row, res
