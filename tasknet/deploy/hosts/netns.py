"""Emulated hosts on this machine: one Linux network namespace per host, one veth pair per link.

    tasknet-<launcher pid>-<host>     a host's namespace: lo, and `to-<other>` for each other host
    10.77.<m>.1 / 10.77.<m>.2         the two ends of link m (the m-th pair of hosts), a /24 of its own

Nothing is routed anywhere: a namespace has no default route and no link to the machine's own
namespace (the launcher reaches its host's router through a Unix socket, deploy/hosts/emulation.py), so no
packet can leave for the real interface.  A partition sets every link of the host down (a real one:
TCP stalls and the Zenoh leases lapse); a link's `rate` is a tbf qdisc on both ends.  Latency, jitter
and loss have no qdisc in this kernel (no netem) and are applied in user space (bus/links.py).

The launcher's pid in the names lets any later run remove what a killed launcher left (`sweep`).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

from tasknet.deploy.hosts.placement import Hosts, Link
from tasknet.deploy.launch.lifeline import pid_alive

PREFIX = "tasknet-"
NETNS_DIR = Path("/run/netns")
TBF_BURST = "32kbit"
TBF_LATENCY = "400ms"
_OWNED = re.compile(rf"^{PREFIX}(\d+)-")


class NetnsError(RuntimeError):
    """The machine cannot emulate hosts (not root, no `ip`), or a command failed: one line."""


def unavailable() -> str | None:
    """Why this machine cannot make namespaces, or None if it can."""
    if not os.path.exists("/proc/self/ns/net"):
        return "this system has no Linux network namespaces"
    if os.geteuid() != 0:
        return "emulated hosts need root (Linux network namespaces): run as root, or drop --hosts"
    for tool in ("ip", "tc"):
        if shutil.which(tool) is None:
            return f"emulated hosts need the `{tool}` command (Debian: apt-get install iproute2)"
    return None


def _run(argv: list[str], check: bool = True) -> bool:
    done = subprocess.run(argv, capture_output=True, text=True, timeout=30)
    if done.returncode != 0 and check:
        raise NetnsError(f"{' '.join(argv)}: {done.stderr.strip() or f'exit {done.returncode}'}")
    return done.returncode == 0


def namespaces() -> list[str]:
    try:
        return sorted(p.name for p in NETNS_DIR.iterdir())
    except OSError:
        return []


def sweep() -> list[str]:
    """Remove the namespaces of launchers that are gone (SIGKILL leaves them); the names removed."""
    removed = []
    for name in namespaces():
        owner = _OWNED.match(name)
        if owner and not pid_alive(int(owner.group(1))):
            _run(["ip", "netns", "del", name], check=False)
            removed.append(name)
    return removed


class Lab:
    """The namespaces and veth pairs of one run's Hosts (made by create(), gone after destroy())."""

    def __init__(self, hosts: Hosts, owner: int | None = None) -> None:
        self.hosts = hosts
        self.tag = f"{PREFIX}{owner or os.getpid()}-"
        self.created: list[str] = []
        self.down: set[str] = set()      # hosts partitioned now

    def ns(self, host: str) -> str:
        return self.tag + host

    def iface(self, other: str) -> str:
        """The interface of a host that leads to `other`."""
        return f"to-{other}"

    def address(self, host: str, link: Link) -> str:
        """`host`'s address on `link`."""
        m = self.hosts.links.index(link)
        return f"10.77.{m}.{1 if host == link.a else 2}"

    def addresses(self, host: str) -> list[str]:
        return [self.address(host, ln) for ln in self.hosts.links_of(host)]

    def reach(self, host: str, other: str) -> str:
        """The address at which `host` reaches `other` (other's end of their link)."""
        return self.address(other, self.hosts.link(host, other))

    def create(self) -> None:
        try:
            for host in self.hosts.names:
                ns = self.ns(host)
                _run(["ip", "netns", "add", ns])
                self.created.append(ns)
                _run(["ip", "-n", ns, "link", "set", "lo", "up"])
            for link in self.hosts.links:
                na, nb = self.ns(link.a), self.ns(link.b)
                ia, ib = self.iface(link.b), self.iface(link.a)
                _run(["ip", "link", "add", ia, "netns", na, "type", "veth", "peer", "name", ib, "netns", nb])
                for ns, iface, host in ((na, ia, link.a), (nb, ib, link.b)):
                    _run(["ip", "-n", ns, "addr", "add", f"{self.address(host, link)}/24", "dev", iface])
                    if link.rate:
                        _run(["tc", "-n", ns, "qdisc", "add", "dev", iface, "root", "tbf", "rate", link.rate,
                              "burst", TBF_BURST, "latency", TBF_LATENCY])
                    _run(["ip", "-n", ns, "link", "set", iface, "up"])
        except (NetnsError, subprocess.TimeoutExpired, OSError) as exc:
            self.destroy()
            raise NetnsError(f"cannot make the emulated hosts: {exc}") from None

    def set_host(self, host: str, up: bool) -> None:
        """Partition (up=False) or reconnect a host: every one of its links down or up."""
        ns = self.ns(host)
        for link in self.hosts.links_of(host):
            other = link.b if host == link.a else link.a
            _run(["ip", "-n", ns, "link", "set", self.iface(other), "up" if up else "down"])
        (self.down.discard if up else self.down.add)(host)

    def link_up(self, link: Link) -> bool:
        return link.a not in self.down and link.b not in self.down

    def destroy(self) -> list[str]:
        """Remove every namespace made (their veth pairs go with them); the names that would not go."""
        left = [ns for ns in self.created if not _run(["ip", "netns", "del", ns], check=False)]
        self.created = []
        return left


def enter(ns: str) -> None:
    """Move this (single-threaded, freshly forked) process into namespace `ns`, as `ip netns exec` would."""
    import ctypes

    clone_newnet = 0x40000000
    libc = ctypes.CDLL(None, use_errno=True)
    fd = os.open(NETNS_DIR / ns, os.O_RDONLY)
    try:
        if libc.setns(fd, clone_newnet) != 0:
            raise OSError(ctypes.get_errno(), f"setns {ns}")
    finally:
        os.close(fd)
