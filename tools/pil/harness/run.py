"""Build, simulate, compare, report (the CLI of tools.pil.harness)."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import statistics
import struct
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jinja2

from wmrio.render import environment as wmrio_environment

from . import asmstrip

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import image_run  # noqa: E402  (tools/pil/image_run.py)
from .spec import (PIC18F4431, PIC18F4520, Function, HarnessError, Plan, function_rates, load_manifest,
                   n_vectors, plan, vectors)

HERE = Path(__file__).resolve().parent
PIL = HERE.parent
ROOT = PIL.parent.parent
TEMPLATE_DIR = HERE / "templates"
sys.path.insert(0, str(PIL))
import gpsim_run  # noqa: E402  (tools/pil/gpsim_run.py: map parsing, dump format)

SDCC_FLAGS = ["-mpic16", "--use-non-free", "--noinvariant", "-Wa,-w1", "--std-c99"]
LINK_FLAGS = ["-mpic16", "--use-non-free", "-Wl,-m", "--use-crt=crt0i.o"]
MUL_DEFINE = '-DWMR_MUL_HEADER="wmr_mul.h"'


def log(msg: str) -> None:
    print(f"pil: {msg}", file=sys.stderr, flush=True)


# ---- toolchain -----------------------------------------------------------------------

class Toolchain:
    def __init__(self) -> None:
        prefix = os.environ.get("PIL_SDCC_PREFIX")
        cands = ([Path(prefix)] if prefix else []) + sorted((ROOT / ".toolchain").glob("sdcc-*"))
        self.sdcc = next((str(p / "bin" / "sdcc") for p in cands if (p / "bin" / "sdcc").exists()), None)
        self.gpsim = shutil.which("gpsim")
        self.gpasm = shutil.which("gpasm")
        self.gpvo = shutil.which("gpvo")
        self.gcc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("gcc")

    def missing(self) -> str | None:
        if not self.sdcc:
            return "no sdcc with the pic16 port in .toolchain/: run `make pil-toolchain`"
        for tool in ("gpsim", "gpasm", "gpvo", "gcc"):
            if not getattr(self, tool):
                return f"{tool} not found: run `make pil-toolchain`"
        r = subprocess.run([self.sdcc, "-mpic16", "-p18f4520", "--version"], capture_output=True, text=True)
        if r.returncode != 0:
            return f"{self.sdcc} has no pic16 port: run `make pil-toolchain`"
        return None

    def version(self) -> str:
        r = subprocess.run([self.sdcc, "-v"], capture_output=True, text=True)
        first = (r.stdout or r.stderr).splitlines()[0].strip()
        deb = Path(self.sdcc).parent.parent.name.removeprefix("sdcc-")
        return f"{first} ({deb}, pic16 port)"


def sh(cmd: list[str], cwd: Path, what: str) -> str:
    r = subprocess.run(cmd, cwd=str(cwd), capture_output=True, text=True)
    if r.returncode != 0:
        tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-15:])
        raise HarnessError(f"{what} failed: {' '.join(cmd)}\n{tail}")
    return r.stdout + r.stderr


# ---- the law: sdcc -S once (cached), then a stripped copy per function -----------------

def law_asm(tc: Toolchain, gen: Path, cache: Path, extra: list[str]) -> Path:
    """wmr_control.c -> .asm for the 18F4520, cached on the content of every input.
    `extra` holds the law's own flags (e.g. MUL_DEFINE for the MULWF multiply)."""
    h = hashlib.sha256()
    h.update(tc.version().encode())
    h.update(" ".join(SDCC_FLAGS + extra).encode())
    for f in sorted(gen.glob("*.[ch]")) + [PIL / "wmr_mul.h"]:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    key = h.hexdigest()[:20]
    out = cache / f"wmr_control-{key}.asm"
    if out.exists():
        return out
    cache.mkdir(parents=True, exist_ok=True)
    srcs = sorted(gen.glob("*.c"))
    if len(srcs) != 1:
        raise HarnessError(f"{gen}: expected one .c file, found {[s.name for s in srcs]}")
    log(f"compiling {srcs[0].relative_to(ROOT) if srcs[0].is_relative_to(ROOT) else srcs[0]} "
        f"with sdcc (slow: sdcc's pic16 port takes minutes on this file; cached in {cache})")
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        sh([tc.sdcc] + SDCC_FLAGS + extra + ["-p18f4520", f"-I{PIL}", f"-I{gen}",
            "-S", "-o", "law.asm", str(srcs[0])], Path(tmp), "sdcc (law)")
        os.replace(Path(tmp) / "law.asm", out)
    return out


