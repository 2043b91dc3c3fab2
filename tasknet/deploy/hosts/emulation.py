"""`tasknet up --hosts`: the run's hosts emulated on this machine, each its own network namespace.

    host hK (namespace)     router `tasknet router ...` (deploy/launch/plan.py), the nodes placed on hK,
                            a relay: its 127.0.0.1:<rerun port> -> the Rerun server's socket
    h1 in addition          a relay: the launcher's socket -> h1's router on 127.0.0.1:7447
    the machine (launcher)  a relay: 127.0.0.1:Q -> h1's socket (the recorder's endpoint), and the
                            Rerun server's socket -> 127.0.0.1:<rerun port>

The routers talk to each other only over the veth pairs (deploy/hosts/netns.py); the launcher and Rerun are
reached through Unix sockets, so no namespace has a route to the machine's own network.  Everything is
removed when the run ends (normally, on Ctrl-C or SIGTERM, or on failure); what a killed launcher
left behind is removed by the next run (netns.sweep).
"""

from __future__ import annotations

import json
import logging
import os
import re
import sys
import tempfile
import time
from pathlib import Path

from tasknet.bus.links import HOSTS_ENV
from tasknet.bus.session import lease_ms
from tasknet.deploy.hosts.netns import Lab, sweep
from tasknet.deploy.hosts.placement import Hosts, HostsError
from tasknet.deploy.launch import rerun_server as rrs
from tasknet.deploy.launch.plan import ROUTER_PORT, host_commands, router_argv
from tasknet.deploy.launch.topology import endpoint

log = logging.getLogger("tasknet.up")

SOCKET_PATH_MAX = 100   # sun_path holds 108 bytes
READY_TIMEOUT_S = 20.0


class Emulation:
    def __init__(self, cluster, hosts: Hosts) -> None:
        self.cluster = cluster
        self.hosts = hosts
        self.lab = Lab(hosts)
        sockets = cluster.run_dir / "hosts"
        if len(str(sockets / "h00000000-rerun.sock")) > SOCKET_PATH_MAX:
            sockets = Path(tempfile.mkdtemp(prefix="tasknet-"))
        sockets.mkdir(parents=True, exist_ok=True)
        self.sockets = sockets
        self.routers: dict[str, object] = {}    # host -> Child

    def ns_of(self, node: str) -> str:
        return self.lab.ns(self.hosts.host_of(node))

    def node_env(self) -> dict[str, str]:
        """The environment of a process on an emulated host: where the impaired host links are."""
        if not any(ln.impaired for ln in self.hosts.links):
            return {}
        path = self.cluster.run_dir / "hosts.json"
        if not path.exists():
            path.write_text(json.dumps(self.hosts.as_dict(), indent=2))
        return {HOSTS_ENV: str(path)}

    def lease(self) -> int:
        return lease_ms(self.cluster.sc.n_sensors)

    def commands(self, run_args, tls: bool) -> dict[str, list[list[str]]]:
        """Every host's router and nodes, as `tasknet plan` prints them (with this lab's addresses)."""
        return host_commands(run_args, self.hosts, self.lab.reach, self.lab.addresses, tls, self.lease())

    def start(self, tls: bool) -> str:
        """Namespaces, links, routers and relays; returns the launcher's endpoint (h1's router)."""
        cluster = self.cluster
        gone = sweep()
        if gone:
            log.info("removed %d namespaces left by launchers that died: %s", len(gone), ", ".join(gone))
        self.lab.create()
        rerun_port = self._rerun_port()
        for host in self.hosts.names:
            argv = router_argv(host, self.hosts, self.lab.addresses(host), self.lab.reach, tls,
                               cluster.credentials, self.lease())
            self.routers[host] = cluster._spawn(f"router-{host}", [sys.executable, "-m", "tasknet.deploy", *argv],
                                                cluster.servers, netns=self.lab.ns(host))
            forwards = [f"tcp:127.0.0.1:{rerun_port}=unix:{self.sockets / 'rerun.sock'}"] if rerun_port else []
            if host == self.hosts.names[0]:
                forwards.append(f"unix:{self.sockets / 'zenoh.sock'}=tcp:127.0.0.1:{ROUTER_PORT}")
            if forwards:
                self._relay(f"relay-{host}", forwards, self.lab.ns(host))
        launcher_port = rrs.free_port()
        root = [f"tcp:127.0.0.1:{launcher_port}=unix:{self.sockets / 'zenoh.sock'}"]
        if rerun_port:
            root.append(f"unix:{self.sockets / 'rerun.sock'}=tcp:127.0.0.1:{rerun_port}")
        self._relay("relay", root, None)
        for child in self.routers.values():
            _wait_for_line(child, "router listening", READY_TIMEOUT_S)
        return endpoint(launcher_port, tls)

    def _rerun_port(self) -> int | None:
        url = self.cluster.rerun_url
        if not url:
            return None
        found = re.match(r"^rerun\+http://127\.0\.0\.1:(\d+)/proxy$", url)
        if not found:
            raise HostsError(f"--hosts: the Rerun server must be on this machine's loopback "
                             f"(rerun+http://127.0.0.1:PORT/proxy), got {url}")
        return int(found.group(1))

    def _relay(self, name: str, forwards: list[str], netns: str | None) -> None:
        argv = [sys.executable, "-m", "tasknet.deploy.hosts.relay"] + [a for f in forwards for a in ("--forward", f)]
        child = self.cluster._spawn(name, argv, self.cluster.servers, netns=netns)
        _wait_for_line(child, "relay ready", READY_TIMEOUT_S)

    def router_exit(self) -> tuple[str, int] | None:
        """(host, exit code) of a router that died."""
        for host, child in self.routers.items():
            code = child.proc.poll()
            if code is not None:
                return host, code
        return None

    def partition(self, host: str) -> str:
        self.hosts.check_host(host)
        if host in self.lab.down:
            return f"{host} is already partitioned"
        self.lab.set_host(host, up=False)
        return f"partitioned {host}: its {len(self.hosts.links_of(host))} links are down"

    def reconnect(self, host: str) -> str:
        self.hosts.check_host(host)
        if host not in self.lab.down:
            return f"{host} is not partitioned"
        self.lab.set_host(host, up=True)
        return f"reconnected {host}: its links are up"

    def link_states(self) -> list[dict]:
        return [{"link": f"{ln.a}-{ln.b}", "up": self.lab.link_up(ln), "rate": ln.rate, "delay_ms": ln.delay_ms,
                 "jitter_ms": ln.jitter_ms, "loss": ln.loss} for ln in self.hosts.links]

    def stop(self) -> list[str]:
        """Remove the namespaces (after every process in them is gone); the names that would not go."""
        left = self.lab.destroy()
        if self.sockets.parent != self.cluster.run_dir:
            for path in self.sockets.iterdir():
                path.unlink(missing_ok=True)
            os.rmdir(self.sockets)
        return left


def _wait_for_line(child, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if text in child.log_path.read_text(errors="replace"):
                return
        except OSError:
            pass
        if child.proc.poll() is not None:
            break
        time.sleep(0.02)
    raise RuntimeError(f"{child.name} did not start (see {child.log_path})")
