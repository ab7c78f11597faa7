"""The float controller: the generated laws as CasADi twins, behind ``interfaces.Controller``.

A controller turns (state estimate, set-point) into wheel torques at the motion rate:

* ``lyapunov(x, q_d)``: eq. 14 (generated twin ``lyapunov``), q_d = [x_d, y_d, phi_d];
* ``computed_torque(x, p_d, p_d_dot, p_d_ddot, point)``: eq. 15-16 (twin
  ``computed_torque``) driving the output point ``point`` to p_d, where point is
  ``"caster"`` (the paper's choice, the caster pivot l3 behind the axle) or ``"front"``
  (l3 ahead of the axle, obtained by mirroring the robot; see twins.mirror_state).

``FloatController`` evaluates the CasADi twins; its motion loop is the CasADi loop of
``sim.build_loop`` (``symbolic_*`` give the laws as CasADi expressions for it).  The SIL
``CController`` (pyruntime/sil/controller.py) implements the same interface.
"""

from __future__ import annotations


import casadi as ca
import numpy as np

from pyruntime.interfaces import POINTS, Controller, MotionRunner
from pyruntime.sensors import Encoders
from pyruntime.sim import ChunkRunner, build_loop
from pyruntime.twins import Twins, mirror_state, unmirror_tau
from pyruntime.world import wrap


class ControllerError(ValueError):
    """A controller that cannot be built for this robot (one-line message)."""


def check_mirror_symmetry(twins: Twins, n: int = 20, seed: int = 0) -> float:
    """Max |mirror(f(x, tau)) - f(mirror(x), tau')| over random samples (0 if symmetric).

    The front output point is only valid when the generated dynamics are symmetric under
    driving backwards (the paper's d = 0); this checks the twin itself, not a formula.
    """
    rng = np.random.default_rng(seed)
    n_x, n_tau = twins.contract["dynamics"].sizes[0]
    x = ca.SX.sym("x", n_x)
    tau = ca.SX.sym("tau", n_tau)
    f = twins.dynamics
    xm = mirror_state(x)
    taum = ca.vertcat(-tau[1], -tau[0])
    xd = f(x, tau)
    xdm = f(xm, taum)
    mirrored = ca.vertcat(xd[0], xd[1], xd[2], -xd[3], xd[4])
    g = ca.Function("g", [x, tau], [xdm - mirrored])
    err = 0.0
    for _ in range(n):
        xv = rng.uniform(-2, 2, n_x)
        tv = rng.uniform(-3, 3, n_tau)
        err = max(err, float(np.max(np.abs(np.array(g(xv, tv))))))
    return err


class FloatController(Controller):
    """The generated float laws (CasADi twins), gains from the robot file."""

    name = "float"

    def __init__(self, twins: Twins):
        self.twins = twins
        g = twins.robot.gains
        self.Kp_l = np.array(g["lyapunov"]["Kp"])
        self.Kd_l = np.array(g["lyapunov"]["Kd"])
        self.Kp_c = np.array(g["computed_torque"]["Kp"])
        self.Kd_c = np.array(g["computed_torque"]["Kd"])
        ly, ct_spec = twins.contract["lyapunov"], twins.contract["computed_torque"]
        x = ca.SX.sym("x", ly.input("x").size)
        pd, pdd, pddd = (ca.SX.sym(n, ct_spec.input(n).size) for n in ("p_d", "p_d_dot", "p_d_ddot"))
        qd = ca.SX.sym("q_d", ly.input("q_d").size)
        self._lyap = ca.Function("lyap", [x, qd], [twins.lyapunov(x, qd, self.Kp_l, self.Kd_l)])
        ct = twins.computed_torque
        self._ct = {
            "caster": ca.Function("ct_caster", [x, pd, pdd, pddd],
                                  [ct(x, pd, pdd, pddd, self.Kp_c, self.Kd_c)]),
            "front": ca.Function("ct_front", [x, pd, pdd, pddd],
                                 [unmirror_tau(ct(mirror_state(x), pd, pdd, pddd,
                                                  self.Kp_c, self.Kd_c))]),
        }
        self._point = {
            "caster": ca.Function("p_caster", [x], [twins.output_point(x)]),
            "front": ca.Function("p_front", [x], [twins.output_point(mirror_state(x))]),
        }
        self._front_checked = False

    def _check_point(self, point: str) -> None:
        if point not in POINTS:
            raise ControllerError(f"unknown output point {point!r} (expected one of {', '.join(POINTS)})")
        if point == "front" and not self._front_checked:
            err = check_mirror_symmetry(self.twins)
            if err > 1e-9:
                raise ControllerError(
                    f"output point 'front' needs dynamics symmetric front/back (d = 0); "
                    f"the generated dynamics differ by {err:.3g} under mirroring")
            self._front_checked = True

    # --- the interface --------------------------------------------------------------
    def check_points(self, points) -> None:
        for p in points:
            self._check_point(p)

    def motion_runner(self, plant, feedback: str, board, world=None, batch: int = 1,
                      log_every: int = 1, modes: tuple | None = None,
                      varying_chunks: bool = False) -> MotionRunner:
        """The CasADi loop (sim.build_loop), batched, compiled by gcc where available
        (chunks of varying length: a few compiled blocks, sim.ChunkRunner)."""
        enc = Encoders(counts_per_rev=board.counts_per_wheel_rev(self.twins.robot.motor["N"]))
        loop, L = build_loop(self.twins, self, plant, feedback, enc, world, modes)
        return ChunkRunner(loop, L, self.twins.layouts, batch=batch, log_every=log_every,
                           varying=varying_chunks)

    def lyapunov(self, x, q_d) -> np.ndarray:
        """eq. 14; phi_d is unwrapped to within pi of phi here (the twin expects that)."""
        q_d = np.array(q_d, dtype=float)
        q_d[2] = x[2] + wrap(q_d[2] - x[2])
        return np.asarray(self._lyap(x, q_d)).ravel()

    def computed_torque(self, x, p_d, p_d_dot=(0.0, 0.0), p_d_ddot=(0.0, 0.0),
                        point: str = "caster") -> np.ndarray:
        """eq. 15-16 for the chosen output point."""
        self._check_point(point)
        return np.asarray(self._ct[point](x, p_d, p_d_dot, p_d_ddot)).ravel()

    def output_point(self, x, point: str = "caster") -> np.ndarray:
        """The controlled point: caster pivot (generated output_point) or its mirror."""
        self._check_point(point)
        return np.asarray(self._point[point](x)).ravel()

    # --- optional symbolic fast path (batch runner) ----------------------------------
    def symbolic_lyapunov(self, x, q_d):
        return self._lyap(x, q_d)

    def symbolic_computed_torque(self, x, p_d, p_d_dot, p_d_ddot, point: str = "caster"):
        self._check_point(point)
        return self._ct[point](x, p_d, p_d_dot, p_d_ddot)

    def symbolic_output_point(self, x, point: str = "caster"):
        self._check_point(point)
        return self._point[point](x)
