"""firmware/tools/pic_stack.py: worst-case software stack of an sdcc pic16 image.

Synthetic .asm cases pin the rules (pushes, pops, argument clean-up, branches, switch
tables, tail jumps, callee pops); with the PIC toolchain installed, a program compiled by
sdcc is run on gpsim and the stack pointer seen at its deepest call must not exceed the
analysis (the analysis is an upper bound).
"""
import importlib.util
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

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


def _toolchain():
    env = subprocess.run(["bash", str(ROOT / "tools/pil-env.sh")], capture_output=True, text=True)
    kv = dict(l.split("=", 1) for l in env.stdout.splitlines() if "=" in l)
    if env.returncode != 0 or not kv.get("SDCC") or not shutil.which(kv.get("GPSIM", "gpsim")):
        pytest.skip("PIC toolchain not installed: run `make pil-toolchain`")
    return kv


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
    kv = _toolchain()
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
