"""firmware/tools/gen_config.py reads shapes, rates and integer ranges from the contract
(wmrio.contract) and refuses a contract the firmware's code cannot follow."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GEN_CONFIG = ROOT / "firmware" / "tools" / "gen_config.py"


def _run(tmp_path, edit=None, robot=ROOT / "robots" / "paper.toml"):
    gen = tmp_path / "paper"
    shutil.copytree(ROOT / "generated" / "paper", gen)
    if edit:
        c = json.loads((gen / "contract.json").read_text())
        edit(c)
        (gen / "contract.json").write_text(json.dumps(c))
    return subprocess.run([sys.executable, str(GEN_CONFIG), "--robot", str(robot), "--board",
                           str(ROOT / "firmware" / "board.toml"), "--manifest",
                           str(gen / "c" / "manifest.json"), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True)


def _fn(c, name):
    return next(f for f in c["functions"] if f["name"] == name)


def test_eta_scales_come_from_the_contract_matrix(tmp_path):
    """Doubling eta_from_wheels' b doubles the eta2 scale factor written into fw_config.h."""
    def read(out):
        h = (out / "fw_config.h").read_text()
        val = {ln.split()[1]: int(ln.split()[2]) for ln in h.splitlines()
               if ln.startswith("#define FW_K_ETA")}
        return val["FW_K_ETA1_MUL"] / 2**val["FW_K_ETA1_SHR"], val["FW_K_ETA2_MUL"] / 2**val["FW_K_ETA2_SHR"]
    a = tmp_path / "a"
    b = tmp_path / "b"
    assert _run(a).returncode == 0
    m = _fn(json.loads((ROOT / "generated" / "paper" / "contract.json").read_text()), "eta_from_wheels")["matrix"]

    def double_b(c):
        _fn(c, "eta_from_wheels")["matrix"] = [m[0], [2 * m[1][0], 2 * m[1][1]]]
    assert _run(b, double_b).returncode == 0
    e1a, e2a = read(a / "out")
    e1b, e2b = read(b / "out")
    assert e1a == e1b
    assert e2b / e2a == pytest.approx(2.0, rel=1e-4)   # 15-bit multiplier: rel. error < 2^-14


@pytest.mark.parametrize("matrix", [[[0.0375, 0.03], [0.1875, -0.1875]],
                                    [[0.0375, 0.0375], [0.1875, 0.1875]],
                                    [[0.0375, 0.0375, 0.0], [0.1875, -0.1875, 0.0]]])
def test_eta_matrix_not_sum_difference_is_refused(tmp_path, matrix):
    def edit(c):
        _fn(c, "eta_from_wheels")["matrix"] = matrix
    r = _run(tmp_path, edit)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "eta_from_wheels" in err[0], r.stderr
    assert not (tmp_path / "out" / "fw_config.h").exists()


def test_stale_contract_rates_are_refused(tmp_path):
    def edit(c):
        c["rates_hz"]["motion"] = 500.0
    r = _run(tmp_path, edit)
    assert r.returncode == 2 and "re-run `make derive`" in r.stderr, r.stderr


def test_wrong_rate_of_a_called_function_is_refused(tmp_path):
    def edit(c):
        _fn(c, "odometry")["rate"] = "current"
    r = _run(tmp_path, edit)
    assert r.returncode == 2 and "odometry runs at 'current'" in r.stderr, r.stderr
