"""Ball detection in the omni image: calibration contract, conventions, accuracy on rendered
frames (thresholds of the accuracy targets: bearing median <= 0.5 deg and p95 <= 1.5 deg,
radius median <= 1 px, detection >= 99 % in the ring, false detections <= 0.1 %), the hard
cases, the detect CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from pyruntime.cli import main  # noqa: E402
from pyruntime.render_omni import OmniRenderer, Scene  # noqa: E402
from pyruntime.sensors import VisionModel  # noqa: E402
from pyruntime.vision import (BallDetector, CalibrationError, load_calibration,  # noqa: E402
                              parse_calibration)
from pyruntime.vision_eval import run_set, scenes, summary  # noqa: E402
from pyruntime.world import BallModel  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CALIB = ROOT / "robots" / "omni-calib.toml"
EXAMPLE = {"center": [320.0, 240.0], "radius_min_px": 90.0, "radius_max_px": 220.0,
           "hsv_lo": [172, 110, 25], "hsv_hi": [28, 255, 255]}
REQUIRED = ("center", "radius_min_px", "radius_max_px", "hsv_lo", "hsv_hi")


@pytest.fixture(scope="module")
def calib():
    return load_calibration(CALIB)


@pytest.fixture(scope="module")
def rend(calib):
    return OmniRenderer(calib)


@pytest.fixture(scope="module")
def det(calib):
    return BallDetector(calib)


# --- calibration contract ------------------------------------------------------------------

def test_example_calibration_has_the_contract_keys(calib):
    assert calib.center == (320.0, 240.0)
    assert (calib.radius_min_px, calib.radius_max_px, calib.mask_radius_px) == (90.0, 220.0, 85.0)
    assert calib.hsv_lo[0] > calib.hsv_hi[0]          # the orange/red range wraps through 0
    assert (calib.forward_deg, calib.mirrored) == (90.0, False)


def test_defaults_scale_the_mirror_model_to_the_image():
    c = parse_calibration(dict(EXAMPLE))
    assert (c.mask_radius_px, c.forward_deg, c.mirrored) == (0.0, 90.0, False)
    m = c.mirror(480)       # sensors.Mirror: h = 0.6 m, rho_h = 120 px at 240 rows
    assert (m.h, m.rho_h) == (0.6, 240.0)
    # sensors.py's known pair, scaled: rho_h / 2 sees the floor at D = h (no ball radius)
    assert float(m.distance(120.0)) == pytest.approx(0.6, rel=1e-12)


@pytest.mark.parametrize("key", REQUIRED)
def test_missing_key_is_one_line_exit_2(tmp_path, key, capsys):
    data = {k: v for k, v in EXAMPLE.items() if k != key}
    f = tmp_path / "c.toml"
    f.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in data.items()) + "\n")
    img = tmp_path / "i.png"
    cv2.imwrite(str(img), np.zeros((480, 640, 3), np.uint8))
    out = tmp_path / "o.json"
    assert main(["detect", str(img), "--calib", str(f), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"missing key {key!r}" in err
    assert not out.exists()


@pytest.mark.parametrize("change, word", [
    ({"hsv_lo": [180, 110, 25]}, "hsv_lo[0]"),
    ({"hsv_hi": [28, 255, 256]}, "hsv_hi[2]"),
    ({"hsv_lo": [172, 110.5, 25]}, "hsv_lo[1]"),
    ({"hsv_lo": [172, 200, 25], "hsv_hi": [28, 100, 255]}, "empty s range"),
    ({"radius_min_px": 220.0}, "radius_min_px"),
    ({"radius_max_px": -1.0}, "radius_max_px"),
    ({"mask_radius_px": 230.0}, "mask_radius_px"),
    ({"center": [320.0]}, "center"),
    ({"center": [320.0, "x"]}, "center[1]"),
    ({"mirrored": "yes"}, "mirrored"),
    ({"forward_deg": 400.0}, "forward_deg"),
    ({"mirror_height_m": 0.0}, "mirror_height_m"),
    ({"rho_horizon_px": 200.0}, "rho_horizon_px"),
    ({"colour": "orange"}, "unknown key"),
])
def test_implausible_values_are_rejected(change, word):
    with pytest.raises(CalibrationError, match=None) as e:
        parse_calibration({**EXAMPLE, **change}, "c.toml")
    msg = str(e.value)
    assert word in msg and "\n" not in msg and msg.startswith("c.toml: ")


# --- conventions on synthetic images (expected values by hand) ------------------------------

ORANGE = (30, 110, 240)     # BGR, OpenCV hue ~11


def _disk(u, v, colour=ORANGE, r=6):
    img = np.full((480, 640, 3), 90, np.uint8)
    cv2.circle(img, (u, v), r, colour, -1)
    return img


@pytest.mark.parametrize("fwd, mirrored, uv, bearing", [
    (90.0, False, (320, 100), 0.0),      # image up = forward
    (90.0, False, (180, 240), 90.0),     # image left = robot's left (CCW)
    (90.0, False, (460, 240), -90.0),
    (90.0, False, (320, 380), 180.0),    # straight behind: +180, never -180
    (90.0, True, (180, 240), -90.0),     # a mirrored image flips the sense
    (0.0, False, (460, 240), 0.0),       # forward = +u
    (0.0, False, (320, 100), 90.0),      # v points up
    (-90.0, True, (320, 100), 180.0),
])
def test_bearing_convention(fwd, mirrored, uv, bearing):
    c = parse_calibration({**EXAMPLE, "forward_deg": fwd, "mirrored": mirrored})
    d = BallDetector(c).detect(_disk(*uv))
    assert d.found
    assert d.bearing_deg == pytest.approx(bearing, abs=1e-6)
    assert d.radius_px == pytest.approx(140.0, abs=1e-6)
    assert -180.0 < d.bearing_deg <= 180.0


def test_hue_range_wraps_through_zero():
    red = (20, 20, 210)                                        # hue ~0 (179 side after noise)
    wrap = parse_calibration({**EXAMPLE, "hsv_lo": [172, 110, 25], "hsv_hi": [28, 255, 255]})
    plain = parse_calibration({**EXAMPLE, "hsv_lo": [1, 110, 25], "hsv_hi": [28, 255, 255]})
    img = _disk(320, 100, colour=(40, 0, 200))                 # hue 176
    assert BallDetector(wrap).detect(img).found
    assert not BallDetector(plain).detect(img).found
    assert BallDetector(wrap).detect(_disk(320, 100, colour=red)).found
    # the wrapped range is 172..179 and 0..28, not 28..172: green and blue stay out
    for bgr in ((40, 140, 50), (170, 80, 20)):
        assert not BallDetector(wrap).detect(_disk(320, 100, colour=bgr)).found


def test_ring_and_mask(calib, det, rend):
    assert not det.detect(_disk(320, 240 - 60)).found            # inside the self-mask
    assert not det.detect(_disk(320, 240 - 230, r=4)).found      # beyond radius_max_px
    # the camera mast's red marker is in the ball's hue range: only the mask hides it
    img, truth = rend.render(Scene((0.0, 0.0, 0.0), None), seed=5)
    assert truth.radius_px is None and not det.detect(img).found
    seg = det.segment(img)                      # nothing of the self-image survives the mask
    v0, v1, u0, u1 = det.roi
    vv, uu = np.mgrid[v0:v1, u0:u1]
    assert not seg[np.hypot(uu - 320.0, vv - 240.0) < calib.mask_radius_px].any()
    # a far ball (blob ~90 px) is found although the marker (~700 px) is bigger
    far, t = rend.render(Scene((0.0, 0.0, 0.0), (-2.0, 2.6)), seed=5)
    assert t.in_view and det.detect(far).found
    bare = BallDetector(replace(calib, mask_radius_px=0.0, radius_min_px=0.0))
    assert bare.detect(img).found and bare.detect(img).radius_px < 25


# --- renderer ------------------------------------------------------------------------------

def test_render_is_deterministic_from_the_seed(rend):
    sc = Scene((0.3, -0.2, 0.4), (1.0, 0.5), exposure=1.2)
    a, ta = rend.render(sc, seed=11)
    b, tb = rend.render(sc, seed=11)
    c, _ = rend.render(sc, seed=12)
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b) and ta == tb
    assert not np.array_equal(a, c)


def test_small_ball_truth_is_the_image_of_its_centre(calib):
    """The truth centroid of a tiny sphere tends to the mirror image of its centre,
    rho = rho_h atan(D / (h - r)) / (pi/2) (sensors.Mirror at the centre's height)."""
    r = 0.004
    rend = OmniRenderer(calib, ball_model=BallModel(radius=r))
    m = calib.mirror(480)
    for D, b in ((0.6, 30.0), (1.5, -100.0), (3.0, 170.0)):
        pose = (0.0, 0.0, 0.0)
        a = math.pi / 2 + math.radians(b)
        _, t = rend.render(Scene(pose, (D * math.cos(a), D * math.sin(a))), seed=0)
        rho = m.rho_h * math.atan(D / (m.h - r)) / (math.pi / 2)
        assert t.radius_px == pytest.approx(rho, abs=0.05)
        assert t.bearing_deg == pytest.approx(b, abs=1e-9)


def test_detection_agrees_with_the_simulators_camera(rend, det, calib):
    """Bearing as sensors.VisionModel.measure gives it (noise-free), distance within the
    ring's pixel resolution: one px of radius is dD = (h - r) pi/2/rho_h / cos^2."""
    vm = VisionModel()
    for sc in scenes(rend, "ring", 10, seed=3):
        d = det.detect(rend.render(sc, seed=1)[0])
        meas = vm.measure(sc.pose, sc.ball, None)
        b_sim = math.degrees(meas[0])
        assert d.found
        assert abs((d.bearing_deg - b_sim + 180) % 360 - 180) <= 1.5
        D = math.hypot(sc.ball[0] - sc.pose[0], sc.ball[1] - sc.pose[1])
        m = calib.mirror(480)
        alpha = math.atan(D / (m.h - 0.11))
        per_px = (m.h - 0.11) * (math.pi / 2 / m.rho_h) / math.cos(alpha) ** 2
        if d.radius_px > 130:   # clear of the body (partly hidden balls: see below)
            assert abs(calib.ball_distance(d.radius_px, 480) - D) <= 1.0 * per_px


# --- accuracy on rendered frames --------------------------------------------------------------

def test_accuracy_in_the_ring(rend, det):
    s = summary(run_set(rend, det, "ring", 120, seed=101))
    assert s["in_ring"] == 120
    assert s["detection_rate"] >= 0.99
    assert s["bearing_err_p50_deg"] <= 0.5
    assert s["bearing_err_p95_deg"] <= 1.5
    assert s["radius_err_p50_px"] <= 1.0


def test_no_false_detections_without_a_ball(rend, det):
    s = summary(run_set(rend, det, "empty", 100, seed=102))
    assert s["ball_free"] == 100 and s["false_rate"] <= 0.001


@pytest.mark.parametrize("kind", ["edge", "exposure"])
def test_hard_cases_meet_the_ring_targets(rend, det, kind):
    recs = run_set(rend, det, kind, 12, seed=103)
    s = summary(recs)
    assert s["detection_rate"] == 1.0
    assert s["bearing_err_p95_deg"] <= 1.5 and s["radius_err_p50_px"] <= 1.0


def test_ball_partly_behind_the_mask(rend, det, calib):
    """Touching the robot's front: part of it behind the body and the mask.  Still found;
    the circular mask cuts radially, so the bearing keeps the ring's bound; the centroid of
    what is left can only move outwards (radius >= truth - 1 px)."""
    recs = run_set(rend, det, "mask", 12, seed=104)
    assert all(r["truth"]["hidden_fraction"] > 0.1 for r in recs)
    assert all(r["found"] for r in recs)
    assert max(r["bearing_err_deg"] for r in recs) <= 1.5
    assert all(r["radius_px"] >= r["truth"]["radius_px"] - 1.0 for r in recs)


# --- detect CLI -----------------------------------------------------------------------------

def test_detect_cli_json_and_annotations(tmp_path, rend, capsys):
    a, ta = rend.render(Scene((0.0, 0.0, 0.0), (0.5, 1.0)), seed=2)
    b, _ = rend.render(Scene((0.0, 0.0, 0.0), None), seed=2)
    cv2.imwrite(str(tmp_path / "a.png"), a)
    cv2.imwrite(str(tmp_path / "b.png"), b)
    (tmp_path / "ann").mkdir()
    out = tmp_path / "o.json"
    files = [str(tmp_path / "a.png"), str(tmp_path / "b.png")]
    assert main(["detect", *files, "--calib", str(CALIB), "--json", str(out),
                 "--annotate", str(tmp_path / "ann")]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and "no ball" in lines[1] and "bearing" in lines[0]
    recs = json.loads(out.read_text())
    assert [set(r) for r in recs] == [{"file", "found", "bearing_deg", "radius_px"}] * 2
    assert recs[0]["found"] and abs(recs[0]["bearing_deg"] - ta.bearing_deg) <= 0.5
    assert recs[1] == {"file": files[1], "found": False, "bearing_deg": None, "radius_px": None}
    assert sorted(p.name for p in (tmp_path / "ann").iterdir()) == ["a.png", "b.png"]


def test_detect_cli_bad_image_writes_nothing(tmp_path, capsys):
    good = tmp_path / "a.png"
    cv2.imwrite(str(good), _disk(320, 100))
    bad = tmp_path / "b.png"
    bad.write_bytes(b"not an image")
    out = tmp_path / "o.json"
    assert main(["detect", str(good), str(bad), "--calib", str(CALIB), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "b.png" in err
    assert not out.exists()
