"""The PIC18 assembly backend: all-int16 laws as sdcc pic16 `__naked` functions (the laws
with int32 values: asm32.py, called from asm16()).

Rendered into a file of its own (templates/wmr_asm16.h.jinja -> wmr_asm16.h), which
wmr_control.c includes on sdcc's pic16 port only; the C of every law stays in
wmr_control.c, so the C that cppcheck's MISRA addon checks holds no assembly.
"""

from __future__ import annotations

from dataclasses import replace

from .asm32 import arg_order, asm32, give_back_stack, point
from .ir import Op, Program, Term, fits as _fits, pos_first as _pos_first

# ---- PIC18 assembly rendering of all-int16 laws ----------------------------------------
# A law whose every IR op is an int16 load/clamp, int16 sum, int16 min/max with a literal,
# int16 constant product (16 <= shift <= 23) or int16 store (the current loop) is also
# rendered as PIC18 assembly for sdcc's pic16 port: a __naked function that keeps every
# value in one static block of its own (one bank, BANKSEL once) instead of sdcc's
# pseudo-registers, which sdcc saves and restores on every call, and reaches its array
# arguments through FSR0 + W. Same integers as the C (two's complement arithmetic mod 2^16;
# every value is proven to fit int16); PIC == gcc bit for bit is checked by `make pil`.