def section_sizes(tc: Toolchain, obj: Path) -> dict[str, tuple[int, bool]]:
    """{section: (bytes, is_code)} of a gpasm object, from gpvo."""
    txt = subprocess.run([tc.gpvo, str(obj)], capture_output=True, text=True).stdout
    out = {}
    for blk in txt.split("Section Header")[1:]:
        name = re.search(r"Name\s+(\S+)", blk)
        size = re.search(r"Size of Section\s+(\d+)", blk)
        if name and size:
            out[name.group(1)] = (int(size.group(1)), "Executable code" in blk or "Initialized ROM" in blk)
    return out


# ---- per-function image ---------------------------------------------------------------

def environment() -> jinja2.Environment:
    """The project's one jinja set-up (wmrio.render) on the harness's templates."""
    return wmrio_environment(TEMPLATE_DIR)


def c_lit(v: int, ctype: str) -> str:
    v = int(v)
    if ctype == "int32_t":
        if v == -(1 << 31):
            return "(-INT32_C(2147483647) - 1)"
        return f"INT32_C({v})" if not -32767 <= v <= 32767 else str(v)
    if v == -(1 << 15):
        return "(-32767 - 1)"
    return str(v)


def render(fn: Function, p: Plan, vec: dict, command: str, manifest_path: str) -> str:
    tables = {a.name: [[c_lit(x, a.ctype) for x in row] for row in vec[a.name]] for a in fn.inputs}
    return environment().get_template("pil_harness.c.jinja").render(
        fn=fn, n=p.n, batch=p.batch, tables=tables, command=command,
        manifest_path=manifest_path, device=PIC18F4520.name)


def build_pic(tc: Toolchain, fn: Function, p: Plan, d: Path, gen: Path, asm: Path) -> dict:
    stripped = asmstrip.strip(asm.read_text(), [fn.c_symbol])
    (d / "law.asm").write_text(stripped)
    sh([tc.gpasm, "-w1", "-D__STACK_MODEL_SMALL", "-o", "law.o", "-c", "law.asm"], d, "gpasm (law)")
    law_rom = sum(s for s, code in section_sizes(tc, d / "law.o").values() if code)
    plan(fn, p.n, PIC18F4520, law_rom=law_rom)          # refuses before linking if too big
    sh([tc.sdcc] + SDCC_FLAGS + ["-p18f4520", f"-I{gen}", "-c", "pil_harness.c"], d, "sdcc (harness)")
    out = sh([tc.sdcc] + LINK_FLAGS + ["-p18f4520", "-o", "pil_harness.hex", "pil_harness.o", "law.o"],
             d, "link (harness)")
    if "error" in out.lower():
        raise HarnessError(f"{fn.name}: link: {out.strip().splitlines()[-1]}")
    use = gpsim_run.rom_ram_usage(str(d / "pil_harness.map"))
    return {"law_rom": law_rom, **use}


_DUMP = re.compile(r"^([0-9a-fA-F]{4}):((?:\s+(?:[0-9a-fA-F]{2}|--)){16})")


