"""Closed-loop PIL (``sim --controller pil``): the motion image on gpsim with the host axes
and the motor plant (pyruntime/pil, tools/pil/session.py). Needs the PIC toolchain (sdcc
with pic16, gpsim): skipped without it, failed with WMR_REQUIRE_TOOLCHAIN=1. The image and
the host library are built once into a temporary folder (make -C firmware)."""

from __future__ import annotations

import ctypes
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import pic_toolchain

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools" / "pil"))
PY = sys.executable
STEP = "duration = {d}\n[start]\npose = [0.0, 0.0, 0.0]\n[target]\npoint = [1.0, 1.0]\n"




@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """The motion image and the host library, built for the checkout's robot and board."""
    kv = pic_toolchain()
    out = tmp_path_factory.mktemp("pil_loop")
    for target, extra in (("pic", [f"SDCC={kv['SDCC']}", "PIC_IMAGES=motion"]), ("lib", [])):
        r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT / "firmware"), target,
                            f"O={out}", *extra], capture_output=True, text=True)
        assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    return out


@pytest.fixture(scope="module")
def env(build):
    return {**os.environ, "WMR_PIL_IMAGE": str(build / "pic" / "motion")}


def _sim(args, env, tmp_path, duration):
    sc = tmp_path / "step.toml"
    sc.write_text(STEP.format(d=duration))
    js = tmp_path / "out.json"
    r = subprocess.run([PY, "-m", "pyruntime", "sim", "--scenario-file", str(sc), "--controller", "pil",
                        "--json", str(js), "--no-progress", *args], capture_output=True, text=True,
                       cwd=ROOT, env=env, timeout=600)
    return r, (json.loads(js.read_text()) if js.is_file() else None)


def _pil(name, env, duration=0.5, stepping="module", **loop_kw):
    """0.5 s of a step scenario under pil (500 motion periods), the runner kept. The plant
    side in gpsim (stepping "module", the default) or, with Loop options, the lock-step
    loop in this process ("lock-step")."""
    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.board import load_board
    from pyruntime.pil import run as P
    from pyruntime.twins import load_twins
    os.environ["WMR_PIL_IMAGE"] = env["WMR_PIL_IMAGE"]
    try:
        robot = load_robot(str(ROOT / "robots/paper.toml"))
        twins, board = load_twins(robot), load_board()
        sc = replace(S.named(name, robot), duration=duration, plant="motor", feedback="encoders")
        ctl = P.PilController(twins, board)
        ctl.stepping = "lock-step" if loop_kw else stepping
        ctl.loop_kw = loop_kw
        res = S.run_one(sc, twins, ctl, False, board)
    finally:
        del os.environ["WMR_PIL_IMAGE"]
    return twins, board, ctl.runners[-1], res


@pytest.fixture(scope="module")
def step_ct(build, env):
    return _pil("step-ct", env)


def _replay_identical(run, build):
    """Every motion step the image ran, against the host build's step on the same inputs."""
    from pyruntime.pil import agree as A
    twins, board, runner, res = run
    r = A.replay(A.host_lib(twins, build / "libwmr_fw.so"), runner, i_frac=12)
    served = len(runner.requests)      # one request per step, to both axes
    assert r["steps_compared"] >= served - 3 and r["steps_compared"] > 300, r
    assert r["different"] == 0, r
    # the replies inferred lost are the ones the image itself counted as missing
    assert r["replies_inferred_lost"] == r["image_axis_timeouts"], r
    assert r["first_step_on"] < 20
    assert runner.stats[-1]["axis_link"]["requests_at_inexact_tick"] == 0
    return r


def test_replay_each_image_step_is_bit_identical_to_the_host_build(step_ct, build):
    _replay_identical(step_ct, build)
    assert abs(step_ct[3].runs[0]["final_state"][4]) > 0.5     # a driven step response


@pytest.fixture(scope="module")
def step_lyapunov(build, env):
    return _pil("step-lyapunov", env)


def test_replay_lyapunov_bit_identical(step_lyapunov, build):
    run = step_lyapunov
    _replay_identical(run, build)
    assert abs(run[3].runs[0]["final_state"][3]) > 0.1


