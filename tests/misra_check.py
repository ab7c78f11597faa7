"""cppcheck 2.10's MISRA C:2012 addon over a set of C files: one runner and one classifier for
the generated C (derive/fixedpoint/misra-deviations.toml) and the hand-written firmware
(firmware/misra-deviations.toml); tests/test_misra.py asserts on them.

A suite's toml lists explicit [[configuration]]s (files, defines, include dirs: the builds)
and the [[unchecked]] configurations of the ones cppcheck tries by itself (run without -D,
it enumerates the #if combinations of each file: every one of those is checked too, in a
run of its own, unless an [[unchecked]] record states why not). A finding passes if its
rule is not Mandatory and a [[deviation]] (Required) or [[advisory]] (Advisory) record
covers it. Run as a script for the report per file:

    .venv/bin/python tests/misra_check.py firmware|generated [--only src/fw_app.c]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RULES = tomllib.loads((ROOT / "derive" / "fixedpoint" / "misra-rules.toml").read_text())["rules"]
#: one line per finding: file, line, column, id, severity, message
TEMPLATE = "{file}\t{line}\t{column}\t{id}\t{severity}\t{message}"
#: sdcc's keywords, read as nothing (cppcheck does not know them); force-included with
#: --include, not -D, so that cppcheck still enumerates a file's configurations itself.
#: Findings in this file are not the project's and are dropped.
PRELUDE_NAME = "misra-sdcc-prelude.h"
PRELUDE = """/* sdcc keywords and qualifiers, read as nothing by cppcheck */
#define __data
#define __code
#define __naked
#define __wparam
#define __interrupt(n)
#define __at(a)
#define __asm__(s)
"""
SUITES = {
    "generated": ROOT / "derive" / "fixedpoint" / "misra-deviations.toml",
    "firmware": ROOT / "firmware" / "misra-deviations.toml",
}


def cppcheck_exe() -> str | None:
    return shutil.which("cppcheck")


@dataclass(frozen=True)
class Run:
    """One cppcheck invocation: an explicit configuration, or one configuration cppcheck
    tries for one file (cfg: its name as cppcheck prints it; "" = no macro defined)."""
    label: str
    files: tuple[str, ...]
    defines: tuple[str, ...]
    includes: tuple[str, ...]
    platform: str | None = None
    cfg: str | None = None     # set for the configurations cppcheck tries


@dataclass
class Suite:
    """A suite's records and the tree (a temporary copy) its runs read."""
    name: str
    records: dict
    tree: Path
    toolchain_inc: list[str] = field(default_factory=list)

    @property
    def configurations(self) -> list[dict]:
        return self.records["configuration"]

    def deviations(self) -> list[dict]:
        return self.records.get("deviation", []) + self.records.get("advisory", [])


def load_records(name: str) -> dict:
    return tomllib.loads(SUITES[name].read_text())


def toolchain_includes() -> list[str]:
    """The PIC toolchain's header dirs (sdcc's pic16 and device headers) from tools/pil-env.sh,
    or [] when it is not built."""
    r = subprocess.run(["bash", str(ROOT / "tools" / "pil-env.sh")], capture_output=True,
                       text=True, check=False)
    env = dict(line.split("=", 1) for line in r.stdout.splitlines() if "=" in line)
    prefix = env.get("PIL_SDCC_PREFIX", "")
    if r.returncode != 0 or not prefix:
        return []
    dirs = [Path(prefix) / "share" / "sdcc" / "include" / "pic16",
            Path(prefix) / "share" / "sdcc" / "non-free" / "include" / "pic16"]
    return [str(d) for d in dirs if d.is_dir()] if all(d.is_dir() for d in dirs) else []


