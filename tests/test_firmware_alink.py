"""The axis link (firmware/src/fw_alink.c): fuzzed under ASan + UBSan and libFuzzer, and in
closed loop on the host build (motion controller + two axis controllers joined by its real
frames): round trip of every reply field, timeouts counted, the axis watchdog."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("wmr_fw", ROOT / "firmware" / "host" / "wmr_fw.py")
wmr_fw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wmr_fw)
SAN_ENV = {**os.environ, "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=1",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
RATES = tomllib.loads((ROOT / "robots" / "paper.toml").read_text())["rates"]
DIV = round(RATES["current_hz"] / RATES["motion_hz"])


def toolchain_missing(why: str):
    """Skip, or fail when CI demands the toolchain (WMR_REQUIRE_TOOLCHAIN=1)."""
    if os.environ.get("WMR_REQUIRE_TOOLCHAIN") == "1":
        pytest.fail(f"{why} (WMR_REQUIRE_TOOLCHAIN=1)")
    pytest.skip(why)


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    return wmr_fw.build(tmp_path_factory.mktemp("fw_alink"), targets=("lib", "fuzz-bin"))


def test_million_frames_each_end_under_sanitizers(build):
    out = build
    subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), f"O={out}", f"{out}/fuzz_alink"],
                   check=True, capture_output=True)
    r = subprocess.run([str(out / "fuzz_alink"), "--frames", "1000000", "--seed", "7"],
                       capture_output=True, text=True, env=SAN_ENV, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    for end in ("axis", "master"):
        e = s[end]
        assert e["frames"] == 10**6 and e["valid"] + e["corrupt"] == e["frames"]
        assert e["corrupt"] > 3 * 10**5
        assert e["accepted"] == e["valid"]          # every valid frame, and nothing else
    # frames redrawn because the wire would have held a valid frame across chunks: rare
    assert s["redrawn_ambiguous"] < 10**3


def test_libfuzzer_variant(tmp_path):
    if shutil.which("clang") is None:
        toolchain_missing("clang not installed (apt-get install clang libclang-rt-14-dev)")
    r = subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), "fuzz-libfuzzer", f"O={tmp_path}",
                        "LF_RUNS=20000"], capture_output=True, text=True, env=SAN_ENV, timeout=900)
    if "-fsanitize=fuzzer" in r.stderr and "unsupported" in r.stderr:
        toolchain_missing("clang without libFuzzer runtime (apt-get install libclang-rt-14-dev)")
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    assert r.stderr.count("Done 20000 runs") == 2     # PC link and axis link


@pytest.fixture()
def fw(build):
    f = wmr_fw.Firmware(build / "libwmr_fw.so")
    return f


def test_reply_fields_reach_telemetry_and_status(fw):
    """Encoder counts, currents and duty travel axis -> master in the replies."""
    fw.set_sensors((0, 0), (512 + 60, 512 - 30))     # +1.17 A right, -0.59 A left
    fw.send(0x03, 1, p_d=[wmr_fw.q16(1.0), wmr_fw.q16(1.0)], p_d_dot=[0, 0], p_d_ddot=[0, 0])
    fw.send(0x01, 2, mode=wmr_fw.MODE_COMPUTED_TORQUE)
    fw.run(5 * DIV)
    p = fw.peek()
    cpa = tomllib.loads((ROOT / "firmware" / "board.toml").read_text())["adc"]["counts_per_amp"]
    # i_meas as the master sees it: the axes' 10-bit ADC through the axis link (Q16 amps);
    # i_meas has 12 fractional bits (manifest), so within 2^-12 A + the scale's rounding
    assert abs(p["i_meas"][0] / 65536 - 60 / cpa) < 2**-11
    assert abs(p["i_meas"][1] / 65536 + 30 / cpa) < 2**-11
    # duty: the axes' value when they answered the last request (the current loop has run
    # on since): same sign, both non-zero
    assert all(d != 0 and (d > 0) == (a > 0) for d, a in zip(p["duty"], p["axis_duty"]))
    assert p["axis_on"] == [1, 1]
    # encoders: 52 counts forward on both wheels -> odometry moves forward (+y at phi = 0)
    y0 = p["q"][1]
    for k in range(1, 11):
        fw.set_sensors((52 * k, 52 * k), (512, 512))
        fw.run(DIV)
    assert fw.peek()["q"][1] > y0
    s = fw.status()
    assert s["axis_timeouts_r"] == 0 and s["axis_timeouts_l"] == 0
    assert s["axis_rx_bad"] == 0 and s["axis_link_bad_r"] == 0 and s["axis_link_bad_l"] == 0
    fw.run(20 * DIV)                                  # one telemetry period more
    tlm = [f for i, _, f in wmr_fw.decode_stream(fw.tx()) if i == 0x81]
    assert tlm[-1]["flags"] & wmr_fw.FLAG_BRIDGE_R and tlm[-1]["flags"] & wmr_fw.FLAG_BRIDGE_L


def test_reversed_axis_reports_wheel_direction(fw):
    """One image for both wheels: the strap pins say the left motor runs backwards; the
    wheel's values the master sees are the same as with a forward motor."""
    def run(rev):
        fw.reset()
        if rev:
            fw.axis_set_id(1, wmr_fw.AXIS_ID_WHEEL | wmr_fw.AXIS_ID_REVERSE)
        fw.set_sensors((0, 0), (512 + 40, 512 + 40))
        fw.send(0x03, 1, p_d=[wmr_fw.q16(1.0), wmr_fw.q16(0.5)], p_d_dot=[0, 0], p_d_ddot=[0, 0])
        fw.send(0x01, 2, mode=wmr_fw.MODE_COMPUTED_TORQUE)
        for k in range(1, 21):
            fw.set_sensors((30 * k, 20 * k), (512 + 40, 512 + 40))
            fw.run(DIV)
        return fw.peek(), fw.pwm()[0]
    (p0, d0), (p1, d1) = run(False), run(True)
    assert p0["q"] == p1["q"] and p0["i_meas"] == p1["i_meas"] and p0["duty"] == p1["duty"]
    assert d0 == d1                                   # wheel-direction duty
    assert p1["axis_duty"][1] == -p0["axis_duty"][1] != 0   # the motor's own is negated