class _Asm:
    def __init__(self, p: Program):
        self.p = p
        self.sym = f"_wmr__v_{p.name}"
        self.slots: dict[str, int] = {}
        self.lines: list[str] = []
        self.nlabel = 0
        self.fsr0 = None
        self.args = {a.name: k for k, a in enumerate(list(p.inputs) + list(p.outputs))}
        self.sp = 0                         # bytes FSR1 walked up (asm32.point)
        self.later: list[int] = []          # argument positions of the accesses to come
        self.last: dict[str, int] = {}
        self.pos = 0
        self.tail: list[str] = []           # out-of-line code, after the RETURN
        self.since = 0                      # words emitted since the first of it

    def slot(self, name: str) -> int:
        if name not in self.slots:
            self.slots[name] = 2 * len(set(self.slots.values()))
        return self.slots[name]

    def at(self, name: str, byte: int = 0) -> str:
        return f"{self.sym}+{self.slot(name) + byte}"

    def i(self, text: str) -> None:
        self.lines.append("\t" + text)
        if self.tail:
            # a conditional branch reaches +-127 words: put the pending out-of-line code
            # (behind a BRA) before its first branch gets too far from it
            self.since += 2 if text.startswith("MOVFF") else 1
            tail_words = sum(0 if line.endswith(":") else 2 if "MOVFF" in line else 1
                             for line in self.tail)
            if self.since + tail_words > 110:   # a branch to the last block: < 127 words
                self.flush()

    def flush(self) -> None:
        if not self.tail:
            return
        over = self.label()
        tail, self.tail = self.tail, []
        self.lines.append(f"\tBRA\t{over}")
        self.lines += tail
        self.lines.append(f"{over}:")

    def label(self) -> str:
        self.nlabel += 1
        return f"wmr__{self.p.name}_L{self.nlabel}"

    def point(self, arg: str, offset: int) -> None:
        """FSR0 = address of byte `offset` of the array argument (asm32.point)."""
        point(self, arg, offset)

    def read(self, arg: str, index: int, name: str) -> None:
        """name = arg[index]; leaves the high byte in W."""
        self.point(arg, 2 * index)
        self.i(f"MOVFF\t0xFEE, {self.at(name)}")        # POSTINC0
        self.i("MOVF\t0xFEE, 0, 0")                      # W = POSTINC0
        self.i(f"MOVWF\t{self.at(name, 1)}, 1")
        self.fsr0 = (arg, 2 * index + 2)

    def write(self, arg: str, index: int, name: str) -> None:
        self.point(arg, 2 * index)
        self.i(f"MOVFF\t{self.at(name)}, 0xFEE")        # -> POSTINC0
        self.i(f"MOVFF\t{self.at(name, 1)}, 0xFEE")
        self.fsr0 = (arg, 2 * index + 2)

    def movlw(self, v: int) -> None:
        self.i(f"MOVLW\t0x{v & 0xFF:02X}")

    def clamp(self, name: str, lo: int | None, hi: int | None, w_hi: bool = False) -> None:
        """Signed clamp of a value to literals (None: that side is not clamped). Fast path:
        when the high byte alone shows lo < v < hi (two ADDLW on it), nothing else runs;
        otherwise (out of line, after the RETURN, `_clamp_slow`) the flags and W of that
        check pick the side, and only that side's bound is compared (saturation first).
        Windows too narrow for the fast check get the inline full compare (the 16-bit value
        with the sign bits flipped, high byte in slot '_hb', against each literal)."""
        if lo is None and hi is None:
            return
        v0, v1, hb = self.at(name), self.at(name, 1), self.at("_hb")
        done, slow = self.label(), self.label()
        lo_h = (lo >> 8) if lo is not None else -129
        hi_h = (hi >> 8) if hi is not None else 128
        n = hi_h - lo_h - 1          # high bytes lo_h < h < hi_h: lo < v < hi
        full = [f"\tMOVF\t{v1}, 0, 1", "\tXORLW\t0x80", f"\tMOVWF\t{hb}, 1"]
        if lo is not None:
            ok = self.label()
            full += [f"\tMOVLW\t0x{lo & 0xFF:02X}", f"\tSUBWF\t{v0}, 0, 1",   # C = no borrow
                     f"\tMOVLW\t0x{((lo >> 8) & 0xFF) ^ 0x80:02X}",
                     f"\tSUBWFB\t{hb}, 0, 1",                                 # C = v >= lo
                     f"\tBC\t{ok}",
                     f"\tMOVLW\t0x{lo & 0xFF:02X}", f"\tMOVWF\t{v0}, 1",
                     f"\tMOVLW\t0x{(lo >> 8) & 0xFF:02X}", f"\tMOVWF\t{v1}, 1",
                     f"\tBRA\t{done}", f"{ok}:"]
        if hi is not None:
            full += [f"\tMOVF\t{v0}, 0, 1", f"\tSUBLW\t0x{hi & 0xFF:02X}",  # C = no borrow
                     f"\tMOVLW\t0x{((hi >> 8) & 0xFF) ^ 0x80:02X}",
                     f"\tSUBFWB\t{hb}, 0, 1",                                 # C = hi >= v
                     f"\tBC\t{done}",
                     f"\tMOVLW\t0x{hi & 0xFF:02X}", f"\tMOVWF\t{v0}, 1",
                     f"\tMOVLW\t0x{(hi >> 8) & 0xFF:02X}", f"\tMOVWF\t{v1}, 1"]
        if 1 <= n <= 255:
            if not w_hi:                                   # (w_hi: W holds it already)
                self.i(f"MOVF\t{v1}, 0, 1")
            self.i(f"ADDLW\t0x{-(lo_h + 1) & 0xFF:02X}")     # W = h - lo_h - 1 (mod 256)
            self.i(f"ADDLW\t0x{-n & 0xFF:02X}")             # C = 1 iff W >= n: not fast
            self.i(f"BC\t{slow}")
            if not self.tail:
                self.since = 0
            self.tail += [f"{slow}:"] + self._clamp_slow(v0, v1, lo, hi, lo_h, hi_h, done)
        else:
            self.lines += full
        self.lines.append(f"{done}:")

    @staticmethod
    def _set16(v0: str, v1: str, val: int) -> list[str]:
        """v = the literal val (CLRF/SETF for 0x00/0xFF bytes, one MOVLW for equal bytes)."""
        out: list[str] = []
        w = None
        for reg, b in ((v0, val & 0xFF), (v1, (val >> 8) & 0xFF)):
            if b == 0:
                out.append(f"\tCLRF\t{reg}, 1")
            elif b == 0xFF:
                out.append(f"\tSETF\t{reg}, 1")
            else:
                if w != b:
                    out.append(f"\tMOVLW\t0x{b:02X}")
                    w = b
                out.append(f"\tMOVWF\t{reg}, 1")
        return out

    def _clamp_slow(self, v0: str, v1: str, lo: int | None, hi: int | None,
                    lo_h: int, hi_h: int, done: str) -> list[str]:
        """Out-of-line part of a clamp, entered with the fast check's W = h - hi_h (mod 256)
        and Z = (h == hi_h), h the high byte, h <= lo_h or h >= hi_h. One side only: with
        both bounds, ADDLW 128 + hi_h sets C iff h is on the low side (W = h ^ 0x80 then);
        on a side, h beyond the bound's high byte saturates (fall-through), h equal to it
        compares the low bytes alone (unsigned) and writes the bound's low byte if needed."""
        def sat(b: int) -> list[str]:
            return self._set16(v0, v1, b) + [f"\tBRA\t{done}"]

        def hi_edge() -> list[str]:          # h == hi_h: v0 = min(v0, hi0) (unsigned)
            return [f"\tMOVLW\t0x{hi & 0xFF:02X}", f"\tCPFSLT\t{v0}, 1",
                    f"\tMOVWF\t{v0}, 1", f"\tBRA\t{done}"]

        def lo_edge() -> list[str]:          # h == lo_h: v0 = max(v0, lo0) (unsigned)
            return [f"\tMOVLW\t0x{lo & 0xFF:02X}", f"\tCPFSGT\t{v0}, 1",
                    f"\tMOVWF\t{v0}, 1", f"\tBRA\t{done}"]

        if lo is None:                       # h >= hi_h; W = h - hi_h, Z = h == hi_h
            e = self.label()
            return [f"\tBZ\t{e}"] + sat(hi) + [f"{e}:"] + hi_edge()
        if hi is None:                       # h <= lo_h; W = h ^ 0x80
            e = self.label()
            return ([f"\tXORLW\t0x{(lo_h + 128) & 0xFF:02X}", f"\tBZ\t{e}"] + sat(lo)
                    + [f"{e}:"] + lo_edge())
        low, he, le = self.label(), self.label(), self.label()
        return ([f"\tADDLW\t0x{(128 + hi_h) & 0xFF:02X}",      # C = low side, W = h ^ 0x80
                 f"\tBC\t{low}",
                 f"\tXORLW\t0x{(hi_h + 128) & 0xFF:02X}", f"\tBZ\t{he}"] + sat(hi)
                + [f"{he}:"] + hi_edge()
                + [f"{low}:", f"\tXORLW\t0x{(lo_h + 128) & 0xFF:02X}", f"\tBZ\t{le}"]
                + sat(lo) + [f"{le}:"] + lo_edge())

    def term_into(self, t: Term, dst: str) -> None:
        """dst = the term's value (without its sign)."""
        if t.val is None:
            self.movlw(t.lit)
            self.i(f"MOVWF\t{self.at(dst)}, 1")
            self.movlw(t.lit >> 8)
            self.i(f"MOVWF\t{self.at(dst, 1)}, 1")
            return
        x = t.val.name
        if self.slot(x) != self.slot(dst):
            self.i(f"MOVFF\t{self.at(x)}, {self.at(dst)}")
            self.i(f"MOVFF\t{self.at(x, 1)}, {self.at(dst, 1)}")
        if t.shift > 0:                           # + 2^(s-1), then s arithmetic shifts
            r = 1 << (t.shift - 1)
            if r == 1:                                # + 1: increment, carry into byte 1
                self.i(f"INFSNZ\t{self.at(dst)}, 1, 1")
                self.i(f"INCF\t{self.at(dst, 1)}, 1, 1")
            else:
                self.movlw(r)
                self.i(f"ADDWF\t{self.at(dst)}, 1, 1")
                self.movlw(r >> 8)
                self.i(f"ADDWFC\t{self.at(dst, 1)}, 1, 1")
            for _ in range(t.shift):
                self.i(f"RLCF\t{self.at(dst, 1)}, 0, 1")
                self.i(f"RRCF\t{self.at(dst, 1)}, 1, 1")
                self.i(f"RRCF\t{self.at(dst)}, 1, 1")
        for _ in range(-t.shift):
            self.i("BCF\t0xFD8, 0, 0")             # C = 0
            self.i(f"RLCF\t{self.at(dst)}, 1, 1")
            self.i(f"RLCF\t{self.at(dst, 1)}, 1, 1")

    def add_to(self, dst: str, src_byte, neg: bool) -> None:
        """dst +/-= src (src_byte(b) gives the W-loading instruction of byte b)."""
        src_byte(0)
        self.i(f"{'SUBWF' if neg else 'ADDWF'}\t{self.at(dst)}, 1, 1")
        src_byte(1)
        self.i(f"{'SUBWFB' if neg else 'ADDWFC'}\t{self.at(dst, 1)}, 1, 1")

    def add(self, op: Op) -> None:
        d = op.dst.name
        terms = _pos_first(op.terms, 16)
        first, rest = terms[0], terms[1:]
        if first.neg:
            self.i(f"CLRF\t{self.at(d)}, 1")
            self.i(f"CLRF\t{self.at(d, 1)}, 1")
            rest = terms
        else:
            self.term_into(first, d)
        for t in rest:
            if t.val is None:
                self.add_to(d, lambda b, v=t.lit: self.movlw(v >> (8 * b)), t.neg)
                continue
            src = t.val.name
            if t.shift != 0:
                tmp = "_t"
                if self.last.get(src) == self.pos and sum(
                        u.val is not None and u.val.name == src for u in terms) == 1:
                    tmp = src                     # src dies here: shift it in place
                self.term_into(Term(t.val, shift=t.shift), tmp)
                src = tmp
            self.add_to(d, lambda b, s=src: self.i(f"MOVF\t{self.at(s, b)}, 0, 1"), t.neg)

    def mul16k(self, op: Op) -> None:
        """d = round(x k / 2^s), 9 <= s <= 23: as WMR_MUL16K_RSHR of tools/pil/wmr_mul.h,
        with p1 in slot '_p' and p2:p3 in d's own bytes (s < 16: shifted left into them)."""
        x0, x1 = self.at(op.a.name), self.at(op.a.name, 1)
        p1, p2, p3 = self.at("_p"), self.at(op.dst.name), self.at(op.dst.name, 1)
        k, s = op.blit, op.shift
        kl, kh = f"0x{k & 0xFF:02X}", f"0x{k >> 8:02X}"
        self.i(f"MOVF\t{x0}, 0, 1")
        self.i(f"MULLW\t{kl}")
        self.i(f"MOVFF\t0xFF4, {p1}")
        self.i(f"MOVF\t{x1}, 0, 1")
        self.i(f"MULLW\t{kh}")
        self.i(f"MOVFF\t0xFF3, {p2}")
        self.i(f"MOVFF\t0xFF4, {p3}")
        for xb, kb in ((x0, kh), (x1, kl)):
            self.i(f"MOVF\t{xb}, 0, 1")
            self.i(f"MULLW\t{kb}")
            self.i("MOVF\t0xFF3, 0, 0")
            self.i(f"ADDWF\t{p1}, 1, 1")
            self.i("MOVF\t0xFF4, 0, 0")
            self.i(f"ADDWFC\t{p2}, 1, 1")
            self.i("CLRF\t0xFE8, 0")
            self.i(f"ADDWFC\t{p3}, 1, 1")
        self.i(f"MOVLW\t{kl}")
        self.i(f"BTFSC\t{x1}, 7, 1")
        self.i(f"SUBWF\t{p2}, 1, 1")
        self.i(f"MOVLW\t{kh}")
        self.i(f"BTFSC\t{x1}, 7, 1")
        self.i(f"SUBWFB\t{p3}, 1, 1")
        if s <= 16:                     # + 2^(s-1) at byte 1, then 16 - s shifts left
            self.i(f"MOVLW\t0x{1 << (s - 9):02X}")
            self.i(f"ADDWF\t{p1}, 1, 1")
            self.i("CLRF\t0xFE8, 0")
            self.i(f"ADDWFC\t{p2}, 1, 1")
            self.i(f"ADDWFC\t{p3}, 1, 1")
            for _ in range(16 - s):
                self.i(f"RLCF\t{p1}, 1, 1")
                self.i(f"RLCF\t{p2}, 1, 1")
                self.i(f"RLCF\t{p3}, 1, 1")
        else:
            self.i(f"MOVLW\t0x{1 << (s - 17):02X}")
            self.i(f"ADDWF\t{p2}, 1, 1")
            self.i("CLRF\t0xFE8, 0")
            self.i(f"ADDWFC\t{p3}, 1, 1")
            for _ in range(s - 16):
                self.i(f"RLCF\t{p3}, 0, 1")
                self.i(f"RRCF\t{p3}, 1, 1")
                self.i(f"RRCF\t{p2}, 1, 1")

    def op(self, op: Op) -> None:
        k = op.kind
        self.lines.append(f"; {op.dst.name if op.dst else op.arg + '[' + str(op.index) + ']'}"
                          f" ({k}): {op.note}")
        if k == "load":
            d = op.dst.name
            self.read(op.arg, op.index, d)
            self.clamp(d, op.lo if op.lo > -32768 else None, op.hi if op.hi < 32767 else None,
                       w_hi=True)
        elif k == "add":
            self.add(op)
        elif k in ("min", "max"):
            a, b = op.terms
            if a.val is None:
                a, b = b, a
            self.term_into(a, op.dst.name)
            lit = b.lit
            self.clamp(op.dst.name, lit if k == "max" else None, lit if k == "min" else None)
        elif k == "mul16":
            self.mul16k(op)
        elif k == "store":
            t = op.terms[0]
            src = t.val.name
            if not _fits(t, op.lo, op.hi):
                self.term_into(t, "_t")
                src = "_t"
                self.clamp(src, op.lo, op.hi)
            self.write(op.arg, op.index, src)


