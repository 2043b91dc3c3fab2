"""Property-based fuzzing of scenario input (issue 14): mutate the shipped scenarios field by field and
byte by byte; every outcome is a Scenario or one ScenarioError line (CLI: exit 0 or 2, one line), fast."""

from __future__ import annotations

import copy
import json
import math
import os
import time
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import PAPER, SMALL
from tasknet.deploy.cli.commands import main
from tasknet.model.system import ScenarioError, scenario_from_dict

BASES = {"small": tomllib.loads(SMALL.read_text()), "paper": tomllib.loads(PAPER.read_text())}
# the suite's hunt; a longer one: TASKNET_FUZZ_EXAMPLES=1500 (passed, 2026-12-25) or 4000 (passed, 2026-12-16)
EXAMPLES = int(os.environ.get("TASKNET_FUZZ_EXAMPLES", "120"))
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


CHILD = os.environ.get("TASKNET_FUZZ_CHILD") == "1"
MEMORY_CAP_MB = 512   # the whole hunt's peak RSS (measured: 118 MB): bounded memory, not only one line (issue 14)
in_child = pytest.mark.skipif(not CHILD, reason="runs inside test_the_hunt_stays_within_its_memory_cap")


@pytest.mark.cluster
def test_the_hunt_stays_within_its_memory_cap():
    """Every fuzz test below, in a child process whose peak RSS is measured (RUSAGE_CHILDREN of a fresh
    wrapper holds only that child)."""
    import subprocess
    import sys

    from conftest import ROOT

    wrapper = ("import resource, subprocess, sys; "
               "code = subprocess.call([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', "
               "'tests/test_fuzz.py', '-k', 'not memory_cap']); "
               "print('maxrss_kb', resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(code)")
    done = subprocess.run([sys.executable, "-c", wrapper], capture_output=True, text=True, cwd=ROOT, timeout=1200,
                          env={**os.environ, "TASKNET_FUZZ_CHILD": "1"})
    assert done.returncode == 0, done.stdout[-3000:]
    peak_mb = int(done.stdout.split("maxrss_kb")[-1].split()[0]) / 1024
    assert peak_mb < MEMORY_CAP_MB, f"the fuzz hunt peaked at {peak_mb:.0f} MB"


def _set(tree, path: tuple, value) -> None:
    for key in path[:-1]:
        tree = tree[key]
    tree[path[-1]] = value


def _mutated(tree, mutations: list[tuple]) -> dict:
    """A copy of tree with each (path, value) set where the path still leads (an earlier one may have cut it)."""
    tree = copy.deepcopy(tree)
    for path, value in mutations:
        try:
            _set(tree, path, value)
        except (KeyError, IndexError, TypeError):
            pass
    return tree


def _assert_one_line(call) -> None:
    started = time.process_time()   # (CPU: the check's own work, whatever else loads the machine)
    try:
        call()
    except ScenarioError as exc:
        assert "\n" not in str(exc) and str(exc), repr(exc)
    assert time.process_time() - started < 20


@in_child
@FAST
@given(base=st.sampled_from(sorted(BASES)), data=st.data(), value=WRONG)
def test_any_field_set_to_anything_is_a_scenario_or_one_line(base, data, value):
    tree = copy.deepcopy(BASES[base])
    path = data.draw(st.sampled_from(PATHS[base]))
    _set(tree, path, value)
    _assert_one_line(lambda: scenario_from_dict(tree, "fuzz", check_bounds=True))


@in_child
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


@in_child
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


@in_child
@FAST
@given(mutations=st.lists(st.tuples(st.sampled_from(HOSTS_PATHS), WRONG), min_size=1, max_size=3))
def test_a_mutated_hosts_file_is_a_placement_or_one_line(small, mutations):
    """--hosts FILE (issue 12): every mutation gives a placement or one HostsError line."""
    from tasknet.deploy.hosts.placement import Hosts, HostsError, hosts_from_dict

    tree = _mutated(HOSTS_BASE, mutations)
    try:
        assert isinstance(hosts_from_dict(tree, small, "h.toml"), Hosts)
    except HostsError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("h.toml: "), repr(exc)


