"""SET_MODE 3: computed torque on the front point (the point l3 ahead that pyruntime's
`ball` behaviour pushes with), by the d = 0 mirror symmetry, on the host build of the
motion controller: round trip, its torque against the front-point law, and the refusal on
a robot with d != 0."""

from __future__ import annotations

import importlib.util
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("wmr_fw", ROOT / "firmware" / "host" / "wmr_fw.py")
wmr_fw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wmr_fw)
MANIFEST = json.loads((ROOT / "generated" / "paper" / "c" / "manifest.json").read_text())
CT = next(f for f in MANIFEST["functions"] if f["name"] == "computed_torque")
CT_IN = {a["name"]: a for a in CT["inputs"]}
TAU_ERR = CT["outputs"][0]["max_abs_error"]    # the law's proven bound (manifest), N m
Q16 = 65536


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    out = wmr_fw.build(tmp_path_factory.mktemp("fw_front"), targets=("lib",))
    return wmr_fw.Firmware(out / "libwmr_fw.so")


def test_set_mode_3_round_trip(fw):
    frame = wmr_fw.encode(0x01, 9, mode=wmr_fw.MODE_FRONT)
    assert fw.roundtrip(frame) == frame
    fw.reset()
    fw.send(0x01, 9, mode=wmr_fw.MODE_FRONT)
    assert fw.peek()["mode"] == wmr_fw.MODE_FRONT and fw.peek()["motors_on"] == 1
    assert fw.status()["rx_bad_msg"] == 0


def _quant(v, frac):
    """v on the grid of the coarser of Q16 and the law's format (exact through both)."""
    step = 2.0 ** -min(16, frac)
    return round(v / step) * step


def _cases(n=24, seed=3):
    rng = np.random.default_rng(seed)
    f = {k: CT_IN[k]["frac_bits"] for k in ("p_d", "p_d_dot", "p_d_ddot")}
    for _ in range(n):
        q = [_quant(rng.uniform(-3, 3), 22), _quant(rng.uniform(-3, 3), 22), _quant(rng.uniform(-3.1, 3.1), 16)]
        pd = [_quant(q[0] + rng.uniform(-1, 1), f["p_d"][0]), _quant(q[1] + rng.uniform(-1, 1), f["p_d"][1])]
        pv = [_quant(rng.uniform(-0.5, 0.5), f["p_d_dot"][i]) for i in range(2)]
        pa = [_quant(rng.uniform(-0.5, 0.5), f["p_d_ddot"][i]) for i in range(2)]
        yield q, pd, pv, pa


def _firmware_tau(fw, q, pd, pv, pa):
    fw.reset()
    fw.send(0x06, 1, q=[round(v * Q16) for v in q])
    fw.send(0x03, 2, p_d=[round(v * Q16) for v in pd], p_d_dot=[round(v * Q16) for v in pv],
            p_d_ddot=[round(v * Q16) for v in pa])
    fw.send(0x01, 3, mode=wmr_fw.MODE_FRONT)
    fw.motion_step_io((0, 0))          # encoders at rest: eta = 0
    p = fw.peek()
    assert p["q"] == [round(v * Q16) for v in q]
    return np.array(p["tau"]) / Q16


def test_front_point_law_matches_the_mirrored_float_law(fw, twins):
    """The firmware's mode-3 torque against (a) the generated float law on the mirror state
    computed here, (x, y, phi + pi, -eta1, eta2) with phi + pi wrapped as the firmware does
    (its pi rounded to x[2]'s format), torques swapped and negated; and (b) pyruntime's
    front-point law (FloatController, point="front"). Bound: the manifest's proven
    max_abs_error of computed_torque's tau (the inputs are exact in every format), plus for
    (b) the float difference |a - b| caused by the rounded pi (computed, ~1e-8 N m)."""
    from pyruntime.controllers import FloatController
    g = json.loads(json.dumps(twins.robot.gains))
    Kp, Kd = g["computed_torque"]["Kp"], g["computed_torque"]["Kd"]
    frac_phi = CT_IN["x"]["frac_bits"][2]
    pi_q = round(math.pi * 2**frac_phi) / 2**frac_phi
    ctl = FloatController(twins)
    worst = 0.0
    for q, pd, pv, pa in _cases():
        tau_fw = _firmware_tau(fw, q, pd, pv, pa)
        phi_m = q[2] + pi_q
        if phi_m > pi_q:
            phi_m -= 2 * pi_q
        xm = [q[0], q[1], phi_m, -0.0, 0.0]
        tm = np.asarray(twins.computed_torque(xm, pd, pv, pa, Kp, Kd)).ravel()
        tau_a = np.array([-tm[1], -tm[0]])
        tau_b = ctl.computed_torque(np.array(q + [0.0, 0.0]), pd, pv, pa, point="front")
        ab = np.abs(tau_a - tau_b)
        assert np.all(ab < 1e-6), ab
        err = np.abs(tau_fw - tau_a)
        assert np.all(err <= np.array(TAU_ERR)), (q, pd, pv, pa, tau_fw, tau_a)
        assert np.all(np.abs(tau_fw - tau_b) <= np.array(TAU_ERR) + ab)
        worst = max(worst, float(err.max()))
    assert worst > 0.0          # the comparison is not trivially exact


def test_mode_3_is_not_the_caster_law(fw, twins):
    """The same inputs under mode 2 give a different torque (the test can tell them apart)."""
    q, pd, pv, pa = next(_cases())
    tau3 = _firmware_tau(fw, q, pd, pv, pa)
    fw.send(0x01, 4, mode=wmr_fw.MODE_COMPUTED_TORQUE)
    fw.motion_step_io((0, 0))
    tau2 = np.array(fw.peek()["tau"]) / Q16
    assert np.max(np.abs(tau3 - tau2)) > 10 * max(TAU_ERR)


def test_mode_3_refused_when_d_is_not_zero(tmp_path):
    text = (ROOT / "robots" / "paper.toml").read_text()
    robot = tmp_path / "offset_cm.toml"
    robot.write_text(re.sub(r"(?m)^d = [0-9.]+", "d = 0.01", text))
    out = wmr_fw.build(tmp_path / "b", targets=("lib",), ROBOT=robot, GEN=ROOT / "generated" / "paper" / "c")
    assert '"front_point": false' in (out / "gen" / "board.json").read_text()
    f = wmr_fw.Firmware(out / "libwmr_fw.so")
    f.send(0x01, 1, mode=wmr_fw.MODE_FRONT)
    assert f.status()["rx_bad_msg"] == 1 and f.peek()["mode"] == wmr_fw.MODE_IDLE
    f.send(0x01, 2, mode=wmr_fw.MODE_COMPUTED_TORQUE)   # the caster law still works
    assert f.peek()["mode"] == wmr_fw.MODE_COMPUTED_TORQUE
