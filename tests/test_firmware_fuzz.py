"""Firmware link fuzzing: >= 10^6 random and mutated frames through the receive path of
the host build under ASan and UBSan (firmware/test/fuzz_link.c checks every valid frame
handled exactly once and in order, nothing else handled, every byte accounted for, every
corrupt frame counted); optionally the coverage-guided libFuzzer variant."""

import importlib.util
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import require_or_skip

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("wmr_fw", ROOT / "firmware" / "host" / "wmr_fw.py")
wmr_fw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wmr_fw)

SAN_ENV = dict(os.environ, ASAN_OPTIONS="halt_on_error=1:detect_leaks=1",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")


def test_million_frames_under_sanitizers(tmp_path):
    out = wmr_fw.build(tmp_path, targets=("fuzz-bin",))
    r = subprocess.run([str(out / "fuzz_link"), "--frames", "1000000", "--seed", "20240"],
                       capture_output=True, text=True, env=SAN_ENV, timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr
    s = json.loads(r.stdout)
    assert s["frames"] >= 10**6
    assert s["valid"] + s["corrupt"] == s["frames"] and s["corrupt"] > 4 * 10**5
    assert s["handled"] == s["valid"] - s["bad_content"]   # no valid frame lost
    assert s["rx_bad_msg"] == s["bad_content"]
    rejected = s["rx_bad_header"] + s["rx_bad_crc"] + s["rx_truncated"]
    assert rejected >= s["corrupt_framelike"]               # each counted at least once


def test_libfuzzer_variant(tmp_path):
    if shutil.which("clang") is None:
        require_or_skip("clang not installed (apt-get install clang libclang-rt-14-dev)")
    r = subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), "fuzz-libfuzzer", f"O={tmp_path}",
                        "LF_RUNS=20000"], capture_output=True, text=True, env=SAN_ENV, timeout=600)
    if "-fsanitize=fuzzer" in r.stderr and "unsupported" in r.stderr:
        require_or_skip("clang without libFuzzer runtime (apt-get install libclang-rt-14-dev)")
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    assert "Done 20000 runs" in r.stderr