NODE_BASE = ["node", "sensor", str(SMALL), "--id", "3", "--run-id", "r", "--connect", "tcp/127.0.0.1:1"]
def _parses(text: str) -> bool:
    """Whether argparse's int or float would take it ('1_0', ' 3', '1e3', 'inf' all are numbers)."""
    for kind in (int, float):
        try:
            kind(text)
            return True
        except ValueError:
            pass
    return False


_not_number = st.text(max_size=8).filter(lambda s: not _parses(s))
NODE_BAD = {   # flag -> values that are wrong for it whatever else the command says
    "role": st.text(max_size=10).filter(lambda s: s not in ("plant", "center", "sensor")),
    "--id": st.one_of(st.integers(max_value=0), st.integers(min_value=7), _not_number).map(str),
    "--run": st.one_of(st.integers(max_value=-1), _not_number).map(str),
    "--seed": st.one_of(st.integers(max_value=-1), st.integers(min_value=2**63), _not_number).map(str),
    "--deadline": st.one_of(st.floats(max_value=0), st.floats(min_value=3601), st.just("nan"), _not_number).map(str),
    "--period": st.one_of(st.floats(max_value=0), st.floats(min_value=60_001), st.just("nan")).map(str),
    "--connect": st.text(max_size=20).filter(lambda s: "/" not in s or s.split("/", 1)[0] not in
                                              ("tcp", "tls", "udp", "quic", "ws", "unixsock-stream")),
    "--rerun-url": st.text(max_size=20).filter(lambda s: not s.startswith("rerun")),
    "--run-id": st.sampled_from(["", "a/b", "*", "x y", "$", "#1", "?"]),
    "--credentials": st.sampled_from(["/nonexistent", "", "\x00"]),
    "--mode": st.text(max_size=8).filter(lambda s: s not in ("client", "peer")),
    "--unknown-flag": st.just("1"),
    # the run's fault plan (model/plan.py): no file, not JSON, not a plan
    "--plan": st.sampled_from(["/nonexistent.json", "/dev/zero", "/", ""]),
}


@in_child
@FAST
@given(flag=st.sampled_from(sorted(NODE_BAD)), data=st.data())
def test_tasknet_node_with_a_bad_argument_is_one_line_exit_2(capsys, flag, data):
    """`tasknet node` (issue 14): any one argument wrong is exit 2 and one line, before any session opens."""
    value = data.draw(NODE_BAD[flag])
    argv = list(NODE_BASE)
    if flag == "role":
        argv[1] = value
    elif flag in argv:
        argv[argv.index(flag) + 1] = value
    else:
        argv += [flag, value]
    capsys.readouterr()
    started = time.process_time()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, (argv, err)
    assert err.count("\n") == 1 and err.startswith("tasknet"), err
    assert time.process_time() - started < 10


FAULTS_BASE = [{"tick": 5, "action": "delay", "node": "sensor/2", "ms": 3.0, "jitter_ms": 1.0, "loss": 0.1},
               {"tick": 9, "action": "cut", "node": "sensor/1", "peer": "sensor/2"},
               {"tick": 12, "action": "pause", "node": "plant", "for_s": 1.0},
               {"tick": 14, "action": "freeze", "node": "center", "for_s": 0.5},
               {"tick": 20, "action": "partition", "host": "h1"}]
FAULTS_PATHS = _paths({"faults": FAULTS_BASE})


@in_child
@FAST
@given(mutations=st.lists(st.tuples(st.sampled_from(FAULTS_PATHS), WRONG), min_size=1, max_size=3))
def test_a_mutated_faults_file_is_faults_or_one_line(small, mutations):
    """--faults FILE (issue 34): every mutation gives faults or one FaultError line naming the field."""
    from tasknet.model.faults import Fault, FaultError, parse_faults

    tree = _mutated({"faults": FAULTS_BASE}, mutations)
    try:
        got = parse_faults(tree["faults"], small.n_sensors, small.horizon)
        assert all(isinstance(f, Fault) for f in got)
    except FaultError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("faults"), repr(exc)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzzrun") / "run"
    assert main(["simulate", str(SMALL), "--runs", "1", "--no-figures", "--out", str(out)]) == 0
    return out, json.loads((out / "summary.json").read_text())


