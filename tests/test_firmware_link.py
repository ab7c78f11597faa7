"""Firmware link watchdog: without a valid command for the timeout the motors go to zero;
corrupt frames do not feed the watchdog; only SET_MODE re-enables. Also the host
firmware program end to end."""

import importlib.util
import json
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("wmr_fw", ROOT / "firmware" / "host" / "wmr_fw.py")
wmr_fw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wmr_fw)

BOARD = tomllib.loads((ROOT / "firmware" / "board.toml").read_text())
RATES = tomllib.loads((ROOT / "robots" / "paper.toml").read_text())["rates"]
TIMEOUT = round(BOARD["link"]["timeout_s"] * RATES["current_hz"])  # current ticks
DIV = round(RATES["current_hz"] / RATES["motion_hz"])
# The PC-link watchdog runs on the motion controller's tick: a command is seen at the next
# motion tick (<= DIV later), the timeout is counted in motion periods, and the motion step
# that sees it sends "off" to both axes, whose bridges go off at their next tick (+1).
LATEST_OFF = TIMEOUT + DIV + 1


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    return wmr_fw.build(tmp_path_factory.mktemp("fw_link"), targets=("lib", "exe"))


@pytest.fixture()
def fw(build):
    f = wmr_fw.Firmware(build / "libwmr_fw.so")
    f.set_sensors((0, 0), (512 + 60, 512 - 60))  # +-1.2 A measured: the current loop acts
    return f


def drive(fw, mode=wmr_fw.MODE_COMPUTED_TORQUE):
    fw.send(0x03, 1, p_d=[wmr_fw.q16(1.0), wmr_fw.q16(1.0)], p_d_dot=[0, 0], p_d_ddot=[0, 0])
    fw.send(0x01, 2, mode=mode)


@pytest.mark.parametrize("mode", [wmr_fw.MODE_LYAPUNOV, wmr_fw.MODE_COMPUTED_TORQUE])
def test_timeout_brings_motors_to_zero(fw, mode):
    drive(fw, mode)
    fw.run(DIV + 1)                # the first motion step's request reaches the axes
    duty, en = fw.pwm()
    assert en == 1 and duty != [0, 0]
    fw.run(TIMEOUT - DIV - 1)      # at the timeout: still driving
    assert fw.pwm()[1] == 1
    fw.run(LATEST_OFF - TIMEOUT + 1)
    duty, en = fw.pwm()
    assert (duty, en) == ([0, 0], 0)
    p = fw.peek()
    assert p["motors_on"] == 0 and p["timed_out"] == 1 and p["axis_duty"] == [0, 0]
    assert p["mode"] == wmr_fw.MODE_IDLE and fw.status()["link_timeouts"] == 1
    fw.run(30 * DIV)               # and stays there (and telemetry says so)
    assert fw.pwm() == ([0, 0], 0)
    assert fw.peek()["duty"] == [0, 0]  # the motion controller's view: the axes' replies
    tlm = [f for i, _, f in wmr_fw.decode_stream(fw.tx()) if i == 0x81]
    assert tlm[-1]["flags"] & wmr_fw.FLAG_LINK_TIMEOUT and tlm[-1]["duty"] == [0, 0]


def test_heartbeats_keep_the_link(fw):
    drive(fw)
    period = TIMEOUT // 2
    for k in range(20):
        fw.run(period)
        fw.send(0x07, k)
    assert fw.pwm()[1] == 1 and fw.status()["link_timeouts"] == 0


def test_corrupt_frames_do_not_feed_the_watchdog(fw):
    drive(fw)
    hb = bytearray(wmr_fw.encode(0x07, 9))
    hb[-1] ^= 0x01                 # bad CRC
    for _ in range(TIMEOUT // 50 + 1):
        fw.run(50)
        fw.rx(bytes(hb))
    assert fw.pwm() == ([0, 0], 0)
    assert fw.status()["rx_bad_crc"] >= TIMEOUT // 50


def test_only_set_mode_re_enables(fw):
    drive(fw)
    fw.run(LATEST_OFF)
    assert fw.pwm()[1] == 0
    fw.send(0x07, 3)               # the link is back, the motors are not
    fw.run(DIV)
    assert fw.pwm()[1] == 0 and fw.peek()["mode"] == wmr_fw.MODE_IDLE
    fw.send(0x01, 4, mode=wmr_fw.MODE_LYAPUNOV)
    fw.run(DIV + 1)                # next motion step's request, then the axes' next tick
    assert fw.pwm()[1] == 1 and fw.peek()["timed_out"] == 0


def test_motors_off_before_any_command(fw):
    fw.run(5 * TIMEOUT)
    assert fw.pwm() == ([0, 0], 0)


def test_host_program_times_out_after_the_last_command(build):
    cmds = wmr_fw.encode(0x01, 1, mode=wmr_fw.MODE_LYAPUNOV) + wmr_fw.encode(0x07, 2)
    r = subprocess.run([str(build / "wmr_fw_host")], input=cmds + b"\x00\x13garbage",
                       capture_output=True, check=True, timeout=60)
    summary = json.loads(r.stderr.decode().strip().splitlines()[-1])
    assert summary["rx_frames"] == 2 and summary["link_timeouts"] == 1
    assert summary["motors_on"] == 0 and summary["pwm_enable"] == 0 and summary["duty"] == [0, 0]
    tlm = [f for i, _, f in wmr_fw.decode_stream(r.stdout) if i == 0x81]
    assert tlm and tlm[0]["flags"] & wmr_fw.FLAG_MOTORS_ON and tlm[0]["last_seq"] == 2
    assert tlm[-1]["flags"] & wmr_fw.FLAG_LINK_TIMEOUT and not tlm[-1]["flags"] & wmr_fw.FLAG_MOTORS_ON
