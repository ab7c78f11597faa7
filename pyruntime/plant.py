"""The simulated robot: generated rigid-body dynamics, wheel angles, and DC motors.

Plant state ``xp``:

* ``ideal`` (the paper's figures): [x, y, phi, eta1, eta2, theta_R, theta_L] (7); the
  commanded torques reach the wheels unchanged.
* ``motor`` (fig. 14): the same plus the armature currents [i_R, i_L] (9).  Per wheel
  ``L di/dt = V - R i - Ke N omega_wheel`` and ``tau = N Kt i`` ([motor] table).  The
  motion-rate torque command goes through the generated ``torque_to_current``; the
  generated ``current_loop`` (PI with anti-windup) runs at ``current_hz`` and its duty
  cycle times V_bus is the (averaged PWM) motor voltage, held over each current period.
* ``torque_step``: the ideal-torque plant of the other wheel classes (pyruntime/classes.py),
  on the state x = [q; eta] of their ``dynamics`` twin alone (no wheel angles).

Only the rigid body's ``dynamics`` and the wheel speeds come from the twins; the motor's
electrical equation is the simulator's own plant model (it is not part of eq. 13).
Integration uses CasADi's fixed-step ``rk`` integrator (simplified to an expression so the
whole step, and batches of it via ``mapaccum``/``map``, evaluate in CasADi's SX VM).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca

from pyruntime.twins import Twins

PLANTS = ("ideal", "motor")
#: The motor-equation parameters a parametric plant carries after dynamics_param's theta.
MOTOR_PARAMS = ("R", "L", "Kt", "Ke")


class PlantError(ValueError):
    """A plant that cannot be built (one-line message)."""


@dataclass
class Plant:
    """One motion period: ``step(xp, tau_cmd, cs) -> (xp_next, cs_next, i_ref, i_lo, i_hi)``.

    ``cs`` is the current loop's state (its integrators); unused, and passed through, in
    the ideal mode.  ``i_ref`` is torque_to_current's output and ``i_lo``/``i_hi`` the
    smallest/largest current the loop measured over the period (zero for the ideal
    plant).  ``dt`` is the motion period.
    """

    kind: str
    n: int
    dt: float
    step: ca.Function
    p0: tuple = ()        # parametric plant: its parameters, the last len(p0) plant states

    def x0(self, x5) -> list:
        """Plant state for a rigid-body state (wheel angles and currents zero; then p0)."""
        x5 = list(map(float, x5))
        return x5 + [0.0] * (self.n - len(x5) - len(self.p0)) + [float(v) for v in self.p0]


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


def n_params(twins: Twins, kind: str) -> int:
    """How many parameters a parametric plant carries: dynamics_param's theta (+ motor)."""
    n = twins.contract["dynamics_param"].input("theta").size
    return n + (len(MOTOR_PARAMS) if kind == "motor" else 0)


def ideal_step(twins: Twins, n_fe: int = 1, omega_of: ca.Function | None = None,
               parametric: bool = False) -> ca.Function:
    """One motion period of the ideal-torque plant: ``(xp[7], tau[2]) -> xp_next``.

    ``omega_of(x)``: the wheel speeds, default the generated ``wheel_speeds`` (eq. 12).
    ``parametric``: xp carries theta after the 7 states, constant (zero derivative), and
    the rigid body is the generated ``dynamics_param(x, tau, theta)``."""
    lay = twins.layouts
    dt = 1.0 / twins.robot.rates["motion_hz"]
    omega_of = omega_of or twins.wheel_speeds
    n = lay.plant_size("ideal")
    n_p = n_params(twins, "ideal") if parametric else 0
    xp = ca.SX.sym("xp", n + n_p)
    tau = ca.SX.sym("tau", twins.contract["dynamics"].input("tau").size)
    x5 = xp[0:lay.n_x]
    xdot = twins.dynamics_param(x5, tau, xp[n:n + n_p]) if parametric else twins.dynamics(x5, tau)
    ode = ca.vertcat(xdot, omega_of(x5), ca.DM.zeros(n_p))
    F = _rk("F_ideal", xp, tau, ode, dt, n_fe)
    return ca.Function("ideal_step", [xp, tau], [F(x0=xp, p=tau)["xf"]], ["xp", "tau"], ["xp_next"])


