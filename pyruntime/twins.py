"""Load the generated CasADi twins of one robot (the only model pyruntime knows).

``make derive`` writes ``generated/<robot>/contract.json`` (every generated function: name,
argument shapes, rate, and the constant matrix of the linear ones) and the twins
``generated/<robot>/casadi/<name>.casadi``. The contract is read through
``wmrio.contract`` only; every twin is checked against it (shapes, and for the linear
ones, eq. 12's ``wheel_speeds`` and ``eta_from_wheels``, the matrix). pyruntime never
re-derives or re-types the model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from derive.robot import GAIN_LAWS, Robot
from pyruntime.layout import Layouts, layouts
from wmrio.contract import Contract, ContractError, load_contract


class GeneratedMissingError(FileNotFoundError):
    """The generated twins are missing or do not match; the message is one line."""


def project_root(robot: Robot) -> Path:
    """The checkout a robot file lives in: robots/<r>.toml -> its parent's parent."""
    return Path(robot.path).resolve().parent.parent


def generated_dir(robot: Robot, generated: str | Path | None = None) -> Path:
    """``generated/<robot.name>`` (or ``<generated>/<robot.name>`` when given)."""
    base = Path(generated) if generated is not None else project_root(robot) / "generated"
    return base / robot.name


@dataclass
class Twins:
    """The loaded twins, by function name, with the contract they were checked against."""

    robot: Robot
    folder: Path
    contract: Contract
    layouts: Layouts
    f: dict = field(default_factory=dict)
    #: campaigns: the plant's rigid-body parameters (dynamics_param's theta); None: nominal
    plant_theta: tuple | None = None
    #: built objects shared by every copy (dataclasses.replace) of these twins
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __getattr__(self, name):
        try:
            return self.__dict__["f"][name]
        except KeyError:
            raise AttributeError(name) from None

    @property
    def gen_dir(self) -> Path:
        """``generated/<robot>``."""
        return self.folder.parent

    def matrix(self, name: str) -> np.ndarray:
        """The constant matrix of a linear generated function (contract.json ``matrix``)."""
        m = self.contract[name].matrix
        if m is None:
            raise GeneratedMissingError(f"{self.contract.path}: {name} has no matrix; re-run `make derive`")
        return np.array(m, float)


def mirror_state(x):
    """The same robot seen driving backwards: (x, y, phi + pi, -eta1, eta2).

    For a robot symmetric front/back in its dynamics (d = 0, equal wheels) this is
    again a solution of the generated dynamics, with the wheels swapped and negated
    (tau'_R = -tau_L, tau'_L = -tau_R).  The mirrored robot's caster pivot is the point
    l3 AHEAD of the real axle, so the generated computed_torque applied to the mirrored
    state is the paper's law for a front output point: no law re-typed.
    """
    return ca.vertcat(x[0], x[1], x[2] + ca.pi, -x[3], x[4])


def unmirror_tau(tau_m):
    """Torques of the mirrored robot -> real wheel torques (swap and negate)."""
    return ca.vertcat(-tau_m[1], -tau_m[0])


def _sizes(fn: ca.Function) -> tuple:
    return (tuple(fn.size1_in(i) * fn.size2_in(i) for i in range(fn.n_in())),
            tuple(fn.size1_out(i) * fn.size2_out(i) for i in range(fn.n_out())))


def _check_matrix(name: str, fn: ca.Function, M: np.ndarray, path: Path, n: int = 20) -> None:
    """A linear twin equals its contract matrix (at random points, to rounding)."""
    n_in = fn.size1_in(0) * fn.size2_in(0)
    if M.shape != (fn.size1_out(0) * fn.size2_out(0), n_in):
        raise GeneratedMissingError(f"{path}: contract matrix of {name} is {M.shape[0]} x "
                                    f"{M.shape[1]}, the twin maps {n_in} inputs; re-run `make derive`")
    rng = np.random.default_rng(0)
    for _ in range(n):
        v = rng.uniform(-3, 3, n_in)
        got = np.asarray(fn(v)).ravel()
        if np.max(np.abs(got - M @ v)) > 1e-12 * (1 + np.abs(M).sum() * 3):
            raise GeneratedMissingError(f"{path}: {name} differs from its matrix in contract.json; "
                                        f"re-run `make derive`")


def load_twins(robot: Robot, generated: str | Path | None = None) -> Twins:
    """Load every twin of the contract, checked against it; one-line error otherwise.

    The robot file's gains are checked against the laws' Kp/Kd sizes here too
    (``RobotFileError``, the robot file's own error)."""
    gen = generated_dir(robot, generated)
    folder = gen / "casadi"
    if not folder.is_dir():
        raise GeneratedMissingError(
            f"{folder} not found: run `make derive` (ROBOT={robot.path}) first")
    try:
        contract = load_contract(gen)
        lay = layouts(contract)
    except ContractError as e:
        raise GeneratedMissingError(str(e)) from None
    check_robot(contract, robot)
    for law in GAIN_LAWS:
        for key in ("Kp", "Kd"):
            try:
                n = contract[law].input(key).size
            except ContractError as e:
                raise GeneratedMissingError(str(e)) from None
            robot.check_gain_size(law, key, n)
    return Twins(robot=robot, folder=folder, contract=contract, layouts=lay,
                 f=load_functions(contract, folder))


def check_robot(contract, robot) -> None:
    """contract.json was written for this robot file; one-line error otherwise."""
    if contract.robot != robot.name:
        raise GeneratedMissingError(f"{contract.path}: written for robot {contract.robot!r}, not "
                                    f"{robot.name!r}; re-run `make derive ROBOT={robot.path}`")


def load_functions(contract, folder: Path) -> dict:
    """Every function of the contract from folder/<name>.casadi, its sizes (and constant
    matrix, where the contract gives one) checked against contract.json; one-line error."""
    f = {}
    for name, spec in contract.functions.items():
        path = folder / f"{name}.casadi"
        if not path.is_file():
            raise GeneratedMissingError(f"{path} not found: run `make derive` first")
        try:
            fn = ca.Function.load(str(path))
        except RuntimeError as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else "unreadable"
            raise GeneratedMissingError(f"{path}: cannot load ({first}); re-run `make derive`") from None
        got, want = _sizes(fn), spec.sizes
        if got != want:
            raise GeneratedMissingError(
                f"{path}: {name} has inputs {got[0]} -> outputs {got[1]}, contract.json says "
                f"{want[0]} -> {want[1]}; re-run `make derive`")
        if spec.matrix is not None:
            _check_matrix(name, fn, np.array(spec.matrix, float), path)
        f[name] = fn
    return f