def _asm_order(ops: list[Op], pos: dict) -> list[Op]:
    """Loads first, by argument position and element (FSR0 then walks each array, FSR1
    each argument list), the rest in program order (every op is pure; loads stay before
    the stores)."""
    loads = sorted((op for op in ops if op.kind == "load"), key=lambda op: (pos[op.arg], op.index))
    return loads + [op for op in ops if op.kind != "load"]


def _asm_ops(a: "_Asm", ops: list[Op]) -> None:
    """Render ops, with a value taking the slot of an operand that dies there (no copy)
    and a max/min pair with literals on one value fused into one clamp."""
    last: dict[str, int] = {}
    for i, op in enumerate(ops):
        for n in _operands_of(op):
            last[n] = i
    a.last = last
    skip = set()
    for i, op in enumerate(ops):
        if i in skip:
            continue
        a.pos = i
        first = None
        if op.kind in ("add", "min", "max") and op.terms:
            t0 = _pos_first(op.terms, 16)[0] if op.kind == "add" else next(
                t for t in op.terms if t.val is not None)
            if (t0.val is not None and not t0.neg and last.get(t0.val.name) == i
                    and sum(t.val is not None and t.val.name == t0.val.name
                            for t in op.terms) == 1):
                first = t0.val.name
        if first is None and op.kind == "add":
            # a plain term that dies here takes the sum in its slot (the sum is mod 2^16,
            # so the order of the terms does not matter)
            dying = [t for t in op.terms if t.val is not None and not t.neg and t.shift == 0
                     and last.get(t.val.name) == i
                     and sum(u.val is not None and u.val.name == t.val.name
                             for u in op.terms) == 1]
            if dying:
                t0 = dying[0]
                op = replace(op, terms=(t0,) + tuple(t for t in op.terms if t is not t0))
                first = t0.val.name
        if op.kind in ("min", "max") and i + 1 < len(ops):
            nxt = ops[i + 1]
            other = "min" if op.kind == "max" else "max"
            if (nxt.kind == other and last.get(op.dst.name) == i + 1
                    and any(t.val is not None and t.val.name == op.dst.name and t.shift == 0
                            for t in nxt.terms)):
                lit_a = next(t.lit for t in op.terms if t.val is None)
                lit_b = next(t.lit for t in nxt.terms if t.val is None)
                lo, hi = (lit_a, lit_b) if op.kind == "max" else (lit_b, lit_a)
                src = next(t for t in op.terms if t.val is not None)
                d = nxt.dst.name
                a.lines.append(f"; {d} (max/min): {nxt.note}")
                if first is not None:
                    a.slots[d] = a.slot(first)
                a.term_into(src, d)
                a.clamp(d, lo, hi)
                skip.add(i + 1)
                continue
        if first is not None and op.dst is not None:
            a.slots[op.dst.name] = a.slot(first)
        a.op(op)