def test_stops_at_the_requests_first_writes_give_the_every_tick_run(build, env):
    """The exact stepping (no stop at a request's first write inside each period's window,
    a stop at any other; then from its earliest completing tick on; no stop at a period's
    end before a period without PC frames) against stopping at every tick: the same
    requests in the same ticks, the same replies, the same plant state and the same
    TELEMETRY frames read by the PC, with far fewer stops. The same with a stop at every
    request's first write (window=0: the stops at TXREG2 writes and what follows them)."""
    runs = [_pil("step-ct", env, 0.08, **kw) for kw in ({}, {"every_tick": True}, {"window": 0})]
    (_, _, fast, _), (_, _, ref, _), (_, _, hits, _) = runs
    assert len(ref.requests) >= 70
    for run in (fast, hits):
        assert ref.request_ticks == run.request_ticks
        assert ref.requests == run.requests and ref.replies == run.replies
        assert np.array_equal(ref.xp_end, run.xp_end)
        # the PC read the same TELEMETRY frames (gpsim's log, read up to each period's end)
        assert len(ref.pc.telemetry) >= 3 and ref.pc.telemetry == run.pc.telemetry
        assert run.stats[-1]["axis_link"]["requests_at_inexact_tick"] == 0
    assert ref.stats[-1]["axis_link"]["requests_at_inexact_tick"] == 0
    assert ref.stats[-1]["gpsim"]["stops_per_period"] >= 10 > 4 * fast.stats[-1]["gpsim"]["stops_per_period"]
    assert hits.stats[-1]["gpsim"]["stops_per_period"] > fast.stats[-1]["gpsim"]["stops_per_period"] + 0.9
    # without the TXREG2 stop the requests come in at the end of longer spans: counted
    _, _, blind, _ = _pil("step-ct", env, 0.08, exact=False)
    assert blind.stats[-1]["axis_link"]["requests_at_inexact_tick"] > 0


def test_the_plant_side_in_gpsim_gives_the_lock_step_run(step_ct, build, env):
    """The plant side as a gpsim module (one stop per block of periods up to the PC's next
    read) against the lock-step loop in this process (two or more stops a period), on the
    same 0.5 s of step-ct: the same requests in the same ticks, the same replies, the same
    i_ref every period, bit-identical plant states, the same TELEMETRY frames read by the
    PC and the same cycles per step, with far fewer stops."""
    _, _, mod, _ = step_ct
    _, _, ref, _ = _pil("step-ct", env, stepping="lock-step")
    assert len(ref.requests) >= 490 and len(ref.replies) >= 980
    assert mod.request_ticks == ref.request_ticks and mod.requests == ref.requests
    assert mod.replies == ref.replies and mod.i_refs == ref.i_refs
    assert np.array_equal(mod.xp_end, ref.xp_end)
    assert len(ref.pc.telemetry) >= 20 and mod.pc.telemetry == ref.pc.telemetry   # TELEMETRY at 50 Hz
    # cycles per step: gpsim's log stamps an access with its instruction's first cycle, the
    # module's tap with the cycle of the access itself, the second of a two-cycle MOVFF
    cm, cr = mod.stats[-1]["cycles_per_step"], ref.stats[-1]["cycles_per_step"]
    assert cm["steps"] == cr["steps"] and all(abs(cm[k] - cr[k]) <= 1 for k in ("min", "median", "max")), (cm, cr)
    assert mod.pc.status == ref.pc.status and mod.pc.status is not None
    assert ref.stats[-1]["gpsim"]["stops_per_period"] > 2 > 5 * mod.stats[-1]["gpsim"]["stops_per_period"]


def test_the_shared_memory_layout_is_the_modules(tmp_path):
    """modloop.Shm against pil_shm.h: every field's offset and the size, as gcc lays them out."""
    from pyruntime.pil import modloop as M
    lines = [f'printf("%zu ", offsetof(pil_shm_t, {f}));' for f, _ in M.Shm._fields_]
    src = tmp_path / "layout.c"
    src.write_text('#include <stddef.h>\n#include <stdio.h>\n#include "pil_shm.h"\nint main(void) {\n'
                   + "\n".join(lines) + '\nprintf("%zu\\n", sizeof(pil_shm_t));\nreturn 0;\n}\n')
    exe = tmp_path / "layout"
    subprocess.run(["gcc", "-I", str(ROOT / "pyruntime" / "pil"), str(src), "-o", str(exe)], check=True)
    got = [int(v) for v in subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()]
    want = [getattr(M.Shm, f).offset for f, _ in M.Shm._fields_] + [ctypes.sizeof(M.Shm)]
    assert got == want


