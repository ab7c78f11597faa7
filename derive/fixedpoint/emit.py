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
# Each op becomes one or more (left side, right side) pairs, printed by the template as
# `left = right;`. The helpers of wmr_fixed.h are macros (sdcc's pic16 port does not inline
# functions); an operand that a macro evaluates more than once is always a plain variable
# or a literal, so a shifted or negated term gets a named temporary first.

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


def _operand(t: Term, name: str, pre: list) -> str:
    """A plain C operand for t, naming a temporary `name` when t is not plain."""
    if _plain(t):
        return _term_c(t)
    pre.append((f"const int32_t {name}", _signed(t)))
    return name


def _b(op: Op) -> str:
    return c_int(op.blit) if op.b is None else op.b.name


def op_statements(op: Op) -> list[tuple[str, str]]:
    """The C of one IR op: [(left side, right side), ...]."""
    k, st = op.kind, []
    if k == "load":
        d = op.dst
        raw = f"{d.name}_in"
        st.append((f"const {d.ctype} {raw}", f"{op.arg}[{op.index}]"))
        st.append((f"const {d.ctype} {d.name}",
                   f"({d.ctype})WMR_CLAMP({raw}, {c_int(op.lo)}, {c_int(op.hi)})"))
    elif k == "add":
        first, *rest = op.terms
        expr = _signed(first) + "".join(f" {'-' if t.neg else '+'} {_term_c(t)}" for t in rest)
        st.append((f"const int32_t {op.dst.name}", expr))
    elif k == "narrow":
        t = op.terms[0]
        if _fits(t, *C_RANGE[16]):          # proven in range: saturation cannot act
            st.append((f"const int16_t {op.dst.name}", f"(int16_t){_signed(t)}"))
        else:
            x = _operand(t, f"{op.dst.name}_w", st)
            st.append((f"const int16_t {op.dst.name}", f"WMR_SAT16({x})"))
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
        a = _operand(op.terms[0], f"{op.dst.name}_a", st)
        b = _operand(op.terms[1], f"{op.dst.name}_b", st)
        st.append((f"const int32_t {op.dst.name}", f"WMR_{k.upper()}32({a}, {b})"))
    elif k in ("sin", "cos"):
        st.append((f"const int32_t {op.dst.name}", f"wmr_{k}_q29({_signed(op.terms[0])})"))
    elif k == "store":
        t = op.terms[0]
        cast = "(int16_t)" if op.ctype == "int16_t" else ""
        dst = f"{op.arg}[{op.index}]"
        if _fits(t, op.lo, op.hi):          # proven in range: the clamp cannot act
            st.append((dst, cast + _signed(t)))
        else:
            x = _operand(t, f"o_{op.arg}_{op.index}", st)
            st.append((dst, f"{cast}WMR_CLAMP({x}, {c_int(op.lo)}, {c_int(op.hi)})"))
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
