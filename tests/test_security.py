"""Only the run's roles may speak: credentials, mutual TLS, logins and access control (issue 11)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from cryptography import x509

from cluster_helpers import assert_matches_engine, run_beside, start_up, summary, wait_for_run_file, wait_for_tick
from conftest import ROOT, SMALL
from tasknet.bus import codec
from tasknet.bus.access import CONTROL, RECORDER, access_control, only_subjects, role_keys
from tasknet.bus.keys import Keys
from tasknet.bus.security import Credentials, CredentialsError
from tasknet.bus.session import zenoh_config
from tasknet.deploy.launch.audit import denials, describe, senders
from tasknet.deploy.launch.credentials import make_credentials
from tasknet.deploy.launch.topology import enforced_roles, node_names, sensor_neighbours
from tasknet.model.system import load_scenario

ROGUE = "sensor/3"   # the credentials the attacker holds


def _long_small(tmp_path: Path) -> Path:
    """Long enough for the impostor's thousands of messages, and the run's rules logged (--audit: slow), to run
    beside a whole run: 705 ticks (1505 took 50-100 s a topology for the same claims; 405 ended in 3 s in a fast
    hour, before the outsiders' checks were done)."""
    path = tmp_path / "long.toml"
    path.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [600, 100]"))
    return path


def _issue(folder: Path, sc, run_id: str = "r") -> Path:
    keys = Keys(run_id)
    roles = node_names(sc) + [RECORDER, CONTROL]
    return make_credentials(folder, run_id, roles + ["router"], access_control(keys, roles, sensor_neighbours(sc), sc.L))


# ---------------------------------------------------------------- rules and files, no processes

def test_each_role_may_produce_only_its_own_keys_and_consume_only_its_inputs(paper):
    keys = Keys("r")
    nbrs = sensor_neighbours(paper)
    produces, consumes = role_keys(keys, "sensor/3", nbrs, paper.L)
    assert produces == ["tasknet/r/net/3/**", "tasknet/r/health/sensor/3", "tasknet/r/tel/sensor/3",
                        "tasknet/r/alive/sensor/3", "tasknet/r/ready/sensor/3"]
    assert "tasknet/r/tel/**" in role_keys(keys, RECORDER, nbrs, paper.L)[1]   # the relayed Rerun rows
    assert "tasknet/r/plant/3/y/*" in consumes and "tasknet/r/center/tick/*" in consumes
    assert {c for c in consumes if "/net/" in c} == {f"tasknet/r/net/{j}/**" for j in nbrs[3]}
    assert not any("center/u" in c or "plant/x" in c for c in consumes)
    assert role_keys(keys, "plant", nbrs, paper.L)[0][0] == "tasknet/r/plant/**"
    assert role_keys(keys, CONTROL, nbrs, paper.L) == ([], ["tasknet/r/launcher/control"])
    acl = access_control(keys, node_names(paper) + [RECORDER, CONTROL], nbrs, paper.L)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert len(acl["subjects"]) == 2 + paper.n_sensors + 2
    produce = next(r for r in acl["rules"] if r["id"] == "sensor-3-produce")
    assert produce["flows"] == ["ingress"] and "put" in produce["messages"] and "query" not in produce["messages"]
    with pytest.raises(ValueError, match="no access rules"):
        role_keys(keys, "intruder", nbrs, paper.L)
    # a graph peer enforces the rules of whom it links with only: anyone else finds none (default deny)
    links = enforced_roles(paper, "sensor/3")
    assert links == {f"sensor/{j}" for j in nbrs[3]} | {"plant", "center", RECORDER, CONTROL, "router"}
    assert enforced_roles(paper, "plant") is None and enforced_roles(paper, "center") is None
    cut = only_subjects(acl, links)
    tags = {r.replace("/", "-") for r in links} - {"router"}   # (no other host's router in this run)
    assert {x["id"] for x in cut["subjects"]} == tags and cut["default_permission"] == "deny"
    assert {p["id"] for p in cut["policies"]} == {f"{t}-policy" for t in tags}
    assert {r["id"].rsplit("-", 1)[0] for r in cut["rules"]} == tags
    assert not any(r["id"].startswith("sensor-3-") for r in cut["rules"])   # (3 is no neighbour of itself)


def test_credentials_are_private_and_name_their_role(tmp_path, small):
    folder = _issue(tmp_path / "cred", small)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    for path in folder.iterdir():
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    assert not any("ca" in p.name and p.suffix == ".key" for p in folder.iterdir())   # nobody can mint more
    ca = x509.load_pem_x509_certificate((folder / "ca.pem").read_bytes())
    cert = x509.load_pem_x509_certificate((folder / "sensor-3.pem").read_bytes())
    assert cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)[0].value == "sensor/3"
    cert.verify_directly_issued_by(ca)
    users = (folder / "users.txt").read_text().split()
    assert len(users) == len(node_names(small)) + 3 and users[2].startswith("sensor-1:")
    Credentials(folder, "sensor/3").check()
    os.chmod(folder / "sensor-3.key", 0o644)
    with pytest.raises(CredentialsError, match="readable by others"):
        Credentials(folder, "sensor/3").check()
    with pytest.raises(CredentialsError, match="sensor-9.pem is missing"):
        Credentials(folder, "sensor/9").check()


