"""The run's fault plan (model/plan.py): made once from the scripted faults, written as plan.json, read back by every
node and checked against the scenario before it joins."""

from __future__ import annotations

import json

import pytest

from conftest import SMALL
from tasknet.deploy.cli.commands import main
from tasknet.model.faults import Fault
from tasknet.model.plan import FaultPlan, FaultPlanError


def _faults() -> list[Fault]:
    return [Fault(20, "cut", "sensor/1", peer="sensor/2"), Fault(60, "heal", "sensor/1", peer="sensor/2"),
            Fault(25, "delay", "sensor/3", loss=0.4, peer="sensor/4"), Fault(30, "delay", "plant", loss=0.2),
            Fault(40, "kill", "sensor/6"), Fault(50, "pause", "sensor/3"), Fault(70, "resume", "sensor/3")]


def test_a_plan_is_every_schedule_and_reads_back_as_written(small):
    plan = FaultPlan.of(_faults(), small)
    assert not plan.empty and plan.kills == {5: 40} and plan.outages == {2: (50, 70)} and plan.paused == {2}
    assert [r.node for r in plan.own_losses] == ["plant"] and len(plan.losses) == 1
    assert (0, 1) in plan.cuts and any(edge for edge in plan.cuts if 5 in edge)   # (6's edges: killed for good)
    text = json.dumps(plan.to_json())
    assert FaultPlan.from_json(json.loads(text), small) == plan
    assert FaultPlan.of([], small).empty and FaultPlan.of([Fault(5, "freeze", "center", for_s=1.0)], small).empty
    # live (realtime, chaos): the outage is not scripted at its steps
    assert FaultPlan.of(_faults(), small, exact_outages=False).outages == {}


def test_a_sensor_reads_its_part_of_the_plan_as_data(small):
    """model/plan.SensorScript: what the sensor loop and its inbox are given, for the killed, the paused and a
    neighbour of the paused (the schedules themselves are model/schedule.py's, tested there)."""
    plan = FaultPlan.of(_faults(), small)
    nbrs = {i: [int(j) + 1 for j in small.adjacency[i - 1].nonzero()[0]] for i in range(1, 7)}
    killed = plan.sensor_script(6, nbrs[6], seed=1, run=0, restarted=False)
    assert killed.stop_at == 40 and not killed.pauses and killed.rejoin_at is None
    paused = plan.sensor_script(3, nbrs[3], seed=1, run=0, restarted=False)
    assert paused.stop_at == 50 and paused.pauses and paused.back_at_tick == 70 and paused.rejoin_at is None
    # its own outage cuts its links while it lasts (I32), and no more once it is over
    assert paused.cut_steps == {2: [(50, 70)], 4: [(50, 70)]} and paused.cut_steps_rejoined == {}
    assert not paused.computes(3, 50) and not paused.computes(3, 69) and paused.computes(3, 70)
    beside = plan.sensor_script(4, nbrs[4], seed=1, run=0, restarted=False)
    assert beside.neighbours_back_at == {3: 70} and beside.cut_steps == {3: [(50, 70)]}
    assert [rule[:3] for rule in beside.losses[3]] == [(25, None, 0.4)]   # the lossy link 3 -> 4 from tick 25
    restarted = plan.sensor_script(3, nbrs[3], seed=1, run=0, restarted=True)
    assert restarted.stop_at is None and restarted.rejoin_at == 70 and restarted.cut_steps == {}
    none = FaultPlan().sensor_script(1, nbrs[1], seed=1, run=0, restarted=False)
    assert none.stop_at is None and not (none.cut_steps or none.losses or none.neighbours_back_at)


@pytest.mark.parametrize(("edit", "says"), [
    ({"kills": "9:10"}, "kills: sensor 9 is not one of the scenario's 1..6"),
    ({"cuts": "1-3:5:"}, "cuts: 1-3 is no link of the graph"),
    ({"losses": "2>5:0.5:3:"}, "losses: 2>5 is no link of the graph"),
    ({"kills": "1:999"}, "kills: tick 999 is past the run's end"),
    ({"outages": "2:5:900"}, "outages: tick 900 is past the run's end"),
    ({"own_losses": "sensor/8:0.5:1:"}, "own_losses: sensor 8 is not one of"),
    ({"kills": "x"}, "'x' is not j:k"),
    ({"kills": 3}, "kills: must be the schedule's text"),
    ({"later": ""}, "later: not a part of a fault plan"),
    ({"v": 2}, "not a fault plan"),
])
def test_a_plan_that_is_not_this_scenarios_is_one_line(small, edit, says):
    with pytest.raises(FaultPlanError, match=None) as got:
        FaultPlan.from_json({**FaultPlan.of(_faults(), small).to_json(), **edit}, small)
    assert says in str(got.value) and "\n" not in str(got.value), str(got.value)


def test_tasknet_node_checks_its_plan_before_it_joins(tmp_path, capsys):
    bad = tmp_path / "plan.json"
    bad.write_text(json.dumps({"v": 1, "kills": "9:10"}))
    for path, says in ((bad, "--plan: " + str(bad) + ": kills: sensor 9"), (tmp_path / "none.json", "--plan: "),
                       ("/dev/zero", "not a regular file")):
        capsys.readouterr()
        assert main(["node", "sensor", str(SMALL), "--id", "1", "--plan", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and says in err, err
