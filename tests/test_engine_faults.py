"""Faults in the engine (model/engine_faults.py, I26): link cuts and heals at exact ticks, vectorised over the runs,
equal to the per-sensor loop and to Algorithm 2 run under the same realised network (model/replay.py); the CLI's
`simulate --faults` with its certificate; what the engine does not apply yet is refused in one line; and a
lock-step cluster with the same scripted cuts equals the engine with them."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from cluster_helpers import assert_matches_engine, cluster, summary
from conftest import PAPER, SMALL
from tasknet.deploy.certify import engine_realised
from tasknet.deploy.cli import main
from tasknet.model.engine_faults import LinkFaults, cut_intervals, format_cuts, parse_cuts
from tasknet.model.faults import Fault, FaultError, parse_faults
from tasknet.model.graph import neighbours
from tasknet.model.noise import draw_run
from tasknet.model.replay import replay
from tasknet.model.simulate import simulate, simulate_per_sensor


def _cuts(sc) -> list[Fault]:
    """Sensor 1's links cut at tick 20 (one healed at 50), sensor 3-4's at 30, every link of sensor 1 healed at 90."""
    nbrs = [[int(j) + 1 for j in row] for row in neighbours(sc.adjacency)]
    faults = [Fault(20, "cut", "sensor/1", peer=f"sensor/{j}") for j in nbrs[0]]
    faults += [Fault(50, "heal", "sensor/1", peer=f"sensor/{nbrs[0][0]}"), Fault(90, "heal", "sensor/1")]
    j = nbrs[2][0]
    faults += [Fault(30, "cut", "sensor/3", peer=f"sensor/{j}"), Fault(10, "delay", "sensor/2", ms=5.0),
               Fault(40, "freeze", "plant", for_s=1.0)]
    return faults


def test_a_step_has_the_graph_its_faults_left(small):
    lf = LinkFaults(small.adjacency, small.alpha, _cuts(small))
    nbrs = [tuple(int(j) for j in row) for row in neighbours(small.adjacency)]
    assert lf.cut_at(19) == frozenset() and np.array_equal(lf.mixing(19), np.eye(6) - small.alpha * small.laplacian)
    assert lf.summed(20, 0, nbrs[0]) == () and all(0 not in lf.summed(20, j, nbrs[j]) for j in nbrs[0])
    assert lf.summed(50, 0, nbrs[0]) == (nbrs[0][0],)                 # one link healed
    assert lf.summed(90, 0, nbrs[0]) == nbrs[0]                       # all of them
    W = lf.mixing(60)
    assert np.allclose(W.sum(axis=1), 1.0) and np.allclose(W, W.T)    # still a consensus matrix


@pytest.mark.parametrize("name", ["small", "paper"])
def test_the_vectorised_engine_with_cuts_equals_the_per_sensor_loop(name, request):
    sc = request.getfixturevalue(name)
    faults = _cuts(sc) if name == "small" else \
        [Fault(1100, "cut", "sensor/30", peer=f"sensor/{j + 1}") for j in neighbours(sc.adjacency)[29]]
    lf = LinkFaults(sc.adjacency, sc.alpha, faults)
    vec = simulate(sc, runs=2, faults=lf)
    loop = simulate_per_sensor(sc, run=0, faults=lf)
    assert [(s.t, s.cause) for s in vec.switches[0]] == [(s.t, s.cause) for s in loop.switches[0]]
    for attr in ("x", "xhat_s", "u"):   # (the paper's cut lets x run to ~700 before the last switch: relative too)
        np.testing.assert_allclose(getattr(vec, attr)[:, 0], getattr(loop, attr)[:, 0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(vec.xhat_first, loop.xhat_first, rtol=1e-9, atol=1e-9)
    nominal = simulate(sc, runs=1)
    assert np.abs(vec.xhat_first[: nominal.ticks] - nominal.xhat_first[: vec.ticks]).max() > 1e-6   # they did act


def test_the_engine_is_algorithm_2_under_the_realised_network_it_had(small):
    lf = LinkFaults(small.adjacency, small.alpha, _cuts(small))
    res = simulate(small, runs=1, faults=lf)
    realised = engine_realised(res, lf)
    assert realised.faulted and realised.step(25, 0).summed == ((),) * small.L
    rep = replay(small, realised, draw_run(small, 0))
    np.testing.assert_allclose(rep.x, res.x[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.xhat, res.xhat_first, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.u, res.u[:, 0], rtol=0, atol=1e-12)


def test_what_the_engine_does_not_apply_is_refused_naming_the_entry(small):
    for fault, said in [(Fault(5, "kill", "sensor/2"), "kill is not applied by the engine yet"),
                        (Fault(5, "delay", "sensor/2", loss=0.1), "delay with loss is not applied"),
                        (Fault(5, "heal", "plant"), "heal plant: the engine heals only sensors' links")]:
        with pytest.raises(FaultError, match="faults\\[1\\].action: " + said.replace("(", "\\(")):
            LinkFaults(small.adjacency, small.alpha, [Fault(1, "cut", "sensor/1", peer="sensor/2"), fault])


def test_simulate_with_a_faults_file_applies_it_and_audits_the_network_it_had(tmp_path, capsys):
    faults = tmp_path / "cut.toml"
    faults.write_text('[[faults]]\ntick = 20\naction = "cut"\nnode = "sensor/1"\npeer = "sensor/2"\n'
                      '[[faults]]\ntick = 60\naction = "heal"\nnode = "sensor/1"\n')
    out = tmp_path / "run"
    assert main(["simulate", str(SMALL), "--runs", "3", "--faults", str(faults), "--out", str(out),
                 "--no-figures"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine_faults"] == ["cut sensor/1 sensor/2 at tick 20", "heal sensor/1 at tick 60"]
    cert = summary["certificate"]
    assert cert["faulted"] and cert["realised"]["chi_violations"] == 0 and cert["unsafe_switches"] == 0
    assert "certificate:" in capsys.readouterr().out

    bad = tmp_path / "kill.toml"
    bad.write_text('[[faults]]\ntick = 20\naction = "kill"\nnode = "sensor/1"\n')
    assert main(["simulate", str(SMALL), "--faults", str(bad), "--out", str(tmp_path / "b"), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "faults[0].action: kill is not applied by the engine yet" in err
    assert "run it with `tasknet up`" in err
    assert PAPER.exists()


def test_the_schedule_the_sensors_are_given_is_the_engine_s(small):
    intervals = cut_intervals(_cuts(small))
    assert parse_cuts(format_cuts(intervals)) == intervals
    assert intervals == LinkFaults(small.adjacency, small.alpha, _cuts(small)).intervals
    for bad in ("1-1:3:4", "1-2:5:5", "1-2:x:", "1-2:3"):
        with pytest.raises(ValueError, match="is not i-j:from:to"):
            parse_cuts(bad)


CUTS = """
[[faults]]
tick = 20
action = "cut"
node = "sensor/1"
peer = "sensor/2"
[[faults]]
tick = 30
action = "cut"
node = "sensor/3"
peer = "sensor/4"
[[faults]]
tick = 60
action = "heal"
node = "sensor/1"
peer = "sensor/2"
[[faults]]
tick = 90
action = "heal"
node = "sensor/3"
"""


@pytest.mark.cluster
def test_a_lockstep_cluster_with_scripted_cuts_equals_the_engine_with_them(tmp_path, small):
    """The sensors apply the scripted cuts at their steps themselves (the launcher's messages would arrive a tick
    or two late): x, every sensor's estimate, xhat_s, u and the switches are the engine's to 1e-9."""
    path = tmp_path / "cuts.toml"
    path.write_text(CUTS)
    faults = parse_faults(tomllib.loads(CUTS)["faults"], small.n_sensors, small.horizon)
    nbrs = [set(int(j) + 1 for j in row) for row in neighbours(small.adjacency)]
    assert 2 in nbrs[0] and 4 in nbrs[2]   # (the links exist)
    out = tmp_path / "run"
    done = cluster(SMALL, out, faults=path).start().wait(300)
    assert done.exit_code == 0 and done.outcome == "complete", done.stderr
    lf = LinkFaults(small.adjacency, small.alpha, faults)
    ref = assert_matches_engine(out, small, 0, faults=lf)
    assert np.abs(ref.xhat_first - simulate(small, runs=1).xhat_first[: ref.ticks]).max() > 1e-6   # they acted
    s = summary(out)
    assert s["messages"]["sensor-1"]["cut_dropped"] > 0 and s["messages"]["sensor-4"]["cut_dropped"] > 0
    assert {(e["action"], e["target"]) for e in s["events"] if e.get("action")} >= {("cut", "sensor/1"),
                                                                                    ("heal", "sensor/3")}