@in_child
@settings(max_examples=max(20, EXAMPLES // 5), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data(), value=WRONG)
def test_a_mutated_run_summary_is_reported_or_one_line(simulated, tmp_path_factory, capsys, monkeypatch, data, value):
    """`tasknet report` and `compare` of a run whose summary.json a disk or a person changed (issue 34): exit 0
    or one line, exit 2 (drawing is left out: its errors go through the same guard)."""
    import shutil

    import tasknet.deploy.results.compare as compare_module
    import tasknet.deploy.results.figures as figures

    base, tree = simulated
    tree = copy.deepcopy(tree)
    paths = [p for p in _paths(tree) if p[0] != "events" or len(p) < 3][:4000]
    path = data.draw(st.sampled_from(paths))
    if data.draw(st.booleans()):
        _set(tree, path, value)
    else:
        parent = tree
        for key in path[:-1]:
            parent = parent[key]
        del parent[path[-1]]
    run = tmp_path_factory.mktemp("mutated") / "run"
    shutil.copytree(base, run)
    try:
        (run / "summary.json").write_text(json.dumps(tree))
    except ValueError:   # (a value JSON cannot hold: an integer of > 4300 digits)
        return
    monkeypatch.setattr(figures, "draw_all", lambda *a, **k: [])
    monkeypatch.setattr(compare_module, "draw_comparison", lambda *a, **k: None)
    for argv in (["report", str(run)], ["compare", str(base), str(run), "--figure", str(run / "c.png")]):
        capsys.readouterr()
        code = main(argv)
        err = capsys.readouterr().err
        assert code in (0, 2, 5), (argv, err)
        assert code != 2 or (err.count("\n") == 1 and err.startswith("tasknet: error: ")), err


# ------------------------------------------------------------------ the Python API (issue 42)

API_ARGS = {
    "out": st.one_of(st.just(""), st.just("/proc/x"), st.just("/"), st.integers(), st.none(), st.just(b"x")),
    "topology": st.one_of(st.text(max_size=8), st.integers(), st.none()),
    "hosts": st.one_of(st.integers(min_value=-3, max_value=3), st.just(""), st.just("abc"), st.booleans(),
                       st.floats(allow_nan=True)),
    "faults": st.one_of(st.just(""), st.just("/nonexistent.toml"), st.integers(), st.just("/dev/zero")),
    "bound": st.one_of(st.text(max_size=8), st.integers(), st.just("")),
    "run": st.one_of(st.integers(min_value=-5, max_value=10 ** 12), st.floats(allow_nan=True), st.text(max_size=3),
                     st.booleans()),
    "seed": st.one_of(st.integers(min_value=-5, max_value=2 ** 70), st.floats(allow_nan=True), st.text(max_size=3)),
    "realtime": st.one_of(st.text(max_size=5), st.integers(), st.none()),
    "period_ms": st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(), st.text(max_size=5)),
    "grace_s": st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(), st.text(max_size=5)),
    "rerun": st.one_of(st.text(max_size=8), st.integers(), st.none()),
    "insecure": st.one_of(st.sampled_from(["false", "true", "", "0"]), st.integers(), st.none()),
    "replace": st.one_of(st.text(max_size=5), st.integers()),
    "extra": st.one_of(st.text(max_size=10), st.lists(st.integers(), max_size=2),
                       st.lists(st.sampled_from(["--bogus", "--run", "x", "--deadline", "-1"]), max_size=3)),
}


