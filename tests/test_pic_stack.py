"""firmware/tools/pic_stack.py: worst-case software stack of an sdcc pic16 image.

Synthetic .asm cases pin the rules (pushes, pops, argument clean-up, branches, switch
tables, tail jumps, callee pops); with the PIC toolchain installed, a program compiled by
sdcc is run on gpsim and the stack pointer seen at its deepest call must not exceed the
analysis (the analysis is an upper bound).
"""
import importlib.util
import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import pic_toolchain

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("pic_stack", ROOT / "firmware/tools/pic_stack.py")
pic_stack = importlib.util.module_from_spec(_spec)
sys.modules["pic_stack"] = pic_stack          # dataclasses look the module up
_spec.loader.exec_module(pic_stack)


def _analyse(tmp_path, text, entry="_main"):
    p = tmp_path / "t.asm"
    p.write_text(textwrap.dedent(text))
    funcs, roots = {}, {}
    pic_stack.parse_asm(p, funcs, roots)
    return pic_stack.depth(entry, funcs, {}), roots


def test_pushes_calls_and_argument_cleanup(tmp_path):
    (deep, net, levels, path), _ = _analyse(tmp_path, """
        S_t__leaf\tcode
        _leaf:
        \tMOVFF\tr0x00, POSTDEC1
        \tMOVFF\tr0x01, POSTDEC1
        \tMOVFF\tPREINC1, r0x01
        \tMOVFF\tPREINC1, r0x00
        \tRETURN
        S_t__main\tcode
        _main:
        \tMOVFF\tr0x00, POSTDEC1
        \tMOVLW\t0x01
        \tMOVWF\tPOSTDEC1
        \tMOVWF\tPOSTDEC1
        \tMOVWF\tPOSTDEC1
        \tCALL\t_leaf
        \tMOVLW\t0x03
        \tADDWF\tFSR1L, F
        \tMOVFF\tPREINC1, r0x00
        \tRETURN
    """)
    assert (deep, net, levels) == (1 + 3 + 2, 0, 1)
    assert path == ["_main", "_leaf"]


def test_branches_are_followed_and_callee_pops_count(tmp_path):
    # __gptrput1-like callee pops its argument on one path and jumps on the other
    (deep, net, _, _), _ = _analyse(tmp_path, """
        S_t__put\tcode
        _put:
        \tbtfss\t_WREG, 7
        \tbra\t_lab_01_
        \tmovff\t_PREINC1, _POSTINC0
        \treturn
        _lab_01_:
        \tmovf\tPREINC1, W
        \treturn
        S_t__main\tcode
        _main:
        \tMOVWF\tPOSTDEC1
        \tCALL\t_put
        \tBZ\t_00001_DS_
        \tMOVWF\tPOSTDEC1
        \tMOVWF\tPOSTDEC1
        \tMOVF\tPOSTINC1, F
        \tMOVF\tPOSTINC1, F
        _00001_DS_:
        \tRETURN
    """)
    assert (deep, net) == (2, 0)


def test_label_reached_at_two_depths_is_an_error(tmp_path):
    with pytest.raises(pic_stack.StackError, match="reached at depths"):
        _analyse(tmp_path, """
            S_t__main\tcode
            _main:
            \tBZ\t_00001_DS_
            \tMOVWF\tPOSTDEC1
            _00001_DS_:
            \tRETURN
        """)


def test_switch_table_and_vectors(tmp_path):
    (deep, net, _, _), roots = _analyse(tmp_path, """
        S_t_ivec_0x1_isr_high\tcode\t0X000008
        ivec_0x1_isr_high:
        \tGOTO\t_isr_high
        S_t__isr_high\tcode
        _isr_high:
        \tRETFIE
        S_t__main\tcode
        _main:
        \tMOVWF\tPOSTDEC1
        \tMOVF\tPREINC1, W
        \tMOVWF\tPCL
        _00002_DS_:
        \tGOTO\t_00003_DS_
        \tGOTO\t_00004_DS_
        _00003_DS_:
        \tMOVWF\tPOSTDEC1
        \tMOVWF\tPOSTDEC1
        \tMOVF\tPREINC1, W
        \tMOVF\tPREINC1, W
        \tRETURN
        _00004_DS_:
        \tMOVWF\tPOSTDEC1
        \tMOVWF\tPOSTDEC1
        \tMOVWF\tPOSTDEC1
        \tMOVLW\t0x03
        \tADDWF\tFSR1L, F
        \tRETURN
    """)
    assert (deep, net) == (3, 0)
    assert roots == {"isr1": "_isr_high"}