def prepare(name: str, dest: Path) -> Suite:
    """Copy what the suite's runs read into dest (cppcheck writes dump files next to them)."""
    records = load_records(name)
    dest.mkdir(parents=True, exist_ok=True)
    if name == "generated":
        shutil.copytree(ROOT / "generated" / "paper" / "c", dest, dirs_exist_ok=True)
    else:
        shutil.copytree(ROOT / "firmware" / "src", dest / "src")
        shutil.copytree(ROOT / "generated" / "paper" / "c", dest / "law")
        r = subprocess.run([sys.executable, str(ROOT / "firmware" / "tools" / "gen_config.py"),
                            "--robot", str(ROOT / "robots" / "paper.toml"),
                            "--board", str(ROOT / "firmware" / "board.toml"),
                            "--manifest", str(ROOT / "generated" / "paper" / "c" / "manifest.json"),
                            "--out", str(dest / "gen")],
                           capture_output=True, text=True, check=False, cwd=ROOT)
        if r.returncode != 0:
            raise RuntimeError(f"gen_config.py failed: {r.stderr[-2000:]}")
    (dest.parent / PRELUDE_NAME).write_text(PRELUDE)
    return Suite(name, records, dest, toolchain_includes())


def _cfg_defines(cfg: str) -> list[str]:
    return [f"-D{m}" for m in cfg.split(";") if m]


def explicit_runs(suite: Suite) -> list[Run]:
    runs = []
    for c in suite.configurations:
        runs.append(Run(c["name"], tuple(c.get("files", ["wmr_control.c"])), tuple(c["defines"]),
                        tuple(c.get("includes", ["."])), c.get("platform")))
    return runs


def needs_toolchain(run: Run) -> bool:
    return "@toolchain" in run.includes


def _args(suite: Suite, run: Run) -> list[str]:
    inc = []
    for d in run.includes:
        inc += [f"-I{t}" for t in suite.toolchain_inc] if d == "@toolchain" else [f"-I{d}"]
    args = ["--std=c99", f"--include={suite.tree.parent / PRELUDE_NAME}", *inc, *run.defines]
    if run.platform:
        args.append(f"--platform={run.platform}")
    return args


def tried_configurations(suite: Suite) -> dict[str, list[str]]:
    """{file: the configurations cppcheck tries for it with no -D} for every .c file of the
    suite's configurations, with the project's include dirs (auto_includes; not the
    toolchain's: the PIC device headers are read in the explicit PIC configurations)."""
    files = sorted({f for c in suite.configurations for f in c.get("files", ["wmr_control.c"])})
    inc = suite.records.get("auto_includes", ["."])
    r = subprocess.run([cppcheck_exe(), "--std=c99", f"--include={suite.tree.parent / PRELUDE_NAME}",
                        *[f"-I{d}" for d in inc], *files],
                       cwd=suite.tree, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"cppcheck exit {r.returncode}: {r.stderr[-2000:]}")
    out: dict[str, list[str]] = {f: [] for f in files}
    for line in r.stdout.splitlines():
        m = re.fullmatch(r"Checking (\S+?)(?:: (.*))?\s*\.\.\.", line.strip())
        if m and m.group(1) in out:
            out[m.group(1)].append(m.group(2) or "")
    return out


def unchecked_record(suite: Suite, file: str, cfg: str) -> dict | None:
    for rec in suite.records.get("unchecked", []):
        if file in rec["files"] and cfg in rec["cfg"]:
            return rec
    return None


def auto_runs(suite: Suite, tried: dict[str, list[str]]) -> list[Run]:
    """One run per (file, configuration cppcheck tries) that no [[unchecked]] record excuses."""
    inc = tuple(suite.records.get("auto_includes", ["."]))
    runs = []
    for f, cfgs in tried.items():
        for cfg in cfgs:
            if unchecked_record(suite, f, cfg) is not None:
                continue
            defines = tuple(_cfg_defines(cfg)) if cfg else ("--max-configs=1",)
            runs.append(Run(f"{f} [{cfg or 'no macro defined'}]", (f,), defines, inc, None, cfg))
    return runs


