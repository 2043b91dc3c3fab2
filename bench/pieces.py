"""The pieces of a sensor's tick, each timed warm and on emptied caches (`make bench`, section pieces).

In the cluster a sensor's main loop runs on caches its 32 neighbour processes have just used: the
same call costs it several times what it costs in a loop alone (docs/performance.md, "The receive path").  Here
each piece runs alone, once as a loop of calls, once with a sweep over `--sweep-kb` of memory before
every call (a 4 MiB sweep empties this VM's 1 MiB L2 and half its 8 MiB L3), so the pieces can be
compared as the cluster pays for them.  The general decoder and local_update are timed beside the
forms the sensor uses: the fixed est/y layout read by Codec._fixed (bus/wire.py) and gathered_update.

    python bench/pieces.py [--calls 3000] [--sweep-kb 4096]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import msgpack
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tasknet import native  # noqa: E402

native.install()   # measured as the roles run it: the compiled hot path, while fresh

from tasknet.bus import codec  # noqa: E402
from tasknet.bus.keys import Keys  # noqa: E402
from tasknet.model.estimator import consensus_step, gathered_update, local_update, local_update_matrix  # noqa: E402
from tasknet.model.reference import ReferenceTable  # noqa: E402
from tasknet.model.system import load_scenario  # noqa: E402

SENSOR = 7


def _map(kind: str, **fields: object) -> bytes:
    """A payload as the general msgpack map (what codec wrote before bus/wire.py's layouts)."""
    return msgpack.packb({"v": codec.VERSION, "k": kind, **fields}, use_bin_type=True)


def pieces() -> dict[str, Callable[[], object]]:
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    keys = Keys("pieces")
    dec = codec.Codec(keys, sc.n, sc.p, [int(m) for m in sc.output_dims], sc.horizon, sc.L, sc.n_stages).decode
    i = SENSOR - 1
    x = np.linspace(0.1, 0.4, sc.n)
    y = sc.C[i] @ x
    r, u_r = ReferenceTable.build(sc.references, sc.A, sc.B).lookup_one(0, 5, 0)
    M = local_update_matrix(sc.A, sc.B, sc.K, sc.G[i], sc.C[i], True)
    d = [0, 3, 1, 2]
    ke, ky = keys.est(3, 6, 0), keys.y(SENSOR, 5)
    est_fixed, est_map = codec.est_msg(3, 6, 0, x), _map("est", i=3, t=6, l=0, x=codec.vec(x))
    y_fixed, y_map = codec.y_msg(SENSOR, 5, y, d), _map("y", i=SENSOR, t=5, y=codec.vec(y), d=d)
    received = [x, x, x]
    return {
        "decode est, fixed layout": lambda: dec(ke, est_fixed),
        "decode est, general map": lambda: dec(ke, est_map),
        "decode y, fixed layout": lambda: dec(ky, y_fixed),
        "decode y, general map": lambda: dec(ky, y_map),
        "encode est": lambda: codec.est_msg(3, 6, 0, x),
        "encode y": lambda: codec.y_msg(SENSOR, 5, y, d),
        "local_update": lambda: local_update(x, y, r, u_r, True, sc.A, sc.B, sc.K, sc.G[i], sc.C[i]),
        "gathered_update": lambda: gathered_update(M, x, y, r, u_r),
        "consensus_step, 3 neighbours": lambda: consensus_step(x, received, sc.alpha),
        "nothing (a call)": lambda: None,
    }


def time_piece(call: Callable[[], object], calls: int, sweep: np.ndarray | None) -> float:
    """Mean microseconds per call; with a sweep over `sweep` before each one."""
    for _ in range(200):
        call()
    total = 0
    for _ in range(calls):
        if sweep is not None:
            sweep.sum()
        started = time.perf_counter_ns()
        call()
        total += time.perf_counter_ns() - started
    return total / calls / 1000


def run(calls: int = 3000, sweep_kb: int = 4096) -> dict:
    sweep = np.ones(sweep_kb * 1024 // 8)
    out = {}
    for name, call in pieces().items():
        out[name] = {"warm_us": round(time_piece(call, calls, None), 2),
                     "cold_us": round(time_piece(call, calls, sweep), 2)}
    return {"sweep_kb": sweep_kb, "calls": calls, "pieces": out}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=3000)
    p.add_argument("--sweep-kb", type=int, default=4096)
    a = p.parse_args()
    print(json.dumps(run(a.calls, a.sweep_kb)), flush=True)


if __name__ == "__main__":
    main()
