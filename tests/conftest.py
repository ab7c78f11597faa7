"""Shared fixtures: paths of the checkout and the default robot. Tests never write into it."""

from __future__ import annotations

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
