"""The bare tick with a start barrier: the floor at sizes where a fixed settle time is not enough.

The same tick as `../shared/tools/tick_skeleton.py` (router topology; per tick t, L = 1: the center
sends tick(t) and u(t), the plant y_i(t + 1) after u(t), sensor i its iterate once it holds y_i(t)
and tick(t), then waits for its neighbours' and, as s(t) = sensor 1, sends its final to the
center; 40-byte payloads, no decoding, maths or records; every role a fresh interpreter with its
own Zenoh session).  The shared script starts the tick 6 s after the last role was spawned; at
N = 300 most sensors have not declared their subscribers by then (300 interpreters importing Zenoh
on 2 cores take ~40 s), a start-up message is lost and a FIFO `recv` blocks for good.  Here every
role declares a liveliness token after its subscribers, the center waits for all of them and
sends `go`, and only then the tick starts: the same messages, no settle time.

    python -m bench.skeleton --scenario scenarios/paper-n300.toml [--handler fifo|callback|mailbox] [--ticks 100]

prints one JSON line: ticks/s, the start-up seconds, and how busy the cores were meanwhile.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
import tomllib
from collections import deque

START_TIMEOUT_S = 600.0
PAYLOAD = b"x" * 40


def neighbour_lists(path: str) -> dict[int, list[int]]:
    """Sensor id -> its neighbours' ids, from a scenario's [[sensors]] ids and graph edges."""
    with open(path, "rb") as f:
        sc = tomllib.load(f)
    ids: set[int] = set()
    for group in sc["sensors"]:
        ids.update(range(group["ids"][0], group["ids"][1] + 1) if "ids" in group else [group["id"]])
    nbrs: dict[int, list[int]] = {i: [] for i in sorted(ids)}
    for a, b in sc["graph"]["edges"]:
        nbrs[a].append(b)
        nbrs[b].append(a)
    return nbrs


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Inbox:
    """Wait for expected keys: on one FIFO channel per subscription, on one queue fed by callbacks (each
    with its Python thread), or the cluster's way (`mailbox`, bus/session.Mailbox: direct callbacks on
    Zenoh's receiving thread into one deque, one wake-up armed for the number of keys still awaited)."""

    def __init__(self, session: object, handler: str) -> None:
        import zenoh

        self.zenoh, self.session, self.handler = zenoh, session, handler
        self.channels: dict[str, object] = {}
        self.queue: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.have: set[str] = set()
        self.keep: list[object] = []
        self.samples: deque[object] = deque()
        self.need = 1
        # (made only when used: a Callback that no subscriber took kept the process from exiting)
        self.direct = zenoh.handlers.Callback(self._deliver, indirect=False) if handler == "mailbox" else None

    def _deliver(self, sample: object) -> None:
        self.samples.append(sample)
        self.need -= 1
        if self.need == 0:
            self.queue.put("")

    def close(self) -> None:
        """Undeclare first: a session left with direct callbacks hung the process at its exit."""
        for sub in [*self.keep, *self.channels.values()]:
            sub.undeclare()

    def subscribe(self, pattern: str) -> None:
        if self.handler == "fifo":
            self.channels[pattern] = self.session.declare_subscriber(pattern, self.zenoh.handlers.FifoChannel(256))
        elif self.handler == "mailbox":
            self.keep.append(self.session.declare_subscriber(pattern, self.direct))
        else:
            self.keep.append(self.session.declare_subscriber(pattern, lambda smp: self.queue.put(str(smp.key_expr))))

    def wait_for(self, expected: dict[str, str]) -> None:
        """expected: key -> the pattern it was subscribed with."""
        if self.handler == "fifo":
            for key, pattern in expected.items():
                got = str(self.channels[pattern].recv().key_expr)
                if got != key:
                    raise RuntimeError(f"expected {key}, got {got}")
            return
        if self.handler == "mailbox":
            while not set(expected) <= self.have:
                if not self.samples:
                    self.need = len(set(expected) - self.have)
                    if not self.samples:
                        self.queue.get(timeout=60)
                while self.samples:
                    self.have.add(str(self.samples.popleft().key_expr))
            self.have.difference_update(expected)
            return
        while not set(expected) <= self.have:
            self.have.add(self.queue.get(timeout=60))
        self.have.difference_update(expected)


