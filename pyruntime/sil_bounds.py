"""How far the robot under the fixed-point C can be from the robot under the float laws.

The bound is built from three things, each taken from its source, not from a run:

1. **Torque perturbation per wheel**, ``eps`` (N m): the manifest's ``max_abs_error`` of the
   law's ``tau`` (proven against clip(twin, tau range)), plus, with the motor plant, the
   current chain: the PI loop regulates the *measured* current, so the motor current
   differs from the float loop's by up to half an ADC step, plus the error of
   ``torque_to_current`` and half an LSB of the ``i_meas`` conversion; times N Kt.
   Encoder quantisation is the same in both runs (the float simulator also differences
   finite counts), so it adds nothing here.
2. **Sensitivity of the closed loop**: ``J = d(eta_dot)/d(tau)`` from the generated
   ``dynamics`` (constant).  Under computed torque the output point's error obeys
   ``e'' + Kd e' + Kp e = d`` exactly (eqs. 15-16), with ``d`` the output point's
   acceleration error, ``|d| <= max over the corners of [-eps, eps]^2 of
   |(J dtau)_1, l3 (J dtau)_2|``.  The L-infinity gain from ``d`` to ``e`` is the L1 norm of
   the impulse response of 1/(s^2 + Kd s + Kp): ``1/Kp`` when critically or over-damped.
   So the output point stays within ``p_out = ||g||_1 |d|`` of the float one.
3. **Geometry and odometry**: the axle midpoint is the rigid body's point ``l3`` from the
   output point.  While the heading is in its attracting configuration (the output point
   pulls the axle like a trailer: pushing with the front point, or approaching with the
   caster point once the robot has turned round) a lateral output-point offset ``p`` tilts
   the heading by at most about ``p / l3`` (it relaxes at the rate |u| / l3 towards the output
   point's direction of motion), which moves the axle by at most about another ``p``: the
   axle's path is within ``2 p_out``.  That step is an argument, not a proof; without it
   only ``p_out + 2 l3`` holds (``geometric_bound_m``, always true for a rigid body).  With encoder feedback the law follows the odometry
   estimate, whose C differs from the float one by at most ``max_abs_error`` of ``q_next``
   per motion period (worst case accumulated: ``n x e_q``).

   path bound = 2 p_out + n_periods x |e_q(x, y)|

4. **Firmware in the loop** (motor plant with encoder feedback: the host firmware, its
   motion controller and two axis controllers over the axis link, firmware/README.md
   Timing).  Against the float loop (the state at the start of a period, its torque over
   that period) the firmware adds one motion period ``T`` of measurement delay (a step uses
   the counts latched at the previous period's request) and one of actuation delay (its
   i_ref goes out with the next period's request), and its speed is the mean over the
   board's ``velocity_window`` ``W`` periods instead of one: the speed lags a further
   ``(W - 1) T / 2``.  Both are perturbations of the float run, taken on the float trace
   (first order: the C's trace is the float's plus the bounded error):

   - delay: the C's torque is the float law's ``2 T`` earlier, ``dtau(t) = tau_f(t - 2T)
     - tau_f(t)`` (tau_f linearly interpolated between log samples: a jump of the set-point
     at a vision frame contributes its height x 2 T, its true area);
   - speed window: the law's output-point speed is off by ``|dp'| <= |d eta_1| + l3 |d
     eta_2|`` with ``d eta(t) = eta_f(t - (W - 1) T / 2) - eta_f(t)``, which the error
     dynamics (eqs. 15-16) see as the acceleration ``Kd dp'``;
   - the PC's set-points travel as Q16.16: half an LSB (2^-17) on p_d, p_d', p_d'', seen
     as ``(Kp + Kd + 1) 2^-17``.

   Each enters the error dynamics as an output-point acceleration ``a(t)``; the output
   point's response is bounded by the convolution ``max_t int |g(t - s)| |a(s)| ds`` (|g|
   the pointwise larger of the two axes' 1/(s^2 + Kd s + Kp)) computed on the float trace
   (at most ||g||_1 max |a|, and much less for the short pulses at the set-point jumps); it
   adds to p_out:

   p_out = ||g||_1 |d| + p_delay + p_window + ||g||_1 (Kp + Kd + 1) 2^-17

5. **The image in the loop** (``--controller pil``: the motion image on gpsim, docs/pil-loop.md).
   As 4, with the image's own delay. A step released at the first tick of period P + 1
   uses the counts of the replies to period P's request (sampled at their slots, not
   before P's start); its i_ref leaves in the request of period P + 2, which is complete at
   that period's tick ``r`` (1 when the request leaves on time, more when the image's
   background was busy with a PC frame: the largest ``r_max`` is taken from the run), and
   the axes use it from the next tick. So the delay term takes ``2 T + (r_max + 1) T_c``
   (``T_c`` a current tick) instead of ``2 T``.

Conditions: the float run stays inside the fixed-point ranges (``tau`` within the law's
output range, the state within the laws' ``x`` range: otherwise the C saturates where the
float twin does not and the two runs are no longer a perturbation of each other), both runs
take the same behaviour decisions (stage sequence), and no start on the unstable
equilibrium of the zero dynamics.  ``in_range`` checks the first condition on the float
trace.  The paper's circle starts (10 m from the target) violate it: the float twins ask
for up to 18 N m and reach 3.7 m/s against tau_max = 4 N m and v_max = 2 m/s.  For them only
the *end* is bounded, by the same sensitivities at rest (``end_bounds``).
"""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np
from scipy.spatial import cKDTree

