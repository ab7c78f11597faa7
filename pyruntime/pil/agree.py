"""Agreement of the PIL run with the host build of the firmware (``--controller c``'s).

Two comparisons, on the same PC frames:

``replay``: per motion step that ran on the image, the host build's motion step (the host
API's ``wmr_fw_motion_step_io``: one step on given encoder counters) on the same inputs:
the encoders of the axis replies answering the previous request, after the same commands
(pose, set-point, mode) the image had handled before that step. A reply the image lost
(its receiver overran: ``axis_rx_bad``; or it came late: an axis timeout) leaves its
encoder at the last value: when the replies taken do not give the image's i_ref, the step
is tried with one or both of them lost (the host state saved and restored), and the
count of replies so inferred lost is reported next to the image's own counters. Its i_ref, with the image's (carried by the next
request on the axis link), must be bit-identical: same code, sdcc on the PIC against gcc.

``closed_loop``: the whole host build (motion controller + both axes, ``wmr_fw_tick_io``
at the current rate) in closed loop with the same motor plant, each PC byte entering its
receive path at the tick it reached the image (``pc_byte_arrivals``: the line's timing).
Its i_ref sequence
differs from the image's by timing: the host runs a motion step in zero time at the
release, the image when its background gets there (late or skipped steps at its load).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pyruntime.fw_adapter import wmr_fw
from pyruntime.pil.loop import PilInputError
from pyruntime.plant import motor_substep
from pyruntime.twins import Twins, project_root

FW = Path(__file__).resolve().parents[2] / "firmware"


def host_lib(twins: Twins, so: Path | None = None) -> Path:
    """build/firmware/libwmr_fw.so (make firmware; or `so`), newer than the firmware's sources."""
    so = Path(so) if so else project_root(twins.robot) / "build" / "firmware" / "libwmr_fw.so"
    srcs = [*(FW / "src").glob("*.[ch]"), *(twins.gen_dir / "c").glob("*")]
    if not so.is_file() or max(p.stat().st_mtime for p in srcs) > so.stat().st_mtime:
        raise PilInputError(f"{so}: missing or older than its sources: run `make firmware`")
    return so


def _unwrap(seqs):
    """SEQ mod 256 in order -> increasing step numbers (each one more than the last)."""
    out, base, prev = [], 0, None
    for s in seqs:
        if prev is not None and s < prev:
            base += 256
        out.append(base + s)
        prev = s
    return out


def replay(lib: Path, runner, i_frac: int) -> dict:
    """Per step of the image, the host build's step on the same inputs; see the module doc."""
    st = runner.stats[-1]["firmware_status"]
    if st is None:
        raise PilInputError("the PIL run got no STATUS: the image's axis counters are not known")
    req = {}          # step -> [i_ref wheel 0, wheel 1, mode]: one request per step, to both axes
    steps = _unwrap([seq for _, seq, _, _ in runner.requests])
    for (k, seq, m, i), n in zip(runner.requests, steps):
        req[n] = [i[0], i[1], m]
    rep = {}
    rsteps = _unwrap([s for _, _, s, a, _ in runner.replies if a == 0])
    it = iter(rsteps)
    for k, j, s, a, e in runner.replies:
        if a == 0:
            cur = next(it)
            rep[cur] = [e, None]
        elif cur in rep:
            rep[cur][1] = e
    first = min(req)
    # request s carries the i_ref of step s - 1 and the mode of step s; the commands were
    # all handled before the first step whose request switches the bridges on
    on = next(n for n in sorted(req) if req[n][2] == 1)   # FW_AL_MODE_ON
    pc = runner.pc
    fw = wmr_fw.Firmware(lib, own=True)
    try:
        burst = pc.sent[0][1]     # SET_POSE, set-point, SET_MODE (period 1)
        enc = [0, 0]
        same = diff = 0
        first_diff = None
        worst = 0
        lost = [0, 0]
        for n in range(first, max(req)):
            if n == on:
                fw.rx(burst)
            new = rep.get(n - 1, [None, None])
            cands = [[new[0] if a else enc[0], new[1] if b else enc[1]]
                     for a, b in ((1, 1), (0, 1), (1, 0), (0, 0))]
            cands = [c for c in cands if None not in c]
            want = req[n + 1][:2] if n + 1 in req and None not in req[n + 1][:2] else None
            keep = fw.save()
            for c in cands:           # the replies taken first; then one or both lost
                fw.load(keep)
                host = [v >> (16 - i_frac) for v in fw.motion_step_io(c)]
                if want is None or host == want:
                    break
            else:
                fw.load(keep)
                c = cands[0]
                host = [v >> (16 - i_frac) for v in fw.motion_step_io(c)]
            for k in range(2):
                lost[k] += new[k] is not None and c[k] != new[k]
            enc = c
            if want is None:
                continue
            if host == want:
                same += 1
            else:
                diff += 1
                worst = max(worst, max(abs(x - y) for x, y in zip(host, want)))
                if first_diff is None:
                    first_diff = {"step": n, "host": host, "pil": want}
    finally:
        fw.close()
    return {"steps_compared": same + diff, "identical": same, "different": diff,
            "max_abs_diff_lsb": worst, "first_difference": first_diff, "first_step_on": on,
            "replies_inferred_lost": lost,
            "image_axis_timeouts": [st["axis_timeouts_r"], st["axis_timeouts_l"]],
            "image_axis_rx_bad": st["axis_rx_bad"]}