def test_indirect_call_is_refused(tmp_path):
    with pytest.raises(pic_stack.StackError, match="indirect"):
        _analyse(tmp_path, """
            S_t__main\tcode
            _main:
            \tCALL\tINDF0
            \tRETURN
        """)




PROG = r"""
#include <stdint.h>
#pragma config WDT=OFF, XINST=OFF
#pragma stack 0x300 200
volatile uint8_t sp_low;
volatile int32_t sink;
static void mark(void) __naked
{
    __asm
        MOVFF   0xFE1, _sp_low    ; FSR1L: the next free stack byte
        RETURN
    __endasm;
}
static int32_t leaf(int32_t a, int32_t b) { mark(); return a * b + (a >> 3); }
static int32_t mid(int32_t a, int16_t k) { int32_t r = leaf(a, (int32_t)k + 1); return r - leaf(r, a); }
void done(void) { }
void main(void) { sp_low = 0; sink = mid(123456, 77); done(); }
"""


def test_bound_holds_on_gpsim(tmp_path):
    kv = pic_toolchain()
    sys.path.insert(0, str(ROOT))
    from tools.pil import gpsim_run
    src = tmp_path / "prog.c"
    src.write_text(PROG)
    flags = kv["SDCC_PIC16_FLAGS"].split()
    r = subprocess.run([kv["SDCC"], *flags, "-p18f4520", "prog.c"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = pic_stack.analyse([tmp_path / "prog.asm"], kv["SDCC"], "18f4520",
                            Path(kv["SDCC"]).resolve().parent.parent / "share/sdcc/lib/src/pic16")
    run = gpsim_run.run(str(tmp_path / "prog.cod"), gpsim=kv.get("GPSIM"))
    top = (0x300 + 200 - 1) & 0xFF              # FSR1 starts at the stack's last byte
    measured = top - run.uint8("sp_low")[0]     # bytes in use when mark() ran
    assert res["roots"]["main"]["bytes"] >= measured > 0, (res["roots"]["main"], measured)
    print("analysed", res["roots"]["main"]["bytes"], "measured", measured)


# ---- reentrancy: no routine reachable from two roots ----------------------------------

SHARED = """
    S_t_ivec_0x1_isr_high\tcode\t0X000008
    ivec_0x1_isr_high:
    \tGOTO\t_isr_high
    S_t__isr_high\tcode
    _isr_high:
    \tMOVFF\tTBLPTRL, POSTDEC1
    \tCALL\t_tick
    \tMOVFF\tPREINC1, TBLPTRL
    \tRETFIE
    S_t__tick\tcode
    _tick:
    \tCALL\t{isr_callee}
    \tRETURN
    S_t__mul\tcode
    _mul:
    \tMOVFF\t_scratch_a, _PRODL
    \tBANKSEL\t{scratch}
    \tRETURN
    S_t__mul2\tcode
    _mul2:
    \tMOVFF\t{scratch2}, _PRODL
    \tRETURN
    S_t__table\tcode
    _table:
    \tTBLRD*+
    \tRETURN
    S_t__main\tcode
    _main:
    \tCALL\t_mul
    \tRETURN
"""


def _shared(tmp_path, **kw):
    args = {"isr_callee": "_mul2", "scratch": "_wmr__mul_s", "scratch2": "_fw_mul_isr_s", **kw}
    p = tmp_path / "s.asm"
    p.write_text(textwrap.dedent(SHARED.format(**args)))
    funcs, roots = {}, {}
    pic_stack.parse_asm(p, funcs, roots)
    return pic_stack.shared_check(funcs, {"main": "_main", **roots})


def test_disjoint_roots_pass(tmp_path):
    r = _shared(tmp_path)
    assert r["ok"], r
    assert r["reach"]["main"] == ["_main", "_mul"]
    assert r["reach"]["isr1"] == ["_isr_high", "_mul2", "_tick"]


def test_routine_reachable_from_isr_and_main_fails(tmp_path):
    r = _shared(tmp_path, isr_callee="_mul")
    assert not r["ok"]
    assert r["shared"] == {"_mul": ["main", "isr1"]}


def test_scratch_block_touched_from_both_fails(tmp_path):
    # two different routines, one scratch block (a law's inline WMR_MUL16S-style access)
    r = _shared(tmp_path, scratch2="_wmr__mul_s")
    assert not r["shared"] and r["shared_data"] == {"_wmr__mul_s": ["isr1", "main"]}
    assert not r["ok"]


def test_isr_table_read_needs_saved_tblptr(tmp_path):
    # the handler saves TBLPTRL but not TBLPTRH / TABLAT: a table read in the ISR is refused
    r = _shared(tmp_path, isr_callee="_table")
    assert r["isr_tblrd"] == {"isr1": ["_table"]} and not r["ok"]
    p = tmp_path / "s.asm"
    funcs, roots = {}, {}
    pic_stack.parse_asm(p, funcs, roots)
    assert funcs["_isr_high"].pushed == {"TBLPTRL"}
    r = pic_stack.shared_check(funcs, {"main": "_main", **roots})
    assert r["isr_tblrd"] == {"isr1": ["_table"]} and not r["ok"]


# ---- the firmware image itself (toolchain only) ----------------------------------------

# image: (device, stack end, part ROM, part RAM, the tick's handler, routines of the tick)
IMAGES = {"motion": ("18f26k22", 0x400, 65536, 3896, "isr2", ["_fw_tick_isr"]),
          # the axis tick runs the current loop in line (WMR_CURRENT_LOOP_1_AT_ASM), no call
          "axis": ("18f4431", 0x300, 16384, 768, "isr2", ["_fw_axis_tick_isr", "_fw_mul16_isr"]),
          # the stand-in has the tick on the high vector (hal_axis_pic.h)
          "axis4520": ("18f4520", 0x600, 32768, 1536, "isr1", ["_fw_axis_tick_isr"])}


@pytest.fixture(scope="module")
def pic_images(tmp_path_factory):
    """make -C firmware pic: every image, with its checks (exit status 0 only if all fit)."""
    kv = pic_toolchain()
    out = tmp_path_factory.mktemp("fw")
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT / "firmware"), "pic",
                        f"SDCC={kv['SDCC']}", f"O={out}"], capture_output=True, text=True)
    return kv, out, r


