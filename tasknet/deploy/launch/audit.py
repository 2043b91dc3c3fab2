"""`tasknet up --audit`: what the access control denied, per role, from the enforcing processes' logs.

Each process that enforces the rules (bus/security.py) logs every decision at trace level.  A
message decided on its own reads `<zid> on ...CertCommonName(<role>)...` (or `Username(<user>)`)
`... is unauthorized to
<Message> (<flow>) on <key>`; one decided from the cache of a declared key expression reads
`Using cached result: <zid> is unauthorized to ...` (the role then comes from the zid's other
lines).  When Zenoh caches a key expression it decides every kind of message for it ahead of
time, logging `caching permissions for <key>` and then one decision per kind (9 in Zenoh 1.10);
those are no messages and are not counted.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

from tasknet.bus.security import role_of_user

CACHED_KINDS = 9   # Zenoh 1.10's ACL cache entry: query, reply, put, delete, 3 declarations, 2 liveliness
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_THREAD = re.compile(r"ThreadId\((\d+)\)")
_SUBJECT = re.compile(r"(?P<zid>[0-9a-f]+) on \S*?(?:CertCommonName\((?P<cn>[^)]*)\)|Username\((?P<user>[^)]*)\))")
_DENIED = re.compile(r"(?:(?P<zid>[0-9a-f]+) on \S+|Using cached result: (?P<czid>[0-9a-f]+)) "
                     r"is unauthorized to (?P<msg>[A-Za-z/ ]+?) \((?P<flow>ingress|egress)\) on (?P<key>\S+)")


def _kind(message: str) -> str:
    """'Declare/Undeclare Subscriber' -> 'declare subscriber'."""
    return message.replace("Declare/Undeclare", "Declare").lower()


def denials(logs: Path) -> dict[str, dict[str, int]]:
    """{role: {"put (ingress)": n, ...}} over every log in `logs` (a role the log never names: its zid)."""
    counts: dict[str, Counter] = {}
    roles: dict[str, str] = {}   # zid -> role, over every log: a peer that knows no subject for a zid (the graph
    denied: list[tuple[str, str]] = []   # topology's link rules name only neighbours) logs no role for it
    for path in sorted(logs.glob("*.log")):
        precomputing: dict[str, int] = {}   # thread -> decisions still to come of a cache entry
        with open(path, errors="replace") as handle:
            for raw in handle:
                if "access_control" not in raw:
                    continue
                line = _ANSI.sub("", raw)
                thread = (_THREAD.search(line) or [None, ""])[1]
                if "caching permissions for" in line:
                    precomputing[thread] = CACHED_KINDS
                    continue
                subject = _SUBJECT.search(line)
                if subject:
                    roles[subject["zid"]] = subject["cn"] or role_of_user(subject["user"])
                if precomputing.get(thread):
                    precomputing[thread] -= 1
                    continue
                m = _DENIED.search(line) if "unauthorized" in line else None
                if m:
                    denied.append((m["zid"] or m["czid"], f"{_kind(m['msg'])} ({m['flow']})"))
    for zid, what in denied:
        counts.setdefault(roles.get(zid, f"zid {zid}"), Counter())[what] += 1
    return {who: dict(c.most_common()) for who, c in sorted(counts.items())}


def senders(denied: dict[str, dict[str, int]]) -> dict[str, int]:
    """Roles whose own messages were refused where they entered (ingress): {role: count}."""
    out = {who: sum(n for what, n in c.items() if what.endswith("(ingress)")) for who, c in denied.items()}
    return {who: n for who, n in out.items() if n}


def describe(denied: dict[str, dict[str, int]]) -> str:
    """One line: what each role tried to send and was refused; how much was withheld from roles.

    Egress denials are the rules keeping a role's view to its inputs; peers (peer and graph
    topologies) push their tokens and first messages to every linked peer, so some are normal."""
    refused = senders(denied)
    withheld = sum(n for c in denied.values() for what, n in c.items() if what.endswith("(egress)"))
    head = "nothing refused" if not refused else \
        f"{sum(refused.values())} messages refused from " + ", ".join(f"{who} ({n})" for who, n in refused.items())
    return f"{head}; {withheld} withheld from roles that do not consume them"
