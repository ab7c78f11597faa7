#!/usr/bin/env python3
"""ROM/RAM of a PIC18 image from gplink's .map (section table).

ROM = every program-memory section below 0x200000 (code + romdata; config words, ID
locations excluded). RAM = every data section below 0xF60 (SFRs excluded), the software
stack (the `ustat_*` section at `_stack`, from #pragma stack) shown apart. --rom-limit/--ram-limit: exit 1 if over.
"""
import argparse, json, re, sys
from pathlib import Path

def parse(path):
    rows = []
    for line in open(path):
        m = re.match(r"\s*(\S+)\s+(code|romdata|udata|idata|udata_acs|udata_ovr|udata_shr|idata_acs)\s+"
                     r"0x([0-9a-fA-F]+)\s+(program|data)\s+0x([0-9a-fA-F]+)\s*$", line)
        if m:
            rows.append((m.group(1), m.group(2), int(m.group(3), 16), m.group(4), int(m.group(5), 16)))
    return rows

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("map")
    ap.add_argument("--rom-limit", type=int, default=0)
    ap.add_argument("--ram-limit", type=int, default=0)
    ap.add_argument("--top", type=int, default=8)
    ap.add_argument("--json", help="write {rom_bytes, ram_bytes, stack_bytes, rom_limit, ram_limit}")
    a = ap.parse_args()
    rows = parse(a.map)
    rom = [r for r in rows if r[3] == "program" and r[2] < 0x200000]
    ram = [r for r in rows if r[3] == "data" and r[2] < 0xF60]
    # the stack: the ustat_* section at sdcc's _stack (absolute __at objects are ustat_* too)
    m = re.search(r"^\s*_stack\s+0x([0-9a-fA-F]+)\s+data\b", Path(a.map).read_text(errors="replace"), re.M)
    stack = sum(r[4] for r in ram if r[0].startswith("ustat_") and (m is None or r[2] == int(m.group(1), 16)))
    rom_b, ram_b = sum(r[4] for r in rom), sum(r[4] for r in ram)
    end = max((r[2] + r[4] for r in rom), default=0)
    print(f"ROM {rom_b} B (highest address 0x{end:05x})" + (f" of {a.rom_limit}" if a.rom_limit else ""))
    print(f"RAM {ram_b} B incl. stack {stack} B, statics {ram_b - stack} B" + (f" of {a.ram_limit}" if a.ram_limit else ""))
    for bank in range(0, 16):
        used = sum(r[4] for r in ram if r[2] >> 8 == bank)
        if used:
            print(f"  bank {bank}: {used} B")
    mods = {}
    for r in rom:
        m = re.match(r"S_(\w+?)__", r[0])
        k = m.group(1) if m else ("libsdcc/" + r[0] if not r[0].startswith(".") else r[0])
        k = "libsdcc" if k.startswith("libsdcc/") or (m and not k.startswith(("fw_", "wmr_", "hal_", "main_", "law"))) else k
        mods[k] = mods.get(k, 0) + r[4]
    print("ROM by module: " + ", ".join(f"{k} {v}" for k, v in sorted(mods.items(), key=lambda kv: -kv[1])))
    print("largest code sections:")
    for r in sorted(rom, key=lambda r: -r[4])[:a.top]:
        print(f"  {r[0]:40s} {r[4]:6d}")
    if a.json:
        with open(a.json, "w") as fh:
            fh.write(json.dumps({"rom_bytes": rom_b, "ram_bytes": ram_b, "stack_bytes": stack,
                                 "rom_limit": a.rom_limit or None, "ram_limit": a.ram_limit or None}) + "\n")
    why = []
    if a.rom_limit and rom_b > a.rom_limit:
        why.append(f"ROM {rom_b} B > {a.rom_limit} B (over by {rom_b - a.rom_limit} B)")
    if a.ram_limit and ram_b > a.ram_limit:
        why.append(f"RAM {ram_b} B > {a.ram_limit} B (over by {ram_b - a.ram_limit} B)")
    if why:
        print("pic_mapsize: check FAILED: " + "; ".join(why), file=sys.stderr)
        return 1
    return 0

if __name__ == "__main__":
    sys.exit(main())
