"""One gpsim process kept open over a pipe: the motion image, its two UARTs, run in steps.

    s = Session(image_dir)          # build/firmware/pic/motion: wmr_fw.cod + .map
    s.boot()                        # run to the tick timer's start (cycle t0)
    s.send("AX", reply_bytes)       # bytes onto a UART towards the PIC (usart module's tx)
    ax = s.run_to(t0 + 1600)        # run; the bytes the PIC sent on the axis link meanwhile
    # Session(..., break_tx=True): run_to also stops at the PIC's writes of 0x5A (a frame's
    # SYNC) to TXREG2, the axis link's transmit register: s.hit, at cycle s.cycle
    pc = s.pc_bytes()               # the bytes the PIC wrote to its PC UART since the last call
    s.close()

Mechanism (gpsim 0.31, ``gpsim -i -S disable`` reading its command line from a pipe):
  - each call writes its commands and ``echo <tag>``, then reads stdout up to the tag
    (a watchdog on the pipe: no tag within ``timeout`` s -> SessionError, gpsim killed);
    gpsim reads its stdin at 25-30 us a character (measured), so tags are short;
  - ``break c N`` + ``run`` stops at cycle N (the breakpoint is used once; gpsim deletes
    nothing, so each one is cleared after its stop: the list stays short; a cycle break
    cut short by another break stays armed in gpsim even when cleared, and is run past);
    with ``break_tx`` a lasting break on writes of the SYNC byte 0x5A to TXREG2, the axis
    link's transmit register, also stops the run (a request's first byte going out; now
    and then a payload or CRC byte equal to it); with ``gate_tx`` not inside the cycle
    window [pil_glo, pil_ghi) that run_to's ``gate`` sets (gpsim Float symbols: its
    integers are 8 bits wide in expressions, and ``cycles`` compares right with a Float
    only as ``cycles * 1.0``). A lasting break costs nothing until it fires (setting and
    clearing one at each stop cost ~1 ms a stop, measured with the command files on /tmp);
  - ``peek_tx``: TXSTA2 read at a stop (TRMT clear: the transmitter is sending);
  - the commands of one stop, and the tag's echo, go in a command file on tmpfs
    (/dev/shm), and only ``ld a.stc`` goes down the pipe (a loaded file's lines cost
    ~10 us each; rewriting the file on this machine's /tmp, ext4 with discard, cost
    2-4 ms a stop);
  - bytes to the PIC: ``MOD.tx = b`` queues b in the usart module's transmit FIFO, which
    shifts it onto the pin at the module's baud rate;
  - bytes from the PIC on the axis link: the AX module's ``console`` and ``hex``
    attributes print every byte its receiver decoded off the pin as ``<XX>`` on stdout,
    in order, between the run's other lines;
  - bytes from the PIC on the PC link: only one module can print to the console without
    the two streams mixing, so the PC side reads the PIC's writes of TXREG1 (gpsim's
    ``log w``, into one file read as it grows; gpsim writes it out at every stop): the
    frames as transmitted.
Everything else gpsim prints is ignored. The process is killed in close(), at exit and
on any error (no orphan gpsim).
"""

from __future__ import annotations

import atexit
import ctypes
import json
import os
import re
import select
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import image_run  # noqa: E402  (tools/pil: its gpsim log parser)

PART = "p18f26k22"
FOSC = 64_000_000
T2CON, TXREG1, TXREG2 = 0xFBA, 0xFAD, 0xF73
SYNC = 0x5A      # an axis-link frame's first byte (fw_alink.h)
PINS = {"PC": ("portc7", "portc6"), "AX": ("portb7", "portb6")}   # (PIC rx, PIC tx)
_BYTE = re.compile(rb"<([0-9A-F]{2})>")
_TXSTA2 = re.compile(r"_TXSTA2bits = 0x([0-9a-fA-F]+)")
_CYC = re.compile(r"(\d+) = 0x[0-9a-fA-F]+\s*$", re.M)


