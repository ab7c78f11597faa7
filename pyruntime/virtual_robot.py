"""The virtual robot: host-built firmware + plant + ball, a serial port and a camera stream.

``python -m pyruntime virtual-robot [--scenario NAME | --scenario-file F] [--speed F]``

* Firmware: the host build of firmware/ (fw_adapter.HostFirmware), the whole application
  at the current rate (``wmr_fw_tick_io``): link, watchdog, motion loop, current loop.
* Plant (the motor plant of plant.py, split by rate): per current period the armature
  current follows L di/dt = V - R i - Ke N omega exactly (V = duty x V_bus and omega held
  over the 0.1 ms), per motion period the rigid body (generated ``dynamics``, plant.ideal_step)
  integrates with the mean torque N Kt i of its current periods.  The split keeps the loop
  in Python at wall-clock speed; omega is held over one motion period (1 ms, against a
  mechanical time constant of ~0.1 s).  The ball: world.ball_step per motion period.
* Serial: the firmware's link on a pseudo-terminal (raw; the line's 115200 baud are not
  modelled); its path is printed as ``serial: PATH``.
* Camera: omni frames rendered (render_omni) at ``camera_hz`` of simulated time, JPEG,
  MJPEG over HTTP on 127.0.0.1 (camera_stream), printed as ``camera: URL``.  A frame that
  takes longer to render than its period is skipped (as a camera drops frames).  Exposure
  varies as ``exposure_at``: log-sinusoidally between ``--exposure LO:HI`` (default 0.7:1.4,
  the accuracy benchmark's range) with a period of EXPOSURE_PERIOD_S of simulated time.
* Time: wall clock divided by ``--speed`` (0.25 runs four times slower than real time).
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import sys
import threading
import time
import tty
from pathlib import Path

import numpy as np

from pyruntime import scenarios as S
from pyruntime.pc import refuse_other_class
from pyruntime.fw_adapter import HostFirmware, frame
from pyruntime.plant import ideal_step
from pyruntime.render_omni import OmniRenderer
from pyruntime.twins import load_twins
from pyruntime.vision import load_calibration
from pyruntime.world import ball_step, make_goal
from pyruntime.render_omni import Scene
from pyruntime.camera_stream import MjpegServer
from pyruntime.fw_adapter import FirmwareError
from pyruntime.scenarios import ScenarioError
from pyruntime.vision import CalibrationError
EXIT_BAD_INPUT = 2
EXPOSURE_PERIOD_S = 7.0    # s of simulated time: a slow auto-exposure / lighting drift


def exposure_at(t: float, lo: float, hi: float) -> float:
    """The camera's gain at simulated time t: from sqrt(lo hi) up to hi, down to lo, and back."""
    mid, half = 0.5 * (math.log(lo) + math.log(hi)), 0.5 * (math.log(hi) - math.log(lo))
    return math.exp(mid + half * math.sin(2 * math.pi * t / EXPOSURE_PERIOD_S))


def register(sub) -> None:
    v = sub.add_parser("virtual-robot", help="host firmware + plant + ball on a pty, camera as MJPEG")
    g = v.add_mutually_exclusive_group()
    g.add_argument("--scenario", metavar="NAME", default=None, help="built-in ball scenario (default ball)")
    g.add_argument("--scenario-file", metavar="PATH")
    v.add_argument("--robot", default="robots/paper.toml")
    v.add_argument("--calib", default="robots/omni-calib.toml", help="camera calibration TOML")
    v.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    v.add_argument("--duration", type=float, default=None, help="s of simulated time (default: the scenario's)")
    v.add_argument("--drop-frames", type=float, default=0.0, metavar="P", help="drop this fraction of frames")
    v.add_argument("--hide-ball", metavar="T0:T1", default=None, help="no ball in the images for T0 <= t < T1")
    v.add_argument("--exposure", metavar="LO:HI", default="0.7:1.4",
                   help="camera gain range, varied slowly (default %(default)s; 1:1 constant)")
    v.add_argument("--camera-stop", type=float, default=None, metavar="T", help="the camera stops at t = T")
    v.add_argument("--start-on-link", action="store_true",
                   help="hold the clock at 0 until the first byte arrives on the serial port")
    v.add_argument("--fw-build", metavar="DIR", default=None, help="host firmware build (default build/firmware)")
    v.add_argument("--json", metavar="PATH", help="write a summary here at the end")
    v.set_defaults(run=run)


