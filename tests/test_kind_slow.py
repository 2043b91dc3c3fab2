"""The `slow` fault kind (model/kinds/slow.py, I35): a sensor whose clock runs `by` ticks slow -- its entry, its
part of the fault plan, its two forms (one sensor, every sensor and run) equal, the engine's run under it replayed
by Algorithm 2 to rounding with the sound bound holding, and a lock-step cluster equal to the engine."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cluster_helpers import assert_matches_engine, cluster, summary
from conftest import SMALL
from tasknet.deploy.results.certify import certify, engine_realised
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.faults import Fault, FaultError, faults_toml, parse_faults
from tasknet.model.kinds import KINDS
from tasknet.model.kinds.slow import SlowRule
from tasknet.model.noise import draw_run
from tasknet.model.plan import FaultPlan, FaultPlanError
from tasknet.model.replay import replay
from tasknet.model.simulate import simulate
from tasknet.model.system import load_scenario

SLOW = KINDS["slow"]
FAULTS = [Fault(3, "slow", "sensor/6", by=8), Fault(20, "slow", "sensor/1", by=3), Fault(50, "heal", "sensor/6")]


def test_an_entry_is_checked_written_back_and_told():
    entries = [{"tick": 3, "action": "slow", "node": "sensor/6", "by": 8}, {"tick": 50, "action": "heal",
                                                                          "node": "sensor/6"}]
    faults = parse_faults(entries, 6, 100)
    assert faults[0] == Fault(3, "slow", "sensor/6", by=8)
    assert parse_faults(tomllib.loads(faults_toml(faults))["faults"], 6, 100) == faults
    assert faults[0].describe() == "slow sensor/6 by 8 ticks"
    bad = {"node = plant": ({"node": "plant"}, "faults[0].node: slow is for sensors only"),
           "no by": ({"by": None}, "faults[0].by: missing field (slow needs by"),
           "by 0": ({"by": 0}, "faults[0].by: must be an integer number of ticks in 1..10000, got 0"),
           "by 1.5": ({"by": 1.5}, "faults[0].by: must be an integer"),
           "ms": ({"ms": 3}, 'faults[0].ms: only for action = "delay"'),
           "sensor 9": ({"node": "sensor/9"}, "faults[0].node: unknown node 'sensor/9'")}
    for name, (change, says) in bad.items():
        entry = {"tick": 1, "action": "slow", "node": "sensor/2", "by": 2, **change}
        entry = {k: v for k, v in entry.items() if v is not None}
        with pytest.raises(FaultError) as err:
            parse_faults([entry], 6, 100)
        assert str(err.value).startswith(says), (name, str(err.value))
    with pytest.raises(FaultError, match=r'faults\[0\].by: only for action = "slow"'):
        parse_faults([{"tick": 1, "action": "kill", "node": "sensor/2", "by": 2}], 6, 100)


def test_its_schedule_runs_from_its_tick_to_a_heal_or_the_next_slow_of_the_node():
    faults = [Fault(3, "slow", "sensor/6", by=8), Fault(10, "slow", "sensor/6", by=2), Fault(30, "heal", "sensor/6"),
              Fault(20, "slow", "sensor/1", by=3), Fault(25, "heal", "sensor/1", peer="sensor/2")]
    rules = SLOW.schedule(faults)
    assert rules == (SlowRule(0, 3, 20, None), SlowRule(5, 8, 3, 10), SlowRule(5, 2, 10, 30))
    assert SLOW.parse(SLOW.text(rules)) == rules and SLOW.text(rules) == "1:3:20:,6:8:3:10,6:2:10:30"
    for text in ("0:3:2:", "1:0:2:", "1:3:5:5", "1:3", "a:3:2:"):
        with pytest.raises(ValueError, match="slow_clocks"):
            SLOW.parse(text)


def test_the_plan_carries_it_to_the_sensor_that_steps_on_it(small):
    plan = FaultPlan.of(FAULTS, small)
    assert plan.to_json()["slow_clocks"] == "1:3:20:,6:8:3:50"
    assert FaultPlan.from_json(plan.to_json(), small) == plan
    script = plan.sensor_script(6, [5], small.seed, 0, restarted=False)
    assert [script.steps_on(5, t, 1, 40) for t in (2, 3, 49, 50)] == [(1, 40), (1, 48), (1, 48), (1, 40)]
    assert plan.sensor_script(2, [1, 3], small.seed, 0, restarted=False).steps_on(1, 30, 1, 40) == (1, 40)
    with pytest.raises(FaultPlanError, match="slow_clocks: sensor 9 is not one of the scenario's 1..6"):
        FaultPlan.from_json({**plan.to_json(), "slow_clocks": "9:2:3:"}, small)


@settings(max_examples=60, deadline=None)
@given(rules=st.lists(st.tuples(st.integers(0, 5), st.integers(1, 20), st.integers(0, 50), st.integers(1, 30)),
                      max_size=4), t=st.integers(0, 90))
def test_the_engines_form_is_the_sensors_run_by_run(rules, t):
    """decisions() (every run and sensor at once) is decision() sensor by sensor (one rule per sensor at a time, as
    a schedule has them)."""
    seen: set[int] = set()
    part = tuple(SlowRule(i, by, start, start + length) for i, by, start, length in rules
                 if not (i in seen or seen.add(i)))
    t_eta = np.arange(12).reshape(2, 6) * 7
    got = SLOW.decisions(part, t, t_eta)
    want = [[SLOW.decision(part, i, t, 1, int(t_eta[r, i]))[1] for i in range(6)] for r in range(2)]
    np.testing.assert_array_equal(got, want)


def test_the_engine_applies_it_replay_reproduces_it_and_the_sound_bound_holds(small):
    """Sensor 6 (s(t) of stage 2) 8 ticks slow from 3 to 50 and sensor 1 3 ticks slow from 20: the estimates move,
    Algorithm 2 replayed under the realised network (the stale ticks) is the engine's run to rounding, the theorem's
    bound is violated while the bound sound for that network holds on every tick."""
    lf = LinkFaults(small, FAULTS)
    res = simulate(small, runs=1, faults=lf)
    assert np.nanmax(np.abs(res.xhat_first - simulate(small, runs=1).xhat_first[: res.ticks])) > 0.1
    realised = engine_realised(res, lf)
    stale = {(k, i) for (k, i), step in realised.steps.items() if step.tick is not None}
    assert {i for _, i in stale} == {0, 5} and len(stale) == (50 - 3) + (res.ticks - 20)
    rep = replay(small, realised, draw_run(small, 0), list(map(int, res.own_first["u_from"])))
    np.testing.assert_allclose(rep.x, res.x[:, 0], rtol=0, atol=1e-12)
    known = ~np.isnan(res.xhat_first)
    np.testing.assert_allclose(rep.xhat[known], res.xhat_first[known], rtol=0, atol=1e-12)
    cert, _ = certify(res, realised=realised)
    assert cert["chi_violations"] > 0 and cert["realised"]["chi_violations"] == 0
    assert cert["realised"]["phi_violations"] == 0


def test_a_live_request_is_read_as_a_file_entry_and_amends_the_plan():
    """A live `slow` is checked as a faults file's entry (its error names the field), and the plan made anew with
    it and a live heal is the plan of the same faults in a file: what each sensor is told (I36)."""
    from tasknet.model.faults import live_fault

    assert live_fault({"action": "slow", "node": "sensor/1", "by": 3}, 20, 6, 100) == FAULTS[1]
    with pytest.raises(FaultError, match=r"^by: must be an integer number of ticks in 1\.\.10000, got 0$"):
        live_fault({"action": "slow", "node": "sensor/1", "by": 0}, 20, 6, 100)
    with pytest.raises(FaultError, match=r"^node: slow is for sensors only"):
        live_fault({"action": "slow", "node": "center", "by": 2}, 20, 6, 100)
    sc = load_scenario(SMALL)
    scripted = FaultPlan.of(FAULTS[:1], sc)
    assert scripted.parts["slow_clocks"] == (SlowRule(5, 8, 3, None),)
    live = scripted.amended([*FAULTS[:1], live_fault({"action": "slow", "node": "sensor/1", "by": 3}, 20, 6, 100),
                             live_fault({"action": "heal", "node": "sensor/6"}, 50, 6, 100)])
    assert live == FaultPlan.of(FAULTS, sc)
    script = scripted.sensor_script(6, [5], 0, 0, False)
    assert script.steps_on(5, 60, 1, 10) == (1, 18)
    assert script.amended("slow_clocks", live.parts["slow_clocks"]).steps_on(5, 60, 1, 10) == (1, 10)


@pytest.mark.cluster
def test_a_lockstep_cluster_with_slow_clocks_equals_the_engine(tmp_path, small):
    """One slow clock scripted (each sensor reads its rules from plan.json), one slow clock and the heal of the
    scripted one live at holds (the launcher tells the sensor its part's new rules): the run is the engine's given
    all three as a file, to 1e-9."""
    out = tmp_path / "run"
    with cluster(SMALL, out, faults=FAULTS[:1]) as net:
        for fault in FAULTS[1:]:
            net.until(tick=fault.tick)
            assert "the run's fault plan amended: sensor/" in net.apply(fault)
        done = net.wait(600)
    assert done.exit_code == 0 and done.outcome == "complete", done.stderr
    ref = assert_matches_engine(out, small, 0, faults=LinkFaults(small, FAULTS))
    assert np.nanmax(np.abs(ref.xhat_first - simulate(small, runs=1).xhat_first[: ref.ticks])) > 0.1
    texts = [e["text"] for e in summary(out)["events"] if e["node"] == "launcher"]
    assert any(t.startswith("slow sensor/6 by 8 ticks, as scripted: from step 3") for t in texts), texts
    assert any(t.startswith("slow sensor/1 by 3 ticks from step 20 (the run's fault plan amended: sensor/1 told)")
               for t in texts), texts


@pytest.mark.cluster
def test_with_the_sound_bound_the_center_switches_on_a_bound_that_holds(tmp_path):
    """--bound tight: the sensors report their stale ticks, the center's bound is sound for them (it held on every
    tick, 2026-12-25: worst ratio 0.999) and its switch by event lands inside the ball."""
    out = tmp_path / "tight"
    done = cluster(SMALL, out, "--bound", "tight", faults=FAULTS).start().wait(600)
    assert done.exit_code == 0 and done.outcome == "complete", done.stderr
    cert = summary(out)["certificate"]
    assert cert["chi_violations"] == 0 and cert["phi_violations"] == 0 and cert["unsafe_switches"] == 0
    assert cert["realised"]["chi_violations"] == 0 and cert["faulted"]
    assert [w["inside"] for w in cert["switches"] if w["cause"] == "event"] == [True]
