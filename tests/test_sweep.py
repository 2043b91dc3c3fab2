"""`tasknet sweep` (model/sweep.py, deploy/results/sweep.py): the grid's faults for each parameter, the numbers of each
point, a cluster point checked against the engine, the files and the figure, and bad input in one line."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import SMALL
from tasknet.deploy.cli.commands import main
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.graph import neighbours
from tasknet.model.schedule import loss_schedule
from tasknet.model.simulate import simulate
from tasknet.model.sweep import (
    SweepError,
    default_at,
    grid,
    parse_vary,
    point_faults,
    point_summary,
    run_metrics,
    scheduled_at,
    stage_start,
)


def test_each_parameter_is_the_faults_it_names(small):
    nbrs = neighbours(small.adjacency)
    degree = sum(len(row) for row in nbrs)
    lossy = point_faults(small, {"loss": 0.2}, 0, 1)
    assert len(lossy) == degree and {(f.action, f.loss, f.tick) for f in lossy} == {("delay", 0.2, 0)}
    assert len(loss_schedule(lossy)) == degree   # every link, both ways
    scheduled = {int(s) for s in small.schedule}
    s_lossy = point_faults(small, {"s_loss": 0.5}, 0, 1)
    assert all(int(f.node[7:]) - 1 in scheduled or int(f.peer[7:]) - 1 in scheduled for f in s_lossy)
    assert len(s_lossy) == sum(2 * len(nbrs[s]) for s in scheduled) - 2 * sum(
        1 for a, b in small.edges if a in scheduled and b in scheduled)
    three, four = point_faults(small, {"cuts": 3}, 40, 1), point_faults(small, {"cuts": 4}, 40, 1)
    assert len(three) == 3 and three == four[:3] and all(f.action == "cut" and f.tick == 40 for f in four)
    at = stage_start(small, small.n_stages - 1)
    down = point_faults(small, {"s_down": 30}, at, 1)
    s = scheduled_at(small, at)
    assert s == int(small.schedule[-1]) and [f.action for f in down] == ["cut"] * len(nbrs[s]) + ["heal"]
    assert down[-1].tick == at + 30 and down[-1].node == f"sensor/{s + 1}"
    one, two = point_faults(small, {"kills": 1}, at, 1), point_faults(small, {"kills": 2}, at, 1)
    assert one == two[:1] and all(f.action == "kill" and int(f.node[7:]) - 1 not in scheduled for f in two)
    LinkFaults(small, two)   # (the engine takes them: no scheduled sensor, the graph in one piece)
    with pytest.raises(SweepError, match="only 2 sensors can be killed without splitting the graph"):
        point_faults(small, {"kills": 4}, at, 1)
    assert point_faults(small, {"loss": 0.0, "cuts": 0, "s_down": 0, "kills": 0}, 0, 1) == []
    assert default_at(small, ["loss"]) == 0 and default_at(small, ["loss", "s_down"]) == at


def test_the_vary_and_the_grid_are_checked(small):
    assert parse_vary("loss=0,0.5", small) == ("loss", [0.0, 0.5])
    assert grid([("loss", [0.0, 0.5]), ("cuts", [1, 2])]) == [
        {"loss": 0.0, "cuts": 1}, {"loss": 0.0, "cuts": 2}, {"loss": 0.5, "cuts": 1}, {"loss": 0.5, "cuts": 2}]
    for text, said in [("speed=1", "NAME one of"), ("loss", "NAME=V1"), ("loss=1.5", "probability"),
                       ("cuts=x", "not an integer"), ("cuts=99", "the graph has"), ("loss=0.1,0.1", "twice"),
                       ("s_down=-3", ">= 0")]:
        with pytest.raises(SweepError, match=said):
            parse_vary(text, small)
    with pytest.raises(SweepError, match="varied twice"):
        grid([("loss", [0.1]), ("loss", [0.2])])


def test_a_point_s_numbers_are_its_runs(small):
    faults = point_faults(small, {"loss": 0.5}, 0, 1)
    res = simulate(small, runs=8, faults=LinkFaults(small, faults))
    m = run_metrics(res, 30)
    est = res.estimation_error
    assert np.allclose(m["est_final"], est[-1]) and np.allclose(m["est_peak"], np.nanmax(est[30:], axis=0))
    assert m["switch_1_t"].tolist() == [float(r[0].t) for r in res.switches]
    p = point_summary(small, m)
    assert p["runs"] == 8 and p["est_final"]["p5"] <= p["est_final"]["median"] <= p["est_final"]["p95"]
    assert p["switches"][0]["event"] + p["switches"][0]["timeout"] + p["switches"][0]["none"] == 8


@pytest.mark.cluster
def test_a_sweep_of_two_losses_with_a_cluster_point_agrees_and_writes_its_files(tmp_path, capsys):
    out = tmp_path / "sweep"
    code = main(["sweep", str(SMALL), "--vary", "loss=0,0.3", "--runs", "10", "--cluster", "1", "--sound", "1",
                 "--insecure", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    sweep = json.loads((out / "sweep.json").read_text())
    assert [p["params"] for p in sweep["points"]] == [{"loss": 0.0}, {"loss": 0.3}]
    assert sweep["cluster_points"] == [1] and sweep["agrees"]
    checked = sweep["points"][1]["cluster"]
    assert checked["outcome"] == "complete" and checked["switches_equal"] and max(checked["largest"].values()) < 1e-9
    assert sweep["points"][0]["cluster"] is None and sweep["points"][1]["faults"] > 0
    assert sweep["points"][1]["sound"] == {"runs": 1, "runs_false": 0, "event_switches": 1, "certified": 1}
    assert pq.read_table(out / "sweep.parquet").num_rows == 2
    assert pq.read_table(out / "sweep-runs.parquet").num_rows == 20
    assert (out / "sweep.png").stat().st_size > 10_000
    assert "equals the engine" in printed and (out / "points" / "1" / "faults.toml").is_file()


@pytest.mark.parametrize("argv, said", [
    (["--vary", "loss=2"], "--vary loss: a loss is a probability"),
    (["--vary", "loss=0.1", "--at", "9999"], "--at: must be a tick"),
    (["--vary", "loss=0.1", "--cluster", "3"], "--cluster: must be in 0..1"),
    (["--vary", "loss=0.1", "--runs", "0"], "--runs: must be in"),
    (["--vary", "loss=0.1", "--sound", "5", "--runs", "2"], "--sound: must be in 0..2"),
    (["--vary", "loss=0.1", "--bound", "tight"], "invalid choice"),
    (["--vary", "kills=4"], "--vary kills: only 2 sensors can be killed"),
    (["--vary", "kills=5"], "--vary kills: 4 sensors are not scheduled, got 5"),
])
def test_bad_sweeps_are_one_line(tmp_path, capsys, argv, said):
    assert main(["sweep", str(SMALL), *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert said in err and err.count("\n") == 1, err


def test_a_sweep_refuses_a_fault_the_engine_does_not_apply(tmp_path, capsys):
    bad = tmp_path / "restart.toml"
    bad.write_text('[[faults]]\ntick = 20\naction = "restart"\nnode = "sensor/1"\n')
    assert main(["sweep", str(SMALL), "--vary", "loss=0.1", "--faults", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "restart sensor/1 without a kill before it is not applied by the engine yet" in err and \
        err.count("\n") == 1


def test_the_newer_parameters_are_the_faults_they_say(small):
    """s_out, y_loss, u_loss (a node's own loss, I30), s_kill (the center's failover, I31) and down (a pause and its
    resume, I32): each point's faults, which the engine applies."""
    from tasknet.model.engine_faults import LinkFaults
    from tasknet.model.faults import Fault
    from tasknet.model.sweep import SweepError, killable, parse_vary, point_faults, scheduled_at

    at = 60
    s_at, spare = scheduled_at(small, at), killable(small, small.seed, 1)[0]
    got = point_faults(small, {"s_out": 0.2, "y_loss": 0.1, "u_loss": 0.3, "s_kill": 1, "down": 20}, at, small.seed)
    assert got == [*(Fault(at, "delay", f"sensor/{int(s) + 1}", loss=0.2) for s in sorted(set(small.schedule))),
                   Fault(at, "delay", "plant", loss=0.1), Fault(at, "delay", "center", loss=0.3),
                   Fault(at, "kill", f"sensor/{s_at + 1}"), Fault(at, "pause", f"sensor/{spare + 1}"),
                   Fault(at + 20, "resume", f"sensor/{spare + 1}")]
    lf = LinkFaults(small, got[:-2])
    assert len(lf.own) == 4 and lf.kills == {s_at: at}
    assert LinkFaults(small, got[-2:]).outages == {spare: (at, at + 20)}   # (with s(t) killed too: the graph splits)
    assert point_faults(small, {"down": 500}, at, small.seed) == [Fault(at, "kill", f"sensor/{spare + 1}")]
    assert parse_vary("s_kill=0,1", small) == ("s_kill", [0, 1])
    with pytest.raises(SweepError, match="--vary s_kill: 0 or 1, got 2"):
        parse_vary("s_kill=0,2", small)
    with pytest.raises(SweepError, match="--vary down: the run is at most"):
        parse_vary("down=10000", small)


