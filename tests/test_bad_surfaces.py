"""Bad input on the surfaces added since the scenario files (issue 34): hosts and faults files, output folders,
run folders, plan, node and router.  Each is one line and a non-zero exit, never a traceback, never a hang."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cluster_helpers import ROOT, run_up, summary
from conftest import SMALL
from tasknet.deploy.cli.commands import main
from tasknet.model.system import load_scenario

NESTED = "x = " + "[" * 1000 + "]" * 1000 + "\n"


def _one_line(capsys, argv: list[str], expect: str, code: int = 2) -> str:
    capsys.readouterr()
    started = time.process_time()   # (CPU: the refusal's own work, whatever else loads the machine)
    got = main(argv)
    err = capsys.readouterr().err
    assert got == code, (argv, err)
    assert time.process_time() - started < 10
    assert err.count("\n") == 1 and err.startswith("tasknet: error: ") and "Traceback" not in err, err
    assert expect in err, err
    return err


# ------------------------------------------------------------------ files that are not what they claim

@pytest.fixture
def bad_files(tmp_path) -> dict[str, tuple[str, str]]:
    (tmp_path / "latin1.toml").write_bytes(b"[[faults]]\ntick = 5\naction = \"k\xe9ll\"\n")
    (tmp_path / "deep.toml").write_text(NESTED)
    (tmp_path / "deep40.toml").write_text("x = " + "[" * 40 + "]" * 40 + "\n")
    (tmp_path / "big.toml").write_bytes(b"# " + b"x" * (9 * 2**20))
    return {"latin1": (str(tmp_path / "latin1.toml"), "not UTF-8 text"),
            "nested": (str(tmp_path / "deep.toml"), "not valid TOML: arrays or tables nested too deep"),
            "nested 40": (str(tmp_path / "deep40.toml"), "nested deeper than 32 levels"),
            "too big": (str(tmp_path / "big.toml"), "bytes, larger than any"),
            "/dev/zero": ("/dev/zero", "not a regular file"),
            "/dev/urandom": ("/dev/urandom", "not a regular file"),
            "a folder": (str(tmp_path), "not a regular file")}


@pytest.mark.parametrize("flag", ["--faults", "--hosts"])
@pytest.mark.parametrize("case", ["latin1", "nested", "nested 40", "too big", "/dev/zero", "/dev/urandom", "a folder"])
def test_a_faults_or_hosts_file_that_is_not_one_is_one_line(tmp_path, capsys, bad_files, flag, case):
    path, expect = bad_files[case]
    out = tmp_path / "never"
    err = _one_line(capsys, ["up", str(SMALL), flag, path, "--out", str(out)], expect)
    assert err.startswith(f"tasknet: error: {path}: "), err
    assert not out.exists()   # (refused before its folder was made)


def test_check_of_a_device_is_one_line(capsys):
    _one_line(capsys, ["check", "/dev/zero"], "/dev/zero: not a regular file")


# ------------------------------------------------------------------ output folders

def test_output_folders_are_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    hosts = tmp_path / "hosts.toml"
    hosts.write_text('[[hosts]]\nname = "a"\naddress = "10.1.0.1"\n[[hosts]]\nname = "b"\naddress = "10.1.0.2"\n')
    for folder in ("/proc", "/dev", "/proc/x", "/", "/etc"):
        _one_line(capsys, ["plan", str(SMALL), "--hosts", str(hosts), "--out", folder], "is a system folder")
    _one_line(capsys, ["plan", str(SMALL), "--hosts", str(hosts), "--out", str(tmp_path / "afile")],
              "exists and is not a folder")
    run = tmp_path / "run"
    assert main(["simulate", str(SMALL), "--runs", "1", "--no-figures", "--out", str(run)]) == 0
    before = (run / "summary.json").read_bytes()
    _one_line(capsys, ["plan", str(SMALL), "--hosts", str(hosts), "--out", str(run)], "is not empty")
    assert (run / "summary.json").read_bytes() == before and not (run / "credentials").exists()
    # a run may be written again where it was (its own earlier output), not over something else
    assert main(["simulate", str(SMALL), "--runs", "1", "--no-figures", "--out", str(run)]) == 0
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("x")
    _one_line(capsys, ["simulate", str(SMALL), "--out", str(tmp_path / "mine")], "is not empty")
    long = tmp_path / "long.toml"
    long.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [300, 200]"))
    _one_line(capsys, ["chaos", str(long), "--seed", "1", "--out", str(tmp_path / "afile")], "is not a folder")
    _one_line(capsys, ["chaos", str(long), "--seed", "1", "--out", "/proc/x"], "is a system folder")


def test_chaos_that_draws_nothing_or_an_unusable_seed_says_so(capsys):
    _one_line(capsys, ["chaos", str(SMALL), "--seed", "1"], "leaves no tick for a fault")
    _one_line(capsys, ["chaos", str(SMALL), "--seed", str(2**64)], "--seed: must be in 0..")
    _one_line(capsys, ["chaos", str(SMALL), "--seed", "1", "--faults-per-100-ticks", "0"], "must be in (0, 50]")


def test_chaos_that_draws_nothing_refuses_on_stderr_and_as_json(tmp_path, capsys):
    """(issue 42) the refusal is an error: on stderr, and under --json the one JSON document says it too."""
    import json

    long = tmp_path / "long.toml"
    long.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [100, 80]"))
    capsys.readouterr()
    assert main(["chaos", str(long), "--seed", "1", "--faults-per-100-ticks", "0.01", "--json"]) == 2
    out, err = capsys.readouterr()
    assert json.loads(out)["error"].startswith("the schedule drew no fault")
    assert "tasknet chaos: error: the schedule drew no fault" in err


def test_asked_is_done_or_said(tmp_path, capsys):
    """(issue 42) a pause of the plant or the center that nothing ends, --hosts without faults, a sweep too large
    unasked, kills with down: each refused in one line or done as asked, never dropped."""
    paused = tmp_path / "paused.toml"
    paused.write_text('[[faults]]\ntick = 20\naction = "pause"\nnode = "plant"\n')
    for command in ("simulate", "up"):
        _one_line(capsys, [command, str(SMALL), "--faults", str(paused), "--out", str(tmp_path / command)],
                  "pause plant")
    _one_line(capsys, ["simulate", str(SMALL), "--hosts", "abc", "--out", str(tmp_path / "h")], "--hosts: 'abc'")
    many = ",".join(str(i / 1000) for i in range(300))
    _one_line(capsys, ["sweep", str(SMALL), "--vary", f"loss={many}", "--runs", "100", "--out", str(tmp_path / "s")],
              "30000 runs, more than 20000; ask for it with --large")
    from tasknet.model.sweep import point_faults

    sc = load_scenario(SMALL)
    faults = point_faults(sc, {"kills": 1, "down": 10}, 70, sc.seed)
    killed = {f.node for f in faults if f.action == "kill"}
    paused_nodes = {f.node for f in faults if f.action == "pause"}
    assert len(killed) == 1 and len(paused_nodes) == 1 and not killed & paused_nodes


# ------------------------------------------------------------------ plan

def _hosts_file(tmp_path, a: str, b: str, extra: str = "") -> str:
    path = tmp_path / "hosts.toml"
    path.write_text(f'[[hosts]]\nname = "h1"\naddress = "{a}"\nnodes = ["plant", "center"]\n'
                    f'[[hosts]]\nname = "h2"\naddress = "{b}"\n{extra}')
    return str(path)


@pytest.mark.parametrize("a, b, expect", [
    ("10.0.0.1", "10.0.0.1", "hosts[1].address: 10.0.0.1 is host h1's address too"),
    ("0.0.0.0", "10.0.0.2", "0.0.0.0 is unspecified"),
    ("224.0.0.1", "10.0.0.2", "224.0.0.1 is multicast"),
    ("255.255.255.255", "10.0.0.2", "is the broadcast address"),
    ("127.0.0.1", "10.0.0.2", "a loopback address names no other host"),
])
def test_plan_checks_addresses(tmp_path, capsys, a, b, expect):
    _one_line(capsys, ["plan", str(SMALL), "--hosts", _hosts_file(tmp_path, a, b), "--out", str(tmp_path / "p")],
              expect)
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("extra, expect", [
    ('[[links]]\nbetween = ["h1", "h2"]\ndelay_ms = 3\n', "the link h1-h2 is shaped"),
    ('[[links]]\nbetween = ["h1", "h2"]\nrate = "10mbit"\n', "the link h1-h2 is shaped"),
    ('[[links]]\nbetween = ["h1", "h2"]\nrate = "0bit"\n', "links[0].rate: must be in 8kbit..100gbit"),
])
def test_plan_refuses_what_it_cannot_carry_out(tmp_path, capsys, extra, expect):
    _one_line(capsys, ["plan", str(SMALL), "--hosts", _hosts_file(tmp_path, "10.0.0.1", "10.0.0.2", extra)], expect)


def test_plan_refuses_scripted_faults_and_a_bad_rerun_url(tmp_path, capsys):
    hosts = _hosts_file(tmp_path, "10.0.0.1", "10.0.0.2")
    faulty = tmp_path / "faulty.toml"
    faulty.write_text(SMALL.read_text() + '\n[[faults]]\ntick = 5\naction = "kill"\nnode = "sensor/2"\n')
    _one_line(capsys, ["plan", str(faulty), "--hosts", hosts], "a planned run has no launcher to apply")
    for url in ("garbage", "rerun+http://", "rerun+http://:9876"):
        _one_line(capsys, ["plan", str(SMALL), "--hosts", hosts, "--rerun-url", url], "--rerun-url:")
        _one_line(capsys, ["up", str(SMALL), "--rerun-url", url], "--rerun-url:")


def test_a_fault_past_the_horizon_and_too_many_faults_are_refused(tmp_path, capsys):
    path = tmp_path / "f.toml"
    path.write_text('[[faults]]\ntick = 500\naction = "kill"\nnode = "sensor/2"\n')
    _one_line(capsys, ["up", str(SMALL), "--faults", str(path)], "faults[0].tick: must be an integer in 0..144")
    path.write_text('[[faults]]\ntick = 5\naction = "delay"\nnode = "sensor/2"\nms = 1\n' * 1001)
    _one_line(capsys, ["up", str(SMALL), "--faults", str(path)], "at most 1000 faults, got 1001")


# ------------------------------------------------------------------ router and node by hand

@pytest.mark.parametrize("argv, expect", [
    (["--listen", "garbage"], "'garbage' is not a Zenoh endpoint"),
    (["--listen", "tcp/127.0.0.1:99999"], "port in 0..65535"),
    (["--listen", "tcp/127.0.0.1:0", "--lease", "-1"], "--lease: must be in 100..600000 ms, got -1"),
    (["--listen", "tcp/127.0.0.1:0", "--credentials", "/nonexistent"], "'/nonexistent' is not a folder"),
    (["--listen", "tcp/127.0.0.1:0", "--bogus"], "unrecognized arguments: --bogus"),
    ([], "the following arguments are required: --listen"),
])
def test_router_arguments_are_one_line(capsys, argv, expect):
    _one_line(capsys, ["router", *argv], expect)


def _tasknet(*argv: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tasknet.deploy", *argv], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


@pytest.mark.cluster
def test_a_router_that_cannot_listen_says_so_in_one_line():
    done = _tasknet("router", "--listen", "tcp/10.255.254.253:7447")   # an address not on this host
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.startswith("tasknet router: error: cannot listen on tcp/10.255.254.253:7447")
    assert "router" in _tasknet("--help").stdout


@pytest.mark.wallclock
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.cluster
def test_a_node_whose_connect_cannot_succeed_ends_on_a_signal(sig):
    proc = subprocess.Popen([sys.executable, "-m", "tasknet.deploy", "node", "plant", str(SMALL), "--connect",
                             "tcp/127.0.0.1:1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        said = proc.stderr.readline()   # (its first line comes just before zenoh.open, a native call that no
        time.sleep(0.5)                 # Python handler interrupts, and which keeps trying for 60 s)
        assert "joining run default at tcp/127.0.0.1:1 (giving up after 60 s)" in said and proc.poll() is None
        started = time.monotonic()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=10)
        assert time.monotonic() - started < 8   # (a signal handled at once: seconds, even on a loaded machine)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert "stopped before it joined the run" in err


# ------------------------------------------------------------------ run folders

@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A cluster run of the small scenario with a fault scripted past the tick the run reaches."""
    base = tmp_path_factory.mktemp("runs")
    faults = base / "late.toml"
    faults.write_text('[[faults]]\ntick = 144\naction = "kill"\nnode = "sensor/2"\n')
    out = base / "run"
    done = run_up(SMALL, out, "--no-rerun", "--faults", str(faults))
    assert done.returncode == 0, done.stderr
    assert "1 scripted fault(s) were not applied (kill sensor/2 not applied: the run ended at tick" in done.stdout
    return out