# The host build's step released in period k (its 10th tick interrupt is the tick k div +
# div - 1 of the loop: fw_host_api.c's isr counts from the first tick) reaches its axes in
# the request of the next release; on the image the same step is released at the first tick
# of period k + 1 (its timer's 10th interrupt: t0 + (k + 1) P) and its i_ref leaves in the
# request of period k + 2 (a request carries the last step's i_ref). Periods compared: the
# host's k against the image's k + STEP_LAG.
STEP_LAG = 2


def compare_i_ref(host_q16, pil, i_frac: int, lag: int = STEP_LAG) -> dict:
    """The host build's i_ref per period (Q16, closed_loop) against the image's (the link's
    format, Q i_frac), the image's `lag` periods later: periods equal, largest difference."""
    host = np.asarray(host_q16, np.int64) >> (16 - i_frac)
    pil = np.asarray(pil, np.int64)
    n = min(len(host), len(pil) - lag)
    d = np.abs(host[:n] - pil[lag:lag + n])
    same = (d == 0).all(axis=1)
    return {"periods": int(n), "equal": int(same.sum()), "lag": lag,
            "max_abs_diff_a": round(float(d.max()) / (1 << i_frac), 4),
            "first_different": None if same.all() else int(np.argmin(same))}


def pc_line_takes(frames, period_cycles: int, bit: int) -> list[int]:
    """The cycle (from t0) at which the PC line takes each byte of ``frames`` ((period,
    bytes) in order), as gpsim's usart module and the PIL module's line send: the bytes
    of period k from its first cycle, each 11 bit times after the one before (the start
    bit one bit time after the take; two stop bits)."""
    out, nxt = [], 0
    for k, b in frames:
        for _ in b:
            c = max(k * period_cycles, nxt)
            out.append(c)
            nxt = c + 11 * bit
    return out


def pc_byte_arrivals(frames, cycles_per_tick: int, div: int, bit: int, takes=None) -> list[tuple[int, int]]:
    """(tick, byte) of each PC byte at the image's receiver: the tick holding the middle
    of its stop bit, 10.5 bit times after its take (``takes``, the line's own record, else
    pc_line_takes; the record is a cycle later for bytes queued at a stop, where gpsim has
    gone one cycle on)."""
    if takes is None:
        takes = pc_line_takes(frames, cycles_per_tick * div, bit)
    vals = [v for _, b in frames for v in b]
    return [((c + 21 * bit // 2) // cycles_per_tick, v) for c, v in zip(takes, vals)]


def closed_loop(lib: Path, twins: Twins, board, runner, n: int, cycles_per_tick: int, baud: int) -> dict:
    """The host build in closed loop with the plant on the PIL run's PC frames; its i_ref
    per motion period against the image's, and the paths."""
    F, _ = motor_substep(twins)
    lay = twins.layouts
    nx, nw, ni = lay.n_x, lay.n_wheels, lay.n_i
    div = round(twins.robot.rates["current_hz"] / twins.robot.rates["motion_hz"])
    cpr = board.counts_per_wheel_rev(twins.robot.motor["N"]) / (2 * math.pi)
    xp = np.array(runner.xp0, float)
    fw = wmr_fw.Firmware(lib, own=True)
    arrive = {}
    for j, v in pc_byte_arrivals(runner.frames_on_line, cycles_per_tick, div,
                                 cycles_per_tick * div * twins.robot.rates["motion_hz"] // baud,
                                 getattr(runner, "pc_takes", None)):
        arrive.setdefault(j, bytearray()).append(v)
    i_host, x_host = [], []
    try:
        for j in range(n * div):
            if j in arrive:
                fw.rx(bytes(arrive[j]))
            th = xp[nx:nx + nw]
            cnt = [int(math.floor(v * cpr)) & 0xFFFF for v in th]
            cur = xp[nx + nw:nx + nw + ni]
            adc = [min(max(int(math.floor(v * board.adc_counts_per_amp + board.adc_zero + 0.5)), 0),
                       board.adc_max) for v in cur]
            duty, _ = fw.tick_io(cnt, adc)
            xp = np.asarray(F(x0=xp, p=[d * twins.robot.motor["V_bus"] / 32768.0 for d in duty])["xf"]).ravel()
            if j % div == div - 1:
                i_host.append(fw.peek()["i_ref"])
                x_host.append(xp[0:nx].copy())
            fw.tx()
    finally:
        fw.close()
    return {"i_ref_q16": i_host, "x": np.array(x_host)}
