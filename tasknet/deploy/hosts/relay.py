"""Byte relays between network namespaces, over Unix sockets (which every namespace sees).

`python -m tasknet.deploy.hosts.relay --forward tcp:127.0.0.1:9000=unix:/run/x.sock ...`: accept on the left side,
connect to the right, copy both ways.  Emulated hosts use two halves for each bridge, one in each
namespace: the launcher reaches h1's router (root 127.0.0.1:Q -> socket -> h1's 127.0.0.1:7447), and
every host's nodes reach the Rerun server (their 127.0.0.1:P -> socket -> root's 127.0.0.1:P).  The
bytes are passed as they are (TLS included), so no namespace needs a route to another.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import signal
import sys

from tasknet.deploy.launch import lifeline

CHUNK = 1 << 16

log = logging.getLogger("tasknet.relay")


def parse_side(text: str) -> tuple[str, str, int]:
    """'tcp:HOST:PORT' or 'unix:PATH' -> (kind, host or path, port)."""
    kind, _, rest = text.partition(":")
    if kind == "unix" and rest:
        return kind, rest, 0
    host, _, port = rest.rpartition(":")
    if kind == "tcp" and host and port.isdigit():
        return kind, host, int(port)
    raise ValueError(f"{text!r}: use tcp:HOST:PORT or unix:PATH")


async def _open(side: tuple[str, str, int]):
    kind, where, port = side
    if kind == "unix":
        return await asyncio.open_unix_connection(where)
    return await asyncio.open_connection(where, port)


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(CHUNK):
            writer.write(data)
            await writer.drain()
    except (ConnectionError, OSError):
        pass
    finally:
        with contextlib.suppress(Exception):
            writer.close()


async def _serve(listen: tuple[str, str, int], target: tuple[str, str, int]):
    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            far_reader, far_writer = await _open(target)
        except OSError as exc:
            log.warning("relay to %s: %s", target[1], exc)
            writer.close()
            return
        except asyncio.CancelledError:
            writer.close()
            return
        try:
            await asyncio.gather(_pipe(reader, far_writer), _pipe(far_reader, writer))
        except asyncio.CancelledError:
            # the relay stops with connections open: end them here, for Python 3.11's stream server asks a
            # cancelled handler for its exception and logs the CancelledError as a traceback
            for w in (writer, far_writer):
                with contextlib.suppress(Exception):
                    w.close()

    kind, where, port = listen
    if kind == "unix":
        with contextlib.suppress(FileNotFoundError):
            os.unlink(where)
        return await asyncio.start_unix_server(handle, where)
    return await asyncio.start_server(handle, where, port)


async def _main(forwards: list[tuple[tuple[str, str, int], tuple[str, str, int]]]) -> None:
    servers = [await _serve(a, b) for a, b in forwards]
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    print("relay ready", flush=True)
    await stop.wait()
    for server in servers:
        server.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="tasknet's byte relay between namespaces")
    parser.add_argument("--forward", action="append", required=True, help="LISTEN=TARGET (tcp:H:P or unix:PATH)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s relay %(levelname)s %(message)s")
    lifeline.arm()
    try:
        forwards = [tuple(parse_side(s) for s in f.split("=", 1)) for f in args.forward]
        if any(len(f) != 2 for f in forwards):
            raise ValueError("--forward: use LISTEN=TARGET")
    except ValueError as exc:
        print(f"relay: {exc}", file=sys.stderr)
        return 2
    asyncio.run(_main(forwards))
    return 0


if __name__ == "__main__":
    sys.exit(main())
