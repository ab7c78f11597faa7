"""The PC program of fig. 13: camera -> ball detection -> two-stage behaviour -> serial link.

``python -m pyruntime pc --port PORT --camera SOURCE [--scenario NAME | --scenario-file F]
[--robot R] [--calib FILE] [--duration S] [--log FILE]``

* Frames through OpenCV's ``VideoCapture`` (a device index, a video file or a stream URL),
  stamped with ``time.monotonic()`` on arrival; TELEMETRY likewise.  The behaviour and the
  ball filter run in the robot's time (TELEMETRY tick, motion steps / motion_hz, mapped from the
  monotonic stamps by the clock rate over the last ~2 s): 1:1 on a real robot, and right for a
  virtual robot slowed by --speed.  A frame is taken as
  captured ``--latency`` s before its arrival and fused with the TELEMETRY pose of that
  instant (linear interpolation of the stamped poses): the latency compensation of the
  simulator (scenarios.run_ball: measurement of the world at capture time, fused with the
  pose of that time).  Ball position -> scenarios.BallFilter -> behaviour.TwoStage (the
  simulator's own classes) at every frame.
* Commands: SET_MODE, LYAP_SETPOINT, CT_SETPOINT, LYAP_GAINS, CT_GAINS (the robot file's
  gains, once at start) over pyserial, protocol of firmware/README.md (fw_adapter).
* HEARTBEAT from its own thread every 30 ms on a fixed schedule (the contract: <= 50 ms;
  the firmware's watchdog: 100 ms), whatever the camera does; 20 ms are left for
  scheduling delays on a loaded machine.
* ``--duration``: in the robot's time (wall time on a real robot).
* Status line at 1 Hz (with the robot's STATUS counters, asked for by GET_STATUS); ``--log`` writes one JSON line per frame.
* Ctrl-C, a camera that delivers nothing for 1 s, or no TELEMETRY for 0.5 s: SET_MODE
  idle, then close.  Exit 0 after Ctrl-C or --duration, 1 after a loss.
* Bad input (port, camera, calibration, robot, scenario): one line, exit 2, nothing sent.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from bisect import bisect_left
from pathlib import Path

import numpy as np

from pyruntime.fw_adapter import StreamDecoder
from pyruntime.fw_adapter import frame
from pyruntime.fw_adapter import STATUS, TELEMETRY, telemetry_si
from pyruntime import fw_adapter as FA
from pyruntime import scenarios as S
from pyruntime.behaviour import TwoStage
from pyruntime.classes import load_class_twins
from pyruntime.controllers import FloatController
from pyruntime.twins import GeneratedMissingError, load_twins
from pyruntime.vision import BallDetector, CalibrationError, load_calibration
EXIT_BAD_INPUT, EXIT_LOST = 2, 1
HEARTBEAT_S = 0.03        # s: <= 50 ms with 20 ms to spare for scheduling delays
CAMERA_LOSS_S = 1.0
LINK_LOSS_S = 0.5


def register(sub) -> None:
    p = sub.add_parser("pc", help="the PC program: camera, detection, behaviour, serial link")
    p.add_argument("--port", required=True, help="serial port (e.g. /dev/ttyUSB0, a pty)")
    p.add_argument("--camera", required=True, metavar="SOURCE",
                   help="VideoCapture source: device index, video file or stream URL")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scenario", metavar="NAME", default=None, help="arena and goal (default ball)")
    g.add_argument("--scenario-file", metavar="PATH")
    p.add_argument("--robot", default="robots/paper.toml")
    p.add_argument("--calib", default="robots/omni-calib.toml")
    p.add_argument("--latency", type=float, default=0.05, help="s from capture to arrival")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many s of the robot's clock (TELEMETRY)")
    p.add_argument("--link-timeout", type=float, default=LINK_LOSS_S, metavar="S",
                   help="no TELEMETRY for this long (wall s) is a link loss (default %(default)s)")
    p.add_argument("--log", metavar="FILE", help="JSON lines, one per frame")
    p.add_argument("--plot", metavar="PATH", help="PNG at the end: path (fig. 15) and ball in polar "
                                                  "coordinates, bearing vs radius px (fig. 16)")
    p.set_defaults(run=run)


class Link:
    """The serial port: one writer lock, a reader thread keeping stamped TELEMETRY."""

    def __init__(self, port: str, baud: int):
        import serial
        self.ser = serial.Serial(port, baud, timeout=0.02)
        self.lock = threading.Lock()
        self.seq = 0
        self.dec = StreamDecoder()
        self.tlm: list = []          # (t_arrival, telemetry in SI)
        self.status = None
        self.tick0 = None
        self.closed = threading.Event()
        self.error = None
        self._reader = threading.Thread(target=self._read, name="link-rx", daemon=True)
        self._reader.start()

    def send(self, name: str, **fields) -> None:
        with self.lock:
            self.seq = (self.seq + 1) & 0xFF
            self.ser.write(frame(name, self.seq, **fields))

    def _read(self):
        while not self.closed.is_set():
            try:
                data = self.ser.read(512)
            except Exception as e:      # the port went away
                self.error = f"serial: {e}"
                return
            now = time.monotonic()
            for mid, _, f in self.dec.feed(data):
                if mid == TELEMETRY:
                    if self.tick0 is None:
                        self.tick0 = f["tick"]
                    self.tlm.append((now, telemetry_si(f)))
                    del self.tlm[:-200]
                elif mid == STATUS:
                    self.status = f

    def robot_time(self, t: float, hz: float) -> float | None:
        """Robot time [s] (TELEMETRY tick / its rate hz) at monotonic time t: from the newest
        TELEMETRY, at the rate of the robot's clock against the monotonic one measured over
        the last ~2 s (1 until 0.25 s of stamps exist), so that a robot whose clock runs at
        another rate (a virtual robot at --speed) is fused in its own time.  Endpoints, not a
        fit: frames read in one burst share an arrival stamp."""
        tl = self.tlm[-100:]
        if not tl:
            return None
        # the newest frame of a burst is the one that arrived at the burst's stamp
        k = 0
        while k + 1 < len(tl) and tl[k + 1][0] == tl[0][0]:
            k += 1
        (ta, fa), (tb, fb) = tl[k], tl[-1]
        rate = (fb["tick"] - fa["tick"]) / hz / (tb - ta) if tb - ta >= 0.25 else 1.0
        return fb["tick"] / hz + rate * (t - tb)

    def robot_elapsed(self, hz: float) -> float:
        """Robot seconds between the first and the newest TELEMETRY."""
        return (self.tlm[-1][1]["tick"] - self.tick0) / hz if self.tlm else 0.0

    def pose_at(self, t: float):
        """TELEMETRY pose interpolated at monotonic time t (nearest end outside)."""
        tl = list(self.tlm)
        if not tl:
            return None
        ts = [a for a, _ in tl]
        k = bisect_left(ts, t)
        if k == 0:
            return np.array(tl[0][1]["q"])
        if k >= len(tl):
            return np.array(tl[-1][1]["q"])
        (t0, a), (t1, b) = tl[k - 1], tl[k]
        w = (t - t0) / max(t1 - t0, 1e-9)
        qa, qb = np.array(a["q"]), np.array(b["q"])
        d = qb - qa
        d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
        return qa + w * d

    def close(self):
        self.closed.set()
        self._reader.join(timeout=1)
        self.ser.close()


class Camera:
    """VideoCapture in its own thread; the newest frame with its arrival time."""

    def __init__(self, source: str):
        import cv2
        src = int(source) if source.isdigit() else source
        self.cap = cv2.VideoCapture(src)
        if not self.cap.isOpened():
            raise OSError(f"camera {source!r}: VideoCapture cannot open it")
        self.cond = threading.Condition()
        self.frame, self.t, self.n = None, time.monotonic(), 0
        self.bad = 0
        self.stop = threading.Event()
        self._th = threading.Thread(target=self._loop, name="camera", daemon=True)
        self._th.start()

    def _loop(self):
        while not self.stop.is_set():
            ok, fr = self.cap.read()
            if not ok or fr is None:
                self.bad += 1
                time.sleep(0.01)
                continue
            with self.cond:
                self.frame, self.t, self.n = fr, time.monotonic(), self.n + 1
                self.cond.notify_all()

    def next(self, seen: int, timeout: float):
        with self.cond:
            self.cond.wait_for(lambda: self.n > seen, timeout)
            return (self.frame, self.t, self.n) if self.n > seen else (None, self.t, seen)

    def close(self):
        self.stop.set()
        self._th.join(timeout=2)
        self.cap.release()


def _in_goal(ball, a, b) -> bool:
    """The ball estimate beyond the goal line, inside the mouth."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    k = 0 if abs(a[0] - b[0]) < 1e-9 else 1
    lo, hi = sorted((a[1 - k], b[1 - k]))
    return bool(np.sign(a[k]) * (ball[k] - a[k]) >= 0 and lo <= ball[1 - k] <= hi)


