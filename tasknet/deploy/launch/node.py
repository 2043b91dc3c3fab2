"""`tasknet node plant|center|sensor`: one role as its own process (started by `up`, or by hand on any host)."""

from __future__ import annotations

import argparse
import gc
import logging
import os
import sys
from pathlib import Path

import zenoh

from tasknet.bus.keys import role_name
from tasknet.bus.runtime import RoleOptions
from tasknet.bus.security import Credentials, CredentialsError
from tasknet.bus.session import CONNECT_TIMEOUT_MS, OpenInterrupted
from tasknet.deploy.launch import lifeline
from tasknet.deploy.launch.topology import enforced_roles
from tasknet.model.system import BOUND_HELP, BOUND_KINDS, load_scenario

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
EXIT_NO_LINK = 1
EXIT_INTERRUPTED = 130


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("role", choices=("plant", "center", "sensor"))
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--id", type=int, help="sensor id (1-based), for role sensor")
    p.add_argument("--connect", action="append", help=f"Zenoh endpoint to connect to (default {DEFAULT_ENDPOINT})")
    p.add_argument("--listen", action="append", help="endpoint to listen on (peer mode)")
    p.add_argument("--mode", choices=("client", "peer"), default="client", help="Zenoh mode (default client)")
    p.add_argument("--links-only", action="store_true",
                   help="peer: no gossip, links only to --connect and to whoever connects (graph topology)")
    p.add_argument("--run-id", default="default", help="run id: the Zenoh namespace and the Rerun recording id")
    p.add_argument("--run", type=int, default=0, help="Monte Carlo run index whose noise the plant draws")
    p.add_argument("--seed", type=int, help="base seed (default: the scenario's)")
    p.add_argument("--rerun-url", help="Rerun gRPC URL to stream to (default: no telemetry)")
    p.add_argument("--relay-telemetry", action="store_true",
                   help="sensor: send its Rerun rows over the bus to the launcher's recorder instead")
    p.add_argument("--records", help="directory for this process's records")
    p.add_argument("--deadline", type=float, default=10.0, help="lock-step watchdog per wait, seconds")
    p.add_argument("--grace", type=float, default=15.0,
                   help="lock-step: seconds a neighbour's token going is waited out (a freeze) before it is left out")
    p.add_argument("--expect-recorder", action="store_true", help="center: wait for the launcher's recorder too")
    p.add_argument("--validated", action="store_true", help="skip condition (8): the launcher checked it")
    p.add_argument("--period", type=float, help="realtime mode: the tick period in ms (default: lock-step)")
    p.add_argument("--rejoin", action="store_true", help="sensor: join a run already under way (a restart)")
    p.add_argument("--plan", help="the run's fault plan (plan.json in its run folder: what each role applies of the "
                                  "scripted faults, by step; model/plan.py)")
    p.add_argument("--bound", choices=BOUND_KINDS, help="center: " + BOUND_HELP)
    p.add_argument("--rejoin-at", type=int, metavar="T",
                   help="sensor, with --rejoin: rejoin at tick T as a scripted restart does (a restart at a hold)")
    p.add_argument("--left-out", default="", metavar="I,J",
                   help="with --rejoin-at: the neighbours down by live faults at that tick (1-based); J@T: J "
                        "rejoins at T too (not a seed, waited for from T)")
    p.add_argument("--hold-at", type=int, metavar="T",
                   help="lock-step: the run holds at tick T until go (the plant publishes nothing of T; bus/hold.py)")
    p.add_argument("--credentials", help="the run's credentials folder (this role's .password; with tls/ "
                                         "endpoints also ca.pem and its .pem and .key); none: an --insecure run")


