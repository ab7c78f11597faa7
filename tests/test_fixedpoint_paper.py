"""The fixed-point C of the default robot (generated/paper/c) against its contracts.

C == bit-exact model on >= 10^4 random vectors + edges + saturation per function; C within
the manifest's max_abs_error of the CasADi twin (clipped to the output range); sanitizers
on out-of-range inputs; Frama-C Eva with 0 alarms under x86_16 and x86_64; the manifest
and header agree with derive.functions' list; regenerate-and-diff.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from derive.fixedpoint import cbuild, model, render_robot, vectors
from derive.fixedpoint.__main__ import main as fixedpoint_main
from wmrio.render import diff_dir, write_dir
from derive.functions import generated_functions
from derive.robot import load_robot

from conftest import require_or_skip

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "robots" / "paper.toml"
CHECKED_IN = ROOT / "generated" / "paper" / "c"
TWINS = ROOT / "generated" / "paper" / "casadi"
NAMES = ["lyapunov", "computed_torque", "odometry", "torque_to_current", "current_loop", "current_loop_1"]


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    robot = load_robot(ROBOT)
    programs, files = render_robot(robot)
    root = tmp_path_factory.mktemp("fixedpoint_paper")
    write_dir(files, root / "c")
    so = cbuild.build_shared(root / "c", root / "build")
    exe = cbuild.build_harness(root / "c", programs, root / "build")
    return {"robot": robot, "programs": {p.name: p for p in programs}, "files": files,
            "root": root, "exe": exe, "lib": cbuild.CLibrary(so),
            "manifest": json.loads(files["manifest.json"])}


def test_functions_follow_the_single_list(generated):
    fns = [f for f in generated_functions(generated["robot"]) if f.fixed_point]
    man = generated["manifest"]
    assert man["robot"] == "paper"
    assert [f["name"] for f in man["functions"]] == [f.name for f in fns]
    assert sorted(f.name for f in fns) == sorted(NAMES)
    for f, m in zip(fns, man["functions"]):
        assert m["c_symbol"] == f"wmr_{f.name}" and m["header"] == "wmr_control.h"
        assert [a["name"] for a in m["inputs"]] == [a.name for a in f.inputs]
        assert [a["name"] for a in m["outputs"]] == [o.name for o in f.outputs]
        for a, src in zip(m["inputs"] + m["outputs"], list(f.inputs) + [o for o in f.outputs]):
            n = len(getattr(src, "symbols", None) or src.exprs)
            assert a["ctype"] in ("int16_t", "int32_t")
            assert len(a["frac_bits"]) == len(a["min"]) == len(a["max"]) == n
            assert all(lo <= hi for lo, hi in zip(a["min"], a["max"]))


def test_header_prototypes_and_macros_match_manifest(generated):
    """The manifest's prototypes, as gcc sees them (WMR_DATA is __data on sdcc pic16 only)."""
    text = generated["files"]["wmr_control.h"]
    assert "#define WMR_DATA __data" in text and "#define WMR_DATA\n" in text
    h = text.replace("WMR_DATA ", "")
    assert "WMR_DATA" not in subprocess.run(
        ["gcc", "-E", "-P", "-"], input=text, capture_output=True, text=True, check=True).stdout
    for m in generated["manifest"]["functions"]:
        params = [f"const {a['ctype']} {a['name']}[{len(a['frac_bits'])}]" for a in m["inputs"]]
        params += [f"{a['ctype']} {a['name']}[{len(a['frac_bits'])}]" for a in m["outputs"]]
        assert f"void {m['c_symbol']}({', '.join(params)});" in h
        for a in m["inputs"] + m["outputs"]:
            base = f"WMR_{m['name']}_{a['name']}".upper()
            assert re.search(rf"#define {base}_LEN {len(a['frac_bits'])}\n", h)
            for i, f in enumerate(a["frac_bits"]):
                assert f"#define {base}_FRAC_{i} {f}\n" in h