def role_main(a: argparse.Namespace) -> None:
    import zenoh

    nbrs = neighbour_lists(a.scenario)
    endpoint = {"endpoints": [f"tcp/127.0.0.1:{a.port}"]}
    conf = {"mode": "router" if a.role == "router" else "client",
            "listen" if a.role == "router" else "connect": endpoint,
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
    s = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
    if a.role == "router":
        sys.stdin.read()   # until the launcher closes its end
        s.close()
        return

    def put(key: str) -> None:
        s.put(key, PAYLOAD, congestion_control=zenoh.CongestionControl.BLOCK)

    box = _Inbox(s, a.handler)
    go = threading.Event()
    me = f"sensor{a.id}" if a.role == "sensor" else a.role
    i = a.id
    if a.role == "plant":
        box.subscribe("c/u/*")
    elif a.role == "center":
        box.subscribe("n/1/est/*/1")
    else:
        box.subscribe(f"p/{i}/y/*")
        box.subscribe("c/tick/*")
        for j in nbrs[i]:
            box.subscribe(f"n/{j}/est/*/0")
    if a.role == "center":
        expected = {"plant"} | {f"sensor{k}" for k in nbrs}
        ready: set[str] = set()
        all_ready = threading.Event()

        def on_token(smp: zenoh.Sample) -> None:
            if smp.kind == zenoh.SampleKind.PUT:
                ready.add(str(smp.key_expr).rsplit("/", 1)[1])
                if ready >= expected:
                    all_ready.set()

        box.keep.append(s.liveliness().declare_subscriber("sk/ready/*", on_token, history=True))
        if not all_ready.wait(START_TIMEOUT_S):
            raise SystemExit(f"skeleton: {len(expected - ready)} roles not ready after {START_TIMEOUT_S:.0f} s")
        # a token came over the same link after its subscribers: the router has routed them already
        put("sk/go")
        print("go", flush=True)
        t0 = time.perf_counter()
        for t in range(a.ticks):
            put(f"c/tick/{t}")
            put(f"c/u/{t}")
            box.wait_for({f"n/1/est/{t + 1}/1": "n/1/est/*/1"})
        print(json.dumps({"ticks_per_s": round(a.ticks / (time.perf_counter() - t0), 2)}), flush=True)
        box.close()
        return
    box.keep.append(s.declare_subscriber("sk/go", lambda _smp: go.set()))
    box.keep.append(s.liveliness().declare_token(f"sk/ready/{me}"))
    if not go.wait(START_TIMEOUT_S):
        raise SystemExit(f"skeleton: {me} had no go")
    if a.role == "plant":
        for t in range(a.ticks):
            for k in nbrs:
                put(f"p/{k}/y/{t}")
            box.wait_for({f"c/u/{t}": "c/u/*"})
    else:
        for t in range(a.ticks):
            box.wait_for({f"p/{i}/y/{t}": f"p/{i}/y/*", f"c/tick/{t}": "c/tick/*"})
            put(f"n/{i}/est/{t + 1}/0")
            box.wait_for({f"n/{j}/est/{t + 1}/0": f"n/{j}/est/*/0" for j in nbrs[i]})
            if i == 1:
                put(f"n/1/est/{t + 1}/1")
    time.sleep(1.0)   # the last messages leave before the session closes
    box.close()
    s.close()


def _busy_s() -> float:
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return sum(v[:3]) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", required=True)
    p.add_argument("--handler", choices=["callback", "fifo", "mailbox"], default="fifo")
    p.add_argument("--ticks", type=int, default=100)
    p.add_argument("--role", help=argparse.SUPPRESS)
    p.add_argument("--id", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.role:
        role_main(a)
        return
    nbrs = neighbour_lists(a.scenario)
    common = [sys.executable, os.path.abspath(__file__), "--scenario", a.scenario, "--handler", a.handler,
              "--ticks", str(a.ticks), "--port", str(_free_port())]
    started = time.monotonic()
    router = subprocess.Popen(common + ["--role", "router"], stdin=subprocess.PIPE)
    time.sleep(0.5)
    center = subprocess.Popen(common + ["--role", "center"], stdout=subprocess.PIPE, text=True)
    procs = [subprocess.Popen(common + ["--role", "plant"])]
    procs += [subprocess.Popen(common + ["--role", "sensor", "--id", str(i)]) for i in nbrs]
    try:
        went = center.stdout.readline()   # "go": the tick starts
        c0, w0 = _busy_s(), time.monotonic()
        line = center.stdout.readline()   # the result: the tick ran
        c1, w1 = _busy_s(), time.monotonic()
        center.wait(timeout=60)
    finally:
        for proc in [center, *procs]:
            if proc.poll() is None:
                proc.terminate()
        for proc in [center, *procs]:
            proc.wait(timeout=30)
        router.stdin.close()
        router.wait(timeout=30)
    if went.strip() != "go" or not line:
        raise SystemExit("skeleton: the center did not run the tick")
    res = json.loads(line)
    res.update(topology="router", handler=a.handler, sensors=len(nbrs), barrier=True,
               start_s=round(w0 - started, 1),
               cores_busy_pct=round(100 * (c1 - c0) / (w1 - w0) / os.cpu_count()))
    print(json.dumps(res))


if __name__ == "__main__":
    main()
