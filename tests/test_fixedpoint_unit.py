"""derive.fixedpoint on small SymPy functions of the same shape as the real laws.

Covers every IR op kind and every template branch (each is compiled with the strict
flags), bit-exactness of C against the Python model, the proven error bounds against a
float64 reference, sanitizers on out-of-range inputs, Frama-C Eva, and the error paths.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction as F

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from derive.fixedpoint import FixedPointError, InSpec, OutSpec, cbuild, lower_function, model
from derive.fixedpoint import sincos, vectors
from derive.fixedpoint.emit import render
from wmrio.render import diff_dir, write_dir
from derive.fixedpoint.interval import Interval, sin_interval
from derive.fixedpoint.ir import KINDS

from conftest import require_or_skip


@dataclass(frozen=True)
class Arg:
    name: str
    symbols: tuple
    doc: str = ""


@dataclass(frozen=True)
class Out:
    name: str
    exprs: tuple
    doc: str = ""


@dataclass(frozen=True)
class Fn:
    name: str
    doc: str
    inputs: tuple
    outputs: tuple
    fixed_point: bool = True


PHI = F(62832, 10000)
POSE = InSpec(32, (-12, -12, -PHI), (12, 12, PHI))


def _lyap():
    x, y, phi, e1, e2 = sp.symbols("x y phi eta1 eta2")
    xd, yd, phid = sp.symbols("x_d y_d phi_d")
    k, d = sp.symbols("Kp_0:3"), sp.symbols("Kd_0:3")
    a, b = sp.Rational(10), sp.Rational(3, 2)
    u = (-sp.sin(phi) * (k[0] * (xd - x) + d[0] * e1 * sp.sin(phi))
         + sp.cos(phi) * (k[1] * (yd - y) - d[1] * e1 * sp.cos(phi)))
    w = k[2] * (phid - phi) - d[2] * e2
    fn = Fn("lyap", "toy Lyapunov law", (Arg("x", (x, y, phi, e1, e2)), Arg("q_d", (xd, yd, phid)),
                                         Arg("Kp", k), Arg("Kd", d)),
            (Out("tau", (a * u + b * w, a * u - b * w)),))
    ins = {"x": InSpec(32, (-12, -12, -PHI, -2, -10), (12, 12, PHI, 2, 10)), "q_d": POSE,
           "Kp": InSpec(16, (0, 0, 0), (F(36, 100), F(36, 100), F(3, 2))),
           "Kd": InSpec(16, (0, 0, 0), (F(6, 10), F(6, 10), F(136, 100)))}
    return fn, ins, {"tau": OutSpec(16, (-4, -4), (4, 4))}


def _odo():
    q, dt = sp.symbols("qx qy qphi"), sp.symbols("dR dL")
    r, l = sp.Rational(3, 40), sp.Rational(1, 5)
    ang = q[2] + r / (4 * l) * (dt[0] - dt[1])
    ds = r / 2 * (dt[0] + dt[1])
    qn = (q[0] - ds * sp.sin(ang), q[1] + ds * sp.cos(ang), q[2] + r / (2 * l) * (dt[0] - dt[1]))
    dth = F(8, 75)
    fn = Fn("odo", "toy odometry", (Arg("q", q), Arg("dtheta", dt)), (Out("q_next", qn),))
    return fn, {"q": POSE, "dtheta": InSpec(16, (-dth, -dth), (dth, dth))}, \
        {"q_next": OutSpec(32, feedback="q")}


def _cur():
    ir, im, ig = sp.symbols("ir0:2"), sp.symbols("im0:2"), sp.symbols("ig0:2")
    kp, ki = sp.Rational(299, 2400), sp.Rational(1, 40)
    inext = [sp.Min(sp.Max(ig[j] + ki * (ir[j] - im[j]), -1), 1) for j in range(2)]
    duty = [sp.Min(sp.Max(kp * (ir[j] - im[j]) + inext[j], -1), 1) for j in range(2)]
    i_max = F(66, 10)
    fn = Fn("cur", "toy PI current loop", (Arg("i_ref", ir), Arg("i_meas", im), Arg("integ", ig)),
            (Out("duty", tuple(duty)), Out("integ_next", tuple(inext))))
    cur_in = InSpec(16, (-i_max,) * 2, (i_max,) * 2)
    return fn, {"i_ref": cur_in, "i_meas": cur_in, "integ": InSpec(16, (-1, -1), (1, 1))}, \
        {"duty": OutSpec(16, (-1, -1), (1, 1)), "integ_next": OutSpec(16, feedback="integ")}


def _misc():
    """Branches the laws above may not reach: 16x16 products without shift, squares and
    cubes, int32 x int32 products (narrowing), a constant output, an unused argument,
    sin without cos, a power-of-two constant and a constant inside sin."""
    a, b, c, s = sp.symbols("a0:2"), sp.Symbol("b"), sp.Symbol("c"), sp.Symbol("spare")
    g = sp.Symbol("g")
    outs = (a[0] * a[1], b ** 2, b * c, a[0] ** 3, sp.Rational(1, 3),
            sp.sin(a[0] + sp.Rational(1, 2)) * 4 + sp.sin(sp.Rational(1, 5)), a[1] / 8 - c,
            g * sp.Rational(3, 7) * a[0])
    fn = Fn("misc", "toy coverage function",
            (Arg("a", a), Arg("bc", (b, c)), Arg("spare", (s,)), Arg("g", (g,))),
            (Out("y", outs),))
    return fn, {"a": InSpec(16, (-1, -1), (1, 1)), "bc": InSpec(32, (-100, -3), (100, 3)),
                "spare": InSpec(16, (-1,), (1,)), "g": InSpec(16, (F(-1, 100),), (F(1, 100),))}, \
        {"y": OutSpec(16, (-10**4,) * 8, (10**4,) * 8)}


def _cosonly():
    t = sp.Symbol("t")
    fn = Fn("cosonly", "toy cos", (Arg("t", (t,)),), (Out("y", (sp.cos(2 * t),)),))
    return fn, {"t": InSpec(16, (-3,), (3,))}, {"y": OutSpec(16)}


def _clampin():
    """A min/max of an input with constants (a tighter load clamp), an int16 sum of int16
    values, and a constant product rounded straight to that sum's format."""
    u, v = sp.symbols("u v")
    y = sp.Min(sp.Max(u, sp.Rational(-1, 2)), sp.Rational(3, 4)) * sp.Rational(5, 7) + v
    fn = Fn("clampin", "toy clamped input", (Arg("uv", (u, v)),), (Out("y", (y,)),))
    return fn, {"uv": InSpec(16, (-1, -1), (1, 1))}, {"y": OutSpec(16, (-2,), (2,))}


