"""Sensors: wheel encoders (finite counts) and the omni-directional camera.

Omni-directional vision (paper section 5, fig. 12; ref. [25]).  The camera looks up into
an *equiangular* mirror: the image radius rho of a ground point grows linearly with the
angle alpha between the viewing ray and the downward vertical through the mirror's
viewpoint, rho = rho_h * alpha / (pi/2), where rho_h is the image radius of the horizon.
A ground point at distance D from the robot is seen at alpha = atan(D / h), h being the
height of the viewpoint above the floor, so

    D(rho) = h * tan(pi/2 * rho / rho_h),     rho(D) = rho_h * atan(D / h) / (pi/2).

Defaults: h = 0.6 m (a mid-size robot's mirror), rho_h = 120 px (the mirror circle of a
320x240 image).  Known pair: rho = rho_h / 2 = 60 px sees the floor at D = h = 0.6 m.
The paper's fig. 16 start, 85 px, is then D = 0.6 tan(63.75 deg) = 1.22 m: a ball a
robot-length or two away, which the robot "turns firstly, and then approaches".
The bearing is measured in the robot frame, counter-clockwise from the robot's forward
direction (-sin phi, cos phi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Mirror:
    h: float = 0.6          # m: mirror viewpoint above the floor
    rho_h: float = 120.0    # px: image radius of the horizon

    def distance(self, rho):
        """Ground distance (m) of a point at image radius rho (px)."""
        return self.h * np.tan(0.5 * np.pi * np.asarray(rho, float) / self.rho_h)

    def pixels(self, D):
        """Image radius (px) of a ground point at distance D (m)."""
        return self.rho_h * np.arctan(np.asarray(D, float) / self.h) / (0.5 * np.pi)


@dataclass(frozen=True)
class VisionModel:
    mirror: Mirror = Mirror()
    rate_hz: float = 30.0          # frames per second ([rates] camera_hz by default)
    latency: float = 0.05          # s from capture to the behaviour receiving the frame
    bearing_noise_deg: float = 0.5  # 1-sigma
    radius_noise_px: float = 0.5    # 1-sigma
    rho_min: float = 20.0           # px: the camera's own reflection hides closer points
    rho_max: float = 115.0          # px: beyond this the ball is too small to detect

    def measure(self, pose, ball_xy, rng: np.random.Generator | None):
        """(bearing rad, rho px) of the ball seen from robot pose (x, y, phi), or None."""
        dx, dy = ball_xy[0] - pose[0], ball_xy[1] - pose[1]
        D = math.hypot(dx, dy)
        bearing = math.atan2(dy, dx) - (pose[2] + math.pi / 2)
        rho = float(self.mirror.pixels(D))
        if rng is not None:
            bearing += math.radians(self.bearing_noise_deg) * rng.standard_normal()
            rho += self.radius_noise_px * rng.standard_normal()
        bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
        if not (self.rho_min <= rho <= self.rho_max):
            return None
        return bearing, rho

    def to_world(self, pose, bearing: float, rho: float) -> np.ndarray:
        """Ball position in the world from a measurement and the robot pose it was taken at."""
        D = float(self.mirror.distance(rho))
        a = pose[2] + math.pi / 2 + bearing
        return np.array([pose[0] + D * math.cos(a), pose[1] + D * math.sin(a)])

    def place(self, pose, bearing_deg: float, rho: float) -> np.ndarray:
        """Where a ball seen at (bearing, rho) from pose lies (noise-free inverse)."""
        return self.to_world(pose, math.radians(bearing_deg), rho)


@dataclass(frozen=True)
class Encoders:
    """Incremental wheel encoders: finite counts per wheel revolution (board file x gear)."""

    counts_per_rev: float
