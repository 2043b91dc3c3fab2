"""Topologies (deploy/launch/topology.py): placements as data, and the graph topology on real clusters, where
every Zenoh link is an edge of the sensor graph (or a link to the plant, the center, the launcher)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cluster_helpers import (
    ROOT,
    assert_matches_engine,
    cluster,
    long_small,
    run_up,
    short_paper,
    summary,
    wait_for_run_file,
)
from conftest import SMALL
from tasknet.deploy.launch.topology import expected_links, placements
from tasknet.model.graph import neighbours
from tasknet.model.system import load_scenario
from waiting import until


def _ports(sc) -> dict[str, int]:
    names = ["plant", "center"] + [f"sensor/{i}" for i in range(1, sc.n_sensors + 1)]
    return {name: 20000 + k for k, name in enumerate(names)}


def test_graph_placement_makes_each_edge_one_link(paper):
    ports = _ports(paper)
    place = placements("graph", paper, "tcp/127.0.0.1:19999", ports)
    ep = {f"tcp/127.0.0.1:{p}": name for name, p in ports.items()}
    links = set()
    for name, pl in place.items():
        assert pl.mode == "peer" and pl.links_only
        links |= {frozenset((name, ep.get(c, "recorder"))) for c in pl.connect}
    edges = {frozenset((f"sensor/{i + 1}", f"sensor/{int(j) + 1}"))
             for i, nb in enumerate(neighbours(paper.adjacency)) for j in nb}
    sensor_links = {lk for lk in links if all(n.startswith("sensor/") for n in lk)}
    assert sensor_links == edges and len(edges) == 46
    connects = sum(len(pl.connect) for name, pl in place.items() if name != "recorder")
    assert connects == 46 + 2 * 30 + 1    # each edge once, every sensor to plant and center, center to plant
    assert {frozenset(("recorder", n)) for n in ports} <= links
    # as data: the links each node will have, from both ends
    for name, peers in expected_links(paper).items():
        assert {other for lk in links if name in lk for other in lk if other != name} == peers


def test_a_restarted_sensor_connects_to_every_neighbour_and_other_topologies_are_simple(paper):
    ports = _ports(paper)
    again = placements("graph", paper, "tcp/127.0.0.1:19999", ports, rejoining=frozenset({"sensor/1"}))["sensor/1"]
    assert len(again.connect) == 2 + len(neighbours(paper.adjacency)[0])
    router = placements("router", paper, "tcp/127.0.0.1:19999", {})
    assert {pl.connect for pl in router.values()} == {("tcp/127.0.0.1:19999",)}
    peer = placements("peer", paper, "tcp/127.0.0.1:19999", ports)
    assert peer["recorder"].listen == ("tcp/127.0.0.1:19999",) and not peer["sensor/3"].links_only
    with pytest.raises(ValueError, match="unknown topology"):
        placements("mesh", paper, "x", ports)


# ---------------------------------------------------------------- real clusters

def _status(out) -> dict:
    done = subprocess.run([sys.executable, "-m", "tasknet.deploy", "status", str(out), "--json"], capture_output=True,
                          text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.cluster
def test_graph_topology_links_are_the_graph_as_zenoh_reports_them(tmp_path, small):
    out = tmp_path / "run"
    with cluster(long_small(tmp_path), out, topology="graph") as net:
        info = wait_for_run_file(out)
        assert info["topology"] == "graph" and "router" not in info["pids"]
        net.until(100)

        def reporting() -> dict[str, str]:   # zid -> node, from every node's health report (once a second)
            return {n["zid"]: name for name, n in net.status()["nodes"].items() if n.get("zid")}

        assert until(lambda: len(reporting()) == 2 + small.n_sensors, 10, every=0.3)
        zid, nodes = reporting(), net.status()["nodes"]
        expected = expected_links(small)
        for name, node in nodes.items():
            peers = {zid.get(z, "recorder") for z in node["peers"].split(",") if z}
            assert peers == expected[name], name
        done = net.stop()
    assert done.exit_code == 130 and "Traceback" not in done.stderr


@pytest.mark.cluster
def test_graph_topology_reproduces_the_engine(tmp_path, small):
    out = tmp_path / "small"
    done = run_up(SMALL, out, "--topology", "graph", "--no-rerun", "--run", "2")
    assert done.returncode == 0, done.stderr
    assert summary(out)["topology"] == "graph"
    assert_matches_engine(out, small, run=2)
    out = tmp_path / "paper"      # the paper's graph and sensors; the full 2100 ticks run in test_cluster.py
    scenario = short_paper(tmp_path)
    done = run_up(scenario, out, "--topology", "graph", "--no-rerun", timeout=600)
    assert done.returncode == 0, done.stderr
    assert_matches_engine(out, load_scenario(scenario), run=0)


@pytest.mark.cluster
def test_faults_on_the_graph_topology_kill_restart_pause(tmp_path, small):
    faults = tmp_path / "faults.toml"
    faults.write_text("".join(f'[[faults]]\ntick = {t}\naction = "{a}"\nnode = "{n}"\n' for t, a, n in (
        (50, "kill", "sensor/3"), (100, "restart", "sensor/3"), (150, "pause", "sensor/5"),
        (200, "resume", "sensor/5"))))
    out = tmp_path / "run"
    done = run_up(long_small(tmp_path, ticks=400), out, "--no-rerun", "--topology", "graph", "--faults", str(faults))
    assert done.returncode == 0, done.stderr
    s = summary(out)
    assert s["outcome"] == "complete" and s["topology"] == "graph" and s["restarted"] == ["sensor/3"]
    m = s["messages"]
    assert m["sensor-3"]["rejoins"] == 1 and m["sensor-5"]["rejoins"] >= 1
    for j in (int(k) + 1 for k in neighbours(small.adjacency)[2]):     # sensor 3's neighbours left it out
        assert m[f"sensor-{j}"]["left_out_dead"] > 0
    assert s["errors"]["estimation_final"] < 1e-2
