#!/usr/bin/env python3
"""PIL demo: build demo.c with sdcc (PIC18F4520 + PIC18F4431) and gcc, run the
4520 build on gpsim, compare every result with the host build, print cycles.

    python3 tools/pil/demo/run_demo.py [--build-dir DIR] [--json]

Needs the toolchain from `make pil-toolchain` (tools/pil-toolchain.sh).
Exit status 0 only if the PIC results are bit-identical to gcc's.
python3 standard library only.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
PIL = os.path.dirname(HERE)
ROOT = os.path.dirname(os.path.dirname(PIL))
sys.path.insert(0, PIL)
import gpsim_run  # noqa: E402

N_VEC, N_SAT = 32, 10
SDCC_FLAGS = ["-mpic16", "--use-non-free", "--noinvariant", "-Wa,-w1", "-Wl,-m",
              "--use-crt=crt0i.o"]


def find_sdcc() -> str:
    if os.environ.get("SDCC"):
        return os.environ["SDCC"]
    cands = sorted(glob.glob(os.path.join(ROOT, ".toolchain", "sdcc-*", "bin", "sdcc")))
    if not cands:
        sys.exit("no sdcc in .toolchain/: run `make pil-toolchain` first")
    return cands[-1]


def sh(cmd: list[str], cwd: str) -> str:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"FAILED: {' '.join(cmd)}\n{r.stdout}{r.stderr}")
    return r.stdout


def host_results(bdir: str) -> dict[str, list[int]]:
    exe = os.path.join(bdir, "demo_host")
    sh(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I", PIL, "-o", exe,
        os.path.join(HERE, "demo.c")], bdir)
    out: dict[str, list[int]] = {}
    for line in sh([exe], bdir).splitlines():
        k, _, v = line.partition("=")
        out[k.strip()] = [int(x) for x in v.split()]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build-dir", default=os.path.join(ROOT, ".toolchain", "pil-demo"))
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    bdir = os.path.abspath(a.build_dir)
    os.makedirs(bdir, exist_ok=True)
    sdcc = find_sdcc()
    src = os.path.join(HERE, "demo.c")
    usage = {}
    for dev in ("18f4520", "18f4431"):
        d = os.path.join(bdir, dev)
        os.makedirs(d, exist_ok=True)
        sh([sdcc] + SDCC_FLAGS + [f"-p{dev}", "-I", PIL, src], d)   # outputs land in cwd
        usage[dev] = gpsim_run.rom_ram_usage(os.path.join(d, "demo.map"))

    host = host_results(bdir)
    r = gpsim_run.run(os.path.join(bdir, "18f4520", "demo.cod"), marker="mark", marks=4)
    pic = {
        "out_c": r.int32("out_c", N_VEC),
        "out_hw": r.int32("out_hw", N_VEC),
        "out_sat": r.int32("out_sat", N_SAT),
        "hash_c": r.uint32("hash_c"),
        "hash_hw": r.uint32("hash_hw"),
        "mismatch": r.uint16("mismatch"),
    }
    bad = [k for k in pic if pic[k] != host[k]]
    m = r.marks
    loop_c, loop_hw, loop_ref = m[1] - m[0], m[2] - m[1], m[3] - m[2]
    res = {
        "identical_to_gcc": not bad and pic["mismatch"] == [0],
        "differs": bad,
        "vectors_compared": N_VEC * 2 + N_SAT + 2 * 600,
        "cycles_per_iter_plain_c_mullong": loop_c / N_VEC,
        "cycles_per_iter_wmr_mul16": loop_hw / N_VEC,
        "cycles_per_iter_loop_reference": loop_ref / N_VEC,
        "cycles_per_mul_plain_c_net": (loop_c - loop_ref) / N_VEC,
        "cycles_per_mul_wmr_mul16_net": (loop_hw - loop_ref) / N_VEC,
        "total_cycles": r.cycles,
        "rom_ram_bytes": usage,
    }
    if a.json:
        print(json.dumps(res, indent=1))
    else:
        print(f"PIC18F4520 on gpsim vs gcc host build: "
              f"{'bit-identical' if res['identical_to_gcc'] else 'MISMATCH in ' + ', '.join(bad)} "
              f"({N_VEC} stored products x2 paths, {N_SAT} saturating adds, "
              f"600 hashed products x2 paths; on-target mismatches: {pic['mismatch'][0]})")
        print(f"cycles per loop iteration: plain C (__mullong) {res['cycles_per_iter_plain_c_mullong']:.1f}, "
              f"wmr_mul16 (MULWF) {res['cycles_per_iter_wmr_mul16']:.1f}, "
              f"loop without multiply {res['cycles_per_iter_loop_reference']:.1f}")
        print(f"net cycles per multiply: plain C {res['cycles_per_mul_plain_c_net']:.1f}, "
              f"wmr_mul16 {res['cycles_per_mul_wmr_mul16_net']:.1f} "
              f"(x{res['cycles_per_mul_plain_c_net'] / res['cycles_per_mul_wmr_mul16_net']:.2f})")
        for dev, u in usage.items():
            print(f"PIC{dev.upper()}: ROM {u['rom']} bytes, RAM {u['ram']} bytes (from demo.map)")
    return 0 if res["identical_to_gcc"] else 1


if __name__ == "__main__":
    sys.exit(main())
