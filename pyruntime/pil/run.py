"""``--controller pil``: the scenario runners' view of the PIL loop (pyruntime/pil/loop.py).

The PC side here is what the paper's PC does over the serial link, as real frames on the
image's PC UART: SET_POSE and SET_MODE at the start, the set-point (CT_SETPOINT or
LYAP_SETPOINT, Q16.16) at the camera rate, TELEMETRY read back (its pose is the
estimate logged as ``xhat``); when a TELEMETRY frame carries the link-timeout flag, SET_MODE
again (the image switched its motors off). Near the end of a run GET_STATUS, whose STATUS
reply gives the firmware's counters (deadline misses, frames received and bad).

Ball scenarios (PilBallRunner): pyruntime/scenarios.py run_ball is the PC side, as under
``c`` (camera model, ball filter, the two-stage behaviour on the TELEMETRY pose); each of
its holds (one per camera frame) sends that frame's set-point at the hold's first period,
followed by SET_MODE when the law changed (SET_MODE 3: computed torque on the front point).

Faults: ``outage=(T0, T1)`` cuts the PC link both ways over [T0, T1) s: the PC's frames
are lost, and so is what the image sends. ``byte_errors=RATE`` corrupts each byte on the
PC link with probability RATE, both ways (XOR with a random non-zero byte; numpy's
generators seeded with BYTE_ERROR_SEED for the PC's bytes and BYTE_ERROR_SEED_RX for the
image's, so a run is reproducible): the image must drop every frame hit and count it in
its STATUS, and the PC's reader (fw_adapter.StreamDecoder) drops and counts the image's frames hit.
``axis_outage=(T0, T1, axes)`` cuts the axis link of those axes over [T0, T1) s (loop.py
AxisOutage): the axis watchdog must switch the bridge off, the image count the missing
replies, and the axis come back with the next request after the window.
"""

from __future__ import annotations

import bisect
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from pyruntime import scenarios as S
from pyruntime import sil_bounds as B
from pyruntime.board import Board
from pyruntime.controllers import FloatController
from pyruntime.fw_adapter import StreamDecoder, wmr_fw
from pyruntime.interfaces import MotionRunner
from pyruntime.layout import CT_CASTER, CT_FRONT, IDLE, LYAPUNOV
from pyruntime.pil.loop import (AxisOutage, Loop, PilInputError, build_axes, check_image, check_toolchain,
                                 image_dir)
from pyruntime.pil.modloop import ModLoop, check_module_toolchain
from pyruntime.plant import current_periods
from pyruntime.twins import Twins
from pyruntime.world import ball_step
from wmrio.contract import load_manifest

FW_MODES = {LYAPUNOV: wmr_fw.MODE_LYAPUNOV, CT_CASTER: wmr_fw.MODE_COMPUTED_TORQUE,
            CT_FRONT: wmr_fw.MODE_FRONT, IDLE: wmr_fw.MODE_IDLE}
TELEMETRY, STATUS = 0x81, 0x82
BYTE_ERROR_SEED = 1       # the PC's bytes
BYTE_ERROR_SEED_RX = 2    # the image's bytes to the PC


def q16(v: float) -> int:
    """Q16.16 saturated to int32 (the PC's conversion, as sil_loop.c's q16)."""
    r = math.floor(v * 65536.0 + 0.5)
    return int(min(max(r, -2 ** 31), 2 ** 31 - 1))


