"""Two-stage object-tracking behaviour (paper section 4, fig. 10), run per vision frame.

Stages (the ``"stage"`` values in the JSON switch events):

* ``approach`` - stage 1: computed torque drives the output point to the candidate point
  (x1, y1), ``standoff`` behind the ball on the line from the goal through the ball.  The
  candidate is re-planned from every frame and moves with the estimated ball velocity
  (p_d_dot feed-forward): dynamic tracking.
* ``turn`` - stage 2a: the Lyapunov law turns the robot by gamma to the heading psi that
  points through the ball at the goal (q_d = position where the turn began, psi).
* ``push`` - stage 2b: computed torque pushes the ball: the pushing point is driven to
  the point ``push_lead`` beyond the ball on the ball->goal line, re-planned from every
  frame, so the robot keeps steering behind the ball until it crosses the goal line.
  If the heading error |psi - phi| exceeds ``heading_threshold`` the Lyapunov law is
  called again (back to ``turn``); if the ball is no longer in front of the robot, or the
  robot is no longer behind it, the plan restarts from stage 1 (``approach``).
* ``done`` - the ball is in the goal; the robot holds its position.

Headings use the paper's phi: the robot faces (-sin phi, cos phi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pyruntime.world import Body, wrap

STAGES = ("approach", "turn", "push", "done")


def heading_of(u) -> float:
    """The paper's phi whose forward direction (-sin phi, cos phi) is along u."""
    return math.atan2(-u[0], u[1])


@dataclass(frozen=True)
class BehaviourConfig:
    standoff: float = 1.0            # m: candidate point behind the ball
    arrive_tol: float = 0.12         # m: output point within this of the candidate
    arrive_speed: float = 0.25       # m/s: and moving (relative to the ball) slower than this
    turn_tol: float = math.radians(4.0)   # rad: turn done when |psi - phi| is below this
    turn_rate_tol: float = 0.3       # rad/s: ... and the turn rate below this
    heading_threshold: float = math.radians(20.0)  # rad: re-call Lyapunov while pushing
    realign_dist: float = 0.6        # m: robot this far off the ball-goal line -> approach
    approach_point: str = "caster"   # the paper's output point for stage 1
    push_point: str = "front"        # output point for pushing (the paper: "caster")
    margin: float = 0.35             # m: keep candidate points this far inside the arena
    push_lead: float = 1.0           # m: push target beyond the ball (push speed ~ Kp/Kd * lead)


@dataclass
class Command:
    """What the PC sends to the motion loop: a law and its set-point."""

    law: str                  # "lyapunov" | "ct"
    point: str = "caster"     # for "ct"
    q_d: tuple = (0.0, 0.0, 0.0)
    p_d: tuple = (0.0, 0.0)
    p_d_dot: tuple = (0.0, 0.0)


