"""Property-based fuzzing of scenario input (issue 14): mutate the shipped scenarios field by field and
byte by byte; every outcome is a Scenario or one ScenarioError line (CLI: exit 0 or 2, one line), fast."""

from __future__ import annotations

import copy
import math
import os
import time
import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import PAPER, SMALL
from tasknet.deploy.cli import main
from tasknet.model.system import ScenarioError, scenario_from_dict

BASES = {"small": tomllib.loads(SMALL.read_text()), "paper": tomllib.loads(PAPER.read_text())}
EXAMPLES = int(os.environ.get("TASKNET_FUZZ_EXAMPLES", "300"))   # a longer hunt: TASKNET_FUZZ_EXAMPLES=4000 (passed, 2026-12-16)
FAST = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])


def _paths(tree, prefix=()) -> list[tuple]:
    """Every place in a TOML tree a value sits: keys of tables, indices of arrays."""
    out = []
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else ()
    for key, value in items:
        out.append(prefix + (key,))
        if isinstance(value, (dict, list)) and len(out) < 4000:
            out.extend(_paths(value, prefix + (key,)))
    return out


PATHS = {name: _paths(tree) for name, tree in BASES.items()}

WRONG = st.one_of(
    st.text(max_size=20), st.booleans(), st.just({}), st.just([]), st.just([[]]), st.just([[[1.0]]]),
    st.sampled_from([0, -1, 1, 2**63, 10**400, -(10**30), 1e308, -1e308, 1e-320, math.nan, math.inf, -math.inf]),
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-(10**20), max_value=10**20),
    st.lists(st.floats(allow_nan=False, width=32), max_size=5),
    st.sampled_from(["sensor/\uff13", "../../x", "\x00", "plant", "é" * 100, "1e400"]),
)


def _set(tree, path: tuple, value) -> None:
    for key in path[:-1]:
        tree = tree[key]
    tree[path[-1]] = value


def _assert_one_line(call) -> None:
    started = time.monotonic()
    try:
        call()
    except ScenarioError as exc:
        assert "\n" not in str(exc) and str(exc), repr(exc)
    assert time.monotonic() - started < 20


@FAST
@given(base=st.sampled_from(sorted(BASES)), data=st.data(), value=WRONG)
def test_any_field_set_to_anything_is_a_scenario_or_one_line(base, data, value):
    tree = copy.deepcopy(BASES[base])
    path = data.draw(st.sampled_from(PATHS[base]))
    _set(tree, path, value)
    _assert_one_line(lambda: scenario_from_dict(tree, "fuzz", check_bounds=True))


@FAST
@given(base=st.sampled_from(sorted(BASES)), data=st.data())
def test_a_field_removed_is_a_scenario_or_one_line(base, data):
    tree = copy.deepcopy(BASES[base])
    path = data.draw(st.sampled_from(PATHS[base]))
    parent = tree
    for key in path[:-1]:
        parent = parent[key]
    del parent[path[-1]]
    _assert_one_line(lambda: scenario_from_dict(tree, "fuzz", check_bounds=True))


@settings(max_examples=EXAMPLES // 2, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(position=st.floats(min_value=0, max_value=1), junk=st.text(min_size=1, max_size=8))
def test_a_file_with_junk_inserted_is_exit_0_or_2_and_one_line(tmp_path_factory, capsys, position, junk):
    text = SMALL.read_text()
    at = int(position * len(text))
    path = tmp_path_factory.mktemp("fuzz") / "junk.toml"
    path.write_text(text[:at] + junk + text[at:], encoding="utf-8", errors="surrogateescape")
    capsys.readouterr()
    code = main(["check", str(path)])
    err = capsys.readouterr().err
    assert code in (0, 2), err
    assert code == 0 or (err.count("\n") == 1 and err.startswith("tasknet: error: ")), err


HOSTS_BASE = {"hosts": [{"name": "a", "nodes": ["plant", "center"], "address": "10.0.0.1"},
                        {"name": "b", "address": "10.0.0.2"}],
              "links": [{"between": ["a", "b"], "rate": "10mbit", "delay_ms": 1.0, "jitter_ms": 0.5, "loss": 0.1}]}
HOSTS_PATHS = _paths(HOSTS_BASE)


@FAST
@given(mutations=st.lists(st.tuples(st.sampled_from(HOSTS_PATHS), WRONG), min_size=1, max_size=3))
def test_a_mutated_hosts_file_is_a_placement_or_one_line(small, mutations):
    """--hosts FILE (issue 12): every mutation gives a placement or one HostsError line."""
    from tasknet.deploy.hosts import Hosts, HostsError, hosts_from_dict

    tree = copy.deepcopy(HOSTS_BASE)
    for path, value in mutations:
        try:
            _set(tree, path, value)
        except (KeyError, IndexError, TypeError):
            pass
    try:
        assert isinstance(hosts_from_dict(tree, small, "h.toml"), Hosts)
    except HostsError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("h.toml: "), repr(exc)