@pytest.mark.parametrize("problem", ["missing", "plain peer", "mixed"])
@pytest.mark.cluster
def test_node_with_unusable_credentials_is_one_line_exit_2(tmp_path, small, problem):
    folder = tmp_path / "nowhere" if problem == "missing" else _issue(tmp_path / "cred", small)
    argv = {"missing": ["--connect", "tls/127.0.0.1:7447"],
            "plain peer": ["--mode", "peer", "--connect", "tcp/127.0.0.1:7447"],
            "mixed": ["--connect", "tcp/127.0.0.1:7447", "--connect", "tls/127.0.0.1:7448"]}[problem]
    done = subprocess.run([sys.executable, "-m", "tasknet.deploy", "node", "sensor", str(SMALL), "--id", "3", *argv,
                           "--credentials", str(folder)], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert {"missing": "ca.pem is missing", "plain peer": "identity is its certificate",
            "mixed": "one scheme for all"}[problem] in done.stderr


def test_audit_counts_denials_per_role_and_not_cache_precomputations(tmp_path):
    subject = "Interface(lo)+CertCommonName(sensor/3)+Username(sensor-3)+Transport(Tls)+ab12"
    cache = [f"TRACE ThreadId(02) access_control: ab12 on {subject} is unauthorized to {kind} (ingress) on k"
             for kind in ("Query", "Reply", "Put", "Delete", "Declare/Undeclare Subscriber",
                          "Declare/Undeclare Queryable", "Declare/Undeclare Liveliness Token",
                          "Liveliness Query", "Declare Liveliness Subscriber")]
    (tmp_path / "router.log").write_text("\n".join([
        f"\x1b[2m2026\x1b[0m TRACE ThreadId(02) access_control: ab12 on {subject} is unauthorized to Put "
        "(ingress) on tasknet/r/center/u/5",
        f"TRACE ThreadId(02) access_control: ab12 on {subject} is authorized to Put (ingress) on tasknet/r/net/3/x",
        "TRACE ThreadId(02) access_control: ACL (ingress): caching permissions for `k` ...", *cache,
        "TRACE ThreadId(03) access_control: Using cached result: ab12 is unauthorized to Declare/Undeclare "
        "Subscriber (ingress) on tasknet/r/**",
        "TRACE ThreadId(03) access_control: Using cached result: cd34 is unauthorized to Put (egress) on k",
        "TRACE ThreadId(04) access_control: ef56 on Interface(lo)+Username(sensor-5)+Transport(Tcp)+ef56 is "
        "unauthorized to Put (ingress) on k", ""]))
    found = denials(tmp_path)
    assert found == {"sensor/3": {"put (ingress)": 1, "declare subscriber (ingress)": 1},
                     "sensor/5": {"put (ingress)": 1}, "zid cd34": {"put (egress)": 1}}
    assert describe(found) == ("3 messages refused from sensor/3 (2), sensor/5 (1); "
                               "1 withheld from roles that do not consume them")
    assert describe({}).startswith("nothing refused; 0 withheld")


# ---------------------------------------------------------------- real clusters

def _config(info: dict, folder: Path | None, role: str = ROGUE) -> zenoh.Config:
    """How an intruder holding `role`'s credentials in `folder` reaches the run in its topology."""
    topology = info["topology"]
    mode = "client" if topology == "router" else "peer"
    connect = [info["endpoint"]] + (list(info["listen"].values()) if topology == "graph" else [])
    creds = Credentials.for_node(folder, role, mode, connect) if folder else None
    return zenoh_config(mode, connect=connect, links_only=topology == "graph", credentials=creds)


def _refused(info: dict, folder: Path | None) -> bool:
    """An outsider has no link to the run: a client's open fails, a peer's opens with no peer at all."""
    try:
        session = zenoh.open(_config(info, folder))
    except zenoh.ZError:
        return True
    try:
        time.sleep(1.5)
        return not list(session.info.peers_zid()) and not list(session.info.routers_zid())
    finally:
        session.close()


def _impersonate(session: zenoh.Session, keys: Keys, sc, out: Path, stop: threading.Event, sent: list[int]) -> None:
    """Well-formed messages as sensor 4, the center, the plant and the launcher, for the ticks ahead."""
    from cluster_helpers import center_ticks

    big = np.full(sc.n, 1e6)
    while not stop.is_set():
        t0 = max(center_ticks(out), 0)
        for t in range(t0, min(t0 + 8, sc.horizon)):
            msgs = [(keys.est(4, t, l), codec.est_msg(4, t, l, big)) for l in range(sc.L + 1)]
            msgs += [(keys.u(t), codec.u_msg(t, np.full(sc.p, 1e3), False)),
                     (keys.tick(t), codec.tick_msg(t, 2, t, 1, 1, True)),
                     (keys.x(t), codec.x_msg(t, big)), (keys.health("sensor/4"), b"\x00")]
            msgs += [(keys.y(i, t), codec.y_msg(i, t, np.full(int(sc.output_dims[i - 1]), 1e6)))
                     for i in range(1, sc.n_sensors + 1)]
            msgs.append((keys.ctl("sensor/1"), codec.ctl_msg("delay", 500.0, 0.0, 0.9)))
            for key, payload in msgs:
                session.put(key, payload)
                sent[0] += 1
        list(session.get(keys.control(), payload=json.dumps({"action": "kill", "node": "center"}), timeout=0.2))
        time.sleep(0.05)


@pytest.mark.cluster
@pytest.mark.parametrize("topology", ["router", "router --tls", "graph", "peer"])
def test_outsiders_cannot_connect_and_a_role_cannot_speak_for_another(tmp_path, topology):
    scenario = _long_small(tmp_path)
    sc = load_scenario(scenario)
    wrong = _issue(tmp_path / "other-run", sc)          # a valid set of credentials, of another run's CA
    out = tmp_path / "run"
    proc = start_up(scenario, out, "--no-rerun", "--run", "1", "--topology", *topology.split(), "--audit")
    info = wait_for_run_file(out)
    keys = Keys(info["run_id"])
    tls = topology != "router"   # the router checks logins; peers, and --tls, use certificates
    assert info["credentials"] and info["endpoint"].startswith("tls/" if tls else "tcp/")
    heard = {"y3": 0, "other": 0}
    try:
        # the impostor's sessions first, so that they hear and speak from the run's first ticks whatever its pace
        # (a fast hour ran the whole run in 3 s: the listener came after its last y3)
        session = zenoh.open(_config(info, Path(info["credentials"])))
        # a second session listens (a session also delivers its own puts to its own subscribers)
        listener = zenoh.open(_config(info, Path(info["credentials"])))
    except BaseException:
        proc.kill()
        raise
    listener.declare_subscriber(keys.y_of(3), lambda s: heard.__setitem__("y3", heard["y3"] + 1))
    for pattern in (keys.x_all(), keys.u_all(), keys.y_of(4), keys.health_all()):   # not its inputs
        listener.declare_subscriber(pattern, lambda s: heard.__setitem__("other", heard["other"] + 1))
    refused = {}

    def outsiders() -> None:   # (while the run is going: refused by a live network, not by an empty one)
        wait_for_tick(out, 20)
        refused["none"], refused["wrong"] = _refused(info, None), _refused(info, wrong)
        refused["while running"] = proc.poll() is None

    code, stderr, sent = run_beside(proc, lambda stop, sent: _impersonate(session, keys, sc, out, stop, sent),
                                    (session, listener), meanwhile=outsiders)
    assert refused == {"none": True, "wrong": True, "while running": True}, refused   # no or another run's credentials
    assert code == 0, stderr
    assert sent > 1000
    assert heard["y3"] > 0 and heard["other"] == 0, heard   # it received its own inputs, nothing else
    s = summary(out)
    assert set(s["exit_codes"].values()) == {0}
    assert_matches_engine(out, sc, run=1)
    assert "access control" in s["security"] and ("mutual TLS" in s["security"]) == tls
    denied = s["denied"]
    assert denied.get(ROGUE, {}).get("put (ingress)", 0) > 0, denied
    assert set(senders(denied)) == {ROGUE}, denied     # the run's own roles never sent anything the rules deny
    assert all((m or {}).get("dropped_invalid", 0) == 0 for m in s["messages"].values()), s["messages"]