def test_manifest_error_bounds_within_2_lsb_and_1_percent(generated):
    """Each output's claimed bound (max_abs_error; the measured errors are checked against it
    in test_c_within_proven_bound_of_casadi_twin) is <= 2 LSB of its format and <= 1 % of
    its range."""
    for m in generated["manifest"]["functions"]:
        for o in m["outputs"]:
            for f, lo, hi, e in zip(o["frac_bits"], o["min"], o["max"], o["max_abs_error"]):
                assert e <= 2 * 2.0 ** -f, (m["name"], o["name"], e, f)
                assert e <= 0.01 * (hi - lo), (m["name"], o["name"], e, hi - lo)


def test_current_loop_products_are_single_16x16(generated):
    """The int16 lowering (lower.py) is taken in the current loop (no 32x16 product, no
    int32 value left) and keeps every Q format; odometry keeps its pose formats: the
    lossy narrowings (one bit in front of a constant product, or a 32x16 product's operand)
    are taken only where no Q format changes and every bound still holds."""
    ops = {m["name"]: m["ops"]["ir_kinds"] for m in generated["manifest"]["functions"]}
    assert "mul32x16" not in ops["current_loop"] and ops["current_loop"]["mul16"] == 4
    assert "mul32x16" not in ops["current_loop_1"] and ops["current_loop_1"]["mul16"] == 2
    assert 1 <= ops["odometry"].get("mul32x16", 0) <= 5
    man = {m["name"]: m for m in generated["manifest"]["functions"]}
    od = man["odometry"]
    assert [a["frac_bits"] for a in od["inputs"] + od["outputs"]] == \
        [[22, 22, 27], [18, 18], [22, 22, 27]]
    cl = man["current_loop"]
    assert [a["frac_bits"] for a in cl["inputs"] + cl["outputs"]] == \
        [[12, 12], [12, 12], [14, 14], [14, 14], [14, 14]]
    cl1 = man["current_loop_1"]                      # one wheel's formats of current_loop
    assert [a["frac_bits"] for a in cl1["inputs"] + cl1["outputs"]] == [[12], [12], [14], [14], [14]]


def test_generated_c_uses_no_float_libm_or_heap(generated):
    for name in ("wmr_control.c", "wmr_control.h", "wmr_fixed.h", "wmr_asm16.h"):
        text = generated["files"][name]
        for banned in ("float", "double", "math.h", "malloc", "free(", "stdio", "stdlib"):
            assert banned not in text, (name, banned)
        assert "do not edit" in text.lower()[:400]
        assert not re.search(r"20\d\d-\d\d-\d\d", text)       # no timestamps


@pytest.mark.parametrize("name", NAMES)
def test_c_equals_model_bit_exact(generated, name):
    prog = generated["programs"][name]
    rng = np.random.default_rng(10)
    vecs = vectors.concat(vectors.random_inputs(prog, 10_000, rng),
                          vectors.edge_inputs(prog, rng),
                          vectors.out_of_range_inputs(prog, 2000, rng))
    c = cbuild.run_harness(generated["exe"], prog, vecs)
    m = model.evaluate(prog, vecs)
    for a in prog.outputs:
        np.testing.assert_array_equal(c[a.name], m[a.name], err_msg=f"{name}.{a.name}")
    sub = {k: v[:200] for k, v in vecs.items()}      # the ctypes path, same answers
    ct = generated["lib"].call(prog, sub)
    for a in prog.outputs:
        np.testing.assert_array_equal(ct[a.name], m[a.name][:200])


def test_current_loop_1_is_each_wheel_of_current_loop(generated):
    """The axis controller's one-wheel loop (compiled C, through ctypes) gives, for random,
    edge and out-of-range inputs, exactly the two-wheel loop's output of either wheel (the
    other wheel's inputs drawn independently: no coupling between the wheels)."""
    one, two = generated["programs"]["current_loop_1"], generated["programs"]["current_loop"]
    rng = np.random.default_rng(12)
    vecs = vectors.concat(vectors.random_inputs(two, 3000, rng), vectors.edge_inputs(two, rng),
                          vectors.out_of_range_inputs(two, 1000, rng))
    full = generated["lib"].call(two, vecs)
    for k in range(2):
        sub = {name: np.asarray(v).reshape(len(v), -1)[:, k:k + 1] for name, v in vecs.items()}
        got = generated["lib"].call(one, sub)
        for a in one.outputs:
            np.testing.assert_array_equal(got[a.name][:, 0], full[a.name][:, k], err_msg=f"{a.name}[{k}]")
    # and the edges reach both saturations of duty on each wheel (the comparison covers them)
    lo, hi = next(a for a in two.outputs if a.name == "duty").ilo[0], \
        next(a for a in two.outputs if a.name == "duty").ihi[0]
    assert (full["duty"] == lo).any(axis=0).all() and (full["duty"] == hi).any(axis=0).all()