def test_axis_watchdog_and_timeouts(fw):
    """Cut the bus to the right axis: its bridge goes off within 2 motion periods, the
    master counts one timeout per motion period; the left axis keeps running."""
    fw.set_sensors((0, 0), (512 + 60, 512 - 60))
    fw.send(0x03, 1, p_d=[wmr_fw.q16(1.0), wmr_fw.q16(1.0)], p_d_dot=[0, 0], p_d_ddot=[0, 0])
    fw.send(0x01, 2, mode=wmr_fw.MODE_COMPUTED_TORQUE)
    fw.run(3 * DIV)
    assert fw.peek()["axis_on"] == [1, 1]
    fw.axis_cut(0)
    off = None
    for t in range(1, 4 * DIV):
        fw.run(1)
        p = fw.peek()
        if off is None and p["axis_on"][0] == 0:
            off = t
            assert p["axis_duty"][0] == 0 and fw.pwm()[0][0] == 0
    assert off == 2 * DIV, off                       # the last request came at the cut
    assert fw.peek()["axis_on"][1] == 1
    n0 = fw.status()["axis_timeouts_r"]
    fw.run(10 * DIV)
    assert fw.status()["axis_timeouts_r"] - n0 == 10 and fw.status()["axis_timeouts_l"] == 0
    fw.axis_cut(0, False)                             # back: the next request turns it on
    fw.run(DIV + 1)
    assert fw.peek()["axis_on"] == [1, 1]
    assert fw.peek()["axis_link_bad"][0] >= 10       # the axis saw the SEQ gap