def _operands_of(op: Op) -> list[str]:
    return ([t.val.name for t in op.terms if t.val is not None]
            + [v.name for v in (op.a, op.b) if v is not None])


def _asm16_ok(p: Program) -> bool:
    args = list(p.inputs) + list(p.outputs)
    if not args or any(a.bits != 16 for a in args) or len(args) > 60:
        return False

    def plain16(t: Term, lit_ok: bool = True, shift_ok: bool = False) -> bool:
        if t.val is None:
            return lit_ok and -32768 <= t.lit <= 32767
        if t.val.bits != 16:
            return False
        if t.shift > 0:     # the rounding add x + 2^(s-1) must not wrap
            return shift_ok and t.shift <= 14 and t.val.ihi + (1 << (t.shift - 1)) <= 32767
        return t.shift == 0 or (shift_ok and t.shift >= -3)

    for op in p.ops:
        k = op.kind
        if op.dst is not None and op.dst.bits != 16:
            return False
        if k == "load":
            continue
        if k == "add" and all(plain16(t, shift_ok=True) for t in op.terms):
            continue
        if k in ("min", "max") and sum(t.val is None for t in op.terms) == 1 and all(
                plain16(t) and not t.neg for t in op.terms):
            continue
        if (k == "mul16" and op.b is None and 0 < op.blit <= 32767 and 9 <= op.shift <= 23
                and op.a.bits == 16):
            continue
        if (k == "store" and op.ctype == "int16_t" and op.terms[0].val is not None
                and plain16(op.terms[0]) and not op.terms[0].neg):
            continue
        return False
    return True


