#!/usr/bin/env python3
"""Run an sdcc-built PIC18F4520 program on gpsim in batch mode and read results.

Library use::

    from gpsim_run import run
    r = run("/abs/prog.cod")                     # .map next to it is used
    r.int32("results", 8)      # -> list of 8 int32 from global `results`
    r.read("buf", 5)           # -> 5 raw bytes of global `buf`
    r.cycles                   # instruction-cycle counter when `done()` was hit
    run("/abs/prog.cod", marker="mark", marks=4).marks   # counter at each mark()

CLI::

    gpsim_run.py prog.cod [--map prog.map] [--int32 SYM[:N]] [--int16 SYM[:N]]
                 [--bytes SYM:N] [--marker mark --marks N] [--json]

How it works: writes a gpsim script (absolute paths, since gpsim changes into the
script's folder) that loads the program, sets breakpoints on ``_done`` (and on an
optional marker function), runs, prints the cycle counter at every stop, then
``dump r`` (all file registers) and quits.  RAM bytes of C globals are decoded at
the addresses of their ``_name`` symbols in the gplink ``.map`` file (link with
``-Wl,-m``); multi-byte values are little-endian, as sdcc stores them.

``p18f4520.BreakOnInvalidRegisterWrite = false`` is set so the default crt0 (which
clears RAM past the 4520's 1.5 KB) does not stop the simulation; linking with
``--use-crt=crt0i.o`` avoids that clearing altogether.

python3 standard library only.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field

__all__ = ["run", "parse_map", "GpsimResult", "GpsimError"]


class GpsimError(RuntimeError):
    pass


def parse_map(path: str) -> dict[str, tuple[int, str]]:
    """Symbols of a gplink .map: {'_name': (address, 'data'|'program')}."""
    syms: dict[str, tuple[int, str]] = {}
    rx = re.compile(r"^\s*(\S+)\s+0x([0-9a-fA-F]+)\s+(data|program)\s+(?:static|extern)\b")
    with open(path, encoding="latin-1") as fh:
        for line in fh:
            m = rx.match(line)
            if m:
                syms.setdefault(m.group(1), (int(m.group(2), 16), m.group(3)))
    return syms


def map_sections(path: str) -> list[tuple[str, str, int, str, int]]:
    """Section table of a gplink .map: (name, type, address, location, size)."""
    out = []
    rx = re.compile(r"^\s*(\S+)\s+(code|udata|idata|romdata|udata_acs|udata_shr|udata_ovr|idata_acs|"
                    r"code_pack|romdata_pack|data)\s+0x([0-9a-fA-F]+)\s+(program|data)\s+0x([0-9a-fA-F]+)")
    with open(path, encoding="latin-1") as fh:
        for line in fh:
            m = rx.match(line)
            if m:
                out.append((m.group(1), m.group(2), int(m.group(3), 16), m.group(4), int(m.group(5), 16)))
    return out


def rom_ram_usage(map_path: str) -> dict[str, int]:
    """Bytes of program memory and of data memory (excluding SFRs) used, from the map."""
    rom = ram = 0
    for name, typ, addr, loc, size in map_sections(map_path):
        if loc == "program":
            if addr < 0x200000:          # skip config words / idlocs
                rom += size
        elif addr < 0xF00:               # skip SFR sections (generated libdev)
            ram += size
    return {"rom": rom, "ram": ram}


@dataclass
class GpsimResult:
    cycles: int                               # cycle counter at the final stop (_done)
    marks: list[int] = field(default_factory=list)   # counter at each marker hit
    ram: dict[int, int] = field(default_factory=dict)
    symbols: dict[str, tuple[int, str]] = field(default_factory=dict)
    log: str = ""

    def addr(self, sym: str) -> int:
        for k in (sym, "_" + sym):
            if k in self.symbols:
                return self.symbols[k][0]
        raise KeyError(f"symbol {sym!r} not in map")

    def read(self, sym: str, size: int, offset: int = 0) -> bytes:
        a = self.addr(sym) + offset
        try:
            return bytes(self.ram[a + i] for i in range(size))
        except KeyError as e:
            raise GpsimError(f"address 0x{e.args[0]:x} not in the RAM dump") from None

    def _ints(self, sym: str, n: int, width: int, signed: bool) -> list[int]:
        raw = self.read(sym, n * width)
        fmt = {1: "b", 2: "h", 4: "i"}[width]
        if not signed:
            fmt = fmt.upper()
        return list(struct.unpack("<" + fmt * n, raw))

    def int8(self, sym, n=1):   return self._ints(sym, n, 1, True)
    def uint8(self, sym, n=1):  return self._ints(sym, n, 1, False)
    def int16(self, sym, n=1):  return self._ints(sym, n, 2, True)
    def uint16(self, sym, n=1): return self._ints(sym, n, 2, False)
    def int32(self, sym, n=1):  return self._ints(sym, n, 4, True)
    def uint32(self, sym, n=1): return self._ints(sym, n, 4, False)


_DUMP = re.compile(r"^([0-9a-fA-F]{4}):((?:\s+(?:[0-9a-fA-F]{2}|--)){16})")
_CYC = re.compile(r"(\d+) = 0x[0-9a-fA-F]+\s*$")
_EXEC = re.compile(r"Execution at .*\(0x([0-9a-fA-F]+)\)")


def run(prog: str, map_path: str | None = None, *, processor: str = "p18f4520",
        done: str = "done", marker: str | None = None, marks: int = 0,
        timeout: float = 60.0, gpsim: str | None = None) -> GpsimResult:
    """Simulate `prog` (.cod or .hex) until the C function `done` is entered.

    If `marker` is given, the C function of that name must be called exactly
    `marks` times before `done`; the cycle counter at each entry is in `.marks`.
    """
    prog = os.path.abspath(prog)
    if map_path is None:
        map_path = os.path.splitext(prog)[0] + ".map"
    map_path = os.path.abspath(map_path)
    if not os.path.exists(map_path):
        raise GpsimError(f"{map_path} not found (link with -Wl,-m)")
    syms = parse_map(map_path)
    gpsim = gpsim or shutil.which("gpsim") or "gpsim"

    def code_addr(name: str) -> int:
        s = syms.get("_" + name) or syms.get(name)
        if not s or s[1] != "program":
            raise GpsimError(f"function {name!r} not found in {map_path}")
        return s[0]

    done_addr = code_addr(done)
    mark_addr = code_addr(marker) if marker else None
    lines = []
    if prog.lower().endswith(".hex"):
        lines += [f"load {processor} {prog}"]
    else:
        lines += [f"load {prog}"]
    lines += [f"{processor}.BreakOnInvalidRegisterWrite = false",
              f"break e 0x{done_addr:x}"]
    if mark_addr is not None:
        lines.append(f"break e 0x{mark_addr:x}")
    for _ in range(marks + 1):
        lines += ["run", "cycles"]
    lines += ["dump r", "quit"]

    with tempfile.TemporaryDirectory(prefix="gpsim_run_") as tmp:
        stc = os.path.join(tmp, "run.stc")
        with open(stc, "w") as fh:
            fh.write("\n".join(lines) + "\n")
        try:
            res = subprocess.run([gpsim, "-i", "-S", "disable", "-c", stc],
                                 capture_output=True, text=True, timeout=timeout,
                                 stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired as e:
            raise GpsimError(f"gpsim timed out after {timeout}s (no `{done}()` reached?)") from e
    log = res.stdout + res.stderr
    stops: list[tuple[int | None, int]] = []       # (pc, cycles)
    pc = None
    ram: dict[int, int] = {}
    for line in log.splitlines():
        m = _EXEC.search(line)
        if m:
            pc = int(m.group(1), 16)
            continue
        m = _DUMP.match(line)
        if m:
            base = int(m.group(1), 16)
            for i, tok in enumerate(m.group(2).split()):
                if tok != "--":
                    ram[base + i] = int(tok, 16)
            continue
        m = _CYC.search(line)
        if m and "gpsim>" in line:
            stops.append((pc, int(m.group(1))))
            pc = None
    if len(stops) != marks + 1:
        raise GpsimError(f"expected {marks + 1} stops, got {len(stops)}\n{log[-3000:]}")
    if stops[-1][0] != done_addr:
        raise GpsimError(f"simulation did not stop at {done}() (0x{done_addr:x}) but at "
                         f"{stops[-1][0]!r}\n{log[-3000:]}")
    for pcm, _ in stops[:-1]:
        if pcm != mark_addr:
            raise GpsimError(f"unexpected stop at {pcm!r} (expected marker {marker})\n{log[-3000:]}")
    if not ram:
        raise GpsimError("no RAM dump in gpsim output\n" + log[-3000:])
    return GpsimResult(cycles=stops[-1][1], marks=[c for _, c in stops[:-1]], ram=ram,
                       symbols=syms, log=log)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="run an sdcc PIC18F4520 program on gpsim")
    ap.add_argument("prog", help=".cod (preferred) or .hex")
    ap.add_argument("--map", help="gplink .map (default: next to prog)")
    ap.add_argument("--processor", default="p18f4520")
    ap.add_argument("--done", default="done", help="C function that ends the run")
    ap.add_argument("--marker", help="C function whose entries are timed")
    ap.add_argument("--marks", type=int, default=0, help="how often the marker is called")
    ap.add_argument("--int32", action="append", default=[], metavar="SYM[:N]")
    ap.add_argument("--int16", action="append", default=[], metavar="SYM[:N]")
    ap.add_argument("--bytes", action="append", default=[], metavar="SYM:N")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args(argv)
    r = run(a.prog, a.map, processor=a.processor, done=a.done, marker=a.marker,
            marks=a.marks, timeout=a.timeout)
    out: dict = {"cycles": r.cycles}
    if a.marker:
        out["marks"] = r.marks
    for spec, fn in [(s, r.int32) for s in a.int32] + [(s, r.int16) for s in a.int16]:
        sym, _, n = spec.partition(":")
        out[sym] = fn(sym, int(n or 1))
    for spec in a.bytes:
        sym, _, n = spec.partition(":")
        out[sym] = r.read(sym, int(n or 1)).hex()
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k} = {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
