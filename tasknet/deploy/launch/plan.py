"""The commands that make a run: one `tasknet node ...` per role, one `tasknet router ...` per host.

`tasknet up` runs these argv lists on this machine (in one namespace per emulated host with --hosts,
deploy/hosts/emulation.py), and `tasknet plan SCENARIO --hosts FILE` prints them per host for real
machines: what is tested here is what a user types there.
"""

from __future__ import annotations

import shlex
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tasknet.bus.security import scheme
from tasknet.deploy.hosts.placement import Hosts
from tasknet.deploy.launch.topology import Placement

ROUTER_PORT = 7447   # every host's router, on every one of its addresses (its own namespace: no clash)


@dataclass(frozen=True)
class RunArgs:
    """What every node of a run is told (the same on every host)."""
    scenario: Path
    run_id: str
    records: Path
    run: int = 0
    deadline_s: float = 10.0
    seed: int | None = None
    period_s: float | None = None
    rerun_url: str | None = None
    credentials: Path | None = None
    bound: str | None = None
    validated: bool = True        # the launcher checked condition (8) already
    expect_recorder: bool = True  # the launcher's own session takes part in the handshake
    relay_telemetry: bool = False  # sensors send their Rerun rows to the launcher's recorder over the bus
    grace_s: float = 15.0          # lock-step: a peer's token going is waited out this long (deploy/launch/freezes.py)
    fault_plan: Path | None = None  # plan.json: the scripted faults each role applies, by step (model/plan.py)
    hold_at: int | None = None      # lock-step: the run holds at this tick until go (bus/hold.py)


def credentials_argv(credentials: Path | None) -> list[str]:
    return ["--credentials", str(credentials)] if credentials else []


def node_argv(run: RunArgs, role: str, place: Placement, sensor_id: int | None = None) -> list[str]:
    """`node ROLE SCENARIO ...` (what follows `tasknet`) for a role placed at `place`."""
    argv = ["node", role, str(run.scenario), "--run-id", run.run_id, "--run", str(run.run),
            "--records", str(run.records), "--deadline", f"{run.deadline_s:g}", "--grace", f"{run.grace_s:g}"]
    argv += (["--validated"] if run.validated else []) + credentials_argv(run.credentials)
    argv += ["--mode", place.mode] + [a for ep in place.connect for a in ("--connect", ep)] + \
        [a for ep in place.listen for a in ("--listen", ep)] + (["--links-only"] if place.links_only else [])
    if run.seed is not None:
        argv += ["--seed", str(run.seed)]
    if run.period_s is not None:
        argv += ["--period", f"{run.period_s * 1000:g}"]
    if run.rerun_url and role == "sensor" and run.relay_telemetry:
        argv.append("--relay-telemetry")
    elif run.rerun_url:
        argv += ["--rerun-url", run.rerun_url]
    if sensor_id is not None:
        argv += ["--id", str(sensor_id)]
    if run.fault_plan is not None:   # (each role reads its part of it)
        argv += ["--plan", str(run.fault_plan)]
    if run.hold_at is not None:
        argv += ["--hold-at", str(run.hold_at)]
    if role == "center":
        if run.expect_recorder:
            argv.append("--expect-recorder")
        if run.bound:
            argv += ["--bound", run.bound]
    return argv


def local_router(tls: bool) -> str:
    """Where a node reaches its own host's router."""
    return f"{scheme(tls)}/127.0.0.1:{ROUTER_PORT}"


def router_argv(host: str, hosts: Hosts, addresses: list[str], reach: Callable[[str, str], str],
                tls: bool, credentials: Path | None, lease_ms: int) -> list[str]:
    """`router ...` of `host`: listens on loopback and its addresses, connects to the hosts before it.

    Between hosts a secure run always uses mutual TLS: a login tells only the accepting router who the
    other is, and each router must know the other as `router` (its certificate's name) to let it
    carry every role's traffic (bus/access.py).  Its own nodes log in over loopback (tls: TLS too)."""
    backbone = scheme(tls or credentials is not None)
    listen = [f"{scheme(tls)}/127.0.0.1:{ROUTER_PORT}"] + [f"{backbone}/{a}:{ROUTER_PORT}" for a in addresses]
    earlier = hosts.names[:hosts.names.index(host)]
    connect = [f"{backbone}/{reach(host, other)}:{ROUTER_PORT}" for other in earlier]
    return (["router"] + [a for ep in listen for a in ("--listen", ep)] +
            [a for ep in connect for a in ("--connect", ep)] + ["--lease", str(lease_ms)] +
            credentials_argv(credentials))


def role_of(node: str) -> tuple[str, int | None]:
    """'sensor/3' -> ('sensor', 3); 'plant' -> ('plant', None)."""
    kind, _, num = node.partition("/")
    return kind, int(num) if num else None


def host_commands(run: RunArgs, hosts: Hosts, reach: Callable[[str, str], str],
                  addresses: Callable[[str], list[str]], tls: bool, lease_ms: int) -> dict[str, list[list[str]]]:
    """Per host: its router's argv, then each of its nodes' (all after `tasknet`)."""
    place = Placement("client", connect=(local_router(tls),))
    out: dict[str, list[list[str]]] = {}
    for host in hosts.names:
        cmds = [router_argv(host, hosts, addresses(host), reach, tls, run.credentials, lease_ms)]
        for node in hosts.nodes_on(host):
            role, sensor_id = role_of(node)
            cmds.append(node_argv(run, role, place, sensor_id))
        out[host] = cmds
    return out


def format_plan(commands: dict[str, list[list[str]]], hosts: Hosts) -> str:
    lines = []
    for host, cmds in commands.items():
        address = f" ({hosts.addresses[host]})" if host in hosts.addresses else ""
        lines.append(f"# host {host}{address}: router, then {', '.join(hosts.nodes_on(host))}")
        lines.append("tasknet " + shlex.join(cmds[0]) + " &")
        lines += ["tasknet " + shlex.join(argv) + " &" for argv in cmds[1:]]
        lines.append("")
    return "\n".join(lines)
