"""Shared fixtures: paths of the checkout and the default robot. Tests never write into it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER_TOML = ROOT / "robots" / "paper.toml"
GENERATED = ROOT / "generated" / "paper"


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def python() -> str:
    """The interpreter running the tests (the project venv under make test)."""
    return sys.executable


@pytest.fixture(scope="session")
def paper_robot():
    from derive.robot import load_robot
    return load_robot(PAPER_TOML)


@pytest.fixture(scope="session")
def robot(paper_robot):
    """The default robot (pyruntime and SIL tests)."""
    return paper_robot


@pytest.fixture(scope="session")
def twins(paper_robot):
    """The CasADi twins of the default robot, from generated/ (or $WMR_GENERATED)."""
    from pyruntime.twins import GeneratedMissingError, load_twins
    try:
        return load_twins(paper_robot, os.environ.get("WMR_GENERATED"))
    except GeneratedMissingError as e:
        pytest.fail(f"{e} (the simulator needs the generated twins)")


#: Set by CI (.ci/run): a missing toolchain (PIL, Frama-C, libFuzzer, cppcheck) fails the
#: test that needs it instead of skipping it, so CI cannot pass by checking nothing.
REQUIRE_TOOLCHAIN = "WMR_REQUIRE_TOOLCHAIN"


def toolchain_required() -> bool:
    """True when WMR_REQUIRE_TOOLCHAIN is set to a non-empty value other than 0."""
    return os.environ.get(REQUIRE_TOOLCHAIN, "") not in ("", "0")


def require_or_skip(reason: str) -> None:
    """Skip the calling test for a missing tool; fail instead under WMR_REQUIRE_TOOLCHAIN=1."""
    if toolchain_required():
        pytest.fail(f"{reason} ({REQUIRE_TOOLCHAIN} is set: a missing tool is a failure)",
                    pytrace=False)
    pytest.skip(reason)


def pic_toolchain() -> dict:
    """The PIC toolchain's variables (``tools/pil-env.sh``: SDCC, ...); without sdcc or gpsim
    the calling test is skipped, or fails under WMR_REQUIRE_TOOLCHAIN=1."""
    env = subprocess.run(["bash", str(ROOT / "tools/pil-env.sh")], capture_output=True, text=True)
    kv = dict(ln.split("=", 1) for ln in env.stdout.splitlines() if "=" in ln)
    if env.returncode != 0 or not kv.get("SDCC") or not shutil.which(kv.get("GPSIM", "gpsim")):
        require_or_skip("PIC toolchain not installed: run `make pil-toolchain`")
    return kv



#: modules whose module-scoped fixtures are expensive (PIC builds, whole-image gpsim runs, the
#: SIL library, cppcheck over every configuration): under `pytest -n` (make test) each runs on
#: one worker, so those fixtures are built once; every other test is shared out one by one
HEAVY_MODULES = {"test_firmware_gpsim", "test_pil", "test_pil_loop", "test_pic_stack", "test_misra", "test_sil"}


@pytest.hookimpl(tryfirst=True)   # before pytest-xdist reads the group (--dist loadgroup)
def pytest_collection_modifyitems(config, items):
    for item in items:
        mod = item.module.__name__.rsplit(".", 1)[-1] if item.module else ""
        if mod in HEAVY_MODULES:
            item.add_marker(pytest.mark.xdist_group(mod))
