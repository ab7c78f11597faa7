"""Accuracy of the ball detector on rendered frames against their ground truth.

Frame sets (all deterministic from one seed):

* ``ring``: robot anywhere in the arena (0.6 m from the walls), any heading; ball at an
  image radius drawn uniformly over the visible ring and a uniform bearing, kept only where
  it can be (inside the arena, not inside the robot's body); exposure log-uniform in
  [0.7, 1.4].  Partly hidden balls (touching the robot's front) are part of the set.
* ``empty``: the same without a ball (false detections).
* hard cases: ``edge`` (centroid within 4 px inside radius_max_px), ``mask`` (the ball
  touching the body, its inner part behind the body and the mask), ``exposure`` (gains
  0.45 and 2.2).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict

import numpy as np

from pyruntime.render_omni import OmniRenderer, Scene
from pyruntime.vision import BallDetector, wrap180

MARGIN = 0.6       # m: robot centre from the walls


def _ball_at(rend: OmniRenderer, pose, rho, bearing_deg):
    """Floor position of a ball whose centre is imaged at radius rho, bearing (deg)."""
    m = rend.mirror
    D = (m.h - rend.ball_model.radius) * math.tan(0.5 * math.pi * rho / m.rho_h)
    a = pose[2] + math.pi / 2 + math.radians(bearing_deg)
    return (pose[0] + D * math.cos(a), pose[1] + D * math.sin(a))


def _possible(rend: OmniRenderer, scene: Scene) -> bool:
    """Ball inside the arena and not overlapping the robot's body."""
    W, H = scene.arena
    r = rend.ball_model.radius
    bx, by = scene.ball
    if abs(bx) > W / 2 - r or abs(by) > H / 2 - r:
        return False
    x, y, phi = scene.pose
    f = -(bx - x) * math.sin(phi) + (by - y) * math.cos(phi)
    l = -(bx - x) * math.cos(phi) - (by - y) * math.sin(phi)
    b = rend.body
    df = max(0.0, f - b.front, -b.back - f)
    dl = max(0.0, abs(l) - b.half_width)
    return math.hypot(df, dl) >= r


def _pose(rng, arena):
    W, H = arena
    return (rng.uniform(-W / 2 + MARGIN, W / 2 - MARGIN), rng.uniform(-H / 2 + MARGIN, H / 2 - MARGIN),
            rng.uniform(-math.pi, math.pi))


def scenes(rend: OmniRenderer, kind: str, n: int, seed: int) -> list[Scene]:
    """n scenes of one set (see the module docstring)."""
    rng = np.random.default_rng(seed)
    c = rend.calib
    out = []
    while len(out) < n:
        pose = _pose(rng, Scene((0, 0, 0), None).arena)
        exposure = float(np.exp(rng.uniform(math.log(0.7), math.log(1.4))))
        if kind == "empty":
            out.append(Scene(pose, None, exposure=exposure))
            continue
        bearing = rng.uniform(-180, 180)
        if kind == "ring":
            rho = rng.uniform(c.radius_min_px, c.radius_max_px)
        elif kind == "edge":
            rho = rng.uniform(c.radius_max_px - 4.0, c.radius_max_px - 0.5)
        elif kind == "exposure":
            rho = rng.uniform(c.radius_min_px + 20, c.radius_max_px - 10)
            exposure = (0.45, 2.2)[len(out) % 2]
        elif kind == "mask":
            # ball touching the robot's front, within the front face's width
            b = rend.body
            r = rend.ball_model.radius
            lat = rng.uniform(-0.6, 0.6) * b.half_width
            x, y, phi = pose
            f = b.front + r + rng.uniform(0.0, 0.01)
            ball = (x - f * math.sin(phi) - lat * math.cos(phi), y + f * math.cos(phi) - lat * math.sin(phi))
            sc = Scene(pose, ball, exposure=exposure)
            if _possible(rend, sc):
                out.append(sc)
            continue
        else:
            raise ValueError(f"unknown frame set {kind!r}")
        sc = Scene(pose, _ball_at(rend, pose, rho, bearing), exposure=exposure)
        if _possible(rend, sc):
            out.append(sc)
    return out


def run_set(rend: OmniRenderer, det: BallDetector, kind: str, n: int, seed: int) -> list[dict]:
    """Render and detect one set: one record per frame (truth, detection, seconds)."""
    recs = []
    for k, sc in enumerate(scenes(rend, kind, n, seed)):
        img, truth = rend.render(sc, seed=seed * 100003 + k)
        t0, c0 = time.perf_counter(), time.thread_time()
        d = det.detect(img)
        dt, cpu = time.perf_counter() - t0, time.thread_time() - c0
        rec = {"truth": asdict(truth), "found": d.found, "bearing_deg": d.bearing_deg,
               "radius_px": d.radius_px, "detect_s": dt, "detect_cpu_s": cpu, "exposure": sc.exposure}
        if d.found and truth.radius_px is not None:
            rec["bearing_err_deg"] = abs(wrap180(d.bearing_deg - truth.bearing_deg))
            rec["radius_err_px"] = abs(d.radius_px - truth.radius_px)
            D = det.calib.ball_distance(d.radius_px, img.shape[0], rend.ball_model.radius)
            rec["distance_err_m"] = abs(D - truth.distance_m)
        recs.append(rec)
    return recs


def summary(recs: list[dict]) -> dict:
    """Detection rate (truth in the ring), false detections, error percentiles, timing."""
    def pct(key, q):
        v = [r[key] for r in recs if key in r]
        return float(np.percentile(v, q)) if v else None
    in_view = [r for r in recs if r["truth"]["in_view"]]
    no_ball = [r for r in recs if r["truth"]["radius_px"] is None]
    out = {"frames": len(recs),
           "in_ring": len(in_view),
           "detected_in_ring": sum(r["found"] for r in in_view),
           "detection_rate": (sum(r["found"] for r in in_view) / len(in_view)) if in_view else None,
           "ball_free": len(no_ball),
           "false_detections": sum(r["found"] for r in no_ball),
           "false_rate": (sum(r["found"] for r in no_ball) / len(no_ball)) if no_ball else None,
           "detect_ms_median": 1e3 * float(np.median([r["detect_s"] for r in recs])),
           "detect_cpu_ms_median": 1e3 * float(np.median([r["detect_cpu_s"] for r in recs]))}
    for key, unit in (("bearing_err_deg", "deg"), ("radius_err_px", "px"), ("distance_err_m", "m")):
        for q in (50, 95, 100):
            out[f"{key[:-len(unit) - 1]}_{'max' if q == 100 else f'p{q}'}_{unit}"] = pct(key, q)
    return out
