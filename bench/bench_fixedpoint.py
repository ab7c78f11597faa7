"""Benchmark of the fixed-point C: op counts (naive vs CSE vs IR), error bounds in LSB, and
evaluation speed of the compiled C against the CasADi twin, per call.

    python -m bench.bench_fixedpoint [ROBOT.toml]   ->  bench/results/fixedpoint.json

Speeds: "c_ns" is a tight C loop over 1000 in-range vectors (gcc -O2, host x86_64); "casadi_ns"
is one call of the twin's compiled virtual machine through casadi's Python API (what a
Python caller pays); "casadi_map_ns" is per evaluation of twin.map(1000) (the VM's own
speed, without Python overhead).
"""

from __future__ import annotations

import json
import platform
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from derive.fixedpoint import cbuild, render_robot, vectors  # noqa: E402
from wmrio.render import write_dir  # noqa: E402
from derive.robot import load_robot  # noqa: E402

RESULTS = ROOT / "bench" / "results" / "fixedpoint.json"


def _time_per_call(fn, n: int) -> float:
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e9


def run(robot_path: Path) -> dict:
    import casadi

    robot = load_robot(robot_path)
    programs, files = render_robot(robot)
    rng = np.random.default_rng(0)
    out = {"robot": robot.name, "host": platform.machine(), "python": platform.python_version(),
           "casadi": casadi.__version__, "functions": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_dir(files, tmp / "c")
        exe = cbuild.build_harness(tmp / "c", programs, tmp / "build", flags=("-O2",))
        for p in programs:
            vecs = vectors.random_inputs(p, 1000, rng)
            c_ns = min(cbuild.bench_harness(exe, p, vecs, repeats=200) for _ in range(3))
            twin = casadi.Function.load(str(ROOT / "generated" / robot.name / "casadi"
                                            / f"{p.name}.casadi"))
            real = vectors.to_real(p, vecs)
            one = [casadi.DM(real[a.name][0]) for a in p.inputs]
            casadi_ns = _time_per_call(lambda: twin(*one), 2000)
            mapped = twin.map(1000)
            batch = [casadi.DM(real[a.name].T) for a in p.inputs]
            casadi_map_ns = _time_per_call(lambda: mapped(*batch), 20) / 1000
            k = p.stats["ir_kinds"]
            out["functions"].append({
                "name": p.name,
                "ops_naive": p.stats["naive_ops"], "ops_after_cse": p.stats["cse_ops"],
                "cse_subexpressions": p.stats["cse_subexpressions"],
                "ir_ops": p.stats["ir_ops"], "ir_kinds": k,
                "multiplies_16x16": k.get("mul16", 0) + 2 * k.get("mul32x16", 0),
                "outputs": [{"name": a.name, "frac_bits": a.frac,
                             "max_abs_error": [float(e) for e in a.err],
                             "error_lsb": [round(float(e * Fraction(2) ** f), 3)
                                           for e, f in zip(a.err, a.frac)],
                             "error_pct_of_range": [round(float(100 * e * Fraction(2) ** f
                                                                / (hi - lo)), 4)
                                                    for e, f, lo, hi in zip(a.err, a.frac,
                                                                            a.ilo, a.ihi)]}
                            for a in p.outputs],
                "c_ns": round(c_ns, 2), "casadi_ns": round(casadi_ns, 1),
                "casadi_map_ns": round(casadi_map_ns, 2),
                "speedup_vs_casadi_call": round(casadi_ns / c_ns, 1),
                "speedup_vs_casadi_map": round(casadi_map_ns / c_ns, 1)})
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    robot = Path(argv[0]) if argv else ROOT / "robots" / "paper.toml"
    res = run(robot)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    for f in res["functions"]:
        errs = "; ".join(f"{o['name']} {o['error_lsb']} LSB" for o in f["outputs"])
        print(f"{f['name']:18s} ops {f['ops_naive']:4d} naive -> {f['ops_after_cse']:3d} CSE, "
              f"{f['ir_ops']:3d} IR ({f['multiplies_16x16']} 16x16 mults); C {f['c_ns']:7.1f} ns, "
              f"CasADi {f['casadi_ns']:8.0f} ns/call, {f['casadi_map_ns']:6.1f} ns mapped; {errs}")
    print(f"wrote {RESULTS.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
