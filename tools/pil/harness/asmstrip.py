"""Dead-section removal for one sdcc pic16 .asm file (gplink keeps every section it is given).

sdcc puts each function in its own ``code`` section, but gplink 1.4 links all of them
(its -O2, which would drop unused sections, aborts on sdcc objects). The generated
wmr_control.c is about 32 KB of PIC18 code for all five laws, more than one PIL image can
hold next to its vector table, so each per-function image links a copy of the law's
assembly with only the sections reachable from that function. The code of every kept
section is byte for byte what sdcc emitted; nothing else changes.
"""

from __future__ import annotations

import re

_SECTION = re.compile(r"^(\S*)\s+(code|udata|udata_acs|udata_ovr|udata_shr|idata|idata_acs|"
                      r"code_pack)\b")
_LABEL = re.compile(r"^(_\w+):")
_SYM = re.compile(r"\b(_\w+)")
_GLOBAL = re.compile(r"^\s*global\s+(_\w+)")
_RES = re.compile(r"^(_\w+)\s+res\b")


def strip(asm: str, roots: list[str]) -> str:
    """Keep the non-code parts (but the static blocks of the laws in assembly that no kept
    code uses) and the code sections reachable from `roots` (C names)."""
    lines = asm.splitlines()
    # split: [(kind, start, end)], kind 'code' for code sections, else 'other'
    starts = []
    for i, ln in enumerate(lines):
        m = _SECTION.match(ln)
        if m and not ln.startswith(";"):
            starts.append((i, m.group(2)))
    if not starts:
        return asm
    head_end = starts[0][0]
    sections = []
    for j, (i, kind) in enumerate(starts):
        end = starts[j + 1][0] if j + 1 < len(starts) else len(lines)
        sections.append((kind, i, end))
    # the trailing "end" directive and statistics live in the last section's range
    defines: dict[str, int] = {}
    for k, (kind, a, b) in enumerate(sections):
        for ln in lines[a:b]:
            m = _LABEL.match(ln)
            if m:
                defines[m.group(1)] = k
    refs = []
    for kind, a, b in sections:
        s = set()
        for ln in lines[a + 1:b]:
            code = ln.split(";", 1)[0]
            s.update(_SYM.findall(code))
        refs.append(s)
    # the static block of a law rendered in assembly (wmr_asm16.h: `wmr__v_<law>`, a udata
    # section of its own) is kept only if the code kept uses it, like a code section
    blocks: dict[int, set[str]] = {}
    for k, (kind, a, b) in enumerate(sections):
        if kind == "udata":
            syms = {m.group(1) for ln in lines[a + 1:b] if (m := _RES.match(ln))}
            if syms and all(x.startswith("_wmr__v_") for x in syms):
                blocks[k] = syms
                for x in syms:
                    defines[x] = k
    keep = {k for k, (kind, _, _) in enumerate(sections) if kind != "code" and k not in blocks}
    todo = ["_" + r for r in roots]
    seen = set()
    for k in list(keep):
        todo += list(refs[k])
    while todo:
        sym = todo.pop()
        if sym in seen:
            continue
        seen.add(sym)
        k = defines.get(sym)
        if k is not None and k not in keep:
            keep.add(k)
            todo += list(refs[k])
    kept_syms = {s for s, k in defines.items() if k in keep}
    out = []
    for ln in lines[:head_end]:
        m = _GLOBAL.match(ln)
        if m and m.group(1) in defines and m.group(1) not in kept_syms:
            continue
        out.append(ln)
    for k, (kind, a, b) in enumerate(sections):
        if k in keep:
            out += lines[a:b]
    if not any(ln.strip() == "end" for ln in out[-20:]):
        out.append("\tend")
    return "\n".join(out) + "\n"


def code_bytes(asm: str) -> dict[str, int]:
    """Not exact sizes; use gpvo on the object for those."""
    raise NotImplementedError