def torque_step(dynamics: ca.Function, dt: float, n_fe: int = 1) -> ca.Function:
    """One motion period of the ideal-torque plant of any wheel class: ``(x, tau) -> x_next``.

    x = [q; eta] and tau of the sizes of the generated ``dynamics`` twin (contract.json); the
    torque is held over the period and eqs. 9, 13 (generalised) are integrated by RK4."""
    x = ca.SX.sym("x", dynamics.size1_in(0) * dynamics.size2_in(0))
    tau = ca.SX.sym("tau", dynamics.size1_in(1) * dynamics.size2_in(1))
    F = _rk("F_torque", x, tau, dynamics(x, tau), dt, n_fe)
    return ca.Function("torque_step", [x, tau], [F(x0=x, p=tau)["xf"]], ["x", "tau"], ["x_next"])


def motor_substep(twins: Twins, n_fe: int = 1, omega_of: ca.Function | None = None,
                  parametric: bool = False) -> tuple:
    """One current period of the motor plant, ``F(x0=xp[9], p=V[2])["xf"]``, and its length.

    The voltage V (duty x V_bus) is held over the period (averaged PWM).  Shared by the
    float plant below and the SIL loop (pyruntime/sil.py), so both integrate the same ODE.
    ``omega_of(x)``: the wheel speeds, default the generated ``wheel_speeds`` (eq. 12).
    ``parametric``: xp carries [theta; R, L, Kt, Ke] after the 9 states, constant (zero
    derivative); the rigid body is ``dynamics_param`` and the motor equation uses them.
    """
    rb = twins.robot
    lay = twins.layouts
    m = dict(rb.motor)
    h = 1.0 / rb.rates["motion_hz"] / current_periods(twins)
    omega_of = omega_of or twins.wheel_speeds
    n = lay.plant_size("motor")
    n_p = n_params(twins, "motor") if parametric else 0
    xp = ca.SX.sym("xp", n + n_p)
    V = ca.SX.sym("V", lay.n_i)
    i0 = lay.n_x + lay.n_wheels
    x5, i = xp[0:lay.n_x], xp[i0:i0 + lay.n_i]
    omega = omega_of(x5)
    if parametric:
        n_th = n_p - len(MOTOR_PARAMS)
        m.update({k: xp[n + n_th + j] for j, k in enumerate(MOTOR_PARAMS)})
        xdot = twins.dynamics_param(x5, m["N"] * m["Kt"] * i, xp[n:n + n_th])
    else:
        xdot = twins.dynamics(x5, m["N"] * m["Kt"] * i)
    ode = ca.vertcat(xdot, omega, (V - m["R"] * i - m["Ke"] * m["N"] * omega) / m["L"],
                     ca.DM.zeros(n_p))
    return _rk("F_motor", xp, V, ode, h, n_fe), h


def plant_params(twins: Twins, kind: str) -> tuple | None:
    """The parameters a parametric plant carries, or None for the nominal plant: the
    twins' ``plant_theta`` (dynamics_param's theta; campaigns) and, for the motor plant,
    the robot's [motor] R, L, Kt, Ke."""
    if twins.plant_theta is None:
        return None
    p = tuple(float(v) for v in twins.plant_theta)
    return p + (tuple(float(twins.robot.motor[k]) for k in MOTOR_PARAMS) if kind == "motor" else ())


