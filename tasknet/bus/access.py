"""Who may say what on the bus: each role's keys, turned into Zenoh's access_control (default deny).

Every role *produces* some keys (its puts, hellos, replies, queryable and liveliness tokens) and
*consumes* others (what it subscribes to, asks for again, and the tokens it watches).  Every
process that accepts links (the router; every peer in the peer and graph topologies) enforces, on
each link, for the role the link authenticated (its login, or its certificate):

    ingress (role -> here)   put, delete, reply, liveliness_token, declare_queryable   on what it produces
                             declare_subscriber, query, liveliness subscriber/query     on what it consumes
    egress (here -> role)    put, reply, liveliness_token                               on what it consumes
                             query                                                      on what it produces
                             declare_subscriber, declare_queryable, liveliness sub.     anywhere in the run

So a sensor can neither publish as another role nor receive anything but its inputs; the `observer` (a
user's own live client, deploy/observe.py) can subscribe to x, u, the center's status, health, the final
estimates and the tokens, and nothing else, not even ask again for what it missed; a process
without the run's credentials has no link at all (bus/security.py).  Egress declarations
carry no data: they tell a publisher that someone listens (the center's one subscription to every
final estimate, `net/*/est/*/L`, is no key of any one sensor) and a peer where to send a query.
"""

from __future__ import annotations

from collections.abc import Iterable

from tasknet.bus.keys import Keys, role_name

CONTROL = "control"     # `tasknet status|kill|...`: may only ask the launcher's control queryable
OBSERVER = "observer"   # a user's live client (deploy/observe.py): may only subscribe, to what a plot needs
RECORDER = "recorder"   # the launcher's own session
ROUTER = "router"

PRODUCE_IN = ["put", "delete", "reply", "liveliness_token", "declare_queryable"]
CONSUME_IN = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
DELIVER_OUT = ["put", "reply", "liveliness_token"]
ASK_OUT = ["query"]
DECLARE_OUT = ["declare_subscriber", "declare_queryable", "declare_liveliness_subscriber"]
OBSERVE_IN = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]   # (no query: it asks
# no role's queryable for what it missed, so it adds no work to the run)


def tokens(keys: Keys, role: str) -> list[str]:
    return [keys.alive(role), keys.ready(role)]


def role_keys(keys: Keys, role: str, neighbours: dict[int, list[int]], rounds: int) -> tuple[list[str], list[str]]:
    """(what `role` produces, what it consumes) as key expressions; neighbours: sensor id -> ids."""
    if role.startswith("sensor/"):
        i = int(role.split("/", 1)[1])
        nbrs = [role_name("sensor", j) for j in neighbours[i]]
        return ([keys.outputs(role), keys.health(role), keys.tel(role), *tokens(keys, role)],
                [keys.y_of(i), keys.tick_all(), keys.ctl(role), *(keys.outputs(n) for n in nbrs),
                 *(t for n in nbrs for t in tokens(keys, n))])
    if role == "plant":
        return ([keys.outputs(role), keys.health(role), *tokens(keys, role)],
                [keys.u_all(), keys.ctl(role)])
    if role == "center":
        return ([keys.outputs(role), keys.health(role), *tokens(keys, role)],
                [keys.finals(rounds), keys.devs(), keys.heads(), keys.x_all(), keys.ctl(role), keys.alive_all(),
                 keys.ready_all()])
    if role == RECORDER:   # reads; its only puts are the control plane's ctl/<role> and its answers
        return ([keys.ctl_all(), keys.control(), *tokens(keys, role)],
                [keys.status_all(), keys.x_all(), keys.health_all(), keys.tel_all(), keys.alive_all(),
                 keys.ready_all()])
    if role == CONTROL:
        return [], [keys.control()]
    if role == OBSERVER:   # read-only: it produces nothing, so no put, reply or token of its reaches anyone
        return [], [keys.x_all(), keys.u_all(), keys.status_all(), keys.health_all(), keys.finals(rounds),
                    keys.alive_all(), keys.ready_all()]
    if role == ROUTER:   # another host's router (--hosts): it carries every role's traffic, checked where it entered
        return [keys.everything()], [keys.everything()]
    raise ValueError(f"no access rules for role {role!r}")


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: Iterable[str]) -> dict | None:
    exprs = sorted(set(key_exprs))
    if not exprs:
        return None
    return {"id": rule_id, "flows": [flow], "messages": messages, "permission": "allow", "key_exprs": exprs}


def access_control(keys: Keys, roles: list[str], neighbours: dict[int, list[int]], rounds: int,
                   by: str = "usernames") -> dict:
    """Zenoh's `access_control` section for a run: default deny, one subject per role.

    by: how a link names its role -- "usernames" (a router's logins: sensor-3) or
    "cert_common_names" (mutual TLS between peers: sensor/3)."""
    rules, subjects, policies = [], [], []
    for role in roles:
        produces, consumes = role_keys(keys, role, neighbours, rounds)
        tag = role.replace("/", "-")
        own = [r for r in (
            _rule(f"{tag}-produce", "ingress", PRODUCE_IN, produces),
            _rule(f"{tag}-consume", "ingress", OBSERVE_IN if role == OBSERVER else CONSUME_IN, consumes),
            _rule(f"{tag}-deliver", "egress", DELIVER_OUT, consumes),
            _rule(f"{tag}-ask", "egress", ASK_OUT, produces),
            _rule(f"{tag}-declare", "egress", DECLARE_OUT, [keys.everything()]),
        ) if r is not None]
        rules += own
        # another host's router is known by its certificate: a login names only the dialling end
        named_by = "cert_common_names" if role == ROUTER else by
        subjects.append({"id": tag, named_by: [tag if named_by == "usernames" else role]})
        policies.append({"id": f"{tag}-policy", "rules": [r["id"] for r in own], "subjects": [tag]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def only_subjects(acl: dict, roles: Iterable[str]) -> dict:
    """acl cut down to the subjects of `roles`: a graph peer links with its neighbours, the plant, the
    center and the launcher only, and anyone else finds no rule of its own (default deny).  Building
    the whole run's rules cost each of N = 100 peers ~150 ms of CPU before tick 0."""
    tags = {role.replace("/", "-") for role in roles}
    policies = [p for p in acl["policies"] if set(p["subjects"]) <= tags]
    kept = {r for p in policies for r in p["rules"]}
    return {**acl, "subjects": [s for s in acl["subjects"] if s["id"] in tags],
            "rules": [r for r in acl["rules"] if r["id"] in kept], "policies": policies}