from pyruntime.twins import Twins


def max_abs_error(manifest, func: str, out: str) -> list:
    """The manifest's proven bound of one output of a fixed-point function."""
    return list(manifest[func].output(out).max_abs_error)


def torque_eps(manifest, board, law: str, plant: str, motor: dict) -> float:
    """Per-wheel torque perturbation bound (N m) of one law, with or without the motors."""
    eps = max(max_abs_error(manifest, law, "tau"))
    if plant == "motor":
        q_adc = 1.0 / board.adc_counts_per_amp
        e_t2i = max(max_abs_error(manifest, "torque_to_current", "i_ref"))
        lsb_meas = max(2.0 ** -f.frac for f in manifest.fmt("current_loop", "i_meas"))
        eps += motor["N"] * motor["Kt"] * (q_adc / 2 + e_t2i + lsb_meas / 2)
    return eps


def accel_jacobian(twins: Twins) -> np.ndarray:
    """J = d(eta_dot)/d(tau) of the generated dynamics (2 x 2), at rest."""
    lay = twins.layouts
    n_tau = twins.contract["dynamics"].input("tau").size
    x = ca.SX.sym("x", lay.n_x)
    tau = ca.SX.sym("tau", n_tau)
    J = ca.Function("J", [x, tau], [ca.jacobian(twins.dynamics(x, tau)[lay.n_q:lay.n_x], tau)])
    return np.array(J(np.zeros(lay.n_x), np.zeros(n_tau)))


def l1_gain(Kp: float, Kd: float) -> float:
    """||g||_1 of g = impulse response of 1/(s^2 + Kd s + Kp) (L-inf -> L-inf gain)."""
    if Kp <= 0:
        return math.inf
    if Kd * Kd >= 4 * Kp:      # real poles: g >= 0, so ||g||_1 = g's integral = 1/Kp
        return 1.0 / Kp
    t = np.linspace(0.0, 40.0 / (Kd / 2 if Kd > 0 else 1e-3), 400_001)
    wd = math.sqrt(Kp - Kd * Kd / 4)
    g = np.exp(-Kd / 2 * t) * np.sin(wd * t) / wd
    return float(np.sum(np.abs(g)) * (t[1] - t[0]))


def output_accel_bound(J: np.ndarray, eps: float, l3: float) -> float:
    """max |(J dtau)_1, l3 (J dtau)_2| over dtau in [-eps, eps]^2 (convex: a corner)."""
    best = 0.0
    for s in itertools.product((-eps, eps), repeat=2):
        a = J @ np.array(s)
        best = max(best, math.hypot(a[0], l3 * a[1]))
    return best