def build_plant(twins: Twins, kind: str = "ideal", current_loop: ca.Function | None = None,
                torque_to_current: ca.Function | None = None, n_fe: int = 1) -> Plant:
    """Build the plant step at the robot's ``[rates]``.

    ``current_loop``/``torque_to_current`` default to the generated float twins; a SIL run
    can pass other implementations with the same signature.  Twins with ``plant_theta``
    give the parametric plant (parameters as constant states, ``Plant.p0``): its step is
    built once per twins and reused for any parameter values.
    """
    if kind not in PLANTS:
        raise PlantError(f"unknown plant {kind!r} (expected one of {', '.join(PLANTS)})")
    p0 = plant_params(twins, kind)
    if current_loop is not None or torque_to_current is not None:
        return _build_plant(twins, kind, current_loop, torque_to_current, n_fe, False)
    rb = twins.robot
    # what the step's graph depends on: the twins, the rates, and the motor numbers baked
    # in (all of them for the nominal plant; N and V_bus for the parametric one)
    baked = ("N", "V_bus") if p0 is not None else tuple(sorted(rb.motor))
    key = ("plant", kind, n_fe, p0 is not None, tuple(sorted(rb.rates.items())),
           tuple((k, rb.motor[k]) for k in baked))
    hit = twins.cache.get(key)
    if hit is None or hit[0] is not twins.f:
        hit = twins.cache[key] = (twins.f, _build_plant(twins, kind, None, None, n_fe, p0 is not None))
    return hit[1] if p0 is None else replace(hit[1], p0=p0)


def _build_plant(twins: Twins, kind: str, current_loop, torque_to_current, n_fe: int,
                 parametric: bool) -> Plant:
    rb = twins.robot
    lay = twins.layouts
    dt = 1.0 / rb.rates["motion_hz"]
    n_tau = twins.contract["dynamics"].input("tau").size
    tau = ca.SX.sym("tau", n_tau)
    cs = ca.SX.sym("cs", lay.n_cs)
    n_p = n_params(twins, kind) if parametric else 0
    p0 = (0.0,) * n_p
    if kind == "ideal":
        n = lay.plant_size("ideal") + n_p
        xp = ca.SX.sym("xp", n)
        xn = ideal_step(twins, n_fe, parametric=parametric)(xp, tau)
        zero = ca.DM.zeros(lay.n_i)
        step = ca.Function("plant_ideal", [xp, tau, cs], [xn, cs, zero, zero, zero],
                           ["xp", "tau_cmd", "cs"], ["xp_next", "cs_next", "i_ref", "i_lo", "i_hi"])
        return Plant(kind, n, dt, step, p0)

    m = rb.motor
    n_sub = current_periods(twins)
    cl = current_loop or twins.current_loop
    t2i = torque_to_current or twins.torque_to_current
    F, h = motor_substep(twins, n_fe, parametric=parametric)
    n = lay.plant_size("motor") + n_p
    i0 = lay.n_x + lay.n_wheels
    # one current period: sample i, PI -> duty -> voltage (ZOH), integrate
    s = ca.SX.sym("s", n + lay.n_cs)  # [xp; cs]
    i_ref = ca.SX.sym("i_ref", lay.n_i)
    duty, cs_next = cl(i_ref, s[i0:i0 + lay.n_i], s[n:n + lay.n_cs])
    xn = F(x0=s[0:n], p=duty * m["V_bus"])["xf"]
    sub = ca.Function("current_period", [s, i_ref], [ca.vertcat(xn, cs_next)])
    subs = sub.mapaccum("current_periods", n_sub)
    xp_in = ca.SX.sym("xp", n)
    iref = t2i(tau)
    s0 = ca.vertcat(xp_in, cs)
    allc = subs(s0, ca.repmat(iref, 1, n_sub))
    out = allc[:, -1]
    # the currents the loop sampled: at the start of each current period
    samples = ca.horzcat(s0, allc[:, 0:n_sub - 1])[i0:i0 + lay.n_i, :]
    i_lo = ca.vertcat(*[ca.mmin(samples[k, :]) for k in range(lay.n_i)])
    i_hi = ca.vertcat(*[ca.mmax(samples[k, :]) for k in range(lay.n_i)])
    step = ca.Function("plant_motor", [xp_in, tau, cs], [out[0:n], out[n:n + lay.n_cs], iref, i_lo, i_hi],
                       ["xp", "tau_cmd", "cs"], ["xp_next", "cs_next", "i_ref", "i_lo", "i_hi"])
    return Plant(kind, n, dt, step, p0)