def run_misra(suite: Suite, run: Run) -> list[dict]:
    """Findings of `cppcheck --addon=misra` for one run, files relative to the tree; findings
    in files outside the tree (the toolchain's headers, the prelude) are dropped."""
    with tempfile.TemporaryDirectory(dir=suite.tree.parent) as tmp:
        work = Path(tmp) / "t"        # own copy: cppcheck writes its dumps next to the sources
        shutil.copytree(suite.tree, work, symlinks=True)
        r = subprocess.run([cppcheck_exe(), "--addon=misra", "-q", f"--template={TEMPLATE}",
                            *_args(suite, run), *run.files],
                           cwd=work, capture_output=True, text=True, check=False)
        if r.returncode != 0:
            raise AssertionError(f"{run.label}: cppcheck exit {r.returncode}: {r.stderr[-2000:]}")
        out, seen = [], set()
        for line in r.stderr.splitlines():
            parts = line.split("\t")
            if len(parts) != 6 or not parts[1].isdigit():  # the code excerpt under a finding
                continue
            f, ln, col, ident, sev, msg = parts
            p = Path(f) if os.path.isabs(f) else work / f
            try:
                rel = os.path.normpath(p.resolve().relative_to(work.resolve()))
            except ValueError:
                continue
            key = (rel, int(ln), int(col), ident)
            if key in seen or ident == "toomanyconfigs":  # (--max-configs=1 asks for it)
                continue
            seen.add(key)
            out.append({"file": rel, "line": int(ln), "column": int(col), "id": ident,
                        "severity": sev, "message": msg, "run": run.label})
    return out


def _macro_lines(text: list[str], macros: set[str]) -> set[int]:
    """Line numbers (1-based) of the #define of each macro in `macros`, continuations in."""
    lines, inside = set(), False
    for i, t in enumerate(text, 1):
        m = re.match(r"\s*#\s*define\s+(\w+)", t)
        if m:
            inside = m.group(1) in macros
        if inside:
            lines.add(i)
        if not t.rstrip().endswith("\\"):
            inside = False
    return lines


def _covers(rec: dict, cat: str, f: dict, src: str, text: list[str]) -> bool:
    """Whether record rec covers finding f (rule already equal). A record with `macros`
    covers the finding inside the #define of one of them or at a call of one (cppcheck
    points at the call it expanded); one with `files` covers the findings in those files,
    on lines matching `pattern` if it has one (a regex)."""
    if "macros" in rec:
        macros = set(rec["macros"])
        if f["line"] in _macro_lines(text, macros):
            return True
        at = src[max(f["column"] - 1, 0):]
        return any(re.match(rf"{m}\b", at) for m in macros)
    if f["file"] not in rec["files"] and Path(f["file"]).name not in rec["files"]:
        return False
    if "pattern" in rec:
        return re.search(rec["pattern"], src) is not None
    return cat == "Advisory"


def classify(suite: Suite, findings: list[dict]) -> tuple[list[dict], dict[int, int]]:
    """(problems, {record index: findings it covers}); a problem is a finding with `why`."""
    texts: dict[str, list[str]] = {}
    records = suite.deviations()
    used: dict[int, int] = {}
    problems = []
    for f in findings:
        if f["file"] not in texts:
            p = suite.tree / f["file"]
            texts[f["file"]] = p.read_text().splitlines() if p.is_file() else []
        text = texts[f["file"]]
        src = text[f["line"] - 1] if 0 < f["line"] <= len(text) else ""
        m = re.fullmatch(r"misra-c2012-(\d+\.\d+)", f["id"])
        if m is None:                  # a cppcheck error (e.g. a file it could not parse)
            problems.append({**f, "why": f"{f['id']} ({f['severity']}): {f['message']}"})
            continue
        rule = m.group(1)
        cat = RULES.get(rule)
        if cat is None:
            problems.append({**f, "why": f"MISRA {rule}: rule missing from misra-rules.toml"})
            continue
        if cat == "Mandatory":
            problems.append({**f, "why": f"MISRA {rule}: Mandatory (no deviation possible)"})
            continue
        hit = next((k for k, rec in enumerate(records)
                    if rec["rule"] == rule and _covers(rec, cat, f, src, text)), None)
        if hit is None:
            problems.append({**f, "why": f"MISRA {rule} ({cat}): neither fixed nor recorded: "
                                          f"{src.strip()}"})
        else:
            used[hit] = used.get(hit, 0) + 1
    return problems, used


