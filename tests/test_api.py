"""The Python API (deploy/api.py): a cluster as an object, its parts' faults as methods, its run as data."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from cluster_helpers import INSECURE, assert_matches_engine, long_small, pid_alive
from tasknet import Cluster, Fault
from tasknet.deploy.api import ClusterError
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.simulate import simulate
from tasknet.model.system import load_scenario

pytestmark = pytest.mark.cluster


def test_faults_at_holds_land_exactly_and_the_run_equals_the_engine_given_them_as_a_file(tmp_path):
    """until() holds the run at each tick; what is applied there acts from that step on: sensor 3 paused and then
    resumed (a fresh process rejoining as a scripted resume does), sensor 4 killed and restarted, a link cut and
    healed -- and the run is the engine's with the same faults, tick by tick."""
    scenario = long_small(tmp_path, 400)
    sc = load_scenario(scenario)
    with Cluster(scenario, out=tmp_path / "run", insecure=INSECURE, figures=False, hold_at=100) as net:
        assert net.until(tick=100) == 100
        status = net.status()
        assert status["hold"]["held_at"] == 100 and status["tick"] == 99   # (the center has done tick 99, no more)
        assert net.sensor(3).pause().startswith("paused sensor/3")
        assert net.apply(Fault(100, "cut", "sensor/1", peer="sensor/2")).startswith("cut the link sensor/1 - sensor/2")
        assert net.status()["nodes"]["sensor/3"]["state"] == "paused"
        with pytest.raises(ClusterError, match="a hold moves it on to a later tick, got 50"):
            net.until(tick=50)
        with pytest.raises(ClusterError, match=r"fault: tick 50 has passed \(the run is held at tick 100\)"):
            net.apply(Fault(50, "kill", "sensor/5"))
        net.until(tick=120)
        assert net.sensor(4).kill().startswith("killed sensor/4")
        net.until(tick=250)
        assert "rejoins at tick 250, as a scripted resume does" in net.sensor(3).resume()
        assert net.link(1, 2).heal().startswith("healed the link")
        net.until(tick=300)
        assert "it rejoins at tick 300" in net.sensor(4).restart()
        result = net.wait()
    assert result.exit_code == 0 and result.outcome == "complete", result.stderr
    assert result.trace.num_rows == result.summary["ticks"] and result.summary["certificate"]["unsafe_switches"] == 0
    applied = [(e["t"], e["action"], e["target"]) for e in result.summary["events"] if e.get("action")]
    assert applied == [(100, "pause", "sensor/3"), (100, "cut", "sensor/1"), (120, "kill", "sensor/4"),
                       (250, "resume", "sensor/3"), (250, "heal", "sensor/1"), (300, "restart", "sensor/4")]
    faults = [Fault(100, "pause", "sensor/3"), Fault(100, "cut", "sensor/1", peer="sensor/2"),
              Fault(120, "kill", "sensor/4"), Fault(250, "resume", "sensor/3"),
              Fault(250, "heal", "sensor/1", peer="sensor/2"), Fault(300, "restart", "sensor/4")]
    ref = assert_matches_engine(tmp_path / "run", sc, 0, faults=LinkFaults(sc, faults))
    assert np.nanmax(np.abs(ref.xhat_first - simulate(sc, runs=1).xhat_first[: ref.ticks])) > 1e-6   # they acted