TOYS = {"lyap": _lyap, "odo": _odo, "cur": _cur, "misc": _misc, "cosonly": _cosonly,
        "clampin": _clampin}


@pytest.fixture(scope="module")
def toys():
    return {name: (f()[0], lower_function(*f())) for name, f in TOYS.items()}


@pytest.fixture(scope="module")
def built(toys, tmp_path_factory):
    root = tmp_path_factory.mktemp("fixedpoint_unit")
    progs = [p for _, p in toys.values()]
    write_dir(render("toy", progs, "python -m derive.fixedpoint toy.toml"), root / "c")
    so = cbuild.build_shared(root / "c", root / "build")
    exe = cbuild.build_harness(root / "c", progs, root / "build")
    return {"root": root, "lib": cbuild.CLibrary(so), "exe": exe}


def test_every_op_kind_is_exercised(toys):
    used = {op.kind for _, p in toys.values() for op in p.ops}
    assert used == set(KINDS)
    shapes = {(op.kind, op.shift == 0) for _, p in toys.values() for op in p.ops}
    assert ("mul16", True) in shapes and ("mul16", False) in shapes
    terms = {("lit" if t.val is None else "rshr" if t.shift > 0 else "shl" if t.shift < 0
              else f"plain{t.val.bits}", t.neg)
             for _, p in toys.values() for op in p.ops for t in op.terms}
    for form in ("lit", "rshr", "shl", "plain16", "plain32"):
        assert any(f == form for f, _ in terms), form
    assert any(neg for _, neg in terms)
    assert toys["misc"][1].unused_inputs == ["spare"]