def test_s_slow_is_a_slow_clock_of_every_scheduled_sensor_and_late_enough_makes_an_event_switch_unsafe(small):
    """s_slow k (I35): a `slow` fault of every sensor the schedule names from `at`.  On the small scenario 20 ticks
    behind make the nominal bound false and its switch by event unsafe in every run (2026-12-25: 5 of 5; 0 ticks:
    0 of 5), which the sweep's numbers say."""
    from tasknet.model.engine_faults import LinkFaults
    from tasknet.model.faults import Fault
    from tasknet.model.simulate import simulate
    from tasknet.model.sweep import SweepError, parse_vary, point_faults, run_metrics

    got = point_faults(small, {"s_slow": 20}, 0, small.seed)
    assert got == [Fault(0, "slow", f"sensor/{s + 1}", by=20) for s in sorted({int(j) for j in small.schedule})]
    assert point_faults(small, {"s_slow": 0}, 0, small.seed) == []
    with pytest.raises(SweepError, match="--vary s_slow: at most 10000 ticks"):
        parse_vary("s_slow=20000", small)
    for k, unsafe in ((0, 0), (20, 3)):
        res = simulate(small, runs=3, faults=LinkFaults(small, point_faults(small, {"s_slow": k}, 0, small.seed)),
                       bound="nominal")
        assert int((run_metrics(res, 30)["unsafe_switches"] > 0).sum()) == unsafe, k