class PcSide:
    """The PC's frames of one run and what it read back."""

    def __init__(self, twins: Twins, sp, q0, n: int, outage=None, byte_errors: float | None = None):
        rb = twins.robot
        self.hz = rb.rates["motion_hz"]
        self.cam = max(1, round(self.hz / rb.rates["camera_hz"]))
        self.SP = twins.layouts.setpoint
        self.sp = np.asarray(sp, float)
        self.mode = int(self.SP.get(self.sp, "mode")[0])
        self.q0 = [float(v) for v in q0]
        self.n = n
        self.outage = outage
        self.seq = 0
        self.sent = []            # (period, frame bytes) of every frame the PC sent (lost ones too)
        self.lost = 0             # frames the outage swallowed
        self.telemetry = []       # (period read, fields)
        self.status = None
        self.n_status = 0         # STATUS frames read (a GET_STATUS sent again may be answered twice)
        self.resends = 0
        self.timeout_seen = []    # periods at which a TELEMETRY with the link-timeout flag was read
        self.phi = self.q0[2]
        self.pending_mode = False
        self.byte_errors = byte_errors
        self.rng = np.random.default_rng(BYTE_ERROR_SEED)
        self.rng_rx = np.random.default_rng(BYTE_ERROR_SEED_RX)
        self.reader = StreamDecoder()         # the image's frames, as they came over the line
        self.clean = StreamDecoder(spans=True)  # with byte errors: the same bytes as sent
        self.rx_hits = []                     # offsets of the image's bytes corrupted on the line
        self.on_line = []         # (period, message id, length, bytes corrupted) of every frame on the line
        self.status_k = None      # the period at whose end the STATUS was read
        self.holds = False        # ball scenarios: the set-point changes at each hold's start
        self.hold_k = None        # the period whose start sends the current hold's set-point
        self.mode_changed = False
        self.status_every = None  # ball scenarios: GET_STATUS every this many periods (the drain)

    def hold(self, k: int, sp) -> None:
        """A new hold from period k (the behaviour's command of one camera frame): its
        set-point goes out at k's start, followed by SET_MODE when the mode changed."""
        self.holds = True
        self.sp = np.asarray(sp, float)
        mode = int(self.SP.get(self.sp, "mode")[0])
        self.mode_changed = self.mode_changed or (k > 1 and mode != self.mode)
        self.mode = mode
        self.hold_k = k

    def cut(self, k: int) -> bool:
        return self.outage is not None and self.outage[0] <= k / self.hz < self.outage[1]

    def _frame(self, mid: int, **f) -> bytes:
        fr = wmr_fw.encode(mid, self.seq, **f)
        self.seq = (self.seq + 1) & 0xFF
        return fr

    def setpoint(self) -> bytes:
        SP, sp = self.SP, self.sp
        if self.mode == LYAPUNOV:
            qd = [float(v) for v in SP.get(sp, "q_d")]
            qd[2] = self.phi + math.remainder(qd[2] - self.phi, 2 * math.pi)   # as sil_loop.c
            return self._frame(wmr_fw.ID["LYAP_SETPOINT"], q_d=[q16(v) for v in qd])
        if self.mode in (CT_CASTER, CT_FRONT):
            return self._frame(wmr_fw.ID["CT_SETPOINT"], p_d=[q16(v) for v in SP.get(sp, "p_d")],
                               p_d_dot=[q16(v) for v in SP.get(sp, "p_d_dot")],
                               p_d_ddot=[q16(v) for v in SP.get(sp, "p_d_ddot")])
        return self._frame(wmr_fw.ID["HEARTBEAT"])

    def out(self, k: int) -> bytes:
        """The bytes the PC puts on the line at the start of period k (with byte errors, as
        corrupted)."""
        b = self._out(k)
        if not b or not self.byte_errors:
            for mid, _, _ in wmr_fw.decode_stream(b):
                self.on_line.append((k, mid, 0, 0))
            return b
        out = bytearray()
        for mid, fr in self._split(b):
            hit = self.rng.random(len(fr)) < self.byte_errors
            x = np.frombuffer(fr, np.uint8) ^ np.where(hit, self.rng.integers(1, 256, len(fr)), 0).astype(np.uint8)
            self.on_line.append((k, mid, len(fr), int(hit.sum())))
            out += x.tobytes()
        return bytes(out)

    @staticmethod
    def _split(b: bytes) -> list[tuple[int, bytes]]:
        """(message id, frame bytes) of the PC's own (valid) bytes, each whole."""
        out, i = [], 0
        for mid, seq, f in wmr_fw.decode_stream(b):
            fr = wmr_fw.encode(mid, seq, **f)
            out.append((mid, fr))
            i += len(fr)
        if i != len(b):
            raise AssertionError("internal: the PC's bytes are not whole frames")
        return out

    def _out(self, k: int) -> bytes:
        b = b""
        if k == 1:   # pose and set-point before the mode, so that the law starts with both
            b += self._frame(wmr_fw.ID["SET_POSE"], q=[q16(v) for v in self.q0])
            b += self.setpoint()
            b += self._frame(wmr_fw.ID["SET_MODE"], mode=FW_MODES[self.mode])
        elif self.pending_mode and not self.cut(k):
            b += self._frame(wmr_fw.ID["SET_MODE"], mode=FW_MODES[self.mode])
            self.pending_mode = False
            self.resends += 1
        if self.holds:
            if k > 1 and k == self.hold_k:
                b += self.setpoint()          # set-point first, so that a new law starts with it
                if self.mode_changed:
                    b += self._frame(wmr_fw.ID["SET_MODE"], mode=FW_MODES[self.mode])
                    self.mode_changed = False
        elif k > 1 and k % self.cam == 1 % self.cam:
            b += self.setpoint()
        g = k - (self.n - 60)
        if self.status_every is not None:
            if self.status is None and k % self.status_every == 0:
                b += self._frame(wmr_fw.ID["GET_STATUS"])
        elif g >= 0 and g % 12 == 0 and self.status is None and self.n > 90:
            b += self._frame(wmr_fw.ID["GET_STATUS"])   # again while no STATUS came (sent only when
            # the image's transmitter is free: a TELEMETRY frame going out drops it)
        if b:
            self.sent.append((k, b))
            if self.cut(k):
                self.lost += len(wmr_fw.decode_stream(b))
                return b""
        return b

    def read(self, k: int, data: bytes) -> None:
        """Bytes from the image, read at the end of period k."""
        if self.cut(k):
            return
        if self.byte_errors and data:
            self.clean.feed(data)
            hit = self.rng_rx.random(len(data)) < self.byte_errors
            off = self.clean.pos + len(self.clean.buf) - len(data)
            self.rx_hits += [off + int(i) for i in np.flatnonzero(hit)]
            data = (np.frombuffer(data, np.uint8) ^ np.where(hit, self.rng_rx.integers(1, 256, len(data)), 0)
                    .astype(np.uint8)).tobytes()
        for mid, seq, f in self.reader.feed(data):
            if mid == STATUS:
                self.status, self.status_k = f, k
                self.n_status += 1
                continue
            self.telemetry.append((k, f))
            self.phi = f["q"][2] / 65536.0
            if f["flags"] & wmr_fw.FLAG_LINK_TIMEOUT and self.mode != IDLE:
                self.timeout_seen.append(k)
                self.pending_mode = True


