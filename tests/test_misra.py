"""cppcheck's MISRA C:2012 addon on the generated C and on the hand-written firmware: no
Mandatory finding, and every other finding fixed or recorded (derive/fixedpoint/ and
firmware/misra-deviations.toml), in every configuration listed there and in every
configuration cppcheck tries by itself unless a record states why it is not checked; no
record without a finding; the READMEs' tables mirror the records. Runner and classifier:
tests/misra_check.py (also a per-file report: `python tests/misra_check.py firmware`)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import misra_check as M
from conftest import require_or_skip

ROOT = M.ROOT
GEN = M.load_records("generated")
FW = M.load_records("firmware")
FW_PENDING = set(FW.get("pending", []))
#: the per-file reports of the firmware: its sources and headers, and the generated headers
#: it includes (gen/: gen_config.py's fw_config.h, fw_formats.h; law/: generated/paper/c)
FW_FILES = sorted(f"src/{p.name}" for p in (ROOT / "firmware" / "src").iterdir()
                  if p.suffix in (".c", ".h")) + ["gen/fw_config.h", "gen/fw_formats.h", "law"]


def _bucket(file: str) -> str:
    return "law" if file.startswith("law/") else file


def _need_cppcheck() -> None:
    if M.cppcheck_exe() is None:
        require_or_skip("cppcheck not installed (apt-get install cppcheck)")


class Results:
    """A suite's runs and their findings: explicit configurations, then the configurations
    cppcheck tries (tried: {file: [configuration]}); missing: runs not possible here."""

    def __init__(self, suite: M.Suite):
        self.suite = suite
        explicit = M.explicit_runs(suite)
        self.missing = [r.label for r in explicit if M.needs_toolchain(r) and not suite.toolchain_inc]
        self.tried = M.tried_configurations(suite)
        self.runs = [r for r in explicit if r.label not in self.missing] + \
            M.auto_runs(suite, self.tried)
        self.findings = M.run_all(suite, self.runs)
        self.problems: dict[str, list[dict]] = {}
        self.used: dict[int, int] = {}
        for label, found in self.findings.items():
            problems, used = M.classify(suite, found)
            self.problems[label] = problems
            for k, n in used.items():
                self.used[k] = self.used.get(k, 0) + n

    def problems_in(self, bucket: str) -> list[str]:
        """Unrecorded findings in one file (or bucket), one line each, over all runs."""
        return M.report_lines(self.problems, _bucket).get(bucket, [])


@pytest.fixture(scope="module")
def gen_results(tmp_path_factory) -> Results:
    _need_cppcheck()
    return Results(M.prepare("generated", tmp_path_factory.mktemp("misra-gen") / "tree"))


@pytest.fixture(scope="module")
def fw_results(tmp_path_factory) -> Results:
    _need_cppcheck()
    return Results(M.prepare("firmware", tmp_path_factory.mktemp("misra-fw") / "tree"))


def test_rule_table_is_misra_c2012():
    """16 Mandatory rules (with Amendment 1), 32 Advisory, every number of every chapter."""
    cats = {}
    for rule, cat in M.RULES.items():
        cats.setdefault(cat, set()).add(rule)
    assert cats["Mandatory"] == {"9.1", "12.5", "13.6", "17.3", "17.4", "17.6", "19.1",
                                 "21.13", "21.17", "21.18", "21.19", "21.20", "22.2",
                                 "22.4", "22.5", "22.6"}
    assert len(cats["Advisory"]) == 32 and {"12.1", "12.3", "2.5", "15.5"} <= cats["Advisory"]
    assert set(cats) == {"Mandatory", "Required", "Advisory"}


@pytest.mark.parametrize("records", [GEN, FW], ids=["generated", "firmware"])
def test_records_are_well_formed(records):
    """Deviations only of Required rules, with scope, reason, safe_because and a locator;
    Advisory records of Advisory rules; every [[unchecked]] configuration has its reason."""
    assert not M.check_records(records)


@pytest.mark.parametrize("config", [c["name"] for c in GEN["configuration"]])
def test_generated_c_misra_clean(gen_results, config):
    """No Mandatory finding; every Required/Advisory finding is covered by a record."""
    assert gen_results.findings[config], "cppcheck reported nothing at all: the addon did not run"
    problems = gen_results.problems[config]
    assert not problems, f"{config}: {len(problems)} findings not fixed nor recorded:\n" + \
        "\n".join(f"{p['file']}:{p['line']}: {p['why']}" for p in problems[:40])


def test_generated_c_every_cppcheck_configuration(gen_results):
    """The configurations cppcheck tries by itself on wmr_control.c (no -D): each is clean,
    or an [[unchecked]] record says why it is not checked."""
    tried = gen_results.tried["wmr_control.c"]
    assert len(tried) >= 2, tried
    problems = [line for b in {_bucket(p["file"]) for ps in gen_results.problems.values()
                               for p in ps} for line in gen_results.problems_in(b)]
    assert not problems, "\n".join(problems[:40])


@pytest.mark.parametrize("file", FW_FILES)
def test_firmware_misra_clean(fw_results, file):
    """Per file, over the firmware's configurations (host, motion, axis, axis4520) and the
    ones cppcheck tries: no Mandatory finding, every other one fixed or recorded. A file in
    the toml's `pending` list (its owner has not cleaned it yet) is reported as xfail."""
    problems = fw_results.problems_in(file)
    if file in FW_PENDING:
        if problems:
            pytest.xfail(f"pending (firmware/misra-deviations.toml): {len(problems)} findings "
                         "not fixed nor recorded:\n" + "\n".join(problems))
        pytest.fail(f"{file} is clean: remove it from `pending` in firmware/misra-deviations.toml")
    assert not problems, f"{file}: {len(problems)} findings not fixed nor recorded:\n" + \
        "\n".join(problems)