def simulate(tc: Toolchain, fn: Function, p: Plan, d: Path) -> list[dict]:
    """Run on gpsim; one RAM snapshot per batch -> [{first, count, out, cyc, cal, cycles}]."""
    syms = gpsim_run.parse_map(str(d / "pil_harness.map"))

    def addr(name: str) -> int:
        s = syms.get("_" + name)
        if not s:
            raise HarnessError(f"{fn.name}: symbol {name} not in pil_harness.map")
        return s[0]

    nb = -(-p.n // p.batch)
    lines = [f"load {d / 'pil_harness.cod'}", "p18f4520.BreakOnInvalidRegisterWrite = false",
             f"break e 0x{addr('pil_batch_done'):x}", f"break e 0x{addr('done'):x}"]
    for _ in range(nb):
        lines += ["run", "cycles", "dump r"]
    lines += ["run", "cycles", "quit"]
    (d / "run.stc").write_text("\n".join(lines) + "\n")
    try:
        r = subprocess.run([tc.gpsim, "-i", "-S", "disable", "-c", str(d / "run.stc")],
                           capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise HarnessError(f"{fn.name}: gpsim timed out") from None
    text = r.stdout + r.stderr
    (d / "gpsim.log").write_text(text)
    snaps: list[dict[int, int]] = []
    cur: dict[int, int] | None = None
    cycles: list[int] = []
    for line in text.splitlines():
        m = _DUMP.match(line)
        if m:
            base = int(m.group(1), 16)
            if base == 0 or cur is None:
                cur = {}
                snaps.append(cur)
            for i, tok in enumerate(m.group(2).split()):
                if tok != "--":
                    cur[base + i] = int(tok, 16)
            continue
        m = re.search(r"(\d+) = 0x[0-9a-fA-F]+\s*$", line)
        if m and "gpsim>" in line:
            cycles.append(int(m.group(1)))
    if len(snaps) != nb or len(cycles) != nb + 1:
        raise HarnessError(f"{fn.name}: gpsim stopped early ({len(snaps)} of {nb} batches; "
                           f"see {d / 'gpsim.log'})")

    def rd(snap, name, n, off=0):
        a = addr(name) + off
        try:
            return bytes(snap[a + i] for i in range(n))
        except KeyError:
            raise HarnessError(f"{fn.name}: {name} outside the RAM dump") from None

    res = []
    for k, snap in enumerate(snaps):
        first, count, cal, nbat = struct.unpack("<HHHH", rd(snap, "pil_first", 2) + rd(snap, "pil_count", 2)
                                                + rd(snap, "pil_cal", 2) + rd(snap, "pil_batches", 2))
        res.append({"first": first, "count": count, "cal": cal, "cycles": cycles[k],
                    "out": rd(snap, "pil_out", count * fn.out_bytes),
                    "cyc": list(struct.unpack(f"<{count}H", rd(snap, "pil_cyc", 2 * count)))})
    return res


def host_run(tc: Toolchain, fn: Function, d: Path, gen: Path) -> list[dict]:
    srcs = [str(s) for s in sorted(gen.glob("*.c"))]
    exe = d / "pil_harness_host"
    sh([tc.gcc, "-std=c99", "-O2", "-Wall", "-Wextra", f"-I{gen}", "-o", str(exe),
        str(d / "pil_harness.c")] + srcs, d, "gcc (host harness)")
    out = sh([str(exe)], d, "host harness")
    res = []
    for line in out.splitlines():
        t = line.split()
        if t and t[0] == "batch":
            res.append({"first": int(t[1]), "count": int(t[2]), "out": bytes(int(x, 16) for x in t[3:])})
    return res


def decode(fn: Function, raw: bytes, count: int) -> list[list[int]]:
    fmt = "<" + "".join(({2: "h", 4: "i", 1: "b"}[a.width]) * a.size for a in fn.outputs)
    step = fn.out_bytes
    return [list(struct.unpack(fmt, raw[i * step:(i + 1) * step])) for i in range(count)]


def run_function(tc, fn, p, vec, d: Path, gen: Path, asm: Path, command: str, manifest_rel: str) -> dict:
    d.mkdir(parents=True, exist_ok=True)
    (d / "pil_harness.c").write_text(render(fn, p, vec, command, manifest_rel))
    use = build_pic(tc, fn, p, d, gen, asm)
    pic = simulate(tc, fn, p, d)
    host = host_run(tc, fn, d, gen)
    pic_rows = [r for b in pic for r in decode(fn, b["out"], b["count"])]
    host_rows = [r for b in host for r in decode(fn, b["out"], b["count"])]
    if len(host_rows) != p.n or len(pic_rows) != p.n:
        raise HarnessError(f"{fn.name}: expected {p.n} results, PIC gave {len(pic_rows)}, host {len(host_rows)}")
    bad = [i for i in range(p.n) if pic_rows[i] != host_rows[i]]
    cal = pic[0]["cal"]
    cyc = [c - cal for b in pic for c in b["cyc"]]
    (d / "mismatches.json").unlink(missing_ok=True)
    if bad:
        i = bad[0]
        args = {a.name: [int(x) for x in vec[a.name][i]] for a in fn.inputs}
        (d / "mismatches.json").write_text(json.dumps(
            [{"vector": j, "inputs": {a.name: [int(x) for x in vec[a.name][j]] for a in fn.inputs},
              "pic": pic_rows[j], "host": host_rows[j]} for j in bad], indent=1))
        log(f"{fn.name}: {len(bad)} mismatches, first at vector {i} {args}: PIC {pic_rows[i]} host {host_rows[i]}")
    return {"name": fn.name, "vectors": p.n, "mismatches": len(bad), "cycles_min": min(cyc),
            "cycles_median": statistics.median(cyc), "cycles_max": max(cyc),
            "_rom": use["rom"], "_ram": use["ram"], "_law_rom": use["law_rom"]}


# ---- firmware for the 18F4431 ---------------------------------------------------------

# the firmware images (firmware/Makefile PIC_IMAGES) and where each runs in gpsim
IMAGES = [("motion", "PIC18F26K22", "PIC18F26K22", "motion"),
          ("axis", "PIC18F4431", "PIC18F4520 (stand-in image axis4520: same application, own HAL)", "axis"),
          ("axis4520", "PIC18F4520", "PIC18F4520", "axis")]


def firmware(tc: Toolchain, robot: Path, out: Path, simulate: bool = True, seconds: float = 1.0) -> dict:
    """`make -C firmware pic` into out/firmware (every image, with its fit, stack and
    reentrancy checks), ROM/RAM/stack from each image's map, and, with simulate, each
    image run whole on gpsim (tools/pil/image_run.py). Returns {"images": [...],
    "firmware_4431": {...}} (the axis image's ROM and RAM on the 18F4431)."""
    o = out / "firmware"
    cmd = ["make", "--no-print-directory", "-C", str(ROOT / "firmware"), "pic", f"SDCC={tc.sdcc}",
           f"O={o}", f"ROBOT={robot}"]
    log("building the firmware images (make -C firmware pic)")
    r = subprocess.run(cmd, capture_output=True, text=True)
    text = r.stdout + r.stderr
    (out / "firmware.log").write_text(" ".join(cmd) + "\n" + text)
    images, sims = [], {}
    for name, device, sim_on, kind in IMAGES:
        d = o / "pic" / name
        img = {"name": name, "device": device, "simulated_on": None, "rom_bytes": None,
               "rom_limit": None, "ram_bytes": None, "ram_limit": None, "stack_need": None,
               "stack_reserved": None, "cpu_load": None, "isr_max_cycles": None,
               "latency_max_cycles": None, "deadline_misses": None}
        if (d / "size.json").exists():
            size = json.loads((d / "size.json").read_text())
            img.update({k: size[k] for k in ("rom_bytes", "rom_limit", "ram_bytes", "ram_limit")})
        if (d / "stack.json").exists():
            st = json.loads((d / "stack.json").read_text())
            img.update(stack_need=st["stack_need"], stack_reserved=st["stack_reserved"])
        if simulate and (d / "checks.ok").exists() and name != "axis":
            log(f"running image {name} whole on gpsim for {seconds:g} s")
            run = image_run.motion_run(d, seconds) if kind == "motion" else image_run.axis_run(d, seconds)
            sims[name] = run
            (out / f"image_{name}.json").write_text(json.dumps(run, indent=1) + "\n")
        images.append(img)
    for img in images:
        src = "axis4520" if img["name"] == "axis" else img["name"]
        if src in sims:
            run = sims[src]
            img.update(simulated_on=dict((n, s) for n, _, s, _ in IMAGES)[img["name"]],
                       cpu_load=run["cpu_load"], isr_max_cycles=run["isr_max_cycles"],
                       latency_max_cycles=run["latency_max_cycles"],
                       deadline_misses=run["deadline_misses"])
    ax = next(i for i in images if i["name"] == "axis")
    fw = {"rom_bytes": ax["rom_bytes"], "ram_bytes": ax["ram_bytes"], "rom_limit": ax["rom_limit"],
          "ram_limit": ax["ram_limit"],
          "fits": bool(ax["rom_bytes"] and ax["rom_bytes"] <= ax["rom_limit"] and ax["ram_bytes"] <= ax["ram_limit"]),
          "image": "axis controller (firmware/src/fw_axis.c) on the PIC18F4431"}
    if r.returncode != 0:
        tail = [ln for ln in text.strip().splitlines() if ln.strip()][-1:] or ["?"]
        fw["error"] = f"make -C firmware pic failed: {tail[0][:300]} (log: {out / 'firmware.log'})"
    elif "skipped" in text:
        fw["error"] = text.strip().splitlines()[-1]
    return {"images": images, "firmware_4431": fw}


# ---- main ----------------------------------------------------------------------------

def table(report: dict, per: dict) -> str:
    """The report as a text table; per: rate in Hz of each function (contract.json)."""
    mhz_ips = 10e6
    lines = [f"{'function':<20} {'vectors':>7} {'mism.':>5} {'min':>7} {'median':>7} {'max':>7}  budget",
             "-" * 78]
    for f in report["functions"]:
        hz = per.get(f["name"])
        bud = ""
        if hz:
            cyc_per_period = mhz_ips / hz
            bud = f"{100 * f['cycles_max'] / cyc_per_period:5.1f} % of {cyc_per_period:.0f} cyc @ {hz:g} Hz"
        lines.append(f"{f['name']:<20} {f['vectors']:>7} {f['mismatches']:>5} {f['cycles_min']:>7} "
                     f"{f['cycles_median']:>7g} {f['cycles_max']:>7}  {bud}")
    fw = report["firmware_4431"]
    lines.append(f"firmware PIC18F4431 (axis image): ROM {fw['rom_bytes']} / {fw.get('rom_limit')} B, "
                 f"RAM {fw['ram_bytes']} / {fw.get('ram_limit')} B"
                 + ("" if fw.get("fits") else "  ** DOES NOT FIT **")
                 + (f"  ({fw['error']})" if fw.get("error") else ""))
    for i in report.get("images", []):
        load = "-" if i["cpu_load"] is None else f"{100 * i['cpu_load']:.1f} %"
        lines.append(f"  image {i['name']:<9} {i['device']:<12} ROM {i['rom_bytes']}/{i['rom_limit']} B  "
                     f"RAM {i['ram_bytes']}/{i['ram_limit']} B  stack {i['stack_need']}/{i['stack_reserved']} B  "
                     f"load {load}  isr max {i['isr_max_cycles']}  latency max {i['latency_max_cycles']}  "
                     f"misses {i['deadline_misses']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.pil.harness", description=__doc__)
    ap.add_argument("robot", type=Path, help="robot file, e.g. robots/paper.toml")
    ap.add_argument("--manifest", type=Path, help="default: generated/<robot>/c/manifest.json")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "pil")
    ap.add_argument("--cache", type=Path, default=ROOT / "build" / "pil-cache",
                    help="compiled law assembly, keyed by content (default build/pil-cache)")
    ap.add_argument("--random", type=int, default=200, help="random in-range vectors per function "
                    "(edge and out-of-range vectors come on top)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--functions", help="comma-separated subset (default: all)")
    ap.add_argument("--no-firmware", action="store_true", help="skip the firmware images")
    ap.add_argument("--no-image-runs", action="store_true",
                    help="build the firmware images but do not run them whole on gpsim")
    ap.add_argument("--image-seconds", type=float, default=1.0,
                    help="simulated time of each whole-image run (default 1 s)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--fast-compile", action="store_true",
                    help="sdcc --nolospre --nogcse for the law (about 50x faster to compile)")
    ap.add_argument("--soft-mul", action="store_true",
                    help="build the law without WMR_MUL_HEADER: sdcc's own __mullong for every "
                         "16x16->32 product instead of the MULWF wmr_mul16 (for comparison)")
    a = ap.parse_args(argv)
    try:
        return _main(a)
    except HarnessError as e:
        print(f"pil: {e}", file=sys.stderr)
        return 2


def _main(a) -> int:
    robot = a.robot.resolve()
    if not robot.is_file():
        raise HarnessError(f"cannot read robot file {a.robot}")
    manifest = (a.manifest or ROOT / "generated" / robot.stem / "c" / "manifest.json").resolve()
    gen = manifest.parent
    _, fns = load_manifest(manifest)
    if a.functions:
        want = a.functions.split(",")
        fns = [f for f in fns if f.name in want]
    vecs = {f.name: vectors(f, a.random, a.seed) for f in fns}
    plans = {f.name: plan(f, n_vectors(vecs[f.name])) for f in fns}     # refuses before building
    rates = function_rates(ROOT / "generated" / robot.stem)
    tc = Toolchain()
    why = tc.missing()
    if why:
        raise HarnessError(why)
    extra = (["--nolospre", "--nogcse"] if a.fast_compile else []) + ([] if a.soft_mul else [MUL_DEFINE])
    asm = law_asm(tc, gen, a.cache.resolve(), extra)
    out = a.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(manifest, ROOT)
    command = f"python -m tools.pil.harness {os.path.relpath(robot, ROOT)}"
    log(f"{len(fns)} functions, {sum(p.n for p in plans.values())} vectors, device PIC18F4520")

    def one(f):
        return run_function(tc, f, plans[f.name], vecs[f.name], out / f.name, gen, asm, command, rel)

    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        results = list(ex.map(one, fns))
    fwr = {"images": [], "firmware_4431": {"rom_bytes": None, "ram_bytes": None,
                                           "error": "skipped (--no-firmware)"}} if a.no_firmware \
        else firmware(tc, robot, out, simulate=not a.no_image_runs, seconds=a.image_seconds)
    fw = fwr["firmware_4431"]
    report = {"device": PIC18F4520.name, "compiler": tc.version(),
              "multiply": "sdcc __mullong" if a.soft_mul else "wmr_mul16 (MULWF, tools/pil/wmr_mul.h)",
              "fast_compile": bool(a.fast_compile),
              "functions": [{k: v for k, v in r.items() if not k.startswith("_")} for r in results],
              "firmware_4431": fw, "images": fwr["images"]}
    tmp = out / "report.json.tmp"
    tmp.write_text(json.dumps(report, indent=1) + "\n")
    os.replace(tmp, out / "report.json")
    (out / "images.json").write_text(json.dumps(
        {r["name"]: {"rom": r["_rom"], "ram": r["_ram"], "law_rom": r["_law_rom"]} for r in results},
        indent=1) + "\n")
    print(table(report, rates))
    print(f"report: {os.path.relpath(out / 'report.json', Path.cwd())}")
    total = sum(r["mismatches"] for r in results)
    if total:
        log(f"{total} mismatches between the PIC and the host build")
        return 1
    return 0
