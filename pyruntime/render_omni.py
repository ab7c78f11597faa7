"""Omni-directional camera images rendered from the mirror model (paper fig. 12).

Every pixel is a ray of the equiangular mirror of sensors.Mirror: at image radius rho it
leaves the viewpoint (height h above the axle midpoint) at alpha = pi/2 rho / rho_h from
the downward vertical, at the bearing given by the calibration (forward_deg, mirrored;
vision.Calibration.bearing_deg).  The ray meets, nearest first: the camera's own
reflection at the image centre (with a red marker: the mask must hide it), the top of the
robot's body (world.Body, at height ``body_top``), the ball (a sphere of world.BallModel's
radius, Lambert shading under a light from above), or the floor (green field, white lines,
the goal box in colour, grey beyond the arena).  Beyond the horizon rho_h: the walls (grey),
then the black outside the mirror.  The ball's pixels are supersampled (4x4) so its edges
are anti-aliased.  Then exposure (a gain), Gaussian blur (the optics), Gaussian sensor
noise, 8-bit quantisation.  Deterministic from the seed.

Ground truth: the bearing of the ball's centre (as sensors.VisionModel.measure computes
it) and the centroid radius of the whole sphere's image (occlusion by the body or the
mask ignored: where the ball is, not what is left of it), from the same 4x4 subsamples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pyruntime.vision import Calibration
from pyruntime.world import BallModel, Body

SIZE = (640, 480)                  # columns, rows (the PC program's camera image size)
FIELD_GREEN = (40, 140, 50)        # BGR
FIELD_GREEN_2 = (36, 128, 46)      # mowing stripes, 0.5 m wide
LINE_WHITE = (225, 225, 225)
GOAL_BLUE = (170, 80, 20)
FLOOR_GREY = (110, 110, 110)
WALL_GREY = (80, 85, 90)
BODY_GREY = (55, 55, 60)
CAMERA_DARK = (25, 25, 25)
MARKER_RED = (20, 20, 210)         # on the camera mast: hue ~0, inside the wrapped ball range
BALL_ORANGE = (30, 110, 240)       # OpenCV hue ~11
LINE_HALF_WIDTH = 0.025            # m
GOAL_DEPTH = 0.45                  # m behind the goal line
SUB = 4                            # subsamples per pixel side for the ball
WINDOW_STRIDE = 4                  # px: grid on which the ball's window is searched
TEXEL = 0.01                       # m: floor texture resolution
TEX_BORDER = 3.0                   # m of grey floor drawn around the arena


@dataclass(frozen=True)
class Optics:
    blur_sigma_px: float = 0.8     # Gaussian blur of the lens
    noise_sigma: float = 3.0       # sensor noise, 8-bit levels (1 sigma)
    body_top: float = 0.2          # m: top of the robot's body
    camera_radius_px: float = 30.0  # the camera's own reflection at the centre
    rim_px: float = 252.0          # mirror rim: black beyond
    light: tuple = (0.3, 0.2, 1.0)  # direction towards the light, robot frame (fwd, left, up)
    ambient: float = 0.35


@dataclass(frozen=True)
class Scene:
    pose: tuple                    # robot (x, y, phi), the paper's phi (0 faces +y)
    ball: tuple | None             # ball centre on the floor (x, y), None: no ball
    arena: tuple = (8.0, 6.0)
    goal_a: tuple = (-4.0, -1.0)
    goal_b: tuple = (-4.0, 1.0)
    exposure: float = 1.0          # gain applied to the scene radiance


@dataclass
class Truth:
    in_view: bool                  # the ball's centroid lies in [radius_min_px, radius_max_px]
    bearing_deg: float | None
    radius_px: float | None
    distance_m: float | None
    hidden_fraction: float = 0.0   # of the sphere's image behind the body, the camera or the mask


@dataclass
class OmniRenderer:
    calib: Calibration
    optics: Optics = field(default_factory=Optics)
    body: Body = field(default_factory=Body)
    ball_model: BallModel = field(default_factory=BallModel)
    size: tuple = SIZE

    def __post_init__(self):
        cols, rows = self.size
        self.mirror = self.calib.mirror(rows)
        vv, uu = np.mgrid[0:rows, 0:cols].astype(np.float64)
        rho, b = self._polar(uu, vv)
        self.rho = rho
        alpha = 0.5 * np.pi * rho / self.mirror.rho_h
        below = alpha < 0.5 * np.pi - 1e-3
        D = self.mirror.h * np.tan(np.where(below, alpha, 0.0))
        self.ground_f = (D * np.cos(b)).astype(np.float32)
        self.ground_l = (D * np.sin(b)).astype(np.float32)
        self._tex_key = None
        self._palette = np.array([FLOOR_GREY, FIELD_GREEN, FIELD_GREEN_2, LINE_WHITE, GOAL_BLUE],
                                 np.float32)
        o = self.optics
        Dt = (self.mirror.h - o.body_top) * np.tan(np.where(below, alpha, 0.0))
        ft, lt = Dt * np.cos(b), Dt * np.sin(b)
        bd = self.body
        self.on_body = below & (ft <= bd.front) & (ft >= -bd.back) & (np.abs(lt) <= bd.half_width)
        self.camera = rho < o.camera_radius_px
        self.marker = (rho > 0.5 * o.camera_radius_px) & (rho < 0.7 * o.camera_radius_px)
        self.below = below
        self.wall = ~below & (rho <= o.rim_px)
        self.dirs = self._dirs(alpha, b)
        self._coarse_dirs = np.ascontiguousarray(self.dirs[::WINDOW_STRIDE, ::WINDOW_STRIDE])
        # what does not depend on the pose: body top, walls, outside the rim, the camera
        fixed = np.zeros(rho.shape + (3,), np.float32)
        fixed[self.on_body] = BODY_GREY
        fixed[self.wall] = WALL_GREY
        fixed[self.camera] = CAMERA_DARK
        fixed[self.marker] = MARKER_RED
        self._fixed = self.on_body | ~below | self.camera
        self._fixed_img = fixed

    def _polar(self, u, v):
        """Image radius and bearing (rad, robot frame) of pixel positions."""
        c = self.calib
        du, dv = u - c.center[0], c.center[1] - v
        th = np.arctan2(dv, du)
        fwd = math.radians(c.forward_deg)
        b = fwd - th if c.mirrored else th - fwd
        return np.hypot(du, dv), b

    @staticmethod
    def _dirs(alpha, b):
        """Unit ray directions (fwd, left, up) in the robot frame."""
        s = np.sin(alpha)
        return np.stack([s * np.cos(b), s * np.sin(b), -np.cos(alpha)], axis=-1)

    def _labels(self, scene: Scene, wx, wy) -> np.ndarray:
        """Floor material (index into the palette) at world points (wx, wy)."""
        W, H = scene.arena
        ax, ay = np.abs(wx), np.abs(wy)
        inside = (ax <= W / 2) & (ay <= H / 2)
        stripe = (np.floor(wx * 2).astype(np.int32) & 1).astype(np.uint8)    # 0.5 m stripes
        label = np.where(inside, 1 + stripe, 0).astype(np.uint8)
        lw = LINE_HALF_WIDTH
        lines = inside & ((ax >= W / 2 - 2 * lw) | (ay >= H / 2 - 2 * lw) | (ax <= lw)
                          | (np.abs(np.hypot(wx, wy) - 0.75) <= lw))
        label[lines] = 3
        a, bb = np.asarray(scene.goal_a, float), np.asarray(scene.goal_b, float)
        k = 0 if abs(a[0] - bb[0]) < 1e-9 else 1      # the goal line is x = const or y = const
        line = a[k]
        lo, hi = sorted((a[1 - k], bb[1 - k]))
        w = (wx, wy)
        depth = np.sign(line) * (w[k] - line)
        goal = (depth >= 0) & (depth <= GOAL_DEPTH) & (w[1 - k] >= lo) & (w[1 - k] <= hi)
        label[goal] = 4
        return label

    def _texture(self, scene: Scene):
        """Top-down floor texture (TEXEL m per texel) of the arena and its surroundings."""
        key = (tuple(scene.arena), tuple(scene.goal_a), tuple(scene.goal_b))
        if self._tex_key != key:
            W, H = scene.arena
            x0, y0 = -W / 2 - TEX_BORDER, -H / 2 - TEX_BORDER
            nx, ny = int(math.ceil((W + 2 * TEX_BORDER) / TEXEL)), int(math.ceil((H + 2 * TEX_BORDER) / TEXEL))
            wy, wx = np.mgrid[0:ny, 0:nx].astype(np.float64)
            lab = self._labels(scene, x0 + wx * TEXEL, y0 + wy * TEXEL)
            self._tex = self._palette[lab].astype(np.uint8)
            self._tex_key, self._tex_origin = key, (x0, y0)
        return self._tex, self._tex_origin

    def _floor(self, scene: Scene, f, l) -> np.ndarray:
        """Floor colour (BGR float32) at robot-frame floor points (f, l): the texture
        sampled bilinearly (cv2.remap) at their world positions."""
        import cv2
        tex, (x0, y0) = self._texture(scene)
        x, y, phi = scene.pose
        s, c = np.float32(math.sin(phi) / TEXEL), np.float32(math.cos(phi) / TEXEL)
        mx = np.float32((x - x0) / TEXEL) - f * s - l * c
        my = np.float32((y - y0) / TEXEL) + f * c - l * s
        out = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=FLOOR_GREY)
        return out.astype(np.float32)

    def _ball_rel(self, scene: Scene):
        """Ball centre relative to the viewpoint, robot frame (fwd, left, up)."""
        x, y, phi = scene.pose
        dx, dy = scene.ball[0] - x, scene.ball[1] - y
        f = -dx * math.sin(phi) + dy * math.cos(phi)
        l = -dx * math.cos(phi) - dy * math.sin(phi)
        return np.array([f, l, self.ball_model.radius - self.mirror.h])

    def _hit_ball(self, d, c):
        """Ray parameter of the first ball hit (inf where missed) for unit rays d."""
        r = self.ball_model.radius
        dc = d @ c
        disc = dc * dc - (c @ c - r * r)
        ok = disc >= 0
        t = np.where(ok, dc - np.sqrt(np.where(ok, disc, 0.0)), np.inf)
        return np.where(t > 0, t, np.inf)

    def _ball_window(self, c):
        """Pixel box (v0, v1, u0, u1) holding the whole sphere's image, or None."""
        cn = np.linalg.norm(c)
        r = self.ball_model.radius
        cos_lim = math.cos(math.asin(min(1.0, r / cn)) + 0.02)
        st = WINDOW_STRIDE      # a coarse grid of rays, then the box grown by one stride
        hit = (self._coarse_dirs @ (c / cn)) > cos_lim
        if not hit.any():
            return None
        vs, us = np.nonzero(hit)
        rows, cols = self.rho.shape
        return (max(0, st * (vs.min() - 1)), min(rows, st * (vs.max() + 1) + 1),
                max(0, st * (us.min() - 1)), min(cols, st * (us.max() + 1) + 1))

    def render(self, scene: Scene, seed: int) -> tuple[np.ndarray, Truth]:
        """(BGR uint8 image, ground truth) of one frame."""
        import cv2
        o = self.optics
        img = self._floor(scene, self.ground_f, self.ground_l)
        np.copyto(img, self._fixed_img, where=self._fixed[..., None])
        truth = Truth(False, None, None, None)
        if scene.ball is not None:
            truth = self._draw_ball(img, scene)
        img *= np.float32(scene.exposure)
        if o.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), o.blur_sigma_px)
        noise = np.empty_like(img)
        cv2.setRNGSeed(int(seed) & 0x7FFFFFFF)     # OpenCV's per-thread RNG: fast, seeded
        cv2.randn(noise, 0.0, float(o.noise_sigma))
        img += noise
        return np.clip(np.rint(img), 0, 255).astype(np.uint8), truth

    def _draw_ball(self, img, scene: Scene) -> Truth:
        c = self._ball_rel(scene)
        x, y, phi = scene.pose
        D = math.hypot(scene.ball[0] - x, scene.ball[1] - y)
        bearing = math.degrees(math.atan2(scene.ball[1] - y, scene.ball[0] - x) - (phi + math.pi / 2))
        bearing = (bearing + 180.0) % 360.0 - 180.0
        bearing = 180.0 if bearing == -180.0 else bearing
        win = self._ball_window(c)
        if win is None:
            return Truth(False, bearing, None, D)
        v0, v1, u0, u1 = win
        n = SUB
        off = (np.arange(n) + 0.5) / n - 0.5
        vv, uu = np.mgrid[v0:v1, u0:u1].astype(np.float64)
        su = (uu[..., None, None] + off[None, None, None, :]).repeat(n, axis=2)
        sv = (vv[..., None, None] + off[None, None, :, None]).repeat(n, axis=3)
        rho, b = self._polar(su, sv)
        alpha = 0.5 * np.pi * rho / self.mirror.rho_h
        d = self._dirs(alpha, b)
        t = self._hit_ball(d, c)
        hit = np.isfinite(t) & (alpha < 0.5 * np.pi)
        if not hit.any():
            return Truth(False, bearing, None, D)
        # the whole sphere's image: its centroid is the truth
        cu, cv = su[hit].mean(), sv[hit].mean()
        radius = math.hypot(cu - self.calib.center[0], cv - self.calib.center[1])
        # what the camera sees of it: the body's top in front, the camera's reflection
        o = self.optics
        Dt = (self.mirror.h - o.body_top) * np.tan(np.minimum(alpha, 0.5 * np.pi - 1e-3))
        ft, lt = Dt * np.cos(b), Dt * np.sin(b)
        bd = self.body
        t_body = np.where((ft <= bd.front) & (ft >= -bd.back) & (np.abs(lt) <= bd.half_width),
                          (self.mirror.h - o.body_top) / np.cos(np.minimum(alpha, 0.5 * np.pi - 1e-3)),
                          np.inf)
        seen = hit & (t < t_body) & (rho >= o.camera_radius_px)
        masked = seen & (rho < self.calib.mask_radius_px)
        hidden = 1.0 - (seen.sum() - masked.sum()) / hit.sum()
        p = np.where(hit, t, 0.0)[..., None] * d - c   # hit point relative to the ball centre
        nrm = p / self.ball_model.radius
        L = np.asarray(o.light, float)
        L = L / np.linalg.norm(L)
        shade = o.ambient + (1 - o.ambient) * np.clip(nrm @ L, 0.0, None)
        col = np.where(seen[..., None], shade[..., None] * np.asarray(BALL_ORANGE, float), 0.0)
        cover = seen.mean(axis=(2, 3))
        ball_col = col.sum(axis=(2, 3)) / (n * n)
        win_img = img[v0:v1, u0:u1]
        win_img[...] = win_img * (1 - cover[..., None]) + ball_col
        in_view = self.calib.radius_min_px <= radius <= self.calib.radius_max_px
        return Truth(bool(in_view), bearing, radius, D, float(hidden))
