"""The Rerun side of `tasknet up`: a saving server, or a live hub (+ viewer) with a saver beside it."""

from __future__ import annotations

import random
import socket
import subprocess
import time
import urllib.parse
from pathlib import Path


def rerun_binary() -> Path:
    """The viewer/server binary shipped in the wheel (the `rerun` script on PATH is a wrapper)."""
    import rerun_cli

    return Path(rerun_cli.__file__).with_name("rerun")


LISTEN_PORTS_FROM = 10_000
_handed_out: set[int] = set()   # ports this process gave out: none twice, though nothing listens on it yet


def free_port() -> int:
    """A free loopback port below the kernel's ephemeral range: a port handed out by bind(0) lies inside
    it, and another process's outgoing connection could take it before our server listens (seen in
    the graph topology, where ~40 peers open links while their neighbours start).  Never the same port
    twice: the graph topology draws 33 before any is listened on (2 % of runs drew one twice)."""
    low = _ephemeral_low()
    for _ in range(200):
        port = random.randrange(LISTEN_PORTS_FROM, low)
        if port in _handed_out:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            _handed_out.add(port)
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:   # a crowded machine: any free port
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ephemeral_low() -> int:
    try:
        low = int(open("/proc/sys/net/ipv4/ip_local_port_range").read().split()[0])
    except (OSError, ValueError, IndexError):
        low = 32768
    return max(low, LISTEN_PORTS_FROM + 1000)


def wait_for_port(port: int, timeout: float, proc: subprocess.Popen | None = None) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            return False
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.02)
    return False


def grpc_url(port: int) -> str:
    return f"rerun+http://127.0.0.1:{port}/proxy"


def web_viewer_url(web_port: int, grpc_port: int) -> str:
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(grpc_url(grpc_port), safe='')}"


def server_commands(mode: str, rrd: Path, port: int, web_port: int | None = None) -> list[list[str]]:
    """The processes to start for a telemetry mode: 'save', 'viewer' or 'web' (all keep recording.rrd)."""
    binary = str(rerun_binary())
    if mode == "save":
        return [[binary, "--save", str(rrd), "--bind", "127.0.0.1", "--port", str(port)]]
    if mode == "viewer":
        hub = [binary, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)]
        return [hub, [binary, grpc_url(port)]]
    hub = [binary, "--serve-web", "--bind", "127.0.0.1", "--port", str(port), "--web-viewer-port", str(web_port)]
    return [hub]


def saver_command(rrd: Path, hub_port: int) -> list[str]:
    """A second client of a live hub that writes what the hub receives to recording.rrd."""
    return [str(rerun_binary()), grpc_url(hub_port), "--save", str(rrd)]


def native_screenshot(rrd: Path, png: Path, size: tuple[int, int] = (1600, 900)) -> None:
    """The native viewer, headless, on software Vulkan (Debian's mesa-vulkan-drivers).  The recording
    comes on stdin: opened as a file (it has a footer) it loads lazily, and the shot shows empty views.  Its
    start-up notes (software rasterizer, adapter, headless) would be drawn over the plots: RUST_LOG=error."""
    import os

    with open(rrd, "rb") as data:
        subprocess.run([str(rerun_binary()), "-", "--headless", "--screenshot-to", str(png), "--window-size",
                        f"{size[0]}x{size[1]}"], stdin=data, check=True, timeout=300, capture_output=True,
                       env={**os.environ, "WGPU_BACKEND": "vulkan", "RUST_LOG": "error"})