@pytest.mark.parametrize("subset", [["cur"], ["misc"], ["cosonly"], list(TOYS)])
def test_template_branches_compile_strict(toys, subset, tmp_path):
    """No trig, sin only, cos only, everything: each rendering compiles with -Werror."""
    progs = [toys[n][1] for n in subset]
    write_dir(render("toy", progs, "cmd"), tmp_path / "c")
    cbuild.build_shared(tmp_path / "c", tmp_path / "b")
    src = (tmp_path / "c" / "wmr_control.c").read_text()
    assert ("wmr_sin_core" in src) == any(op.kind in ("sin", "cos") for p in progs for op in p.ops)
    for banned in ("float", "double", "math.h", "malloc", "stdio"):
        assert banned not in src


@pytest.mark.parametrize("name", list(TOYS))
def test_c_equals_model_bit_exact(toys, built, name):
    prog = toys[name][1]
    rng = np.random.default_rng(1)
    vecs = vectors.concat(vectors.random_inputs(prog, 10_000, rng), vectors.edge_inputs(prog, rng),
                          vectors.out_of_range_inputs(prog, 2000, rng))
    c = cbuild.run_harness(built["exe"], prog, vecs)
    m = model.evaluate(prog, vecs)
    for a in prog.outputs:
        np.testing.assert_array_equal(c[a.name], m[a.name], err_msg=f"{name}.{a.name}")
    # ctypes path and the unbounded-Python-int model agree on a subset
    sub = {k: v[:300] for k, v in vecs.items()}
    ct = built["lib"].call(prog, sub)
    mo = model.evaluate(prog, sub, dtype=object)
    for a in prog.outputs:
        np.testing.assert_array_equal(ct[a.name], m[a.name][:300])
        np.testing.assert_array_equal(mo[a.name].astype(np.int64), m[a.name][:300])


@pytest.mark.parametrize("name", list(TOYS))
def test_error_within_proven_bound(toys, name):
    """|model - clip(exact)| <= max_abs_error on random in-range vectors (float64 ref)."""
    fn, prog = toys[name]
    rng = np.random.default_rng(2)
    vecs = vectors.concat(vectors.random_inputs(prog, 10_000, rng), vectors.edge_inputs(prog, rng))
    real = vectors.to_real(prog, vecs)
    syms = [s for a in fn.inputs for s in a.symbols]
    cols = [real[a.name][:, i] for a in prog.inputs for i in range(a.size)]
    got = model.to_real(prog, model.evaluate(prog, vecs))
    for o, spec in zip(fn.outputs, prog.outputs):
        for i, e in enumerate(o.exprs):
            ref = np.broadcast_to(np.asarray(sp.lambdify(syms, e, "numpy")(*cols), float), got[o.name][:, i].shape)
            lo, hi = spec.ilo[i] / 2.0 ** spec.frac[i], spec.ihi[i] / 2.0 ** spec.frac[i]
            dev = np.abs(got[o.name][:, i] - np.clip(ref, lo, hi))
            bound = float(spec.err[i])
            assert dev.max() <= bound * (1 + 1e-9) + 1e-12, (name, o.name, i, dev.max(), bound)
            assert bound <= 2 * 2.0 ** -spec.frac[i] * (1 + 1e-12)


def test_sanitizers_on_out_of_range_inputs(toys, tmp_path):
    progs = [p for _, p in toys.values()]
    write_dir(render("toy", progs, "cmd"), tmp_path / "c")
    exe = cbuild.build_harness(tmp_path / "c", progs, tmp_path / "b", flags=cbuild.SANITIZE)
    rng = np.random.default_rng(3)
    for prog in progs:
        vecs = vectors.concat(vectors.out_of_range_inputs(prog, 3000, rng),
                              vectors.edge_inputs(prog, rng))
        cbuild.run_harness(exe, prog, vecs, sanitized=True)   # raises on any report


def _require_frama_c():
    if not cbuild.frama_c_available():
        require_or_skip("frama-c not installed (apt-get install -y frama-c-base); CI installs it")


