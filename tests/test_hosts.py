"""Emulated hosts and link faults (issue 12): real namespaces, real routers, real processes."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cluster_helpers import (
    INSECURE,
    ROOT,
    assert_matches_engine,
    long_small,
    pid_alive,
    run_up,
    start_up,
    stop,
    summary,
    wait_for_run_file,
    wait_for_tick,
)
from conftest import SMALL
from tasknet.bus.codec import Message
from tasknet.bus.links import InboundLinks, host_rules
from tasknet.deploy.hosts.netns import namespaces, unavailable
from tasknet.deploy.hosts.placement import HostsError, hosts_from_dict, spread
from tasknet.model.graph import balanced_parts, cut_edges
from tasknet.model.simulate import simulate
from tasknet.model.system import load_scenario

NO_NETNS = unavailable()
needs_netns = pytest.mark.skipif(NO_NETNS is not None, reason=NO_NETNS or "")


def _ours(pid: int) -> list[str]:
    return [ns for ns in namespaces() if ns.startswith(f"tasknet-{pid}-")]


def _records(out, role: str) -> dict:
    from tasknet.bus.records import read_records

    return read_records(out / "records" / role).to_pydict()


# ------------------------------------------------------------------ placement as data

def test_spread_balances_the_sensors_and_cuts_few_edges(paper):
    adj = paper.adjacency
    for k in (2, 3, 4):
        parts = balanced_parts(adj, k)
        sizes = np.bincount(parts, minlength=k)
        assert sizes.max() - sizes.min() <= 1
        # far better than a split by id (the paper's graph is a random geometric one)
        by_id = np.repeat(np.arange(k), [len(p) for p in np.array_split(np.arange(len(adj)), k)])
        assert cut_edges(adj, parts) < cut_edges(adj, by_id)
    hosts = spread(paper, 3)
    assert hosts.names == ("h1", "h2", "h3") and hosts.host_of("plant") == hosts.host_of("center") == "h1"
    assert len(hosts.links) == 3 and hosts.edges_cut(paper) <= 10
    assert sorted(hosts.where) == sorted(["plant", "center"] + [f"sensor/{i}" for i in range(1, 31)])


def test_hosts_file_names_hosts_nodes_and_links(small):
    hosts = hosts_from_dict({
        "hosts": [{"name": "a", "nodes": ["center"]}, {"name": "b", "nodes": ["plant"]}],
        "links": [{"between": ["b", "a"], "rate": "10mbit", "delay_ms": 5, "jitter_ms": 1, "loss": 0.1}]}, small)
    assert hosts.host_of("plant") == "b" and hosts.host_of("center") == "a"
    (link,) = hosts.links
    assert (link.a, link.b, link.rate, link.delay_ms, link.loss) == ("a", "b", "10mbit", 5.0, 0.1)
    rules = host_rules(hosts.as_dict(), "center")
    assert rules["plant"].ms == 5.0 and "center" not in rules
    assert all(hosts.host_of(s) != hosts.host_of("center") for s in rules if s.startswith("sensor/"))


@pytest.mark.parametrize("data, message", [
    ({"hosts": []}, "hosts: must be a non-empty array"),
    ({"hosts": [{"name": "H1"}]}, "hosts[0].name: must be 1-8 lower-case"),
    ({"hosts": [{"name": "a"}, {"name": "a"}]}, "hosts[1].name: 'a' named twice"),
    ({"hosts": [{"name": "a", "nodes": ["sensor/1"]}, {"name": "b"}]}, "sensor/2 is on no host"),
    ({"hosts": [{"name": "a", "nodes": ["sensor/9"]}]}, "hosts[0].nodes: unknown node 'sensor/9'"),
    ({"hosts": [{"name": "a", "nodes": ["plant"]}, {"name": "b", "nodes": ["plant"]}]}, "plant is placed twice"),
    ({"hosts": [{"name": "a"}, {"name": "b"}], "links": [{"between": ["a", "c"]}]}, "links[0].between"),
    ({"hosts": [{"name": "a"}, {"name": "b"}], "links": [{"between": ["a", "b"], "rate": "fast"}]},
     "links[0].rate: must be a tc rate"),
    ({"hosts": [{"name": "a"}, {"name": "b"}], "links": [{"between": ["a", "b"], "loss": 2}]}, "loss"),
    ({"hosts": [{"name": "a", "address": "nowhere"}]}, "hosts[0].address: must be an IP address"),
    ({"hosts": [{"name": "a"}], "routers": 1}, "routers: unknown table"),
])
def test_bad_hosts_files_name_the_field(small, data, message):
    with pytest.raises(HostsError, match=message.replace("[", r"\[").replace("]", r"\]")):
        hosts_from_dict(data, small, "h.toml")


def test_inbound_links_delay_in_order_lose_by_identity_and_cut():
    links = InboundLinks(seed=7, null_messages=True, salt=7)
    links.delay("sensor/1", 20, 15, 0.0)
    msgs = [Message("est", t, 1, 0, False, {}) for t in range(20)]
    assert all(links.admit(m) is None for m in msgs)
    got, deadline = [], time.monotonic() + 2
    while len(got) < 20 and time.monotonic() < deadline:
        time.sleep(links.wait_s(0.1))
        while (m := links.due()) is not None:
            got.append(m.t)
    assert got == list(range(20))   # jitter never reorders one link
    lossy = InboundLinks(seed=7, null_messages=True, salt=7)
    lossy.delay("sensor/1", 0, 0, 0.5)
    first = [lossy.admit(m).lost for m in msgs]
    again = InboundLinks(seed=7, null_messages=True, salt=7)
    again.delay("sensor/1", 0, 0, 0.5)
    assert first == [again.admit(m).lost for m in msgs] and 3 < sum(first) < 17   # the same ones lost
    links.cut("sensor/1")
    assert links.admit(msgs[0]) is None and links.is_cut("sensor/1")
    assert links.admit(Message("est", 0, 3, 0, False, {})) is not None   # other links untouched
    assert links.heal("sensor/1") == ["sensor/1"] and links.admit(msgs[0]) is not None


# ------------------------------------------------------------------ the cluster

@pytest.mark.cluster
def test_a_cut_link_leaves_both_ends_out_and_heals(tmp_path, small):
    faults = tmp_path / "cut.toml"
    faults.write_text('[[faults]]\ntick = 40\naction = "cut"\nnode = "sensor/1"\npeer = "sensor/2"\n'
                      '[[faults]]\ntick = 80\naction = "heal"\nnode = "sensor/1"\npeer = "sensor/2"\n')
    out = tmp_path / "run"
    proc = run_up(SMALL, out, "--faults", str(faults))
    assert proc.returncode == 0, proc.stderr
    degree = {i: dict(zip(*(_records(out, f"sensor-{i}")[k] for k in ("t", "degree")))) for i in range(1, 7)}
    nbrs = {i: int(small.adjacency[i - 1].sum()) for i in range(1, 7)}
    # scripted, the cut and the heal act at their steps exactly: each end leaves the other out of the sums of
    # steps 40..79 (recorded at ticks 41..80, what xhat(t) summed) and uses it again from step 80 on (I26)
    for i in (1, 2):
        cut = [t for t, d in degree[i].items() if t > 0 and d == nbrs[i] - 1]
        assert cut == list(range(41, 81)), (i, cut)
        assert all(d == nbrs[i] for t, d in degree[i].items() if t > 0 and t not in cut)
    for i in (3, 4, 5, 6):   # the rest of the graph is untouched
        assert all(d == nbrs[i] for t, d in degree[i].items() if t > 0), i
    texts = [e["text"] for e in summary(out)["events"]]
    assert any("cut the link sensor/1 - sensor/2" in t for t in texts)
    assert any("healed the link sensor/1 - sensor/2" in t for t in texts)
    # Rerun's graph view draws the links in use: without 1-2 from the cut to the heal
    edges = {t: {frozenset((e["first"], e["second"])) for e in row}
             for t, row in _network(out, "tick", "GraphEdges:edges")}
    all_edges = {frozenset((str(i + 1), str(j + 1))) for i, j in small.edges}
    assert edges[0] == all_edges
    assert [t for t, e in edges.items() if e == all_edges - {frozenset(("1", "2"))}] == [40]
    assert max(edges) == 80 and edges[80] == all_edges


def _network(out, *columns: str) -> list[tuple]:
    """(tick, value) rows of the graph view's entity in the recording."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(out / "recording.rrd").stream().filter(content="/network"):
        batch = chunk.to_record_batch()
        if all(c in batch.column_names for c in columns):
            rows += zip(*(batch.column(c).to_pylist() for c in columns))
    return sorted(rows, key=lambda r: r[0])


