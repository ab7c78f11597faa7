"""Whole firmware images on gpsim with their real interrupts, under load.

    python -m tools.pil.image_run motion build/firmware/pic/motion [--seconds 1]
    python -m tools.pil.image_run axis build/firmware/pic/axis4520 [--seconds 1]
    python -m tools.pil.image_run motion build/firmware/pic/motion --profile 20
        (cycles and entries per function over 20 periods of the motion run, gpsim's trace)

motion: the motion controller on gpsim's PIC18F26K22. A scripted PC (gpsim's usart module
on EUSART1, 115200 baud) sends real frames: SET_MODE computed torque, a moving CT_SETPOINT
every 20 ms, HEARTBEAT every 50 ms; a scripted axis-link partner (a second usart module on
EUSART2, 1 Mbaud) answers the request to both axes in every motion period, so odometry, the law
and torque_to_current run in every period.

axis: the axis controller on the PIC18F4520 stand-in (gpsim has no 18F4431): a scripted
master sends the request to both axes (i_ref moving, bridge on) every motion period; with
--stop-at S it stops sending after S seconds (the axis watchdog must switch the bridge off).

Measured from gpsim's cycle counter, without instrumenting the image: gpsim logs (``log r|w``,
no stop) every read and write of PCLATU, which only sdcc's interrupt prologues and epilogues
touch, or of an assembly handler's first save slot (written at its entry and read at its
exit, the axis's and the motion link's), so each interrupt's entry and exit are known to the
cycle; the prologue and epilogue
cycles before and after those accesses are measured once with breakpoints on the vector and
on RETFIE (``calibrate``). The background's idle loop reads the axis-link ring index once
per pass (``hal_al_read_run`` or ``hal_al_getc`` / the ring read in line in ``fw_axis_poll``, logged): a gap between two such reads that
equals the idle pass's length (the most frequent gap) once the interrupts inside it are
taken out is idle time; everything else is work.
  cpu_load          (interrupt cycles + background work) / cycles, over the run after reset
  isr_max_cycles    longest interrupt, vector to RETFIE, nested interrupts taken out
  latency_max_cycles  longest time from the tick timer's flag to the tick's vector (the flag
                    sets every period after the write that starts the timer)
  deadline_misses   motion: motion_late + motion_skipped of the firmware's STATUS counters;
                    axis: ticks whose interrupt did not start and end before the next flag
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "firmware" / "host"))
import gpsim_run  # noqa: E402
import wmr_fw  # noqa: E402

PCLATU, STATUS_SFR = 0xFFB, 0xFD8
_LOG = re.compile(r"^(?:\d+: )?0x([0-9A-Fa-f]{16}) \S+ 0x([0-9A-Fa-f]{4}) ")
_ACC = re.compile(r"^\s*(?:\d+:\s+)?(Read|Wrote): 0x([0-9A-Fa-f]+) (?:from|to) \S*\(0x([0-9A-Fa-f]+)\)")


class ImageRunError(RuntimeError):
    """The run could not be made or did not behave (one line)."""


@dataclass
class Part:
    name: str            # gpsim processor
    fosc: int
    tick: int            # instruction cycles per tick
    t2con: int           # address of T2CON (the tick timer)
    uart_pins: dict      # usart module -> (rx pin of the PIC, tx pin of the PIC)


def _fw_config(image: Path) -> dict:
    """FW_* integers of the image's fw_config.h (build/firmware/gen, next to pic/)."""
    cfg = image.parent.parent / "gen" / "fw_config.h"
    vals = {}
    for m in re.finditer(r"#define (FW_\w+) (-?\d+)L?u?\b", cfg.read_text()):
        vals[m.group(1)] = int(m.group(2))
    return vals


def _addr(syms: dict, name: str) -> int:
    s = syms.get("_" + name) or syms.get(name)
    if not s:
        raise ImageRunError(f"symbol {name} not in the map")
    return s[0]


