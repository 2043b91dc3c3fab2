"""`tasknet chaos` (issues 10, 33): the schedule is the seed's and draws every fault kind, and on real clusters
every invariant holds -- the certificate's included."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import ROOT, SMALL
from tasknet.deploy.hosts.netns import unavailable
from tasknet.deploy.hosts.placement import hosts_option
from tasknet.deploy.launch.freezes import GRACE_S
from tasknet.model.chaos import FREEZE_S, SETTLE, WARMUP, chaos_schedule, drawn
from tasknet.model.system import load_scenario


def _long_small(tmp_path):
    path = tmp_path / "chaos-small.toml"
    path.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [400, 200]")
                    .replace("radius = 0.5 }", "radius = 0.001 }"))
    return path


def _sensors_by_host(sc, n_hosts: int) -> dict[str, list[str]]:
    hosts = hosts_option(str(n_hosts), sc)
    return {h: [n for n in hosts.nodes_on(h) if n.startswith("sensor/")] for h in hosts.names}


def test_the_same_seed_draws_the_same_schedule_and_keeps_its_rules(tmp_path, paper):
    sc = load_scenario(_long_small(tmp_path))
    first = chaos_schedule(sc, 7, 3.0)
    assert first == chaos_schedule(sc, 7, 3.0) and first != chaos_schedule(sc, 8, 3.0)
    assert all(WARMUP <= f.tick < sc.horizon - SETTLE for f in first)
    # every role pause is timed (in lock-step no tick passes while the plant or the center is frozen), every
    # freeze well inside the grace
    assert all(f.for_s > 0 for f in first if f.action == "pause" and f.node in ("plant", "center"))
    kinds: dict[str, int] = {}
    for seed in range(30):
        for f in chaos_schedule(sc, seed, 3.0, _sensors_by_host(sc, 2)):
            assert f.action != "freeze" or 0 < f.for_s <= FREEZE_S[1] < GRACE_S
        for kind, count in drawn(chaos_schedule(sc, seed, 3.0, _sensors_by_host(sc, 2))).items():
            kinds[kind] = kinds.get(kind, 0) + count
    # every kind is drawn: sensors, links, hosts, freezes of any role, the roles' timed pauses
    assert {"kill", "pause", "restart", "delay", "cut", "link delay", "partition", "freeze", "freeze plant",
            "freeze center", "role pause", "slow"} <= set(kinds), kinds
    # a slow clock is on a sensor no other fault names, and ended by its heal, 10-60 ticks on (model/chaos.py)
    for seed in range(10):
        schedule = chaos_schedule(sc, seed, 3.0, _sensors_by_host(sc, 2))
        for f in (f for f in schedule if f.action == "slow"):
            others = [g for g in schedule if g.node == f.node and g.action not in ("slow", "heal")]
            assert not others and 1 <= f.by <= 10, (f, others)
            assert any(g.action == "heal" and g.node == f.node and 0 < g.tick - f.tick <= 60 for g in schedule)
    assert "partition" not in drawn(chaos_schedule(sc, 2, 3.0))   # (no hosts, no partition)
    # never more than a third of the sensors down at once by kills and pauses, nothing else while a host is out
    for seed in range(20):
        down: set[str] = set()
        parted = False
        for f in chaos_schedule(load_scenario(ROOT / "scenarios" / "paper.toml"), seed, 5.0,
                                _sensors_by_host(paper, 3)):
            if f.action in ("kill", "pause") and f.node.startswith("sensor/"):
                assert not parted
                down.add(f.node)
            elif f.action in ("resume", "restart"):
                down.discard(f.node)
            elif f.action == "partition":
                assert not down and not parted
                parted = True
            elif f.action == "reconnect":
                parted = False
            assert len(down) <= paper.n_sensors // 3
    assert chaos_schedule(sc, 1, 0.0) == ()


def test_realtime_chaos_freezes_the_plant_and_the_center_just_before_switches(tmp_path):
    """Given the fault-free run's switches (realtime chaos, I34), freezes of the plant or the center 1-10 ticks
    before one are drawn as well, of the usual length; without them the schedule is as before (lock-step)."""
    sc = load_scenario(_long_small(tmp_path))
    switches = (200, 404)
    near = 0
    for seed in range(1, 11):
        plain, timed = chaos_schedule(sc, seed, 2.0), chaos_schedule(sc, seed, 2.0, switches=switches)
        assert plain == chaos_schedule(sc, seed, 2.0, None, ())
        extra = [f for f in timed if f.action == "freeze" and f.node in ("plant", "center")
                 and any(1 <= w - f.tick <= 10 for w in switches)]
        assert all(0.5 <= f.for_s <= FREEZE_S[1] and WARMUP <= f.tick < sc.horizon - SETTLE for f in extra)
        near += len(extra)
    assert near >= 5


@pytest.mark.cluster
# one seed, on two hosts where the machine has network namespaces: a superset of the kinds drawn without them
# (more seeds, with and without hosts: `python bench/run.py --only chaos`)
@pytest.mark.parametrize("seed, hosts", [(2, None if unavailable() else 2)])
def test_chaos_on_the_small_scenario_keeps_every_invariant(tmp_path, seed, hosts):
    """Two faults per 100 ticks of every kind -- seed 2 draws link cuts, link delays with loss and unannounced
    freezes, on two hosts also a partition and its reconnect: the outcome is the table's, no
    process (nor namespace) is left, every live node's rows are in the records and the recording, the
    certificate held (no unsafe switch, the bound sound for the run's network never violated), and s(t)'s error
    is back within 10x of the fault-free run's."""
    argv = [sys.executable, "-m", "tasknet.deploy", "chaos", str(_long_small(tmp_path)), "--seed", str(seed),
            "--faults-per-100-ticks", "2", "--out", str(tmp_path / "run"), "--json", "--no-figures"]
    done = subprocess.run(argv + (["--hosts", str(hosts)] if hosts else []), capture_output=True, text=True,
                          cwd=ROOT, timeout=600)
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    report = json.loads(done.stdout)
    checks = {c["name"]: c for c in report["invariants"]}
    assert set(checks) == {"outcome", "processes", "records", "certificate", "recovery"} | \
        ({"namespaces"} if hosts else set()), checks
    failed = {name: c["detail"] for name, c in checks.items() if not c["ok"]}
    assert not failed and done.returncode == 0, failed
    kinds = report["drawn"]
    assert kinds.get("cut") and kinds.get("link delay") and any(k.startswith("freeze") for k in kinds), kinds
    if hosts:
        assert kinds.get("partition") and any(f["fault"].startswith("reconnect") for f in report["faults"])
    assert report["held"] == len(checks) and len(report["faults"]) >= 4