@pytest.mark.cluster
def test_link_faults_need_neighbours_and_hosts_need_a_host(tmp_path):
    faults = tmp_path / "f.toml"
    faults.write_text('[[faults]]\ntick = 4\naction = "cut"\nnode = "sensor/1"\npeer = "sensor/3"\n')
    proc = run_up(SMALL, tmp_path / "a", "--no-rerun", "--faults", str(faults))
    assert proc.returncode == 2 and "sensor/1 and sensor/3 are not neighbours" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    faults.write_text('[[faults]]\ntick = 4\naction = "partition"\nhost = "h2"\n')
    proc = run_up(SMALL, tmp_path / "b", "--no-rerun", "--faults", str(faults))
    assert proc.returncode == 2 and "need emulated hosts (--hosts)" in proc.stderr
    for extra, message in ((("--hosts", "2", "--topology", "graph"), "each host has its own router"),
                           (("--hosts", "99"), "--hosts: must be 1..6"),
                           (("--hosts", "nofile.toml"), "neither a number of hosts nor a file")):
        proc = run_up(SMALL, tmp_path / "c", "--no-rerun", *extra)
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr


@needs_netns
@pytest.mark.cluster
def test_hosts_reproduce_the_engine_and_leave_nothing_behind(tmp_path, small):
    out = tmp_path / "h3"
    proc = run_up(SMALL, out, "--hosts", "3", "--run", "2")
    assert proc.returncode == 0, proc.stderr
    assert "3 hosts" in proc.stdout
    assert_matches_engine(out, small, run=2)
    info = json.loads((out / "run.json").read_text())
    assert len(info["namespaces"]) == 3 and set(info["hosts"]["names"]) == {"h1", "h2", "h3"}
    assert not set(info["namespaces"]) & set(namespaces())   # every namespace, and its links, is gone
    assert not [n for n, pid in info["pids"].items() if pid_alive(pid)]
    # every host's nodes reached the one Rerun recording through their relays
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path) for c in RrdReader(out / "recording.rrd").stream()}
    assert {f"/world/sensors/{i}" for i in range(1, 7)} <= paths
    # the graph view names each sensor's host (its colour is its own error once it reports one)
    where = info["hosts"]["where"]
    _, labels = _network(out, "tick", "GraphNodes:labels")[0]
    assert [lab.removesuffix(" s(t)") for lab in labels] == [f"{i} {where[f'sensor/{i}']}" for i in range(1, 7)]