def check_records(records: dict) -> list[str]:
    """Format errors of a suite's records (the keys each kind must have)."""
    errs = []
    for rec in records.get("deviation", []):
        if RULES.get(rec["rule"]) != "Required":
            errs.append(f"deviation {rec['rule']}: not a Required rule")
        for k in ("scope", "reason", "safe_because"):
            if not rec.get(k):
                errs.append(f"deviation {rec['rule']}: no {k}")
        if not rec.get("macros") and not (rec.get("files") and rec.get("pattern")):
            errs.append(f"deviation {rec['rule']}: needs macros, or files and a pattern")
    for rec in records.get("advisory", []):
        if RULES.get(rec["rule"]) != "Advisory":
            errs.append(f"advisory {rec['rule']}: not an Advisory rule")
        if not rec.get("files") or not rec.get("scope") or not rec.get("reason"):
            errs.append(f"advisory {rec['rule']}: needs files, scope and reason")
    for rec in records.get("unchecked", []):
        if not rec.get("files") or "cfg" not in rec or not rec.get("reason"):
            errs.append(f"unchecked {rec}: needs files, cfg and reason")
    return errs


def run_all(suite: Suite, runs: list[Run], jobs: int = 2) -> dict[str, list[dict]]:
    with ThreadPoolExecutor(max_workers=jobs) as ex:
        return dict(zip([r.label for r in runs], ex.map(lambda r: run_misra(suite, r), runs)))


def report_lines(problems: dict[str, list[dict]], bucket=lambda f: f) -> dict[str, list[str]]:
    """{file (or bucket): one line per unrecorded finding, with the runs it was found in}."""
    seen: dict[str, dict[tuple, list[str]]] = {}
    for label, found in problems.items():
        for p in found:
            key = (p["file"], p["line"], p["column"], p["why"])
            seen.setdefault(bucket(p["file"]), {}).setdefault(key, []).append(label)
    return {b: [f"{f}:{ln}:{col}: {why}  [{', '.join(labels[:3])}"
                f"{f' +{len(labels) - 3}' if len(labels) > 3 else ''}]"
                for (f, ln, col, why), labels in sorted(lines.items())]
            for b, lines in seen.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="MISRA C:2012 report per file (cppcheck addon)")
    ap.add_argument("suite", choices=sorted(SUITES))
    ap.add_argument("--only", metavar="FILE.c",
                    help="only the runs of this .c file (e.g. src/fw_app.c) and the findings "
                         "in it and in headers")
    a = ap.parse_args(argv)
    if cppcheck_exe() is None:
        print("misra_check: cppcheck not installed (apt-get install cppcheck)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        suite = prepare(a.suite, Path(tmp) / "tree")
        runs = explicit_runs(suite)
        if not suite.toolchain_inc:
            skipped = [r.label for r in runs if needs_toolchain(r)]
            runs = [r for r in runs if not needs_toolchain(r)]
            if skipped:
                print(f"not run (no PIC toolchain: make pil-toolchain): {skipped}")
        runs += auto_runs(suite, tried_configurations(suite))
        if a.only:
            runs = [r for r in runs if a.only in r.files]
            if not runs:
                print(f"misra_check: {a.only} is in no configuration", file=sys.stderr)
                return 2
        results = run_all(suite, runs)
        problems = {label: classify(suite, found)[0] for label, found in results.items()}
        lines = report_lines(problems)
        if a.only:                     # that file, and the headers its runs read
            lines = {f: v for f, v in lines.items() if f == a.only or f.endswith(".h")}
        pending = set(suite.records.get("pending", []))
        print(f"{len(runs)} runs, {sum(map(len, results.values()))} findings; "
              f"not fixed nor recorded, per file:")
        for f in sorted(lines):
            print(f"== {f}{' (pending)' if f in pending else ''}: {len(lines[f])}")
            for line in lines[f]:
                print(f"  {line}")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