class PilRunner(MotionRunner):
    """n motion periods of the PIL loop per run (runs of a batch one after another)."""

    whole_run = True

    def __init__(self, ctl: "PilController", plant, batch: int, log_every: int):
        self.ctl, self.plant, self.batch, self.log_every = ctl, plant, batch, log_every
        lay = ctl.twins.layouts
        self.L = lay.state(plant.n)
        self.LOG = lay.log
        self.stats = []
        self._done = False

    def run(self, S0, sp, n: int):
        if self._done:
            raise PilInputError("the PIL loop runs a scenario in one piece (a held set-point)")
        self._done = True
        S0, sp = np.asarray(S0, float), np.asarray(sp, float)
        cols = [self._one(S0[:, j] if S0.ndim == 2 else S0, sp[:, j] if sp.ndim == 2 else sp, n)
                for j in range(self.batch)]
        S = np.stack([c[0] for c in cols], axis=1) if S0.ndim == 2 else cols[0][0]
        return S, np.concatenate([c[1] for c in cols], axis=1)

    def _one(self, S0, sp, n: int):
        ctl, L, LOG, lay = self.ctl, self.L, self.LOG, self.ctl.twins.layouts
        xp0 = L.get(S0, "xp")
        pc = PcSide(ctl.twins, sp, xp0[0:lay.n_q], n, ctl.outage, ctl.byte_errors)
        loop = ctl.new_loop(xp0)
        read_div = 5                # periods between the PC's reads of its UART
        log = np.zeros((LOG.size, n // self.log_every))
        xhat = np.array(xp0[0:lay.n_x], float)
        t = time.perf_counter()
        i_refs, motors_off, n_tel = [], [], 0
        try:
            k = 0
            while k < n:
                # a block: the periods up to the PC's next read of its UART (at a period's
                # end every read_div periods, and at the run's end); the PC's bytes of each
                # are known before the block, since nothing is read inside it
                m = min(read_div - k % read_div, n - k)
                recs = loop.periods([pc.out(k + i) for i in range(m)])
                for i, rec in enumerate(recs):
                    i_refs.append(rec["i_ref_int"])
                    if i == m - 1:
                        pc.read(k + i, loop.pc_bytes())
                        for kt, f in pc.telemetry[n_tel:]:
                            xhat = np.array([v / 65536.0 for v in f["q"] + f["eta"]])
                            motors_off.append((kt, not f["flags"] & wmr_fw.FLAG_MOTORS_ON))
                        n_tel = len(pc.telemetry)
                    if (k + i + 1) % self.log_every == 0:
                        c = LOG.pack(x=rec["xp"][0:lay.n_x], xhat=xhat, tau=np.nan, dtheta=np.nan,
                                     i_ref=rec["i_ref"], i_meas_min=rec["i_meas_min"],
                                     i_meas_max=rec["i_meas_max"])
                        log[:, (k + i + 1) // self.log_every - 1] = c
                k += m
                if self.progress is not None:
                    self.progress(m / (n * self.batch))
            wall = time.perf_counter() - t
            xp = loop.xp.copy()
            self.xp0 = xp0
            self._finish(loop, pc, wall, n, i_refs, motors_off)
        finally:
            loop.close()
        S = L.pack(xp=xp, qhat=xhat[0:lay.n_q], etahat=xhat[lay.n_q:lay.n_x], cnt=np.zeros(L.n("cnt")))
        return S, log

    def _finish(self, loop: Loop, pc: PcSide, wall: float, n: int, i_refs, motors_off) -> None:
        """The run's figures (self.stats) and records, from the loop and the PC side."""
        xp = loop.xp.copy()
        cyc = loop.step_cycles()[5:]     # the first steps (start-up) left out
        st = pc.status
        dl = None if st is None else st["motion_late"] + st["motion_skipped"]
        stats = {
            "cycles_per_step": None if not cyc else {
                "min": min(cyc), "median": int(statistics.median(cyc)), "max": max(cyc),
                "steps": len(cyc), "period": loop.cfg["FW_MOTION_TICK_CYCLES"]},
            "deadline_misses": dl,
            "uart_frames": {"sent": sum(len(wmr_fw.decode_stream(b)) for _, b in pc.sent) - pc.lost,
                            "received": len(pc.telemetry) + pc.n_status,
                            "bad": None if st is None else st["rx_bad_header"] + st["rx_bad_crc"]
                            + st["rx_truncated"] + st["rx_bad_msg"]},
            "firmware_status": st,
            "axis_link": {"requests": len(loop.requests), "replies": loop.ax_replies,
                          "requests_at_inexact_tick": loop.inexact,
                          # the latest tick of its period at which a request was complete
                          "latest_request_tick": max((j % loop.div for j in loop.request_ticks), default=None)},
            "gpsim": {"stops": loop.session.breaks, "stops_per_period": round(loop.session.breaks / n, 3),
                      "wall_s": round(wall, 3), "wall_per_period_ms": round(1e3 * wall / n, 3),
                      "wall_over_simulated": round(wall / (n / pc.hz), 3)},
        }
        if pc.byte_errors:
            stats["link_byte_errors"] = byte_error_stats(pc, st)
        if loop.axis_outage is not None:
            stats["axis_outage"] = axis_outage_stats(loop, pc, st, axis_timeout_ticks(self.ctl.image))
        if pc.outage is not None:
            stats["link_outage"] = {"t0_s": pc.outage[0], "t1_s": pc.outage[1], "frames_lost": pc.lost,
                                    "timeout_flag_seen_s": [round(k / pc.hz, 3) for k in pc.timeout_seen],
                                    "set_mode_resent": pc.resends,
                                    "telemetry_motors_off_s": [round(k / pc.hz, 3) for k, off in motors_off if off],
                                    "link_timeouts": None if st is None else st["link_timeouts"]}
            k0 = pc.outage[0] * pc.hz
            last = max((k for k, _ in pc.sent if k < k0), default=None)
            off = next((k for k, _, m, _ in loop.requests if k >= k0 and m == 0), None)
            on = None if off is None else next((k for k, _, m, _ in loop.requests
                                                if k > off and m == 1), None)
            stats["link_outage"].update(
                last_command_before_s=None if last is None else round(last / pc.hz, 3),
                bridges_off_s=None if off is None else round(off / pc.hz, 3),
                bridges_on_again_s=None if on is None else round(on / pc.hz, 3))
        self.stats.append(stats)
        self.i_refs = i_refs
        self.requests = loop.requests
        self.request_ticks = loop.request_ticks
        self.xp_end = xp
        self.replies = loop.replies
        self.pc_takes = getattr(loop, "pc_takes", None)   # the PC line's takes (module only)
        self.frames = pc.sent
        self.frames_on_line = [(k, b) for k, b in pc.sent if not pc.cut(k)]
        self.pc = pc


class PilBallRunner(PilRunner):
    """The ball scenarios under pil: one hold per camera frame (pyruntime/scenarios.py
    run_ball calls ``run`` with each frame's set-point), the same loop and PC side kept
    across holds; the ball rolls in float (pyruntime/world.py ball_step, as in the float
    and c loops) on the true pose at each period's end.  The PC's view returned in S is the
    last TELEMETRY's pose and speeds, which the behaviour uses.  ``close`` asks the image
    for its STATUS (GET_STATUS every STATUS_EVERY periods, the set-point held, the UART
    read every period) in at most DRAIN periods past the run's end, not logged."""

    STATUS_EVERY, DRAIN = 12, 120
    # the logged xhat (the pose run_ball fuses a camera frame with, at its capture period):
    # the newest TELEMETRY's pose brought to the period by its stamp and speeds, as the
    # PC program fuses a frame with the stamped TELEMETRY poses at its capture time
    # (pyruntime/pc.py); False: that pose as it came (10-29 periods old)
    POSE_AT_PERIOD = True
    # the behaviour's pose (S): the newest TELEMETRY's as it came, as pyruntime/pc.py uses
    # it; True brings it to the hold's end the same way (docs/pil-loop.md, Ball scenarios)
    BEHAVIOUR_POSE_AT_PERIOD = False
    TEL_LAG = 2   # the pose of TELEMETRY tick T is the state at the end of period T - 2
    READ_DIV = 5                # periods between the PC's reads of its UART

    def __init__(self, ctl: "PilController", plant, world, log_every: int):
        super().__init__(ctl, plant, 1, log_every)
        import casadi as ca
        nx = ctl.twins.layouts.n_x
        b, x, g = ca.SX.sym("b", 4), ca.SX.sym("x", nx), ca.SX.sym("g")
        bn, gn = ball_step(b, x, plant.dt, world.size, world.goal, world.body, world.ball, g)
        self.ball_fn = ca.Function("ball", [b, x, g], [bn, gn])
        self.loop = self.pc = None
        self.k = 0
        self.wall = 0.0
        self.i_refs, self.motors_off, self.n_tel = [], [], 0
        self.tel_tick = None

    def run(self, S0, sp, n: int):
        lay, L, LOG = self.ctl.twins.layouts, self.L, self.LOG
        if n % self.log_every:
            raise PilInputError(f"a hold of {n} periods is not a multiple of log_every={self.log_every}")
        t = time.perf_counter()
        ctl = self.ctl
        S0 = np.asarray(S0, float).ravel()
        if self.loop is None:
            self.xp0 = xp0 = L.get(S0, "xp")
            self.pc = PcSide(ctl.twins, sp, xp0[0:lay.n_q], 10 ** 9, ctl.outage, ctl.byte_errors)
            self.loop = ctl.new_loop(xp0)
            self.ball = np.array(L.get(S0, "ball"), float)
            self.in_goal = float(L.get(S0, "in_goal")[0])
            self.xhat = np.array(xp0[0:lay.n_x], float)
        pc, loop = self.pc, self.loop
        pc.hold(self.k, sp)
        log = np.zeros((LOG.size, n // self.log_every))
        try:
            i = 0
            while i < n:
                # a block up to the next read (every READ_DIV periods, and the hold's end)
                m = min(self.READ_DIV - self.k % self.READ_DIV, n - i)
                recs = loop.periods([pc.out(self.k + q) for q in range(m)])
                for q, rec in enumerate(recs):
                    k = self.k
                    self.i_refs.append(rec["i_ref_int"])
                    b, g = self.ball_fn(self.ball, rec["xp"][0:lay.n_x], self.in_goal)
                    self.ball, self.in_goal = np.asarray(b).ravel(), float(g)
                    if q == m - 1:
                        self._read(k)
                    self.k += 1
                    i += 1
                    if i % self.log_every == 0:
                        log[:, i // self.log_every - 1] = LOG.pack(
                            x=rec["xp"][0:lay.n_x], xhat=self._xhat_at(k), tau=np.nan, dtheta=np.nan,
                            i_ref=rec["i_ref"], i_meas_min=rec["i_meas_min"], i_meas_max=rec["i_meas_max"],
                            ball=self.ball, in_goal=self.in_goal)
        except BaseException:
            self._close_loop()
            raise
        self.wall += time.perf_counter() - t
        xs = self._xhat_at(self.k - 1) if self.BEHAVIOUR_POSE_AT_PERIOD else self.xhat
        S = L.pack(xp=loop.xp.copy(), qhat=xs[0:lay.n_q], etahat=xs[lay.n_q:lay.n_x],
                   cnt=np.zeros(L.n("cnt")), ball=self.ball, in_goal=[self.in_goal])
        return S, log

    def _xhat_at(self, k: int) -> np.ndarray:
        """The PC's pose at the end of period k: the newest TELEMETRY's pose, extrapolated
        with its own speeds eta = (v, phi_dot) over the periods since the end of period
        tick - TEL_LAG (its pose's time): q_dot = S(q) eta, forward (-sin phi, cos phi),
        at the midpoint heading."""
        if not self.POSE_AT_PERIOD or self.tel_tick is None:
            return self.xhat
        dt = (k - (self.tel_tick - self.TEL_LAG)) / self.pc.hz
        x = self.xhat.copy()
        v, w = x[3], x[4]
        ph = x[2] + 0.5 * w * dt
        x[0] -= v * math.sin(ph) * dt
        x[1] += v * math.cos(ph) * dt
        x[2] += w * dt
        return x

    def _read(self, k: int) -> None:
        pc = self.pc
        pc.read(k, self.loop.pc_bytes())
        for kt, f in pc.telemetry[self.n_tel:]:
            self.xhat = np.array([v / 65536.0 for v in f["q"] + f["eta"]])
            self.tel_tick = f["tick"]
            self.motors_off.append((kt, not f["flags"] & wmr_fw.FLAG_MOTORS_ON))
        self.n_tel = len(pc.telemetry)

    def _close_loop(self) -> None:
        if self.loop is not None:
            self.loop.close()
            self.loop = None

    def close(self) -> None:
        if self.loop is None or self._done:
            self._close_loop()
            return
        self._done = True
        pc, loop = self.pc, self.loop
        n_run = self.k
        t = time.perf_counter()
        try:
            pc.status_every = self.STATUS_EVERY
            for _ in range(self.DRAIN):
                if pc.status is not None:
                    break
                loop.period(pc.out(self.k))
                self._read(self.k)       # every period: the STATUS is read as it completes
                self.k += 1
            self.wall += time.perf_counter() - t
            self._finish(loop, pc, self.wall, self.k, self.i_refs, self.motors_off)
            self.stats[-1]["periods"] = {"run": n_run, "status_drain": self.k - n_run}
            self.loop_cfg = loop.cfg
        finally:
            self._close_loop()


class PilController(FloatController):
    """The motion image on gpsim; this object is also the PC's (float) view."""

    name = "pil"

    def __init__(self, twins: Twins, board: Board, outage=None, timeout: float = 30.0,
                 byte_errors: float | None = None, axis_outage: tuple | None = None):
        super().__init__(twins)
        check_toolchain()
        check_module_toolchain()
        self.board = board
        self.image = check_image(twins, Path(board.path), image_dir(twins))
        self.axes_so = build_axes(twins, Path(board.path))
        self.outage = outage
        self.byte_errors = byte_errors
        self.axis_outage = axis_outage  # (T0, T1, axes) in s, else None
        self.timeout = timeout
        # the plant side: "module" runs it inside gpsim (modloop.ModLoop: a stop per block
        # of periods up to the PC's next read); "lock-step" in this process (loop.Loop: two
        # or more stops a period), the reference the module is checked against
        self.stepping = "module"
        self.loop_kw = {}          # Loop's stepping options (exact, every_tick), for the tests
        self.runners = []

    def new_loop(self, xp0) -> Loop:
        """A run's closed loop (``stepping``), from the plant's initial state."""
        if self.stepping == "module":
            if self.loop_kw:
                raise PilInputError(f"internal: Loop options {sorted(self.loop_kw)} need stepping='lock-step'")
            return ModLoop(self.twins, self.board, self.image, self.axes_so, xp0, timeout=self.timeout,
                           axis_outage=self.new_axis_outage())
        return Loop(self.twins, self.board, self.image, self.axes_so, xp0, timeout=self.timeout,
                    axis_outage=self.new_axis_outage(), **self.loop_kw)

    def new_axis_outage(self) -> AxisOutage | None:
        """A run's axis-link outage hook: [T0, T1) s as current ticks (tick j covers
        [j, j + 1) / current_hz: the ticks whose start lies in the window)."""
        if self.axis_outage is None:
            return None
        t0, t1, axes = self.axis_outage
        fc = self.twins.robot.rates["motion_hz"] * current_periods(self.twins)
        return AxisOutage(math.ceil(round(t0 * fc, 6)), math.ceil(round(t1 * fc, 6)), axes)

    def motion_runner(self, plant, feedback: str, board=None, world=None, batch: int = 1,
                      log_every: int = 1, modes: tuple | None = None,
                      varying_chunks: bool = False) -> MotionRunner:
        if plant.kind != "motor" or feedback != "encoders":
            raise PilInputError("--controller pil runs the firmware image, which needs the motor plant and "
                                "encoder feedback (--plant motor --feedback encoders)")
        if world is not None:
            if batch != 1:
                raise PilInputError("--controller pil runs a ball scenario one run at a time")
            r = PilBallRunner(self, plant, world, log_every)
            self.runners.append(r)
            return r
        r = PilRunner(self, plant, batch, log_every)
        self.runners.append(r)
        return r


def byte_error_stats(pc: PcSide, st) -> dict:
    """What the byte errors hit (bytes, frames) against what the image counted: up to the
    GET_STATUS that its STATUS answered (the last clean one sent before the STATUS came),
    whose frames were all handled before it."""
    gs = wmr_fw.ID["GET_STATUS"]
    k_gs = None if pc.status_k is None else max(
        (k for k, mid, _, e in pc.on_line if mid == gs and e == 0 and k <= pc.status_k), default=None)
    upto = [f for f in pc.on_line if k_gs is not None and f[0] <= k_gs]
    fw = None if st is None else {n: st[n] for n in ("rx_frames", "rx_bad_header", "rx_bad_crc", "rx_truncated",
                                                    "rx_bad_msg", "rx_noise")}
    return {"rate": pc.byte_errors, "seed": BYTE_ERROR_SEED,
            "bytes_sent": sum(f[2] for f in pc.on_line), "bytes_corrupted": sum(f[3] for f in pc.on_line),
            "frames_sent": len(pc.on_line), "frames_corrupted": sum(1 for f in pc.on_line if f[3]),
            "until_status": None if k_gs is None else {
                "period": k_gs, "frames_sent": len(upto), "frames_corrupted": sum(1 for f in upto if f[3]),
                "frames_clean": sum(1 for f in upto if not f[3])},
            "firmware": fw,
            "image_to_pc": rx_byte_error_stats(pc)}


def rx_byte_error_stats(pc: PcSide) -> dict:
    """The image's bytes to the PC: the frames the errors hit (from the bytes as sent) against
    what the PC's reader took and dropped as bad."""
    spans, hits = pc.clean.spans, pc.rx_hits
    hit = [bisect.bisect_left(hits, a) < bisect.bisect_left(hits, b) for a, b in spans]
    c = pc.reader.counts
    return {"seed": BYTE_ERROR_SEED_RX, "bytes_received": pc.clean.pos + len(pc.clean.buf),
            "bytes_corrupted": len(hits), "frames_sent": len(spans), "frames_corrupted": sum(hit),
            "frames_taken": c["frames"], "frames_dropped_bad": c["bad_header"] + c["bad_crc"],
            "reader": dict(c)}


def axis_timeout_ticks(image: Path) -> int | None:
    """The axis watchdog's limit in current ticks, from the image's board.json (gen_config.py:
    FW_AXIS_TIMEOUT_TICKS of fw_axis.h, 2 motion periods)."""
    p = image.parent.parent / "gen" / "board.json"
    return json.loads(p.read_text()).get("axis_timeout_ticks") if p.is_file() else None


def axis_outage_stats(loop: Loop, pc: PcSide, st, lim: int | None) -> dict:
    """The axis-link outage: what was withheld from each cut axis, its bridge (off how long
    after the last request it took, in ticks and motion periods, against the axis
    watchdog), its return after the window, and the image's axis-timeout counters."""
    ao, div, hz = loop.axis_outage, loop.div, pc.hz
    fc = hz * div
    req_ticks = loop.request_ticks
    per = {}
    for a in ao.axes:
        last = max((j for j in req_ticks if j < ao.j0), default=None)
        off = next((j for j, ax, on in ao.bridge if ax == a and not on and j >= ao.j0), None)
        on = None if off is None else next((j for j, ax, o in ao.bridge if ax == a and o and j > off), None)
        rep1 = next((j for _, j, _, ax, _ in loop.replies if ax == a and j >= ao.j1), None)
        # requests of the window +- the watchdog that this axis did not answer (a reply with
        # the request's SEQ before the next request), to set against the image's count
        lo, hi = ao.j0 - 2 * div, ao.j1 + 2 * div
        unanswered = 0
        for i, (j, (_, seq, _, _)) in enumerate(zip(req_ticks, loop.requests)):
            if not lo <= j < hi:
                continue
            nxt = req_ticks[i + 1] if i + 1 < len(req_ticks) else math.inf
            if not any(ax == a and s == seq and j <= t < nxt for _, t, s, ax, _ in loop.replies):
                unanswered += 1
        per[str(a)] = {
            "request_bytes_withheld": ao.withheld[a],
            "requests_withheld": sum(1 for j in req_ticks if ao.j0 <= j < ao.j1),
            "replies_dropped": ao.replies_dropped[a],
            "requests_unanswered": unanswered,
            "last_request_before_s": None if last is None else round(last / fc, 4),
            "bridge_off_s": None if off is None else round(off / fc, 4),
            "bridge_off_after_last_request_ticks": None if off is None or last is None else off - last,
            "bridge_off_after_last_request_periods": None if off is None or last is None
            else round((off - last) / div, 3),
            "bridge_on_again_s": None if on is None else round(on / fc, 4),
            "first_reply_after_s": None if rep1 is None else round(rep1 / fc, 4),
            "telemetry_bridge_off_s": [round(k / hz, 3) for k, f in pc.telemetry
                                       if not f["flags"] & (wmr_fw.FLAG_BRIDGE_R, wmr_fw.FLAG_BRIDGE_L)[a]]}
    return {"t0_s": round(ao.j0 / fc, 6), "t1_s": round(ao.j1 / fc, 6), "axes": list(ao.axes),
            "axis_timeout_ticks": lim, "motion_div": div, "per_axis": per,
            "other_axes_off_s": [round(j / fc, 4) for j, ax, on in ao.bridge
                                 if ax not in ao.axes and not on and j >= ao.j0],
            "axis_timeouts_r": None if st is None else st["axis_timeouts_r"],
            "axis_timeouts_l": None if st is None else st["axis_timeouts_l"]}


def run(sc, twins: Twins, board: Board, progress: bool = True, outage=None,
        byte_errors: float | None = None, axis_outage: tuple | None = None) -> S.Result:
    """The scenario under pil and under float: the JSON of c plus the PIL figures."""
    if sc.plant != "motor" or sc.feedback != "encoders":
        raise PilInputError("--controller pil runs the firmware image, which needs the motor plant and "
                            "encoder feedback (not --plant ideal or --feedback state)")
    if outage is not None and not 0 <= outage[0] < outage[1] <= sc.duration:
        raise PilInputError(f"--link-outage {outage[0]:g}:{outage[1]:g}: must be 0 <= T0 < T1 <= "
                            f"the duration {sc.duration:g} s")
    if axis_outage is not None and not 0 <= axis_outage[0] < axis_outage[1] <= sc.duration:
        raise PilInputError(f"--axis-link-outage {axis_outage[0]:g}:{axis_outage[1]:g}: must be 0 <= T0 < T1 <= "
                            f"the duration {sc.duration:g} s")
    S.check_state_size(sc, twins)
    ctl = PilController(twins, board, outage, byte_errors=byte_errors, axis_outage=axis_outage)
    res = S.run_one(sc, twins, ctl, progress, board)
    res_f = S.run_one(sc, twins, "float", progress, board)
    runner = ctl.runners[-1]
    manifest = load_manifest(twins.gen_dir / "c")
    laws = S.scenario_laws(sc)
    rates = twins.robot.rates
    # no bound for a run with injected faults, which it does not cover
    faults = outage is not None or bool(byte_errors) or axis_outage is not None
    bound = None
    for rc, rf, tc, tf, st in zip(res.runs, res_f.runs, res.traces, res_f.traces, runner.stats):
        rc["max_path_deviation_m"] = round(B.path_deviation(tc["x"], tf["x"]), 6)
        rc["max_sync_deviation_m"] = round(B.sync_deviation(tc["x"], tf["x"]), 6)
        rc.update(st)
        # the bound of c's JSON with the image's delay (sil_bounds.py, part 5)
        r = st["axis_link"]["latest_request_tick"]
        ok = all(B.in_range(manifest, tf, law) for law in laws) and r is not None and not faults
        if ok:
            bound = B.path_bound(twins, manifest, board, sc.plant, sc.feedback, sc.duration, tf,
                                 delay_s=2 / rates["motion_hz"] + (r + 1) / rates["current_hz"])
        rc["float_within_fixed_point_ranges"] = ok
        rc["path_bound_m"] = round(bound["path_bound_m"], 6) if ok else None
        rc["float"] = {k: rf[k] for k in ("final_state", "final_output_point", "ball_in_goal", "t_goal",
                                          "stages") if k in rf}
        tc["x_float"] = tf["x"]
        if "ball" in tf:
            tc["ball_float"] = tf["ball"]
    res.controller = "pil"
    res.wall_s_float = res_f.wall_s_sim
    res.sil = {"laws": "the motion-controller image on gpsim (PIC18F26K22) with the host build of the two "
                       "axis controllers, joined by axis-link frames on the image's UART (pyruntime/pil)",
               "image": str(ctl.image), "firmware_in_loop": True}
    if bound is not None:
        res.sil["path_bound"] = {k: round(v, 9) for k, v in bound.items()}
    return res


def parse_byte_errors(text: str) -> float:
    """'RATE' (probability per byte, 0 < RATE < 1) -> float; PilInputError otherwise."""
    try:
        r = float(text)
    except ValueError:
        r = math.nan
    if not 0 < r < 1:
        raise PilInputError(f"--link-byte-errors {text!r}: expected a probability per byte, 0 < RATE < 1")
    return r


def parse_outage(text: str) -> tuple[float, float]:
    """'T0:T1' in seconds -> (T0, T1); PilInputError otherwise."""
    try:
        a, b = (float(v) for v in text.split(":"))
    except ValueError:
        raise PilInputError(f"--link-outage {text!r}: expected T0:T1 in seconds (e.g. 0.5:0.7)") from None
    if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b):
        raise PilInputError(f"--link-outage {text!r}: expected 0 <= T0 < T1")
    return a, b


def parse_axis_outage(text: str) -> tuple[float, float, tuple[int, ...]]:
    """'T0:T1[:AXIS]' in seconds, AXIS 0 or 1 (both when left out) -> (T0, T1, axes);
    PilInputError otherwise."""
    parts = text.split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        a, b = float(parts[0]), float(parts[1])
    except ValueError:
        raise PilInputError(f"--axis-link-outage {text!r}: expected T0:T1[:AXIS] in seconds "
                            "(e.g. 0.2:0.4 or 0.2:0.4:0)") from None
    if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b):
        raise PilInputError(f"--axis-link-outage {text!r}: expected 0 <= T0 < T1")
    if len(parts) == 2:
        return a, b, (0, 1)
    if parts[2] not in ("0", "1"):
        raise PilInputError(f"--axis-link-outage {text!r}: AXIS must be 0 or 1 (both when left out)")
    return a, b, (int(parts[2]),)
