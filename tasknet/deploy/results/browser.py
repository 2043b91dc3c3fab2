"""A page in headless Chromium (Debian's `chromium`), shot after it has had real time to draw.

`chromium --screenshot --virtual-time-budget=...` proved unreliable for the Rerun web viewer (its
wasm loads and compiles while virtual time runs out: 3 of 4 shots showed "Loading Application
Bundle").  So Chromium runs with a DevTools port, and after `settle_s` of wall time this asks it for
the screenshot over the DevTools protocol (one WebSocket, spoken here with the standard library).
"""

from __future__ import annotations

import base64
import json
import os
import secrets
import shutil
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path


def screenshot(url: str, png: Path, size: tuple[int, int] = (1600, 900), settle_s: float = 25.0,
               timeout_s: float = 120.0) -> Path:
    """Load url, wait settle_s, write the visible page to png."""
    profile = Path(tempfile.mkdtemp(prefix="tasknet-chromium-"))
    proc = subprocess.Popen(["chromium", "--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader",
                             "--use-angle=swiftshader", f"--window-size={size[0]},{size[1]}",
                             "--remote-debugging-port=0", f"--user-data-dir={profile}", url],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port = _devtools_port(profile, proc, timeout_s)
        time.sleep(settle_s)
        pages = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10).read())
        target = next(p for p in pages if p.get("type") == "page")
        reply = _devtools_call(target["webSocketDebuggerUrl"], "Page.captureScreenshot", {"format": "png"},
                               timeout_s)
        png.write_bytes(base64.b64decode(reply["data"]))
        return png
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)


def _devtools_port(profile: Path, proc: subprocess.Popen, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    marker = profile / "DevToolsActivePort"
    while time.monotonic() < deadline:
        if marker.exists() and marker.read_text().strip():
            return int(marker.read_text().split()[0])
        if proc.poll() is not None:
            raise RuntimeError(f"chromium exited with code {proc.returncode}")
        time.sleep(0.1)
    raise TimeoutError("chromium opened no DevTools port")


def _devtools_call(ws_url: str, method: str, params: dict, timeout_s: float) -> dict:
    """One DevTools request over a WebSocket (RFC 6455: a masked text frame out, frames back)."""
    rest = ws_url.split("://", 1)[1]
    hostport, path = rest.split("/", 1)
    host, port = hostport.rsplit(":", 1)
    with socket.create_connection((host, int(port)), timeout=timeout_s) as sock:
        key = base64.b64encode(os.urandom(16)).decode()
        sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                      f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
        buf = b""
        while b"\r\n\r\n" not in buf:
            buf += sock.recv(4096)
        head, buf = buf.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise RuntimeError(f"DevTools refused the WebSocket: {head[:80]!r}")
        ident = secrets.randbelow(1 << 30)
        _send_text(sock, json.dumps({"id": ident, "method": method, "params": params}).encode())
        while True:
            message, buf = _read_message(sock, buf)
            reply = json.loads(message)
            if reply.get("id") == ident:
                if "error" in reply:
                    raise RuntimeError(f"DevTools {method}: {reply['error']}")
                return reply["result"]


def _send_text(sock: socket.socket, data: bytes) -> None:
    mask = os.urandom(4)
    n = len(data)
    header = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
                              if n < 1 << 16 else bytes([0x80 | 127]) + struct.pack(">Q", n))
    sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))


def _read_message(sock: socket.socket, buf: bytes) -> tuple[bytes, bytes]:
    """One whole (possibly fragmented) message from the server, and what was read past it."""
    parts = []
    while True:
        buf = _fill(sock, buf, 2)
        fin, length = buf[0] & 0x80, buf[1] & 0x7F
        at = 2
        if length == 126:
            buf = _fill(sock, buf, 4)
            length, at = struct.unpack(">H", buf[2:4])[0], 4
        elif length == 127:
            buf = _fill(sock, buf, 10)
            length, at = struct.unpack(">Q", buf[2:10])[0], 10
        buf = _fill(sock, buf, at + length)
        parts.append(buf[at:at + length])
        buf = buf[at + length:]
        if fin:
            return b"".join(parts), buf


def _fill(sock: socket.socket, buf: bytes, n: int) -> bytes:
    while len(buf) < n:
        chunk = sock.recv(max(65536, n - len(buf)))
        if not chunk:
            raise ConnectionError("DevTools closed the WebSocket")
        buf += chunk
    return buf
