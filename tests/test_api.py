"""The Python API (deploy/api.py): a cluster as an object, its parts' faults as methods, its run as data."""

from __future__ import annotations

import pytest

from cluster_helpers import INSECURE, long_small, pid_alive
from tasknet import Cluster
from tasknet.deploy.api import ClusterError

pytestmark = pytest.mark.cluster


def test_a_cluster_object_runs_breaks_and_reads_a_run(tmp_path):
    with Cluster(long_small(tmp_path, 400), out=tmp_path / "run", insecure=INSECURE) as net:
        assert net.until(tick=100) >= 100
        assert net.sensor(3).pause().startswith("paused sensor/3")
        assert net.link(1, 2).cut().startswith("cut the link sensor/1 - sensor/2")
        assert net.status()["nodes"]["sensor/3"]["state"] == "paused"
        net.until(tick=250)
        assert net.sensor(3).resume().startswith("resumed sensor/3")
        assert net.link(1, 2).heal().startswith("healed the link")
        result = net.wait()
    assert result.exit_code == 0 and result.outcome == "complete", result.stderr
    assert result.trace.num_rows == result.summary["ticks"] and result.summary["certificate"]["unsafe_switches"] == 0
    applied = [(e["action"], e["target"]) for e in result.summary["events"] if e.get("action")]
    assert applied == [("pause", "sensor/3"), ("cut", "sensor/1"), ("resume", "sensor/3"), ("heal", "sensor/1")]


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
    with pytest.raises(ClusterError, match="tasknet up exited with 2: tasknet: error: .*nothing.toml: cannot read"):
        Cluster(tmp_path / "nothing.toml", out=tmp_path / "run").start()