def asm16(p: Program) -> dict | None:
    """{'symbol', 'bytes', 'lines'} of the PIC18 rendering of p: the int16 subset here,
    the laws with int32 values by asm32.py; None if neither renders it."""
    if not _asm16_ok(p):
        return asm32(p)
    a = _Asm(p)
    a.slot("_hb"), a.slot("_t"), a.slot("_p"), a.slot("_bsr")
    a.i(f"MOVFF\t0xFE0, {a.at('_bsr')}")          # save BSR
    a.i(f"BANKSEL\t{a.sym}")
    ops = _asm_order(p.ops, a.args)
    a.later = arg_order(ops, a.args)
    _asm_ops(a, ops)
    give_back_stack(a)
    a.i(f"MOVFF\t{a.at('_bsr')}, 0xFE0")          # restore BSR
    a.lines.append("\tRETURN")
    a.lines += a.tail
    nbytes = 2 * len(set(a.slots.values()))
    if nbytes > 160:
        return None
    at = _asm16_at(p)
    assert 2 * len(set(at["slots"].values())) <= nbytes     # the function's block holds it
    return {"symbol": a.sym[1:], "bytes": nbytes, "lines": a.lines,
            "at": {k: v for k, v in at.items() if k != "slots"}}


class _AsmAt(_Asm):
    """The same rendering with the arguments at fixed addresses (_asm16_at): each access is
    a MOVFF to or from `<ARG macro>+byte`, so no FSR is used and nothing is on the stack."""

    def __init__(self, p: Program, names: dict[str, str]):
        super().__init__(p)
        self.names = names

    def label(self) -> str:
        self.nlabel += 1
        return f"wmr__{self.p.name}_A{self.nlabel}"

    def addr(self, arg: str, byte: int) -> str:
        return f'" {self.names[arg]} "+{byte}'

    def read(self, arg: str, index: int, name: str) -> None:
        """name = arg[index]; leaves the high byte in W."""
        self.i(f"MOVFF\t{self.addr(arg, 2 * index)}, {self.at(name)}")
        self.i(f"MOVFF\t{self.addr(arg, 2 * index + 1)}, {self.at(name, 1)}")
        self.i(f"MOVF\t{self.at(name, 1)}, 0, 1")

    def write(self, arg: str, index: int, name: str) -> None:
        self.i(f"MOVFF\t{self.at(name)}, {self.addr(arg, 2 * index)}")
        self.i(f"MOVFF\t{self.at(name, 1)}, {self.addr(arg, 2 * index + 1)}")


