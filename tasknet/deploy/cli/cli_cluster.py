"""The commands that act on a running cluster, and `tasknet plan`: `status`, a command for each fault kind that has
one (kill, pause, ..., slow: model/kinds/, with the arguments its class names), `hold`, `go`, each a request to the
run's launcher (deploy/cli/remote.py)."""

from __future__ import annotations

import argparse
import ipaddress
import json
import shutil
import time
from pathlib import Path

from tasknet.deploy.cli.cli_args import CliError, _load, _out_dir, check_rerun_url
from tasknet.model.faults import FAULT_KINDS

NODE_ACTIONS = {n: k.does for n, k in FAULT_KINDS.items() if k.on == "node" and k.command}
HOST_ACTIONS = {n: k.does for n, k in FAULT_KINDS.items() if k.on == "host" and k.command}
RUN_HELP = "run directory or run id (default: the newest running cluster under runs/)"


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("status", help="a cluster's tick, eta, s(t), which nodes are alive, paused or dead, "
                                      "and its hosts and links")
    p.add_argument("run", nargs="?", help="run directory or run id (the same as --run)")
    p.add_argument("--run", dest="run_option", help=RUN_HELP)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_status)
    for name, what in NODE_ACTIONS.items():
        p = sub.add_parser(name, help=f"{what} (a running cluster)")
        p.add_argument("node", help="plant, center or sensor/<i>")
        for arg in FAULT_KINDS[name].arguments:   # (its own: model/kinds/)
            p.add_argument(*arg.flags, **({} if arg.flags[0] == arg.field else {"dest": arg.field}), **arg.options)
        p.add_argument("--run", help=RUN_HELP)
        p.set_defaults(func=cmd_act)
    for name, what in HOST_ACTIONS.items():
        p = sub.add_parser(name, help=f"{what} (tasknet up --hosts)")
        p.add_argument("node", metavar="host", help="h1, h2, ... (tasknet status lists them)")
        p.add_argument("--run", help=RUN_HELP)
        p.set_defaults(func=cmd_act)

    p = sub.add_parser("hold", help="hold a lock-step run at tick T: nothing of T is published until go (faults "
                                    "applied meanwhile reach a quiet cluster)")
    p.add_argument("tick", type=int, help="the tick to hold at (later than the plant's; while held: move on to it)")
    p.add_argument("--run", help=RUN_HELP)
    p.set_defaults(func=cmd_hold)
    p = sub.add_parser("go", help="let a held run go on")
    p.add_argument("--run", help=RUN_HELP)
    p.set_defaults(func=cmd_hold, tick=None)

    p = sub.add_parser("plan", help="the commands to run on each host for a run spread over hosts")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--hosts", required=True, help="number of hosts, or a hosts TOML file (docs/hosts.md)")
    p.add_argument("--out", help="folder for the run's scenario copy and credentials (default plan-<run-id>)")
    p.add_argument("--rerun-url", help="Rerun gRPC URL every node streams to (default: none)")
    p.add_argument("--tls", action="store_true", help="mutual TLS between hosts as well as logins")
    p.add_argument("--insecure", action="store_true", help="no credentials at all")
    p.set_defaults(func=cmd_plan)


def cmd_act(args: argparse.Namespace) -> int:
    from tasknet.deploy.cli.remote import ControlError, act

    params = {a.field: getattr(args, a.field) for a in FAULT_KINDS[args.command].arguments if a.field != "peer"}
    try:
        print(act(args.run, args.command, args.node, getattr(args, "peer", None), **params))
    except ControlError as exc:
        raise CliError(str(exc)) from None
    return 0


def cmd_hold(args: argparse.Namespace) -> int:
    from tasknet.deploy.cli.remote import ControlError, hold

    try:
        print(hold(args.run, args.tick))
    except ControlError as exc:
        raise CliError(str(exc)) from None
    return 0


def one_run(positional: str | None, option: str | None) -> str | None:
    """RUN given as an argument or as --run (every command that addresses a run takes both), not two."""
    if positional and option and positional != option:
        raise CliError(f"the run is named twice ({positional!r} and --run {option!r}): give it once")
    return positional or option


def cmd_status(args: argparse.Namespace) -> int:
    from tasknet.deploy.cli.remote import ControlError, format_status, status

    try:
        st = status(one_run(args.run, args.run_option))
    except ControlError as exc:
        raise CliError(str(exc)) from None
    print(json.dumps(st, indent=2) if args.json else format_status(st))
    return 0


