"""The byte relay between namespaces (deploy/hosts/relay.py), as a real process on loopback sockets."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys


def _start_relay(sock_path, port: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "tasknet.deploy.hosts.relay", "--forward",
                             f"unix:{sock_path}=tcp:127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "relay ready"
    return proc


def test_the_relay_copies_both_ways_and_stops_quietly_with_a_connection_open(tmp_path):
    # CI of 0a77895: relay-a.log held a traceback -- stopped with a connection open, Python 3.11's stream
    # server logged the cancelled handler's CancelledError
    far = socket.create_server(("127.0.0.1", 0))
    sock_path = tmp_path / "r.sock"
    relay = _start_relay(sock_path, far.getsockname()[1])
    try:
        near = socket.socket(socket.AF_UNIX)
        near.settimeout(5)
        near.connect(str(sock_path))
        near.sendall(b"tick")
        far.settimeout(5)
        conn, _ = far.accept()
        conn.settimeout(5)
        assert conn.recv(16) == b"tick"
        conn.sendall(b"tock")
        assert near.recv(16) == b"tock"
        relay.send_signal(signal.SIGTERM)
        _, err = relay.communicate(timeout=10)
        assert relay.returncode == 0
        assert "Traceback" not in err and "ERROR" not in err, err
        assert conn.recv(16) == b""   # the relay closed its side as it stopped
    finally:
        if relay.poll() is None:
            relay.kill()
        far.close()


def test_a_bad_forward_is_one_line_and_exit_2():
    done = subprocess.run([sys.executable, "-m", "tasknet.deploy.hosts.relay", "--forward", "tcp:nohost"],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "use tcp:HOST:PORT or unix:PATH" in done.stderr, done.stderr