def _asm16_at(p: Program) -> dict:
    """The int16 rendering of p (asm16; its 'at' entry) as straight-line code for a caller that has the
    arguments at fixed addresses: {'macro', 'args': [(arg, macro)], 'lines'}, `lines` the
    pieces of one C string for an sdcc __asm__ (the caller #defines each argument's macro as
    a string of its gpasm address before expanding `macro`). The same ops in the same order
    and the same static block as the function (so the same integers; not to be run where it
    can interrupt the function or itself); no CALL, no FSR, no stack: it changes W, STATUS,
    PROD and BSR (left at the block's bank), and ends at its last line."""
    base = f"WMR_{p.name}".upper()
    args = [(a.name, f"{base}_AT_{a.name.upper()}") for a in list(p.inputs) + list(p.outputs)]
    a = _AsmAt(p, dict(args))
    a.slot("_hb"), a.slot("_t"), a.slot("_p"), a.slot("_bsr")   # the function's layout
    a.i(f"BANKSEL\t{a.sym}")
    _asm_ops(a, _asm_order(p.ops, a.args))
    end = f"wmr__{p.name}_A0"
    if a.tail:
        a.lines.append(f"\tBRA\t{end}")
        a.lines += a.tail
    a.lines.append(f"{end}:")
    out = []
    for line in a.lines:
        if line.startswith(";"):
            continue
        out.append('"' + line.replace("\t", "\\t") + '\\n"')
    return {"macro": f"{base}_AT_ASM", "args": args, "lines": out, "slots": a.slots}