@dataclass
class TwoStage:
    """The stage machine.  ``update`` is called once per delivered vision frame."""

    goal_a: tuple
    goal_b: tuple
    arena: tuple
    cfg: BehaviourConfig = BehaviourConfig()
    body: Body = Body()
    ball_radius: float = 0.11
    stage: str = "approach"
    events: list = field(default_factory=list)
    hold: tuple = (0.0, 0.0)
    hold_phi: float = 0.0
    psi: float = 0.0
    candidate: np.ndarray = field(default_factory=lambda: np.zeros(2))
    push_target: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def goal(self) -> np.ndarray:
        return (np.asarray(self.goal_a, float) + np.asarray(self.goal_b, float)) / 2

    def _goal_xy(self) -> tuple:
        """The goal centre as two floats (computed once: the behaviour runs per frame)."""
        g = self.__dict__.get("_gxy")
        if g is None:
            g = self.__dict__["_gxy"] = tuple(float(v) for v in self.goal)
        return g

    def _switch(self, t: float, stage: str, x) -> None:
        if stage in ("turn", "done") and stage != self.stage:
            self.hold = (float(x[0]), float(x[1]))
            self.hold_phi = float(x[2])
        if stage != self.stage or not self.events:
            self.events.append({"t": round(float(t), 6), "stage": stage})
        self.stage = stage

    def start(self, t: float) -> None:
        self.events.append({"t": round(float(t), 6), "stage": self.stage})

    def plan(self, ball) -> tuple:
        """(unit vector ball->goal, psi, candidate point) for a ball position."""
        u, cand = self._plan(float(ball[0]), float(ball[1]))
        return np.array(u), heading_of(u), np.array(cand)

    def _plan(self, bx: float, by: float) -> tuple:
        """plan() on floats: (u, candidate) as tuples."""
        gx, gy = self._goal_xy()
        dx, dy = gx - bx, gy - by
        nrm = max(math.sqrt(dx * dx + dy * dy), 1e-9)
        ux, uy = dx / nrm, dy / nrm
        s = self.cfg.standoff
        W, H = self.arena
        m = self.cfg.margin
        cx = min(max(bx - s * ux, -W / 2 + m), W / 2 - m)
        cy = min(max(by - s * uy, -H / 2 + m), H / 2 - m)
        return (ux, uy), (cx, cy)

    def update(self, t: float, x, p_approach, p_push, ball, ball_vel, in_goal: bool) -> Command:
        """One decision from the state estimate x (5), the two output points, the ball."""
        cfg = self.cfg
        bx, by = float(ball[0]), float(ball[1])
        vx, vy = float(ball_vel[0]), float(ball_vel[1])
        (ux, uy), (cx, cy) = self._plan(bx, by)
        psi = heading_of((ux, uy))
        self.psi, self.candidate = psi, np.array((cx, cy))
        self.push_target = np.array((bx + cfg.push_lead * ux, by + cfg.push_lead * uy))
        s, c = math.sin(x[2]), math.cos(x[2])
        hx, hy = -s, c              # heading
        nx, ny = -c, -s             # to the robot's right
        if in_goal:
            self._switch(t, "done", x)
        elif self.stage == "approach":
            wx, wy = x[3] * hx - vx, x[3] * hy - vy
            vrel = math.sqrt(wx * wx + wy * wy)
            ex, ey = float(p_approach[0]) - cx, float(p_approach[1]) - cy
            if math.sqrt(ex * ex + ey * ey) < cfg.arrive_tol and vrel < cfg.arrive_speed:
                self._switch(t, "turn", x)
        elif self.stage == "turn":
            if self._off_line(x, (bx, by), (ux, uy)):
                self._switch(t, "approach", x)
            elif abs(wrap(psi - x[2])) < cfg.turn_tol and abs(x[4]) < cfg.turn_rate_tol:
                self._switch(t, "push", x)
        elif self.stage == "push":
            rx, ry = bx - x[0], by - x[1]
            ahead, side = rx * hx + ry * hy, rx * nx + ry * ny
            lost = ahead < self.body.front and abs(side) > self.body.half_width  # beside/behind
            if lost or self._off_line(x, (bx, by), (ux, uy)):
                self._switch(t, "approach", x)
            elif abs(wrap(psi - x[2])) > cfg.heading_threshold:
                self._switch(t, "turn", x)
        return self.command(x, (vx, vy))

    def _off_line(self, x, ball, u) -> bool:
        """True when the robot is not behind the ball on the goal line any more."""
        rx, ry = x[0] - ball[0], x[1] - ball[1]
        behind = rx * u[0] + ry * u[1] < 0
        lateral = abs(rx * u[1] - ry * u[0])
        return (not behind) or lateral > self.cfg.realign_dist

    def command(self, x, ball_vel) -> Command:
        cfg = self.cfg
        if self.stage == "approach":
            return Command("ct", cfg.approach_point, p_d=tuple(self.candidate),
                           p_d_dot=tuple(ball_vel))
        if self.stage == "turn":
            return Command("lyapunov", q_d=(self.hold[0], self.hold[1], self.psi))
        if self.stage == "push":
            return Command("ct", cfg.push_point, p_d=tuple(self.push_target))
        return Command("lyapunov", q_d=(self.hold[0], self.hold[1], self.hold_phi))
