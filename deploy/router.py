"""A Zenoh router as its own process: `python -m tasknet.deploy.router --listen tcp/127.0.0.1:PORT`."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from pathlib import Path

import zenoh

from tasknet.bus.access import ROUTER
from tasknet.bus.security import Credentials, uses_tls
from tasknet.bus.session import ROUTER_LEASE_MS, StopFlag, zenoh_config
from tasknet.deploy import lifeline

CLOSE_TIMEOUT_S = 2.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="tasknet's Zenoh router")
    parser.add_argument("--listen", action="append", required=True, help="endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--connect", action="append", default=[],
                        help="another host's router to link to (emulated or real hosts, deploy/plan.py)")
    parser.add_argument("--lease", type=int, help=f"lease of its links, ms (default {ROUTER_LEASE_MS})")
    parser.add_argument("--credentials", help="the run's credentials folder (TLS, logins, access control)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(levelname)s %(message)s")
    stop = StopFlag()
    lifeline.arm()   # started by a launcher: end with it
    # linked to other routers: it logs in to them as `router` (they know each other by that login)
    # (its nodes may reach it over plain TCP on loopback while other routers use TLS: a mix is fine here)
    creds = Credentials(Path(args.credentials), ROUTER, tls=any(uses_tls([ep]) for ep in args.listen + args.connect),
                        login=bool(args.connect)) if args.credentials else None
    session = zenoh.open(zenoh_config("router", listen=args.listen, connect=args.connect, lease=args.lease,
                                      credentials=creds))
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