def _honoured(sc, hosts, source: str) -> None:
    """What a plan cannot carry out is refused, never dropped: it shapes no real link, and a planned run has no
    launcher to apply faults."""
    shaped = [link for link in hosts.links if link.rate or link.impaired]
    if shaped:
        link = shaped[0]
        raise CliError(f"{source}: links: the link {link.a}-{link.b} is shaped (rate, delay, jitter or loss); a plan "
                       "runs on a real network, which tasknet does not shape: remove its [[links]], or emulate it "
                       "with tasknet up --hosts")
    if sc.faults:
        raise CliError(f"{sc.source}: faults: a planned run has no launcher to apply its {len(sc.faults)} "
                       "scripted fault(s); remove [[faults]], or run it with tasknet up")
    if any(hosts.addresses.get(h) and ipaddress.ip_address(hosts.addresses[h]).is_loopback for h in hosts.names) \
            and len(hosts.names) > 1:
        raise CliError(f"{source}: a loopback address names no other host; give each host its network address")


def cmd_plan(args: argparse.Namespace) -> int:
    """Write the run's scenario and credentials to --out; print each host's commands."""
    from tasknet.bus.access import CONTROL, OBSERVER, RECORDER, ROUTER, access_control
    from tasknet.bus.keys import Keys
    from tasknet.bus.session import lease_ms
    from tasknet.deploy.hosts.placement import HostsError, hosts_option
    from tasknet.deploy.launch.cluster import new_run_id
    from tasknet.deploy.launch.credentials import make_credentials
    from tasknet.deploy.launch.plan import RunArgs, format_plan, host_commands
    from tasknet.deploy.launch.topology import node_names, sensor_neighbours

    sc = _load(args.scenario)
    if args.tls and args.insecure:
        raise CliError("--tls: not with --insecure")
    try:
        hosts = hosts_option(args.hosts, sc)
    except HostsError as exc:
        raise CliError(str(exc)) from None
    missing = [h for h in hosts.names if h not in hosts.addresses]
    if len(hosts.names) > 1 and missing:
        raise CliError(f"--hosts: host {missing[0]} has no address (real hosts need `address = \"...\"` in the "
                       "hosts file; --hosts N is for the emulation: tasknet up --hosts N)")
    check_rerun_url(args.rerun_url)
    _honoured(sc, hosts, args.hosts)
    run_id = new_run_id(sc)
    out = _out_dir(args.out or f"plan-{run_id}", sc.name, replaces=())   # (never over a run, nor its credentials)
    shutil.copyfile(sc.source, out / "scenario.toml")
    creds = None
    if not args.insecure:
        roles = node_names(sc) + [RECORDER, CONTROL, OBSERVER, ROUTER]
        acl = access_control(Keys(run_id), roles, sensor_neighbours(sc), sc.L, by="usernames")
        creds = make_credentials(out / "credentials", run_id, roles, acl)
    (out / "hosts.json").write_text(json.dumps(hosts.as_dict(), indent=2))
    # what `tasknet report DIR` needs to merge the records gathered here after the run
    (out / "run.json").write_text(json.dumps({
        "run_id": run_id, "planned": True, "topology": "router", "launcher_pid": None, "pids": {},
        "credentials": "credentials" if creds else None, "hosts": hosts.as_dict(), "started_at": time.time(),
        "run": 0, "seed": None, "bound": sc.bound_kind, "faults": []}, indent=2))
    run = RunArgs(Path("scenario.toml"), run_id, Path("records"), rerun_url=args.rerun_url,
                  credentials=Path("credentials") if creds else None, validated=False, expect_recorder=False)
    commands = host_commands(run, hosts, lambda _h, other: hosts.addresses[other],
                             lambda h: [hosts.addresses[h]] if h in hosts.addresses else [], args.tls,
                             lease_ms(sc.n_sensors))
    print(f"# tasknet plan: {sc.name}, run {run_id}; {hosts.summary(sc)}")
    print(f"# copy {out} to every host and run these in it (routers first); then gather every host's "
          f"records/ into one {out}/records and run `tasknet report {out}`\n")
    print(format_plan(commands, hosts))
    return 0