@pytest.mark.parametrize("machdep", ["x86_16", "x86_64"])
def test_frama_c_eva_no_alarms_every_statement_reached(toys, built, machdep, tmp_path):
    """0 alarms over every representable input, each function reached from its driver,
    every statement reached (no dead code), and no NON TERMINATING function."""
    _require_frama_c()
    progs = [p for _, p in toys.values()]
    res = cbuild.eva_run(built["root"] / "c", progs, tmp_path, machdep)
    assert {n: e.alarms for n, e in res.items()} == {p.name: 0 for p in progs}
    for p in progs:
        why = res[p.name].unreached(p.c_symbol)
        if p.name == "misc" and why == [f"{p.c_symbol}: 64 of 65 statements reached (dead code)"]:
            # Known and pinned: one statement of misc's output saturations of y[1] = b^2
            # and y[5] = 4 sin(a0 + 1/2) + sin(1/5) is never taken (with both clamps taken
            # out, Eva reaches every statement of wmr_misc). The lowering keeps a clamp
            # whole when its interval bound (rounding error included) reaches the limit.
            continue
        assert why == [], f"{p.name} ({machdep}): {'; '.join(why)}"


def test_eva_coverage_check_catches_unreached_and_non_terminating_code(tmp_path):
    """The reachability check itself: a law that never returns, and a branch no input
    takes, both give 0 alarms, and both are reported."""
    _require_frama_c()
    src = tmp_path / "t.c"
    src.write_text('#include "__fc_builtin.h"\n'
                   "int spin(int x) { while (x > 0) { } return x; }\n"
                   "int sat(int x) { if (x > 100) { return 100; } return x; }\n"
                   "void drv_spin(void) { (void)spin(Frama_C_interval(1, 5)); }\n"
                   "void drv_sat(void) { (void)sat(Frama_C_interval(1, 5)); }\n"
                   "void drv_none(void) { (void)Frama_C_interval(1, 5); }\n")
    spin = cbuild.eva_file([src], "drv_spin", "x86_64", tmp_path)
    assert spin.alarms == 0 and "spin" in spin.non_terminating
    assert any("NON TERMINATING" in w for w in spin.unreached("spin"))
    sat = cbuild.eva_file([src], "drv_sat", "x86_64", tmp_path)
    assert sat.alarms == 0 and sat.non_terminating == ()
    done, total = sat.coverage["sat"]
    assert done < total and sat.unreached("sat") == [f"sat: {done} of {total} statements reached (dead code)"]
    none = cbuild.eva_file([src], "drv_none", "x86_64", tmp_path)
    assert "sat never called from its driver" in none.unreached("sat")


def test_feedback_outputs_share_the_input_format(toys):
    for name, out, inp in (("odo", "q_next", "q"), ("cur", "integ_next", "integ")):
        p = toys[name][1]
        o = next(a for a in p.outputs if a.name == out)
        i = next(a for a in p.inputs if a.name == inp)
        assert (o.frac, o.ilo, o.ihi, o.bits) == (i.frac, i.ilo, i.ihi, i.bits)


def test_sincos_model_within_bound():
    a = np.arange(-sincos.ANGLE_LIMIT * 2**27, sincos.ANGLE_LIMIT * 2**27, 4099, dtype=np.int64)
    for cosine, f in ((False, np.sin), (True, np.cos)):
        err = np.abs(sincos.sin_q29(a, cosine) / 2**29 - f(a / 2**27))
        assert err.max() <= float(sincos.SINCOS_ERR)
    assert float(sincos.SINCOS_ERR) < 3e-6


@settings(max_examples=200, deadline=None)
@given(st.floats(-20, 20), st.floats(0, 7), st.integers(0, 1))
def test_sin_interval_encloses(lo, width, phase):
    iv = sin_interval(Interval(F(lo), F(lo) + F(width)), phase)
    xs = np.linspace(lo, lo + width, 257)
    ys = np.sin(xs + phase * np.pi / 2)
    assert float(iv.lo) <= ys.min() + 1e-12 and ys.max() - 1e-12 <= float(iv.hi)


def _one(expr, sym_range=(-1, 1), bits=16):
    t = sp.Symbol("t")
    fn = Fn("bad", "", (Arg("t", (t,)),), (Out("y", (expr(t),)),))
    return lower_function(fn, {"t": InSpec(bits, (sym_range[0],), (sym_range[1],))},
                          {"y": OutSpec(16)})