def test_before_any_error_is_known_the_graph_colours_sensors_by_host(small):
    import rerun as rr

    from tasknet.bus.telemetry_scene import error_color, graph_nodes

    hosts = ["h1", "h2", "h1", "h3", "h2", "h3"]
    nodes = graph_nodes(rr, small, current=2, hosts=hosts)
    colors = [int(c) for c in nodes.colors.as_arrow_array().to_pylist()]
    by_host = {h: {c for c, hh in zip(colors, hosts) if hh == h} for h in set(hosts)}
    assert all(len(c) == 1 for c in by_host.values()) and len(set().union(*by_host.values())) == 3
    with_errors = graph_nodes(rr, small, current=2, hosts=hosts, errors={1: 1e-4, 2: 1e2}, dead={6})
    got = [int(c) for c in with_errors.colors.as_arrow_array().to_pylist()]
    packed = lambda rgb: int.from_bytes(bytes([*rgb, 255]), "big")  # noqa: E731
    assert got[0] == packed(error_color(1e-4)) and got[1] == packed(error_color(1e2)) and got[0] != got[1]
    assert got[5] == packed((40, 40, 40))                               # dead: dark
    assert with_errors.radii.as_arrow_array().to_pylist()[1] > with_errors.radii.as_arrow_array().to_pylist()[0]


