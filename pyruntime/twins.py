"""Load the generated CasADi twins of one robot (the only model pyruntime knows).

The twins are written by ``make derive`` into ``generated/<robot>/casadi/<name>.casadi``.
pyruntime never re-derives or re-types the model: everything it needs (wheel speeds for
the encoders and the motors, the mirrored output point for pushing) is built here from
the generated functions with CasADi's symbolic operations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from derive.robot import Robot

#: name -> (input sizes, output sizes): the part of derive's function list pyruntime uses.
REQUIRED = {
    "dynamics": ((5, 2), (5,)),
    "output_point": ((5,), (2,)),
    "lyapunov": ((5, 3, 3, 3), (2,)),
    "computed_torque": ((5, 2, 2, 2, 2, 2), (2,)),
    "odometry": ((3, 2), (3,)),
    "torque_to_current": ((2,), (2,)),
    "current_loop": ((2, 2, 2), (2, 2)),
}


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
    """The loaded twins plus functions composed from them (no model re-typed)."""

    robot: Robot
    folder: Path
    f: dict = field(default_factory=dict)

    def __getattr__(self, name):
        try:
            return self.__dict__["f"][name]
        except KeyError:
            raise AttributeError(name) from None

    # --- composed from the generated functions -------------------------------------
    def wheel_speeds(self) -> ca.Function:
        """omega(x) = [omega_R, omega_L] (eq. 12), from the generated odometry and dynamics.

        q_dot = dynamics(x, .)[0:3] is the kinematic part (eq. 9) and the Jacobian J of
        odometry(q, dtheta) at dtheta = 0 maps wheel-angle increments to pose increments,
        so q_dot = J omega, solved in the least-squares sense (exact when both agree).
        """
        x = ca.SX.sym("x", 5)
        dth = ca.SX.sym("dth", 2)
        qn = self.f["odometry"](x[0:3], dth)
        J = ca.substitute(ca.jacobian(qn, dth), dth, ca.SX.zeros(2))
        qdot = self.f["dynamics"](x, ca.SX.zeros(2))[0:3]
        omega = ca.solve(J.T @ J, J.T @ qdot)
        return ca.Function("wheel_speeds", [x], [ca.simplify(omega)], ["x"], ["omega"])

    def eta_from_wheels(self) -> ca.Function:
        """eta = W^-1 omega, W = d omega / d eta (constant, eq. 12), for encoder feedback."""
        x = ca.SX.sym("x", 5)
        W = ca.jacobian(self.wheel_speeds()(x), x[3:5])
        W = ca.Function("W", [x], [W])(ca.DM([0, 0, 0.3, 0, 0]))
        om = ca.SX.sym("omega", 2)
        return ca.Function("eta_from_wheels", [om], [ca.solve(ca.SX(W), om)],
                           ["omega"], ["eta"])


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


def _check_shapes(name: str, fn: ca.Function, path: Path) -> None:
    ins, outs = REQUIRED[name]
    got_in = tuple(fn.size1_in(i) * fn.size2_in(i) for i in range(fn.n_in()))
    got_out = tuple(fn.size1_out(i) * fn.size2_out(i) for i in range(fn.n_out()))
    if got_in != ins or got_out != outs:
        raise GeneratedMissingError(
            f"{path}: {name} has inputs {got_in} -> outputs {got_out}, expected {ins} -> "
            f"{outs}; re-run `make derive`")


def load_twins(robot: Robot, generated: str | Path | None = None) -> Twins:
    """Load every required twin; one-line GeneratedMissingError if any is missing."""
    folder = generated_dir(robot, generated) / "casadi"
    if not folder.is_dir():
        raise GeneratedMissingError(
            f"{folder} not found: run `make derive` (ROBOT={robot.path}) first")
    f = {}
    for name in REQUIRED:
        path = folder / f"{name}.casadi"
        if not path.is_file():
            raise GeneratedMissingError(f"{path} not found: run `make derive` first")
        try:
            fn = ca.Function.load(str(path))
        except RuntimeError as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else "unreadable"
            raise GeneratedMissingError(f"{path}: cannot load ({first}); re-run `make derive`") from None
        _check_shapes(name, fn, path)
        f[name] = fn
    return Twins(robot=robot, folder=folder, f=f)
