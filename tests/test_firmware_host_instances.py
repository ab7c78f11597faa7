"""The host build keeps its state in instances: two robots in one process, run in threads at
the same time, give exactly what each gives alone, and the default instance of the
single-instance API is one of them."""

import importlib.util
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("wmr_fw", ROOT / "firmware" / "host" / "wmr_fw.py")
wmr_fw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wmr_fw)
Q16 = wmr_fw.Q16


@pytest.fixture(scope="module")
def lib_path(tmp_path_factory):
    out = wmr_fw.build(tmp_path_factory.mktemp("fw_inst"), targets=("lib",))
    return out / "libwmr_fw.so"


def scripted_run(fw, speed: float, periods: int = 300, ticks_per_call: int = 10):
    """A closed loop with a crude integer motor on each wheel (encoder counts advance with
    the duty, the ADC reads a current proportional to it): commands over the serial link,
    the motion controller and both axes over the axis link. Returns everything observable."""
    fw.reset()
    fw.send(wmr_fw.ID["SET_POSE"], 1, q=[0, 0, 0])
    fw.send(wmr_fw.ID["SET_MODE"], 2, mode=wmr_fw.MODE_COMPUTED_TORQUE)
    cnt, out = [0, 0], []
    for k in range(periods):
        t = k / 1000.0
        fw.send(wmr_fw.ID["CT_SETPOINT"], (3 + k) & 0xFF,
                p_d=[round(speed * t * Q16), round(0.1 * speed * t * t * Q16)],
                p_d_dot=[round(speed * Q16), round(0.2 * speed * t * Q16)], p_d_ddot=[0, 0])
        duty, _ = fw.pwm()
        for w in (0, 1):
            cnt[w] += duty[w] // 2048                     # counts per call, + = forward
        adc = [min(1023, max(0, 512 + d // 256)) for d in duty]
        fw.set_sensors(cnt, adc)
        fw.run(ticks_per_call)
        out.append((tuple(duty), tuple(cnt)))
    return out, fw.peek(), fw.status(), fw.tx()


def test_two_instances_in_threads_match_sequential_runs(lib_path):
    speeds = (0.3, -0.5)
    alone = []
    for v in speeds:
        fw = wmr_fw.Firmware(lib_path, own=True)
        alone.append(scripted_run(fw, v))
        fw.close()
    # the two workloads differ, so state leaking between instances would show
    assert alone[0][0] != alone[1][0] and alone[0][1]["q"] != alone[1][1]["q"]
    assert alone[0][1]["tick"] == 300 and alone[0][1]["motors_on"] == 1
    fws = [wmr_fw.Firmware(lib_path, own=True) for _ in speeds]
    got = [None, None]
    start = threading.Barrier(len(speeds))

    def job(j):
        start.wait()
        got[j] = scripted_run(fws[j], speeds[j])

    th = [threading.Thread(target=job, args=(j,)) for j in range(len(speeds))]
    for t in th:
        t.start()
    for t in th:
        t.join()
    assert got == alone
    for fw in fws:
        fw.close()


def test_long_runs_in_threads_overlap_and_match(lib_path):
    """wmr_fwi_run releases the GIL for its whole run (900 ticks, inside the PC watchdog's
    100 motion periods): the two threads execute the firmware at the same time, not only
    interleaved call by call."""
    def long_run(fw, mode):
        fw.reset()
        fw.send(wmr_fw.ID["SET_MODE"], 1, mode=mode)
        fw.send(wmr_fw.ID["LYAP_SETPOINT"], 2, q_d=[Q16, Q16 // 2, 0])
        fw.send(wmr_fw.ID["CT_SETPOINT"], 3, p_d=[Q16, -Q16], p_d_dot=[0, 0], p_d_ddot=[0, 0])
        for k in range(200):
            fw.set_sensors((123 + 7 * k, 456 - 5 * k), (530, 500))
            fw.send(wmr_fw.ID["HEARTBEAT"], 4 + k & 0xFF)
            fw.run(900)
        return fw.peek(), fw.status()

    modes = (wmr_fw.MODE_LYAPUNOV, wmr_fw.MODE_FRONT)
    alone = []
    for m in modes:
        fw = wmr_fw.Firmware(lib_path, own=True)
        alone.append(long_run(fw, m))
        fw.close()
    assert alone[0][0]["mode"] == modes[0] and alone[1][0]["mode"] == modes[1]
    assert alone[0][0]["tau"] != alone[1][0]["tau"]
    fws = [wmr_fw.Firmware(lib_path, own=True) for _ in modes]
    got = [None, None]
    th = [threading.Thread(target=lambda j=j: got.__setitem__(j, long_run(fws[j], modes[j])))
          for j in range(2)]
    for t in th:
        t.start()
    for t in th:
        t.join()
    assert got == alone


def test_default_instance_is_independent_of_created_ones(lib_path):
    dflt = wmr_fw.Firmware(lib_path)
    mine = wmr_fw.Firmware(lib_path, own=True)
    ref = scripted_run(dflt, 0.3, periods=50)
    scripted_run(mine, -0.5, periods=50)           # runs between the default's calls
    dflt.send(wmr_fw.ID["HEARTBEAT"], 9)            # the default's state is untouched ...
    assert dflt.peek()["tick"] == ref[1]["tick"]
    assert scripted_run(dflt, 0.3, periods=50) == ref     # ... and it runs as before
    # the state as bytes: a saved default instance loads into a created one
    buf = dflt.save()
    mine.load(buf)
    assert mine.peek() == dflt.peek()
    mine.close()