@in_child
@settings(max_examples=max(30, EXAMPLES // 3), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_a_cluster_with_bad_arguments_is_one_line_and_starts_nothing(tmp_path_factory, data):
    """Cluster(...) with one to three arguments drawn wrong: built (nothing started) or one ClusterError line,
    and nothing written."""
    from tasknet import Cluster
    from tasknet.deploy.api import ClusterError

    names = data.draw(st.lists(st.sampled_from(sorted(API_ARGS)), min_size=1, max_size=3, unique=True))
    kwargs = {name: data.draw(API_ARGS[name]) for name in names}
    where = tmp_path_factory.mktemp("api") / "run"
    kwargs.setdefault("out", where)
    started = time.process_time()
    try:
        net = Cluster(SMALL, **kwargs)
        assert net.state == "new" and net.proc is None
    except ClusterError as exc:
        assert str(exc) and "\n" not in str(exc), repr(exc)
    assert not where.exists()
    assert time.process_time() - started < 10


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A finished lock-step cluster run of the small scenario, for `replay` of edited records."""
    from tasknet import Cluster

    out = tmp_path_factory.mktemp("fuzzcluster") / "run"
    done = Cluster(SMALL, out=out, insecure=True).start().wait(300)
    assert done.outcome == "complete", done.stderr
    return out


@in_child
@settings(max_examples=max(15, EXAMPLES // 20), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data(), value=WRONG)
def test_replay_of_edited_records_compares_or_says_why_in_one_line(recorded, tmp_path_factory, capsys, data, value):
    """`tasknet replay` of a run one of whose record rows was edited (a field set wrong, or removed): exit 0 or 1
    with its report, or one line, exit 2 -- never a traceback, never "equal" of what it did not compare."""
    import shutil

    import msgpack

    run = tmp_path_factory.mktemp("edited") / "run"
    shutil.copytree(recorded, run)
    role = data.draw(st.sampled_from(["center", "plant", "sensor-1", "sensor-4"]))
    part = data.draw(st.sampled_from(sorted((run / "records" / role).glob("part-*.msgpack"))))
    rows = msgpack.unpackb(part.read_bytes(), raw=False)
    k = data.draw(st.integers(min_value=0, max_value=len(rows) - 1))
    field = data.draw(st.sampled_from(sorted(rows[k])))
    if data.draw(st.booleans()):
        rows[k][field] = value
    else:
        del rows[k][field]
    try:
        part.write_bytes(msgpack.packb(rows, use_bin_type=True))
    except (OverflowError, TypeError, ValueError):   # (a value msgpack cannot hold)
        return
    capsys.readouterr()
    started = time.process_time()
    code = main(["replay", str(run)])
    out, err = capsys.readouterr()
    assert code in (0, 1, 2), (code, err)
    assert code != 2 or (err.count("\n") == 1 and err.startswith("tasknet: error: ")), err
    assert code != 0 or "replay: equal" in out
    assert time.process_time() - started < 30


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    """A small cluster with a long first stage, running while the live calls are drawn."""
    from tasknet import Cluster

    where = tmp_path_factory.mktemp("live")
    scenario = where / "long.toml"
    scenario.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [20000, 80]")
                        .replace("radius = 0.5 }", "radius = 0.001 }"))
    net = Cluster(scenario, out=where / "run", insecure=True).start()
    net.until(tick=5)
    yield net
    net.stop()
    assert net.result.outcome == "interrupted", net.result.stderr


LIVE_WRONG = st.one_of(WRONG, st.sampled_from([0, 1, 3, 6, 7, 99, "sensor/3", "sensor/99", "plant", "center", "h1"]))


@in_child
@settings(max_examples=max(20, EXAMPLES // 10), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(call=st.sampled_from(["until", "sensor", "node", "link", "host", "freeze", "delay", "tick"]),
       a=LIVE_WRONG, b=LIVE_WRONG, c=LIVE_WRONG)
def test_live_calls_on_a_running_cluster_act_or_say_why_in_one_line(running, call, a, b, c):
    """(issue 42) any call of the API on a running cluster, its arguments drawn: it acts (and is undone) or raises
    one ClusterError line before acting; the run goes on."""
    from tasknet.deploy.api import ClusterError

    net = running
    try:
        if call == "until":
            net.until(tick=a, timeout=0.5 if not isinstance(b, (int, float)) or isinstance(b, bool) else b)
        elif call == "sensor":
            said = net.sensor(a).pause()
            net.sensor(a).resume()
            assert said.startswith("paused")
        elif call == "node":
            said = net.node(a).heal()
            assert said
        elif call == "link":
            said = net.link(a, b).cut()
            net.link(a, b).heal()
            assert said.startswith("cut")
        elif call == "host":
            net.host(a).partition()
        elif call == "freeze":
            net.node(a).freeze(b)
        elif call == "delay":
            said = net.node(a).delay(b, loss=c)
            net.node(a).heal()
            assert said
        else:
            assert net.tick() >= 0
    except ClusterError as exc:
        assert str(exc) and "\n" not in str(exc), repr(exc)
    except TimeoutError:
        pass
    assert net.proc.poll() is None, "the run ended"
