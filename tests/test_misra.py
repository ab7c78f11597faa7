"""cppcheck's MISRA C:2012 addon on the generated C: no Mandatory finding, and every other
finding fixed or recorded (derive/fixedpoint/misra-deviations.toml), in every configuration
listed there; no record without a finding; the README's table mirrors the records."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FP = ROOT / "derive" / "fixedpoint"
GENERATED = ROOT / "generated" / "paper" / "c"
RULES = tomllib.loads((FP / "misra-rules.toml").read_text())["rules"]
RECORDS = tomllib.loads((FP / "misra-deviations.toml").read_text())
CONFIGS = {c["name"]: c["defines"] for c in RECORDS["configuration"]}
#: one line per finding: file, line, column, id, severity, message
TEMPLATE = "{file}\t{line}\t{column}\t{id}\t{severity}\t{message}"


def _cppcheck() -> str:
    exe = shutil.which("cppcheck")
    if exe is None:
        msg = "cppcheck not installed (apt-get install cppcheck)"
        if os.environ.get("WMR_REQUIRE_TOOLCHAIN") == "1":
            pytest.fail(msg + " and WMR_REQUIRE_TOOLCHAIN=1")
        pytest.skip(msg)
    return exe


def run_misra(c_dir: Path, defines: list[str]) -> list[dict]:
    """Findings of `cppcheck --std=c99 --addon=misra` on c_dir/wmr_control.c."""
    r = subprocess.run([_cppcheck(), "--std=c99", "--addon=misra", "-q", f"-I{c_dir}",
                        f"--template={TEMPLATE}", *defines, "wmr_control.c"],
                       cwd=c_dir, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise AssertionError(f"cppcheck exit {r.returncode}: {r.stderr[-2000:]}")
    out = []
    for line in r.stderr.splitlines():
        parts = line.split("\t")
        if len(parts) != 6:        # the code excerpt cppcheck prints under a finding
            continue
        f, ln, col, ident, sev, msg = parts
        out.append({"file": Path(f).name, "line": int(ln), "column": int(col), "id": ident,
                    "severity": sev, "message": msg})
    return out


def _macro_lines(header: str, macros: set[str]) -> set[int]:
    """Line numbers (1-based) of the #define of each macro in `macros`, continuations in."""
    lines, inside = set(), False
    for i, text in enumerate(header.splitlines(), 1):
        m = re.match(r"\s*#\s*define\s+(\w+)", text)
        if m:
            inside = m.group(1) in macros
        if inside:
            lines.add(i)
        if not text.rstrip().endswith("\\"):
            inside = False
    return lines


def classify(findings: list[dict], c_dir: Path) -> tuple[list[str], dict[int, int]]:
    """(problems, {record index: findings it covers}) for the findings of one run."""
    text = {n: (c_dir / n).read_text().splitlines() for n in ("wmr_control.c", "wmr_fixed.h",
                                                              "wmr_control.h")}
    records = RECORDS.get("deviation", []) + RECORDS.get("advisory", [])
    used: dict[int, int] = {}
    problems = []
    for f in findings:
        m = re.fullmatch(r"misra-c2012-(\d+\.\d+)", f["id"])
        if m is None:                  # a cppcheck error (e.g. a file it could not parse)
            problems.append(f"{f['file']}:{f['line']}: {f['id']} ({f['severity']}): {f['message']}")
            continue
        rule = m.group(1)
        cat = RULES.get(rule)
        where = f"{f['file']}:{f['line']}: MISRA {rule}"
        if cat is None:
            problems.append(f"{where}: rule missing from misra-rules.toml")
            continue
        if cat == "Mandatory":
            problems.append(f"{where}: Mandatory (no deviation possible)")
            continue
        src = text[f["file"]][f["line"] - 1] if f["file"] in text else ""
        hit = None
        for k, rec in enumerate(records):
            if rec["rule"] != rule:
                continue
            if "macros" in rec:        # a deviation: in the helpers or at a call of one
                macros = set(rec["macros"])
                if f["file"] == "wmr_fixed.h":
                    ok = f["line"] in _macro_lines("\n".join(text["wmr_fixed.h"]), macros)
                else:                  # cppcheck points at the macro call it expanded
                    at = src[max(f["column"] - 1, 0):]
                    ok = any(re.match(rf"{m}\(", at) for m in macros)
            else:                      # an Advisory record
                ok = cat == "Advisory" and f["file"] in rec["files"]
            if ok:
                hit = k
                break
        if hit is None:
            problems.append(f"{where} ({cat}): neither fixed nor recorded: {src.strip()}")
        else:
            used[hit] = used.get(hit, 0) + 1
    return problems, used