class VirtualRobot:
    def __init__(self, args):
        from derive.robot import load_robot
        import casadi as ca
        if not args.speed > 0:
            raise ValueError(f"--speed {args.speed}: must be > 0")
        if not 0 <= args.drop_frames < 1:
            raise ValueError(f"--drop-frames {args.drop_frames}: must be in [0, 1)")
        self.hide = None
        if args.hide_ball:
            try:
                self.hide = tuple(float(x) for x in args.hide_ball.split(":"))
                assert len(self.hide) == 2
            except (ValueError, AssertionError):
                raise ValueError(f"--hide-ball {args.hide_ball!r}: need T0:T1") from None
        try:
            self.exposure = tuple(float(x) for x in args.exposure.split(":"))
            assert len(self.exposure) == 2 and 0.1 <= self.exposure[0] <= self.exposure[1] <= 10
        except (ValueError, AssertionError):
            raise ValueError(f"--exposure {args.exposure!r}: need LO:HI with 0.1 <= LO <= HI <= 10") from None
        robot = load_robot(args.robot)
        refuse_other_class(robot)
        sc = (S.load_scenario_file(args.scenario_file, robot) if args.scenario_file
              else S.named(args.scenario or "ball", robot))
        if sc.kind != "ball":
            raise ValueError(f"scenario {sc.name!r} has no ball")
        self.sc, self.args = sc, args
        self.calib = load_calibration(args.calib)
        twins = load_twins(robot)
        self.fw = HostFirmware(args.fw_build, args.robot)
        m = robot.motor
        self.R, self.L, self.Ke, self.Kt, self.N, self.Vb = m["R"], m["L"], m["Ke"], m["Kt"], m["N"], m["V_bus"]
        self.dt = 1.0 / robot.rates["motion_hz"]
        self.n_sub = int(round(robot.rates["current_hz"] / robot.rates["motion_hz"]))
        self.h = self.dt / self.n_sub
        self.decay = math.exp(-self.R * self.h / self.L)
        # one CasADi call per motion period: body (plant.ideal_step), ball, next wheel speeds
        goal = make_goal(sc.goal_a, sc.goal_b, sc.arena)
        xp, tau = ca.SX.sym("xp", 7), ca.SX.sym("tau", 2)
        b, ig = ca.SX.sym("b", 4), ca.SX.sym("g")
        xn = ideal_step(twins)(xp, tau)
        bn, gn = ball_step(b, xn[0:5], self.dt, sc.arena, goal, sc.body, sc.ball_model, ig)
        self.period_fn = ca.Function("period", [xp, tau, b, ig],
                                     [ca.vertcat(xn, bn, gn, twins.wheel_speeds(xn[0:5]))])
        self.camera_hz = robot.rates["camera_hz"]
        self.render = OmniRenderer(self.calib, body=sc.body, ball_model=sc.ball_model)
        self.duration = args.duration if args.duration is not None else sc.duration
        self.xp = np.array(list(sc.x0[0]) + [0.0, 0.0])   # x, y, phi, eta1, eta2, theta_R, theta_L
        self.i = (0.0, 0.0)
        self.omega_now = (0.0, 0.0)
        self.ball = np.array(list(sc.ball_position) + list(sc.ball_velocity))
        self.in_goal, self.t_goal = 0.0, None
        q0 = sc.x0[0][0:3]
        if any(abs(v) > 0 for v in q0):   # the robot is placed at its start pose
            self.fw.rx(frame("SET_POSE", 0, q=list(q0)))
        self.modes = [(0.0, 0)]
        self.frames_served = self.frames_dropped = self.frames_skipped = 0
        self.rng = np.random.default_rng(sc.seed)

    def step(self):
        """One motion period: n_sub firmware ticks with the current, then body and ball."""
        kb = self.Ke * self.N
        bR, bL = kb * self.omega_now[0], kb * self.omega_now[1]
        iR, iL = self.i
        sR = sL = 0.0
        Vb, R, a = self.Vb, self.R, self.decay
        self.fw.set_encoders(self.xp[5:7])
        for _ in range(self.n_sub):      # plain floats: this loop runs at the current rate
            dR, dL = self.fw.tick(iR, iL)
            infR, infL = (dR * Vb - bR) / R, (dL * Vb - bL) / R
            iR, iL = infR + (iR - infR) * a, infL + (iL - infL) * a
            sR += iR
            sL += iL
        self.i = (iR, iL)
        g = self.N * self.Kt / self.n_sub
        out = np.asarray(self.period_fn(self.xp, [g * sR, g * sL], self.ball, self.in_goal)).ravel()
        self.xp, self.ball, self.in_goal, self.omega_now = out[0:7], out[7:11], float(out[11]), out[12:14]

    def run(self, serial_fd: int, server, say) -> dict:
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *a: stop.set())
        frames: queue.Queue = queue.Queue(maxsize=1)

        def renderer():
            import cv2
            k = 0
            while not stop.is_set():
                try:
                    pose, ball, exposure = frames.get(timeout=0.2)
                except queue.Empty:
                    continue
                img, _ = self.render.render(Scene(pose, ball, self.sc.arena, self.sc.goal_a,
                                                  self.sc.goal_b, exposure), seed=k)
                server.publish(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
                k += 1

        th = threading.Thread(target=renderer, name="render", daemon=True)
        th.start()
        speed = self.args.speed
        n_total = int(round(self.duration / self.dt))
        frame_every = max(1, int(round(1.0 / self.camera_hz / self.dt)))
        pending = b""
        if self.args.start_on_link:   # the camera shows the start until the PC speaks
            snap = (tuple(map(float, self.xp[0:3])), (float(self.ball[0]), float(self.ball[1])),
                    exposure_at(0.0, *self.exposure))
            while not stop.is_set() and not pending:
                try:
                    pending = os.read(serial_fd, 4096)
                except (BlockingIOError, OSError):
                    try:
                        frames.put_nowait(snap)
                    except queue.Full:
                        pass
                    time.sleep(1.0 / self.camera_hz / speed)
        wall0 = time.monotonic()
        lag_max, t = 0.0, 0.0
        mode = 0
        next_status = 1.0
        for k in range(n_total):
            if stop.is_set():
                break
            t = k * self.dt
            ahead = wall0 + t / speed - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
            else:
                lag_max = max(lag_max, -ahead)
            try:
                data = pending + os.read(serial_fd, 4096)
            except (BlockingIOError, OSError):
                data = pending
            pending = b""
            if data:
                self.fw.rx(data)
            self.step()
            out = self.fw.tx()
            if out:
                try:
                    os.write(serial_fd, out)
                except OSError:
                    pass     # nobody reads the pty yet: the bytes are lost, as on a wire
            if k % 10 == 0:
                p = self.fw.peek()
                if p["mode"] != mode:
                    mode = p["mode"]
                    self.modes.append((round(t, 4), mode))
            if self.t_goal is None and self.in_goal > 0.5:
                self.t_goal = t
            if k % frame_every == 0 and not (self.args.camera_stop is not None and t >= self.args.camera_stop):
                if self.rng.random() < self.args.drop_frames:
                    self.frames_dropped += 1
                else:
                    hidden = self.hide is not None and self.hide[0] <= t < self.hide[1]
                    ball = None if hidden else (float(self.ball[0]), float(self.ball[1]))
                    try:
                        frames.put_nowait((tuple(map(float, self.xp[0:3])), ball,
                                           exposure_at(t, *self.exposure)))
                        self.frames_served += 1
                    except queue.Full:
                        self.frames_skipped += 1    # the renderer is still busy
            if t >= next_status:
                say(f"t {t:5.1f} s  pose ({self.xp[0]:+.2f}, {self.xp[1]:+.2f}, {self.xp[2]:+.2f})  "
                    f"ball ({self.ball[0]:+.2f}, {self.ball[1]:+.2f})  mode {mode}  "
                    f"frames {self.frames_served} (dropped {self.frames_dropped}, "
                    f"renderer busy {self.frames_skipped})")
                next_status += 1.0
        stop.set()
        th.join(timeout=2)
        st = self.fw.status()
        return {"scenario": self.sc.name, "t_end": round(t, 4), "speed": speed,
                "ball_in_goal": self.in_goal > 0.5, "t_goal": self.t_goal,
                "final_state": [float(v) for v in self.xp[0:5]],
                "final_ball": [float(v) for v in self.ball[0:2]],
                "modes": self.modes, "frames_served": self.frames_served,
                "frames_dropped": self.frames_dropped, "frames_skipped": self.frames_skipped,
                "lag_max_s": lag_max,
                "firmware_status": st}


def run(args) -> int:
    from wmrio.render import write_bytes as write_atomic
    from derive.robot import RobotFileError
    try:
        if args.json and not Path(args.json).parent.is_dir():
            raise ValueError(f"{args.json}: folder {Path(args.json).parent} does not exist")
        vr = VirtualRobot(args)
    except (RobotFileError, ScenarioError, CalibrationError, FirmwareError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    server = MjpegServer()

    def say(msg):
        print(msg, flush=True)

    say(f"serial: {os.ttyname(slave)}")
    say(f"camera: {server.url}")
    try:
        summary = vr.run(master, server, say)
    finally:
        server.close()
        os.close(master)
        os.close(slave)
    msg = f"{summary['scenario']}: {summary['t_end']:.2f} s simulated"
    msg += f", ball in goal: {summary['ball_in_goal']}"
    if summary["t_goal"] is not None:
        msg += f" at t = {summary['t_goal']:.2f} s"
    say(msg)
    if args.json:
        write_atomic(args.json, (json.dumps(summary, indent=2) + "\n").encode())
    return 0
