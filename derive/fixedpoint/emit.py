"""Render an IR Program list into generated/<robot>/c/: C via jinja, manifest via json.

One jinja Environment (StrictUndefined, trim_blocks, lstrip_blocks, keep_trailing_newline);
templates are named after the file they produce. Python computes every value the templates
print; the templates only loop and pick a line shape per IR op kind.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from fractions import Fraction
from pathlib import Path

import jinja2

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
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATE_DIR)),
                             undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True, keep_trailing_newline=True,
                             autoescape=False)
    env.filters["c_int"] = c_int
    return env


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


def op_statements(op: Op) -> list[Stmt]:
    """The C of one IR op: [(left side or None, right side), ...]."""
    k, st = op.kind, []
    if k == "load":
        d = op.dst
        st.append((f"{d.ctype} {d.name}", f"{op.arg}[{op.index}]"))
        st.append((None, f"WMR_CLAMP_IN({d.name}, {c_int(op.lo)}, {c_int(op.hi)})"))
    elif k == "add":
        first, *rest = op.terms
        expr = _signed(first) + "".join(f" {'-' if t.neg else '+'} {_term_c(t)}" for t in rest)
        st.append((f"const int32_t {op.dst.name}", expr))
    elif k == "narrow":
        t = op.terms[0]
        if _fits(t, *C_RANGE[16]):          # proven in range: saturation cannot act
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
    elif k == "mul16":
        prod = f"wmr_mul16x16_32({op.a.name}, {_b(op)})"
        st.append((f"const int32_t {op.dst.name}",
                   f"WMR_RSHR32({prod}, {op.shift})" if op.shift > 0 else prod))
    elif k == "mul32x16":
        if not 15 <= op.shift <= 45:
            raise ValueError(f"mul32x16 shift {op.shift} outside [15, 45]")
        expr = (f"WMR_MUL32X16_RSHR15({op.a.name}, {_b(op)})" if op.shift == 15 else
                f"WMR_MUL32X16_RSHR({op.a.name}, {_b(op)}, {op.shift})")
        st.append((f"const int32_t {op.dst.name}", expr))
    elif k in ("min", "max"):
        # v = one term (any expression); then v = min/max(v, other), the other plain
        first, other = op.terms
        if not _plain(other) or (_plain(first) and first.val is None):
            first, other = other, first
        d = op.dst.name
        if _plain(other):
            st.append((f"int32_t {d}", _signed(first)))
        else:                               # neither plain: name the second one
            st.append((f"const int32_t {d}_b", _signed(other)))
            st.append((f"int32_t {d}", _signed(first)))
            other = None
        b = f"{d}_b" if other is None else _term_c(other)
        st.append((None, f"WMR_{k.upper()}_IN({d}, {b})"))
    elif k in ("sin", "cos"):
        st.append((f"const int32_t {op.dst.name}", f"wmr_{k}_q29({_signed(op.terms[0])})"))
    elif k == "store":
        t = op.terms[0]
        cast = "(int16_t)" if op.ctype == "int16_t" else ""
        dst = f"{op.arg}[{op.index}]"
        if _fits(t, op.lo, op.hi):          # proven in range: the clamp cannot act
            st.append((dst, cast + _signed(t)))
        else:
            o = f"o_{op.arg}_{op.index}"
            st.append((f"int32_t {o}", _signed(t)))
            st.append((None, f"WMR_CLAMP_IN({o}, {c_int(op.lo)}, {c_int(op.hi)})"))
            st.append((dst, cast + o))
    else:
        raise ValueError(f"unknown IR op {k}")
    return st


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
            "ops": [{"note": op.note, "statements": op_statements(op)} for op in p.ops],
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
                 "max": [float(Fraction(hi) / 2**f) for hi, f in zip(a.ihi, a.frac)]}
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


def write_dir(files: dict[str, str], out: Path) -> None:
    """Write `files` as the whole content of `out`, atomically (stale files vanish)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        os.chmod(tmp, 0o755)
        old = None
        if out.exists():
            old = out.with_name(f".{out.name}.old.{os.getpid()}")
            os.replace(out, old)
        os.replace(tmp, out)
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def diff_dir(files: dict[str, str], out: Path) -> str | None:
    """None if `out` holds exactly `files`, else a one-line description of a difference."""
    out = Path(out)
    if not out.is_dir():
        return f"{out}: missing"
    have = {p.name for p in out.iterdir() if p.is_file()}
    for name in sorted(set(files) | have):
        if name not in have:
            return f"{out / name}: missing"
        if name not in files:
            return f"{out / name}: stale file (not generated any more)"
        if (out / name).read_text(encoding="utf-8") != files[name]:
            return f"{out / name}: differs from a fresh generation"
    return None
