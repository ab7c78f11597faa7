"""The simulated robot: generated rigid-body dynamics, wheel angles, and DC motors.

Plant state ``xp``:

* ``ideal`` (the paper's figures): [x, y, phi, eta1, eta2, theta_R, theta_L] (7); the
  commanded torques reach the wheels unchanged.
* ``motor`` (fig. 14): the same plus the armature currents [i_R, i_L] (9).  Per wheel
  ``L di/dt = V - R i - Ke N omega_wheel`` and ``tau = N Kt i`` ([motor] table).  The
  motion-rate torque command goes through the generated ``torque_to_current``; the
  generated ``current_loop`` (PI with anti-windup) runs at ``current_hz`` and its duty
  cycle times V_bus is the (averaged PWM) motor voltage, held over each current period.

Only the rigid body's ``dynamics`` and the wheel speeds come from the twins; the motor's
electrical equation is the simulator's own plant model (it is not part of eq. 13).
Integration uses CasADi's fixed-step ``rk`` integrator (simplified to an expression so the
whole step, and batches of it via ``mapaccum``/``map``, evaluate in CasADi's SX VM).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from pyruntime.twins import Twins

PLANTS = ("ideal", "motor")


class PlantError(ValueError):
    """A plant that cannot be built (one-line message)."""


@dataclass
class Plant:
    """One motion period of the plant: ``step(xp, tau_cmd, cs) -> (xp_next, cs_next)``.

    ``cs`` is the current loop's state (its integrators); unused, and passed through, in
    the ideal mode.  ``dt`` is the motion period.
    """

    kind: str
    n: int
    dt: float
    step: ca.Function

    def x0(self, x5) -> list:
        """Plant state for a rigid-body state (wheel angles and currents zero)."""
        return list(map(float, x5)) + [0.0] * (self.n - 5)


def _rk(name, x, p, ode, t, n_fe):
    """CasADi's fixed-step RK4 integrator over [0, t], as an SX expression function."""
    F = ca.integrator(name, "rk", {"x": x, "p": p, "ode": ode}, 0.0, t,
                      {"number_of_finite_elements": n_fe, "simplify": True})
    return F.expand()


def current_periods(twins: Twins) -> int:
    """current_hz / motion_hz, checked to be an integer >= 1."""
    rb = twins.robot
    ratio = rb.rates["current_hz"] / rb.rates["motion_hz"]
    n_sub = int(round(ratio))
    if n_sub < 1 or abs(ratio - n_sub) > 1e-9:
        raise PlantError(f"{rb.path}: rates.current_hz / rates.motion_hz must be an integer "
                         f">= 1, got {ratio:g}")
    return n_sub


def ideal_step(twins: Twins, n_fe: int = 1, omega_of: ca.Function | None = None) -> ca.Function:
    """One motion period of the ideal-torque plant: ``(xp[7], tau[2]) -> xp_next``.

    ``omega_of(x5)``: the wheel speeds, default ``twins.wheel_speeds()``."""
    dt = 1.0 / twins.robot.rates["motion_hz"]
    omega_of = omega_of or twins.wheel_speeds()
    xp = ca.SX.sym("xp", 7)
    tau = ca.SX.sym("tau", 2)
    ode = ca.vertcat(twins.dynamics(xp[0:5], tau), omega_of(xp[0:5]))
    F = _rk("F_ideal", xp, tau, ode, dt, n_fe)
    return ca.Function("ideal_step", [xp, tau], [F(x0=xp, p=tau)["xf"]], ["xp", "tau"], ["xp_next"])


def motor_substep(twins: Twins, n_fe: int = 1, omega_of: ca.Function | None = None) -> tuple:
    """One current period of the motor plant, ``F(x0=xp[9], p=V[2])["xf"]``, and its length.

    The voltage V (duty x V_bus) is held over the period (averaged PWM).  Shared by the
    float plant below and the SIL loop (pyruntime/sil.py), so both integrate the same ODE.
    ``omega_of(x5)``: the wheel speeds, default ``twins.wheel_speeds()``.
    """
    rb = twins.robot
    m = rb.motor
    h = 1.0 / rb.rates["motion_hz"] / current_periods(twins)
    omega_of = omega_of or twins.wheel_speeds()
    xp = ca.SX.sym("xp", 9)
    V = ca.SX.sym("V", 2)
    x5, i = xp[0:5], xp[7:9]
    omega = omega_of(x5)
    ode = ca.vertcat(twins.dynamics(x5, m["N"] * m["Kt"] * i), omega,
                     (V - m["R"] * i - m["Ke"] * m["N"] * omega) / m["L"])
    return _rk("F_motor", xp, V, ode, h, n_fe), h


def build_plant(twins: Twins, kind: str = "ideal", current_loop: ca.Function | None = None,
                torque_to_current: ca.Function | None = None, n_fe: int = 1) -> Plant:
    """Build the plant step at the robot's ``[rates]``.

    ``current_loop``/``torque_to_current`` default to the generated float twins; a SIL run
    can pass other implementations with the same signature.
    """
    if kind not in PLANTS:
        raise PlantError(f"unknown plant {kind!r} (expected one of {', '.join(PLANTS)})")
    rb = twins.robot
    dt = 1.0 / rb.rates["motion_hz"]
    if kind == "ideal":
        xp = ca.SX.sym("xp", 7)
        tau = ca.SX.sym("tau", 2)
        cs = ca.SX.sym("cs", 2)
        xn = ideal_step(twins, n_fe)(xp, tau)
        step = ca.Function("plant_ideal", [xp, tau, cs], [xn, cs],
                           ["xp", "tau_cmd", "cs"], ["xp_next", "cs_next"])
        return Plant(kind, 7, dt, step)

    m = rb.motor
    n_sub = current_periods(twins)
    cl = current_loop or twins.current_loop
    t2i = torque_to_current or twins.torque_to_current
    F, h = motor_substep(twins, n_fe)
    # one current period: sample i, PI -> duty -> voltage (ZOH), integrate
    s = ca.SX.sym("s", 11)  # [xp; cs]
    i_ref = ca.SX.sym("i_ref", 2)
    duty, cs_next = cl(i_ref, s[7:9], s[9:11])
    xn = F(x0=s[0:9], p=duty * m["V_bus"])["xf"]
    sub = ca.Function("current_period", [s, i_ref], [ca.vertcat(xn, cs_next)])
    subs = sub.mapaccum("current_periods", n_sub)
    xp_in = ca.SX.sym("xp", 9)
    tau = ca.SX.sym("tau", 2)
    cs = ca.SX.sym("cs", 2)
    iref = t2i(tau)
    out = subs(ca.vertcat(xp_in, cs), ca.repmat(iref, 1, n_sub))[:, -1]
    step = ca.Function("plant_motor", [xp_in, tau, cs], [out[0:9], out[9:11]],
                       ["xp", "tau_cmd", "cs"], ["xp_next", "cs_next"])
    return Plant(kind, 9, dt, step)
