"""Emulated hosts against one router (issue 12): the same run spread over 1 and 3 namespaces, each with
its own router, and over 3 hosts whose links add 1 ms (user space) under a 100 Mbit/s tbf limit."""

from __future__ import annotations

import tempfile
from pathlib import Path

from bench.cluster import PAPER, variant
from bench.floor import compare
from tasknet.deploy.hosts.netns import unavailable

DELAYED_LINKS = """
[[hosts]]
name = "h1"
[[hosts]]
name = "h2"
[[hosts]]
name = "h3"
""" + "".join(f'[[links]]\nbetween = ["{a}", "{b}"]\nrate = "100mbit"\ndelay_ms = 1.0\n'
              for a, b in (("h1", "h2"), ("h1", "h3"), ("h2", "h3")))


def bench_hosts(repeats: int = 2) -> dict:
    why = unavailable()
    if why:
        return {"skipped": why}
    with tempfile.TemporaryDirectory() as tmp:
        paper = Path(tmp) / "paper-1200.toml"
        paper.write_text(variant(PAPER.read_text(), stages=[400, 400, 400]))
        links = Path(tmp) / "hosts.toml"
        links.write_text(DELAYED_LINKS)
        res = compare("paper, 1200 ticks, no recording", paper, 600, {
            "one_router": ("--no-rerun",), "hosts_1": ("--no-rerun", "--hosts", "1"),
            "hosts_3": ("--no-rerun", "--hosts", "3"),
            "hosts_3_links_1ms_100mbit": ("--no-rerun", "--hosts", str(links))}, repeats=repeats)
    rows = res["cluster"]
    base = rows["one_router"]["ticks_per_s"]
    for label in ("hosts_1", "hosts_3", "hosts_3_links_1ms_100mbit"):
        rates = rows[label]["ticks_per_s"]
        res[f"{label}_over_one_router"] = (sum(rates) / len(rates)) / (sum(base) / len(base))
    res["note"] = "lock-step, paper scenario, 1200 ticks; the clusters alternate with the skeleton between rounds; " \
                  "hosts_N: N namespaces, a router each, linked by veth pairs (routers by mutual TLS); the last " \
                  "row adds 1 ms of user-space delay on every message between hosts"
    return res