@needs_netns
@pytest.mark.cluster
def test_sigterm_and_a_crash_remove_the_namespaces(tmp_path):
    scenario = long_small(tmp_path)
    out = tmp_path / "term"
    proc = start_up(scenario, out, "--hosts", "2", "--no-rerun")
    info = wait_for_run_file(out)
    wait_for_tick(out, 50)
    assert len(_ours(info["launcher_pid"])) == 2
    code, _, stderr = stop(proc, signal.SIGTERM)
    assert code == 130 and "interrupted by SIGTERM" in stderr
    assert _ours(info["launcher_pid"]) == []
    out = tmp_path / "crash"
    proc = start_up(scenario, out, "--hosts", "2", "--no-rerun")
    info = wait_for_run_file(out)
    wait_for_tick(out, 50)
    os.kill(info["pids"]["plant"], signal.SIGKILL)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "plant" in stderr
    assert _ours(info["launcher_pid"]) == []
    # a launcher killed outright leaves its namespaces; the next report (or --hosts run) removes them
    out = tmp_path / "kill9"
    proc = start_up(scenario, out, "--hosts", "2", "--no-rerun")
    info = wait_for_run_file(out)
    wait_for_tick(out, 50)
    proc.kill()
    proc.wait(timeout=30)
    deadline = time.monotonic() + 30
    while any(pid_alive(p) for p in info["pids"].values()) and time.monotonic() < deadline:
        time.sleep(0.1)
    report = subprocess.run([sys.executable, "-m", "tasknet.deploy", "report", str(out)], capture_output=True, text=True,
                            cwd=ROOT, timeout=120)
    assert _ours(info["launcher_pid"]) == [], report.stdout + report.stderr


@needs_netns
@pytest.mark.cluster
def test_partition_of_a_host_and_its_return(tmp_path):
    from cluster_helpers import short_paper

    faults = tmp_path / "p.toml"
    faults.write_text('[[faults]]\ntick = 300\naction = "partition"\nhost = "h3"\n'
                      '[[faults]]\ntick = 500\naction = "reconnect"\nhost = "h3"\n')
    out = tmp_path / "part"
    # (the sensors of h3 are back some 1-2 s after the reconnect, Zenoh's retry and the rejoin's waits: on a
    # faster cluster that is more ticks, so the last stages leave 400 ticks to converge after it)
    proc = run_up(short_paper(tmp_path, (500, 200, 200)), out, "--hosts", "3", "--faults", str(faults), timeout=400)
    assert proc.returncode == 0, proc.stderr
    s = summary(out)
    assert s["outcome"] == "complete"
    assert s["errors"]["estimation_final"] < 0.05
    on_h3 = [n for n, h in json.loads((out / "run.json").read_text())["hosts"]["where"].items() if h == "h3"]
    texts = [(e["t"], e["node"], e["text"]) for e in s["events"]]
    assert any("partitioned h3" in t for _, _, t in texts) and any("reconnected h3" in t for _, _, t in texts)
    # the rest left h3's sensors out, and each of them rejoined after the reconnect
    gone = [t for t, node, text in texts if "gone; " in text or "is gone" in text]
    assert gone and min(gone) >= 300
    rejoined = {node for t, node, text in texts if "rejoined" in text and t >= 500}
    assert rejoined >= set(on_h3) - {"plant", "center"}, (rejoined, on_h3)
    from rerun.chunk import RrdReader

    logged = []
    for chunk in RrdReader(out / "recording.rrd").stream().filter(content="/events"):
        batch = chunk.to_record_batch()
        logged += [str(v) for col in batch.column_names if col.endswith("text") for v in batch.column(col).to_pylist()]
    assert any("partitioned h3" in t for t in logged) and any("reconnected h3" in t for t in logged)