def test_every_image_links_and_fits(pic_images):
    """ROM <= 75 % and RAM (incl. the software stack) <= 85 % of each part."""
    kv, out, r = pic_images
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    for name, (dev, _, rom, ram, _, _) in IMAGES.items():
        size = json.loads((out / "pic" / name / "size.json").read_text())
        assert 0 < size["rom_bytes"] <= rom * 3 // 4 and size["rom_limit"] == rom * 75 // 100, (name, size)
        assert 0 < size["ram_bytes"] <= ram * 85 // 100 and size["stack_bytes"] > 0, (name, size)
        assert (out / "pic" / name / "wmr_fw.hex").exists()
        assert f"firmware: {name} (PIC{dev})" in r.stdout


def test_pic_build_fails_when_an_image_does_not_fit(pic_images, tmp_path):
    """The same build with the axis part's RAM cut to 300 B must exit non-zero."""
    kv, out, _ = pic_images
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT / "firmware"), "pic",
                        f"SDCC={kv['SDCC']}", f"O={tmp_path}", "PIC_IMAGES=axis", "IMG_axis_RAM=300"],
                       capture_output=True, text=True)
    assert r.returncode != 0
    assert "pic_mapsize: check FAILED: RAM" in r.stdout + r.stderr


@pytest.mark.parametrize("name", list(IMAGES))
def test_image_reentrancy_and_stack(pic_images, name):
    """Each built image: no non-reentrant routine (libsdcc's, wmr_mul.h's, the firmware's
    multiplies; any sdcc function not declared __reentrant) is reachable from two of main /
    high ISR / low ISR; the reserved stack covers the worst case and is the generated one."""
    kv, out, _ = pic_images
    dev, end, _, _, tick_isr, tick_fns = IMAGES[name]
    pic = out / "pic" / name
    asm = sorted(pic.glob("*.asm"))
    asm = [a for a in asm if a.name != "law_full.asm"]
    res = pic_stack.analyse(asm, kv["SDCC"], dev,
                            Path(kv["SDCC"]).resolve().parent.parent / "share/sdcc/lib/src/pic16")
    sh = pic_stack.shared_check(res["funcs"], res["entries"])
    assert sh["ok"], (sh["shared"], sh["shared_data"], sh["isr_tblrd"])
    assert set(sh["reach"]) == {"main", "isr1", "isr2"}
    for f in tick_fns:
        assert f in sh["reach"][tick_isr], (name, f)
    for isr in ("isr1", "isr2"):
        assert "__mullong" not in sh["reach"][isr]
    have = pic_stack.stack_size_from_map(pic / "wmr_fw.map")
    assert res["need_bytes"] <= have, (res["need_bytes"], have)
    m = re.search(r"#pragma stack (0x[0-9A-F]+) (\d+)", (pic / "fw_stack.h").read_text())
    assert m and int(m.group(2)) == have == -(-res["need_bytes"] // 8) * 8
    assert int(m.group(1), 16) + have == end
    st = json.loads((pic / "stack.json").read_text())
    assert st["stack_need"] == res["need_bytes"] and st["stack_reserved"] == have and st["reentrancy_ok"]


def test_laws_built_with_the_harness_flags(pic_images):
    _, _, r = pic_images
    assert '-DWMR_MUL_HEADER="wmr_mul.h"' in r.stdout and "tools/pil" in r.stdout


MUL_PROG = r"""
#include <stdint.h>
#include "fw_port.h"
#pragma config WDT=OFF, XINST=OFF
#pragma stack 0x300 128
#define N %(n)d
static const int16_t __code va[N] = {%(a)s};
static const int16_t __code vb[N] = {%(b)s};
int32_t res_isr[N];
int32_t res_bg[N];
void done(void) { }
void main(void) {
    uint8_t i;
    for (i = 0; i < N; i++) {
        FW_MUL16_ISR(res_isr[i], va[i], vb[i]);
        FW_MUL16_BG(res_bg[i], va[i], vb[i]);
    }
    done();
}
"""


def test_firmware_multiply_bit_exact_on_gpsim(tmp_path):
    """FW_MUL16_ISR / FW_MUL16_BG (fw_mul_pic18.c) on gpsim == the exact product."""
    kv = pic_toolchain()
    sys.path.insert(0, str(ROOT))
    from tools.pil import gpsim_run
    import random
    corners = [-32768, 32767, 0, -1, 1, 2, 181, -182, 1000, 503, -32767, 255, 256, -256, 20480, 32435]
    pairs = [(a, b) for a in corners for b in corners[:6]]
    rnd = random.Random(7)
    pairs += [(rnd.randint(-32768, 32767), rnd.randint(-32768, 32767)) for _ in range(60 - len(pairs) % 60)]
    pairs = pairs[:56]   # two int32 arrays of 56 = 448 B of RAM on the 18F4520
    src = tmp_path / "mulprog.c"
    src.write_text(MUL_PROG % {"n": len(pairs), "a": ", ".join(str(a) for a, _ in pairs),
                               "b": ", ".join(str(b) for _, b in pairs)})
    flags = kv["SDCC_PIC16_FLAGS"].split()
    inc = f"-I{ROOT / 'firmware/src'}"
    for c in (src, ROOT / "firmware/src/fw_mul_pic18.c"):
        r = subprocess.run([kv["SDCC"], *flags, "-p18f4520", inc, "-c", str(c)], cwd=tmp_path,
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    r = subprocess.run([kv["SDCC"], *flags, "-p18f4520", "-o", "mulprog.hex", "mulprog.o", "fw_mul_pic18.o"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    run = gpsim_run.run(str(tmp_path / "mulprog.cod"), gpsim=kv.get("GPSIM"))
    want = [a * b for a, b in pairs]
    assert run.int32("res_isr", len(pairs)) == want
    assert run.int32("res_bg", len(pairs)) == want


def test_pil_flags_are_the_harness_flags():
    """firmware/tools/pil_flags.py reads the law's flags from tools/pil/harness/run.py."""
    import shlex
    import ast
    tree = ast.parse((ROOT / "tools/pil/harness/run.py").read_text())
    consts = {n.targets[0].id: ast.literal_eval(n.value) for n in tree.body
              if isinstance(n, ast.Assign) and len(n.targets) == 1
              and isinstance(n.targets[0], ast.Name) and n.targets[0].id in ("SDCC_FLAGS", "MUL_DEFINE")}
    tool = ROOT / "firmware/tools/pil_flags.py"
    cflags = subprocess.run([sys.executable, str(tool), "cflags"], capture_output=True, text=True, check=True)
    law = subprocess.run([sys.executable, str(tool), "law"], capture_output=True, text=True, check=True)
    assert shlex.split(cflags.stdout) == consts["SDCC_FLAGS"]
    assert shlex.split(law.stdout) == [f"-I{ROOT / 'tools/pil'}", consts["MUL_DEFINE"]]
