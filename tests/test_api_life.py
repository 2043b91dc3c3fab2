"""The Python API's Cluster has one life and checks every argument (issue 42): started once, never over a run that
exists, nothing left running however the program leaves it, and every bad argument one line before anything starts."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cluster_helpers import INSECURE, ROOT, SMALL, long_small, pid_alive
from tasknet import Cluster, Fault
from tasknet.deploy.api import ClusterError
from tasknet.deploy.observe import ObserveError


def _processes_naming(text: str) -> list[int]:
    """Processes whose command line names `text` (a run's folder): what a run leaves running."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if text.encode() in (entry / "cmdline").read_bytes() and pid_alive(int(entry.name)):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


def _gone(text: str, within_s: float = 30.0) -> bool:
    deadline = time.monotonic() + within_s
    while _processes_naming(text):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.2)
    return True


@pytest.mark.parametrize(("kwargs", "says"), [
    ({"insecure": "false"}, "insecure: must be True or False, got 'false'"),
    ({"realtime": 1}, "realtime: must be True or False, got 1"),
    ({"out": ""}, "out: must be a path"),
    ({"out": "/proc/run"}, "out: /proc/run is a system folder"),
    ({"rerun": "sometimes"}, "rerun: must be one of none, save, viewer, web, got 'sometimes'"),
    ({"topology": "mesh"}, "topology: must be one of router, peer, graph"),
    ({"bound": ""}, "bound: must be one of theorem, nominal, tight, got ''"),
    ({"grace_s": "5"}, "grace_s: must be a finite number > 0, got '5'"),
    ({"grace_s": 1e6}, "--grace: must be in (0, 600] seconds"),
    ({"period_ms": math.nan, "realtime": True}, "period_ms: must be a finite number > 0, got nan"),
    ({"period_ms": 50}, "--period: only with --realtime"),
    ({"run": -1}, "run: must be an integer >= 0, got -1"),
    ({"run": True}, "run: must be an integer >= 0, got True"),
    ({"seed": 2.5}, "seed: must be an integer >= 0, got 2.5"),
    ({"hosts": 0}, "--hosts"),
    ({"faults": "/nonexistent/faults.toml"}, "/nonexistent/faults.toml"),
    ({"faults": [{"tick": 5, "action": "kill"}]}, "faults: must be a faults file or a sequence of tasknet.Fault"),
    ({"faults": [Fault(5, "cut", "sensor/1", peer="sensor/3")]}, "is no link"),
    ({"faults": [Fault(10**6, "kill", "sensor/1")]}, "faults: faults[0].tick: must be an integer in 0..144"),
    ({"extra": "--audit"}, "extra: must be a tuple of strings"),
])
def test_every_argument_is_checked_before_anything_starts(tmp_path, kwargs, says):
    with pytest.raises(ClusterError, match=None) as got:
        Cluster(SMALL, **{"out": tmp_path / "run", **kwargs})
    assert says in str(got.value) and "\n" not in str(got.value), str(got.value)
    assert not (tmp_path / "run").exists()


def test_a_scenario_that_is_not_one_is_refused_in_tasknet_ups_words(tmp_path):
    with pytest.raises(ClusterError, match="nothing.toml: cannot read: No such file"):
        Cluster("nothing.toml", out=tmp_path / "run")


