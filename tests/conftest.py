from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from tasknet.model.system import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
SMALL = ROOT / "scenarios" / "small.toml"

_RAW = {p: tomllib.loads(p.read_text()) for p in (PAPER, SMALL)}


def raw(path: Path = PAPER) -> dict:
    """A fresh, mutable copy of a scenario's TOML tree."""
    return copy.deepcopy(_RAW[path])


@pytest.fixture(scope="session")
def paper() -> Scenario:
    return load_scenario(PAPER)


@pytest.fixture(scope="session")
def small() -> Scenario:
    return load_scenario(SMALL)