@pytest.mark.cluster
def test_a_fault_the_run_never_reached_is_listed_as_not_applied(finished):
    got = summary(finished)
    assert got["outcome"] == "complete" and len(got["faults_not_applied"]) == 1
    assert got["faults_not_applied"][0].startswith("kill sensor/2 not applied: the run ended at tick")
    assert "were not applied" in got["reason"]


def _broken(finished: Path, tmp_path: Path, name: str, edit) -> Path:
    run = tmp_path / name
    shutil.copytree(finished, run)
    edit(run)
    return run


def _summary_edit(field: str, value):
    def edit(run: Path) -> None:
        data = json.loads((run / "summary.json").read_text())
        data[field] = value
        (run / "summary.json").write_text(json.dumps(data))
    return edit


def _trace_without(column: str):
    def edit(run: Path) -> None:
        pq.write_table(pq.read_table(run / "trace.parquet").drop([column]), run / "trace.parquet")
    return edit


BROKEN = {
    "summary a list": (lambda r: (r / "summary.json").write_text("[1, 2]"), "summary.json: a run summary holds a "
                                                                             "JSON object, got array"),
    "summary null": (lambda r: (r / "summary.json").write_text("null"), "got null"),
    "summary empty": (lambda r: (r / "summary.json").write_text("{}"), "summary.json: runs: missing field"),
    "summary not json": (lambda r: (r / "summary.json").write_text("{oops"), "summary.json: not valid JSON"),
    "runs a string": (_summary_edit("runs", "1"), "summary.json: runs: must be an integer, got a string"),
    "switches an object": (_summary_edit("switches", {}), "summary.json: switches: must be an array"),
    "a switch without cause": (_summary_edit("switches", [{"t": 3, "to_eta": 1}]), "switches[0]: cause: missing"),
    "trace garbage": (lambda r: (r / "trace.parquet").write_bytes(b"PAR1 garbage"), "not a readable Parquet table"),
    "trace without chi": (_trace_without("chi"), "trace.parquet: no column 'chi'"),
    "scenario not toml": (lambda r: (r / "scenario.toml").write_text("x = = 1"), "scenario.toml: not valid TOML"),
}