@pytest.mark.cluster
def test_one_life_start_once_never_over_a_run_and_checked_live_actions(tmp_path):
    out = tmp_path / "run"
    net = Cluster(long_small(tmp_path, 400), out=out, insecure=INSECURE)
    with pytest.raises(ClusterError, match="not started"):
        net.until(tick=5)
    with net:
        with pytest.raises(ClusterError, match="started already"):
            net.start()
        with pytest.raises(ClusterError, match="started already"):
            with net:
                pass
        for bad in (-1, "5", math.nan, True):
            with pytest.raises(ClusterError, match="tick: must be an integer >= 0"):
                net.until(tick=bad)
        with pytest.raises(ClusterError, match=r"tick: the run's ticks are 0..484, got 1000000"):
            net.until(tick=10 ** 6)
        with pytest.raises(ClusterError, match="timeout: must be a finite number > 0"):
            net.until(tick=5, timeout=-1)
        net.until(tick=20)
        for seconds, says in ((-1, "seconds: must be a finite number > 0"), (math.inf, "seconds: must be a finite"),
                              (1000, "longer than the run's grace")):
            with pytest.raises(ClusterError, match=says):
                net.sensor(2).freeze(seconds)
        assert net.status()["nodes"]["sensor/2"]["state"] != "frozen"
        with pytest.raises(ClusterError, match="unknown node|sensor/99"):
            net.node("sensor/99").pause()
        with pytest.raises(ClusterError, match="loss: must be a probability"):
            net.sensor(1).delay(1.0, loss=2.0)
        assert net.sensor(3).kill().startswith("killed sensor/3")
        with pytest.raises(ClusterError, match="sensor/3.*not running|not running"):
            net.sensor(3).freeze(0.5)   # (a dead node: one line, from the launcher that knows its children)
        assert net.sensor(2).freeze(0.5) == 0.5   # (by the launcher, which continues it)
        result = net.wait()
    assert result.outcome == "complete", result.stderr
    assert any(e.get("action") == "freeze" and e.get("target") == "sensor/2" for e in result.summary["events"])
    with pytest.raises(ClusterError, match="started already"):
        net.start()
    assert net.wait() is result
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ClusterError, match="holds a run already"):
        Cluster(long_small(tmp_path, 400), out=out, insecure=INSECURE).start()
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before   # (nothing written)


@pytest.mark.cluster
def test_a_start_that_fails_stops_what_it_started(tmp_path):
    out = tmp_path / "run"
    net = Cluster(long_small(tmp_path, 3000), out=out, insecure=INSECURE)
    with pytest.raises(ClusterError, match="no run.json"):
        net.start(timeout=0.05)
    assert net.proc.poll() is not None and _gone(str(out))
    with pytest.raises(ClusterError, match="started already"):
        net.start()


@pytest.mark.cluster
@pytest.mark.parametrize("how", ["forgotten", "exception", "sigkill"])
def test_leaving_the_program_leaves_no_process(tmp_path, how):
    """A program that forgets a running Cluster (garbage collected, then the program ends), dies of an exception,
    or is killed outright (SIGKILL: the launcher dies with it, and its nodes with the launcher)."""
    out = tmp_path / "run"
    script = textwrap.dedent(f"""
        import gc, os, signal, sys, time
        sys.path.insert(0, {str(ROOT / 'tests')!r})
        from tasknet import Cluster
        net = Cluster({str(long_small(tmp_path, 3000))!r}, out={str(out)!r}, insecure={INSECURE})
        net.start()
        net.until(tick=10)
        print("started", flush=True)
        if {how!r} == "forgotten":
            del net
            gc.collect()
            time.sleep(1)
        elif {how!r} == "exception":
            raise RuntimeError("the user's own error")
        else:
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert "started" in proc.stdout, proc.stderr
    assert proc.returncode == (-signal.SIGKILL if how == "sigkill" else 1 if how == "exception" else 0), proc.stderr
    assert _gone(str(out)), _processes_naming(str(out))
    assert (out / "records" / "center").is_dir()


@pytest.mark.cluster
def test_observe_works_from_any_working_directory(tmp_path, monkeypatch):
    """A run started with a relative out (the README's runs/<id>) is observed from its own folder's parent, from
    elsewhere by its absolute path, and by its run id from where its runs/ is."""
    import json

    import tasknet

    here = tmp_path / "work"
    here.mkdir()
    monkeypatch.chdir(here)
    with Cluster(long_small(tmp_path, 1000), out=Path("runs") / "rel", insecure=False) as net:
        net.until(tick=10)
        net.go()   # (held there: the observers below wait for new x)
        run_id = json.loads((here / "runs" / "rel" / "run.json").read_text())["run_id"]
        for where, name in ((here, "runs/rel"), (tmp_path, str(here / "runs" / "rel")), (here, run_id)):
            monkeypatch.chdir(where)
            got = next(iter(tasknet.observe(name, kinds=("x",), timeout=20)))
            assert got.kind == "x" and got.role == "plant"
        monkeypatch.chdir(tmp_path)
        with pytest.raises(ObserveError, match="no run"):
            next(iter(tasknet.observe("no-such-run", timeout=5)))
        net.stop()
