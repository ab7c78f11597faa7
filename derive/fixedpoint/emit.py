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
from .ir import Program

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
            "inputs": p.inputs, "outputs": p.outputs, "args": args, "ops": p.ops,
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