@needs_netns
@pytest.mark.cluster
def test_the_plan_run_by_hand_in_two_namespaces_forms_a_cluster(tmp_path):
    tag = f"tasknet-{os.getpid()}-"
    ns = {"a": tag + "a", "b": tag + "b"}
    try:
        for name in ns.values():
            subprocess.run(["ip", "netns", "add", name], check=True)
            subprocess.run(["ip", "-n", name, "link", "set", "lo", "up"], check=True)
        subprocess.run(["ip", "link", "add", "eth0", "netns", ns["a"], "type", "veth", "peer", "name", "eth0",
                        "netns", ns["b"]], check=True)
        for host, addr in (("a", "10.78.0.1"), ("b", "10.78.0.2")):
            subprocess.run(["ip", "-n", ns[host], "addr", "add", f"{addr}/24", "dev", "eth0"], check=True)
            subprocess.run(["ip", "-n", ns[host], "link", "set", "eth0", "up"], check=True)
        hosts = tmp_path / "hosts.toml"
        hosts.write_text('[[hosts]]\nname = "a"\naddress = "10.78.0.1"\n[[hosts]]\nname = "b"\n'
                         'address = "10.78.0.2"\n')
        plan_dir = tmp_path / "plan"
        plan = subprocess.run([sys.executable, "-m", "tasknet.deploy", "plan", str(SMALL), "--hosts", str(hosts),
                               "--out", str(plan_dir)], capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert plan.returncode == 0, plan.stderr
        procs: dict[str, subprocess.Popen] = {}
        host = None
        for line in plan.stdout.splitlines():
            if line.startswith("# host "):
                host = line.split()[2]
            elif line.startswith("tasknet "):
                argv = shlex.split(line.removesuffix(" &"))[1:]
                name = argv[0] if argv[0] == "router" else argv[1] + (f"-{argv[-1]}" if argv[1] == "sensor" else "")
                log = open(tmp_path / f"{host}-{name}.log", "w")
                procs[f"{host}/{name}"] = subprocess.Popen(
                    ["ip", "netns", "exec", ns[host], sys.executable, "-m", "tasknet.deploy", *argv], cwd=plan_dir,
                    stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONPATH": str(ROOT)})
                if argv[0] == "router":
                    time.sleep(0.5)
        assert len(procs) == 2 + 8
        assert procs["a/center"].wait(timeout=120) == 0, (tmp_path / "a-center.log").read_text()[-2000:]
        for name, p in procs.items():
            if "router" not in name:
                assert p.wait(timeout=60) == 0, name
        report = subprocess.run([sys.executable, "-m", "tasknet.deploy", "report", str(plan_dir)], capture_output=True,
                                text=True, cwd=ROOT, timeout=120)
        assert report.returncode == 0, report.stdout + report.stderr
        assert summary(plan_dir)["outcome"] == "complete"
    finally:
        for p in locals().get("procs", {}).values():
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
        for name in ns.values():
            subprocess.run(["ip", "netns", "del", name], capture_output=True)


@needs_netns
@pytest.mark.cluster
def test_without_root_hosts_say_so_in_one_line(tmp_path):
    import shutil
    import tempfile

    out = Path(tempfile.mkdtemp(prefix="tasknet-nobody-"))   # (pytest's own folders are root's only)
    os.chmod(out, 0o777)
    try:
        env = {**os.environ, "HOME": str(out)}   # nobody's own home: matplotlib writes its cache there
        as_nobody = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-m", "tasknet.deploy"]
        proc = subprocess.run([*as_nobody, "up", str(SMALL), "--hosts", "2", "--out", str(out / "run")],
                              capture_output=True, text=True, cwd=ROOT, timeout=60, env=env)
        assert proc.returncode == 2, proc.stderr
        assert "emulated hosts need root" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
        # and an unwritable --out is one line too
        proc = subprocess.run([*as_nobody, "up", str(SMALL), "--out", str(tmp_path / "x")], capture_output=True,
                              text=True, cwd=ROOT, timeout=60, env=env)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    finally:
        shutil.rmtree(out, ignore_errors=True)


@needs_netns
@pytest.mark.cluster
def test_a_hosts_file_places_nodes_and_its_links_limit_delay_and_lose(tmp_path, small):
    hosts = tmp_path / "hosts.toml"
    hosts.write_text('[[hosts]]\nname = "a"\nnodes = ["center"]\n[[hosts]]\nname = "b"\nnodes = ["plant"]\n'
                     '[[links]]\nbetween = ["a", "b"]\nrate = "20mbit"\ndelay_ms = 2.0\njitter_ms = 1.0\n'
                     'loss = 0.05\n')
    out = tmp_path / "file"
    proc = start_up(long_small(tmp_path, 300), out, "--hosts", str(hosts), "--no-rerun")
    info = wait_for_run_file(out)
    wait_for_tick(out, 20)
    qdisc = subprocess.run(["tc", "-n", f"tasknet-{info['launcher_pid']}-a", "qdisc", "show", "dev", "to-b"],
                           capture_output=True, text=True).stdout
    assert "tbf" in qdisc and "20Mbit" in qdisc, qdisc   # a real rate limit on the link
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    where = info["hosts"]["where"]
    assert where["plant"] == "b" and where["center"] == "a"
    counters = {r: json.loads((out / "records" / r.replace("/", "-") / "counters.json").read_text())
                for r in where}
    # messages over the a-b link are lost (5 %, by identity: as null messages in lock-step), none elsewhere
    assert counters["plant"]["lost"] > 0                                  # u(t) from the center on a
    across = [r for r in where if r.startswith("sensor/") and where[r] != where["plant"]]
    assert across and sum(counters[r]["lost"] for r in across) > 0
    assert summary(out)["outcome"] == "complete"


@needs_netns
@pytest.mark.parametrize("loss", [0.2, 1.0])
@pytest.mark.cluster
def test_a_lossy_host_link_costs_messages_never_nodes(tmp_path, loss):
    # issue 34: a tick(t) lost before any came reached the far host's sensors as None and killed them
    hosts = tmp_path / "hosts.toml"
    hosts.write_text('[[hosts]]\nname = "a"\nnodes = ["plant", "center"]\n[[hosts]]\nname = "b"\n'
                     f'[[links]]\nbetween = ["a", "b"]\nloss = {loss}\n')
    out = tmp_path / "run"
    proc = run_up(SMALL, out, "--hosts", str(hosts), "--no-rerun")
    assert proc.returncode == 0, proc.stderr
    got = summary(out)
    assert got["outcome"] == "complete" and got["lost"] == [] and not got["restarted"]
    assert not [f.name for f in (out / "logs").iterdir() if "Traceback" in f.read_text()]
    where = json.loads((out / "run.json").read_text())["hosts"]["where"]
    far = [r for r, h in where.items() if h == "b"]
    assert sum(got["messages"][r.replace("/", "-")]["lost"] for r in far) > 0   # messages were lost, and counted
    # the sound bound of the run's network accounts for what the lost inputs did to the estimates
    sound = got["certificate"]["realised"]
    assert sound["chi_violations"] == 0 and sound["uncertified_ticks"] == 0 and got["certificate"]["unsafe_switches"] == 0
    assert got["errors"]["estimation_final"] < 0.05


@needs_netns
@pytest.mark.cluster
def test_a_scripted_partition_of_a_host_equals_the_engine(tmp_path, small):
    """h2 holds sensor 3 alone; partitioned at 30 and reconnected at 60 by script (I33), its sensor idles from step
    30 -- its links go down only then -- and rejoins at tick 60 from its neighbours' iterates, asked for over the
    links come back: the lock-step run is the engine's with the same placement to 1e-9."""
    from tasknet.model.engine_faults import LinkFaults
    from tasknet.model.faults import Fault, faults_toml

    hosts = tmp_path / "h.toml"
    hosts.write_text('[[hosts]]\nname = "h1"\nnodes = ["plant", "center", "sensor/1", "sensor/2", "sensor/4", '
                     '"sensor/5", "sensor/6"]\n[[hosts]]\nname = "h2"\nnodes = ["sensor/3"]\n')
    faults = [Fault(30, "partition", "", host="h2"), Fault(60, "reconnect", "", host="h2")]
    path = tmp_path / "p.toml"
    path.write_text(faults_toml(faults))
    out = tmp_path / "run"
    proc = run_up(SMALL, out, "--hosts", str(hosts), "--faults", str(path), timeout=400)
    assert proc.returncode == 0, proc.stderr
    where = json.loads((out / "run.json").read_text())["hosts"]["where"]
    assert where["sensor/3"] == "h2"
    ref = assert_matches_engine(out, small, 0, faults=LinkFaults(small, faults, where))
    assert np.isnan(ref.xhat_first[31:60, 2]).all()
    texts = [(e["node"], e["text"]) for e in summary(out)["events"]]
    assert any(n == "sensor/3" and t.startswith("rejoined (resumed, as scripted) at tick 60") for n, t in texts), texts
    assert any("partitioned h2" in t for _, t in texts) and any("reconnected h2" in t for _, t in texts)


@pytest.mark.wallclock
@needs_netns
@pytest.mark.cluster
def test_realtime_faults_after_a_partition_of_the_centers_host_apply_at_their_ticks(tmp_path):
    """The center alone on h2, partitioned at 20 and reconnected at 45, realtime: its ticks stop reaching the
    launcher, but the run's clock goes on (the plant's x(t), the wall clock), so the reconnect and a delay scripted
    after it apply at their ticks (they waited for the center's clock before: the reconnect never came)."""
    hosts = tmp_path / "hosts.toml"
    hosts.write_text('[[hosts]]\nname = "h1"\nnodes = ["plant"]\n\n[[hosts]]\nname = "h2"\nnodes = ["center"]\n')
    faults = tmp_path / "p.toml"
    faults.write_text('[[faults]]\ntick = 20\naction = "partition"\nhost = "h2"\n'
                      '[[faults]]\ntick = 45\naction = "reconnect"\nhost = "h2"\n'
                      '[[faults]]\ntick = 60\naction = "delay"\nnode = "sensor/3"\nms = 1.0\n')
    out = tmp_path / "part"
    proc = run_up(SMALL, out, "--hosts", str(hosts), "--realtime", "--period", "100", "--faults", str(faults),
                  "--no-rerun", timeout=300)
    s = summary(out)
    applied = {e["action"]: e["t"] for e in s["events"] if e.get("action")}
    assert s["faults_not_applied"] == [], (s["faults_not_applied"], proc.stderr)
    assert 20 <= applied["partition"] <= 22 and 45 <= applied["reconnect"] <= 47 and 60 <= applied["delay"] <= 62


@needs_netns
@pytest.mark.cluster
def test_a_host_partitioned_and_reconnected_at_holds_equals_the_engine(tmp_path):
    """A live partition at a hold of a host of sensors only: they idle from the hold's step, and at the reconnect's
    hold each rejoins as a fresh process, as after a scripted partition (I33, I36): the run is the engine's given
    the partition and the reconnect as a file, to 1e-9; `status` says why its sensors are not running."""
    from tasknet import Cluster, Fault
    from tasknet.model.engine_faults import LinkFaults

    scenario = long_small(tmp_path, 300)
    sc = load_scenario(scenario)
    hosts = tmp_path / "h.toml"   # (h2: two neighbours the schedule does not name; the rest stays connected)
    hosts.write_text('[[hosts]]\nname = "h1"\nnodes = ["plant", "center", "sensor/1", "sensor/2", "sensor/5", '
                     '"sensor/6"]\n[[hosts]]\nname = "h2"\nnodes = ["sensor/3", "sensor/4"]\n')
    out, host, on = tmp_path / "run", "h2", ["sensor/3", "sensor/4"]
    with Cluster(scenario, out=out, insecure=INSECURE, figures=False, hosts=hosts, hold_at=80) as net:
        net.until(tick=80)
        where = json.loads((out / "run.json").read_text())["hosts"]["where"]
        assert "its sensors idle from step 80 until it is reconnected" in net.host(host).partition()
        assert {net.status()["nodes"][n]["state"] for n in on} == {"idle (its host is partitioned)"}
        net.until(tick=150)
        assert "rejoin at tick 150, as after a scripted partition" in net.host(host).reconnect()
        result = net.wait()
    assert result.exit_code == 0 and result.outcome == "complete", result.stderr
    faults = [Fault(80, "partition", "", host=host), Fault(150, "reconnect", "", host=host)]
    ref = assert_matches_engine(out, sc, 0, faults=LinkFaults(sc, faults, where))
    assert np.nanmax(np.abs(ref.xhat_first - simulate(sc, runs=1).xhat_first[: ref.ticks])) > 1e-6   # (it acted)
