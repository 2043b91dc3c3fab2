"""A Zenoh router as its own process: `python -m tasknet.deploy.launch.router --listen tcp/127.0.0.1:PORT`."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from pathlib import Path

import zenoh

from tasknet.bus.access import ROUTER
from tasknet.bus.security import Credentials, CredentialsError, uses_tls
from tasknet.bus.session import ROUTER_LEASE_MS, OpenInterrupted, StopFlag, open_session, zenoh_config
from tasknet.deploy.launch import lifeline

CLOSE_TIMEOUT_S = 2.0
MIN_LEASE_MS, MAX_LEASE_MS = 100, 600_000


def build_parser() -> argparse.ArgumentParser:
    from tasknet.deploy.cli.cli_args import _Parser

    parser = _Parser(prog="tasknet router", description="tasknet's Zenoh router (one per host: "
                                     "tasknet plan prints its command line)")
    parser.add_argument("--listen", action="append", required=True, help="endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--connect", action="append", default=[],
                        help="another host's router to link to (emulated or real hosts, deploy/launch/plan.py)")
    parser.add_argument("--lease", type=int, help=f"lease of its links, ms (default {ROUTER_LEASE_MS}; "
                                                  f"{MIN_LEASE_MS}..{MAX_LEASE_MS})")
    parser.add_argument("--credentials", help="the run's credentials folder (TLS, logins, access control)")
    return parser


def _checked(argv: list[str] | None) -> tuple[argparse.Namespace, Credentials | None]:
    """The arguments, each checked (CliError: one line) before any session opens."""
    from tasknet.deploy.cli.cli_args import CliError, check_endpoints

    args = build_parser().parse_args(argv)   # (a bad option: CliError, one line)
    check_endpoints(args.listen, "--listen")
    check_endpoints(args.connect, "--connect")
    if args.lease is not None and not MIN_LEASE_MS <= args.lease <= MAX_LEASE_MS:
        raise CliError(f"--lease: must be in {MIN_LEASE_MS}..{MAX_LEASE_MS} ms, got {args.lease}")
    creds = None
    if args.credentials is not None:
        folder = Path(args.credentials)
        if not folder.is_dir():
            raise CliError(f"--credentials: {args.credentials!r} is not a folder")
        # linked to other routers: it logs in to them as `router` (they know each other by that login)
        # (its nodes may reach it over plain TCP on loopback while other routers use TLS: a mix is fine here)
        creds = Credentials(folder, ROUTER, tls=any(uses_tls([ep]) for ep in args.listen + args.connect),
                            login=bool(args.connect))
        try:
            creds.check()
        except CredentialsError as exc:
            raise CliError(str(exc)) from None
    return args, creds


def main(argv: list[str] | None = None) -> int:
    from tasknet.deploy.cli.cli_args import CliError

    try:
        args, creds = _checked(argv)
    except CliError as exc:
        said = str(exc)
        print(f"tasknet: error: {said if said.startswith('tasknet router') else f'tasknet router: {said}'}",
              file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(levelname)s %(message)s")
    stop = StopFlag()
    lifeline.arm()   # started by a launcher: end with it
    try:
        session = open_session(zenoh_config("router", listen=args.listen, connect=args.connect, lease=args.lease,
                                            credentials=creds), stop.is_set)
    except OpenInterrupted:   # (its open goes on in a daemon thread: leave without interpreter finalization)
        print("tasknet router: stopped before it was listening", file=sys.stderr)
        sys.stderr.flush()
        os._exit(130)
    except (zenoh.ZError, CredentialsError) as exc:   # (an address not on this host, a port in use, ...)
        print(f"tasknet router: error: cannot listen on {', '.join(args.listen)}: "
              f"{str(exc).split(' at ')[0].splitlines()[0][:200]}", file=sys.stderr)
        return 1
    logging.info("router listening on %s%s", ", ".join(args.listen),
                 f", linking to {', '.join(args.connect)}" if args.connect else "")
    try:
        while not stop.wait(0.5):
            pass
    finally:
        # a router with access control whose clients all died at once (its launcher was killed) was
        # seen to hang in close() for good: it holds no records, so close with a bound and leave
        closer = threading.Thread(target=session.close, daemon=True)
        closer.start()
        closer.join(CLOSE_TIMEOUT_S)
        logging.info("router stopped" if not closer.is_alive() else
                     f"router stopped (its session did not close within {CLOSE_TIMEOUT_S:g} s)")
        logging.shutdown()
        os._exit(0)   # no interpreter finalization: pyo3 can hang or abort there


if __name__ == "__main__":
    sys.exit(main())
