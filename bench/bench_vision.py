"""Benchmark: ball detection accuracy and speed on rendered omni frames (640x480).

Sets (pyruntime/vision_eval.py, seed 2026): ``ring`` (ball anywhere in the visible ring,
exposure 0.7-1.4), ``empty`` (no ball: false detections), and the hard cases ``edge``
(centroid within 4 px of radius_max_px), ``mask`` (ball touching the robot's front, partly
behind the body and the mask), ``exposure`` (gains 0.45 and 2.2).  Errors are against the
renderer's ground truth: bearing of the ball's centre, centroid radius of the whole
sphere's image, floor distance.  Time per frame is the detector alone (one OpenCV thread),
rendering excluded: wall time (the target) and the thread's CPU time (less sensitive to
the other jobs on a loaded machine).  Frame counts scale with BENCH_FRAMES
(default 1000 for ring and empty, 100 per hard case).  Writes bench/results/vision.json.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "bench" / "results" / "vision.json"
TARGETS = {"bearing_err_p50_deg": 0.5, "bearing_err_p95_deg": 1.5, "radius_err_p50_px": 1.0,
           "detection_rate_min": 0.99, "false_rate_max": 0.001, "detect_ms_median": 5.0}


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT))
    import cv2
    from pyruntime.render_omni import OmniRenderer
    from pyruntime.vision import BallDetector, load_calibration
    from pyruntime.vision_eval import run_set, summary
    cv2.setNumThreads(1)
    n = int(os.environ.get("BENCH_FRAMES", "1000"))
    calib = load_calibration(ROOT / "robots" / "omni-calib.toml")
    rend, det = OmniRenderer(calib), BallDetector(calib)
    sets = {}
    t0 = time.perf_counter()
    for kind, count in (("ring", n), ("empty", n), ("edge", max(10, n // 10)),
                        ("mask", max(10, n // 10)), ("exposure", max(10, n // 10))):
        sets[kind] = summary(run_set(rend, det, kind, count, seed=2026))
        print(f"  {kind}: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                        for k, v in sets[kind].items() if v is not None), flush=True)
    r, e = sets["ring"], sets["empty"]
    met = {"bearing_err_p50_deg": r["bearing_err_p50_deg"] <= TARGETS["bearing_err_p50_deg"],
           "bearing_err_p95_deg": r["bearing_err_p95_deg"] <= TARGETS["bearing_err_p95_deg"],
           "radius_err_p50_px": r["radius_err_p50_px"] <= TARGETS["radius_err_p50_px"],
           "detection_rate": r["detection_rate"] >= TARGETS["detection_rate_min"],
           "false_rate": e["false_rate"] <= TARGETS["false_rate_max"],
           "detect_ms_median": r["detect_ms_median"] <= TARGETS["detect_ms_median"]}
    out = {"benchmark": "ball detection on rendered 640x480 omni frames vs ground truth "
                        "(robots/omni-calib.toml; pyruntime/render_omni.py, vision_eval.py)",
           "opencv": cv2.__version__, "load_average": list(os.getloadavg()),
           "wall_s": time.perf_counter() - t0, "targets": TARGETS, "met": met, "sets": sets}
    RESULT.parent.mkdir(exist_ok=True)
    RESULT.write_text(json.dumps(out, indent=2) + "\n")
    print(f"  targets met: {met}\n  wrote {RESULT.relative_to(ROOT)}")
    return 0