class _LogParser:
    """(cycle, pc, 'Read'|'Wrote', address, value) of every access in gpsim's log text, fed
    in pieces of whole lines. gpsim logs the instruction at which it stopped a second time
    when it goes on (same cycle, same accesses, seen at breaks on TXREG1 and TXREG2
    writes), so an access of an address at the cycle of the last one logged of that
    address, of the same kind, is dropped: no instruction reads (or writes) a register twice."""

    def __init__(self):
        self.cyc = self.pc = None
        self.seen = {}

    def feed(self, text: str) -> list:
        out, cyc, pc, seen = [], self.cyc, self.pc, self.seen
        for ln in text.splitlines():
            m = image_run._LOG.match(ln)
            if m:
                cyc, pc = int(m.group(1), 16), int(m.group(2), 16)
                continue
            m = image_run._ACC.match(ln)
            if m and cyc is not None:
                key = (m.group(1), int(m.group(3), 16))
                if seen.get(key) == cyc:
                    continue
                seen[key] = cyc
                out.append((cyc, pc, key[0], key[1], int(m.group(2), 16)))
        self.cyc, self.pc = cyc, pc
        return out


class SessionError(RuntimeError):
    """gpsim could not be started, crashed, hung or misbehaved (one line)."""


_LIVE: set = set()


def _kill_all():
    for s in list(_LIVE):
        s.close()


atexit.register(_kill_all)