@pytest.mark.cluster
@pytest.mark.parametrize("case", sorted(BROKEN))
def test_report_and_compare_of_a_broken_run_folder_are_one_line(finished, tmp_path, capsys, case):
    edit, expect = BROKEN[case]
    run = _broken(finished, tmp_path, "broken", edit)
    _one_line(capsys, ["report", str(run)], expect)
    _one_line(capsys, ["compare", str(finished), str(run), "--figure", str(tmp_path / "c.png")], expect)


@pytest.mark.cluster
def test_an_orphan_with_broken_records_and_a_run_file_not_an_object(finished, tmp_path, capsys):
    def truncate(run: Path) -> None:
        (run / "summary.json").unlink()
        part = sorted((run / "records" / "center").glob("part-*.msgpack"))[0]
        part.write_bytes(part.read_bytes()[:40])
    run = _broken(finished, tmp_path, "orphan", truncate)
    _one_line(capsys, ["report", str(run)], "part-00000.msgpack: not a records file (truncated, or not msgpack")
    (run / "run.json").write_text("[]")
    _one_line(capsys, ["report", str(run)], "run.json: a run file holds a JSON object, got array")
    _one_line(capsys, ["status", str(run)], "run.json: a run file holds a JSON object, got array")
    _one_line(capsys, ["kill", "sensor/1", "--run", str(run)], "run.json: a run file holds a JSON object")


