"""The world around the robot: arena, goal, ball (rolling with friction), robot body.

The ball update is the exact solution of rolling with constant friction deceleration over
one motion period, followed by contact with the robot (an oriented rectangle) and with the
arena walls.  The robot is much heavier than the ball, so contact moves the ball only.
Everything here is CasADi SX so that it runs inside the batched motion loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np


def wrap(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class WorldError(ValueError):
    """Inconsistent world description (one-line message)."""


@dataclass(frozen=True)
class Body:
    """Robot footprint, in the robot frame: forward along the heading, left across it."""

    front: float = 0.25       # m: front face (the pushing face) ahead of the axle
    back: float = 0.35        # m: rear face behind the axle (caster pivot is at l3 = 0.25)
    half_width: float = 0.25  # m


@dataclass(frozen=True)
class BallModel:
    radius: float = 0.11      # m: size-5 football (RoboCup middle-size ball)
    decel: float = 0.2        # m/s^2: rolling friction deceleration (about 0.02 g, carpet)
    restitution_wall: float = 0.5
    restitution_robot: float = 0.0  # 0: the ball is pushed along, not kicked


@dataclass(frozen=True)
class Goal:
    """Goal mouth: segment a-b on the arena boundary."""

    a: tuple
    b: tuple
    side: str = field(default="")   # "left" | "right" | "bottom" | "top"
    lo: float = 0.0
    hi: float = 0.0

    @property
    def centre(self) -> np.ndarray:
        return (np.asarray(self.a, float) + np.asarray(self.b, float)) / 2


def make_goal(a, b, size, tol: float = 1e-6) -> Goal:
    """Validate that a-b is a non-empty segment on one side of the arena boundary."""
    W, H = size
    a = tuple(map(float, a))
    b = tuple(map(float, b))
    sides = {"left": (0, -W / 2), "right": (0, W / 2), "bottom": (1, -H / 2), "top": (1, H / 2)}
    for side, (k, v) in sides.items():
        if abs(a[k] - v) < tol and abs(b[k] - v) < tol:
            o = 1 - k
            lo, hi = sorted((a[o], b[o]))
            half = (H if k == 0 else W) / 2
            if hi - lo <= tol:
                raise WorldError(f"goal a={list(a)} b={list(b)}: empty mouth")
            if lo < -half - tol or hi > half + tol:
                raise WorldError(f"goal a={list(a)} b={list(b)}: runs off the {side} side")
            return Goal(a, b, side, lo, hi)
    raise WorldError(f"goal a={list(a)} b={list(b)}: not a segment on the arena boundary "
                     f"(x = +-{W / 2:g} or y = +-{H / 2:g})")


def ball_step(ball, robot_x5, dt: float, size, goal: Goal, body: Body, bm: BallModel,
              in_goal):
    """One motion period of the ball (SX): returns (ball_next[4], in_goal_next)."""
    W, H = size
    B, V = ball[0:2], ball[2:4]
    # rolling with friction: speed decreases linearly, direction kept
    s = ca.sqrt(V[0] ** 2 + V[1] ** 2)
    s_new = ca.fmax(s - bm.decel * dt, 0)
    scale = ca.if_else(s > 1e-12, s_new / (s + 1e-300), 0)
    Vn = V * scale
    Bn = B + (V + Vn) / 2 * dt
    # contact with the robot rectangle
    x, y, phi, eta1, eta2 = (robot_x5[k] for k in range(5))
    h = ca.vertcat(-ca.sin(phi), ca.cos(phi))
    nl = ca.vertcat(-ca.cos(phi), -ca.sin(phi))
    rel = Bn - ca.vertcat(x, y)
    bu, bw = ca.dot(rel, h), ca.dot(rel, nl)
    cu = ca.fmin(ca.fmax(bu, -body.back), body.front)
    cw = ca.fmin(ca.fmax(bw, -body.half_width), body.half_width)
    du, dw = bu - cu, bw - cw
    dist = ca.sqrt(du ** 2 + dw ** 2 + 1e-18)
    pen = bm.radius - dist
    N = (du * h + dw * nl) / dist
    contact = pen > 0
    rc = cu * h + cw * nl                                  # contact point from the axle
    vc = eta1 * h + eta2 * ca.vertcat(-rc[1], rc[0])       # its velocity
    gap = ca.dot(vc - Vn, N)
    Bn = ca.if_else(contact, Bn + pen * N, Bn)
    Vn = ca.if_else(ca.logic_and(contact, gap > 0), Vn + (1 + bm.restitution_robot) * gap * N, Vn)
    # goal and walls
    r = bm.radius
    k = 0 if goal.side in ("left", "right") else 1
    sign = -1 if goal.side in ("left", "bottom") else 1
    line = sign * (W if k == 0 else H) / 2
    in_mouth = ca.logic_and(Bn[1 - k] >= goal.lo, Bn[1 - k] <= goal.hi)
    crossed = ca.logic_and(in_mouth, sign * Bn[k] >= sign * line)
    in_goal_n = ca.fmax(in_goal, ca.if_else(crossed, 1, 0))
    comps = [Bn[0], Bn[1]]
    vel = [Vn[0], Vn[1]]
    for kk, half in ((0, W / 2), (1, H / 2)):
        for sg in (-1, 1):
            is_goal_wall = (kk == k and sg == sign)
            hit = sg * comps[kk] > half - r
            if is_goal_wall:
                hit = ca.logic_and(hit, ca.logic_not(in_mouth))
            comps[kk] = ca.if_else(hit, sg * (half - r), comps[kk])
            vel[kk] = ca.if_else(ca.logic_and(hit, sg * vel[kk] > 0),
                                 -bm.restitution_wall * vel[kk], vel[kk])
    done = in_goal_n > 0.5
    ball_n = ca.vertcat(comps[0], comps[1], vel[0], vel[1])
    ball_n = ca.if_else(done, ca.vertcat(ball_n[0:2], 0, 0), ball_n)
    return ball_n, in_goal_n
