"""PIL: the generated laws on a PIC18F4520 (sdcc + gpsim) against the gcc build.

Bit-exactness for every function of generated/paper/c/manifest.json, and the refusal of a
manifest that does not fit the device. The PIL run needs the toolchain of
`make pil-toolchain`; without it those tests are skipped. Cycle counts are benchmark output
(make pil, tools/pil/README.md), not assertions.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from conftest import GENERATED, PAPER_TOML, ROOT, toolchain_required

sys.path.insert(0, str(ROOT))
from tools.pil.harness.run import Toolchain  # noqa: E402

MANIFEST = GENERATED / "c" / "manifest.json"


def _pil(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tools.pil.harness", str(PAPER_TOML), *map(str, args)],
                          cwd=str(cwd), capture_output=True, text=True, timeout=1200)


@pytest.fixture(scope="module")
def toolchain():
    why = Toolchain().missing()
    if why:
        msg = f"PIL toolchain missing ({why}); install it with `make pil-toolchain`"
        if os.environ.get("WMR_REQUIRE_TOOLCHAIN") == "1":
            pytest.fail(msg + " (WMR_REQUIRE_TOOLCHAIN=1)")
        pytest.skip(msg)


@pytest.fixture(scope="module")
def pil_report(toolchain, tmp_path_factory):
    out = tmp_path_factory.mktemp("pil")
    # --fast-compile: sdcc without lospre/gcse compiles the law in seconds instead of
    # minutes. CI (WMR_REQUIRE_TOOLCHAIN=1) builds the default-optimised law code, the code
    # the firmware ships, at least once; the law assembly is cached by content in
    # build/pil-cache, so later runs on one wmr_control.c are quick.
    # the firmware images are built (and checked to fit) but not run whole on gpsim here:
    # tests/test_firmware_gpsim.py does that
    fast = [] if toolchain_required() else ["--fast-compile"]
    r = _pil("--out", out, *fast, "--no-image-runs")
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads((out / "report.json").read_text()), r.stdout, out


def test_pil_bit_exact_every_function(pil_report):
    report, table, _ = pil_report
    names = [f["name"] for f in json.loads(MANIFEST.read_text())["functions"]]
    assert report["device"] == "PIC18F4520"
    assert "4.2.0" in report["compiler"]
    if toolchain_required():
        assert report["fast_compile"] is False     # CI checks the shipped optimisation level
    assert [f["name"] for f in report["functions"]] == names
    for f in report["functions"]:
        assert f["vectors"] >= 200, f
        assert f["mismatches"] == 0, f
        assert 0 < f["cycles_min"] <= f["cycles_median"] <= f["cycles_max"], f
    for n in names:
        assert n in table                      # the table is printed


def test_pil_report_firmware_4431_is_the_axis_image(pil_report):
    """firmware_4431 holds the axis image's ROM and RAM, which fit the 18F4431 with the
    margins (ROM <= 75 %, RAM incl. the stack <= 85 %), read again here from its map."""
    report, _, out = pil_report
    fw = report["firmware_4431"]
    assert "error" not in fw, fw
    assert fw["rom_limit"] == 16384 * 3 // 4 and fw["ram_limit"] == 768 * 85 // 100
    assert isinstance(fw["rom_bytes"], int) and 1000 < fw["rom_bytes"] <= fw["rom_limit"], fw
    assert isinstance(fw["ram_bytes"], int) and 100 < fw["ram_bytes"] <= fw["ram_limit"], fw
    assert fw["fits"] is True
    from tools.pil import gpsim_run
    use = gpsim_run.rom_ram_usage(str(out / "firmware" / "pic" / "axis" / "wmr_fw.map"))
    assert use["rom"] == fw["rom_bytes"]


def test_pil_report_images(pil_report):
    report, table, _ = pil_report
    keys = {"name", "device", "simulated_on", "rom_bytes", "rom_limit", "ram_bytes", "ram_limit",
            "stack_need", "stack_reserved", "cpu_load", "isr_max_cycles", "latency_max_cycles",
            "deadline_misses"}
    imgs = {i["name"]: i for i in report["images"]}
    assert set(imgs) == {"motion", "axis", "axis4520"}
    assert imgs["motion"]["device"] == "PIC18F26K22" and imgs["axis"]["device"] == "PIC18F4431"
    for i in imgs.values():
        assert set(i) == keys
        assert 0 < i["rom_bytes"] <= i["rom_limit"] and 0 < i["ram_bytes"] <= i["ram_limit"], i
        assert 0 < i["stack_need"] <= i["stack_reserved"], i
        assert i["cpu_load"] is None            # --no-image-runs
    assert report["firmware_4431"]["rom_bytes"] == imgs["axis"]["rom_bytes"]
    assert "image motion" in table


def _manifest_with(tmp_path, fn: dict):
    m = json.loads(MANIFEST.read_text())
    m["functions"] = [m["functions"][0], fn]
    p = tmp_path / "manifest.json"
    p.write_text(json.dumps(m))
    return p


def _arg(name, ctype, n, lo=-1.0, hi=1.0, frac=12):
    return {"name": name, "ctype": ctype, "frac_bits": [frac] * n, "min": [lo] * n, "max": [hi] * n,
            "int_min": [int(lo * 2**frac)] * n, "int_max": [int(hi * 2**frac)] * n,
            "max_abs_error": [2.0**-frac] * n}


@pytest.mark.parametrize("case,fn,what", [
    ("rom", {"name": "wide", "c_symbol": "wmr_wide", "header": "wmr_control.h",
             "inputs": [_arg("u", "int16_t", 100)], "outputs": [_arg("y", "int16_t", 2)]},
     "of ROM"),
    ("ram", {"name": "fat", "c_symbol": "wmr_fat", "header": "wmr_control.h",
             "inputs": [_arg("u", "int32_t", 2)], "outputs": [_arg("y", "int32_t", 80, frac=20)]},
     "RAM bank"),
])
def test_pil_refuses_a_manifest_that_does_not_fit(tmp_path, case, fn, what):
    """Checked from the manifest alone, before anything is built (no toolchain needed)."""
    p = _manifest_with(tmp_path, fn)
    r = _pil("--manifest", p, "--out", tmp_path / "out", "--no-firmware")
    assert r.returncode == 2, r.stdout + r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pil: {fn['name']}: "), r.stderr
    assert "PIC18F4520" in err[0] and what in err[0], err[0]
    assert not (tmp_path / "out" / "report.json").exists()


def test_pil_refuses_too_many_vectors(tmp_path):
    r = _pil("--functions", "lyapunov", "--random", "5000", "--out", tmp_path, "--no-firmware")
    assert r.returncode == 2
    assert r.stderr.startswith("pil: lyapunov: does not fit PIC18F4520: ") and "of ROM" in r.stderr


def test_pil_bit_exact_toy_laws_in_assembly(toolchain, tmp_path):
    """The toy laws of test_fixedpoint_unit (every IR op kind between them: int16 and int32
    loads and stores, sums with every term shape, both products, narrowing, sin and cos)
    rendered to C and to PIC18 assembly (asm16.py/asm32.py; the toy with min/max of int32
    values stays C), run on gpsim against gcc: the same integers on every vector."""
    import re
    from test_fixedpoint_unit import TOYS
    from derive.fixedpoint import lower_function
    from derive.fixedpoint.emit import render, write_dir
    progs = [lower_function(*f()) for f in TOYS.values()]
    files = render("toy", progs, "python -m derive.fixedpoint toy.toml")
    write_dir(files, tmp_path / "c")
    naked = re.findall(r"^void wmr_(\w+)\(.*\) __naked$", files["wmr_asm16.h"], re.M)
    kinds = {op.kind for p in progs if p.name in naked for op in p.ops}
    assert kinds >= {"load", "add", "narrow", "mul16", "mul32x16", "sin", "cos", "store"}
    assert len(naked) >= len(progs) - 1
    fast = [] if toolchain_required() else ["--fast-compile"]
    r = _pil("--manifest", tmp_path / "c" / "manifest.json", "--out", tmp_path / "pil",
             "--no-firmware", *fast)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads((tmp_path / "pil" / "report.json").read_text())
    assert [f["name"] for f in report["functions"]] == [p.name for p in progs]
    for f in report["functions"]:
        assert f["vectors"] >= 200 and f["mismatches"] == 0, f
