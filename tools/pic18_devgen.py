#!/usr/bin/env python3
"""Generate SDCC (pic16 port) device headers and device libraries for PIC18 parts.

The Debian sdcc source package has its non-free part removed, which contains the
per-device header ``pic18fXXXX.h`` and library ``libdev18fXXXX.lib``.  gputils
ships Microchip's ``p18fXXXX.inc`` for every device, which lists every special
function register (SFR) with its address and the names of its bits.  From that
this script writes, per device:

* ``<incdir>/pic18fXXXX.h``  -- ``extern __at(addr) __sfr REG;`` for every SFR,
  plus ``__REGbits_t`` bit-field unions and ``REGbits`` for registers whose bits
  the .inc names (one anonymous struct per alternative naming of the bits);
* ``<libdir>/libdev18fXXXX.lib`` -- a gplib archive with one object that defines
  every SFR symbol at its absolute address (libsdcc refers to ``_WREG``,
  ``_FSR0L``, ... and needs them resolved), and the four+four generic-pointer
  EEPROM helpers ``___eeprom_gptrget1..4`` / ``___eeprom_gptrput1..4`` that
  libsdcc jumps to.  They forward to libsdcc's ``___eeprom8_*`` (EEPROM of at
  most 256 bytes) or ``___eeprom16_*`` routines; a device without EEPROM gets
  stubs that read 0 and ignore writes.

The SFR object is written in gpasm assembly (not compiled from C) so that
several names at one address (``TMR1``/``TMR1L``, ``DDRA``/``TRISA``) are plain
labels in one absolute section.

Usage:
    pic18_devgen.py --incdir DIR --libdir DIR [--gputils-header DIR]
                    [--gputils-lkr DIR] [--keep-asm] 18f4520 18f4431 ...

python3 standard library only.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field

GPUTILS_HEADER = "/usr/share/gputils/header"
GPUTILS_LKR = "/usr/share/gputils/lkr"

C_KEYWORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do",
    "double", "else", "enum", "extern", "float", "for", "goto", "if", "inline",
    "int", "long", "register", "restrict", "return", "short", "signed",
    "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned",
    "void", "volatile", "while",
}

_EQU = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s+EQU\s+H'([0-9A-Fa-f]+)'", re.I)
_BITS_HDR = re.compile(r"^;-+\s*([A-Za-z_][A-Za-z0-9_]*)\s+Bits\s*-*", re.I)
_REGS_HDR = re.compile(r"^;-+\s*Register Files", re.I)
_SECTION_END = re.compile(r"^;=+")


@dataclass
class Device:
    name: str                      # "18f4520"
    regs: list[tuple[str, int]] = field(default_factory=list)       # in file order
    bits: dict[str, list[list[tuple[str, int]]]] = field(default_factory=dict)
    eeprom_size: int = 0

    @property
    def upper(self) -> str:
        return self.name.upper()


def parse_inc(path: str, name: str) -> Device:
    dev = Device(name)
    mode = None            # None | "regs" | "bits"
    cur_reg = None
    group: list[tuple[str, int]] = []
    seen_reg = set()

    def flush():
        nonlocal group
        if cur_reg is not None and group:
            dev.bits.setdefault(cur_reg, []).append(group)
        group = []

    with open(path, encoding="latin-1") as fh:
        for raw in fh:
            line = raw.rstrip("\n")
            if _REGS_HDR.match(line):
                mode = "regs"
                continue
            m = _BITS_HDR.match(line)
            if m:
                flush()
                mode, cur_reg = "bits", m.group(1).upper()
                continue
            if _SECTION_END.match(line):
                flush()
                if mode is not None:
                    if mode == "bits":
                        break          # end of register definitions
                    mode = None
                continue
            if mode == "regs":
                m = _EQU.match(line)
                if m and m.group(1).upper() not in seen_reg:
                    seen_reg.add(m.group(1).upper())
                    dev.regs.append((m.group(1).upper(), int(m.group(2), 16)))
            elif mode == "bits":
                if not line.strip():
                    flush()
                    continue
                m = _EQU.match(line)
                if m:
                    pos = int(m.group(2), 16)
                    if 0 <= pos <= 7:
                        group.append((m.group(1), pos))
        flush()
    if not dev.regs:
        raise SystemExit(f"{path}: no register definitions found")
    return dev


def eeprom_size_from_lkr(lkr_dir: str, name: str) -> int:
    path = os.path.join(lkr_dir, f"{name}_g.lkr")
    if not os.path.exists(path):
        return 0
    with open(path, encoding="latin-1") as fh:
        for line in fh:
            m = re.search(r"NAME=eedata\s+START=0x([0-9A-Fa-f]+)\s+END=0x([0-9A-Fa-f]+)", line)
            if m:
                return int(m.group(2), 16) - int(m.group(1), 16) + 1
    return 0


def _ident_ok(n: str) -> bool:
    return re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", n) is not None and n not in C_KEYWORDS


def gen_header(dev: Device) -> str:
    guard = f"__PIC{dev.upper}_H__"
    out = [
        "/*",
        f" * PIC{dev.upper} register definitions for SDCC (pic16 port).",
        f" * Generated by tools/pic18_devgen.py from gputils' p{dev.name}.inc.",
        " * Do not edit.",
        " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
    ]
    reg_names = {r for r, _ in dev.regs}
    for reg, addr in dev.regs:
        if not _ident_ok(reg):
            continue
        out.append(f"#define {reg}_ADDR 0x{addr:04X}")
    out.append("")
    for reg, addr in dev.regs:
        if not _ident_ok(reg):
            continue
        out.append(f"extern __at(0x{addr:04X}) __sfr {reg};")
        groups = dev.bits.get(reg)
        if not groups:
            continue
        used: set[str] = set()
        structs = []
        for grp in groups:
            by_pos: dict[int, str] = {}
            for bname, pos in grp:
                if not _ident_ok(bname) or bname in used or bname in reg_names or pos in by_pos:
                    continue
                by_pos[pos] = bname
            if not by_pos:
                continue
            used.update(by_pos.values())
            fields = []
            for pos in range(8):
                if pos in by_pos:
                    fields.append(f"    unsigned {by_pos[pos]} : 1;")
                else:
                    fields.append("    unsigned : 1;")
            structs.append("  struct {\n" + "\n".join(fields) + "\n  };")
        if not structs:
            continue
        out.append("typedef union {")
        out.extend(structs)
        out.append(f"}} __{reg}bits_t;")
        out.append(f"extern __at(0x{addr:04X}) volatile __{reg}bits_t {reg}bits;")
        out.append("")
    out.append("")
    out.append(f"#endif /* {guard} */")
    return "\n".join(out) + "\n"


def gen_sfr_asm(dev: Device) -> str:
    """gpasm source defining every SFR name (and NAMEbits) at its address."""
    by_addr: dict[int, list[str]] = {}
    for reg, addr in dev.regs:
        if not _ident_ok(reg):
            continue
        names = by_addr.setdefault(addr, [])
        names.append(f"_{reg}")
        if dev.bits.get(reg):
            names.append(f"_{reg}bits")
    out = [
        f"; SFR symbols for PIC{dev.upper}, generated by tools/pic18_devgen.py",
        f"\tlist p={dev.name}",
        "\tradix dec",
        "",
    ]
    for addr in sorted(by_addr):
        names = by_addr[addr]
        for n in names:
            out.append(f"\tglobal {n}")
        out.append(f"sfr_{addr:04x}\tudata_acs 0x{addr:04X}" if addr >= 0xF60
                   else f"sfr_{addr:04x}\tudata 0x{addr:04X}")
        for n in names:
            out.append(f"{n}")
        out.append("\tres 1")
        out.append("")
    out.append("\tend")
    return "\n".join(out) + "\n"


def gen_eeprom_asm(dev: Device) -> str:
    out = [
        f"; generic-pointer EEPROM helpers for PIC{dev.upper} (EEPROM {dev.eeprom_size} bytes),",
        "; generated by tools/pic18_devgen.py",
        f"\tlist p={dev.name}",
        "\tradix dec",
        "",
    ]
    kinds = [f"gptrget{i}" for i in range(1, 5)] + [f"gptrput{i}" for i in range(1, 5)]
    for k in kinds:
        out.append(f"\tglobal ___eeprom_{k}")
    if dev.eeprom_size > 0:
        width = "8" if dev.eeprom_size <= 256 else "16"
        for k in kinds:
            out.append(f"\textern ___eeprom{width}_{k}")
        out.append("")
        out.append("eeprom_helpers\tcode")
        for k in kinds:
            out.append(f"___eeprom_{k}:")
            out.append(f"\tgoto ___eeprom{width}_{k}")
    else:
        # no data EEPROM: reads give 0, writes are dropped
        out.append("")
        out.append("eeprom_helpers\tcode")
        for k in kinds:
            out.append(f"___eeprom_{k}:")
            if k.startswith("gptrget"):
                # result bytes: WREG, PRODL (0xFF3), PRODH (0xFF4), FSR0L (0xFE9)
                out.append("\tclrf 0xFF3, 0")
                out.append("\tclrf 0xFF4, 0")
                out.append("\tclrf 0xFE9, 0")
                out.append("\tretlw 0")
            else:
                out.append("\treturn 0")
    out.append("")
    out.append("\tend")
    return "\n".join(out) + "\n"


def run(cmd: list[str], cwd: str) -> None:
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        sys.stderr.write(f"command failed: {' '.join(cmd)}\n{res.stdout}{res.stderr}")
        raise SystemExit(1)


def build_device(name: str, incdir: str, libdir: str, hdr_dir: str, lkr_dir: str,
                 keep_asm: bool) -> Device:
    inc = os.path.join(hdr_dir, f"p{name}.inc")
    if not os.path.exists(inc):
        raise SystemExit(f"{inc} not found (is gputils installed?)")
    dev = parse_inc(inc, name)
    dev.eeprom_size = eeprom_size_from_lkr(lkr_dir, name)
    os.makedirs(incdir, exist_ok=True)
    os.makedirs(libdir, exist_ok=True)
    with open(os.path.join(incdir, f"pic{name}.h"), "w") as fh:
        fh.write(gen_header(dev))
    gpasm = shutil.which("gpasm")
    gplib = shutil.which("gplib")
    if not gpasm or not gplib:
        raise SystemExit("gpasm/gplib not found (install gputils)")
    with tempfile.TemporaryDirectory() as tmp:
        sources = {f"sfr_{name}.asm": gen_sfr_asm(dev),
                   f"eeprom_{name}.asm": gen_eeprom_asm(dev)}
        objs = []
        for fn, text in sources.items():
            with open(os.path.join(tmp, fn), "w") as fh:
                fh.write(text)
            obj = fn[:-4] + ".o"
            run([gpasm, "-c", "-p", name, "-w", "1", "-o", obj, fn], tmp)
            objs.append(obj)
            if keep_asm:
                shutil.copy(os.path.join(tmp, fn), os.path.join(libdir, fn))
        lib = os.path.join(libdir, f"libdev{name}.lib")
        if os.path.exists(lib):
            os.unlink(lib)
        run([gplib, "-c", lib] + objs, tmp)
    return dev


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--incdir", required=True, help="where pic18fXXXX.h go")
    ap.add_argument("--libdir", required=True, help="where libdev18fXXXX.lib go")
    ap.add_argument("--gputils-header", default=GPUTILS_HEADER)
    ap.add_argument("--gputils-lkr", default=GPUTILS_LKR)
    ap.add_argument("--keep-asm", action="store_true", help="also keep the generated .asm")
    ap.add_argument("devices", nargs="+", help="e.g. 18f4520 18f4431")
    a = ap.parse_args(argv)
    for d in a.devices:
        d = d.lower().removeprefix("pic").removeprefix("p")
        dev = build_device(d, a.incdir, a.libdir, a.gputils_header, a.gputils_lkr, a.keep_asm)
        nbits = sum(1 for r in dev.bits if dev.bits[r])
        print(f"pic18_devgen: {d}: {len(dev.regs)} SFRs, {nbits} with bit fields, "
              f"EEPROM {dev.eeprom_size} B -> pic{d}.h, libdev{d}.lib")
    return 0


if __name__ == "__main__":
    sys.exit(main())
