"""Sub-commands of the PC side: ``detect`` (ball detection in omni-camera images).

``register(sub)`` adds them to pyruntime's CLI; each sets ``args.run``, which returns the
exit code.  Bad input (calibration, unreadable image, missing output folder): one line on
stderr, exit 2, nothing written.  Outputs are built in memory and written atomically.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pyruntime import pc, virtual_robot
from pyruntime.vision import BallDetector, CalibrationError, load_calibration
EXIT_BAD_INPUT = 2
DEFAULT_CALIB = "robots/omni-calib.toml"


def register(sub) -> None:
    """Add the sub-commands to an argparse sub-parser set."""
    d = sub.add_parser("detect", help="find the ball in omni-camera images (one line per image)")
    d.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG, ...)")
    d.add_argument("--calib", metavar="FILE", default=DEFAULT_CALIB,
                   help="camera calibration TOML (default %(default)s)")
    d.add_argument("--json", metavar="OUT",
                   help='write [{"file", "found", "bearing_deg", "radius_px"}] here')
    d.add_argument("--annotate", metavar="DIR", help="write each image with the detection drawn into DIR")
    d.set_defaults(run=run_detect)
    virtual_robot.register(sub)
    pc.register(sub)


def run_detect(args) -> int:
    """python -m pyruntime detect IMAGE... [--calib FILE] [--json OUT] [--annotate DIR]."""
    from wmrio.render import write_bytes as write_atomic
    try:
        import cv2
        import numpy as np
        calib = load_calibration(args.calib)
        for p in ([args.json] if args.json else []):
            if not Path(p).parent.is_dir():
                raise CalibrationError(f"{p}: folder {Path(p).parent} does not exist")
        if args.annotate and not Path(args.annotate).is_dir():
            raise CalibrationError(f"{args.annotate}: not a folder")
        det = BallDetector(calib)
        lines, records, blobs = [], [], []
        for f in args.images:
            try:   # read the bytes ourselves: cv2.imread logs a warning of its own
                raw = np.frombuffer(Path(f).read_bytes(), np.uint8)
            except OSError as e:
                raise CalibrationError(f"{f}: cannot read ({e.strerror})") from None
            img = cv2.imdecode(raw, cv2.IMREAD_COLOR) if raw.size else None
            if img is None:
                raise CalibrationError(f"{f}: not an image OpenCV can decode")
            d = det.detect(img)
            records.append(d.record(f))
            if d.found:
                D = calib.ball_distance(d.radius_px, img.shape[0])
                lines.append(f"{f}: ball at bearing {d.bearing_deg:.2f} deg, radius {d.radius_px:.2f} px "
                             f"(distance {D:.2f} m)")
            else:
                lines.append(f"{f}: no ball")
            if args.annotate:
                ok, png = cv2.imencode(".png", det.annotate(img, d))
                blobs.append((Path(args.annotate) / (Path(f).stem + ".png"), png.tobytes()))
        if args.json:
            blobs.append((Path(args.json), (json.dumps(records, indent=2) + "\n").encode()))
    except (CalibrationError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for path, data in blobs:
        write_atomic(path, data)
    print("\n".join(lines))
    return 0