@pytest.mark.cluster
def test_compare_of_a_run_with_itself_and_of_no_folder(finished, tmp_path, capsys):
    _one_line(capsys, ["compare", str(finished), str(finished)], "are the same run")
    _one_line(capsys, ["compare", str(finished), str(tmp_path / "nothing")], "no such run folder")
    _one_line(capsys, ["report", str(tmp_path / "nothing")], "no such run folder")


@pytest.mark.cluster
def test_a_run_is_named_the_same_way_by_every_command(finished, tmp_path, capsys, monkeypatch):
    assert main(["report", "--run", str(finished)]) == 0
    _one_line(capsys, ["report", str(finished), "--run", str(tmp_path)], "the run is named twice")
    _one_line(capsys, ["status", str(finished), "--run", str(tmp_path)], "the run is named twice")
    _one_line(capsys, ["compare", str(finished), "--run", str(finished)], "are the same run")
    monkeypatch.chdir(tmp_path)   # (no runs/ here: nothing to default to)
    _one_line(capsys, ["report"], "no run under runs/")
    (tmp_path / "runs").mkdir()
    shutil.copytree(finished, tmp_path / "runs" / "newest")
    capsys.readouterr()
    assert main(["report"]) == 0 and "runs/newest: drew" in capsys.readouterr().out


def test_a_timeout_on_an_uncertified_tick_reads_back(tmp_path, capsys):
    """f = inf at a switch (a timeout on a tick whose certificate is incomplete) is null in summary.json: the run
    folder still reads, for report and the API alike (a realtime freeze's run read as failed before)."""
    out = tmp_path / "run"
    assert main(["simulate", str(SMALL), "--runs", "1", "--no-figures", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    summary["switches"][-1]["f"] = None
    (out / "summary.json").write_text(json.dumps(summary))
    from tasknet.deploy.results.run_folder import read_run

    assert read_run(out)[0]["switches"][-1]["f"] is None
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
