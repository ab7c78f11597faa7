#!/usr/bin/env python3
"""Worst-case software-stack depth of a PIC18 image built by sdcc's pic16 port.

gplink's map gives the size of the software stack (`#pragma stack`, the `ustat_*`
section) but not how much of it the program needs. sdcc's pic16 functions are not
reentrant (locals are static), yet every function pushes the `.registers` bytes it uses
in its prologue, and callers push arguments, so a call chain can need more stack than
RAM has. This reads the `.asm` that sdcc writes next to each object and computes, for
every root (`main` and each interrupt vector), the deepest push sequence over all call
paths. An interrupt may arrive at the deepest point of what it preempts, so the need is
main + low-priority ISR + high-priority ISR.

Each function is walked forward with the depth at every label taken from the jumps to it
(a label reached at two depths is an error), so each path's pushes are counted. Pushes: a `POSTDEC1` destination; pops: a
`PREINC1` or `POSTINC1` source, `INCF FSR1L`, and `MOVLW k` + `ADDWF FSR1L, F` (argument clean-up).
A callee's depth adds at the point of the CALL/RCALL/GOTO, its net change after it
(libsdcc's __gptrput* pop their argument). The hardware return stack
(31 levels) is reported too. Library routines (libsdcc) are compiled from the sdcc
library sources with the same compiler (-S) and analysed the same way; written here,
not taken from a library, because no tool for sdcc's pic16 output exists.

  pic_stack.py --map wmr_fw.map --sdcc SDCC --device 18f4431 a.asm b.asm ... [--check]

--check: exit 1 if the need exceeds the stack in the map. A computed jump (MOVWF PCL)
is accepted only as a switch table whose targets are labels of the same function; any
other indirect transfer, unbalanced function or unknown callee is an error (exit 2).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

_LABEL = re.compile(r"^([A-Za-z_]\w*):\s*(;.*)?$")
_LOCAL = re.compile(r"^_\d+_DS_$|^_lab_\w+$|^[A-Za-z]\w*$")   # sdcc's and inline asm's labels
_INSN = re.compile(r"^\s+([A-Za-z*+]+)\s*(.*?)\s*(;.*)?$")
_SECTION = re.compile(r"^(\S+)\s+code(\s+\S+)?\s*$")
_IVEC = re.compile(r"^ivec_0x(\d+)_(\w+):")
_AT_VEC = {"0x000008": "isr1", "0x000018": "isr2"}   # sdcc puts a __naked handler at its vector
_JUMPS = {"BRA", "GOTO", "BZ", "BNZ", "BC", "BNC", "BN", "BNN", "BOV", "BNOV"}
_SKIPS = {"BTFSS", "BTFSC", "DECFSZ", "INCFSZ", "DCFSNZ", "INFSNZ", "CPFSEQ", "CPFSGT",
          "CPFSLT", "TSTFSZ"}
_PUSH = {"POSTDEC1", "_POSTDEC1"}
_POP = {"PREINC1", "_PREINC1", "POSTINC1", "_POSTINC1"}
_SP = {"FSR1L", "_FSR1L"}


class StackError(Exception):
    pass


@dataclass
class Func:
    name: str
    src: str
    # ("lab", name) ("d", bytes) ("call", f) ("jmp", label, conditional) ("ret",)
    # ("tail", f) ("skip",) ("table",) in text order
    ins: list = field(default_factory=list)
    refs: set = field(default_factory=set)        # symbols used as data operands
    pushed: set = field(default_factory=set)      # registers saved by MOVFF reg, POSTDEC1
    tblrd: bool = False                           # reads program memory (TBLPTR/TABLAT)


def _operands(s: str) -> list[str]:
    return [p.strip() for p in s.split(",")] if s else []


def parse_asm(path: Path, funcs: dict[str, Func], roots: dict[str, str]) -> None:
    """Add every function of one sdcc .asm file to funcs; interrupt vectors to roots."""
    cur: Func | None = None
    vec: str | None = None                        # interrupt vector being read
    at_vec: str | None = None                     # section placed at a vector address
    last_lit: int | None = None
    for line in path.read_text(errors="replace").splitlines():
        m = _IVEC.match(line)
        if m:
            cur, vec = None, f"isr{m.group(1)}"
            continue
        m = _LABEL.match(line)
        if m:
            if cur is not None and _LOCAL.match(m.group(1)):
                cur.ins.append(("lab", m.group(1)))
            elif m.group(1).startswith("_"):
                cur = Func(m.group(1), str(path))
                if cur.name in funcs:
                    raise StackError(f"{path}: {cur.name} defined twice")
                funcs[cur.name] = cur
                if at_vec:                        # a __naked handler placed at its vector
                    roots[at_vec] = cur.name
            at_vec = None
            last_lit = None
            continue
        m = _SECTION.match(line)
        if m:
            cur = None
            if "_ivec_" not in line:
                vec = None
            at_vec = _AT_VEC.get((m.group(2) or "").strip().lower())
            continue
        m = _INSN.match(line)
        if not m:
            continue
        op, args = m.group(1).upper(), _operands(m.group(2))
        if vec is not None and cur is None:
            if op != "GOTO" or not args:
                raise StackError(f"{path}: vector {vec}: expected GOTO handler, got {op}")
            roots[vec] = args[0]
            vec = None
            continue
        if cur is None or op in ("GLOBAL", "EXTERN", "LIST", "RADIX", "END", "RES", "DB", "DW"):
            continue
        ua = [x.upper() for x in args]
        out = cur.ins.append
        if op not in ("CALL", "RCALL") and op not in _JUMPS:
            cur.refs.update(re.findall(r"(?<![\w.])(_\w+)", m.group(2)))
        if op == "MOVFF" and len(ua) == 2 and ua[1] in _PUSH:
            cur.pushed.add(ua[0].lstrip("_"))
        if op.startswith("TBLRD"):
            cur.tblrd = True
        if op == "MOVFF" and len(ua) == 2:
            if ua[1] in _PUSH:
                out(("d", 1))
            if ua[0] in _POP:
                out(("d", -1))
            if ua[1] in _SP and ua[0] not in ("FSR2L", "_FSR2L"):
                raise StackError(f"{path}: {cur.name}: FSR1L loaded from {args[0]}")
        elif op in ("MOVWF", "CLRF", "SETF") and ua and ua[0] in _PUSH:
            out(("d", 1))
        elif op == "MOVF" and ua and ua[0] in _POP:
            out(("d", -1))
        elif op in ("INCF", "DECF") and ua and ua[0] in _SP:
            out(("d", -1 if op == "INCF" else 1))
        elif op in ("ADDWF", "SUBWF") and ua and ua[0] in _SP:
            if last_lit is None:
                raise StackError(f"{path}: {cur.name}: {op} FSR1L without a literal in W")
            out(("d", -last_lit if op == "ADDWF" else last_lit))
        elif op in ("CALL", "RCALL"):
            if not args or not re.match(r"^_\w+$", args[0]):
                raise StackError(f"{path}: {cur.name}: indirect {op} {m.group(2)}")
            out(("call", args[0]))
        elif op in _JUMPS:
            if not args:
                raise StackError(f"{path}: {cur.name}: {op} without a target")
            if _LOCAL.match(args[0]):
                out(("jmp", args[0], op not in ("BRA", "GOTO")))
            elif op == "GOTO" and re.match(r"^_\w+$", args[0]):
                out(("tail", args[0]))
            else:
                raise StackError(f"{path}: {cur.name}: jump {op} {m.group(2)}")
        elif op in _SKIPS:
            out(("skip",))
        elif op == "MOVWF" and ua and ua[0] in ("PCL", "_PCL"):
            out(("table",))    # a switch: the GOTOs that follow are its entries
        elif op in ("RETURN", "RETFIE", "RETLW"):
            out(("ret",))
        elif op in ("PUSH", "POP", "CALLW") or (ua and ua[0] in ("TOSL", "TOSH", "TOSU", "_TOSL")):
            raise StackError(f"{path}: {cur.name}: {op} {m.group(2)} (return-stack manipulation)")
        last_lit = None
        if op == "MOVLW" and args:
            try:
                last_lit = int(args[0], 0)
            except ValueError:
                pass


def _lib_source(name: str, lib_src: Path) -> Path | None:
    """The libsdcc C file defining asm symbol `name` (sdcc prefixes one underscore)."""
    c_name = name[1:]
    pat = re.compile(rf"^[^;#]*\b{re.escape(c_name)}\s*\(", re.M)
    for p in sorted(lib_src.rglob("*.c")):
        if p.stem.lstrip("_") == c_name.lstrip("_") or p.stem.endswith(c_name.lstrip("_")):
            if pat.search(p.read_text(errors="replace")):
                return p
    return None


def resolve(funcs: dict[str, Func], sdcc: str, device: str, lib_src: Path, workdir: Path) -> None:
    """Compile (sdcc -S) and parse the library routines the program calls."""
    roots: dict[str, str] = {}
    done: set[str] = set()
    while True:
        missing = sorted({i[1] for f in funcs.values() for i in f.ins
                          if i[0] in ("call", "tail") and i[1] not in funcs} - done)
        if not missing:
            return
        for name in missing:
            done.add(name)
            if name.startswith("___eeprom_"):
                # tools/pic18_devgen.py: the device library's forwarders to libsdcc's
                # ___eeprom8_* (EEPROM <= 256 B) routines, one GOTO each
                fwd = Func(name, "libdev (tools/pic18_devgen.py)")
                fwd.ins.append(("tail", "___eeprom8_" + name[len("___eeprom_"):]))
                funcs[name] = fwd
                continue
            src = _lib_source(name, lib_src)
            if src is None:
                raise StackError(f"callee {name}: not in the program nor in {lib_src}")
            out = workdir / (src.stem + ".asm")
            r = subprocess.run([sdcc, "-mpic16", f"-p{device}", "--use-non-free", "-S",
                                str(src), "-o", str(out)], capture_output=True, text=True)
            if r.returncode != 0 or not out.exists():
                raise StackError(f"sdcc -S {src} failed: {r.stderr.strip().splitlines()[-1:]}")
            parse_asm(out, funcs, roots)
            if name not in funcs:
                raise StackError(f"callee {name}: {src} does not define it")


def depth(name: str, funcs: dict[str, Func], memo: dict, stack: tuple = ()) -> tuple:
    """(deepest stack bytes, stack change on return, return levels, deepest path) of a call.

    Forward walk over the text with the stack depth known at each label from the jumps to
    it (sdcc's code: each label is reached at one depth; a conflict is an error); code
    after an unconditional transfer is dead until a label that some jump reaches.
    """
    if name in memo:
        return memo[name]
    if name in stack:
        raise StackError("recursion: " + " -> ".join(stack + (name,)))
    if name not in funcs:
        raise StackError(f"callee {name} unknown")
    f = funcs[name]
    at: dict[str, int] = {}
    deep = levels = 0
    path = [name]
    nets: set[int] = set()

    def reach(label: str, d: int) -> bool:
        if at.setdefault(label, d) != d:
            raise StackError(f"{f.src}: {name}: label {label} reached at depths {at[label]} and {d}")
        return True

    for _ in range(len(f.ins) + 1):        # until the label depths stop changing
        before = dict(at)
        d: int | None = 0
        skip = table = False
        for ins in f.ins:
            kind = ins[0]
            if kind == "lab":        # (sdcc labels its switch table: the table goes on)
                if d is not None:
                    reach(ins[1], d)
                d = at.get(ins[1])
                continue
            if d is None:
                continue
            was_skip, skip = skip, False
            if kind == "skip":
                skip = True
            elif kind == "d":
                d += ins[1]
                deep = max(deep, d)
            elif kind in ("call", "tail"):
                cb, cn, cl, cp = depth(ins[1], funcs, memo, stack + (name,))
                levels = max(levels, cl + (1 if kind == "call" else 0))
                if d + cb > deep:
                    deep, path = d + cb, [name] + cp
                d += cn
                if kind == "tail":
                    nets.add(d)
                    if not was_skip:
                        d = None
            elif kind == "jmp":
                reach(ins[1], d)
                if not ins[2] and not was_skip and not table:
                    d = None
            elif kind == "ret":
                nets.add(d)
                if not was_skip:
                    d = None
            elif kind == "table":
                table = True
            if kind != "jmp" and kind != "table":
                table = False
        if at == before:
            break
    if not nets:
        # never returns (main's endless loop), or a leaf ending in gpasm's `end` that
        # falls through to its caller's code (libsdcc's eeprom8_write): no change to pass on
        nets.add(0)
    if len(nets) != 1:
        raise StackError(f"{f.src}: {name}: stack change at return differs or is unknown: {sorted(nets)}")
    memo[name] = (deep, nets.pop(), levels, path)
    return memo[name]


# ---- reentrancy: what the interrupts share with what they interrupt --------------------

# data symbols that are some routine's private working storage: libsdcc's statics
# (__mullong_x, ...), tools/pil/wmr_mul.h's scratch blocks (_wmr__*), the firmware's
# multiply blocks (_fw_mul_*)
SCRATCH_RE = r"^(__\w+|_wmr__\w+|_fw_mul_\w+)$"


def reachable(entry: str, funcs: dict[str, Func]) -> set[str]:
    """Every function a call from entry can run (calls and tail jumps, transitively)."""
    seen: set[str] = set()
    todo = [entry]
    while todo:
        n = todo.pop()
        if n in seen:
            continue
        seen.add(n)
        if n not in funcs:
            raise StackError(f"callee {n} unknown")
        todo.extend(i[1] for i in funcs[n].ins if i[0] in ("call", "tail"))
    return seen


def shared_check(funcs: dict[str, Func], entries: dict[str, str], reentrant=(),
                 scratch_re: str = SCRATCH_RE) -> dict:
    """Routines and scratch data reachable from more than one root (main, isr1, isr2).

    sdcc's pic16 functions are not reentrant unless declared __reentrant (libsdcc's
    routines keep operands and partial results in statics; tools/pil/wmr_mul.h's in a
    scratch block), so any function that an interrupt can run while the code it
    interrupted (main, or the low-priority ISR under the high one) is inside it is a
    fault: each must be reachable from one root only. Also: scratch data (SCRATCH_RE)
    touched from two roots, and program-memory reads in an ISR whose handler does not
    save TBLPTR (the interrupted code may be in the middle of a table read)."""
    reach = {k: reachable(e, funcs) for k, e in entries.items()}
    owners: dict[str, list[str]] = {}
    for k, names in reach.items():
        for n in names:
            owners.setdefault(n, []).append(k)
    shared = {n: ks for n, ks in sorted(owners.items()) if len(ks) > 1 and n not in reentrant
              and n not in entries.values()}
    sym_owners: dict[str, set[str]] = {}
    pat = re.compile(scratch_re)
    for k, names in reach.items():
        for n in names:
            for s in funcs[n].refs:
                if pat.match(s) and s not in funcs:
                    sym_owners.setdefault(s, set()).add(k)
    data = {s: sorted(ks) for s, ks in sorted(sym_owners.items()) if len(ks) > 1}
    tbl = {}
    for k, e in entries.items():
        if k == "main":
            continue
        if not {"TBLPTRL", "TBLPTRH", "TABLAT"} <= funcs[e].pushed:
            users = sorted(n for n in reach[k] if funcs[n].tblrd)
            if users:
                tbl[k] = users
    return {"reach": {k: sorted(v) for k, v in reach.items()}, "shared": shared,
            "shared_data": data, "isr_tblrd": tbl,
            "ok": not shared and not data and not tbl}


def stack_size_from_map(map_path: Path) -> int:
    """Bytes reserved for the software stack in a gplink map: the `ustat_*` data section that
    starts at sdcc's `_stack` symbol (`#pragma stack`; sdcc names the sections of absolute
    `__at` objects `ustat_*` too), or every `ustat_*` section if the map has no `_stack`."""
    text = map_path.read_text(errors="replace")
    m = re.search(r"^\s*_stack\s+0x([0-9a-fA-F]+)\s+data\b", text, re.M)
    at = int(m.group(1), 16) if m else None
    size = 0
    for line in text.splitlines():
        m = re.match(r"\s*(ustat_\S+)\s+udata\s+0x([0-9a-fA-F]+)\s+data\s+0x([0-9a-fA-F]+)", line)
        if m and (at is None or int(m.group(2), 16) == at):
            size += int(m.group(3), 16)
    return size


def analyse(asm_files: list[Path], sdcc: str, device: str, lib_src: Path) -> dict:
    funcs: dict[str, Func] = {}
    roots: dict[str, str] = {}
    for p in asm_files:
        parse_asm(p, funcs, roots)
    with tempfile.TemporaryDirectory() as td:
        resolve(funcs, sdcc, device, lib_src, Path(td))
    if "_main" not in funcs:
        raise StackError("no _main in the given .asm files")
    memo: dict = {}
    result = {"roots": {}}
    total = levels = 0
    for key, entry in [("main", "_main")] + sorted(roots.items()):
        deep, net, lv, path = depth(entry, funcs, memo)
        if net != 0:
            raise StackError(f"{entry}: returns with the stack moved by {net:+d} B")
        lv += 0 if key == "main" else 1        # the interrupt itself takes a return level
        result["roots"][key] = {"bytes": deep, "levels": lv, "path": path}
        total += deep
        levels += lv
    result["need_bytes"] = total
    result["return_levels"] = levels
    result["entries"] = {"main": "_main", **roots}
    result["funcs"] = funcs
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("asm", nargs="+", type=Path, help="the .asm files sdcc wrote for the image")
    ap.add_argument("--map", type=Path, help="gplink .map: the stack reserved (ustat_*)")
    ap.add_argument("--sdcc", default=os.environ.get("SDCC", "sdcc"))
    ap.add_argument("--device", default="18f4431")
    ap.add_argument("--lib-src", type=Path, help="sdcc's share/sdcc/lib/src/pic16 (default: next to --sdcc)")
    ap.add_argument("--check", action="store_true",
                    help="exit 1 if the need exceeds the reserved stack or a routine is shared "
                         "between roots (see --reentrant)")
    ap.add_argument("--reentrant", action="append", default=[], metavar="FUNC",
                    help="asm name of a function declared __reentrant: may be shared (repeatable)")
    ap.add_argument("--list", action="store_true", help="print the callees reachable from each root")
    ap.add_argument("--emit-pragma", type=Path, metavar="HEADER",
                    help="write `#pragma stack ADDR SIZE` for the need, rounded up to --round, "
                         "ending just below --stack-end (one bank: sdcc's small stack model)")
    ap.add_argument("--stack-end", type=lambda v: int(v, 0), default=0x300,
                    help="first address after the stack (default 0x300: the top of bank 2)")
    ap.add_argument("--round", type=int, default=8)
    ap.add_argument("--json", type=Path, help="write {stack_need, stack_reserved, reentrancy_ok}")
    a = ap.parse_args()
    lib_src = a.lib_src or Path(a.sdcc).resolve().parent.parent / "share/sdcc/lib/src/pic16"
    try:
        r = analyse(a.asm, a.sdcc, a.device, lib_src)
    except (StackError, OSError) as e:
        print(f"pic_stack: {e}", file=sys.stderr)
        return 2
    have = stack_size_from_map(a.map) if a.map else None
    if a.emit_pragma:
        size = -(-r["need_bytes"] // a.round) * a.round
        start = a.stack_end - size
        if size > 256 or (start >> 8) != ((a.stack_end - 1) >> 8):
            print(f"pic_stack: check FAILED: stack need {r['need_bytes']} B does not fit one bank "
                  f"below 0x{a.stack_end:X}", file=sys.stderr)
            return 1
        a.emit_pragma.write_text(
            "/* generated by firmware/tools/pic_stack.py --emit-pragma: the worst-case software\n"
            f" * stack of main + both interrupts, {r['need_bytes']} B, rounded up to {a.round} */\n"
            f"#pragma stack 0x{start:X} {size}\n")
        print(f"stack: #pragma stack 0x{start:X} {size} (need {r['need_bytes']} B) -> {a.emit_pragma}")
    for k, v in r["roots"].items():
        print(f"{k:>6}: {v['bytes']:4d} B, {v['levels']:2d} return levels: {' -> '.join(v['path'])}")
    line = f"need {r['need_bytes']} B of software stack (main + interrupts), {r['return_levels']} of 31 return levels"
    if have is not None:
        line += f"; the map reserves {have} B" + (" -- TOO SMALL" if r["need_bytes"] > have else "")
    print(line)
    sh = shared_check(r["funcs"], r["entries"], reentrant=set(a.reentrant))
    if a.list:
        for k, names in sh["reach"].items():
            print(f"{k:>6} reaches {len(names)}: {' '.join(names)}")
    problems = [f"{n} reachable from {' and '.join(ks)}" for n, ks in sh["shared"].items()]
    problems += [f"scratch {s} used from {' and '.join(ks)}" for s, ks in sh["shared_data"].items()]
    problems += [f"{k} reads program memory ({', '.join(u)}) without saving TBLPTR/TABLAT"
                 for k, u in sh["isr_tblrd"].items()]
    if problems:
        print("reentrancy: NOT OK: " + "; ".join(problems))
    else:
        print("reentrancy: ok: no routine or scratch block is reachable from two of "
              + ", ".join(sh["reach"]))
    if a.json:
        a.json.write_text(json.dumps({"stack_need": r["need_bytes"], "stack_reserved": have,
                                      "return_levels": r["return_levels"],
                                      "reentrancy_ok": not problems}) + "\n")
    if a.check:
        why = []
        if have is not None and r["need_bytes"] > have:
            why.append(f"stack need {r['need_bytes']} B > {have} B reserved")
        if r["return_levels"] > 31:
            why.append(f"{r['return_levels']} return levels > 31")
        if problems:
            why.append("non-reentrant routines shared with an interrupt: " + "; ".join(problems))
        if why:
            print("pic_stack: check FAILED: " + "; ".join(why), file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