def test_two_neighbours_back_at_one_hold_wait_for_each_other_from_there(tmp_path):
    """Sensors 3 and 4 (neighbours) down at one hold, one paused and one killed, and back at the next: each fresh
    process takes no seed from the other (neither computed the step before) and waits for it from the hold's step,
    though the second is started after the first (it is told at its start; the first is told again until it
    listens).  Before, the second waited for the first's seed that never came and the run stalled."""
    scenario = long_small(tmp_path, 300)
    sc = load_scenario(scenario)
    with Cluster(scenario, out=tmp_path / "run", insecure=INSECURE, figures=False, hold_at=80) as net:
        net.until(tick=80)
        net.sensor(3).pause()
        net.sensor(4).kill()
        net.until(tick=150)
        net.sensor(4).restart()
        assert "rejoins at tick 150" in net.sensor(3).resume()
        result = net.wait()
    assert result.exit_code == 0 and result.outcome == "complete", result.stderr
    faults = [Fault(80, "pause", "sensor/3"), Fault(80, "kill", "sensor/4"), Fault(150, "restart", "sensor/4"),
              Fault(150, "resume", "sensor/3")]
    assert_matches_engine(tmp_path / "run", sc, 0, faults=LinkFaults(sc, faults))
    seeds = {e["node"]: e["text"].split("seeded from ")[1] for e in result.summary["events"] if "seeded" in e["text"]}
    assert seeds == {"sensor/3": "sensors [2]", "sensor/4": "sensors [1, 5]"}, seeds   # (not each other)


def test_leaving_the_block_stops_the_run_and_keeps_its_records(tmp_path):
    with pytest.raises(RuntimeError, match="the user's own error"):
        with Cluster(long_small(tmp_path, 3000), out=tmp_path / "run", insecure=INSECURE) as net:
            net.until(tick=50)
            pids = net.pids()
            raise RuntimeError("the user's own error")
    assert net.result is not None and net.result.outcome == "interrupted" and net.result.exit_code == 130
    assert not [name for name, pid in pids.items() if pid_alive(pid)]
    assert net.result.trace.num_rows >= 50


def test_a_cluster_that_cannot_start_says_why(tmp_path):
    """As `tasknet up` would, before anything is started (deploy/api.py checks with its words)."""
    with pytest.raises(ClusterError, match="nothing.toml: cannot read"):
        Cluster(tmp_path / "nothing.toml", out=tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_an_observer_reads_a_secured_run_live_and_can_change_nothing(tmp_path):
    """tasknet.observe (deploy/observe.py): the run's x, u, status, switches and tokens, decoded, while it runs;
    with the observer's credentials a put on a node's control key or the plant's input reaches no one."""
    import zenoh

    import tasknet
    from tasknet.bus import codec
    from tasknet.bus.access import OBSERVER
    from tasknet.bus.keys import Keys
    from tasknet.bus.security import Credentials
    from tasknet.bus.session import zenoh_config

    with Cluster(long_small(tmp_path, 500), out=tmp_path / "run", insecure=False) as net:
        net.until(tick=20)
        net.go()   # (held there: what is observed below comes as it goes on)
        info = json.loads((net.out / "run.json").read_text())
        keys = Keys(info["run_id"])
        creds = Credentials.for_node(net.out / "credentials", OBSERVER, "client", [info["endpoint"]], login=True)
        with zenoh.open(zenoh_config("client", connect=[info["endpoint"]], credentials=creds)) as rogue:
            for _ in range(3):   # (denied at the router: nothing raises here, nothing arrives there)
                rogue.put(keys.ctl("sensor/1"), codec.ctl_msg("delay", 500.0, 0.0, 0.9))
                rogue.put(keys.ctl("plant"), codec.ctl_msg("delay", 500.0, 0.0, 0.9))
                time.sleep(0.1)
        seen: dict[str, list] = {}
        for obs in tasknet.observe(net.out, kinds=("x", "u", "status", "switch", "left")):
            seen.setdefault(obs.kind, []).append(obs)
            if obs.kind == "status" and len(seen["status"]) == 30:
                net.sensor(2).kill()
            if "left" in seen or len(seen.get("status", [])) > 400:
                break
        result = net.wait()
    assert result.outcome == "complete", result.stderr
    statuses = [o.t for o in seen["status"]]
    assert statuses == list(range(statuses[0], statuses[0] + len(statuses))) and statuses[0] >= 20
    assert {o.role for o in seen["x"]} == {"plant"} and len(seen["x"][0].body["x"]) == 3
    assert all(o.role == "center" and len(o.body["u"]) == 1 for o in seen["u"])
    assert [o.role for o in seen["left"]] == ["sensor/2"]
    # the rogue puts came to nothing: no node was delayed, every event is the kill's
    assert not [e for e in result.summary["events"] if "delayed" in e["text"]]
