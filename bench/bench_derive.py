"""Benchmark: `make derive` against SymPy's LagrangesMethod forming and solving the
same model (5 DOF: x, y, phi, theta_R, theta_L; constraints 1a, 1b, 2a), in one process.

Each side runs in a fresh interpreter (SymPy caches would otherwise favour the second);
medians of N runs, ratio ours / baseline. Writes bench/results/derive.json.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BASELINE = r'''
import time
t0 = time.perf_counter()
import sympy as sp
from sympy.physics.mechanics import dynamicsymbols, LagrangesMethod
x, y, phi, th1, th2 = dynamicsymbols("x y phi theta_1 theta_2")
xd, yd, pd, t1d, t2d = dynamicsymbols("x y phi theta_1 theta_2", 1)
M, I0, Iw, r, l, c, d = sp.symbols("M I_0 I_w r l c d", positive=True)
tR, tL = sp.symbols("tau_R tau_L")
t = dynamicsymbols._t
cx, cy = x - d * sp.sin(phi), y + d * sp.cos(phi)
T = (M * (sp.diff(cx, t)**2 + sp.diff(cy, t)**2) + (I0 - M * d**2) * pd**2
     + Iw * (t1d**2 + t2d**2)) / 2
con = [-xd * sp.sin(phi) + yd * sp.cos(phi) + l * pd - r * t1d,
       xd * sp.sin(phi) - yd * sp.cos(phi) + l * pd + r * t2d,
       xd * sp.cos(phi) + yd * sp.sin(phi)]
from sympy.physics.mechanics import ReferenceFrame
N = ReferenceFrame("N")
wheels = [N.orientnew(f"W{i}", "Axis", [q, N.z]) for i, q in ((1, th1), (2, th2))]
for w, qd in zip(wheels, (t1d, t2d)):
    w.set_ang_vel(N, qd * N.z)
# generalised forces on the wheel angles: motor torque minus viscous friction
forces = [(wheels[0], (tR - c * t1d) * N.z), (wheels[1], (tL - c * t2d) * N.z)]
lm = LagrangesMethod(T, [x, y, phi, th1, th2], nonhol_coneqs=con, forcelist=forces, frame=N)
lm.form_lagranges_equations()
rhs = lm.rhs()          # solve for qdot, qddot and the multipliers
print(time.perf_counter() - t0)
'''

OURS = r'''
import time, sys
t0 = time.perf_counter()
from derive.__main__ import build
build(sys.argv[1], __import__("pathlib").Path(sys.argv[2]))
print(time.perf_counter() - t0)
'''


def _run(code: str, *args: str) -> float:
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    return float(out.strip().splitlines()[-1])


def main(n: int = 3) -> dict:
    ours, base = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(n):   # interleaved, so load changes hit both sides alike
            base.append(_run(BASELINE))
            ours.append(_run(OURS, str(ROOT / "robots" / "paper.toml"), tmp))
    res = {"runs": n, "make_derive_s_median": statistics.median(ours),
           "lagranges_method_s_median": statistics.median(base),
           "ratio_median": statistics.median(o / b for o, b in zip(ours, base)),
           "ours_s": ours, "baseline_s": base,
           "note": "ours = full `python -m derive` work (all steps, all symbolic checks, CasADi "
                   "twins, report); baseline = LagrangesMethod forming and solving (rhs) the "
                   "5-DOF constrained model only, no checks."}
    out = ROOT / "bench" / "results" / "derive.json"
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return res


if __name__ == "__main__":
    main()
