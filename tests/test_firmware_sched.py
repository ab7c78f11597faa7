"""Firmware scheduler on the host build against the simulated timer: each loop at its
rate from [rates], the order of the loops, and the motion loop's deadline."""

import importlib.util
import json
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("wmr_fw", ROOT / "firmware" / "host" / "wmr_fw.py")
wmr_fw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wmr_fw)
CUR, REL, START, END = wmr_fw.EV_CURRENT, wmr_fw.EV_RELEASE, wmr_fw.EV_MOTION_START, wmr_fw.EV_MOTION_END


def rates(robot: Path):
    import tomllib
    r = tomllib.loads(robot.read_text())["rates"]
    return int(r["current_hz"]), int(r["motion_hz"])


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    out = wmr_fw.build(tmp_path_factory.mktemp("fw_sched"), targets=("lib",))
    return wmr_fw.Firmware(out / "libwmr_fw.so")


def run_traced(fw, ticks, cost=0, mode=None):
    fw.reset()
    fw.set_motion_cost(cost)
    if mode is not None:
        fw.send(0x01, 1, mode=mode)
    fw.trace_enable(True)
    fw.run(ticks)
    return fw.trace()


def check_schedule(trace, ticks, div, cost):
    cur = [t for t, e in trace if e == CUR]
    ticks = max(ticks, cur[-1])  # a step in flight at the end runs on to its completion
    rel = [t for t, e in trace if e == REL]
    # the current loop runs on every tick, also while a motion step is running
    assert cur == list(range(1, ticks + 1))
    # the motion loop is released every div-th tick
    assert rel == list(range(div, ticks + 1, div))
    # order within the ISR: current loop first, then the release
    for t in rel:
        i = trace.index((t, REL))
        assert trace[i - 1] == (t, CUR)
    # every release is served, in order, start after its release, end `cost` ticks later
    starts = [(t, i) for i, (t, e) in enumerate(trace) if e == START]
    ends = [(t, i) for i, (t, e) in enumerate(trace) if e == END]
    assert len(starts) == len(ends) == len(rel)
    for r, (ts, i_s), (te, i_e) in zip(rel, starts, ends):
        assert ts == r and trace.index((r, REL)) < i_s < i_e
        assert te == r + cost
    return rel, ends


def test_rates_order_deadlines(fw):
    cur_hz, mot_hz = rates(ROOT / "robots" / "paper.toml")
    div = cur_hz // mot_hz
    ticks = cur_hz  # one simulated second
    trace = run_traced(fw, ticks)
    check_schedule(trace, ticks, div, cost=0)
    assert fw.peek()["tick"] == mot_hz
    assert fw.status()["motion_late"] == 0 and fw.status()["motion_skipped"] == 0


@pytest.mark.parametrize("mode", [wmr_fw.MODE_LYAPUNOV, wmr_fw.MODE_COMPUTED_TORQUE])
def test_deadline_met_with_the_laws_running_most_of_the_period(fw, mode):
    cur_hz, mot_hz = rates(ROOT / "robots" / "paper.toml")
    div = cur_hz // mot_hz
    ticks = 2000
    trace = run_traced(fw, ticks, cost=div - 1, mode=mode)  # preempted by div-1 ticks
    rel, ends = check_schedule(trace, ticks, div, cost=div - 1)
    for (te, _), r_next in zip(ends, rel[1:]):
        assert te < r_next  # done before the next release: the deadline
    assert fw.status()["motion_late"] == 0


def test_overrun_is_counted_and_the_current_loop_keeps_its_rate(fw):
    cur_hz, mot_hz = rates(ROOT / "robots" / "paper.toml")
    div = cur_hz // mot_hz
    ticks = 1000
    trace = run_traced(fw, ticks, cost=div + 2)
    cur = [t for t, e in trace if e == CUR]
    assert cur == list(range(1, len(cur) + 1)) and len(cur) >= ticks
    s = fw.status()
    assert s["motion_late"] > 0
    # every release is either served (late) or counted as skipped
    rel = sum(1 for _, e in trace if e == REL)
    served = sum(1 for _, e in trace if e == START)
    in_flight = -(-(div + 2) // div)  # releases that may still wait at the end of the run
    assert 0 <= rel - served - s["motion_skipped"] <= in_flight
    fw.set_motion_cost(0)


def test_rates_follow_the_robot_file(tmp_path):
    """motion_hz = 500 in a copy of the robot file and of its contract.json (the rates the
    firmware runs at are the contract's; gen_config refuses a robot file that disagrees): a
    release every 20 ticks."""
    text = (ROOT / "robots" / "paper.toml").read_text()
    robot = tmp_path / "slow.toml"
    robot.write_text(re.sub(r"(?m)^motion_hz = [0-9.]+", "motion_hz = 500.0", text))
    gen = tmp_path / "gen"
    shutil.copytree(ROOT / "generated" / "paper", gen)
    contract = json.loads((gen / "contract.json").read_text())
    contract["rates_hz"]["motion"] = 500.0
    (gen / "contract.json").write_text(json.dumps(contract))
    out = wmr_fw.build(tmp_path / "b", targets=("lib",), ROBOT=robot, GEN=gen / "c")
    fw = wmr_fw.Firmware(out / "libwmr_fw.so")
    trace = run_traced(fw, 1000)
    check_schedule(trace, 1000, 20, cost=0)
    assert '"motion_div": 20' in (out / "gen" / "board.json").read_text()
