"""Ball detection in the omni-directional camera's image (paper section 5, figs. 12, 16).

Pipeline per frame: HSV colour segmentation (hue range wraps when hsv_lo[0] > hsv_hi[0]),
the ring [mask_radius_px, radius_max_px + pad] kept (the mirror's centre and the robot's own
image masked), morphological opening then closing, external contours, the largest blob's
moments -> centroid.  Output (pyruntime's convention, sensors.VisionModel.measure):

* ``bearing_deg``: counter-clockwise from the robot's forward direction, in (-180, 180].
  In the image, forward lies at ``forward_deg`` from +u, counter-clockwise with v pointing
  up; ``mirrored = true`` flips the sense (a mirror seen from below may).
* ``radius_px``: distance from the calibrated image centre to the blob's centroid.

Pixel coordinates are OpenCV's: u = column, v = row, the centre of pixel (row i, column j)
at (u, v) = (j, i).  The ball is found when its centroid lies in the visible ring
[radius_min_px, radius_max_px].

Distance: the mirror model of sensors.Mirror, D = h tan(pi/2 rho / rho_h), for a point at
the height of the ball's centre, i.e. with h replaced by h - r_ball (the blob is the image
of a sphere, whose centroid is the image of its centre, not of its contact point).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pyruntime.sensors import Mirror
from pyruntime.world import BallModel

# The contract: key -> (required, plausibility range written beside the schema).
CALIBRATION_KEYS = {
    "center": (True, "[cx, cy] px, each in [0, 8192); inside the image (checked per image)"),
    "radius_min_px": (True, "px, 0 <= radius_min_px < radius_max_px"),
    "radius_max_px": (True, "px, radius_min_px < radius_max_px <= 8192"),
    "hsv_lo": (True, "[h, s, v] integers, h in [0, 179], s and v in [0, 255]"),
    "hsv_hi": (True, "[h, s, v] integers, h in [0, 179], s and v in [0, 255]; s_lo <= s_hi, "
                     "v_lo <= v_hi; the hue wraps through 0 when hsv_lo[0] > hsv_hi[0]"),
    "mask_radius_px": (False, "px, 0 <= mask_radius_px < radius_max_px (default 0: no mask)"),
    "forward_deg": (False, "deg, finite, in [-360, 360] (default 90: image up)"),
    "mirrored": (False, "true | false (default false)"),
    "mirror_height_m": (False, "m, 0.05 <= h <= 10 (default: sensors.Mirror h = 0.6)"),
    "rho_horizon_px": (False, "px, radius_max_px < rho_horizon_px <= 8192 (default: "
                              "sensors.Mirror rho_h = 120 px at 240 rows, scaled to the image)"),
}
REFERENCE_ROWS = 240       # sensors.Mirror's rho_h = 120 px is the horizon of a 320x240 image
MIN_AREA_PX = 12           # smallest blob taken for a ball (ring-edge ball: ~90 px at 640x480)


class CalibrationError(ValueError):
    """Missing or implausible calibration value (one-line message)."""


@dataclass(frozen=True)
class Calibration:
    center: tuple
    radius_min_px: float
    radius_max_px: float
    hsv_lo: tuple
    hsv_hi: tuple
    mask_radius_px: float = 0.0
    forward_deg: float = 90.0
    mirrored: bool = False
    mirror_height_m: float | None = None
    rho_horizon_px: float | None = None

    def mirror(self, rows: int) -> Mirror:
        """sensors.Mirror for an image of `rows` rows (defaults scaled to the image size)."""
        h = Mirror().h if self.mirror_height_m is None else self.mirror_height_m
        rho_h = (Mirror().rho_h * rows / REFERENCE_ROWS if self.rho_horizon_px is None
                 else self.rho_horizon_px)
        return Mirror(h=h, rho_h=rho_h)

    def ball_distance(self, radius_px: float, rows: int, ball_radius: float = BallModel().radius) -> float:
        """Ground distance (m) of the ball's centre seen at radius_px: sensors.Mirror at h - r."""
        m = self.mirror(rows)
        return float(Mirror(h=m.h - ball_radius, rho_h=m.rho_h).distance(radius_px))

    def bearing_deg(self, u: float, v: float) -> float:
        """Bearing (deg, CCW from forward, (-180, 180]) of image point (u, v)."""
        theta = math.degrees(math.atan2(self.center[1] - v, u - self.center[0]))
        return wrap180(self.forward_deg - theta if self.mirrored else theta - self.forward_deg)

    def image_angle_deg(self, bearing_deg: float) -> float:
        """Image angle from +u, CCW with v up, of a bearing (inverse of bearing_deg)."""
        return self.forward_deg - bearing_deg if self.mirrored else self.forward_deg + bearing_deg