def test_firmware_pic_configurations_ran(fw_results):
    """The PIC configurations read the toolchain's device headers: without it they cannot run."""
    if fw_results.missing:
        require_or_skip(f"PIC toolchain not built (make pil-toolchain): {fw_results.missing} not checked")
    for c in FW["configuration"]:
        assert fw_results.findings[c["name"]], f"{c['name']}: no finding at all: the addon did not run"


def test_firmware_findings_all_reported(fw_results):
    """Every unrecorded finding lies in a file that has its own report above."""
    stray = sorted({p["file"] for ps in fw_results.problems.values() for p in ps
                    if _bucket(p["file"]) not in FW_FILES})
    assert not stray, stray


def test_every_firmware_c_file_is_checked():
    """Each .c file under firmware/ is in a configuration or listed as not checked, with why."""
    checked = {f for c in FW["configuration"] for f in c["files"]}
    skipped = {e["file"]: e["reason"] for e in FW["not_checked"]}
    fw = ROOT / "firmware"
    have = {p.relative_to(fw).as_posix() for p in fw.rglob("*.c")}
    assert have == checked | set(skipped), (have - checked - set(skipped), checked | set(skipped) - have)
    assert not checked & set(skipped) and all(skipped.values())
    assert FW_PENDING <= checked


@pytest.mark.parametrize("which", ["generated", "firmware"])
def test_every_record_is_used(request, which):
    """A record that no finding needs any more is stale, and so is an [[unchecked]] record of
    a configuration cppcheck no longer tries: remove it (and its README row)."""
    res = request.getfixturevalue("gen_results" if which == "generated" else "fw_results")
    if res.missing:
        require_or_skip(f"PIC toolchain not built: {res.missing} not run, records cannot be judged")
    stale = [f"{r['rule']}: {r['scope'][:60]}" for k, r in enumerate(res.suite.deviations())
             if k not in res.used]
    assert not stale, f"records without a finding: {stale}"
    for rec in res.suite.records.get("unchecked", []):
        for f in rec["files"]:
            for cfg in rec["cfg"]:
                assert cfg in res.tried.get(f, []), f"{f}: cppcheck no longer tries {cfg!r}"


def _readme_rows(readme: Path) -> list[tuple[str, str]]:
    text = readme.read_text()
    sec = text[text.index("## MISRA C:2012"):]
    return re.findall(r"^\| *(\d+\.\d+) *\| *(Required|Advisory) *\|", sec, re.M)


@pytest.mark.parametrize("records, readme", [(GEN, ROOT / "derive" / "fixedpoint" / "README.md"),
                                             (FW, ROOT / "firmware" / "README.md")],
                         ids=["generated", "firmware"])
def test_readme_mirrors_the_records(records, readme):
    """The README's MISRA section has one table row per deviation and Advisory record."""
    want = [(r["rule"], "Required") for r in records.get("deviation", [])] + \
        [(r["rule"], "Advisory") for r in records.get("advisory", [])]
    assert sorted(_readme_rows(readme)) == sorted(want)


PROBE = ("\nint16_t wmr_misra_probe(int16_t x);\nint16_t wmr_misra_probe(int16_t x)\n{\n"
         "    int16_t y = x;\n    if (x > 0) {\n        y = 1;\n    } else if (x < 0) {\n"
         "        y = -1;\n    }\n    return y;\n}\n")


@pytest.mark.parametrize("which, file, config",
                         [("generated", "wmr_control.c", "host"), ("firmware", "src/fw_proto.c", "host")])
def test_check_catches_an_unrecorded_finding(request, which, file, config):
    """The classifier is not vacuous: a Required violation (rule 15.7, an if ... else if
    chain without a final else) added to a checked file is reported in that file."""
    suite = request.getfixturevalue("gen_results" if which == "generated" else "fw_results").suite
    p = suite.tree / file
    src = p.read_text()
    try:
        p.write_text(src + PROBE)
        run = next(r for r in M.explicit_runs(suite) if r.label == config)
        problems, _ = M.classify(suite, M.run_misra(suite, run))
    finally:
        p.write_text(src)
    assert any(q["file"] == file and "MISRA 15.7 (Required): neither fixed nor recorded" in q["why"]
               for q in problems), problems