def impulse_response(Kp: float, Kd: float, t: np.ndarray) -> np.ndarray:
    """g(t) of 1/(s^2 + Kd s + Kp) (closed form, all damping cases)."""
    disc = Kd * Kd / 4 - Kp
    if abs(disc) < 1e-12:
        return t * np.exp(-Kd / 2 * t)
    if disc > 0:
        r = math.sqrt(disc)
        return (np.exp((-Kd / 2 + r) * t) - np.exp((-Kd / 2 - r) * t)) / (2 * r)
    wd = math.sqrt(-disc)
    return np.exp(-Kd / 2 * t) * np.sin(wd * t) / wd


def response_bound(a: np.ndarray, dt: float, Kp, Kd) -> float:
    """max_t int |g(t - s)| a(s) ds for a sampled a >= 0 (step dt), g of each axis's gains,
    the pointwise largest |g| (rectangle rule, a held over each step)."""
    if len(a) == 0:
        return 0.0
    t = np.arange(0.0, min(len(a) * dt, 60.0) + dt, dt)
    g = np.max([np.abs(impulse_response(p, v, t)) for p, v in zip(Kp, Kd)], axis=0)
    return float(np.max(np.convolve(a, g)[:len(a)]) * dt)


def lagged(t: np.ndarray, v: np.ndarray, lag: float) -> np.ndarray:
    """v(t - lag) - v(t), v linearly interpolated (held at its first value before t[0])."""
    return np.stack([np.interp(t - lag, t, v[:, k]) - v[:, k] for k in range(v.shape[1])], axis=1)


def firmware_terms(twins: Twins, board, trace: dict, delay_s: float | None = None) -> dict:
    """Part 4 of the module docstring: the axis link's delays and the speed window, as
    output-point responses on the float trace (t, x, tau); ``delay_s`` replaces the delay
    2 T (part 5: the image's)."""
    rb, lay = twins.robot, twins.layouts
    T = 1.0 / rb.rates["motion_hz"]
    l3 = rb.robot["l3"]
    Kp, Kd = rb.gains["computed_torque"]["Kp"], rb.gains["computed_torque"]["Kd"]
    t = np.asarray(trace["t"], float)
    dt = float(t[1] - t[0])
    J = accel_jacobian(twins)
    delay = 2 * T if delay_s is None else delay_s
    dtau = lagged(t, np.asarray(trace["tau"], float), delay)
    acc = dtau @ J.T
    a_delay = np.hypot(acc[:, 0], l3 * acc[:, 1])
    lag_w = (board.velocity_window - 1) * T / 2
    deta = lagged(t, np.asarray(trace["x"], float)[:, lay.n_q:lay.n_x], lag_w)
    a_window = max(Kd) * (np.abs(deta[:, 0]) + l3 * np.abs(deta[:, 1]))
    q16 = (max(Kp) + max(Kd) + 1.0) * 2.0 ** -17
    return {"delay_s": delay, "window_lag_s": lag_w,
            "delay_bound_m": response_bound(a_delay, dt, Kp, Kd),
            "window_bound_m": response_bound(a_window, dt, Kp, Kd),
            "setpoint_q16_bound_m": max(l1_gain(p, v) for p, v in zip(Kp, Kd)) * q16}


def path_bound(twins: Twins, manifest, board, plant: str, feedback: str, duration: float,
               firmware_trace: dict | None = None, delay_s: float | None = None) -> dict:
    """The bound on max_path_deviation_m (see the module docstring) and its parts;
    ``firmware_trace``: the float run's trace when the firmware is in the loop (part 4),
    ``delay_s`` its delay when it is not 2 T (part 5)."""
    rb = twins.robot
    eps = max(torque_eps(manifest, board, law, plant, rb.motor)
              for law in ("computed_torque", "lyapunov"))
    J = accel_jacobian(twins)
    l3 = rb.robot["l3"]
    d = output_accel_bound(J, eps, l3)
    Kp, Kd = rb.gains["computed_torque"]["Kp"], rb.gains["computed_torque"]["Kd"]
    g1 = max(l1_gain(p, v) for p, v in zip(Kp, Kd))
    p_out = g1 * d
    fw = {}
    if firmware_trace is not None:
        fw = firmware_terms(twins, board, firmware_trace, delay_s)
        p_out += fw["delay_bound_m"] + fw["window_bound_m"] + fw["setpoint_q16_bound_m"]
    n = int(round(duration * rb.rates["motion_hz"]))
    e_q = max_abs_error(manifest, "odometry", "q_next")
    odo = n * math.hypot(e_q[0], e_q[1]) if feedback == "encoders" else 0.0
    return {"eps_tau_Nm": eps, "accel_bound_m_s2": d, "l1_gain_s2": g1, **fw,
            "output_point_bound_m": p_out, "odometry_bound_m": odo,
            "path_bound_m": 2 * p_out + odo, "geometric_bound_m": p_out + 2 * l3 + odo}