def _die_with_parent() -> None:
    """In the forked child before gpsim starts: SIGKILL when the parent ends, even by SIGKILL,
    which skips atexit (Linux prctl PR_SET_PDEATHSIG = 1); elsewhere nothing. Without it a
    killed run left gpsim spinning on a core. The signal follows the forking thread, and a
    Session is opened by the thread that runs the loop."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def _shm() -> str | None:
    """/dev/shm when it is a writable folder (tmpfs), else None (the default temporary folder).
    Every stop rewrites its command file: 2-4 ms a write on this machine's /tmp (ext4 mounted
    with discard, which frees the truncated blocks synchronously), 0.04 ms on tmpfs (measured)."""
    d = "/dev/shm"
    return d if os.path.isdir(d) and os.access(d, os.W_OK | os.X_OK) else None


def _sweep_stale(folder: str | None) -> None:
    """Remove the session folders (pil_session_<pid>_*) of processes that no longer run: a
    run killed by SIGKILL cannot remove its own (its gpsim dies with it, _die_with_parent)."""
    for p in Path(folder or tempfile.gettempdir()).glob("pil_session_*_*"):
        try:
            pid = int(p.name.split("_")[2])
            os.kill(pid, 0)
        except ValueError:
            continue
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
        except PermissionError:
            continue


class Session:
    """One gpsim process running the motion image (see the module's docstring)."""

    def __init__(self, image: Path, bauds: dict, timeout: float = 30.0, gpsim: str | None = None,
                 watch: tuple = (), break_tx: bool = False, gate_tx: bool = False, peek_tx: bool = False,
                 env: dict | None = None, setup: tuple = (), log: bool = True):
        self.image = Path(image).resolve()
        self.cod = self.image / "wmr_fw.cod"
        if not self.cod.is_file():
            raise SessionError(f"{self.cod}: no image")
        exe = gpsim or shutil.which("gpsim")
        if not exe:
            raise SessionError("gpsim not installed")
        self.timeout = timeout
        self.watch = tuple(watch)   # RAM addresses whose reads and writes are logged too
        self.break_tx = break_tx    # stop at the PIC's writes of 0x5A to TXREG2 too
        self.gate_tx = gate_tx      # ... except inside the window run_to's `gate` gives
        self.peek_tx = peek_tx      # read TXSTA2 at every stop: self.tx_busy
        self.tx_busy = False        # the axis link's transmit shift register was busy (TRMT = 0)
        self._pc_log = []           # (cycle, byte) of the writes of TXREG1 not yet taken
        self.accesses = []          # (cycle, pc, 'Read'|'Wrote', address, value) of those
        _sweep_stale(_shm())
        self.tmp = Path(tempfile.mkdtemp(prefix=f"pil_session_{os.getpid()}_", dir=_shm()))
        self._n = 0
        self._buf = b""
        self._gate = (0, 0)          # the gate's symbols as last set
        self._linger = set()         # cycle breaks cut short by a write of TXREG2 (still armed)
        self.breaks = 0          # run_to calls (one break and resume each)
        self.wall_run = 0.0      # wall time inside run_to
        self.cycle = 0
        self.hit = False         # the last run_to stopped at a write of TXREG2 (at self.cycle)
        self.last_output = ""
        self.last_lines = []
        self.proc = subprocess.Popen([exe, "-i", "-S", "disable"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, bufsize=0,
                                     cwd=self.tmp, start_new_session=True,
                                     env=None if env is None else {**os.environ, **env},
                                     preexec_fn=_die_with_parent)
        _LIVE.add(self)
        try:
            lines = [f"load {self.cod}", f"{PART}.frequency = {FOSC}",
                     f"{PART}.BreakOnInvalidRegisterWrite = false", "module library libgpsim_modules"]
            for mod, baud in bauds.items():
                rx, tx = PINS[mod]
                lines += [f"module load usart {mod}", f"{mod}.rxbaud = {baud}", f"{mod}.txbaud = {baud}",
                          f"node {mod}_to_pic", f"node {mod}_from_pic",
                          f"attach {mod}_to_pic {rx} {mod}.TXPIN", f"attach {mod}_from_pic {tx} {mod}.RXPIN"]
            lines += ["AX.console = true", "AX.hex = true"] if "AX" in bauds else []
            lines += list(setup)      # more modules and their wiring (pyruntime/pil/modloop.py)
            out = self.cmd(lines)
            bad = [ln for ln in out.splitlines() if "ERROR" in ln or "cannot" in ln.lower()]
            if bad:
                raise SessionError(f"gpsim: {bad[0].strip()}")
            if log:           # else nothing is logged (a module taps the registers itself)
                self._log_on()
            if break_tx:
                # gated: a write inside [pil_glo, pil_ghi) does not stop (run_to's `gate`).
                # gpsim 0.31's expressions: integer symbols and literals are held in 8 bits,
                # and `cycles` compares wrongly with a Float unless made one (cycles * 1.0)
                brk = f"break w _TXREG2 == 0x{SYNC:x}"
                if gate_tx:
                    brk = (f"break w _TXREG2, ((_TXREG2 == 0x{SYNC:x}) && "
                           "(((cycles * 1.0) < pil_glo) || ((cycles * 1.0) >= pil_ghi)))")
                out = self.cmd(["symbol pil_glo = 0.5", "symbol pil_ghi = 0.5", brk, "break"])
                if not re.search(r"register write: reg\(0x%x\)\s*\n\s*Expr:" % TXREG2, out):
                    raise SessionError("gpsim: could not set the write break on TXREG2")
            # gpsim gives a new breakpoint the lowest free number: the log registrations hold
            # theirs for good, so every break of this session takes (and gives back) this one
            used = {int(m) for m in re.findall(r"^(\d+):", self.cmd(["break"]), re.M)}
            self._bp = min(set(range(len(used) + 1)) - used)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ the pipe
    def cmd(self, lines: list[str], file: str | None = None) -> str:
        """Send commands, return gpsim's output up to their end (watchdog: self.timeout).
        gpsim reads its stdin at about 25-30 us a character (measured: ``echo @@pil123@@``
        0.78 ms, ``echo @123`` 0.32 ms), so the tag is short. With `file` (a name in the
        session's folder, where gpsim runs), the lines and the tag's echo go into that
        command file, and only ``ld <file>`` goes down the pipe."""
        if self.proc is None:
            raise SessionError("gpsim session is closed")
        self._n += 1
        tag = f"@{self._n}".encode()
        if file is not None:
            (self.tmp / file).write_text("\n".join([*lines, f"echo {tag.decode()}"]) + "\n")
            text = f"ld {file}\n"
        else:
            text = "\n".join(lines) + f"\necho {tag.decode()}\n"
        try:
            self.proc.stdin.write(text.encode())
        except (BrokenPipeError, OSError):
            self.close()
            raise SessionError("gpsim exited (broken pipe)") from None
        end = time.monotonic() + self.timeout
        fd = self.proc.stdout.fileno()
        while True:
            i = self._buf.find(tag + b"\n")
            # the echo's output is a line of its own; gpsim also echoes the command line
            while i >= 0 and (self._buf[max(0, i - 5):i] == b"echo " or (i > 0 and self._buf[i - 1] != 10)):
                i = self._buf.find(tag + b"\n", i + 1)
            if i >= 0:
                out, self._buf = self._buf[:i], self._buf[i + len(tag) + 1:]
                return out.decode("latin-1")
            left = end - time.monotonic()
            r = select.select([fd], [], [], max(0.0, left))[0] if left > 0 else []
            if not r:
                self.last_output = self._buf[-2000:].decode("latin-1")
                self.close()
                raise SessionError(f"gpsim did not answer within {self.timeout:g} s (hung); killed")
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                try:
                    rc = self.proc.wait(timeout=2)
                except subprocess.TimeoutExpired:
                    rc = None
                self.close()
                how = f"signal {-rc}" if rc is not None and rc < 0 else f"status {rc}"
                raise SessionError(f"gpsim exited unexpectedly ({how})")
            self._buf += chunk

    def close(self) -> None:
        """Kill gpsim (its process group) and remove the temporary folder."""
        p, self.proc = getattr(self, "proc", None), None
        if p is not None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass
            for f in (p.stdin, p.stdout):
                try:
                    f.close()
                except OSError:
                    pass
        _LIVE.discard(self)
        if getattr(self, "tmp", None) is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ simulation
    def boot(self) -> int:
        """Run to the image's start of Timer2 (the tick); returns t0, the cycle after it."""
        out = self.cmd([f"break w 0x{T2CON:x}", "run", "cycles"])
        m = _CYC.findall(out)
        if not m:
            raise SessionError("the motion image never started Timer2")
        self.cmd([f"clear {self._bp}"])
        self.cycle = int(m[-1])
        return self.cycle + 1

    def send(self, mod: str, data: bytes) -> None:
        """Queue bytes on a usart module towards the PIC (sent at its baud from now)."""
        if data:
            self.cmd([f"{mod}.tx = {b}" for b in data], file="send.stc")

    def run_to(self, cycle: int, send: dict | None = None, gate: tuple | None = None,
               peek: bool = True, pre: tuple = ()) -> bytes:
        """Queue `send` ({module: bytes}), run to `cycle`; the axis-link bytes the PIC sent.
        With break_tx, a write of 0x5A to TXREG2 before `cycle` stops the run there instead:
        then self.hit is True and self.cycle is that write's instruction cycle. With gate_tx,
        `gate` = (lo, hi): such a write at a cycle in [lo, hi) does not stop the run.
        With peek_tx and `peek`, self.tx_busy says whether the PIC's axis-link transmitter
        was sending at the stop (TXSTA2's TRMT bit clear); else it is None."""
        if cycle <= self.cycle:
            raise SessionError(f"internal: run_to({cycle}) at cycle {self.cycle}")
        lines = list(pre)     # commands before the run (a module's attribute set)
        for mod, data in (send or {}).items():
            lines += [f"{mod}.tx = {b}" for b in data]
        if self.gate_tx and (gate or (0, 0)) != self._gate:   # set when it changes
            self._gate = lo, hi = gate or (0, 0)
            lines += [f"pil_glo = {lo}.0", f"pil_ghi = {hi}.0"]
        peek = self.peek_tx and peek
        # `cycles` says where it stopped (the cycle after the stopping instruction's)
        after = ["cycles", f"clear {self._bp}"] + (["_TXSTA2"] if peek else [])
        lines += [f"break c {cycle}", "run"] + after
        t = time.perf_counter()
        ax = b""
        self.hit = False
        while True:
            # one command file per stop (a loaded file's lines cost ~10 us each)
            self.last_lines = lines
            # by a name relative to gpsim's folder (this one, where it was started), the
            # tag's echo inside: a command's characters cost gpsim's reading time (`load` +
            # the absolute path: +0.85 ms a stop, measured)
            out = self.cmd(lines, file="ab"[self.breaks & 1] + ".stc")
            self.breaks += 1
            ax += bytes(int(h, 16) for h in _BYTE.findall(out.encode("latin-1")))
            m = _CYC.findall(out)
            at = int(m[-1]) - 1 if m else -1
            if self.cycle < at < cycle:
                self.cycle = at
                if self.break_tx and "cycle break:" not in out and "_TXREG2" in out:
                    self.hit = True
                    self._linger.add(cycle)
                    break
                if at in self._linger and "cycle break:" in out:
                    # a cycle break that a write of TXREG2 cut short before it was reached:
                    # gpsim's `clear` leaves it armed (seen), so it stops a later run; go on
                    self._linger.discard(at)
                    lines = [f"break c {cycle}", "run"] + after
                    continue
            elif at == cycle:
                self.cycle = cycle
                self._linger.discard(cycle)
                break
            raise SessionError(f"gpsim did not stop at cycle {cycle}" + (" or a write of TXREG2" if self.break_tx else "")
                               + f": {(out.strip().splitlines() or ['no output'])[-1][:120]}")
        self.wall_run += time.perf_counter() - t
        self.tx_busy = None
        if peek:
            m = _TXSTA2.findall(out)
            if not m:
                raise SessionError("gpsim did not show TXSTA2")
            self.tx_busy = not int(m[-1], 16) & 0x02
        return ax

    def _log_on(self) -> None:
        """One log file for the session, never closed: each ``log r|w`` takes one of gpsim's
        breakpoint slots, and ``log off`` does not give them back (out of breakpoints after
        ~340 reopenings, seen), so the file is read as it grows (gpsim writes it out at every
        stop)."""
        self._logf = self.tmp / "pc.log"
        self._log_pos = 0
        self._log_rest = ""
        self._log = _LogParser()
        out = self.cmd([f"log on {self._logf}", f"log w 0x{TXREG1:x}"] +
                       [f"log {k} 0x{a:x}" for a in self.watch for k in ("r", "w")])
        if "out of breakpoints" in out:
            raise SessionError("gpsim: out of breakpoints")

    def _read_log(self) -> None:
        """Parse what gpsim added to the log: the watched addresses' accesses go to
        self.accesses, the writes of TXREG1 to the PC's bytes. gpsim writes the log out at
        every stop (seen: its last line is always the instruction before the stop), so the
        log is whole up to self.cycle. (Logging TXREG2's 11 writes a period as well cost
        0.7 ms a period of gpsim's time, measured: its writes are not logged.)"""
        try:
            with open(self._logf, "rb") as fh:
                fh.seek(self._log_pos)
                new = fh.read()
        except FileNotFoundError:
            return
        self._log_pos += len(new)
        text = self._log_rest + new.decode("latin-1")
        cut = text.rfind("\n")
        self._log_rest, text = text[cut + 1:], text[:cut + 1]
        for e in self._log.feed(text):
            c, pc, k, a, v = e
            if a in self.watch:
                self.accesses.append(e)
            elif k == "Wrote" and a == TXREG1:
                self._pc_log.append((c, v & 0xFF))

    def pc_bytes(self, before: int | None = None) -> bytes:
        """The bytes the PIC wrote to TXREG1 (the PC UART) since the last call, up to the
        last stop, or only those written before cycle `before` (the rest are kept)."""
        self._read_log()
        q = self._pc_log
        n = len(q) if before is None else next((i for i, (c, _) in enumerate(q) if c >= before), len(q))
        self._pc_log = q[n:]
        return bytes(v for _, v in q[:n])

    def read_u32(self, addr: int, n: int) -> list[int]:
        """n little-endian uint32 from RAM at addr (``x`` of each byte)."""
        out = self.cmd([f"x 0x{addr + i:x}" for i in range(4 * n)])
        vals = [int(v, 16) for v in re.findall(r"=\s*0x([0-9a-fA-F]+)", out)]
        if len(vals) < 4 * n:
            raise SessionError(f"could not read RAM at 0x{addr:x}")
        b = vals[-4 * n:]
        return [b[4 * i] | b[4 * i + 1] << 8 | b[4 * i + 2] << 16 | b[4 * i + 3] << 24 for i in range(n)]


def main(argv=None) -> int:
    """``python tools/pil/session.py IMAGE_DIR``: the pipe's costs, in ms (median of 50)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: session.py build/firmware/pic/motion", file=sys.stderr)
        return 2
    try:
        with Session(Path(args[0]), {"PC": 115200, "AX": 1000000}) as s:
            c = s.boot() + 100

            def med(f):
                ts = []
                for _ in range(50):
                    t = time.perf_counter()
                    f()
                    ts.append(time.perf_counter() - t)
                return round(1e3 * statistics.median(ts), 3)

            out = {"echo_ms": med(lambda: s.cmd(["echo x"]))}
            for name, step in (("stop_10_cycles_ms", 10), ("stop_1600_cycles_ms", 1600),
                               ("stop_16000_cycles_ms", 16000)):
                def one(step=step):
                    nonlocal c
                    c += step
                    s.run_to(c)
                out[name] = med(one)
            # one period's 16 000 cycles in 1, 2 and 3 stops, interleaved (the load weighs
            # on all three alike): the simulation's cost and each stop's
            ts = {n: [] for n in (1, 2, 3)}
            for _ in range(50):
                for n in ts:
                    t = time.perf_counter()
                    for i in range(n):
                        c += 16000 // n + (16000 % n if i == n - 1 else 0)
                        s.run_to(c)
                    ts[n].append(time.perf_counter() - t)
            for n, v in ts.items():
                out[f"period_in_{n}_stops_ms"] = round(1e3 * statistics.median(v), 3)
    except (SessionError, OSError) as e:
        print(f"session: {e}", file=sys.stderr)
        return 2
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