def refuse_other_class(robot) -> None:
    """The ball behaviour, the firmware and its link are the (2,0) class's: refuse any other
    robot in one line (before a port or a camera is opened)."""
    ctw = load_class_twins(robot)
    if ctw is not None:
        raise ValueError(f"{robot.path}: {ctw.label or 'not class (2,0)'}: the PC program, the "
                         f"firmware and the ball behaviour are the differential-drive (2,0) "
                         f"class's (docs/robot-classes.md)")


def run(args) -> int:
    from derive.robot import RobotFileError, load_robot
    link = cam = None
    try:
        calib = load_calibration(args.calib)
        robot = load_robot(args.robot)
        refuse_other_class(robot)
        sc = (S.load_scenario_file(args.scenario_file, robot) if args.scenario_file
              else S.named(args.scenario or "ball", robot))
        twins = load_twins(robot)
        for out in (args.log, args.plot):
            if out and not Path(out).parent.is_dir():
                raise ValueError(f"{out}: folder {Path(out).parent} does not exist")
        try:
            link = Link(args.port, 115200)
        except Exception as e:   # serial.SerialException and OSError: the port does not open
            raise OSError(f"port {args.port}: {e}") from None
        cam = Camera(args.camera)
    except (CalibrationError, RobotFileError, S.ScenarioError, GeneratedMissingError, ValueError,
            OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        if link:
            link.close()
        return EXIT_BAD_INPUT
    ctl = FloatController(twins)
    hz = FA.telemetry_clock_hz(robot.rates)
    det = BallDetector(calib)
    beh = TwoStage(sc.goal_a, sc.goal_b, sc.arena, sc.behaviour, sc.body, sc.ball_model.radius)
    filt = S.BallFilter()
    log = open(args.log, "w") if args.log else None
    stop_hb = threading.Event()
    history: list = []

    def heartbeat():
        """HEARTBEAT at due times HEARTBEAT_S apart (a late one does not delay the next)."""
        due = time.monotonic()
        while True:
            due += HEARTBEAT_S
            now = time.monotonic()
            due = max(due, now)          # stalled for more than a period: start again from now
            if stop_hb.wait(due - now):
                return
            try:
                link.send("HEARTBEAT")
            except Exception:
                return

    hb = threading.Thread(target=heartbeat, name="heartbeat", daemon=True)
    code, why = 0, "done"
    mode_sent = None
    g = robot.gains
    try:
        link.send("LYAP_GAINS", Kp=g["lyapunov"]["Kp"], Kd=g["lyapunov"]["Kd"])
        link.send("CT_GAINS", Kp=g["computed_torque"]["Kp"], Kd=g["computed_torque"]["Kd"])
        hb.start()
        t0 = time.monotonic()
        seen, n_frames, n_found = 0, 0, 0
        next_status = t0 + 1.0
        started = False
        while True:
            now = time.monotonic()
            if args.duration is not None and link.robot_elapsed(hz) >= args.duration:
                break
            fr, t_arr, n = cam.next(seen, timeout=0.1)
            now = time.monotonic()
            if link.error:
                code, why = EXIT_LOST, link.error
                break
            if now - (link.tlm[-1][0] if link.tlm else t0) > args.link_timeout:
                code, why = EXIT_LOST, f"link: no TELEMETRY for {args.link_timeout:g} s"
                break
            if now - max(cam.t, t0) > CAMERA_LOSS_S:
                code, why = EXIT_LOST, f"camera: no frame for {CAMERA_LOSS_S:g} s (robot stopped)"
                break
            if now >= next_status:
                tl = link.tlm[-1][1] if link.tlm else None
                q = tl["q"] if tl else [float("nan")] * 3
                print(f"t {now - t0:6.1f} s  frames {n_frames} (ball {n_found})  stage {beh.stage}  "
                      f"pose ({q[0]:+.2f}, {q[1]:+.2f}, {q[2]:+.2f})  mode {tl['mode'] if tl else '-'}  "
                      f"bad frames {cam.bad}  link corrupt frames {link.dec.corrupt_frames} "
                      f"({link.dec.dropped_bytes} bytes dropped)"
                      + (f"  robot rx_bad_crc {link.status['rx_bad_crc']} rx_bad_msg "
                         f"{link.status['rx_bad_msg']}" if link.status else ""), flush=True)
                link.send("GET_STATUS")          # STATUS comes back for the next line
                next_status += 1.0
            if fr is None:
                continue
            seen = n
            n_frames += 1
            d = det.detect(fr)
            t_cap = t_arr - args.latency
            pose = link.pose_at(t_cap)
            r_cap, r_now = link.robot_time(t_cap, hz), link.robot_time(now, hz)
            if pose is None or r_cap is None:
                continue
            rec = {"t": round(t_arr - t0, 4), "t_robot": round(r_cap, 4), "found": d.found, "bearing_deg": d.bearing_deg,
                   "radius_px": d.radius_px}
            if d.found:
                n_found += 1
                D = calib.ball_distance(d.radius_px, fr.shape[0], sc.ball_model.radius)
                a = pose[2] + math.pi / 2 + math.radians(d.bearing_deg)
                z = pose[0:2] + D * np.array([math.cos(a), math.sin(a)])
                filt.update(r_cap, z)
                rec["ball"] = [float(v) for v in z]
            if filt.p is not None:
                tl = link.tlm[-1][1]
                xhat = list(tl["q"]) + list(tl["eta"])
                if not started:
                    beh.start(r_now)
                    started = True
                ball, vel = filt.at(r_now)
                cmd = beh.update(r_now, xhat, ctl.output_point(xhat, sc.behaviour.approach_point),
                                 ctl.output_point(xhat, sc.behaviour.push_point), ball, vel,
                                 in_goal=_in_goal(ball, sc.goal_a, sc.goal_b))
                mode = _send_command(link, cmd, FA)
                if mode != mode_sent:
                    link.send("SET_MODE", mode=mode)
                    mode_sent = mode
                rec["stage"] = beh.stage
            rec["pose"] = [float(v) for v in pose]
            history.append(rec)
            if log:
                log.write(json.dumps(rec) + "\n")
    except KeyboardInterrupt:
        code, why = 0, "stopped by Ctrl-C"
    finally:
        stop_hb.set()
        try:
            link.send("SET_MODE", mode=FA.MODE_IDLE)   # motors stopped before anything closes
        except Exception:
            pass
        if hb.is_alive():
            hb.join(timeout=1)
        link.close()
        cam.close()
        if log:
            log.close()
    print(f"pc: {why}; SET_MODE idle sent; stages {[e['stage'] for e in beh.events]}", flush=True)
    if args.plot:
        from wmrio.render import write_bytes as write_atomic
        write_atomic(args.plot, _figure(history, sc))
        print(f"  wrote {args.plot}")
    return code


def _figure(history: list, sc) -> bytes:
    """Fig. 15 (robot path from TELEMETRY, ball estimates) and fig. 16 (bearing, radius px)."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1)
    P = np.array([r["pose"] for r in history]) if history else np.zeros((0, 3))
    B = np.array([r["ball"] for r in history if "ball" in r]) if history else np.zeros((0, 2))
    W, H = sc.arena
    ax.plot([-W / 2, W / 2, W / 2, -W / 2, -W / 2], [-H / 2, -H / 2, H / 2, H / 2, -H / 2], "k-", lw=1)
    ax.plot(*zip(sc.goal_a, sc.goal_b), "b-", lw=4, label="goal")
    if len(P):
        ax.plot(P[:, 0], P[:, 1], "-", label="robot (TELEMETRY)")
    if len(B):
        ax.plot(B[:, 0], B[:, 1], ".", ms=3, label="ball (camera)")
    ax.set_aspect("equal")
    ax.set_title("tracking motion (fig. 15)")
    ax.legend(loc="best", fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2, projection="polar")
    seen = [r for r in history if r["found"]]
    if seen:
        ax2.plot(np.radians([r["bearing_deg"] for r in seen]), [r["radius_px"] for r in seen], ".-", ms=3)
    ax2.set_theta_zero_location("N")       # bearing 0 = forward, counter-clockwise positive
    ax2.set_title("ball: bearing [deg], radius [px] (fig. 16)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def _send_command(link: Link, cmd, FA) -> int:
    """The behaviour's command as setpoint frames; returns the firmware mode it needs."""
    if cmd.law == "lyapunov":
        link.send("LYAP_SETPOINT", q_d=list(cmd.q_d))
        return FA.MODE_LYAPUNOV
    link.send("CT_SETPOINT", p_d=list(cmd.p_d), p_d_dot=list(cmd.p_d_dot), p_d_ddot=[0.0, 0.0])
    return FA.MODE_COMPUTED_TORQUE if cmd.point == "caster" else FA.MODE_COMPUTED_TORQUE_FRONT
