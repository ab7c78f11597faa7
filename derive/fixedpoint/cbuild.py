"""Build and run the generated C on the host: gcc + ctypes, the harness, Frama-C Eva.

Used by the tests and the benchmark; writes only into the folder it is given.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .emit import environment
from .ir import C_RANGE, Program

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Werror"]
SANITIZE = ["-fsanitize=undefined,address", "-fno-sanitize-recover=all", "-g", "-O1"]
_CT = {"int16_t": ctypes.c_int16, "int32_t": ctypes.c_int32}


def _gcc(args: list[str], cwd: Path) -> None:
    subprocess.run(["gcc", *args], check=True, cwd=cwd, capture_output=True, text=True)


def build_shared(c_dir: Path, build_dir: Path, flags=("-O2",)) -> Path:
    """Compile wmr_control.c into build_dir/libwmr.so with the strict warning flags."""
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    so = build_dir / "libwmr.so"
    _gcc([*STRICT, *flags, "-shared", "-fPIC", "-I", str(c_dir),
          str(Path(c_dir) / "wmr_control.c"), "-o", str(so)], cwd=build_dir)
    return so


def _render(template: str, programs: list[Program], out: Path, extra=None) -> Path:
    env = environment()
    fns = []
    for p in programs:
        ins = []
        for a in p.inputs:
            lo, hi = C_RANGE[a.bits]
            rng = (extra or {}).get("ranges", "container")
            eva = [{"lo": lo if rng == "container" else a.ilo[i],
                    "hi": hi if rng == "container" else a.ihi[i]} for i in range(a.size)]
            ins.append({"name": a.name, "ctype": a.ctype, "size": a.size, "eva": eva})
        outs = [{"name": a.name, "ctype": a.ctype, "size": a.size} for a in p.outputs]
        fns.append({"name": p.name, "c_symbol": p.c_symbol, "inputs": ins, "outputs": outs})
    text = env.get_template(template + ".jinja").render(
        functions=fns, command="derive.fixedpoint.cbuild (test support)")
    path = Path(out) / template
    path.write_text(text, encoding="utf-8")
    return path


def build_harness(c_dir: Path, programs: list[Program], build_dir: Path,
                  flags=("-O2",)) -> Path:
    """The stdin/stdout driver wmr_harness (eval and bench modes)."""
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    src = _render("wmr_harness.c", programs, build_dir)
    exe = build_dir / "wmr_harness"
    _gcc(["-std=c99", "-D_POSIX_C_SOURCE=199309L", "-Wall", "-Wextra", "-Werror",
          *STRICT[-2:-1], *flags, "-I", str(c_dir), str(src),
          str(Path(c_dir) / "wmr_control.c"), "-o", str(exe)], cwd=build_dir)
    return exe


def _vector_text(prog: Program, inputs: dict) -> str:
    n = len(next(iter(inputs.values())))
    rows = np.concatenate([np.asarray(inputs[a.name], dtype=np.int64).reshape(n, a.size)
                           for a in prog.inputs], axis=1)
    return f"{n}\n" + "\n".join(" ".join(map(str, r)) for r in rows.tolist()) + "\n"


SANITIZER_ENV = {"UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1",
                 "ASAN_OPTIONS": "halt_on_error=1"}


class SanitizerReport(RuntimeError):
    """The harness (built with SANITIZE) exited non-zero or wrote to stderr."""


def run_harness(exe: Path, prog: Program, inputs: dict, env=None, sanitized: bool = False) -> dict:
    """Evaluate prog's C on vectors through the harness; {output name: (n, len) int64}.

    With sanitized=True (a SANITIZE build), any exit status but 0 or any stderr output,
    i.e. any sanitizer report, raises SanitizerReport.
    """
    if sanitized:
        env = {**os.environ, **(env or {}), **SANITIZER_ENV}
    res = subprocess.run([str(exe), prog.name, "eval"], input=_vector_text(prog, inputs),
                         check=not sanitized, capture_output=True, text=True, env=env)
    if sanitized and (res.returncode != 0 or res.stderr):
        raise SanitizerReport(f"{prog.name}: exit {res.returncode}: {res.stderr[-2000:]}")
    vals = np.array([list(map(int, line.split())) for line in res.stdout.splitlines()],
                    dtype=np.int64)
    out, k = {}, 0
    for a in prog.outputs:
        out[a.name] = vals[:, k:k + a.size]
        k += a.size
    return out


def bench_harness(exe: Path, prog: Program, inputs: dict, repeats: int) -> float:
    """Nanoseconds per call of the compiled C (tight loop over the vectors)."""
    res = subprocess.run([str(exe), prog.name, "bench", str(repeats)],
                         input=_vector_text(prog, inputs), check=True, capture_output=True,
                         text=True)
    return float(res.stdout.strip())


class CLibrary:
    """ctypes view of a compiled wmr_control.c: call(prog, inputs) like model.evaluate."""

    def __init__(self, so: Path):
        self.lib = ctypes.CDLL(str(so))

    def call(self, prog: Program, inputs: dict) -> dict:
        fn = getattr(self.lib, prog.c_symbol)
        fn.restype = None
        n = len(next(iter(inputs.values())))
        ins = [(a, np.asarray(inputs[a.name], dtype=np.int64).reshape(n, a.size))
               for a in prog.inputs]
        outs = {a.name: np.zeros((n, a.size), dtype=np.int64) for a in prog.outputs}
        in_bufs = [(_CT[a.ctype] * a.size)() for a, _ in ins]
        out_bufs = [(_CT[a.ctype] * a.size)() for a in prog.outputs]
        for i in range(n):
            for buf, (a, arr) in zip(in_bufs, ins):
                buf[:] = arr[i].tolist()
            fn(*in_bufs, *out_bufs)
            for buf, a in zip(out_bufs, prog.outputs):
                outs[a.name][i] = list(buf)
        return outs


def frama_c_available() -> bool:
    return shutil.which("frama-c") is not None


@dataclass(frozen=True)
class EvaResult:
    """What one Eva run from a driver established, read from Frama-C's own reports.

    `coverage`: {function: (statements reached, statements)} for every function Eva
    reached (the Metrics plugin's -metrics-eva-cover over Eva's results);
    `non_terminating`: functions whose end Eva found unreachable. 0 alarms means
    something only when the law was reached, its statements were, and it returns:
    the alarms of code Eva never reaches are never counted.
    """

    alarms: int
    coverage: dict
    non_terminating: tuple
    log: str

    def unreached(self, c_symbol: str) -> list[str]:
        """Why the law c_symbol was not fully analysed (empty when it was)."""
        if c_symbol not in self.coverage:
            return [f"{c_symbol} never called from its driver"]
        why = []
        done, total = self.coverage[c_symbol]
        if done != total:
            why.append(f"{c_symbol}: {done} of {total} statements reached (dead code)")
        if self.non_terminating:
            why.append(f"NON TERMINATING: {', '.join(self.non_terminating)}")
        return why


def eva_file(sources: list[Path], main: str, machdep: str, cwd: Path,
             cpp_args: str = "") -> EvaResult:
    """Run Frama-C Eva from the entry point `main` over C sources; alarms and coverage."""
    cmd = ["frama-c", "-machdep", machdep, *([f"-cpp-extra-args={cpp_args}"] if cpp_args else []),
           "-eva", "-eva-precision", "3", "-main", main, *map(str, sources),
           "-then", "-metrics", "-metrics-eva-cover"]
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    log = r.stdout + r.stderr
    m = re.search(r"(\d+) alarms? generated", log)
    cov = {f: (int(a), int(b)) for f, a, b in
           re.findall(r"^\s*(\w+): (\d+) stmts out of (\d+)", log, re.M)}
    if r.returncode != 0 or m is None or main not in cov:
        raise RuntimeError(f"frama-c failed for {main} ({machdep}):\n{log[-3000:]}")
    nonterm = re.findall(r"Values at end of function (\w+):\s*\n\s*NON TERMINATING", log)
    if "NON TERMINATING" in log and not nonterm:
        nonterm = ["(a function Eva did not name)"]
    return EvaResult(int(m.group(1)), cov, tuple(nonterm), log)


def eva_run(c_dir: Path, programs: list[Program], work: Path, machdep: str,
            ranges: str = "container") -> dict[str, EvaResult]:
    """Run Frama-C Eva per function from its driver eva_<name>; {name: EvaResult}."""
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    drv = _render("wmr_eva.c", programs, work, {"ranges": ranges})
    return {p.name: eva_file([Path(c_dir) / "wmr_control.c", drv], f"eva_{p.name}", machdep,
                             work, "-I" + str(c_dir))
            for p in programs}


def eva_alarms(c_dir: Path, programs: list[Program], work: Path, machdep: str,
               ranges: str = "container") -> dict[str, tuple[int, str]]:
    """Run Frama-C Eva per function; {name: (number of alarms, log)}."""
    return {n: (e.alarms, e.log) for n, e in eva_run(c_dir, programs, work, machdep, ranges).items()}