def test_a_shared_memory_of_another_layout_is_refused_in_one_line(build, env, monkeypatch):
    """The module refuses a shared-memory file of another size (one line, no fault past the
    file's end), and the loop says so and leaves no gpsim behind."""
    from derive.robot import load_robot
    from pyruntime.board import load_board
    from pyruntime.pil import modloop as M
    from pyruntime.pil import run as P
    from pyruntime.twins import load_twins

    class Longer(M.Shm):
        _fields_ = [("extra", ctypes.c_uint64)]

    monkeypatch.setenv("WMR_PIL_IMAGE", env["WMR_PIL_IMAGE"])
    twins, board = load_twins(load_robot(str(ROOT / "robots/paper.toml"))), load_board()
    ctl = P.PilController(twins, board)
    monkeypatch.setattr(M, "Shm", Longer)
    with pytest.raises(M.PilRunError, match=r"shared memory is \d+ B, pil_shm.h's layout \d+ B") as e:
        ctl.new_loop(np.zeros(9))
    assert "\n" not in str(e.value)
    assert not M.gs._LIVE


def test_the_plant_library_steps_as_casadi(tmp_path):
    """The loop's plant step (CasADi's generated C of motor_substep, through ctypes) gives
    CasADi's own evaluation bit for bit: on random states and voltages, and along 5000
    steps of a trajectory."""
    from derive.robot import load_robot
    from pyruntime.pil.loop import Plant, build_plant
    from pyruntime.plant import motor_substep
    from pyruntime.twins import load_twins
    twins = load_twins(load_robot(str(ROOT / "robots/paper.toml")))
    F, _ = motor_substep(twins)
    rng = np.random.default_rng(3)
    scale = np.array([1.0, 1.0, 3.0, 0.5, 2.0, 10.0, 10.0, 3.0, 3.0])
    pl = Plant(F, build_plant(F, tmp_path), np.zeros(9))
    for _ in range(2000):
        x, v = rng.normal(size=9) * scale, rng.normal(size=2) * 12.0
        pl.xp[:] = x
        pl.step(v)
        assert np.array_equal(pl.xp, np.asarray(F(x0=x, p=v)["xf"]).ravel())
    pl.xp[:] = 0.0
    x = np.zeros(9)
    for k in range(5000):
        v = [12.0 * math.sin(k / 300.0), 9.0 * math.cos(k / 170.0)]
        pl.step(v)
        x = np.asarray(F(x0=x, p=v)["xf"]).ravel()
    assert np.array_equal(pl.xp, x) and abs(x[3]) > 0.01


