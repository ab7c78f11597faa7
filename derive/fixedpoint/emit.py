"""The C backend and the manifest: an IR Program list -> generated/<robot>/c/.

Each IR op becomes typed statements (`op_statements`, nodes of `sympy.codegen.ast` and of
cprinter), printed by `cprinter.WmrCPrinter`; the PIC18 assembly of the laws comes
from asm16.py and asm32.py. Every file is rendered through the one jinja environment of wmrio.render
(templates named after the file they produce); the templates only loop over what Python
computed. The manifest is json.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import jinja2
from sympy import Integer, Symbol
from sympy.codegen.ast import Declaration, Variable, int16, int32, none

from wmrio.render import diff_dir, environment as render_env, write_dir  # noqa: F401 (re-exported)

from . import sincos
from .asm16 import asm16
from .cprinter import (Cast, Negate, SignedSum, assign, c_int, call, declare, element,
                       print_statements, wmr_tmp)
from .ir import C_RANGE, Op, Program, Term, fits, pos_first

TEMPLATE_DIR = Path(__file__).parent / "templates"
C_FILES = ("wmr_control.h", "wmr_control.c", "wmr_fixed.h", "wmr_asm16.h")
MANIFEST = "manifest.json"
HEADER = "wmr_control.h"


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
# Each op becomes one or more typed statements (cprinter: Declaration, Assignment, or a call
# of a statement macro), printed by cprinter.WmrCPrinter. The helpers of wmr_fixed.h are
# macros (sdcc's pic16 port does not inline functions). An operand that a macro evaluates
# more than once is always a plain variable or a literal; clamps, min and max are
# statements on a local (`v = x; WMR_CLAMP_IN(v, lo, hi);`), which sdcc compiles to fewer
# moves than ?:.

def _name(v) -> Symbol:
    return Symbol(v.name)


def _term_c(t: Term):
    """A term as an int32 C expression (without its sign)."""
    if t.val is None:
        return Integer(t.lit)
    if t.shift > 0:
        return call("WMR_RSHR32", _name(t.val), t.shift)
    if t.shift < 0:
        return call("WMR_SHL32", _name(t.val), -t.shift)
    if t.val.bits == 16:
        return Cast(int32, _name(t.val))
    return _name(t.val)


def _to16(t: Term):
    """An int32 term proven to fit int16, as an int16 C expression (without its sign).
    A rounding shift by 9..31 goes through WMR_RSHR32_TO16 (a byte-aligned form on sdcc)."""
    if t.val is not None and t.val.bits == 32 and 9 <= t.shift <= 31:
        return call("WMR_RSHR32_TO16", _name(t.val), t.shift)
    return Cast(int16, _term_c(t))


def _plain(t: Term) -> bool:
    return t.val is None or (t.shift == 0 and not t.neg)


def _signed(t: Term):
    return Negate(_term_c(t)) if t.neg else _term_c(t)


def _pow2(op: Op) -> int | None:
    """p if the constant operand is 2^p (p >= 0), else None."""
    if op.b is not None or op.blit <= 0 or op.blit & (op.blit - 1):
        return None
    return op.blit.bit_length() - 1


def _b(op: Op):
    return Integer(op.blit) if op.b is None else _name(op.b)


def _term16_c(t: Term):
    """A term as an int16 C expression (without its sign), if it is one without int32
    arithmetic: an int16 value as it is, or shifted left exactly; None otherwise."""
    if t.val is None:
        return Integer(t.lit) if -32767 <= t.lit <= 32767 else None
    if t.val.bits != 16:
        return None
    if t.shift > 0:     # rounding shift in int: x + 2^(s-1) must fit int16
        ok = t.shift <= 14 and t.val.ihi + (1 << (t.shift - 1)) <= 32767
        return call("WMR_RSHR16", _name(t.val), t.shift) if ok else None
    return _name(t.val) if t.shift == 0 else call("WMR_SHL16", _name(t.val), -t.shift)


def _sum(terms, part) -> SignedSum:
    """The C sum of the terms in their order, each printed by `part` (without its sign)."""
    return SignedSum([Negate(part(t)) if t.neg else part(t) for t in terms])


def _sum16(terms) -> SignedSum | None:
    """An int16 sum (all terms int16, the sum proven to fit int16, so the C int arithmetic
    cannot overflow whatever the width of int), or None."""
    if any(_term16_c(t) is None for t in terms):
        return None
    return _sum(terms, _term16_c)


def is_mul16k(op: Op) -> bool:
    """A constant int16 product rounded to int16 that PIC18 inlines (WMR_MUL16K_RSHR)."""
    return (op.kind == "mul16" and op.dst.bits == 16 and _pow2_cheap(op) is None
            and op.b is None and 0 < op.blit <= 32767 and 9 <= op.shift <= 23)


def _pow2_cheap(op: Op) -> int | None:
    """p if the product is a shift of a by p (no multiply), else None."""
    p = _pow2(op)
    return p if p is not None and op.shift - p <= 30 else None


def _prod(d: str) -> str:
    """The name of the unshifted product of value d."""
    return f"{d}_p"


def op_statements(op: Op, fn: str = "") -> list:
    """The C of one IR op as typed statements. `fn` names the law (the scratch block of
    its inline constant products)."""
    k, st = op.kind, []
    if k == "load":
        d = op.dst
        st.append(declare(d.name, d.ctype, element(op.arg, op.index)))
        st.append(call("WMR_CLAMP_IN", _name(d), op.lo, op.hi))
    elif k == "add" and op.dst.bits == 16:
        expr = _sum16(pos_first(op.terms, 16))
        if expr is None:                    # int32 terms: sum in int32, proven to fit int16
            expr = _sum(op.terms, _term_c)
        st.append(declare(op.dst.name, "int16_t", Cast(int16, expr), const=True))
    elif k == "add":
        st.append(declare(op.dst.name, "int32_t", _sum(pos_first(op.terms, 32), _term_c),
                          const=True))
    elif k == "narrow":
        t = op.terms[0]
        if fits(t, *C_RANGE[16]) and not t.neg:     # proven in range: saturation cannot act
            st.append(declare(op.dst.name, "int16_t", _to16(t), const=True))
        elif fits(t, *C_RANGE[16]):
            st.append(declare(op.dst.name, "int16_t", Cast(int16, _signed(t)), const=True))
        else:
            w = f"{op.dst.name}_w"
            st.append(declare(w, "int32_t", _signed(t)))
            st.append(call("WMR_CLAMP_IN", Symbol(w), Symbol("INT16_MIN"), Symbol("INT16_MAX")))
            st.append(declare(op.dst.name, "int16_t", Cast(int16, Symbol(w)), const=True))
    elif k in ("mul16", "mul32x16") and _pow2_cheap(op) is not None:
        # a * 2^p, rounded by 2^shift: the same integer as the product, without a multiply
        st.append(declare(op.dst.name, "int32_t",
                          _term_c(Term(op.a, shift=op.shift - _pow2(op))), const=True))
    elif is_mul16k(op):
        # constant product rounded to int16: inline on PIC18 (WMR_MUL16K_RSHR)
        st.append(declare(op.dst.name, "int16_t"))
        st.append(call("WMR_MUL16K_RSHR", Symbol(fn), _name(op.dst), _name(op.a), op.blit,
                       op.shift))
    elif k == "mul16" and op.dst.bits == 16:
        prod = call("wmr_mul16x16_32", _name(op.a), _b(op))
        st.append(declare(op.dst.name, "int16_t", Cast(int16, call("WMR_RSHR32", prod, op.shift)),
                          const=True))
    elif k == "mul16":
        # a statement (WMR_MUL16S: on PIC18 the operands go through a scratch block)
        d = op.dst.name
        p = _prod(d) if op.shift > 0 else d
        st.append(declare(p, "int32_t"))
        st.append(call("WMR_MUL16S", Symbol(p), _name(op.a), _b(op)))
        if op.shift > 0:
            st.append(declare(d, "int32_t", call("WMR_RSHR32", Symbol(p), op.shift), const=True))
    elif k == "mul32x16":
        if not 15 <= op.shift <= 45:
            raise ValueError(f"mul32x16 shift {op.shift} outside [15, 45]")
        if op.shift == 15:
            st.append(declare(op.dst.name, "int32_t"))
            st.append(call("WMR_MUL32X16S", _name(op.dst), _name(op.a), _b(op)))
        else:
            st.append(declare(op.dst.name, "int32_t",
                              call("WMR_MUL32X16_RSHR", _name(op.a), _b(op), op.shift),
                              const=True))
    elif k in ("min", "max"):
        # v = one term (any expression); then v = min/max(v, other), the other plain
        first, other = op.terms
        if not _plain(other) or (_plain(first) and first.val is None):
            first, other = other, first
        d = op.dst.name
        ct = op.dst.ctype
        part = _term_c
        if ct == "int16_t" and _term16_c(first) is not None and _term16_c(other) is not None:
            part = _term16_c

        def sg(t):
            return Negate(part(t)) if t.neg else part(t)

        if _plain(other):
            st.append(declare(d, ct, sg(first)))
            b = part(other)
        else:                               # neither plain: name the second one
            st.append(declare(f"{d}_b", ct, sg(other), const=True))
            st.append(declare(d, ct, sg(first)))
            b = Symbol(f"{d}_b")
        st.append(call(f"WMR_{k.upper()}_IN", Symbol(d), b))
    elif k in ("sin", "cos"):
        st.append(declare(op.dst.name, "int32_t", call(f"wmr_{k}_q29", _signed(op.terms[0])),
                          const=True))
    elif k == "store":
        t = op.terms[0]
        dst = element(op.arg, op.index)
        o = f"o_{op.arg}_{op.index}"
        if op.ctype == "int16_t" and t.val is not None and not t.neg and (
                _term16_c(t) is not None or fits(t, *C_RANGE[16])):
            v = _term16_c(t) if _term16_c(t) is not None else _to16(t)
            if fits(t, op.lo, op.hi):       # proven in range: the clamp cannot act
                st.append(assign(dst, v))
            else:                           # an int16 clamp
                st += [declare(o, "int16_t", v), call("WMR_CLAMP_IN", Symbol(o), op.lo, op.hi),
                       assign(dst, Symbol(o))]
        elif fits(t, op.lo, op.hi):         # proven in range: the clamp cannot act
            v = _signed(t)
            st.append(assign(dst, Cast(int16, v) if op.ctype == "int16_t" else v))
        elif op.ctype == "int16_t" and _term16_c(t) is not None and not t.neg:
            st += [declare(o, "int16_t", _term16_c(t)),
                   call("WMR_CLAMP_IN", Symbol(o), op.lo, op.hi), assign(dst, Symbol(o))]
        else:
            st += [declare(o, "int32_t", _signed(t)),
                   call("WMR_CLAMP_IN", Symbol(o), op.lo, op.hi),
                   assign(dst, Cast(int16, Symbol(o)) if op.ctype == "int16_t" else Symbol(o))]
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


def _with_tmp(statements: list, op: Op, names: set[str]) -> list:
    """The declaration of a long-lived op value (or of its unshifted product) as
    `WMR_TMP <type> name;` then, if it had a value, an assignment."""
    if op.dst is None or op.dst.name not in names:
        return statements
    mine = {op.dst.name, _prod(op.dst.name)}
    out = []
    for s in statements:
        if isinstance(s, Declaration) and s.variable.symbol.name in mine:
            v = s.variable
            out.append(Declaration(Variable(v.symbol, type=v.type, attrs=[wmr_tmp])))
            if v.value != none:      # sympy.codegen.ast.none: no value
                out.append(assign(v.symbol, v.value))
        else:
            out.append(s)
    return out


def _fn_context(p: Program) -> dict:
    tmp = _long_lived(p)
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
                     "lines": print_statements(_with_tmp(op_statements(op, p.name), op, tmp))}
                    for op in p.ops],
            "asm": asm16(p),
            "mul16k": any(is_mul16k(op) for op in p.ops),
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
    ctx["asm_names"] = [f["name"] for f in ctx["functions"] if f["asm"]]
    ctx["any_asm"] = bool(ctx["asm_names"])
    files = {name: env.get_template(name + ".jinja").render(**ctx) for name in C_FILES}
    files[MANIFEST] = json.dumps(manifest(robot_name, programs, command), indent=1) + "\n"
    return files