def wrap180(a: float) -> float:
    """Angle in degrees wrapped into (-180, 180]."""
    w = (a + 180.0) % 360.0 - 180.0
    return 180.0 if w == -180.0 else w


def _number(path, key, v, lo, hi, lo_open=False, hi_open=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or \
            (isinstance(v, int) and not -2**63 <= v < 2**63) or not math.isfinite(v):
        raise CalibrationError(f"{path}: {key} = {v!r:.40}: not a finite number ({CALIBRATION_KEYS[key.split('[')[0]][1]})")
    if (v < lo or (lo_open and v == lo)) or (v > hi or (hi_open and v == hi)):
        raise CalibrationError(f"{path}: {key} = {v!r}: implausible ({CALIBRATION_KEYS[key.split('[')[0]][1]})")
    return float(v)


def _vector(path, key, v, n) -> list:
    if not isinstance(v, list) or len(v) != n:
        raise CalibrationError(f"{path}: {key} = {v!r}: need a list of {n} numbers "
                               f"({CALIBRATION_KEYS[key][1]})")
    return v


def parse_calibration(data: dict, path: str = "<calibration>") -> Calibration:
    """Validate a calibration table (the contract above) into a Calibration."""
    unknown = sorted(set(data) - set(CALIBRATION_KEYS))
    if unknown:
        raise CalibrationError(f"{path}: unknown key {unknown[0]!r} (keys: {', '.join(CALIBRATION_KEYS)})")
    for k, (req, rng) in CALIBRATION_KEYS.items():
        if req and k not in data:
            raise CalibrationError(f"{path}: missing key {k!r} ({rng})")
    c = _vector(path, "center", data["center"], 2)
    center = tuple(_number(path, f"center[{i}]", x, 0, 8192, hi_open=True) for i, x in enumerate(c))
    rmax = _number(path, "radius_max_px", data["radius_max_px"], 0, 8192, lo_open=True)
    rmin = _number(path, "radius_min_px", data["radius_min_px"], 0, rmax, hi_open=True)
    hsv = {}
    for k in ("hsv_lo", "hsv_hi"):
        vec = _vector(path, k, data[k], 3)
        for i, (x, top) in enumerate(zip(vec, (179, 255, 255))):
            if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x <= top:
                raise CalibrationError(f"{path}: {k}[{i}] = {x!r}: need an integer in [0, {top}] "
                                       f"({CALIBRATION_KEYS[k][1]})")
        hsv[k] = tuple(vec)
    for i, name in ((1, "s"), (2, "v")):
        if hsv["hsv_lo"][i] > hsv["hsv_hi"][i]:
            raise CalibrationError(f"{path}: hsv_lo[{i}] = {hsv['hsv_lo'][i]} > hsv_hi[{i}] = "
                                   f"{hsv['hsv_hi'][i]}: empty {name} range (only the hue wraps)")
    mask = _number(path, "mask_radius_px", data.get("mask_radius_px", 0.0), 0, rmax, hi_open=True)
    fwd = _number(path, "forward_deg", data.get("forward_deg", 90.0), -360, 360)
    mirrored = data.get("mirrored", False)
    if not isinstance(mirrored, bool):
        raise CalibrationError(f"{path}: mirrored = {mirrored!r}: need true or false")
    h = data.get("mirror_height_m")
    if h is not None:
        h = _number(path, "mirror_height_m", h, 0.05, 10)
    rho_h = data.get("rho_horizon_px")
    if rho_h is not None:
        rho_h = _number(path, "rho_horizon_px", rho_h, rmax, 8192, lo_open=True)
    return Calibration(center, rmin, rmax, hsv["hsv_lo"], hsv["hsv_hi"], mask, fwd, mirrored, h, rho_h)


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration TOML file."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as e:
        raise CalibrationError(f"{p}: cannot read ({e.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{p}: not TOML ({e})") from None
    return parse_calibration(data, str(p))


@dataclass(frozen=True)
class Detection:
    found: bool
    bearing_deg: float | None = None
    radius_px: float | None = None
    u: float | None = None
    v: float | None = None
    area_px: float = 0.0

    def record(self, file: str) -> dict:
        """The --json record: {"file", "found", "bearing_deg", "radius_px"}."""
        return {"file": file, "found": self.found, "bearing_deg": self.bearing_deg,
                "radius_px": self.radius_px}


class BallDetector:
    """HSV segmentation + morphology + contours + moments, masks cached per image size."""

    def __init__(self, calib: Calibration):
        import cv2  # the PC side's dependency; the simulator does not need it
        self.cv2 = cv2
        self.calib = calib
        self._shape = None
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        self._kernel = k
        lo, hi = calib.hsv_lo, calib.hsv_hi
        if lo[0] <= hi[0]:
            self._ranges = [(lo, hi)]
        else:   # hue wraps through 0 (red/orange near OpenCV's 180 = 0)
            self._ranges = [(lo, (179, hi[1], hi[2])), ((0, lo[1], lo[2]), hi)]
        self._ranges = [(np.array(a, np.uint8), np.array(b, np.uint8)) for a, b in self._ranges]

    def _prepare(self, shape) -> None:
        """ROI around the ring and the ring mask, for one image size."""
        rows, cols = shape[:2]
        c = self.calib
        cx, cy = c.center
        if not (0 <= cx < cols and 0 <= cy < rows):
            raise CalibrationError(f"center [{cx:g}, {cy:g}] lies outside the {cols}x{rows} image")
        # pad: a ball whose centroid is on the ring's outer edge still has its whole blob
        self.r_out = c.radius_max_px + 0.05 * c.radius_max_px + 4
        u0, u1 = max(0, int(cx - self.r_out)), min(cols, int(math.ceil(cx + self.r_out)) + 1)
        v0, v1 = max(0, int(cy - self.r_out)), min(rows, int(math.ceil(cy + self.r_out)) + 1)
        self.roi = (v0, v1, u0, u1)
        vv, uu = np.mgrid[v0:v1, u0:u1]
        r = np.hypot(uu - cx, vv - cy)
        self.ring = ((r >= c.mask_radius_px) & (r <= self.r_out)).astype(np.uint8) * 255
        self._shape = shape[:2]

    def segment(self, bgr: np.ndarray) -> np.ndarray:
        """Binary ball mask of the ROI (255 = ball colour, in the ring, after morphology)."""
        cv2 = self.cv2
        if self._shape != bgr.shape[:2]:
            self._prepare(bgr.shape)
        v0, v1, u0, u1 = self.roi
        hsv = cv2.cvtColor(bgr[v0:v1, u0:u1], cv2.COLOR_BGR2HSV)
        m = cv2.inRange(hsv, *self._ranges[0])
        if len(self._ranges) == 2:
            m = cv2.bitwise_or(m, cv2.inRange(hsv, *self._ranges[1]))
        m = cv2.bitwise_and(m, self.ring)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, self._kernel)
        return cv2.morphologyEx(m, cv2.MORPH_CLOSE, self._kernel)

    def detect(self, bgr: np.ndarray) -> Detection:
        """The ball in one BGR frame: largest blob's centroid -> bearing, radius."""
        if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
            raise ValueError("need an 8-bit BGR image")
        cv2 = self.cv2
        m = self.segment(bgr)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            return Detection(False)
        best = max(contours, key=cv2.contourArea)
        x, y, w, h = cv2.boundingRect(best)
        # the blob's own pixels (filled contour) -> pixel-set moments, not the polygon's
        blob = np.zeros((h, w), np.uint8)
        cv2.drawContours(blob, [best], -1, 255, thickness=-1, offset=(-x, -y))
        blob &= m[y:y + h, x:x + w]
        mo = cv2.moments(blob, binaryImage=True)
        if mo["m00"] < MIN_AREA_PX:
            return Detection(False)
        v0, _, u0, _ = self.roi
        u = u0 + x + mo["m10"] / mo["m00"]
        v = v0 + y + mo["m01"] / mo["m00"]
        c = self.calib
        radius = math.hypot(u - c.center[0], v - c.center[1])
        if not (c.radius_min_px <= radius <= c.radius_max_px):
            return Detection(False, u=u, v=v, area_px=mo["m00"])
        return Detection(True, c.bearing_deg(u, v), radius, u, v, mo["m00"])

    def annotate(self, bgr: np.ndarray, det: Detection) -> np.ndarray:
        """A copy of the frame with the ring, the mask, forward and the detection drawn."""
        cv2 = self.cv2
        img = bgr.copy()
        c = self.calib
        ctr = (int(round(c.center[0])), int(round(c.center[1])))
        for r, col in ((c.radius_min_px, (255, 255, 0)), (c.radius_max_px, (255, 255, 0)),
                       (c.mask_radius_px, (128, 128, 128))):
            if r > 0:
                cv2.circle(img, ctr, int(round(r)), col, 1, cv2.LINE_AA)
        a = math.radians(c.forward_deg)
        tip = (int(round(c.center[0] + c.radius_min_px * math.cos(a))),
               int(round(c.center[1] - c.radius_min_px * math.sin(a))))
        cv2.arrowedLine(img, ctr, tip, (255, 255, 255), 1, cv2.LINE_AA)
        if det.found:
            p = (int(round(det.u)), int(round(det.v)))
            cv2.drawMarker(img, p, (255, 0, 255), cv2.MARKER_CROSS, 15, 1)
            cv2.putText(img, f"{det.bearing_deg:.1f} deg {det.radius_px:.1f} px", (8, 20),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        return img
