"""The PIC18 assembly backend for laws with int32 values (odometry, the motion laws).

The same frame as asm16.py (an sdcc pic16 `__naked` function, every value in one static
block of its own, one bank, array arguments through FSR0 from the stack), for every IR op:
int16/int32 loads and stores with their clamps, sums of aligned terms, the 16x16 and 32x16
products on the 8x8 MULWF/MULLW (operand bytes from the proven ranges, so a value that
fits 3 bytes multiplies as 3), rounding shifts (x + 2^(s-1), then arithmetic shift: whole
bytes by moving them, the rest by at most 4 bit steps either way), int16 saturation, and
the table sin/cos (the C's wmr_sin_core step for step, on the same table, read with TBLRD).

Every op computes its exact integer, as model.py does: sums and products mod 2^(8 n) with
n bytes that hold the proven range of the result, shifts on a register wide enough for
x + 2^(s-1) (the C's precondition, re-derived here from the ranges); so the integers are
the C's bit for bit, which `make pil` checks on gpsim against gcc.
"""

from __future__ import annotations

from . import sincos
from .ir import Op, Program, Term, fits, pos_first

STATUS, WREG, PRODL, PRODH = "0xFD8", "0xFE8", "0xFF3", "0xFF4"
TBLPTRL, TBLPTRH, TBLPTRU, TABLAT = "0xFF6", "0xFF7", "0xFF8", "0xFF5"
BLOCK_LIMIT = 256           # one bank
REG = 11                    # bytes of each scratch register


def nbytes(lo: int, hi: int) -> int:
    """Fewest bytes whose two's complement holds every integer in [lo, hi]."""
    n = 1
    while not (-(1 << (8 * n - 1)) <= lo and hi < (1 << (8 * n - 1))):
        n += 1
    return n


def point(a, arg: str, offset: int) -> None:
    """FSR0 = address of byte `offset` of the array argument `arg` (for one load or store;
    `a.later` holds the argument positions of the accesses still to come). The address
    of argument k is on the stack at FSR1 + 1 + 2k on entry. When no later access needs an
    argument at or before k, FSR1 walks up to it (PREINC1 into FSR0: 4 cycles, no W
    set-up; `a.sp` bytes walked, given back before the RETURN by one SUBWF on FSR1L, the
    stack being inside one bank as in sdcc's small stack model). An interrupt taken
    meanwhile pushes at FSR1 and below: only over addresses already read. Otherwise the
    address is read in place (PLUSW1). Within a run of accesses to one argument FSR0 only
    moves (POSTINC0 walks it)."""
    k = a.args[arg]
    if a.fsr0 is not None and a.fsr0[0] == arg:     # the same run: move FSR0
        d = offset - a.fsr0[1]
        if 0 < d < 4:
            for _ in range(d):
                a.i("MOVF\t0xFEE, 0, 0")        # skip a byte: POSTINC0
        elif d:
            a.movlw(d)
            a.i("ADDWF\t0xFE9, 1, 0")
            a.movlw(d >> 8)
            a.i("ADDWFC\t0xFEA, 1, 0")
        a.fsr0 = (arg, offset)
        return
    later = a.later[1:]
    a.later = later
    at = 1 + 2 * k                                 # the address's low byte, from entry
    if all(j > k for j in later) and at > a.sp:
        skip = at - 1 - a.sp
        if skip <= 2:
            for _ in range(skip):
                a.i("MOVF\t0xFE4, 0, 0")         # PREINC1: skip a byte
        else:
            a.movlw(skip)
            a.i("ADDWF\t0xFE1, 1, 0")            # FSR1L += skip
        a.i("MOVFF\t0xFE4, 0xFE9")               # PREINC1 -> FSR0L
        a.i("MOVFF\t0xFE4, 0xFEA")               # PREINC1 -> FSR0H
        a.sp = at + 1
    else:
        a.movlw(at - a.sp)
        a.i("MOVFF\t0xFE3, 0xFE9")               # PLUSW1 -> FSR0L
        a.movlw(at + 1 - a.sp)
        a.i("MOVFF\t0xFE3, 0xFEA")               # PLUSW1 -> FSR0H
    if offset:
        a.movlw(offset)
        a.i("ADDWF\t0xFE9, 1, 0")
        a.i("MOVLW\t0x00")
        a.i("ADDWFC\t0xFEA, 1, 0")
    a.fsr0 = (arg, offset)


def give_back_stack(a) -> None:
    """FSR1 back where the caller left it (before the RETURN)."""
    if a.sp:
        a.movlw(a.sp)
        a.i("SUBWF\t0xFE1, 1, 0")                # FSR1L -= sp


def arg_order(ops: list[Op], args: dict) -> list[int]:
    """The argument positions of the runs of loads and stores on one argument, in
    rendering order (within a run FSR0 moves; the stack is read once per run)."""
    out: list[int] = []
    for op in ops:
        if op.kind in ("load", "store") and (not out or out[-1] != args[op.arg]):
            out.append(args[op.arg])
    return out