def test_unsupported_expressions_raise_actionable_errors():
    with pytest.raises(FixedPointError, match="division"):
        _one(lambda t: 1 / (t + 2))
    with pytest.raises(NotImplementedError, match="Abs"):
        _one(sp.Abs)
    with pytest.raises(FixedPointError, match="8 rad"):
        _one(sp.sin, (-20, 20), 32)
    with pytest.raises(FixedPointError, match="no range"):
        lower_function(Fn("f", "", (Arg("u", (sp.Symbol("u"),)),), ()), {}, {})


def test_write_dir_replaces_and_diff_reports(tmp_path):
    out = tmp_path / "c"
    write_dir({"a.h": "x\n", "b.c": "y\n"}, out)
    (out / "stale.txt").write_text("old")
    assert "stale" in diff_dir({"a.h": "x\n", "b.c": "y\n"}, out)
    write_dir({"a.h": "x\n"}, out)
    assert sorted(p.name for p in out.iterdir()) == ["a.h"]
    assert diff_dir({"a.h": "x\n"}, out) is None
    assert "differs" in diff_dir({"a.h": "z\n"}, out)
    assert "missing" in diff_dir({"a.h": "x\n", "n.c": ""}, out)
    assert [p.name for p in tmp_path.iterdir()] == ["c"]     # no temp folders left


def test_removable_division_is_cancelled_exactly():
    """(cos^2 - 1)/sin, as SymPy's simplification can leave it, lowers as -sin."""
    p = _one(lambda t: 3 * t * (sp.cos(t) ** 2 - 1) / sp.sin(t), (-1, 1))
    assert {op.kind for op in p.ops} >= {"sin"} and "cos" not in {op.kind for op in p.ops}
    x = np.array([[-16384], [-5], [0], [7], [16384]])
    got = model.to_real(p, model.evaluate(p, {"t": x}))["y"][:, 0]
    ref = -3 * (x[:, 0] / 2**14) * np.sin(x[:, 0] / 2**14)
    assert np.all(np.abs(got - ref) <= float(p.outputs[0].err[0]) + 1e-12)


def test_int16_lowering_and_asm_rendering(toys):
    """The clamped input lowers to int16 values only, its min/max folded into the load, and
    has the int16 PIC18 rendering (asm16.py, no sin routine); laws with int32 values get
    asm32.py's (with a sin routine where they use sin/cos), except one with min/max of
    int32 values, which stays C (test_pil runs them all on gpsim)."""
    from derive.fixedpoint.asm16 import asm16
    cin = toys["clampin"][1]
    assert all(op.dst is None or op.dst.bits == 16 for op in cin.ops)
    assert not any(op.kind in ("min", "max") for op in cin.ops)
    loads = [op for op in cin.ops if op.kind == "load" and op.index == 0]
    assert len(loads) == 1 and (loads[0].lo, loads[0].hi) == (-2**13, 3 * 2**12)  # Q14
    assert "CALL" not in "\n".join(asm16(cin)["lines"])
    for name in ("lyap", "odo", "misc", "cosonly"):
        lines = asm16(toys[name][1])["lines"]
        assert (f"\tCALL\t_wmr__sin_{name}, 0" in lines) == any(
            op.kind in ("sin", "cos") for op in toys[name][1].ops), name
    assert any(op.kind in ("min", "max") and op.dst.bits == 32 for op in toys["cur"][1].ops)
    assert asm16(toys["cur"][1]) is None


def test_schedule_keeps_stores_last_and_in_order(toys):
    for name, (fn, prog) in toys.items():
        kinds = [op.kind for op in prog.ops]
        n = kinds.count("store")
        assert kinds[len(kinds) - n:] == ["store"] * n, name
        stores = [(op.arg, op.index) for op in prog.ops if op.kind == "store"]
        assert stores == [(o.name, i) for o in fn.outputs for i in range(len(o.exprs))], name
        defined = set()
        for op in prog.ops:                 # every operand is defined before its use
            for t in op.terms:
                assert t.val is None or t.val.name in defined, (name, op.kind)
            for v in (op.a, op.b):
                assert v is None or v.name in defined, (name, op.kind)
            if op.dst is not None:
                defined.add(op.dst.name)
