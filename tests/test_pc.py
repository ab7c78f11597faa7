"""The PC program and the virtual robot: bad input never commands the motors; over the pty
and the MJPEG stream the PC scores the ball scenario with the host firmware, with 20 % of
the frames dropped and the ball hidden for 1 s, the watchdog never trips while it runs,
and every way of stopping (duration, camera loss, link loss) ends with SET_MODE idle.

The virtual robot runs at --speed 0.25 (a quarter of real time: margin on a loaded 2-core
machine) and starts its clock on the PC's first byte, so the simulated times below do not
depend on how fast the processes start."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("serial")

from pyruntime.cli import main  # noqa: E402
from pyruntime.fw_adapter import StreamDecoder, wmr_fw  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


@pytest.fixture(scope="module")
def fw_build(tmp_path_factory):
    out = tmp_path_factory.mktemp("fw_vr")
    wmr_fw.build(out, targets=("lib",), ROBOT=ROOT / "robots" / "paper.toml",
                 GEN=ROOT / "generated" / "paper" / "c")
    return out


def _start_robot(tmp_path, fw_build, *extra):
    out = tmp_path / "vr.json"
    p = subprocess.Popen([PY, "-m", "pyruntime", "virtual-robot", "--speed", "0.25", "--start-on-link",
                          "--fw-build", str(fw_build), "--json", str(out), *extra],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    port = url = None
    while port is None or url is None:
        line = p.stdout.readline()
        assert line, p.stderr.read()
        if line.startswith("serial: "):
            port = line.split(": ", 1)[1].strip()
        elif line.startswith("camera: "):
            url = line.split(": ", 1)[1].strip()
    return p, port, url, out


def _pc(port, url, *extra, timeout=240):
    # a quarter-speed robot on a loaded machine may stall its TELEMETRY for longer than 0.5 s
    return subprocess.run([PY, "-m", "pyruntime", "pc", "--port", port, "--camera", url,
                           "--link-timeout", "2.0", *extra],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _finish(p, out, timeout=240):
    p.wait(timeout=timeout)
    assert p.returncode == 0, p.stderr.read()
    return json.loads(out.read_text())


# --- bad input: one line, exit 2, nothing sent ----------------------------------------------

def test_port_that_does_not_open(tmp_path, capsys):
    assert main(["pc", "--port", str(tmp_path / "nope"), "--camera", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "port" in err


@pytest.mark.parametrize("case", ["camera", "calib", "robot"])
def test_bad_camera_or_calibration_never_commands(tmp_path, case):
    """A camera that does not open, a calibration without a key, or a robot of another
    class than (2,0) (the firmware and the ball behaviour are that class's)."""
    master, slave = os.openpty()
    os.set_blocking(master, False)
    try:
        args = ["--camera", str(tmp_path / "none.mjpg")]
        if case == "calib":
            bad = tmp_path / "c.toml"
            bad.write_text("center = [320.0, 240.0]\n")
            args = ["--camera", "0", "--calib", str(bad)]
        elif case == "robot":
            args = ["--camera", "0", "--robot", "robots/omni3.toml"]
        r = subprocess.run([PY, "-m", "pyruntime", "pc", "--port", os.ttyname(slave), *args],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
        assert {"camera": "camera", "calib": "missing key",
                "robot": "class (3,0): the PC program"}[case] in r.stderr
        try:
            sent = os.read(master, 4096)
        except BlockingIOError:
            sent = b""
        assert sent == b""          # not a single frame: the motors were never commanded
    finally:
        os.close(master)
        os.close(slave)


def test_virtual_robot_refuses_another_class(capsys):
    assert main(["virtual-robot", "--robot", "robots/tricycle.toml"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "class (1,1)" in err and "(2,0)" in err


def test_heartbeat_from_its_own_timer_while_the_camera_stalls(tmp_path):
    """HEARTBEAT every <= 50 ms (its 30 ms timer) whatever the camera does: a stream that
    delivers 30 frames/s, stops for 0.6 s (1 s after the first heartbeat; 0.4 s short of
    the PC's 1 s camera loss), and resumes; no robot answers (no TELEMETRY), so the PC sends
    only its gains, heartbeats and GET_STATUS until --link-timeout ends it.  Bounds: median
    and 95th percentile of the intervals (as this reader sees them, its own delays
    included) <= 50 ms over the run, and inside the stall at least 0.6 s / 50 ms = 12
    heartbeats (20 at 30 ms: scheduling delays on a loaded machine have 8 spare); nothing
    that moves the motors is sent."""
    import threading
    import tty

    import numpy as np
    from pyruntime.camera_stream import MjpegServer
    srv = MjpegServer()
    jpeg = cv2.imencode(".jpg", np.full((480, 640, 3), 60, np.uint8))[1].tobytes()
    stop, running, stall = threading.Event(), threading.Event(), [None, None]

    def camera():
        # the stall's clock starts at the first heartbeat: the PC's start-up time (imports,
        # twins, opening the stream) varies with the machine's load
        t0 = None
        while not stop.is_set():
            if t0 is None and running.is_set():
                t0 = time.monotonic()
            t = time.monotonic() - t0 if t0 is not None else 0.0
            if 1.0 <= t < 1.6:
                stall[0] = stall[0] or time.monotonic()
            else:
                if stall[0] and not stall[1]:
                    stall[1] = time.monotonic()
                srv.publish(jpeg)
            time.sleep(1 / 30)

    th = threading.Thread(target=camera, daemon=True)
    th.start()
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    names = {k: v[0] for k, v in wmr_fw.MESSAGES.items()}
    dec, beats, sent = StreamDecoder(ids=tuple(names)), [], set()
    try:
        pc = subprocess.Popen([PY, "-m", "pyruntime", "pc", "--port", os.ttyname(slave), "--camera",
                               srv.url, "--link-timeout", "3.5"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        while pc.poll() is None:
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                time.sleep(0.002)
                continue
            now = time.monotonic()
            for mid, _, f in dec.feed(data):
                sent.add(names[mid])
                if names[mid] == "HEARTBEAT":
                    beats.append(now)
                    running.set()
                elif names[mid] == "SET_MODE":
                    assert f["mode"] == 0          # idle only, at the end
        out, err = pc.communicate(timeout=30)
    finally:
        stop.set()
        th.join(timeout=2)
        srv.close()
        os.close(master)
        os.close(slave)
    assert pc.returncode == 1 and "link: no TELEMETRY" in out, out + err
    assert sent <= {"LYAP_GAINS", "CT_GAINS", "HEARTBEAT", "GET_STATUS", "SET_MODE"}, sent
    assert stall[0] and stall[1], "the camera thread did not stall and resume"
    assert np.median(np.diff(beats)) <= 0.050 and np.percentile(np.diff(beats), 95) <= 0.050
    assert sum(stall[0] <= t < stall[1] for t in beats) >= 12


def test_virtual_camera_exposure_varies_over_its_range():
    """The virtual robot's camera gain sweeps --exposure LO:HI (log-sinusoid): the geometric
    mean at t = 0, HI a quarter period later, LO at three quarters; a bad range is refused."""
    from pyruntime.virtual_robot import EXPOSURE_PERIOD_S as T, exposure_at
    assert exposure_at(0.0, 0.7, 1.4) == pytest.approx((0.7 * 1.4) ** 0.5, rel=1e-12)
    assert exposure_at(T / 4, 0.7, 1.4) == pytest.approx(1.4, rel=1e-12)
    assert exposure_at(3 * T / 4, 0.7, 1.4) == pytest.approx(0.7, rel=1e-12)
    assert exposure_at(1.234, 1.0, 1.0) == pytest.approx(1.0, rel=1e-12)


def test_virtual_robot_bad_exposure_one_line(capsys):
    assert main(["virtual-robot", "--exposure", "2:1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--exposure" in err


# --- end to end over the pty and the stream ---------------------------------------------------

def test_pc_scores_against_the_virtual_robot(tmp_path, fw_build):
    """The ``ball`` scenario with 20 % of the frames dropped and the ball hidden for 3-4 s:
    the behaviour holds, re-acquires and scores; the link never timed out; the PC's end
    (--duration, in the robot's clock) sends idle."""
    p, port, url, out = _start_robot(tmp_path, fw_build, "--duration", "24", "--drop-frames", "0.2",
                                     "--hide-ball", "3.0:4.0")
    log = tmp_path / "pc.jsonl"
    png = tmp_path / "pc.png"
    r = _pc(port, url, "--duration", "23", "--log", str(log), "--plot", str(png), timeout=400)
    s = _finish(p, out, timeout=400)
    assert r.returncode == 0, r.stderr
    assert "SET_MODE idle sent" in r.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "robot rx_bad_crc 0" in r.stdout            # STATUS read back
    # --drop-frames 0.2: binomial over ~700 offered frames, sigma 0.015: >5 sigma either side
    offered = s["frames_served"] + s["frames_dropped"] + s["frames_skipped"]
    assert 0.1 <= s["frames_dropped"] / offered <= 0.3
    fs = s["firmware_status"]
    assert fs["link_timeouts"] == 0 and fs["rx_bad_crc"] == 0 and fs["rx_bad_msg"] == 0
    assert s["ball_in_goal"], r.stdout[-3000:]
    modes = s["modes"]
    assert modes[0] == [0.0, 0] and {2, 3} <= {m for _, m in modes}   # caster and front point
    assert modes[-1][1] == 0 and modes[-1][0] < s["t_end"]           # idle at the PC's end
    recs = [json.loads(line) for line in log.read_text().splitlines()]
    # t_robot is the capture time estimated with --latency; a frame delivered later than
    # that (rendering on a loaded machine) is stamped up to that excess late: 0.3 s of robot
    # time (1.2 s of wall) is allowed for before the window is checked
    hidden = [x for x in recs if 3.3 <= x["t_robot"] <= 3.95]
    assert hidden and not any(x["found"] for x in hidden)
    assert any(x["found"] for x in recs if 4.2 < x["t_robot"] < 5.0)  # re-acquired
    assert recs[-1]["stage"] == "done"


def test_camera_loss_stops_the_motors(tmp_path, fw_build):
    p, port, url, out = _start_robot(tmp_path, fw_build, "--duration", "6", "--camera-stop", "3.0")
    r = _pc(port, url)
    s = _finish(p, out)
    assert r.returncode == 1 and "camera: no frame" in r.stdout
    modes = s["modes"]
    assert any(m == 2 for _, m in modes) and modes[-1][1] == 0
    assert s["firmware_status"]["link_timeouts"] == 0    # idle came from the PC, not the watchdog


def test_link_loss_ends_the_pc(tmp_path, fw_build):
    p, port, url, out = _start_robot(tmp_path, fw_build, "--duration", "2")
    r = _pc(port, url)
    _finish(p, out)
    assert r.returncode == 1
    assert "link" in r.stdout or "serial" in r.stdout


def test_stream_decoder_counts_what_it_drops():
    f = wmr_fw.encode(0x82, 5, **{n: i for i, n in enumerate(wmr_fw.STATUS_FIELDS)})
    data = b"xx" + f + f[:10] + b"\xa5\x30" + f
    d, got = StreamDecoder(), []
    for k in range(0, len(data), 7):
        got += d.feed(data[k:k + 7])
    assert len(got) == 2 and got[0][2]["rx_noise"] == 5
    assert d.dropped_bytes == 2 + 10 + 2
    assert d.corrupt_frames == 2          # the noise before the first frame, the cut one


def test_link_drops_a_corrupt_telemetry_frame_and_goes_on():
    """The PC's serial reader (pc.Link) over a pty: TELEMETRY ticks 10, 20 (one payload byte
    flipped: its CRC fails), 30.  Frames 10 and 30 are kept, the corrupt one is dropped and
    counted as one corrupt frame (the status line's "link corrupt frames"), its bytes too,
    and the reader keeps going."""
    import tty
    from pyruntime.fw_adapter import TELEMETRY
    from pyruntime.pc import Link

    def tlm(tick):
        return wmr_fw.encode(TELEMETRY, tick % 256, tick=tick, mode=2, flags=0, last_seq=0,
                             reserved=0, q=[65536, 0, 0], eta=[0, 0], i_meas=[0, 0],
                             i_ref=[0, 0], duty=[0, 0])
    bad = bytearray(tlm(20))
    bad[8] ^= 0x40                       # inside the payload: the CRC no longer matches
    master, slave = os.openpty()
    tty.setraw(slave)
    link = Link(os.ttyname(slave), 115200)
    try:
        os.write(master, tlm(10) + bytes(bad) + tlm(30))
        t_end = time.monotonic() + 10
        while len(link.tlm) < 2 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert [f["tick"] for _, f in link.tlm] == [10, 30]
        assert link.tlm[0][1]["q"] == [1.0, 0.0, 0.0]
        assert 1 <= link.dec.dropped_bytes <= len(bad) and link.error is None
        assert link.dec.corrupt_frames == 1
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_ctrl_c_stops_the_motors(tmp_path, fw_build):
    import signal
    p, port, url, out = _start_robot(tmp_path, fw_build, "--duration", "8")
    # --link-timeout 2.0 as in _pc: at the default 0.5 s a TELEMETRY stall of the quarter-speed
    # robot on a loaded machine ends the PC as a link loss (exit 1) before Ctrl-C arrives
    pc = subprocess.Popen([PY, "-m", "pyruntime", "pc", "--port", port, "--camera", url,
                           "--link-timeout", "2.0"],
                          cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    while True:
        line = pc.stdout.readline()
        assert line, pc.stderr.read()
        lines.append(line)
        if "mode 2" in line:             # computed torque is driving the robot
            break
    pc.send_signal(signal.SIGINT)
    rest, err = pc.communicate(timeout=60)
    s = _finish(p, out)
    assert pc.returncode == 0 and "stopped by Ctrl-C" in rest, "".join(lines[-3:]) + rest + err
    assert s["modes"][-1][1] == 0 and s["firmware_status"]["link_timeouts"] == 0


def test_robot_clock_survives_bursts():
    """TELEMETRY read in one burst shares an arrival stamp: the robot's clock stays finite,
    at the rate measured between the ends of the window (here 0.125 robot s per wall s)."""
    from pyruntime.pc import Link
    link = Link.__new__(Link)
    link.tick0 = 0
    # 50 Hz telemetry of a robot at an eighth of real time, read in bursts of 5
    link.tlm = [(100.0 + 0.8 * (k // 5), {"tick": 20 * k, "q": [0.0, 0.0, 0.0]}) for k in range(40)]
    t = link.robot_time(link.tlm[-1][0], 1000.0)
    assert t == pytest.approx(0.78)                      # the newest tick, 780 / 1000
    rate = (link.robot_time(link.tlm[-1][0] + 1.0, 1000.0) - t)
    assert rate == pytest.approx(0.25 / 2, rel=1e-9)      # 100 ticks per 0.8 s burst period
    link.tlm = link.tlm[:5]                              # one burst only: no rate yet, 1:1
    assert link.robot_time(link.tlm[-1][0] + 0.1, 1000.0) == pytest.approx(0.08 + 0.1)
    assert link.robot_elapsed(1000.0) == pytest.approx(0.08)