def end_bounds(twins: Twins, manifest, board, plant: str) -> dict:
    """At rest: how far the C's end pose can be from the float one.

    Computed torque: the output point comes to rest where |tau| < eps can hold, i.e.
    within the output_point bound (DC gain 1/Kp <= ||g||_1).  Lyapunov (eq. 14), near its
    goal: the C stops where the float law's torque is within eps, so the error e satisfies
    |J tau_f(e)| <= |J| eps componentwise; tau_f is linearised from the generated
    ``lyapunov`` twin at the goal (phi = 0; rotation-invariant in the robot frame), in the
    forward (y at phi = 0) and heading coordinates."""
    rb = twins.robot
    J = accel_jacobian(twins)
    out = {}
    eps_ct = torque_eps(manifest, board, "computed_torque", plant, rb.motor)
    Kp, Kd = rb.gains["computed_torque"]["Kp"], rb.gains["computed_torque"]["Kd"]
    out["ct_output_point_m"] = max(l1_gain(p, v) for p, v in zip(Kp, Kd)) * \
        output_accel_bound(J, eps_ct, rb.robot["l3"])
    eps_l = torque_eps(manifest, board, "lyapunov", plant, rb.motor)
    g = rb.gains["lyapunov"]
    lay = twins.layouts
    x = ca.SX.sym("x", lay.n_x)
    qd = ca.SX.sym("qd", lay.n_q)
    tau = twins.lyapunov(x, qd, g["Kp"], g["Kd"])
    dtau = ca.Function("dtau", [x, qd], [ca.jacobian(tau, x[0:lay.n_q])])
    A = J @ np.array(dtau(np.zeros(lay.n_x), np.zeros(lay.n_q)))[:, 1:3]   # (eta1_dot, eta2_dot) per (y, phi)
    r = np.abs(J) @ np.array([eps_l, eps_l])
    e = np.abs(np.linalg.inv(A)) @ r
    out["lyapunov_forward_m"] = float(e[0])
    out["lyapunov_heading_rad"] = float(e[1])
    out["eps_tau_ct_Nm"], out["eps_tau_lyapunov_Nm"] = eps_ct, eps_l
    return out


def in_range(manifest, trace: dict, law: str) -> bool:
    """True if the float trace stays inside the ranges of the law's C (state and tau)."""
    ok = True
    for k, f in enumerate(manifest.fmt(law, "x")):
        if k == 2:
            continue  # phi is wrapped before the law, any heading is fine
        v = trace["x"][:, k]
        ok &= bool(np.all(v >= f.to_real(f.lo)) and np.all(v <= f.to_real(f.hi)))
    ft = manifest.fmt(law, "tau")
    t = trace["tau"]
    ok &= bool(np.all(t >= ft[0].to_real(ft[0].lo)) and np.all(t <= ft[0].to_real(ft[0].hi)))
    return ok


def path_deviation(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between two paths (N x 2 point sequences): the symmetric Hausdorff
    distance of the sampled curves.  A point's distance to the other path is measured to
    its nearest sample, which over-estimates the distance to the curve by at most half a
    sample spacing (<= 1.2 mm at 1 kHz and 2.3 m/s; 12 mm with the fixed scenarios' 10 ms
    log)."""
    a = np.asarray(a, float)[:, 0:2]
    b = np.asarray(b, float)[:, 0:2]
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(max(da.max(), db.max()))


def sync_deviation(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance at equal time (over the common length)."""
    n = min(len(a), len(b))
    return float(np.max(np.hypot(a[:n, 0] - b[:n, 0], a[:n, 1] - b[:n, 1])))
