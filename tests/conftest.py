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


# every test's time (setup + call + teardown) in .pytest_cache/tasknet-durations-<-m>.json, slowest first: where the
# suite's minutes go, without --durations=0's wall of text in CI's log
_DURATIONS: dict[str, float] = {}


def pytest_runtest_logreport(report) -> None:
    _DURATIONS[report.nodeid] = _DURATIONS.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session) -> None:
    import json
    if hasattr(session.config, "workerinput"):   # (an xdist worker: its controller has every report)
        return
    marks = session.config.getoption("markexpr") or "all"
    name = "".join(c if c.isalnum() else "-" for c in marks)
    out = Path(session.config.rootpath) / ".pytest_cache" / f"tasknet-durations-{name}.json"
    try:
        out.parent.mkdir(exist_ok=True)
        ranked = dict(sorted(_DURATIONS.items(), key=lambda kv: -kv[1]))
        out.write_text(json.dumps({"total_s": round(sum(ranked.values()), 1), "tests": ranked}, indent=1))
    except OSError:
        pass