def run_node(args: argparse.Namespace, fail: type[Exception]) -> int:
    from tasknet.deploy.cli.cli_args import _check_seed, check_deadline, check_endpoints, check_rerun_url, scenario_path

    sc = load_scenario(scenario_path(args.scenario), check_bounds=not args.validated)
    _check_seed(args.seed)
    check_deadline(args.deadline)
    if not 0 <= args.grace <= 600:
        raise fail(f"--grace: must be in [0, 600] seconds, got {args.grace:g}")
    check_endpoints(args.connect, "--connect")
    check_endpoints(args.listen, "--listen")
    check_rerun_url(args.rerun_url)
    if any(c in args.run_id for c in "/*$?# ") or not args.run_id:
        raise fail(f"--run-id: must be one key chunk (no / * $ ? # or spaces), got {args.run_id!r}")
    if args.role == "sensor" and (args.id is None or not 1 <= args.id <= sc.n_sensors):
        raise fail(f"node sensor: --id must be 1..{sc.n_sensors}, got {args.id}")
    if args.run < 0:
        raise fail(f"node: --run must be >= 0, got {args.run}")
    if args.period is not None and not 0 < args.period <= 60_000:
        raise fail(f"node: --period must be in (0, 60000] ms, got {args.period:g}")
    if args.relay_telemetry and (args.role != "sensor" or args.rerun_url):
        raise fail("node: --relay-telemetry is for sensors, instead of --rerun-url")
    if args.rejoin and args.role != "sensor":
        raise fail("node: --rejoin is for sensors only (the plant and the center hold the run's state)")
    plan = _fault_plan(args.plan, sc, fail)
    left_out = _left_out(args, sc, fail)
    if args.hold_at is not None and not 0 <= args.hold_at < sc.horizon:
        raise fail(f"node: --hold-at must be a tick of the run (0..{sc.horizon - 1}), got {args.hold_at}")
    if args.records is not None and (not args.records.strip() or Path(args.records).exists()
                                     and not Path(args.records).is_dir()):
        raise fail(f"node: --records: {args.records!r} is not a folder (this process writes its parts there)")
    if args.mode == "peer" and args.links_only and not (args.connect or args.listen):
        raise fail("node: --links-only with neither --connect nor --listen: it could never link with anyone")
    name = f"sensor-{args.id}" if args.role == "sensor" else args.role
    lifeline.arm()   # started by a launcher: end (SIGTERM, records kept) when it dies
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(message)s")
    opts = RoleOptions(run_id=args.run_id, connect=_connect(args),
                       mode=args.mode,
                       listen=args.listen, links_only=args.links_only, rerun_url=args.rerun_url,
                       records=Path(args.records) if args.records else None, deadline_s=args.deadline,
                       grace_s=args.grace,
                       run=args.run, seed=args.seed, period_s=args.period / 1000 if args.period else None,
                       rejoin=args.rejoin, bound=args.bound or sc.bound_kind, plan=plan, hold_at=args.hold_at,
                       rejoin_at=args.rejoin_at, left_out=left_out,
                       credentials=_credentials(args, name, fail), relay_telemetry=args.relay_telemetry,
                       link_roles=enforced_roles(sc, role_name(args.role, args.id)) if args.links_only else None)
    logging.getLogger("tasknet").info("%s: joining run %s at %s (giving up after %d s)", name, args.run_id,
                                      ", ".join(_connect(args) or args.listen or []), CONNECT_TIMEOUT_MS // 1000)
    profile_dir = os.environ.get("TASKNET_PROFILE")   # a directory: cProfile each role into <name>.prof
    try:
        if profile_dir:
            import cProfile

            with cProfile.Profile() as prof:
                code = _run_role(args, sc, opts)
            prof.dump_stats(str(Path(profile_dir) / f"{name}.prof"))
        else:
            code = _run_role(args, sc, opts)
    except OpenInterrupted:   # SIGINT / SIGTERM before it joined (a connect that cannot succeed yet)
        print(f"tasknet node {name}: stopped before it joined the run", file=sys.stderr)
        code = EXIT_INTERRUPTED
    except zenoh.ZError as exc:   # no link to the run (router gone, wrong endpoint): one line, exit 1
        hint = " (is the run up, and are these its credentials? a link with others is refused)" \
            if args.credentials else ""
        print(f"tasknet node {name}: error: cannot join the run: {str(exc).split(' at ')[0]}{hint}", file=sys.stderr)
        code = EXIT_NO_LINK
    # Everything is closed and flushed by now.  Leave without interpreter finalization: it restores
    # default signal handlers (a SIGTERM then kills with -15) and can abort inside pyo3.
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _left_out(args: argparse.Namespace, sc, fail: type[Exception]) -> dict[int, int | None]:
    """--rejoin-at T (with --rejoin) and --left-out I,J@T checked: sensors of the scenario, a tick of the run."""
    if args.rejoin_at is None:
        if args.left_out:
            raise fail("node: --left-out is for --rejoin-at only")
        return {}
    if not args.rejoin or not 0 < args.rejoin_at < sc.horizon:
        raise fail(f"node: --rejoin-at needs --rejoin and a tick of the run (1..{sc.horizon - 1}), "
                   f"got {args.rejoin_at}")
    out: dict[int, int | None] = {}
    for item in filter(None, (j.strip() for j in args.left_out.split(","))):
        sensor, _, back = item.partition("@")
        try:
            j, tick = int(sensor), int(back) if back else None
        except ValueError:
            raise fail(f"node: --left-out: sensor ids (each maybe @ the tick it is back at) separated by commas, "
                       f"got {args.left_out!r}") from None
        if not 1 <= j <= sc.n_sensors or (tick is not None and not 0 < tick < sc.horizon):
            raise fail(f"node: --left-out: sensors are 1..{sc.n_sensors}, ticks 1..{sc.horizon - 1}, got "
                       f"{args.left_out!r}")
        out[j] = tick
    return out


def _fault_plan(path: str | None, sc, fail: type[Exception]):
    """--plan FILE: the run's fault plan, read as the untrusted file it is and checked against the scenario (its
    sensors, links and ticks), before any session opens; none: no scripted fault."""
    from tasknet.deploy.results.files import FileError, read_json
    from tasknet.model.plan import EMPTY, FaultPlan, FaultPlanError

    if path is None:
        return EMPTY
    try:
        return FaultPlan.from_json(read_json(path, "fault plan"), sc)
    except FileError as exc:
        raise fail(f"node: --plan: {exc}") from None
    except FaultPlanError as exc:
        raise fail(f"node: --plan: {path}: {exc}") from None


def _credentials(args: argparse.Namespace, name: str, fail: type[Exception]) -> Path | None:
    """The credentials folder, checked before any session opens: a missing file is one line, exit 2."""
    if args.credentials is None:
        return None
    if not args.credentials.strip() or "\x00" in args.credentials:
        raise fail(f"node {name}: --credentials: {args.credentials!r} is not a folder")
    folder = Path(args.credentials)
    try:
        Credentials.for_node(folder, role_name(args.role, args.id), args.mode,
                             _connect(args) + (args.listen or [])).check()
    except CredentialsError as exc:
        raise fail(f"node {name}: {exc}") from None
    return folder


def _connect(args: argparse.Namespace) -> list[str]:
    return args.connect or ([] if args.links_only else [DEFAULT_ENDPOINT])


def _run_role(args: argparse.Namespace, sc, opts: RoleOptions) -> int:
    # The launcher froze its own heap before forking (deploy/launch/forked.py); what this role has built since
    # (its scenario: ~12 000 objects for the paper's; everything in a fresh interpreter: ~84 000) lives as
    # long as the role too, so the collector need not walk it (paper cluster, 3 alternating rounds: 62 -> 69
    # ticks/s)
    gc.freeze()
    if args.role == "plant":
        from tasknet.plant.process import run_plant

        return run_plant(sc, opts)
    if args.role == "center":
        from tasknet.bus.keys import role_name
        from tasknet.center.process import run_center

        expect = {"plant"} | {role_name("sensor", i + 1) for i in range(sc.n_sensors)}
        if args.expect_recorder:
            expect.add("recorder")
        return run_center(sc, opts, expect)
    from tasknet.agents.process import run_sensor

    return run_sensor(sc, opts, args.id)