@pytest.fixture(scope="module")
def c_dir(tmp_path_factory) -> Path:
    """A copy of the checked-in C (cppcheck writes its dump files next to the source)."""
    d = tmp_path_factory.mktemp("misra") / "c"
    shutil.copytree(GENERATED, d)
    return d


@pytest.fixture(scope="module")
def runs(c_dir) -> dict[str, list[dict]]:
    return {name: run_misra(c_dir, defines) for name, defines in CONFIGS.items()}


def test_rule_table_is_misra_c2012():
    """16 Mandatory rules (with Amendment 1), 32 Advisory, every number of every chapter."""
    cats = {}
    for rule, cat in RULES.items():
        cats.setdefault(cat, set()).add(rule)
    assert cats["Mandatory"] == {"9.1", "12.5", "13.6", "17.3", "17.4", "17.6", "19.1",
                                 "21.13", "21.17", "21.18", "21.19", "21.20", "22.2",
                                 "22.4", "22.5", "22.6"}
    assert len(cats["Advisory"]) == 32 and {"12.1", "12.3", "2.5", "15.5"} <= cats["Advisory"]
    assert set(cats) == {"Mandatory", "Required", "Advisory"}
    for rec in RECORDS.get("deviation", []):
        assert RULES[rec["rule"]] == "Required", rec["rule"]
        assert rec["scope"] and rec["reason"] and rec["safe_because"] and rec["macros"]
    for rec in RECORDS.get("advisory", []):
        assert RULES[rec["rule"]] == "Advisory", rec["rule"]


@pytest.mark.parametrize("config", list(CONFIGS))
def test_generated_c_misra_clean(runs, c_dir, config):
    """No Mandatory finding; every Required/Advisory finding is covered by a record."""
    findings = runs[config]
    assert findings, "cppcheck reported nothing at all: the addon did not run"
    problems, _ = classify(findings, c_dir)
    assert not problems, f"{config}: {len(problems)} findings not fixed nor recorded:\n" + \
        "\n".join(problems[:40])


def test_every_record_is_used(runs, c_dir):
    """A record that no finding needs any more is stale: remove it (and its README row)."""
    used: dict[int, int] = {}
    for findings in runs.values():
        for k, n in classify(findings, c_dir)[1].items():
            used[k] = used.get(k, 0) + n
    records = RECORDS.get("deviation", []) + RECORDS.get("advisory", [])
    stale = [r["rule"] for k, r in enumerate(records) if k not in used]
    assert not stale, f"records without a finding: {stale}"


def test_readme_mirrors_the_records():
    """derive/fixedpoint/README.md has one table row per deviation and Advisory record."""
    readme = (FP / "README.md").read_text()
    rows = re.findall(r"^\| *(\d+\.\d+) *\| *(Required|Advisory) *\|", readme, re.M)
    want = [(r["rule"], "Required") for r in RECORDS.get("deviation", [])] + \
        [(r["rule"], "Advisory") for r in RECORDS.get("advisory", [])]
    assert sorted(rows) == sorted(want)


def test_check_catches_an_unrecorded_finding(c_dir, tmp_path):
    """The classifier is not vacuous: a Required violation added to the C is reported."""
    bad = tmp_path / "c"
    shutil.copytree(c_dir, bad)
    src = (bad / "wmr_control.c").read_text()
    # rule 15.7: an if ... else if chain without a final else
    src += ("\nint16_t wmr_misra_probe(int16_t x);\nint16_t wmr_misra_probe(int16_t x)\n{\n"
            "    int16_t y = x;\n    if (x > 0) {\n        y = 1;\n    } else if (x < 0) {\n"
            "        y = -1;\n    }\n    return y;\n}\n")
    (bad / "wmr_control.c").write_text(src)
    problems, _ = classify(run_misra(bad, CONFIGS["host"]), bad)
    assert any("MISRA 15.7 (Required): neither fixed nor recorded" in p for p in problems), problems
