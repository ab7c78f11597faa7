"""The packed float arrays of the motion loop, named once.

Every array that crosses a boundary (CasADi loop <-> numpy, C loop <-> ctypes) is a flat
float64 vector with named fields, built here from the contract's shapes:

* ``setpoint``: what the PC sends each hold: the law (``mode``) and its set-points;
* ``log``: one column per logged motion period (true state, estimate, torque, ball, the
  odometry input ``dtheta``, the current reference and the range of measured currents);
* ``state(n)``: the loop state S of the CasADi loop (plant state of size n, ...);
* ``view``: the SIL C loop's state as it hands it back.

The C header of the SIL loop (``pyruntime/sil/sil_layout.h.jinja``) renders the same
fields as C structs, with a size check on both sides. Readers use the names
(``LOG.get(log, "in_goal")``), never indices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The laws the motion loop can select (setpoint ``mode``), in C enum order.
MODES = ("lyapunov", "ct_caster", "ct_front", "idle")
LYAPUNOV, CT_CASTER, CT_FRONT, IDLE = range(len(MODES))
CT_MODE = {"caster": CT_CASTER, "front": CT_FRONT}
#: Ball state: position (2) and velocity (2) in the world frame.
BALL_SIZE = 4


@dataclass(frozen=True)
class Packed:
    """A flat float64 vector with named fields of fixed sizes, in order."""

    name: str
    fields: tuple
    slices: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        sl, i = {}, 0
        for fname, n in self.fields:
            if not (isinstance(n, int) and n > 0) or fname in sl:
                raise ValueError(f"layout {self.name}: field {fname!r} of size {n!r}")
            sl[fname] = slice(i, i + n)
            i += n
        object.__setattr__(self, "slices", sl)

    @property
    def size(self) -> int:
        return sum(n for _, n in self.fields)

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def n(self, name: str) -> int:
        s = self.slices[name]
        return s.stop - s.start

    def get(self, arr, name: str):
        """Field `name` of a packed array (first axis), any trailing axes kept."""
        return arr[self.slices[name]]

    def pack(self, **values) -> np.ndarray:
        """A packed vector: the named fields given, the others zero."""
        out = np.zeros(self.size)
        for k, v in values.items():
            out[self.slices[k]] = v
        return out


@dataclass(frozen=True)
class Layouts:
    """The loop's layouts for one robot's contract."""

    setpoint: Packed
    log: Packed
    view: Packed
    n_x: int       # rigid-body state x
    n_q: int       # pose q
    n_wheels: int  # wheel angles / speeds
    n_i: int       # motor currents
    n_cs: int      # current-loop integrators

    def state(self, n_plant: int) -> Packed:
        """The loop state S of the CasADi loop for a plant state of size n_plant."""
        return Packed("state", (("xp", n_plant), ("cs", self.n_cs), ("qhat", self.n_q),
                                ("cnt", self.n_wheels), ("etahat", self.n_x - self.n_q),
                                ("ball", BALL_SIZE), ("in_goal", 1), ("t", 1)))

    def plant_size(self, kind: str) -> int:
        """ideal: x, wheel angles; motor: and the motor currents."""
        return self.n_x + self.n_wheels + (self.n_i if kind == "motor" else 0)

    def pack_state(self, S: Packed, xp, ball=None) -> np.ndarray:
        """S for a plant state (the estimate starts at the true state)."""
        xp = np.asarray(xp, float)
        v = S.pack(xp=xp, qhat=xp[0:self.n_q], etahat=xp[self.n_q:self.n_x])
        if ball is not None:
            v[S["ball"]] = ball
        return v


def layouts(contract) -> Layouts:
    """The layouts from the contract's shapes (wmrio.contract.Contract)."""
    n_x = contract["dynamics"].input("x").size
    n_tau = contract["dynamics"].input("tau").size
    n_q = contract["odometry"].input("q").size
    n_w = contract["wheel_speeds"].output("omega").size
    n_i = contract["torque_to_current"].output("i_ref").size
    n_cs = contract["current_loop"].input("integ").size
    ct, ly = contract["computed_torque"], contract["lyapunov"]
    setpoint = Packed("setpoint", (
        ("mode", 1), ("q_d", ly.input("q_d").size), ("p_d", ct.input("p_d").size),
        ("p_d_dot", ct.input("p_d_dot").size), ("p_d_ddot", ct.input("p_d_ddot").size)))
    log = Packed("log", (
        ("x", n_x), ("xhat", n_x), ("tau", n_tau), ("ball", BALL_SIZE), ("in_goal", 1),
        ("dtheta", contract["odometry"].input("dtheta").size), ("i_ref", n_i),
        ("i_meas_min", n_i), ("i_meas_max", n_i)))
    view = Packed("view", (
        ("xp", n_x + n_w + n_i), ("integ", n_cs), ("qhat", n_q), ("cnt", n_w),
        ("etahat", n_x - n_q), ("ball", BALL_SIZE), ("in_goal", 1)))
    return Layouts(setpoint, log, view, n_x, n_q, n_w, n_i, n_cs)