class _Asm32:
    def __init__(self, p: Program):
        self.p = p
        self.sym = f"_wmr__v_{p.name}"
        self.lines: list[str] = []
        self.nlabel = 0
        self.fsr0 = None
        self.args = {a.name: k for k, a in enumerate(list(p.inputs) + list(p.outputs))}
        self.sp = 0                                  # bytes FSR1 walked up (point)
        self.later: list[int] = []
        self.size = 0
        self.free: list[tuple[int, int]] = []        # (offset, bytes) of dead values
        self.where: dict[str, int] = {}
        self.bsr = self._alloc_fixed(1)
        self.hb = self._alloc_fixed(1)
        self.R = self._alloc_fixed(REG)              # product / shift register
        self.T = self._alloc_fixed(REG)              # term register
        self.S = self._alloc_fixed(4)                # sin: the angle, then the result
        self.sin_label = None
        self.sin_neg = self._alloc_fixed(1)
        self.sin_f = self._alloc_fixed(2)
        self.sin_range = (0, 0)                      # union of the angles' ranges
        self.shared: dict = {}                       # (value, shift) used by several ops
        self.dying: set = set()                      # values whose last use is this op
        self.cache: dict = {}                        # -> (slot name, bytes) once computed

    # ---- storage ---------------------------------------------------------------------
    def _alloc_fixed(self, n: int) -> int:
        off = self.size
        self.size += n
        return off

    def alloc(self, name: str, n: int) -> None:
        for k, (off, m) in enumerate(self.free):
            if m >= n:
                self.free[k] = (off + n, m - n)
                self.where[name] = off
                return
        self.where[name] = self._alloc_fixed(n)

    def release(self, name: str, n: int) -> None:
        self.free.append((self.where[name], n))

    def a(self, off: int) -> str:
        return f"{self.sym}+{off}"

    def v(self, name: str, byte: int = 0) -> str:
        return self.a(self.where[name] + byte)

    def i(self, text: str) -> None:
        self.lines.append("\t" + text)

    def label(self) -> str:
        self.nlabel += 1
        return f"wmr__{self.p.name}_M{self.nlabel}"

    def movlw(self, v: int) -> None:
        self.i(f"MOVLW\t0x{v & 0xFF:02X}")

    # ---- arguments -------------------------------------------------------------------
    def point(self, arg: str, offset: int) -> None:
        point(self, arg, offset)

    # ---- byte helpers ------------------------------------------------------------------
    def sign_w(self, top: str) -> None:
        """W = 0x00 or 0xFF, the sign of the byte at `top` (flags, C included, kept)."""
        self.i("MOVLW\t0x00")
        self.i(f"BTFSC\t{top}, 7, 1")
        self.i("MOVLW\t0xFF")

    def copy_ext(self, src: list[str], dst: list[str]) -> None:
        """dst = src sign-extended (len(dst) >= len(src)), or its low bytes."""
        for k, d in enumerate(dst):
            if k < len(src):
                if src[k] != d:
                    self.i(f"MOVFF\t{src[k]}, {d}")
        if len(dst) > len(src):
            self.sign_w(src[-1])
            for d in dst[len(src):]:
                self.i(f"MOVWF\t{d}, 1")

    def set_lit(self, dst: list[str], val: int) -> None:
        w = None
        for k, d in enumerate(dst):
            b = (val >> (8 * k)) & 0xFF
            if b == 0:
                self.i(f"CLRF\t{d}, 1")
            elif b == 0xFF:
                self.i(f"SETF\t{d}, 1")
            else:
                if w != b:
                    self.movlw(b)
                    w = b
                self.i(f"MOVWF\t{d}, 1")

    def add_lit(self, dst: list[str], val: int, sub: bool = False) -> None:
        """dst +/-= val (mod 2^(8 len)); zero low bytes are skipped."""
        first = True
        for k, d in enumerate(dst):
            b = (val >> (8 * k)) & 0xFF
            if first and b == 0:
                continue
            self.movlw(b)
            if sub:
                self.i(f"{'SUBWF' if first else 'SUBWFB'}\t{d}, 1, 1")
            else:
                self.i(f"{'ADDWF' if first else 'ADDWFC'}\t{d}, 1, 1")
            first = False

    def add_bytes(self, dst: list[str], src: list[str], sub: bool) -> None:
        """dst +/-= src sign-extended to len(dst) bytes."""
        for k, d in enumerate(dst):
            if k < len(src):
                self.i(f"MOVF\t{src[k]}, 0, 1")
            elif k == len(src):
                self.sign_w(src[-1])
            op = ("SUBWF" if k == 0 else "SUBWFB") if sub else ("ADDWF" if k == 0 else "ADDWFC")
            self.i(f"{op}\t{d}, 1, 1")

    def reg(self, base: int, n: int) -> list[str]:
        return [self.a(base + k) for k in range(n)]

    def val_bytes(self, name: str, n: int) -> list[str]:
        return [self.v(name, k) for k in range(n)]

    # ---- shifts --------------------------------------------------------------------------
    def rshr_from(self, X: list[str], n: int, s: int, nr: int, Y: list[str],
                  out: list[str] | None = None) -> list[str]:
        """The low nr bytes (or fewer: the rest is their sign extension) of
        (X + 2^(s-1)) >> s, X signed (len(X) bytes; X + 2^(s-1) fits n >= len(X) bytes),
        worked out in the scratch bytes Y (Y may be X itself: then in place, and X must
        already be sign-extended to n bytes). Only the bytes that reach the result are
        added or shifted: from byte (s-1)//8 of the rounding add to byte s//8 + nr. With
        `out` (nr bytes, apart from X and Y) the last bit step writes the result there."""
        m = len(X)
        inplace = X[0] == Y[0]
        if inplace and m < n:
            raise ValueError("in place: X must hold n bytes")
        q, r = divmod(s, 8)
        k, bit = divmod(s - 1, 8)
        top = q + nr + (1 if r else 0)             # sum bytes [q, top) reach the result
        hi = min(top, n)
        for j in range(k, hi):
            if j == k:
                self.movlw(1 << bit)
                self.i(f"ADDWF\t{X[j]}, {1 if inplace else 0}, 1")
                if not inplace:
                    self.i(f"MOVWF\t{Y[j]}, 1")
                elif j + 1 < hi:
                    self.i(f"CLRF\t{WREG}, 0")
            elif inplace:
                self.i(f"ADDWFC\t{X[j]}, 1, 1")
            elif j < m:
                self.i("MOVLW\t0x00")
                self.i(f"ADDWFC\t{X[j]}, 0, 1")
                self.i(f"MOVWF\t{Y[j]}, 1")
            else:                                   # a sign byte of X, plus the carry
                self.sign_w(X[-1])
                self.i(f"MOVWF\t{Y[j]}, 1")
                self.i("MOVLW\t0x00")
                self.i(f"ADDWFC\t{Y[j]}, 1, 1")
        if k > q:
            raise ValueError("rounding bit above the result")
        for j in range(q, k):                       # (never: k <= q) kept for clarity
            pass
        win = Y[q:hi]
        ext = top - hi
        if r == 0:
            return win[:nr]
        t = 8 - r
        right = r * (len(win) + 1)
        left = 4 * ext + t * (nr + 1) if q + nr + 1 <= len(Y) else 10**9
        if right <= left:
            res = win[:nr]
            for step in range(r):
                self.i(f"RLCF\t{win[-1]}, 0, 1")      # C = the sign
                for j in reversed(range(len(win))):
                    if step == r - 1 and out is not None:
                        self.i(f"RRCF\t{win[j]}, 0, 1")
                        if j < nr:
                            self.i(f"MOVWF\t{out[j]}, 1")
                    else:
                        self.i(f"RRCF\t{win[j]}, 1, 1")
            return out[:len(res)] if out is not None else res
        if ext:
            self.sign_w(Y[hi - 1])
            for j in range(hi, top):
                self.i(f"MOVWF\t{Y[j]}, 1")
        lower = Y[q:top]
        for step in range(t):
            for j, b in enumerate(lower):
                if step == t - 1 and out is not None:
                    self.i(f"RLCF\t{b}, 0, 1")
                    if j >= 1:
                        self.i(f"MOVWF\t{out[j - 1]}, 1")
                else:
                    self.i(f"RLCF\t{b}, 1, 1")
        return out[:nr] if out is not None else lower[1:nr + 1]

    # ---- terms ---------------------------------------------------------------------------
    def vbytes(self, v) -> int:
        return v.bits // 8

    def term_reg(self, t: Term, w: int, out: list[str] | None = None) -> list[str]:
        """The term's value without its sign, in w bytes (or fewer: the rest is their sign
        extension): its own bytes when it needs no work, a shifted term that several ops
        use from the slot of its first computation, else in register T."""
        key = (t.val.name, t.shift) if t.val is not None else None
        if key in self.shared:
            if key not in self.cache:
                got = self._term_reg(t, 4)
                name = f"{key[0]}>>{key[1]}"
                self.alloc(name, len(got))
                self.cache[key] = (name, len(got))
                self.copy_ext(got, self.val_bytes(name, len(got)))
            name, n = self.cache[key]
            return self.val_bytes(name, min(n, w))
        return self._term_reg(t, w, out)

    def _term_reg(self, t: Term, w: int, out: list[str] | None = None) -> list[str]:
        v = t.val
        m = self.vbytes(v)
        if t.shift == 0:                          # (the users sign-extend shorter bytes)
            return self.val_bytes(v.name, min(m, w))
        own = self.val_bytes(v.name, m)
        dies = v.name in self.dying               # its slot may be shifted in place
        T = self.reg(self.T, REG)
        if t.shift > 0:
            s = t.shift
            n = max(m, nbytes(v.ilo, v.ihi + (1 << (s - 1))))
            lo, hi = Term(v, shift=s).ibounds()
            nr = min(w, nbytes(lo, hi))
            return self.rshr_from(own, n, s, nr, own if dies and n == m else T,
                                  out=out[:nr] if out is not None else None)
        s = -t.shift                              # exact left shift
        q, r = divmod(s, 8)
        if q == 0 and dies and m >= w:            # in place: bit steps only
            for _ in range(r):
                self.i(f"BCF\t{STATUS}, 0, 0")
                for b in own[:w]:
                    self.i(f"RLCF\t{b}, 1, 1")
            return own[:w]
        for k in range(min(q, w)):
            self.i(f"CLRF\t{T[k]}, 1")
        if q < w:
            src = self.val_bytes(v.name, min(self.vbytes(v), w - q))
            self.copy_ext(src, T[q:w])
            for _ in range(r):
                self.i(f"BCF\t{STATUS}, 0, 0")
                for b in T[q:w]:
                    self.i(f"RLCF\t{b}, 1, 1")
        return T[:w]

    def sum_into(self, terms, dst: list[str], first: Term | None = None) -> None:
        """dst = sum of the terms mod 2^(8 len(dst)); `first`: a term whose value dies here
        and whose slot dst is (worked out in place, then the others added)."""
        w = len(dst)
        terms = pos_first(terms, 32)
        started = False
        if first is not None:
            self.copy_ext(self._term_reg(first, w), dst)
            terms = tuple(t for t in terms if t is not first)
            started = True
        elif len(terms) == 1 and terms[0].val is not None and not terms[0].neg:
            self.copy_ext(self.term_reg(terms[0], w, out=dst), dst)
            return
        for t in terms:
            if t.val is None:
                if not started:
                    self.set_lit(dst, -t.lit if t.neg else t.lit)
                    started = True
                else:
                    self.add_lit(dst, t.lit, sub=t.neg)
                continue
            src = self.term_reg(t, w)
            if not started:
                if t.neg:
                    self.set_lit(dst, 0)
                    self.add_bytes(dst, src, sub=True)
                else:
                    self.copy_ext(src, dst)
                started = True
            else:
                self.add_bytes(dst, src, sub=t.neg)

    # ---- compares and clamps -------------------------------------------------------------
    def ge_lit(self, V: list[str], lit: int) -> None:
        """C = (V >= lit), signed, len(V) bytes."""
        n = len(V)
        for k in range(n):
            b = (lit >> (8 * k)) & 0xFF
            if k < n - 1:
                self.movlw(b)
                self.i(f"{'SUBWF' if k == 0 else 'SUBWFB'}\t{V[k]}, 0, 1")
            else:
                self.i(f"MOVF\t{V[k]}, 0, 1")
                self.i("XORLW\t0x80")
                self.i(f"MOVWF\t{self.a(self.hb)}, 1")
                self.movlw(b ^ 0x80)
                self.i(f"{'SUBWF' if k == 0 else 'SUBWFB'}\t{self.a(self.hb)}, 0, 1")

    def le_lit(self, V: list[str], lit: int) -> None:
        """C = (V <= lit), signed."""
        n = len(V)
        for k in range(n):
            b = (lit >> (8 * k)) & 0xFF
            if k < n - 1:
                if k == 0:
                    self.i(f"MOVF\t{V[k]}, 0, 1")
                    self.movlw_sub_from(b)
                else:
                    self.movlw(b)
                    self.i(f"SUBFWB\t{V[k]}, 0, 1")
            else:
                self.i(f"MOVF\t{V[k]}, 0, 1")
                self.i("XORLW\t0x80")
                self.i(f"MOVWF\t{self.a(self.hb)}, 1")
                if k == 0:
                    self.i(f"MOVF\t{self.a(self.hb)}, 0, 1")
                    self.movlw_sub_from(b ^ 0x80)
                else:
                    self.movlw(b ^ 0x80)
                    self.i(f"SUBFWB\t{self.a(self.hb)}, 0, 1")

    def movlw_sub_from(self, b: int) -> None:
        self.i(f"SUBLW\t0x{b & 0xFF:02X}")            # W = b - W, C = no borrow

    def fast_inside(self, V: list[str], lo: int | None, hi: int | None, done: str) -> None:
        """Branch to `done` when the top byte alone shows lo < V < hi (signed): the
        top byte h in (lo_h, hi_h), lo_h and hi_h the bounds' top bytes; no branch if
        that window is empty."""
        sh = 8 * (len(V) - 1)
        lo_h = (lo >> sh) if lo is not None else -129
        hi_h = (hi >> sh) if hi is not None else 128
        n = hi_h - lo_h - 1
        if not 1 <= n <= 255:
            return
        self.i(f"MOVF\t{V[-1]}, 0, 1")
        self.i(f"ADDLW\t0x{-(lo_h + 1) & 0xFF:02X}")     # W = h - lo_h - 1 (mod 256)
        self.i(f"ADDLW\t0x{-n & 0xFF:02X}")             # C = 1 iff W >= n: not inside
        self.i(f"BNC\t{done}")

    def clamp(self, V: list[str], lo: int | None, hi: int | None) -> None:
        """V = min(max(V, lo), hi) (None: that side unbounded), signed literals; the full
        compares run only when the top byte does not decide it."""
        if lo is None and hi is None:
            return
        done = self.label()
        self.fast_inside(V, lo, hi, done)
        if lo is not None:
            ok = self.label()
            self.ge_lit(V, lo)
            self.i(f"BC\t{ok}")
            self.set_lit(V, lo)
            self.i(f"BRA\t{done}")
            self.lines.append(f"{ok}:")
        if hi is not None:
            self.le_lit(V, hi)
            self.i(f"BC\t{done}")
            self.set_lit(V, hi)
        self.lines.append(f"{done}:")

    def sat16(self, V: list[str], dst: list[str]) -> None:
        """dst (2 bytes) = V (4 bytes) saturated to int16."""
        sat, done = self.label(), self.label()
        for b in (V[3], V[2]):
            self.i(f"MOVF\t{b}, 0, 1")
            self.i(f"BTFSC\t{V[1]}, 7, 1")
            self.i(f"COMF\t{b}, 0, 1")
            self.i(f"BNZ\t{sat}")
        self.copy_ext(V[:2], dst)
        self.i(f"BRA\t{done}")
        self.lines.append(f"{sat}:")
        pos = self.label()
        self.i(f"BTFSS\t{V[3]}, 7, 1")
        self.i(f"BRA\t{pos}")
        self.set_lit(dst, -32768)
        self.i(f"BRA\t{done}")
        self.lines.append(f"{pos}:")
        self.set_lit(dst, 32767)
        self.lines.append(f"{done}:")

    # ---- products ------------------------------------------------------------------------
    def mul(self, A: list[str], B: list[str] | int, nb: int, P: list[str],
            a_neg: bool = True, b_neg: bool = True) -> None:
        """P (len(A) + nb bytes) = A * B, signed (B a register list or a literal of nb
        bytes), partial products of MULWF/MULLW; a_neg/b_neg False: that operand is
        proven >= 0 (its sign correction cannot act and is left out)."""
        na = len(A)
        n = na + nb
        lit = None if isinstance(B, list) else B
        bb = [(lit >> (8 * j)) & 0xFF for j in range(nb)] if lit is not None else None
        prods = [(i, j) for i in range(na) for j in range(nb)
                 if lit is None or bb[j] != 0]
        direct = {}
        covered = set()
        for (i, j) in sorted(prods, key=lambda ij: ij[0] + ij[1]):
            o = i + j
            if o not in covered and o + 1 not in covered and o + 1 < n:
                direct[(i, j)] = o
                covered |= {o, o + 1}
        for o in range(n):
            if o not in covered:
                self.i(f"CLRF\t{P[o]}, 1")

        def mult(i, j):
            self.i(f"MOVF\t{A[i]}, 0, 1")
            if lit is None:
                self.i(f"MULWF\t{B[j]}, 1")
            else:
                self.i(f"MULLW\t0x{bb[j]:02X}")

        for (i, j), o in direct.items():
            mult(i, j)
            self.i(f"MOVFF\t{PRODL}, {P[o]}")
            self.i(f"MOVFF\t{PRODH}, {P[o + 1]}")
        for (i, j) in prods:
            if (i, j) in direct:
                continue
            o = i + j
            mult(i, j)
            self.i(f"MOVF\t{PRODL}, 0, 0")
            self.i(f"ADDWF\t{P[o]}, 1, 1")
            self.i(f"MOVF\t{PRODH}, 0, 0")
            self.i(f"ADDWFC\t{P[o + 1]}, 1, 1")
            if o + 2 < n:
                self.i(f"CLRF\t{WREG}, 0")
                for k in range(o + 2, n):
                    self.i(f"ADDWFC\t{P[k]}, 1, 1")
        # signed corrections: a < 0 -> P[na..] -= B; b < 0 -> P[nb..] -= A
        if lit is None:
            if a_neg:
                skip = self.label()
                self.i(f"BTFSS\t{A[-1]}, 7, 1")
                self.i(f"BRA\t{skip}")
                for k in range(nb):
                    self.i(f"MOVF\t{B[k]}, 0, 1")
                    self.i(f"{'SUBWF' if k == 0 else 'SUBWFB'}\t{P[na + k]}, 1, 1")
                self.lines.append(f"{skip}:")
            if b_neg:
                skip = self.label()
                self.i(f"BTFSS\t{B[-1]}, 7, 1")
                self.i(f"BRA\t{skip}")
                for k in range(na):
                    self.i(f"MOVF\t{A[k]}, 0, 1")
                    self.i(f"{'SUBWF' if k == 0 else 'SUBWFB'}\t{P[nb + k]}, 1, 1")
                self.lines.append(f"{skip}:")
        else:
            if a_neg:
                skip = self.label()
                self.i(f"BTFSS\t{A[-1]}, 7, 1")
                self.i(f"BRA\t{skip}")
                self.add_lit(P[na:n], lit & ((1 << (8 * nb)) - 1), sub=True)
                self.lines.append(f"{skip}:")
            if lit < 0:
                for k in range(na):
                    self.i(f"MOVF\t{A[k]}, 0, 1")
                    self.i(f"{'SUBWF' if k == 0 else 'SUBWFB'}\t{P[nb + k]}, 1, 1")

    def product(self, op: Op) -> None:
        """dst = round(a b / 2^shift) (mul16, mul32x16)."""
        a = op.a
        na = min(nbytes(a.ilo, a.ihi), a.bits // 8)
        if op.b is not None:
            nb = min(nbytes(op.b.ilo, op.b.ihi), op.b.bits // 8)
            B = self.val_bytes(op.b.name, nb)
            blo, bhi = op.b.ilo, op.b.ihi
        else:
            nb = nbytes(op.blit, op.blit)
            B = op.blit
            blo = bhi = op.blit
        A = self.val_bytes(a.name, na)
        cands = [a.ilo * blo, a.ilo * bhi, a.ihi * blo, a.ihi * bhi]
        plo, phi = min(cands), max(cands)
        s = op.shift
        n = na + nb
        if s > 0:
            n = max(n, nbytes(plo, phi + (1 << (s - 1))))
        if n > REG:
            raise _Refuse("product too wide")
        w = op.dst.bits // 8
        dst = self.val_bytes(op.dst.name, w)
        signs = {"a_neg": a.ilo < 0, "b_neg": blo < 0}
        if s == 0 and n == w:
            self.mul(A, B, nb, dst, **signs)         # straight into the value
            return
        P = self.reg(self.R, REG)
        self.mul(A, B, nb, P[:na + nb], **signs)
        if n > na + nb:
            self.copy_ext(P[:na + nb], P[:n])
        if s > 0:
            nr = min(w, nbytes(op.dst.ilo, op.dst.ihi))
            self.copy_ext(self.rshr_from(P[:n], n, s, nr, P, out=dst[:nr]), dst)
        else:
            self.copy_ext(P[:n] if n < w else P[:w], dst)

    # ---- sin / cos -----------------------------------------------------------------------
    def trig(self, op: Op) -> None:
        t = op.terms[0]
        S = self.reg(self.S, 4)
        self.sum_into((t,), S)
        if op.kind == "cos":
            self.add_lit(S, sincos.HALF_PI_Q)
        if self.sin_label is None:
            self.sin_label = f"_wmr__sin_{self.p.name}"
        lo, hi = t.ibounds()
        if op.kind == "cos":
            lo, hi = lo + sincos.HALF_PI_Q, hi + sincos.HALF_PI_Q
        self.sin_range = (min(lo, self.sin_range[0]), max(hi, self.sin_range[1]))
        self.i(f"CALL\t{self.sin_label}, 0")
        self.copy_ext(S, self.val_bytes(op.dst.name, 4))

    def sin_routine(self) -> list[str]:
        """wmr_sin_core on S (Q27 angle in, Q29 sin out), step for step as the C does it;
        returns its lines (a subroutine after the law's RETURN)."""
        saved, self.lines = self.lines, []
        S = self.reg(self.S, 4)
        T = self.reg(self.T, REG)
        P = self.reg(self.R, REG)
        F = [self.a(self.sin_f), self.a(self.sin_f + 1)]
        PI, TWO, HALF = sincos.PI_Q, sincos.TWO_PI_Q, sincos.HALF_PI_Q
        assert (sincos.ANGLE_FRAC - sincos.STEP_BITS == 19 and sincos.INTERP_BITS == 15
                and sincos.ANGLE_FRAC - sincos.STEP_BITS - sincos.INTERP_BITS == 4)
        self.lines.append(f"{self.sin_label}:")
        lo_in, hi_in = self.sin_range
        # the C's two +-2 pi reductions; one when |t| <= 3 pi (the second cannot act)
        steps = 1 if -3 * PI + 2 <= lo_in and hi_in <= 3 * PI - 2 else 2
        if max(-lo_in, hi_in) <= PI:
            steps = 0
        for _ in range(steps):
            nxt, lo_side = self.label(), self.label()
            self.fast_inside(S, -PI, PI, nxt)
            self.le_lit(S, PI)                          # C = t <= pi
            self.i(f"BC\t{lo_side}")
            self.add_lit(S, TWO, sub=True)
            self.i(f"BRA\t{nxt}")
            self.lines.append(f"{lo_side}:")
            self.ge_lit(S, -PI)                         # C = t >= -pi
            self.i(f"BC\t{nxt}")
            self.add_lit(S, TWO)
            self.lines.append(f"{nxt}:")
        neg = self.a(self.sin_neg)
        pos = self.label()
        self.i(f"CLRF\t{neg}, 1")
        self.i(f"BTFSS\t{S[3]}, 7, 1")
        self.i(f"BRA\t{pos}")
        self.i(f"SETF\t{neg}, 1")
        self.negate(S)                                  # t = -t
        self.lines.append(f"{pos}:")
        fold = self.label()
        self.fast_inside(S, None, HALF, fold)
        self.le_lit(S, HALF)                            # C = t <= pi/2
        self.i(f"BC\t{fold}")
        self.i(f"MOVF\t{S[0]}, 0, 1")                   # t = pi - t
        self.i(f"SUBLW\t0x{PI & 0xFF:02X}")
        self.i(f"MOVWF\t{S[0]}, 1")
        for k in (1, 2, 3):
            self.movlw(PI >> (8 * k))
            self.i(f"SUBFWB\t{S[k]}, 1, 1")
        self.lines.append(f"{fold}:")
        # 4 idx = (t >> 17) & 0x7FC (idx = t >> 19), TBLPTR = wmr_sin_table + 4 idx
        self.i(f"BCF\t{STATUS}, 0, 0")
        self.i(f"RRCF\t{S[3]}, 0, 1")
        self.i(f"MOVWF\t{F[1]}, 1")
        self.i(f"RRCF\t{S[2]}, 0, 1")
        self.i("ANDLW\t0xFC")
        self.i("ADDLW\tLOW(_wmr_sin_table)")
        self.i(f"MOVWF\t{TBLPTRL}, 0")
        self.i("MOVLW\tHIGH(_wmr_sin_table)")
        self.i(f"ADDWFC\t{F[1]}, 0, 1")
        self.i(f"MOVWF\t{TBLPTRH}, 0")
        self.i(f"CLRF\t{TBLPTRU}, 0")
        self.i("MOVLW\tUPPER(_wmr_sin_table)")
        self.i(f"ADDWFC\t{TBLPTRU}, 1, 0")
        nd = nbytes(*self.sin_d_range())                # d = next - lo fits nd bytes
        for k in range(4 + nd):                         # lo = T[0..3], next = T[4..]
            self.i("TBLRD*+")
            self.i(f"MOVFF\t{TABLAT}, {T[k]}")
        for k in range(nd):                             # d = next - lo (mod 2^(8 nd))
            self.i(f"MOVF\t{T[k]}, 0, 1")
            self.i(f"{'SUBWF' if k == 0 else 'SUBWFB'}\t{T[4 + k]}, 1, 1")
        # frac = (t >> 4) & 0x7FFF
        self.i(f"SWAPF\t{S[0]}, 0, 1")
        self.i("ANDLW\t0x0F")
        self.i(f"MOVWF\t{F[0]}, 1")
        self.i(f"SWAPF\t{S[1]}, 0, 1")
        self.i("ANDLW\t0xF0")
        self.i(f"IORWF\t{F[0]}, 1, 1")
        self.i(f"SWAPF\t{S[1]}, 0, 1")
        self.i("ANDLW\t0x0F")
        self.i(f"MOVWF\t{F[1]}, 1")
        self.i(f"SWAPF\t{S[2]}, 0, 1")
        self.i("ANDLW\t0x70")
        self.i(f"IORWF\t{F[1]}, 1, 1")
        # y = lo + round(d frac / 2^15): |d| < 2^22 (3 bytes), frac < 2^15
        self.mul(T[4:4 + nd], F, 2, P[:nd + 2], b_neg=False)   # frac >= 0
        self.copy_ext(self.rshr_from(P[:nd + 2], nd + 2, 15, 4, P), S)
        self.add_bytes(S, T[0:4], sub=False)
        done = self.label()
        self.i(f"BTFSS\t{neg}, 0, 1")
        self.i(f"BRA\t{done}")
        self.negate(S)
        self.lines.append(f"{done}:")
        self.i("RETURN\t0")
        out, self.lines = self.lines, saved
        return out

    @staticmethod
    def sin_d_range() -> tuple[int, int]:
        t = sincos.TABLE
        d = [t[k + 1] - t[k] for k in range(len(t) - 1)]
        return min(d), max(d)

    def negate(self, V: list[str]) -> None:
        for b in V:
            self.i(f"COMF\t{b}, 1, 1")
        self.i(f"INCF\t{V[0]}, 1, 1")
        self.i(f"CLRF\t{WREG}, 0")
        for b in V[1:]:
            self.i(f"ADDWFC\t{b}, 1, 1")


class _Refuse(Exception):
    pass


def _operands(op: Op) -> list[str]:
    return ([t.val.name for t in op.terms if t.val is not None]
            + [v.name for v in (op.a, op.b) if v is not None])


def _pow2(op: Op) -> int | None:
    if op.b is not None or op.blit <= 0 or op.blit & (op.blit - 1):
        return None
    p = op.blit.bit_length() - 1
    return p if op.shift - p <= 30 else None


def _order(ops: list[Op], pos: dict) -> list[Op]:
    """Loads first, by argument and element (FSR0 then walks each array), the rest in
    program order (every op is pure; the stores stay last)."""
    loads = sorted((op for op in ops if op.kind == "load"), key=lambda op: (pos[op.arg], op.index))
    return loads + [op for op in ops if op.kind != "load"]


def _render(a: _Asm32, p: Program) -> None:
    last: dict[str, int] = {}
    ops = _order(p.ops, a.args)
    a.later = arg_order(ops, a.args)
    for k, op in enumerate(ops):
        for n in _operands(op):
            last[n] = k
    uses: dict = {}
    for k, op in enumerate(ops):
        for t in op.terms:
            if t.val is not None and t.shift != 0:
                uses.setdefault((t.val.name, t.shift), set()).add(k)
    a.shared = {key: max(ks) for key, ks in uses.items() if len(ks) > 1}
    sizes: dict[str, int] = {}
    for k, op in enumerate(ops):
        kind = op.kind
        names = [t.val.name for t in op.terms if t.val is not None]
        a.dying = {x for x in names if last.get(x) == k and names.count(x) == 1
                   and x not in (op.a.name if op.a else None, op.b.name if op.b else None)}
        if kind not in ("load", "add", "narrow", "mul16", "mul32x16", "sin", "cos", "store"):
            raise _Refuse(kind)
        first = None
        if op.dst is not None:
            w = op.dst.bits // 8
            sizes[op.dst.name] = w
            if kind == "add":       # the sum in the slot of a term that dies here
                first = next((t for t in op.terms if t.val is not None and not t.neg
                              and t.val.name in a.dying and t.val.bits == op.dst.bits
                              and (t.val.name, t.shift) not in a.shared), None)
            if first is not None:
                a.where[op.dst.name] = a.where[first.val.name]
                sizes.pop(first.val.name)            # the slot is the sum's now
            else:
                a.alloc(op.dst.name, w)
            dst = a.val_bytes(op.dst.name, w)
        a.lines.append(f"; {op.dst.name if op.dst else op.arg + '[' + str(op.index) + ']'}"
                       f" ({kind}): {op.note}")
        if kind == "load":
            a.point(op.arg, w * op.index)
            for b in dst:
                a.i(f"MOVFF\t0xFEE, {b}")              # POSTINC0
            a.fsr0 = (op.arg, w * (op.index + 1))
            cmin, cmax = -(1 << (8 * w - 1)), (1 << (8 * w - 1)) - 1
            a.clamp(dst, op.lo if op.lo > cmin else None, op.hi if op.hi < cmax else None)
        elif kind == "add":
            a.sum_into(op.terms, dst, first)
        elif kind == "narrow":
            t = op.terms[0]
            if fits(t, -32768, 32767):
                a.sum_into((t,), dst)
            else:
                R = a.reg(a.R, 4)
                a.sum_into((t,), R)
                a.sat16(R, dst)
        elif kind in ("mul16", "mul32x16"):
            p2 = _pow2(op)
            if p2 is not None:
                a.sum_into((Term(op.a, shift=op.shift - p2),), dst)
            else:
                a.product(op)
        elif kind in ("sin", "cos"):
            a.trig(op)
        elif kind == "store":
            t = op.terms[0]
            w = 2 if op.ctype == "int16_t" else 4
            if fits(t, op.lo, op.hi):
                R = a.reg(a.R, w)
                a.sum_into((t,), R)
            else:
                lo, hi = t.ibounds()
                cw = max(w, min(4, nbytes(min(lo, op.lo), max(hi, op.hi))))
                R = a.reg(a.R, cw)
                a.sum_into((t,), R)
                a.clamp(R, op.lo if lo < op.lo else None, op.hi if hi > op.hi else None)
            a.point(op.arg, w * op.index)
            for b in R[:w]:
                a.i(f"MOVFF\t{b}, 0xFEE")
            a.fsr0 = (op.arg, w * (op.index + 1))
        for n in dict.fromkeys(_operands(op)):      # (in order: reproducible slots)
            if last.get(n) == k and n in sizes:
                a.release(n, sizes[n])
        for key, end in a.shared.items():
            if end == k and key in a.cache:
                a.release(*a.cache[key])
        if op.dst is not None and op.dst.name not in last:
            a.release(op.dst.name, sizes[op.dst.name])


def asm32(p: Program) -> dict | None:
    """{'symbol', 'bytes', 'lines'} of the PIC18 rendering of a law with int32 values, or
    None if it has an op this backend does not render (min/max: the current loops)."""
    args = list(p.inputs) + list(p.outputs)
    if not args or len(args) > 60:
        return None
    a = _Asm32(p)
    try:
        a.i(f"MOVFF\t0xFE0, {a.a(a.bsr)}")          # save BSR
        a.i(f"BANKSEL\t{a.sym}")
        _render(a, p)
    except _Refuse:
        return None
    give_back_stack(a)
    a.i(f"MOVFF\t{a.a(a.bsr)}, 0xFE0")              # restore BSR
    a.lines.append("\tRETURN")
    if a.sin_label is not None:
        a.lines += a.sin_routine()
    nbytes_ = a.size + (a.size & 1)
    if nbytes_ > BLOCK_LIMIT:
        return None
    return {"symbol": a.sym[1:], "bytes": nbytes_, "lines": a.lines}