def test_saturation_reached_in_both_directions(generated):
    """Edge vectors drive the saturating outputs to both ends (and C agrees, above).
    (torque_to_current cannot saturate: tau_max / (N Kt) = 5.09 A < i_max.)"""
    rng = np.random.default_rng(11)
    for name, out in (("lyapunov", "tau"), ("computed_torque", "tau"), ("current_loop", "duty"),
                      ("current_loop", "integ_next"), ("current_loop_1", "duty"),
                      ("current_loop_1", "integ_next")):
        prog = generated["programs"][name]
        spec = next(a for a in prog.outputs if a.name == out)
        vals = model.evaluate(prog, vectors.edge_inputs(prog, rng))[out]
        assert (vals == np.array(spec.ilo)).any(axis=0).all(), name
        assert (vals == np.array(spec.ihi)).any(axis=0).all(), name


def _twin(name):
    import casadi                      # a pinned dependency, never optional
    path = TWINS / f"{name}.casadi"
    if not path.exists():              # checked in: missing is a defect, not a reason to skip
        pytest.fail(f"{path} missing: run `make derive`")
    return casadi, casadi.Function.load(str(path))


@pytest.mark.parametrize("name", NAMES)
def test_c_within_proven_bound_of_casadi_twin(generated, name):
    casadi, twin = _twin(name)
    prog = generated["programs"][name]
    assert twin.name_in() == [a.name for a in prog.inputs]
    assert twin.name_out() == [a.name for a in prog.outputs]
    rng = np.random.default_rng(12)
    vecs = vectors.concat(vectors.random_inputs(prog, 10_000, rng), vectors.edge_inputs(prog, rng))
    n = len(vecs[prog.inputs[0].name])
    real = vectors.to_real(prog, vecs)
    ref = twin.map(n)(*[casadi.DM(real[a.name].T) for a in prog.inputs])
    ref = ref if isinstance(ref, (list, tuple)) else [ref]
    got = model.to_real(prog, cbuild.run_harness(generated["exe"], prog, vecs))
    for a, r in zip(prog.outputs, ref):
        lo = np.array(a.ilo) / np.exp2(a.frac)
        hi = np.array(a.ihi) / np.exp2(a.frac)
        dev = np.abs(got[a.name] - np.clip(np.array(r).T, lo, hi))
        bound = np.array([float(e) for e in a.err])
        scale = np.maximum(np.abs(lo), np.abs(hi))
        assert (dev <= bound + 1e-12 * scale).all(), (name, a.name, dev.max(axis=0), bound)


def test_sanitizers_on_out_of_range_inputs(generated, tmp_path):
    progs = list(generated["programs"].values())
    exe = cbuild.build_harness(generated["root"] / "c", progs, tmp_path, flags=cbuild.SANITIZE)
    rng = np.random.default_rng(13)
    for prog in progs:
        vecs = vectors.concat(vectors.out_of_range_inputs(prog, 5000, rng),
                              vectors.edge_inputs(prog, rng))
        out = cbuild.run_harness(exe, prog, vecs, sanitized=True)
        m = model.evaluate(prog, vecs)
        for a in prog.outputs:
            np.testing.assert_array_equal(out[a.name], m[a.name])


