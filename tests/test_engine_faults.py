"""Faults in the engine (model/engine_faults.py, I26, I27): link cuts and heals at exact ticks, and sensors' losses
decided by each message's identity (model/loss.py), vectorised over the runs, equal to the per-sensor loop and to
Algorithm 2 run under the same realised network (model/replay.py); the CLI's `simulate --faults` with its
certificate; what the engine does not apply yet is refused in one line; and lock-step clusters with the same
scripted cuts, and losses, equal the engine with them."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pyarrow.parquet as pq
import pytest

from cluster_helpers import assert_matches_engine, cluster, summary
from conftest import PAPER, SMALL, raw
from tasknet.deploy.cli.commands import main
from tasknet.deploy.results.certify import engine_realised
from tasknet.model import loss
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.faults import Fault, FaultError, faults_toml, parse_faults
from tasknet.model.graph import neighbours
from tasknet.model.noise import draw_run
from tasknet.model.replay import replay
from tasknet.model.schedule import (
    LinkLoss,
    cut_intervals,
    format_cuts,
    format_losses,
    loss_schedule,
    losses_into,
    lost_on_link,
    parse_cuts,
    parse_losses,
)
from tasknet.model.simulate import simulate, simulate_per_sensor
from tasknet.model.system import scenario_from_dict


def _cluster_equals_engine(tmp_path, sc, scenario, faults: list[Fault], bound: str = "theorem") -> tuple:
    """A lock-step cluster run of `scenario` with these faults scripted, given to the API as objects: complete, and
    the engine's run 0 with the same faults to 1e-9 (x, every sensor's estimate, xhat_s, u, the switches); (the
    engine's run, the summary)."""
    assert parse_faults(tomllib.loads(faults_toml(faults))["faults"], sc.n_sensors, sc.horizon) == tuple(faults)
    out = tmp_path / "run"
    done = cluster(scenario, out, "--bound", bound, faults=faults).start().wait(600)
    assert done.exit_code == 0 and done.outcome == "complete", done.stderr
    ref = assert_matches_engine(out, sc, 0, faults=LinkFaults(sc, faults), bound=bound)
    assert np.nanmax(np.abs(ref.xhat_first - simulate(sc, runs=1).xhat_first[: ref.ticks])) > 1e-6   # they acted
    return ref, summary(out)


def _cuts(sc) -> list[Fault]:
    """Sensor 1's links cut at tick 20 (one healed at 50), sensor 3-4's at 30, every link of sensor 1 healed at 90."""
    nbrs = [[int(j) + 1 for j in row] for row in neighbours(sc.adjacency)]
    faults = [Fault(20, "cut", "sensor/1", peer=f"sensor/{j}") for j in nbrs[0]]
    faults += [Fault(50, "heal", "sensor/1", peer=f"sensor/{nbrs[0][0]}"), Fault(90, "heal", "sensor/1")]
    j = nbrs[2][0]
    faults += [Fault(30, "cut", "sensor/3", peer=f"sensor/{j}"), Fault(10, "delay", "sensor/2", ms=5.0),
               Fault(40, "freeze", "plant", for_s=1.0)]
    return faults


@pytest.fixture(scope="module")
def paper_1400():
    """The paper's graph and sensors with stages 900/200/300: its cut of sensor 30 at 1100 still grows x for 300
    ticks (the whole 2100 of the paper, looped sensor by sensor, took 13-15 s a test)."""
    tree = raw(PAPER)
    tree["tasks"]["stage_lengths"] = [900, 200, 300]
    return scenario_from_dict(tree)


@pytest.fixture(scope="module")
def paper_500():
    """... and with stages 300/100/100, for losses from tick 100."""
    tree = raw(PAPER)
    tree["tasks"]["stage_lengths"] = [300, 100, 100]
    return scenario_from_dict(tree)


def test_a_step_has_the_graph_its_faults_left(small):
    lf = LinkFaults(small, _cuts(small))
    nbrs = [tuple(int(j) for j in row) for row in neighbours(small.adjacency)]
    assert lf.cut_at(19) == frozenset() and np.array_equal(lf.mixing(19), np.eye(6) - small.alpha * small.laplacian)
    assert lf.summed(20, 0, nbrs[0], 1) == ((),) and all(0 not in lf.summed(20, j, nbrs[j], 1)[0] for j in nbrs[0])
    assert lf.summed(50, 0, nbrs[0], 2) == ((nbrs[0][0],),) * 2      # one link healed
    assert lf.summed(90, 0, nbrs[0], 1) == (nbrs[0],)                # all of them
    W = lf.mixing(60)
    assert np.allclose(W.sum(axis=1), 1.0) and np.allclose(W, W.T)    # still a consensus matrix


@pytest.mark.parametrize("name", ["small", "paper_1400"])
def test_the_vectorised_engine_with_cuts_equals_the_per_sensor_loop(name, request):
    sc = request.getfixturevalue(name)
    faults = _cuts(sc) if name == "small" else \
        [Fault(1100, "cut", "sensor/30", peer=f"sensor/{j + 1}") for j in neighbours(sc.adjacency)[29]]
    lf = LinkFaults(sc, faults)
    vec = simulate(sc, runs=2, faults=lf)
    loop = simulate_per_sensor(sc, run=0, faults=lf)
    assert [(s.t, s.cause) for s in vec.switches[0]] == [(s.t, s.cause) for s in loop.switches[0]]
    # (the paper's cut lets x run to ~700 before the last switch, and the loop steps as a sensor process does, its
    # local update in one gathered product (model/sensor_step.py): the engine's rounding, grown 1000 ticks, 2.6e-9)
    # -- relative to the state's size, the estimates included)
    scale = 1.0 if name == "small" else 10 * float(np.nanmax(np.abs(vec.x[:, 0])))
    for attr in ("x", "xhat_s", "u"):
        np.testing.assert_allclose(getattr(vec, attr)[:, 0], getattr(loop, attr)[:, 0], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(vec.xhat_first, loop.xhat_first, rtol=0, atol=1e-9 * scale)
    nominal = simulate(sc, runs=1)
    assert np.abs(vec.xhat_first[: nominal.ticks] - nominal.xhat_first[: vec.ticks]).max() > 1e-6   # they did act


def test_the_engine_is_algorithm_2_under_the_realised_network_it_had(small):
    lf = LinkFaults(small, _cuts(small))
    res = simulate(small, runs=1, faults=lf)
    realised = engine_realised(res, lf)
    assert realised.faulted and realised.step(25, 0).summed == ((),) * small.L
    rep = replay(small, realised, draw_run(small, 0))
    np.testing.assert_allclose(rep.x, res.x[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.xhat, res.xhat_first, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.u, res.u[:, 0], rtol=0, atol=1e-12)


def test_what_the_engine_does_not_apply_is_refused_naming_the_entry(small):
    for fault, said in [(Fault(5, "pause", "sensor/3"), "pause sensor/3 is not applied by the engine yet unless a pause"),
                        (Fault(5, "kill", "plant"), "kill plant is not applied by the engine yet"),
                        (Fault(5, "restart", "sensor/3"), "restart sensor/3 without a kill before it"),
                        (Fault(5, "kill", "center"), "kill center is not applied by the engine yet")]:
        with pytest.raises(FaultError, match="faults\\[1\\].action: " + said.replace("(", "\\(")):
            LinkFaults(small, [Fault(1, "cut", "sensor/1", peer="sensor/2"), fault])
    with pytest.raises(FaultError, match="faults\\[0\\].action: pause sensor/3 is not applied by the engine yet"):
        LinkFaults(small, [Fault(5, "pause", "sensor/3", for_s=2.0), Fault(9, "resume", "sensor/3")])
    with pytest.raises(FaultError, match="faults\\[0\\].action: kill sensor/1: the sensors killed leave the graph"):
        LinkFaults(small, [Fault(5, "kill", "sensor/1"), Fault(9, "kill", "sensor/4")])   # (2-3 and 5-6 apart)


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

    assert main(["simulate", str(SMALL), "--faults", str(faults), "--bound", "tight", "--out", str(tmp_path / "t"),
                 "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--bound tight: with faults the engine's center would switch on the nominal" in err

    bad = tmp_path / "pause.toml"
    bad.write_text('[[faults]]\ntick = 20\naction = "pause"\nnode = "sensor/1"\n')
    assert main(["simulate", str(SMALL), "--faults", str(bad), "--out", str(tmp_path / "b"), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "faults[0].action: pause sensor/1 is not applied by the engine yet unless" in err
    assert "run it with `tasknet up`" in err
    assert PAPER.exists()


def test_the_schedule_the_sensors_are_given_is_the_engine_s(small):
    intervals = cut_intervals(_cuts(small))
    assert parse_cuts(format_cuts(intervals)) == intervals
    assert intervals == LinkFaults(small, _cuts(small)).intervals
    for bad in ("1-1:3:4", "1-2:5:5", "1-2:x:", "1-2:3"):
        with pytest.raises(ValueError, match="is not i-j:from:to"):
            parse_cuts(bad)


@pytest.mark.cluster
def test_a_lockstep_cluster_with_scripted_cuts_equals_the_engine_with_them(tmp_path, small):
    """The sensors apply the scripted cuts at their steps themselves (the launcher's messages would arrive a tick
    or two late): x, every sensor's estimate, xhat_s, u and the switches are the engine's to 1e-9."""
    nbrs = [set(int(j) + 1 for j in row) for row in neighbours(small.adjacency)]
    assert 2 in nbrs[0] and 4 in nbrs[2]   # (the links exist)
    faults = [Fault(20, "cut", "sensor/1", peer="sensor/2"), Fault(30, "cut", "sensor/3", peer="sensor/4"),
              Fault(60, "heal", "sensor/1", peer="sensor/2"), Fault(90, "heal", "sensor/3")]
    _, s = _cluster_equals_engine(tmp_path, small, SMALL, faults)
    assert s["messages"]["sensor-1"]["cut_dropped"] > 0 and s["messages"]["sensor-4"]["cut_dropped"] > 0
    assert {(e["action"], e["target"]) for e in s["events"] if e.get("action")} >= {("cut", "sensor/1"),
                                                                                    ("heal", "sensor/3")}


# ------------------------------------------------------------------ losses (I27)

def _losses(sc) -> list[Fault]:
    """The link 2 -> 1 loses 30 % of its iterates from tick 10, the link 1 -> 2 half from 20 (5 ms late), both
    healed at 80 by healing sensor 2; the link 3 -> 4 loses 20 % from 30 to the end."""
    return [Fault(10, "delay", "sensor/2", loss=0.3, peer="sensor/1"),
            Fault(20, "delay", "sensor/1", ms=5.0, loss=0.5, peer="sensor/2"),
            Fault(80, "heal", "sensor/2"), Fault(30, "delay", "sensor/3", loss=0.2, peer="sensor/4")]


def test_a_loss_is_one_rule_for_one_message_and_for_a_batch_of_runs():
    salts = [loss.salt(7, r, "sensor/3", "in") for r in range(50)]
    batch = loss.draw(np.array(salts, dtype=np.uint64), "est", 1234, np.full(50, 5), 2)
    assert batch.tolist() == [loss.draw(s, "est", 1234, 5, 2) for s in salts]   # the bus's and the engine's
    assert len(set(salts)) == 50 and loss.salt(7, 0, "sensor/3", "in") != loss.salt(7, 0, "sensor/3", "out")
    draws = np.array([loss.draw(salts[0], "est", t, 5, 0) for t in range(20000)])
    assert abs((draws < 0.1).mean() - 0.1) < 0.01 and 0 <= draws.min() and draws.max() < 1
    assert not loss.is_lost(salts[0], 0.0, "u", 5) and loss.is_lost(salts[0], 1.0, "y", 5, 2)


def test_a_loss_lasts_until_what_ends_it_and_the_sensors_are_given_the_same(small):
    rules = loss_schedule(_losses(small) + [Fault(50, "delay", "sensor/3", loss=0.5), Fault(60, "cut", "sensor/4",
                                                                                              peer="sensor/3")])
    assert rules == [LinkLoss(1, 0, 0.3, 10, 80), LinkLoss(0, 1, 0.5, 20, 80), LinkLoss(2, 3, 0.2, 30, 60)]
    link = {"node": "sensor/1", "peer": "sensor/2"}
    assert loss_schedule([Fault(5, "delay", loss=0.2, **link), Fault(9, "delay", ms=3.0, **link),
                          Fault(12, "delay", loss=0.4, **link)]) == \
        [LinkLoss(0, 1, 0.2, 5, 9), LinkLoss(0, 1, 0.4, 12, None)]      # a later delay replaces it
    assert parse_losses(format_losses(rules)) == rules
    for bad in ("1>1:0.1:3:4", "1>2:0:3:", "1>2:0.5:5:5", "x>2:0.1:1:", "1>2:0.1:3", "1>*:0.1:3:"):
        with pytest.raises(ValueError, match="is not j>i:p:from:to"):
            parse_losses(bad)
    into = losses_into(rules, 1, [0, 2], small.seed, 0)   # sensor 2's links in: the one from 1
    assert list(into) == [1] and into[1][0][:3] == (20, 80, 0.5)
    lf = LinkFaults(small, _losses(small)).bind(small.seed, [0])
    nbrs = [tuple(int(j) for j in row) for row in neighbours(small.adjacency)]
    for t in range(15, 90):   # what a sensor process drops is what the engine leaves out
        for i in range(small.n_sensors):
            into = losses_into(lf.losses, i, nbrs[i], small.seed, 0)
            kept = tuple(j for j in nbrs[i] if not (j + 1 in into and lost_on_link(into[j + 1], t + 1, j + 1, 0)))
            assert lf.summed(t, i, nbrs[i], 1) == (kept,), (t, i)


@pytest.mark.parametrize("name", ["small", "paper_500"])
def test_the_vectorised_engine_with_losses_equals_the_per_sensor_loop_run_by_run(name, request):
    sc = request.getfixturevalue(name)
    faults = _losses(sc) if name == "small" else \
        [Fault(100, "delay", f"sensor/{j + 1}", loss=0.1, peer=f"sensor/{i + 1}")
         for i in range(sc.n_sensors) for j in neighbours(sc.adjacency)[i]]
    lf = LinkFaults(sc, faults)
    vec = simulate(sc, runs=3, faults=lf)
    assert lf.runs == [0]   # (simulate drew the runs' losses on its own bound copy)
    loops = {run: simulate_per_sensor(sc, run=run, faults=lf) for run in (0, 2)}   # each run its own losses
    for run, loop in loops.items():
        assert [(s.t, s.cause) for s in vec.switches[run]] == [(s.t, s.cause) for s in loop.switches[0]]
        for attr in ("x", "xhat_s", "u"):
            np.testing.assert_allclose(getattr(vec, attr)[: loop.ticks, run], getattr(loop, attr)[:, 0],
                                       rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(vec.xhat_first, loops[0].xhat_first, rtol=1e-9, atol=1e-9)
    assert np.abs(vec.xhat_first - simulate(sc, runs=1).xhat_first[: vec.ticks]).max() > 1e-6   # they did act
    realised = engine_realised(vec, lf)   # run 0's network: Algorithm 2 under it is the engine's run 0
    rep = replay(sc, realised, draw_run(sc, 0))
    np.testing.assert_allclose(rep.x, vec.x[:, 0], rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(rep.xhat, vec.xhat_first, rtol=1e-12, atol=1e-10)


@pytest.mark.cluster
def test_a_lockstep_cluster_with_scripted_losses_equals_the_engine_with_them(tmp_path, small):
    """The receivers lose the scripted iterates at their steps, by the messages' identity (I27): x, every
    sensor's estimate, xhat_s, u and the switches are the engine's run to 1e-9."""
    _, s = _cluster_equals_engine(tmp_path, small, SMALL, sorted(_losses(small), key=lambda f: f.tick))
    lost = {i: s["messages"][f"sensor-{i}"]["scripted_lost"] for i in range(1, 7)}
    assert lost[1] > 0 and lost[2] > 0 and lost[4] > 0 and lost[3] == lost[5] == lost[6] == 0, lost
    assert s["certificate"]["realised"]["chi_violations"] == 0


@pytest.mark.cluster
def test_a_paper_cluster_with_loss_on_every_link_and_node_and_a_cut_equals_the_engine(tmp_path):
    """The paper's graph and sensors (its stages shortened): 10 % loss on all 92 links from tick 50, and of what
    the scheduled sensors send, 5 % of y(t) and of u(t), sensor 30's links cut at 200 -- the cluster's run is the
    engine's run to 1e-9."""
    from cluster_helpers import short_paper
    from tasknet.model.sweep import point_faults
    from tasknet.model.system import load_scenario

    path = short_paper(tmp_path, (250, 50, 50))
    sc = load_scenario(path)
    faults = point_faults(sc, {"loss": 0.1, "s_out": 0.1, "y_loss": 0.05, "u_loss": 0.05}, 50, sc.seed) + \
        [Fault(200, "cut", "sensor/30", peer=f"sensor/{j + 1}") for j in neighbours(sc.adjacency)[29]]
    assert len(LinkFaults(sc, faults).losses) == 92 and len(LinkFaults(sc, faults).own) == 5
    ref, s = _cluster_equals_engine(tmp_path, sc, path, faults)
    m = s["messages"]
    lost = sum(m[f"sensor-{i}"]["scripted_lost"] for i in range(1, 31))
    assert 0.08 < lost / (92 * (ref.ticks - 50)) < 0.12, lost   # about a tenth of what the links carried
    assert m["plant"]["held_inputs"] > 0 and m["center"]["failovers"] > 0
    assert sum(m[f"sensor-{i}"]["missing_inputs"] for i in range(1, 31)) > 0


# ------------------------------------------------------------------ kills for good (I29)

def test_a_sensor_killed_for_good_is_left_out_from_its_step_and_records_nothing_after(small):
    faults = [Fault(40, "kill", "sensor/3"), Fault(60, "heal", "sensor/3")]   # (no heal brings it back)
    lf = LinkFaults(small, faults)
    assert lf.kills == {2: 40} and lf.dead(39) == [] and lf.dead(40) == [2]
    nbrs = [tuple(int(j) for j in row) for row in neighbours(small.adjacency)]
    assert all(2 not in lf.summed(70, i, nbrs[i], 1)[0] for i in nbrs[2]) and 2 in lf.summed(39, 1, nbrs[1], 1)[0]
    vec = simulate(small, runs=2, faults=lf)
    loop = simulate_per_sensor(small, run=0, faults=lf)
    np.testing.assert_allclose(vec.xhat_first, loop.xhat_first, rtol=1e-9, atol=1e-12)
    assert np.isfinite(vec.xhat_first[40, 2]).all() and np.isnan(vec.xhat_first[41:, 2]).all()
    assert np.isfinite(np.delete(vec.xhat_first, 2, axis=1)).all()
    realised = engine_realised(vec, lf)
    assert not realised.step(40, 2).running and realised.step(39, 2).running
    rep = replay(small, realised, draw_run(small, 0))
    np.testing.assert_allclose(rep.x, vec.x[:, 0], rtol=0, atol=1e-12)
    live = [i for i in range(small.n_sensors) if i != 2]
    np.testing.assert_allclose(rep.xhat[:, live], vec.xhat_first[:, live], rtol=0, atol=1e-12)


@pytest.mark.cluster
def test_a_lockstep_cluster_with_a_scripted_kill_for_good_equals_the_engine(tmp_path, small):
    """Sensor 3 stops itself after step 39 once its neighbours are on step 40; they leave it out from there (I29);
    a lossy link as well."""
    faults = [Fault(20, "delay", "sensor/1", loss=0.3, peer="sensor/4"), Fault(40, "kill", "sensor/3")]
    _, s = _cluster_equals_engine(tmp_path, small, SMALL, faults)
    assert s["lost"] == ["sensor/3"]
    texts = [e["text"] for e in s["events"]]
    assert any("killed sensor/3 for good, as scripted" in t for t in texts)
    assert any("sensor/3 stopped at its scripted kill" in t for t in texts)
    assert s["certificate"]["realised"]["chi_violations"] == 0 and s["certificate"]["faulted"]


# ------------------------------------------------------------------ a node's own loss (I30)

def _own_losses(sc) -> dict[str, list[Fault]]:
    """Each node kind's own loss, at a tick before the first switch: s(t) of stage 1 (its iterates and its finals),
    the plant (y(t) and the tick(t) on it), the center (u(t), with the decision on it), healed later."""
    s1, s2 = (f"sensor/{int(j) + 1}" for j in sc.schedule[:2])   # (s2: the backup while s1 is s(t))
    return {"sensor": [Fault(15, "delay", s1, loss=0.4), Fault(15, "delay", s2, loss=0.5), Fault(100, "heal", s1)],
            "plant": [Fault(10, "delay", "plant", ms=2.0, loss=0.3), Fault(90, "delay", "plant", loss=0.1)],
            "center": [Fault(10, "delay", "center", loss=0.4), Fault(120, "heal", "center")]}


def test_a_node_s_own_loss_lasts_until_its_next_delay_or_heal_and_every_role_is_given_it(small):
    from tasknet.model.schedule import OwnLoss, format_own_losses, own_loss_schedule, parse_own_losses

    faults = [f for fs in _own_losses(small).values() for f in fs] + \
        [Fault(50, "heal", "sensor/2", peer="sensor/1"), Fault(30, "delay", "sensor/5", loss=0.2, peer="sensor/4")]
    rules = own_loss_schedule(faults)
    s1, s2 = (f"sensor/{int(j) + 1}" for j in small.schedule[:2])
    assert rules == [OwnLoss("center", 0.4, 10, 120), OwnLoss("plant", 0.3, 10, 90), OwnLoss(s1, 0.4, 15, 100),
                     OwnLoss(s2, 0.5, 15, None), OwnLoss("plant", 0.1, 90, None)]
    assert parse_own_losses(format_own_losses(rules)) == rules
    for bad in ("plant:0.5:10", "sensor/0:0.5:1:", "router:0.5:1:", "plant:1.5:1:", "plant:0.5:9:9"):
        with pytest.raises(ValueError, match="is not node:p:from:to"):
            parse_own_losses(bad)


@pytest.mark.parametrize("kind", ["sensor", "plant", "center"])
def test_a_node_s_own_loss_changes_what_the_engine_says_it_does(small, kind):
    """s(t)'s lost finals make its center read the backup or predict open loop; the plant's lost y(t) make sensors
    predict without it; the center's lost u(t) make the plant hold the last one -- each run its own losses."""
    lf = LinkFaults(small, _own_losses(small)[kind])
    res = simulate(small, runs=3, faults=lf)
    base = simulate(small, runs=3)
    ticks = min(res.ticks, base.ticks)
    assert np.abs(res.x[:ticks] - base.x[:ticks]).max() > 1e-6
    src, used, applied = res.own_first["src"], res.own_first["y_used"], res.own_first["u_applied"]
    s1 = int(small.schedule[0])
    if kind == "sensor":
        assert (src[16:100, 0] != s1).sum() > 10 and (src[16:100, 0] == -1).sum() > 3
        assert (src[:16, 0] == res.s[:16, 0]).all()
        assert used.all()
    elif kind == "plant":
        assert 0.2 < (~used[10:90]).mean() < 0.4 and 0.05 < (~used[90:]).mean() < 0.15 and used[:10].all()
    else:
        held = np.abs(applied - res.u[:, 0]).max(axis=1) > 0
        assert 10 < held[10:120].sum() and not held[120:].any() and used.all()
    # each run loses its own messages
    assert np.abs(res.x[:ticks, 1] - res.x[:ticks, 2]).max() > 1e-9 and \
        np.abs((res.x - base.x[:ticks])[:ticks, 1]).max() > 1e-6


@pytest.mark.cluster
@pytest.mark.parametrize("kind", ["sensor", "plant", "center"])
def test_a_lockstep_cluster_with_a_node_s_own_loss_equals_the_engine(tmp_path, small, kind):
    """The node loses the scripted messages at their steps, by their identity and its own salt (I30): x, every
    sensor's estimate, xhat_s, u and the switches are the engine's run to 1e-9."""
    ref, s = _cluster_equals_engine(tmp_path, small, SMALL, _own_losses(small)[kind])
    node = {"sensor": f"sensor-{int(small.schedule[0]) + 1}", "plant": "plant", "center": "center"}[kind]
    m = s["messages"]
    assert m[node]["impaired_lost"] > 0, m[node]
    sensors = [m[f"sensor-{i}"] for i in range(1, small.n_sensors + 1)]
    if kind == "sensor":   # s(t)'s final lost: the backup read (failovers), or both lost: open loop
        assert m["center"]["failovers"] > 0 and m["center"]["open_loop"] > 0, m["center"]
        assert (ref.own_first["src"][:, 0] == -1).sum() == m["center"]["open_loop"]
    elif kind == "plant":   # y(t) lost: predicted without it, on the last decision
        assert all(c["missing_inputs"] > 0 for c in sensors)
        assert sum(c["missing_inputs"] for c in sensors) == (~ref.own_first["y_used"]).sum()
    else:   # u(t) lost: the plant held the last one
        assert m["plant"]["held_inputs"] == m["center"]["impaired_lost"] > 0


def test_the_engine_under_every_node_s_own_loss_is_algorithm_2_under_the_realised_network_it_had(small):
    """Run 0's realised network (the y not used, the stale decisions, the center's sources, the u applied) replays
    to the engine's run, and the audit of `simulate --faults` reads it."""
    lf = LinkFaults(small, [f for fs in _own_losses(small).values() for f in fs])
    vec = simulate(small, runs=2, faults=lf)
    realised = engine_realised(vec, lf)
    assert realised.faulted
    assert any(not st.y for st in realised.steps.values()) and any(st.tick for st in realised.steps.values())
    assert any(c.source[0] == -1 for c in realised.center)
    assert any(not np.array_equal(c.u, c.u_applied) for c in realised.center)
    rep = replay(small, realised, draw_run(small, 0), u_from=list(vec.own_first["u_from"]))
    np.testing.assert_allclose(rep.x, vec.x[:, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(rep.xhat, vec.xhat_first, rtol=0, atol=1e-10)
    np.testing.assert_allclose(rep.xhat_c, vec.xhat_s[:, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(rep.u_applied, vec.own_first["u_applied"], rtol=0, atol=1e-10)


# ------------------------------------------------------------------ a kill of s(t): the center's failover (I31)

def _scheduled_kill(sc, stage: int) -> list[Fault]:
    """The sensor the schedule names for `stage`, killed for good at tick 30 (stage 0: while it is s(t))."""
    return [Fault(30, "kill", f"sensor/{int(sc.schedule[stage]) + 1}")]


def test_a_killed_s_t_is_failed_over_from_at_its_first_missing_final(small):
    """Killed at 30 while s(t), sensor 2 has finals up to tick 30; from 31 the center reads the backup (the next
    stage's sensor) for the rest of the stage.  Killed before its stage, sensor 5 is never read: the stage starts on
    the sensor the failover picks."""
    s1, s2 = (int(j) for j in small.schedule[:2])
    res = simulate(small, runs=3, faults=LinkFaults(small, _scheduled_kill(small, 0)))
    first = res.switches[0][0].t
    assert (res.s[:31] == s1).all() and (res.s[31:first + 1] == s2).all()
    assert [tuple(v) for v in res.own_first["src"][30:32]] == [(s1, 30), (s2, 31)]
    later = simulate(small, runs=3, faults=LinkFaults(small, _scheduled_kill(small, 1)))
    assert s2 not in later.s[:later.ticks] and (later.s[later.switches[0][0].t + 1:] != s1).all()
    with pytest.raises(ValueError, match="per-sensor loop"):
        simulate_per_sensor(small, faults=LinkFaults(small, _scheduled_kill(small, 0)))


def test_the_nominal_bound_with_a_scheduled_sensor_killed_before_its_stage(small, tmp_path, capsys):
    """The failover at the stage's first tick, whose backup's final did not come, opens the bound's segment at the
    next tick; the tick itself is bounded along the history up to it (an IndexError in model/tight.py before)."""
    res = simulate(small, runs=3, bound="nominal", faults=LinkFaults(small, _scheduled_kill(small, 1)))
    assert np.isfinite(res.chi[: res.ticks - 1]).all() and (res.s[res.switches[0][0].t + 2:] != small.schedule[1]).all()
    faults = tmp_path / "kill.toml"
    faults.write_text(faults_toml([Fault(33, "kill", f"sensor/{int(small.schedule[1]) + 1}")]))
    assert main(["simulate", str(SMALL), "--bound", "nominal", "--faults", str(faults), "--out", str(tmp_path / "o"),
                 "--no-figures"]) == 0
    assert "nominal bound held" in capsys.readouterr().out


@pytest.mark.cluster
@pytest.mark.parametrize(("stage", "bound"), [(0, "nominal"), (1, "nominal")])
def test_a_lockstep_cluster_with_a_scheduled_sensor_killed_equals_the_engine(tmp_path, small, stage, bound):
    """The center knows the scripted kill (the run's fault plan) and fails over at the tick of the first final the sensor does
    not have, as the engine does: x, every estimate, xhat_s, u and the switches to 1e-9 (with the nominal bound
    too, whose error map starts a new segment at the failover)."""
    ref, s = _cluster_equals_engine(tmp_path, small, SMALL, _scheduled_kill(small, stage), bound)
    assert s["lost"] == [f"sensor/{int(small.schedule[stage]) + 1}"]
    read = np.array(pq.read_table(tmp_path / "run" / "trace.parquet").column("s").to_pylist())
    assert (read != int(small.schedule[stage]) + 1).any()
    np.testing.assert_array_equal(read, ref.s[: len(read), 0] + 1)   # (1-based on the trace)


# ------------------------------------------------------------------ a kill and a restart: the rejoin (I32)

def test_a_restarted_sensor_is_down_until_its_restart_and_seeded_from_its_neighbours(small):
    """Killed at 30 and restarted at 50, sensor 3 computes no step from 30 to 48, is seeded in step 49 with the mean
    of its neighbours' round-0 iterates, and runs Algorithm 2 again from step 50; its neighbours leave it out in
    steps 30..49.  Algorithm 2 under the realised network that describes (model/replay.py) is the engine's run."""
    from tasknet.model.kinds.process import outages_of
    from tasknet.model.schedule import format_outages, parse_outages

    faults = [Fault(30, "kill", "sensor/3"), Fault(50, "restart", "sensor/3")]
    lf = LinkFaults(small, faults)
    assert lf.outages == {2: (30, 50)} == outages_of(faults) and lf.kills == {}
    assert parse_outages(format_outages(lf.outages)) == lf.outages and format_outages(lf.outages) == "3:30:50"
    assert lf.dead(29) == [] and lf.dead(30) == lf.dead(49) == [2] and lf.dead(50) == [] and lf.rejoining(49) == [2]
    res = simulate(small, runs=2, faults=lf)
    assert res.seeded_first == {(49, 2): (1, 3)}
    assert np.isnan(res.xhat_first[31:50, 2]).all() and np.isfinite(res.xhat_first[50:, 2]).all()
    assert np.isfinite(res.xhat_first[:31, 2]).all()
    realised = engine_realised(res, lf)
    assert realised.step(49, 2).seed == (1, 3) and not realised.step(40, 2).running
    rep = replay(small, realised, draw_run(small, 0))
    np.testing.assert_allclose(rep.x, res.x[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.xhat[50:], res.xhat_first[50:], rtol=0, atol=1e-12)
    for bad, said in [([Fault(9, "restart", "sensor/3")], "restart sensor/3 without a kill before it"),
                      ([Fault(5, "kill", "sensor/2"), Fault(9, "restart", "sensor/2")], "the schedule names it"),
                      (faults + [Fault(60, "kill", "sensor/3")], "one kill and restart, or pause and resume")]:
        with pytest.raises(FaultError, match=said):
            LinkFaults(small, bad)


@pytest.mark.cluster
def test_a_lockstep_cluster_with_a_scripted_kill_and_restart_equals_the_engine(tmp_path, small):
    """Sensor 3 stops itself after step 29; restarted when the center is at tick 50, it asks its neighbours for
    their round-0 iterates of step 49 and the plant for y(50), seeds from them and goes on from step 50, where its
    neighbours wait for it: the run is the engine's to 1e-9."""
    faults = [Fault(30, "kill", "sensor/3"), Fault(50, "restart", "sensor/3")]
    _, s = _cluster_equals_engine(tmp_path, small, SMALL, faults)
    texts = [e["text"] for e in s["events"]]
    assert any("rejoined (restarted, as scripted) at tick 50: estimate seeded from sensors [2, 4]" in t
               for t in texts), texts


@pytest.mark.cluster
def test_a_lockstep_cluster_with_a_scripted_pause_and_resume_equals_the_engine(tmp_path, small):
    """Paused at 30 and resumed at 50 by script, sensor 3 idles after step 29 (no SIGSTOP) and rejoins at tick 50
    exactly as a restarted one does: the engine applies the same outage (I32), and the run is its to 1e-9."""
    faults = [Fault(30, "pause", "sensor/3"), Fault(50, "resume", "sensor/3")]
    lf = LinkFaults(small, faults)
    assert lf.outages == {2: (30, 50)}
    np.testing.assert_array_equal(simulate(small, runs=1, faults=lf).xhat_first, simulate(
        small, runs=1, faults=LinkFaults(small, [Fault(30, "kill", "sensor/3"), Fault(50, "restart", "sensor/3")])
    ).xhat_first)
    _, s = _cluster_equals_engine(tmp_path, small, SMALL, faults)
    texts = [e["text"] for e in s["events"]]
    assert any("paused as scripted: stopped after step 29; rejoins at tick 50" in t for t in texts), texts
    assert any("rejoined (resumed, as scripted) at tick 50: estimate seeded from sensors [2, 4]" in t
               for t in texts), texts
    assert s["lost"] == []


# ------------------------------------------------------------------ a partition of a host (I33)

ALONE_ON_H2 = {"plant": "h1", "center": "h1", **{f"sensor/{i}": "h1" for i in (1, 2, 4, 5, 6)}, "sensor/3": "h2"}


def test_a_partitioned_host_s_sensors_are_out_until_its_reconnect(small):
    """A partition of h2 at 30 and its reconnect at 50 is an outage of its sensors (I33), as a pause and resume
    of each; without the placement, of a host with the plant, of one with a scheduled sensor it is refused."""
    part = [Fault(30, "partition", "", host="h2"), Fault(50, "reconnect", "", host="h2")]
    lf = LinkFaults(small, part, ALONE_ON_H2)
    assert lf.outages == {2: (30, 50)}
    paused = LinkFaults(small, [Fault(30, "pause", "sensor/3"), Fault(50, "resume", "sensor/3")])
    np.testing.assert_array_equal(simulate(small, runs=2, faults=lf).x, simulate(small, runs=2, faults=paused).x)
    for where, said in [(None, "the engine needs the run's hosts"),
                        ({**ALONE_ON_H2, "plant": "h2"}, "it holds plant"),
                        ({**ALONE_ON_H2, "sensor/2": "h2"}, "it holds a sensor the schedule names")]:
        with pytest.raises(FaultError, match="faults\\[0\\].action: partition h2: " + said):
            LinkFaults(small, part, where)
    with pytest.raises(FaultError, match="a partition is applied until its reconnect"):
        LinkFaults(small, part[:1], ALONE_ON_H2)


def test_a_pause_of_the_plant_or_the_center_only_costs_time_in_the_engine(small):
    """In lock-step no tick passes while the plant or the center is paused (tests/test_whole_system.py shows the
    cluster equal to the fault-free engine): the engine accepts it as nothing to apply."""
    for node in ("plant", "center"):
        lf = LinkFaults(small, [Fault(20, "pause", node, for_s=2.0), Fault(40, "pause", node), Fault(41, "resume", node)])
        assert not lf.any