@pytest.mark.parametrize("scenario", ["step-ct", "step-lyapunov"])
def test_closed_loop_i_ref_is_bit_identical_to_c_until_a_request_leaves_late(scenario, step_ct, step_lyapunov, build):
    """The host build in closed loop on the same PC frames (``c``) against the image, steps
    aligned (agree.STEP_LAG): every period's i_ref is bit-identical up to a period whose
    request left the image later than its usual tick, and the first difference is at such
    a period. The image's request leaves late when its background handles a PC frame in
    that period (a set-point parsed and converted, a STATUS built and checksummed): a
    delay the host build, which runs a step in zero time at its release, does not have.
    Then one reply's encoder count is sampled a tick later, and when a wheel crossed a
    count in that tick the two runs part (measured on 0.5 s, step-ct: 489 of 498 periods
    equal, at most 0.16 A; step-lyapunov: 376 of 498, at most 0.030 A; docs/pil-loop.md).
    Each image step alone stays bit-identical (test_replay_...)."""
    from collections import Counter
    from pyruntime.pil import agree as A
    twins, board, runner, res = step_ct if scenario == "step-ct" else step_lyapunov
    lib = A.host_lib(twins, build / "libwmr_fw.so")
    n = len(runner.i_refs)
    # the host build takes the PC's bytes at the ticks the image got them (the line's
    # record); the line's timing as agree.py writes it down is the record's, but for the
    # bytes queued at a stop, which gpsim takes one cycle on
    rule = A.pc_line_takes(runner.frames_on_line, 16000, 16_000_000 // 115200)
    assert len(runner.pc_takes) == len(rule) and all(0 <= a - b <= 1 for a, b in zip(runner.pc_takes, rule))
    cl = A.closed_loop(lib, twins, board, runner, n, 1600, 115200)
    c = A.compare_i_ref(cl["i_ref_q16"], runner.i_refs, i_frac=12)
    assert c["periods"] == n - A.STEP_LAG
    div = twins.robot.rates["current_hz"] // twins.robot.rates["motion_hz"]
    usual = Counter(j % div for j in runner.request_ticks).most_common(1)[0][0]
    late = {j // div for j in runner.request_ticks if j % div > usual}
    first = c["first_different"]
    # a reply sampled late in image period P feeds the step released at P + 1, whose i_ref
    # the request of P + 2 carries: image period P + 2 = host period P (lag 2)
    assert first is None or first in late, (c, sorted(late))
    assert (first if first is not None else n) > 100, c     # most of the run bit for bit


def test_path_deviation_within_the_bound_with_the_images_delay(env, tmp_path):
    """``sim --controller pil``'s JSON carries c's path bound (pyruntime/sil_bounds.py, part
    5), its delay term taken as 2 T + (r_max + 1) T_c from the run's latest request tick,
    and the run's deviation from float is within it."""
    r, out = _sim([], env, tmp_path, 1.0)
    assert r.returncode == 0, r.stderr
    run, pb = out["runs"][0], out["sil"]["path_bound"]
    rmax = run["axis_link"]["latest_request_tick"]
    assert 1 <= rmax < 10
    assert pb["delay_s"] == pytest.approx(2e-3 + (rmax + 1) * 1e-4, abs=1e-9)
    assert run["path_bound_m"] == pytest.approx(pb["path_bound_m"], abs=1e-6)
    assert 0 < run["max_path_deviation_m"] <= run["path_bound_m"]


def test_link_outage_stops_the_motors_and_the_pc_restarts_them(env, tmp_path):
    """200 ms without the PC link: bridges off 100 ms after the last command (the link
    timeout), the PC sees the flag in TELEMETRY once the link is back, SET_MODE again."""
    r, out = _sim(["--link-outage", "0.2:0.4"], env, tmp_path, 0.6)
    assert r.returncode == 0, r.stderr
    run = out["runs"][0]
    assert run["path_bound_m"] is None        # the bound does not cover injected faults
    lo = run["link_outage"]
    last = lo["last_command_before_s"]
    # the watchdog counts 100 motion releases from the command's arrival (a 32-byte frame:
    # 2.8 ms at 115200 baud); the next request carries the bridges off, within 2 periods
    assert last + 0.100 <= lo["bridges_off_s"] <= last + 0.100 + 0.003 + 0.002, lo
    assert lo["link_timeouts"] == 1
    assert lo["timeout_flag_seen_s"] and 0.4 <= lo["timeout_flag_seen_s"][0] <= 0.4 + 0.026, lo
    assert lo["set_mode_resent"] == 1
    assert lo["bridges_on_again_s"] is not None and lo["timeout_flag_seen_s"][0] <= lo["bridges_on_again_s"] <= 0.45
    assert out["controller"] == "pil" and run["deadline_misses"] is not None
    assert run["uart_frames"]["bad"] == 0 and lo["frames_lost"] > 0


def test_byte_errors_on_the_pc_link_are_dropped_and_counted_by_the_image(env, tmp_path):
    """Corrupted bytes on the PC link, both ways: no frame that was hit is taken, every
    clean one is (the image's rx_frames against the PC's frames sent up to the GET_STATUS
    answered; the PC reader's frames against the image's frames on the line), the hit ones
    are counted as rejected or skipped as noise, and the run goes on to its STATUS."""
    r, out = _sim(["--link-byte-errors", "0.02"], env, tmp_path, 0.3)
    assert r.returncode == 0, r.stderr
    run = out["runs"][0]
    be = run["link_byte_errors"]
    fw, upto = be["firmware"], be["until_status"]
    assert be["frames_corrupted"] >= 2 and upto["frames_corrupted"] >= 2, be
    assert fw["rx_frames"] == upto["frames_clean"], be
    rejected = fw["rx_bad_header"] + fw["rx_bad_crc"] + fw["rx_truncated"] + fw["rx_bad_msg"]
    assert rejected >= 1 and rejected + fw["rx_noise"] >= upto["frames_corrupted"], be
    assert run["uart_frames"]["bad"] == rejected
    # image -> PC: the bytes the image sent, corrupted on the line, read by the PC
    rx = be["image_to_pc"]
    assert rx["bytes_corrupted"] >= 2 and rx["frames_corrupted"] >= 2, rx
    assert rx["frames_taken"] == rx["frames_sent"] - rx["frames_corrupted"], rx
    assert rx["frames_dropped_bad"] >= 1 and rx["frames_dropped_bad"] + rx["reader"]["noise"] >= rx["frames_corrupted"]
    assert run["uart_frames"]["received"] == rx["frames_taken"] and run["firmware_status"] is not None


def test_axis_link_outage_stops_the_axis_within_the_watchdog_and_it_comes_back(build, env, tmp_path):
    """The axis link to the right axis (0) cut over [0.1, 0.3) s of 0.5 s of step-ct: its
    bridge goes off within the axis watchdog (board.json's axis_timeout_ticks: 2 motion
    periods) of the last request it took, the image counts one axis timeout per request
    the axis did not answer (and none on the left axis), and after the window the next
    request turns the bridge on again and the axis replies."""
    bj = json.loads((build / "gen" / "board.json").read_text())
    lim, div, hz = bj["axis_timeout_ticks"], bj["motion_div"], bj["motion_hz"]
    assert lim == 2 * div                         # the watchdog is 2 motion periods
    t0, t1 = 0.1, 0.3
    r, out = _sim(["--axis-link-outage", f"{t0}:{t1}:0"], env, tmp_path, 0.5)
    assert r.returncode == 0, r.stderr
    run = out["runs"][0]
    ao = run["axis_outage"]
    assert ao["axes"] == [0] and list(ao["per_axis"]) == ["0"], ao
    a = ao["per_axis"]["0"]
    tick = 1.0 / (hz * div)
    # one request a motion period, 11 bytes each, all withheld in the window (a request
    # across an edge of the window is withheld in part)
    n_win = round((t1 - t0) * hz)
    req_len = 11
    assert n_win - 1 <= a["requests_withheld"] <= n_win + 1, a
    assert req_len * (a["requests_withheld"] - 1) <= a["request_bytes_withheld"] <= req_len * (a["requests_withheld"] + 1), a
    # the bridge: off inside the window, within the watchdog of the last request taken
    assert t0 - 1.0 / hz <= a["last_request_before_s"] < t0, a
    assert t0 <= a["bridge_off_s"] < t1, a
    assert 0 < a["bridge_off_after_last_request_ticks"] <= lim, a
    assert a["bridge_off_after_last_request_periods"] <= 2, a
    assert abs(a["bridge_off_s"] - a["last_request_before_s"] - tick * a["bridge_off_after_last_request_ticks"]) < 1e-6
    # the image: one timeout per request of the right axis left unanswered, none on the left
    fs = run["firmware_status"]
    assert ao["axis_timeouts_r"] == fs["axis_timeouts_r"] == a["requests_unanswered"], (ao, fs)
    assert a["requests_withheld"] <= a["requests_unanswered"] <= a["requests_withheld"] + 1, a
    assert fs["axis_timeouts_l"] == 0 and ao["other_axes_off_s"] == [], ao
    # back after the window: the next request turns the bridge on, the axis replies
    assert a["bridge_on_again_s"] is not None and t1 <= a["bridge_on_again_s"] <= t1 + 2.0 / hz, a
    assert a["first_reply_after_s"] is not None and t1 <= a["first_reply_after_s"] <= t1 + 2.0 / hz, a
    # TELEMETRY: the cut axis's bridge reported off from the step that found its reply
    # missing (one period into the window) to its first reply after it. As read by the PC:
    # within one telemetry period (20 ms), the frame's time on the line (56 B at 115 200
    # baud: 4.9 ms) and the PC's read interval (5 periods) of those
    late = 0.020 + 56 * 10 / 115200 + 5.0 / hz
    off = a["telemetry_bridge_off_s"]
    assert off and t0 <= off[0] <= t0 + 1.0 / hz + late and t1 <= off[-1] + 0.020 and off[-1] <= t1 + late, a
    assert run["deadline_misses"] == 0


@pytest.mark.parametrize("args, want", [
    (["--plant", "ideal"], "motor plant"), (["--feedback", "state"], "motor plant"),
    (["--link-outage", "0.3"], "T0:T1"), (["--link-outage", "0.4:0.2"], "T0 < T1"),
    (["--link-byte-errors", "1.5"], "0 < RATE < 1"), (["--link-byte-errors", "x"], "0 < RATE < 1"),
    (["--axis-link-outage", "0.3"], "T0:T1[:AXIS]"), (["--axis-link-outage", "0.4:0.2"], "T0 < T1"),
    (["--axis-link-outage", "0.1:0.2:2"], "AXIS must be 0 or 1"),
    (["--axis-link-outage", "0.1:0.2:0:1"], "T0:T1[:AXIS]"),
    (["--axis-link-outage", "0.1:0.9"], "the duration 0.5 s")])
def test_bad_options_one_line_exit_2(args, want, tmp_path):
    r, _ = _sim(args, os.environ.copy(), tmp_path, 0.5)
    assert r.returncode == 2 and want in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.parametrize("flag, value", [("--link-outage", "0.1:0.2"), ("--link-byte-errors", "0.01"),
                                         ("--axis-link-outage", "0.1:0.2")])
def test_link_faults_need_pil(flag, value, tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text(STEP.format(d=0.5))
    r = subprocess.run([PY, "-m", "pyruntime", "sim", "--scenario-file", str(sc), flag, value,
                        "--no-progress"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and f"{flag} needs --controller pil" in r.stderr


def test_no_gpsim_says_make_pil_toolchain(tmp_path):
    env = {**os.environ, "PATH": str(Path(PY).parent)}   # the venv's python, no gpsim
    r, _ = _sim([], env, tmp_path, 0.5)
    assert r.returncode == 2 and "make pil-toolchain" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_no_gpsim_headers_says_make_pil_toolchain(monkeypatch):
    """Without gpsim-dev's headers the module cannot be built: one line naming the packages
    and `make pil-toolchain`."""
    from pyruntime.pil import modloop as M
    monkeypatch.setattr(M, "GPSIM_INCLUDE", Path("/nonexistent/gpsim"))
    with pytest.raises(M.PilInputError, match=r"gpsim-dev.*make pil-toolchain") as e:
        M.check_module_toolchain()
    assert "\n" not in str(e.value)


def test_missing_or_stale_image_says_make_firmware(build, tmp_path):
    if not shutil.which("gpsim"):
        pytest.skip("gpsim not installed")
    r, _ = _sim([], {**os.environ, "WMR_PIL_IMAGE": str(tmp_path / "none" / "motion")}, tmp_path, 0.5)
    assert r.returncode == 2 and "make firmware" in r.stderr, r.stderr
    old = tmp_path / "old"
    shutil.copytree(build / "pic" / "motion", old / "pic" / "motion")
    shutil.copytree(build / "gen", old / "gen")
    os.utime(old / "pic" / "motion" / "wmr_fw.cod", (1e9, 1e9))   # 2001: older than every source
    r, _ = _sim([], {**os.environ, "WMR_PIL_IMAGE": str(old / "pic" / "motion")}, tmp_path, 0.5)
    assert r.returncode == 2 and "make firmware" in r.stderr and "older" in r.stderr, r.stderr


def test_watchdog_kills_a_hung_gpsim(build):
    """A run that never stops (a cycle break already passed): one error, gpsim gone."""
    import session as gs
    s = gs.Session(build / "pic" / "motion", {"PC": 115200, "AX": 1000000}, timeout=2.0)
    t0 = s.boot()
    s.run_to(t0 + 1000)
    pid = s.proc.pid
    s.cycle = 0                         # let run_to ask for a cycle in the past
    t = time.monotonic()
    with pytest.raises(gs.SessionError, match="did not answer within 2 s"):
        s.run_to(t0 + 10)
    assert time.monotonic() - t < 10 and s.proc is None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_gpsim_dies_with_a_killed_run(build):
    """A run killed by SIGKILL (no atexit, no finally) takes its gpsim with it."""
    prog = (f"import os, signal, sys; sys.path.insert(0, {str(ROOT / 'tools' / 'pil')!r}); "
            "import session as gs; "
            f"s = gs.Session({str(build / 'pic' / 'motion')!r}, {{'PC': 115200, 'AX': 1000000}}); "
            "s.boot(); print(s.proc.pid, os.getpid(), flush=True); os.kill(os.getpid(), signal.SIGKILL)")
    r = subprocess.run([PY, "-c", prog], capture_output=True, text=True, timeout=120)
    assert r.returncode == -9, r.stderr
    pid, run_pid = (int(v) for v in r.stdout.split()[:2])
    t = time.monotonic()
    while time.monotonic() - t < 10:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(pid, 9)
        pytest.fail(f"gpsim {pid} still running 10 s after its run was killed")
    # its session folder stayed behind; the next session removes it
    import session as gs
    left = list(Path(gs._shm() or tempfile.gettempdir()).glob(f"pil_session_{run_pid}_*"))
    assert left, "the killed run left no session folder (the sweep below checks nothing)"
    gs.Session(build / "pic" / "motion", {}).close()
    assert not any(p.exists() for p in left)


BALL_NEAR = """duration = 1.5
[arena]
size = [8.0, 6.0]
[start]
pose = [0.0, 0.0, 1.5707963]
[ball]
position = [-0.75, 0.0]
velocity = [0.0, 0.0]
[goal]
a = [-4.0, -1.0]
b = [-4.0, 1.0]
"""


def test_ball_under_pil_frames_modes_and_the_push(env, tmp_path):
    """1.5 s of a ball scenario under pil (the robot behind the ball on the goal line, so the
    behaviour goes approach -> turn -> push at once): the PC side of run_ball sends its
    frames to the image, the modes the image reports in TELEMETRY are the SET_MODEs the
    PC sent (1, then 3 for the push on the front point), every frame is taken, and the
    ball moves toward the goal."""
    from derive.robot import load_robot
    from pyruntime import scenarios as S
    from pyruntime.board import load_board
    from pyruntime.fw_adapter import wmr_fw
    from pyruntime.pil import run as P
    from pyruntime.twins import load_twins
    f = tmp_path / "near.toml"
    f.write_text(BALL_NEAR)
    os.environ["WMR_PIL_IMAGE"] = env["WMR_PIL_IMAGE"]
    try:
        robot = load_robot(str(ROOT / "robots/paper.toml"))
        twins, board = load_twins(robot), load_board()
        sc = S.load_scenario_file(str(f), robot)
        ctl = P.PilController(twins, board)
        res = S.run_one(sc, twins, ctl, False, board)
    finally:
        del os.environ["WMR_PIL_IMAGE"]
    runner, run = ctl.runners[-1], res.runs[0]
    st = runner.stats[-1]
    assert [e["stage"] for e in run["stages"]][:3] == ["approach", "turn", "push"], run["stages"]
    sent = [(k, fr["mode"]) for k, b in runner.pc.sent for mid, _, fr in wmr_fw.decode_stream(b)
            if mid == wmr_fw.ID["SET_MODE"]]
    assert [m for _, m in sent] == [wmr_fw.MODE_LYAPUNOV, wmr_fw.MODE_FRONT], sent
    seen = []
    for k, fr in runner.pc.telemetry:
        if not seen or seen[-1][1] != fr["mode"]:
            seen.append((k, fr["mode"]))
    assert [m for _, m in seen] == [m for _, m in sent], seen
    # the switch shows in the TELEMETRY the image composes next (one every FW_TELEM_DIV
    # periods; the frame takes under a period at 115200 baud, the PC reads every READ_DIV)
    k3 = sent[1][0]
    tel3 = next(k for k, m in seen if m == wmr_fw.MODE_FRONT)
    div = runner.loop_cfg["FW_TELEM_DIV"]
    assert k3 < tel3 <= k3 + 1 + div + runner.READ_DIV, (sent, seen)
    fs = st["firmware_status"]
    assert fs is not None and st["uart_frames"]["bad"] == 0
    # every frame up to the GET_STATUS answered was taken: the STATUS read at the end of
    # period status_k (the PC reads every period while it waits) takes its 84 bytes' time
    # on the 115200-baud line, so it answers the last GET_STATUS sent that long before
    pc, cfg = runner.pc, runner.loop_cfg
    d = math.ceil(len(wmr_fw.encode(0x82, 0, **fs)) * 10 * pc.hz / cfg["FW_UART_BAUD"])
    gs = wmr_fw.ID["GET_STATUS"]
    k_gs = max(k for k, mid, _, _ in pc.on_line if mid == gs and k <= pc.status_k + 1 - d)
    assert fs["rx_frames"] == sum(1 for k, _, _, _ in pc.on_line if k <= k_gs), (k_gs, pc.on_line[-6:], st)
    assert st["deadline_misses"] == 0
    assert run["final_ball"][0] < -0.75 - 0.01, run["final_ball"]
    assert run["ball_in_goal"] is False and run["t_goal"] is None


def test_pc_frame_reader_takes_clean_frames_across_reads_and_counts_bad_ones():
    """The PC's reader of the image's frames (fw_adapter.StreamDecoder, as run.PcSide uses
    it), fed in 7-byte reads: every
    clean frame is taken, in order, with its offsets; a frame with a bad CRC and one with
    a bad LEN are dropped and counted, and the frames after them are still taken."""
    from pyruntime.fw_adapter import StreamDecoder, wmr_fw
    from pyruntime.pil import run as P
    tel = dict(tick=7, mode=1, flags=1, last_seq=3, reserved=0, q=[1, 2, 3], eta=[4, 5], i_meas=[6, 7],
               i_ref=[8, 9], duty=[10, 11])
    st = {n: i for i, n in enumerate(wmr_fw.STATUS_FIELDS)}
    frames = [wmr_fw.encode(P.TELEMETRY, s, **tel) for s in range(4)] + [wmr_fw.encode(P.STATUS, 4, **st)]
    bad = [bytearray(f) for f in frames]
    bad[1][-1] ^= 0x40                   # its CRC
    bad[2][1] ^= 0x01                    # its LEN
    stream = b"\x00\x11" + b"".join(bytes(f) for f in bad)
    rd = StreamDecoder(spans=True)
    got = []
    for i in range(0, len(stream), 7):
        got += rd.feed(stream[i:i + 7])
    assert [(m, s) for m, s, _ in got] == [(P.TELEMETRY, 0), (P.TELEMETRY, 3), (P.STATUS, 4)]
    assert got[0][2]["q"] == [1, 2, 3] and got[2][2]["axis_timeouts_l"] == st["axis_timeouts_l"]
    starts = [2 + sum(len(f) for f in frames[:i]) for i in range(len(frames))]
    assert rd.spans == [(starts[i], starts[i] + len(frames[i])) for i in (0, 3, 4)]
    c = rd.counts
    assert c["frames"] == 3 and c["bad_crc"] >= 1 and c["bad_header"] >= 1 and c["noise"] >= 2, c
    assert rd.buf == b""


@pytest.mark.parametrize("v, w", [(0.8, -2.5), (-1.1, 3.0), (0.5, 0.0)])
def test_ball_pc_pose_brought_to_the_period_follows_the_arc(v, w):
    """The pose the ball scenarios fuse a camera frame with (PilBallRunner._xhat_at): the
    newest TELEMETRY's pose moved on by its speeds over the periods since its time (tick
    - TEL_LAG). On a constant-speed arc (q_dot = S(q) eta, forward (-sin phi, cos phi))
    the midpoint step's chord is v dt against the arc's 2 v / w sin(w dt / 2): the error
    is below |v| dt (w dt)^2 / 24, and the heading is exact."""
    from types import SimpleNamespace
    from pyruntime.pil import run as P
    r = P.PilBallRunner.__new__(P.PilBallRunner)
    hz = 1000.0
    r.pc = SimpleNamespace(hz=hz)
    q0 = np.array([2.5, 1.5, 1.2])
    r.xhat, r.tel_tick = np.array([*q0, v, w]), 300
    for k in (r.tel_tick - r.TEL_LAG, 310, 329):
        dt = (k - (r.tel_tick - r.TEL_LAG)) / hz
        ph = q0[2] + w * dt
        if w:
            ex = q0[0:2] + v / w * np.array([math.cos(ph) - math.cos(q0[2]), math.sin(ph) - math.sin(q0[2])])
        else:
            ex = q0[0:2] + v * dt * np.array([-math.sin(ph), math.cos(ph)])
        got = r._xhat_at(k)
        assert abs(got[2] - ph) < 1e-12
        assert np.hypot(*(got[0:2] - ex)) <= abs(v) * dt * (w * dt) ** 2 / 24 + 1e-12, (k, got, ex)
        assert list(got[3:]) == [v, w]
    r.POSE_AT_PERIOD = False
    assert np.array_equal(r._xhat_at(329), r.xhat)