@pytest.mark.parametrize("ranges", ["manifest", "container"])
@pytest.mark.parametrize("machdep", ["x86_16", "x86_64"])
def test_frama_c_eva_no_alarms_every_law_reached(generated, machdep, ranges, tmp_path):
    """0 alarms, over the manifest ranges and over every representable input, and each
    law was reached from its driver and returns (0 alarms would also come from code Eva
    never reached). Over every representable input each statement is reached (no dead
    code); over the manifest ranges the input clamps are not, by design."""
    if not cbuild.frama_c_available():
        require_or_skip("frama-c not installed (apt-get install -y frama-c-base); CI installs it")
    progs = list(generated["programs"].values())
    res = cbuild.eva_run(generated["root"] / "c", progs, tmp_path, machdep, ranges=ranges)
    assert {n: e.alarms for n, e in res.items()} == {p.name: 0 for p in progs}
    for p in progs:
        why = res[p.name].unreached(p.c_symbol)
        if ranges == "manifest":
            why = [w for w in why if "dead code" not in w]
        assert why == [], f"{p.name} ({machdep}, {ranges} ranges): {'; '.join(why)}"


def test_checked_in_output_is_up_to_date(generated):
    """Regenerate-and-diff; fix with `make firmware`."""
    assert diff_dir(generated["files"], CHECKED_IN) is None


def test_cli_check_reports_one_line_and_exit_1(generated, tmp_path, capsys):
    out = tmp_path / "c"
    shutil.copytree(CHECKED_IN, out)
    assert fixedpoint_main([str(ROBOT), "--out", str(out), "--check"]) == 0
    (out / "wmr_control.c").write_text("/* edited */\n")
    assert fixedpoint_main([str(ROBOT), "--out", str(out), "--check"]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and "wmr_control.c" in lines[0]
    assert fixedpoint_main([str(ROBOT), "--out", str(out)]) == 0
    assert diff_dir(generated["files"], out) is None


def test_laws_have_their_pic18_assembly(generated):
    """Every law of the paper robot is also rendered as PIC18 assembly, in wmr_asm16.h
    (asm16.py for the all-int16 ones, asm32.py for those with int32 values), which
    wmr_control.c includes on sdcc pic16 only (their C then left out, kept for every other
    compiler). wmr_control.c holds no assembly. Each function calls nothing but its own sin
    routine, and gives FSR1 back exactly as far as it walked it up. make pil checks the
    integers bit for bit."""
    import re
    c = generated["files"]["wmr_control.c"]
    text = generated["files"]["wmr_asm16.h"]
    naked = re.findall(r"^void (wmr_\w+)\(.*\) __naked$", text, re.M)
    assert naked == [f"wmr_{f['name']}" for f in generated["manifest"]["functions"]]
    assert "__asm" not in c and "__naked" not in c
    assert re.search(r'^#if defined\(__SDCC_pic16\) && !defined\(WMR_NO_ASM16\)\n'
                     r'#define WMR_ASM16 1\n#include "wmr_asm16.h"\n#endif$', c, re.M)
    with_c = re.findall(r"^#ifndef WMR_ASM16\nvoid (wmr_\w+)\(", c, re.M)
    assert with_c == naked
    for fn in naked:
        i = text.index(f"void {fn}(")
        body = text[i:text.index("__endasm;", i)]
        labels = re.findall(r"^(wmr__\w+):$", body, re.M)
        assert len(labels) == len(set(labels))
        # gpasm's default radix is hex: every literal is 0x.., or a byte of the sin table
        assert not re.search(r"\t(MOVLW|ADDLW)\t(?!0x|(LOW|HIGH|UPPER)\(_wmr_sin_table\)$)",
                             body, re.M)
        law = fn.removeprefix("wmr_")
        calls = set(re.findall(r"\tCALL\t(.+)$", body, re.M))
        assert calls <= {f"_wmr__sin_{law}, 0"}
        if calls:
            assert f"\n_wmr__sin_{law}:\n" in body and "TBLRD*+" in body
        main = body[:body.index("\tRETURN\n")]
        walked = (main.count("\tMOVF\t0xFE4, 0, 0") + main.count("\tMOVFF\t0xFE4,")
                  + sum(int(k, 16) for k in re.findall(r"MOVLW\t0x(..)\n\tADDWF\t0xFE1, 1, 0", main)))
        back = re.findall(r"MOVLW\t0x(..)\n\tSUBWF\t0xFE1, 1, 0\n", main)
        assert walked == sum(int(k, 16) for k in back) and len(back) <= 1, fn
        assert "0xFE1" not in body[len(main):]         # nothing touches FSR1L after it