def _ranges(mapf: Path) -> list[tuple[str, int, int]]:
    """Code sections: (function, start, end)."""
    out = []
    for name, kind, start, space, size in gpsim_run.map_sections(str(mapf)):
        if space == "program" and kind == "code":
            m = re.match(r"S_\w+?__(\w+)$", name)
            if m:
                out.append((m.group(1), start, start + size))
    return out


def _in(ranges, fn: str):
    for n, a, b in ranges:
        if n == fn:
            return a, b
    raise ImageRunError(f"function {fn} not in the map")


def _gpsim(lines: list[str], timeout: float) -> str:
    gpsim = shutil.which("gpsim")
    if not gpsim:
        raise ImageRunError("gpsim not installed")
    with tempfile.TemporaryDirectory(prefix="image_run_") as tmp:
        stc = Path(tmp) / "run.stc"
        stc.write_text("\n".join(lines) + "\n")
        try:
            r = subprocess.run([gpsim, "-i", "-S", "disable", "-c", str(stc)], capture_output=True,
                               text=True, timeout=timeout, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise ImageRunError(f"gpsim did not finish within {timeout:.0f} s") from None
    text = r.stdout + r.stderr
    bad = [ln for ln in text.splitlines() if "ERROR" in ln or "cannot be set" in ln or "was ignored" in ln]
    if bad:
        raise ImageRunError(f"gpsim: {bad[0].strip()}")
    return text


def _setup(cod: Path, part: Part, bauds: dict) -> list[str]:
    lines = [f"load {cod}", f"{part.name}.frequency = {part.fosc}",
             f"{part.name}.BreakOnInvalidRegisterWrite = false", "module library libgpsim_modules"]
    for mod, baud in bauds.items():
        rx, tx = part.uart_pins[mod]
        lines += [f"module load usart {mod}", f"{mod}.rxbaud = {baud}", f"{mod}.txbaud = {baud}",
                  f"node {mod}_to_pic", f"node {mod}_from_pic",
                  f"attach {mod}_to_pic {rx} {mod}.TXPIN", f"attach {mod}_from_pic {tx} {mod}.RXPIN"]
    return lines


def _parse_log(path: Path) -> list[tuple[int, int, str, int, int]]:
    """(cycle, pc, 'Read'|'Wrote', address, value) of every logged access."""
    out = []
    cyc = pc = None
    prev = None
    for ln in path.read_text(errors="replace").splitlines():
        m = _LOG.match(ln)
        if m:
            cyc, pc = int(m.group(1), 16), int(m.group(2), 16)
            continue
        m = _ACC.match(ln)
        if m and cyc is not None:
            e = (cyc, pc, m.group(1), int(m.group(3), 16), int(m.group(2), 16))
            if not (out and out[-1] == e and ln == prev):   # gpsim sometimes logs an access twice
                out.append(e)
            prev = ln
    return out


def _marker(markers: dict | None, isr: str) -> tuple[int, str, str]:
    """(register, access at entry, access at exit) that marks an interrupt's entry and exit:
    PCLATU, saved (read) and restored (written) by sdcc's prologue and epilogue, unless
    markers names another register and its entry access (an assembly handler's save slot)."""
    addr, ent = (markers or {}).get(isr, (PCLATU, "Read"))
    return addr, ent, "Wrote" if ent == "Read" else "Read"


def _log_lines(markers: dict | None) -> list[str]:
    regs = {PCLATU} | {a for a, _ in (markers or {}).values()}
    return [f"log {k} 0x{a:x}" for a in sorted(regs) for k in ("r", "w")]


def calibrate(cod: Path, part: Part, ranges, bauds: dict, traffic: dict, n: int = 6,
              markers: dict | None = None) -> dict:
    """Cycles from each vector to its entry marker (_marker) and from its exit marker to
    RETFIE, measured with breakpoints on a short run of the same image (they are fixed
    instruction sequences; checked to be the same for every interrupt seen)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="image_cal_") as tmp:
        logf = Path(tmp) / "cal.log"
        lines = _setup(cod, part, bauds) + [f"log on {logf}"] + _log_lines(markers) + ["break c 60000", "run"]
        for mod, data in traffic.items():     # bytes, so that the link's interrupt runs too
            lines += [f"{mod}.tx = {b}" for b in data]
        for isr, vec in (("isr_high", 0x08), ("isr_low", 0x18)):
            a, b = _in(ranges, isr)
            lines += [f"break e 0x{vec:x}", f"break e 0x{b - 2:x}"]   # RETFIE is the last word
        lines += ["run", "cycles"] * (8 * n) + ["log off", "quit"]
        text = _gpsim(lines, 120)
        stops = []
        pc = None
        for ln in text.splitlines():
            m = re.search(r"Execution at .*\(0x([0-9a-fA-F]+)\)", ln)
            if m:
                pc = int(m.group(1), 16)
            m = re.search(r"(\d+) = 0x[0-9a-fA-F]+\s*$", ln)
            if m and "gpsim>" in ln and pc is not None:
                stops.append((pc, int(m.group(1))))
                pc = None
        acc = _parse_log(logf)
    for isr, vec in (("isr_high", 0x08), ("isr_low", 0x18)):
        a, b = _in(ranges, isr)
        ent = [c for p, c in stops if p == vec]
        ret = [c for p, c in stops if p == b - 2]
        reg, ent_k, ext_k = _marker(markers, isr)
        saves = [c for c, p, k, ad, *_ in acc if ad == reg and k == ent_k and a <= p < b]
        rests = [c for c, p, k, ad, *_ in acc if ad == reg and k == ext_k and a <= p < b]
        # each vector stop with its nearest marker (an assembly handler marks at its first
        # instruction, which gpsim logs a cycle before the stop), each RETFIE with the last
        pre_c = {min((s - e for s in saves if -4 <= s - e < 64), key=abs, default=None) for e in ent} - {None}
        post_c = {min((r - w for w in rests if 0 < r - w < 64), default=None) for r in ret} - {None}
        if ent:
            if len(pre_c) != 1 or len(post_c) != 1:
                raise ImageRunError(f"{isr}: prologue/epilogue cycles not constant ({pre_c}, {post_c})")
            out[isr] = (pre_c.pop(), post_c.pop() + 2)     # + RETFIE itself
    return out


def analyse(acc, ranges, cal: dict, tick_isr: str, t_start: int, period: int, t_end: int,
            idle_fn: str, idle_addr: int, markers: dict | None = None) -> dict:
    """Interrupt intervals, latency of the tick, idle time -> the measured figures."""
    spans = {isr: _in(ranges, isr) for isr in cal}
    marks = {isr: _marker(markers, isr) for isr in cal}
    # pair saves and restores in execution order (they nest as the interrupts do)
    ints = []   # (entry, exit, isr, cycles of interrupts nested inside)
    stack = []
    last = None
    for c, p, k, ad, *_ in acc:
        if (c, p, k) == last:      # gpsim sometimes logs one access twice
            continue
        isr = next((i for i, (lo, hi) in spans.items() if lo <= p < hi), None)
        if isr is None or ad != marks[isr][0]:
            continue
        last = (c, p, k)
        pre, post = cal[isr]
        if k == marks[isr][1]:
            stack.append([c - pre, isr, 0])
        else:
            if not stack or stack[-1][1] != isr:
                raise ImageRunError(f"unbalanced interrupt log at cycle {c}")
            e, _, nested = stack.pop()
            ints.append((e, c + post, isr, nested))
            if stack:
                stack[-1][2] += c + post - e
    ints = [t for t in ints if t[0] >= t_start and t[1] <= t_end]
    ints.sort()
    top = []    # union of the intervals (outermost, merged)
    for a_, b_, _, _ in ints:
        if top and a_ <= top[-1][1]:
            top[-1][1] = max(top[-1][1], b_)
        else:
            top.append([a_, b_])
    isr_cycles = sum(b_ - a_ for a_, b_ in top)
    isr_max = max((b_ - a_ - n_ for a_, b_, _, n_ in ints), default=0)
    ticks = sorted(a for a, b, isr, n in ints if isr == tick_isr)
    tick_ends = {a: b for a, b, isr, n in ints if isr == tick_isr}
    lat, misses = [], 0
    flags = [t_start + k * period for k in range(1, (t_end - t_start) // period)]  # each with its next
    j = 0
    for f, nxt in zip(flags, flags[1:] + [flags[-1] + period] if flags else []):
        while j < len(ticks) and ticks[j] < f:
            j += 1
        if j < len(ticks) and ticks[j] < nxt:
            lat.append(ticks[j] - f)
            if tick_ends[ticks[j]] > nxt:
                misses += 1
        else:
            misses += 1
    # idle passes: reads of the ring index by the idle function, gaps of the idle length
    a, b = _in(ranges, idle_fn)
    reads = [c for c, p, k, ad, *_ in acc if ad == idle_addr and k == "Read" and a <= p < b
             and t_start <= c <= t_end]
    gaps = []
    it = 0
    for r0, r1 in zip(reads, reads[1:]):
        while it < len(top) and top[it][1] <= r0:
            it += 1
        inside = 0
        i2 = it
        while i2 < len(top) and top[i2][0] < r1:
            inside += min(top[i2][1], r1) - max(top[i2][0], r0)
            i2 += 1
        gaps.append((r1 - r0 - inside))
    if not gaps:
        raise ImageRunError(f"no idle passes logged ({idle_fn})")
    idle_len = statistics.mode(gaps)
    idle = sum(g for g in gaps if abs(g - idle_len) <= 1)
    total = t_end - t_start
    return {"cpu_load": round((total - idle) / total, 4), "isr_max_cycles": isr_max,
            "latency_max_cycles": max(lat) if lat else None,
            "latency_min_cycles": min(lat) if lat else None, "ticks": len(ticks),
            "tick_misses": misses, "isr_cycles": isr_cycles, "idle_cycles": idle,
            "idle_pass_cycles": idle_len, "cycles": total}


def _first_write(acc, addr: int) -> int:
    for c, p, k, ad, *_ in acc:
        if ad == addr and k == "Wrote":
            return c
    raise ImageRunError(f"no write to 0x{addr:x} logged (the timer was never started)")


def _dump_u32(text: str, addr: int, n: int) -> list[int]:
    ram = {}
    for ln in text.splitlines():
        m = re.match(r"^([0-9a-fA-F]{3,4}):((?:\s+(?:[0-9a-fA-F]{2}|--)){16})", ln)
        if m:
            base = int(m.group(1), 16)
            for i, tok in enumerate(m.group(2).split()):
                if tok != "--":
                    ram[base + i] = int(tok, 16)
    try:
        return [int.from_bytes(bytes(ram[addr + 4 * i + j] for j in range(4)), "little") for i in range(n)]
    except KeyError:
        raise ImageRunError(f"RAM at 0x{addr:x} not in the dump") from None


# ---------------------------------------------------------------------------------- motion
MOTION = Part("p18f26k22", 64_000_000, 16000, 0xFBA,
              {"PC": ("portc7", "portc6"), "AX": ("portb7", "portb6")})


def _motion_traffic(cfg: dict, n: int, t0: int) -> tuple[dict, dict, list]:
    """The scripted PC's frames and the axis partner's replies of an n-period run from
    cycle t0 (Timer2 start): ({period: bytes}, {period: bytes}, gpsim lines that send them)."""
    P, hz = cfg["FW_MOTION_TICK_CYCLES"], cfg["FW_MOTION_HZ"]
    pc_at, ax_at = {}, {}
    # PC: SET_MODE 2 with a setpoint at 5 ms, then a moving setpoint every 20 ms and a
    # heartbeat every 50 ms (a circle of 1 m radius at 0.2 rad/s)
    for k in range(5, n, 20):
        t = k / hz
        w = 0.2
        pd = [math.cos(w * t), math.sin(w * t)]
        pv = [-w * math.sin(w * t), w * math.cos(w * t)]
        pa = [-w * w * math.cos(w * t), -w * w * math.sin(w * t)]
        f = wmr_fw.encode(0x03, k & 0xFF, p_d=[wmr_fw.q16(v) for v in pd],
                          p_d_dot=[wmr_fw.q16(v) for v in pv], p_d_ddot=[wmr_fw.q16(v) for v in pa])
        if k == 5:
            f += wmr_fw.encode(0x01, 1, mode=wmr_fw.MODE_COMPUTED_TORQUE)
        if k % 50 == 5:
            f += wmr_fw.encode(0x07, k & 0xFF)
        pc_at[k] = f
    # axis partner: both replies to request k (SEQ k, sent at the start of step k)
    # 0.4 ms into period k: wheels turning forward, currents and duty on
    for k in range(1, n):
        enc = (37 * k) & 0xFFFF
        ax_at[k] = (wmr_fw.al_reply(0, k, flags=1, enc=enc, i_meas=300, duty=2000)
                    + wmr_fw.al_reply(1, k, flags=1, enc=(35 * k) & 0xFFFF, i_meas=280, duty=1900))
    events = sorted({**{t0 + k * P + 200: ("PC", k) for k in pc_at},
                     **{t0 + k * P + 6400: ("AX", k) for k in ax_at}}.items())
    lines = []
    for c, (mod, k) in events:
        data = pc_at[k] if mod == "PC" else ax_at[k]
        lines += [f"break c {c}", "run"] + [f"{mod}.tx = {b}" for b in data]
    return pc_at, ax_at, lines


def _motion_t0(cod: Path, bauds: dict) -> int:
    """Cycle at which the image starts Timer2 (the tick), + 1."""
    boot = _gpsim(_setup(cod, MOTION, bauds) + [f"break w 0x{MOTION.t2con:x}", "run", "cycles", "quit"], 60)
    m = re.findall(r"(\d+) = 0x[0-9a-fA-F]+\s*$", boot, re.M)
    if not m:
        raise ImageRunError("the motion image never started Timer2")
    return int(m[-1]) + 1


def motion_run(image: Path, seconds: float = 1.0, timeout: float = 1800) -> dict:
    """The motion image on the 18F26K22: scripted PC + axis partner; the figures."""
    cfg = _fw_config(image)
    cod, mapf = image / "wmr_fw.cod", image / "wmr_fw.map"
    syms = gpsim_run.parse_map(str(mapf))
    ranges = _ranges(mapf)
    P = cfg["FW_MOTION_TICK_CYCLES"]
    hz = cfg["FW_MOTION_HZ"]
    bauds = {"PC": cfg["FW_UART_BAUD"], "AX": cfg["FW_AL_BAUD"]}
    # the timer starts in hal_init, within the first 2 ms; the run is counted from there
    n = int(round(seconds * hz))
    with tempfile.TemporaryDirectory(prefix="image_motion_") as tmp:
        logf = Path(tmp) / "run.log"
        idle_addr = _addr(syms, "al_tail")
        # the link's handler in assembly marks its entry and exit by its save slot: the
        # high-priority one (isr_link_ctx, the tick on the low vector) or, in images built
        # before, the low-priority one (isr_low_ctx, the tick on the high vector)
        if "_isr_link_ctx" in syms:
            markers, tick_isr = {"isr_high": (_addr(syms, "isr_link_ctx"), "Wrote")}, "isr_low"
            # the high vector is a GOTO to the handler, isr_link: it stands for isr_high
            ranges = [("isr_high" if f == "isr_link" else f, a, b) for f, a, b in ranges if f != "isr_high"]
        elif "_isr_low_ctx" in syms:
            markers, tick_isr = {"isr_low": (_addr(syms, "isr_low_ctx"), "Wrote")}, "isr_high"
        else:
            markers, tick_isr = None, "isr_high"
        lines = _setup(cod, MOTION, bauds) + [f"log on {logf}"] + _log_lines(markers) + [
            f"log w 0x{MOTION.t2con:x}", f"log r 0x{idle_addr:x}"]
        # start-up: run to the timer start, then schedule everything against it
        cal = calibrate(cod, MOTION, ranges, bauds, {"PC": wmr_fw.encode(0x07, 1), "AX": wmr_fw.al_reply(0, 0)},
                        markers=markers)
        t0 = _motion_t0(cod, bauds)
        pc_at, ax_at, traffic = _motion_traffic(cfg, n, t0)
        lines += traffic
        t_end = t0 + n * P
        cnt = _addr(syms, "fw_cnt")
        lines += [f"break c {t_end}", "run", "log off", "dump r", "quit"]
        text = _gpsim(lines, timeout)
        acc = _parse_log(logf)
        if os.environ.get("IMAGE_RUN_KEEP"):
            shutil.copy(logf, os.environ["IMAGE_RUN_KEEP"])
    t2 = _first_write(acc, MOTION.t2con)
    # the routine of the background's poll that reads al_tail (once per idle pass): the
    # master's poll itself when it reads it (it looks at the ring before it reads from it),
    # else the ring's reader
    names = {n for n, _, _ in ranges}

    def _reads(fn):
        a, b = _in(ranges, fn)
        return any(ad == idle_addr and k == "Read" and a <= p < b for _, p, k, ad, *_ in acc)
    idle_fn = next(f for f in ("fw_axis_link_poll", "hal_al_read_run", "hal_al_read", "hal_al_getc")
                   if f == "hal_al_getc" or (f in names and _reads(f)))
    res = analyse(acc, ranges, cal, tick_isr, t2 + 1, P, t_end, idle_fn, idle_addr, markers)
    c = _dump_u32(text, cnt, 19)
    names = wmr_fw.STATUS_FIELDS
    status = dict(zip(names, c))
    res.update(status=status, deadline_misses=status["motion_late"] + status["motion_skipped"],
               simulated_s=n / hz, calibration=cal, pc_frames_sent=len(wmr_fw.decode_stream(b"".join(pc_at.values()))),
               axis_replies_sent=2 * len(ax_at))
    return res


def _functions(mapf: Path) -> list[tuple[int, int, str]]:
    """(start, end, name) of every code section and program symbol, sorted: a PC belongs
    to the section it lies in, else to the nearest program symbol below it."""
    out = [(a, b, n) for n, a, b in _ranges(mapf)]
    have = {a for a, _, _ in out}
    syms = sorted((a, n) for n, (a, sp) in gpsim_run.parse_map(str(mapf)).items()
                  if sp == "program" and not re.match(r"^_*\d+_DS_$", n))   # sdcc's local labels
    for i, (a, n) in enumerate(syms):
        if a not in have:
            out.append((a, syms[i + 1][0] if i + 1 < len(syms) else a + 0x10000, n.lstrip("_")))
    return sorted(out)


def motion_profile(image: Path, start: int = 60, periods: int = 20, timeout: float = 900) -> dict:
    """Instruction cycles per function over `periods` motion periods from period `start` of
    the same scripted run as motion_run, from gpsim's trace buffer (every executed
    instruction with its cycle), read every CHUNK cycles so that it never wraps: each
    instruction is charged the cycles up to the next one. {"periods", "cycles_per_period",
    "functions": {name: [cycles per period, entries per period]}}."""
    import bisect
    chunk = 1000
    cfg = _fw_config(image)
    cod, mapf = image / "wmr_fw.cod", image / "wmr_fw.map"
    P = cfg["FW_MOTION_TICK_CYCLES"]
    bauds = {"PC": cfg["FW_UART_BAUD"], "AX": cfg["FW_AL_BAUD"]}
    funcs = _functions(mapf)
    starts = [a for a, _, _ in funcs]
    t0 = _motion_t0(cod, bauds)
    _, _, traffic = _motion_traffic(cfg, start + periods + 1, t0)
    a_, b_ = t0 + start * P, t0 + (start + periods) * P
    # the traffic's own breaks, merged with a trace read every chunk cycles in the window
    evs = []
    i = 0
    while i < len(traffic):
        c = int(traffic[i].split()[2])
        j = i + 2
        while j < len(traffic) and not traffic[j].startswith("break c "):
            j += 1
        evs.append((c, 0, traffic[i + 2:j]))
        i = j
    evs += [(c, 1, ["trace 4000"]) for c in range(a_, b_ + 1, chunk)]
    lines = []
    for c, _, after in sorted(evs, key=lambda e: (e[0], e[1])):
        if c > b_:
            break
        lines += [f"break c {c}", "run"] + after
    text = _gpsim(_setup(cod, MOTION, bauds) + lines + ["quit"], timeout)
    rx = re.compile(r"^(?:\d+: )?0x([0-9A-Fa-f]{16}) \S+ 0x([0-9A-Fa-f]{4}) ")
    seen: dict[int, int] = {}
    for ln in text.splitlines():
        m = rx.match(ln)
        if m:
            c = int(m.group(1), 16)
            if a_ <= c < b_:
                seen[c] = int(m.group(2), 16)
    cyc = sorted(seen)
    prof: dict[str, int] = {}
    calls: dict[str, int] = {}
    for c, nxt in zip(cyc, cyc[1:] + [b_]):
        pc = seen[c]
        k = bisect.bisect_right(starts, pc) - 1
        name = funcs[k][2] if k >= 0 and pc < funcs[k][1] else f"0x{pc:x}"
        prof[name] = prof.get(name, 0) + nxt - c
        if k >= 0 and pc == funcs[k][0]:
            calls[name] = calls.get(name, 0) + 1
    total = sum(prof.values())
    return {"periods": periods, "cycles_per_period": round(total / periods), "traced": len(cyc),
            "functions": {k: [round(v / periods), round(calls.get(k, 0) / periods, 2)]
                          for k, v in sorted(prof.items(), key=lambda kv: -kv[1])}}


# ------------------------------------------------------------------------------------ axis
AXIS = Part("p18f4520", 40_000_000, 1000, 0xFCA, {"MA": ("portc7", "portc6")})
#: the stand-in's axis-link rate, read from its HAL (one definition; gpsim's EUSART limits)
AXIS_LINK_BAUD = int(re.search(r"#define AX4520_LINK_BAUD (\d+)uL", (
    ROOT / "firmware" / "src" / "hal_axis_pic18f4520.c").read_text()).group(1))


def _axis_markers(syms: dict) -> dict:
    """The axis handlers' entry and exit: the first save of each (a write of slot 0 of its
    block, ax_tick_ctx at the high vector, the tick, and ax_link_ctx at the low one) and its
    last restore (the read of that slot); no other code touches the blocks
    (hal_axis_pic.h)."""
    return {"isr_high": (_addr(syms, "ax_tick_ctx"), "Wrote"), "isr_low": (_addr(syms, "ax_link_ctx"), "Wrote")}


def axis_run(image: Path, seconds: float = 1.0, stop_at: float | None = None, timeout: float = 1800) -> dict:
    """The axis image on the 18F4520 stand-in: a scripted master every motion period."""
    cfg = _fw_config(image)
    cod, mapf = image / "wmr_fw.cod", image / "wmr_fw.map"
    syms = gpsim_run.parse_map(str(mapf))
    ranges = _ranges(mapf)
    P = cfg["FW_AX_TICK_CYCLES"]
    div = cfg["FW_MOTION_DIV"]
    hz = cfg["FW_CURRENT_HZ"]
    bauds = {"MA": AXIS_LINK_BAUD}
    n = int(round(seconds * hz))
    with tempfile.TemporaryDirectory(prefix="image_axis_") as tmp:
        logf = Path(tmp) / "run.log"
        idle_addr = _addr(syms, "ax_rx_tail")
        ccpr1l = 0xFBE
        markers = _axis_markers(syms)
        lines = _setup(cod, AXIS, bauds) + [f"log on {logf}"] + _log_lines(markers) + [
            f"log w 0x{AXIS.t2con:x}", f"log r 0x{idle_addr:x}", f"log w 0x{ccpr1l:x}", "log w 0xFAD",
            "log r 0xFAE"]
        cal = calibrate(cod, AXIS, ranges, bauds, {"MA": wmr_fw.al_request(0, 0, (0, 0))}, markers=markers)
        boot = _gpsim(_setup(cod, AXIS, bauds) + [f"break w 0x{AXIS.t2con:x}", "run", "cycles", "quit"], 60)
        m = re.findall(r"(\d+) = 0x[0-9a-fA-F]+\s*$", boot, re.M)
        if not m:
            raise ImageRunError("the axis image never started Timer2")
        t0 = int(m[-1]) + 1
        periods = n // div
        last = periods if stop_at is None else int(stop_at * hz) // div
        for j in range(1, last):
            i_ref = int(4000 * math.sin(2 * math.pi * j / 50))   # moving reference (Q12: ~1 A)
            data = wmr_fw.al_request(j, 1, (i_ref, -i_ref))   # both axes' (one frame)
            lines += [f"break c {t0 + j * div * P + 50}", "run"] + [f"MA.tx = {b}" for b in data]
        t_end = t0 + n * P
        lines += [f"break c {t_end}", "run", "log off", "quit"]
        _gpsim(lines, timeout)
        acc = _parse_log(logf)
    t2 = _first_write(acc, AXIS.t2con)
    # the stand-in has the tick on the high vector (hal_axis_pic.h)
    res = analyse(acc, ranges, cal, "isr_high", t2 + 1, P, t_end, "fw_axis_poll", idle_addr, markers)
    # replies: TXREG writes (18 per answered request); duty: CCPR1L writes (its magnitude)
    tx = [c for c, p, k, ad, v in acc if ad == 0xFAD and k == "Wrote"]
    duty = [(c, v) for c, p, k, ad, v in acc if ad == ccpr1l and k == "Wrote"]
    rx = [c for c, p, k, ad, v in acc if ad == 0xFAE and k == "Read"]
    res.update(deadline_misses=res["tick_misses"], simulated_s=n / hz, calibration=cal,
               requests_sent=last - 1, request_bytes_read=len(rx), reply_bytes=len(tx),
               replies=len(tx) // wmr_fw_reply_len(), motion_period_cycles=div * P,
               duty_nonzero_writes=sum(1 for _, v in duty if v))
    if stop_at is not None and len(rx) >= 20:
        # the last byte of the last request to this axis
        t_last = rx[-1]
        on_after = [c for c, v in duty if c > t_last and v]
        zero = next((c for c, v in duty if c > t_last and v == 0 and not any(x > c for x in on_after)), None)
        res["watchdog_last_request_cycle"] = t_last
        res["watchdog_duty_zero_after_cycles"] = None if zero is None else zero - t_last
    return res


def wmr_fw_reply_len() -> int:
    return len(wmr_fw.al_reply(0, 0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.pil.image_run", description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=("motion", "axis"))
    ap.add_argument("image", type=Path, help="build/firmware/pic/<image> (wmr_fw.cod, .map)")
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--stop-at", type=float, help="axis: the master stops sending after this many s")
    ap.add_argument("--profile", type=int, metavar="PERIODS",
                    help="motion: cycles per function over PERIODS periods (gpsim trace) instead of the run")
    a = ap.parse_args(argv)
    try:
        if a.profile and a.kind == "motion":
            r = motion_profile(a.image.resolve(), periods=a.profile)
        else:
            r = motion_run(a.image.resolve(), a.seconds) if a.kind == "motion" else \
                axis_run(a.image.resolve(), a.seconds, a.stop_at)
    except (ImageRunError, gpsim_run.GpsimError, OSError) as e:
        print(f"image_run: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in r.items() if not k.startswith("_")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
