"""Render an IR Program list into generated/<robot>/c/: C via jinja, manifest via json.

One jinja Environment (StrictUndefined, trim_blocks, lstrip_blocks, keep_trailing_newline);
templates are named after the file they produce. Python computes every value the templates
print; the templates only loop and pick a line shape per IR op kind.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import jinja2

from wmrio.render import diff_dir, environment as render_env, write_dir  # noqa: F401 (re-exported)

from . import sincos
from .ir import C_RANGE, Op, Program, Term

TEMPLATE_DIR = Path(__file__).parent / "templates"
C_FILES = ("wmr_control.h", "wmr_control.c", "wmr_fixed.h")
MANIFEST = "manifest.json"
HEADER = "wmr_control.h"


def c_int(n: int) -> str:
    """An integer literal valid whatever the width of int."""
    n = int(n)
    return str(n) if -32767 <= n <= 32767 else f"INT32_C({n})"


def environment() -> jinja2.Environment:
    return render_env(TEMPLATE_DIR, c_int=c_int)


def up(x: Fraction) -> float:
    """A float >= x (error bounds are rounded up when they leave exact arithmetic)."""
    f = float(x)
    return f if Fraction(f) >= x else math.nextafter(f, math.inf)


def _num(x: Fraction) -> float:
    return float(x)


def _elements(a, is_out: bool):
    els = []
    for i in range(a.size):
        s = Fraction(2) ** a.frac[i]
        extra = ""
        if is_out:
            extra = f", |error| <= {up(a.err[i]):.3g} ({float(a.err[i] * s):.2f} LSB)"
        els.append({"index": i, "frac": a.frac[i], "min": f"{_num(a.ilo[i] / s):.9g}",
                    "max": f"{_num(a.ihi[i] / s):.9g}", "extra": extra})
    return els


# ---- C statements per IR op ---------------------------------------------------------
# Each op becomes one or more statements (left side, right side): `left = right;`, or, with
# no left side, the statement `right;`. The helpers of wmr_fixed.h are macros (sdcc's pic16
# port does not inline functions). An operand that a macro evaluates more than once is
# always a plain variable or a literal; clamps, min and max are statements on a local
# (`v = x; WMR_CLAMP_IN(v, lo, hi);`), which sdcc compiles to fewer moves than ?:.

def _term_c(t: Term) -> str:
    """A term as an int32 C expression (without its sign)."""
    if t.val is None:
        return c_int(t.lit)
    if t.shift > 0:
        return f"WMR_RSHR32({t.val.name}, {t.shift})"
    if t.shift < 0:
        return f"WMR_SHL32({t.val.name}, {-t.shift})"
    if t.val.bits == 16:
        return f"(int32_t){t.val.name}"
    return t.val.name


def _to16(t: Term) -> str:
    """An int32 term proven to fit int16, as an int16 C expression (without its sign).
    A rounding shift by 9..31 goes through WMR_RSHR32_TO16 (a byte-aligned form on sdcc)."""
    if t.val is not None and t.val.bits == 32 and 9 <= t.shift <= 31:
        return f"WMR_RSHR32_TO16({t.val.name}, {t.shift})"
    return f"(int16_t){_term_c(t)}"


def _plain(t: Term) -> bool:
    return t.val is None or (t.shift == 0 and not t.neg)


def _signed(t: Term) -> str:
    return ("-" if t.neg else "") + _term_c(t)


def _fits(t: Term, lo: int, hi: int) -> bool:
    tl, th = t.ibounds()
    return lo <= tl and th <= hi


def _pow2(op: Op) -> int | None:
    """p if the constant operand is 2^p (p >= 0), else None."""
    if op.b is not None or op.blit <= 0 or op.blit & (op.blit - 1):
        return None
    return op.blit.bit_length() - 1


def _b(op: Op) -> str:
    return c_int(op.blit) if op.b is None else op.b.name


Stmt = tuple  # (left side or None, right side)


def _term16_c(t: Term) -> str | None:
    """A term as an int16 C expression (without its sign), if it is one without int32
    arithmetic: an int16 value as it is, or shifted left exactly; None otherwise."""
    if t.val is None:
        return c_int(t.lit) if -32767 <= t.lit <= 32767 else None
    if t.val.bits != 16:
        return None
    if t.shift > 0:     # rounding shift in int: x + 2^(s-1) must fit int16
        ok = t.shift <= 14 and t.val.ihi + (1 << (t.shift - 1)) <= 32767
        return f"WMR_RSHR16({t.val.name}, {t.shift})" if ok else None
    return t.val.name if t.shift == 0 else f"WMR_SHL16({t.val.name}, {-t.shift})"


def _sum16(terms) -> str | None:
    """An int16 sum (all terms int16, the sum proven to fit int16, so the C int arithmetic
    cannot overflow whatever the width of int), or None."""
    parts = [_term16_c(t) for t in terms]
    if any(p is None for p in parts):
        return None
    first, *rest = zip(terms, parts)
    expr = ("-" if first[0].neg else "") + first[1]
    expr += "".join(f" {'-' if t.neg else '+'} {c}" for t, c in rest)
    return expr


def _pos_first(terms, bits: int) -> tuple:
    """The terms with a non-negated one first (no negation in the C), if every partial sum
    in that order still fits the C type (else as they are)."""
    if not terms or not terms[0].neg:
        return tuple(terms)
    i = next((i for i, t in enumerate(terms) if not t.neg), None)
    if i is None:
        return tuple(terms)
    order = (terms[i],) + tuple(terms[:i]) + tuple(terms[i + 1:])
    lo_c, hi_c = C_RANGE[bits]
    lo = hi = 0
    for t in order:
        tl, th = t.ibounds()
        lo, hi = lo + tl, hi + th
        if lo < lo_c or hi > hi_c:
            return tuple(terms)
    return order


def op_statements(op: Op, fn: str = "") -> list[Stmt]:
    """The C of one IR op: [(left side or None, right side), ...]. `fn` names the law (the
    scratch block of its inline constant products)."""
    k, st = op.kind, []
    if k == "load":
        d = op.dst
        st.append((f"{d.ctype} {d.name}", f"{op.arg}[{op.index}]"))
        st.append((None, f"WMR_CLAMP_IN({d.name}, {c_int(op.lo)}, {c_int(op.hi)})"))
    elif k == "add" and op.dst.bits == 16:
        expr = _sum16(_pos_first(op.terms, 16))
        if expr is None:                    # int32 terms: sum in int32, proven to fit int16
            first, *rest = op.terms
            expr = _signed(first) + "".join(f" {'-' if t.neg else '+'} {_term_c(t)}"
                                            for t in rest)
        st.append((f"const int16_t {op.dst.name}", f"(int16_t)({expr})"))
    elif k == "add":
        first, *rest = _pos_first(op.terms, 32)
        expr = _signed(first) + "".join(f" {'-' if t.neg else '+'} {_term_c(t)}" for t in rest)
        st.append((f"const int32_t {op.dst.name}", expr))
    elif k == "narrow":
        t = op.terms[0]
        if _fits(t, *C_RANGE[16]) and not t.neg:    # proven in range: saturation cannot act
            st.append((f"const int16_t {op.dst.name}", _to16(t)))
        elif _fits(t, *C_RANGE[16]):
            st.append((f"const int16_t {op.dst.name}", f"(int16_t){_signed(t)}"))
        else:
            w = f"{op.dst.name}_w"
            st.append((f"int32_t {w}", _signed(t)))
            st.append((None, f"WMR_CLAMP_IN({w}, INT16_MIN, INT16_MAX)"))
            st.append((f"const int16_t {op.dst.name}", f"(int16_t){w}"))
    elif k in ("mul16", "mul32x16") and _pow2(op) is not None and op.shift - _pow2(op) <= 30:
        # a * 2^p, rounded by 2^shift: the same integer as the product, without a multiply
        st.append((f"const int32_t {op.dst.name}",
                   _term_c(Term(op.a, shift=op.shift - _pow2(op)))))
    elif k == "mul16" and op.dst.bits == 16:
        if op.b is None and 0 < op.blit <= 32767 and 9 <= op.shift <= 23:
            # constant product rounded to int16: inline on PIC18 (WMR_MUL16K_RSHR)
            st.append((f"int16_t {op.dst.name}", ""))
            st.append((None, f"WMR_MUL16K_RSHR({fn}, {op.dst.name}, {op.a.name}, {op.blit}, "
                             f"{op.shift})"))
        else:
            prod = f"wmr_mul16x16_32({op.a.name}, {_b(op)})"
            st.append((f"const int16_t {op.dst.name}",
                       f"(int16_t)WMR_RSHR32({prod}, {op.shift})"))
    elif k == "mul16":
        # a statement (WMR_MUL16S: on PIC18 the operands go through a scratch block)
        d = op.dst.name
        p = f"{d}_p" if op.shift > 0 else d
        st.append((f"int32_t {p}", ""))
        st.append((None, f"WMR_MUL16S({p}, {op.a.name}, {_b(op)})"))
        if op.shift > 0:
            st.append((f"const int32_t {d}", f"WMR_RSHR32({p}, {op.shift})"))
    elif k == "mul32x16":
        if not 15 <= op.shift <= 45:
            raise ValueError(f"mul32x16 shift {op.shift} outside [15, 45]")
        if op.shift == 15:
            st.append((f"int32_t {op.dst.name}", ""))
            st.append((None, f"WMR_MUL32X16S({op.dst.name}, {op.a.name}, {_b(op)})"))
        else:
            st.append((f"const int32_t {op.dst.name}",
                       f"WMR_MUL32X16_RSHR({op.a.name}, {_b(op)}, {op.shift})"))
    elif k in ("min", "max"):
        # v = one term (any expression); then v = min/max(v, other), the other plain
        first, other = op.terms
        if not _plain(other) or (_plain(first) and first.val is None):
            first, other = other, first
        d = op.dst.name
        ct = op.dst.ctype
        sg, tc = _signed, _term_c
        if ct == "int16_t" and _term16_c(first) is not None and _term16_c(other) is not None:
            sg = lambda t: ("-" if t.neg else "") + _term16_c(t)
            tc = _term16_c
        if _plain(other):
            st.append((f"{ct} {d}", sg(first)))
        else:                               # neither plain: name the second one
            st.append((f"const {ct} {d}_b", sg(other)))
            st.append((f"{ct} {d}", sg(first)))
            other = None
        b = f"{d}_b" if other is None else tc(other)
        st.append((None, f"WMR_{k.upper()}_IN({d}, {b})"))
    elif k in ("sin", "cos"):
        st.append((f"const int32_t {op.dst.name}", f"wmr_{k}_q29({_signed(op.terms[0])})"))
    elif k == "store":
        t = op.terms[0]
        cast = "(int16_t)" if op.ctype == "int16_t" else ""
        dst = f"{op.arg}[{op.index}]"
        if op.ctype == "int16_t" and t.val is not None and not t.neg and (
                _term16_c(t) is not None or _fits(t, *C_RANGE[16])):
            v = _term16_c(t) if _term16_c(t) is not None else _to16(t)
            if _fits(t, op.lo, op.hi):      # proven in range: the clamp cannot act
                st.append((dst, v))
            else:                           # an int16 clamp
                o = f"o_{op.arg}_{op.index}"
                st.append((f"int16_t {o}", v))
                st.append((None, f"WMR_CLAMP_IN({o}, {c_int(op.lo)}, {c_int(op.hi)})"))
                st.append((dst, o))
        elif _fits(t, op.lo, op.hi):        # proven in range: the clamp cannot act
            st.append((dst, cast + _signed(t)))
        elif op.ctype == "int16_t" and _term16_c(t) is not None and not t.neg:
            o = f"o_{op.arg}_{op.index}"
            st.append((f"int16_t {o}", _term16_c(t)))
            st.append((None, f"WMR_CLAMP_IN({o}, {c_int(op.lo)}, {c_int(op.hi)})"))
            st.append((dst, o))
        else:
            o = f"o_{op.arg}_{op.index}"
            st.append((f"int32_t {o}", _signed(t)))
            st.append((None, f"WMR_CLAMP_IN({o}, {c_int(op.lo)}, {c_int(op.hi)})"))
            st.append((dst, cast + o))
    else:
        raise ValueError(f"unknown IR op {k}")
    return st


#: A value defined more than this many ops before its last use is declared WMR_TMP:
#: `static` on sdcc when WMR_STATIC_TEMPS is defined (off by default: it costs RAM).
LONG_LIVED_OPS = 12


def _long_lived(p: Program) -> set[str]:
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    for i, op in enumerate(p.ops):
        for t in op.terms:
            if t.val is not None:
                last[t.val.name] = i
        for v in (op.a, op.b):
            if v is not None:
                last[v.name] = i
        if op.dst is not None:
            first.setdefault(op.dst.name, i)
    return {n for n, i in first.items() if last.get(n, i) - i > LONG_LIVED_OPS}


def _with_tmp(statements: list[Stmt], names: set[str]) -> list[Stmt]:
    """Declarations of long-lived values as `WMR_TMP <type> name;` then an assignment."""
    out = []
    for lhs, rhs in statements:
        parts = lhs.split() if lhs else []
        if (len(parts) >= 2 and parts[-1].removesuffix("_p") in names
                and parts[-2] in ("int16_t", "int32_t")):
            out.append((f"WMR_TMP {parts[-2]} {parts[-1]}", ""))
            if rhs:
                out.append((parts[-1], rhs))
        else:
            out.append((lhs, rhs))
    return out


def _fn_context(p: Program) -> dict:
    args = []
    for a, is_out in [(a, False) for a in p.inputs] + [(a, True) for a in p.outputs]:
        base = f"WMR_{p.name}_{a.name}".upper()
        args.append({"name": a.name, "ctype": a.ctype, "size": a.size, "doc": a.doc,
                     "direction": "out" if is_out else "in ",
                     "len_macro": f"{base}_LEN",
                     "frac_macros": [{"name": f"{base}_FRAC_{i}", "value": f}
                                     for i, f in enumerate(a.frac)],
                     "elements": _elements(a, is_out)})
    k = p.stats["ir_kinds"]
    stats = dict(p.stats)
    stats["multiplies"] = k.get("mul16", 0) + k.get("mul32x16", 0)
    stats["kinds_text"] = ", ".join(f"{n} {kind}" for kind, n in k.items())
    return {"name": p.name, "c_symbol": p.c_symbol, "doc": p.doc or p.name,
            "inputs": p.inputs, "outputs": p.outputs, "args": args,
            "ops": [{"note": op.note,
                     "statements": _with_tmp(op_statements(op, p.name), _long_lived(p))}
                    for op in p.ops],
            "asm": asm16(p),
            "mul16k": any("WMR_MUL16K_RSHR" in rhs for op in p.ops
                          for _, rhs in op_statements(op, p.name)),
            "unused_inputs": p.unused_inputs, "stats": stats}


def _sincos_context() -> dict:
    t = sincos.TABLE
    if len(t) > 512:            # the C addresses it as 256 * (0 or 1) + a uint8_t offset
        raise ValueError(f"sin table of {len(t)} entries: at most 512 supported")
    return {"method": (f"{sincos.TABLE_LEN}-entry Q29 table of sin(i / 2^{sincos.STEP_BITS}) "
                       "with linear interpolation; reduction to [-pi, pi] by +-2 pi, fold to "
                       "[0, pi/2]; cos(a) = sin(a + pi/2)"),
            "max_abs_error": f"{up(sincos.SINCOS_ERR):.3g}",
            "pi": sincos.PI_Q, "two_pi": sincos.TWO_PI_Q, "half_pi": sincos.HALF_PI_Q,
            "index_shift": sincos.ANGLE_FRAC - sincos.STEP_BITS,
            "low_bits": sincos.ANGLE_FRAC - sincos.STEP_BITS - sincos.INTERP_BITS,
            "table": t, "rows": [[c_int(v) for v in t[i:i + 4]] for i in range(0, len(t), 4)]}


def manifest(robot_name: str, programs: list[Program], command: str) -> dict:
    fns = []
    for p in programs:
        def arg(a, is_out):
            d = {"name": a.name, "ctype": a.ctype, "frac_bits": list(a.frac),
                 "min": [float(Fraction(lo) / 2**f) for lo, f in zip(a.ilo, a.frac)],
                 "max": [float(Fraction(hi) / 2**f) for hi, f in zip(a.ihi, a.frac)],
                 "int_min": [int(lo) for lo in a.ilo], "int_max": [int(hi) for hi in a.ihi]}
            if is_out:
                d["max_abs_error"] = [up(e) for e in a.err]
            return d
        fns.append({"name": p.name, "c_symbol": p.c_symbol, "header": HEADER,
                    "inputs": [arg(a, False) for a in p.inputs],
                    "outputs": [arg(a, True) for a in p.outputs],
                    "ops": {"naive": p.stats["naive_ops"], "after_cse": p.stats["cse_ops"],
                            "ir": p.stats["ir_ops"], "ir_kinds": p.stats["ir_kinds"]}})
    return {"robot": robot_name, "generated_by": f"{command} (do not edit)",
            "sincos": {"method": _sincos_context()["method"],
                       "max_abs_error": up(sincos.SINCOS_ERR)},
            "functions": fns}


def render(robot_name: str, programs: list[Program], command: str) -> dict[str, str]:
    """All generated files as {file name: text}."""
    env = environment()
    kinds = {op.kind for p in programs for op in p.ops}
    ctx = {"robot": robot_name, "command": command,
           "functions": [_fn_context(p) for p in programs],
           "sincos": _sincos_context() if kinds & {"sin", "cos"} else None,
           "uses_sin": "sin" in kinds, "uses_cos": "cos" in kinds}
    files = {name: env.get_template(name + ".jinja").render(**ctx) for name in C_FILES}
    files[MANIFEST] = json.dumps(manifest(robot_name, programs, command), indent=1) + "\n"
    return files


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
        """FSR0 = address of byte `offset` of the array argument (its address is on the
        stack at FSR1 + 1 + 2k); reused when FSR0 is already there (POSTINC0 walks it)."""
        if self.fsr0 == (arg, offset):
            return
        k = self.args[arg]
        self.movlw(1 + 2 * k)
        self.i("MOVFF\t0xFE3, 0xFE9")          # PLUSW1 -> FSR0L
        self.movlw(2 + 2 * k)
        self.i("MOVFF\t0xFE3, 0xFEA")          # PLUSW1 -> FSR0H
        if offset:
            self.movlw(offset)
            self.i("ADDWF\t0xFE9, 1, 0")
            self.i("MOVLW\t0x00")
            self.i("ADDWFC\t0xFEA, 1, 0")
        self.fsr0 = (arg, offset)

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


def _asm_order(ops: list[Op]) -> list[Op]:
    """Loads first, grouped by argument in element order (FSR0 then walks each array), the
    rest in program order (every op is pure; loads stay before the stores)."""
    loads = sorted((op for op in ops if op.kind == "load"), key=lambda op: (op.arg, op.index))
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
    """{'symbol', 'bytes', 'lines'} of the PIC18 rendering of p, or None if p has an op
    outside the int16 subset."""
    if not _asm16_ok(p):
        return None
    a = _Asm(p)
    a.slot("_hb"), a.slot("_t"), a.slot("_p"), a.slot("_bsr")
    a.i(f"MOVFF\t0xFE0, {a.at('_bsr')}")          # save BSR
    a.i(f"BANKSEL\t{a.sym}")
    _asm_ops(a, _asm_order(p.ops))
    a.i(f"MOVFF\t{a.at('_bsr')}, 0xFE0")          # restore BSR
    a.lines.append("\tRETURN")
    a.lines += a.tail
    nbytes = 2 * len(set(a.slots.values()))
    if nbytes > 160:
        return None
    return {"symbol": a.sym[1:], "bytes": nbytes, "lines": a.lines}
