"""`check` and `bounds` against the network's size (issue 14): N = 30, 300, 1000 (the N = 1000 scenario made
by scenarios/tools/make_sized.py), wall seconds of one command each."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.cluster import PAPER, ROOT


def _timed(*args: str) -> float:
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "tasknet.deploy", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=1800)
    if done.returncode != 0:
        raise RuntimeError(done.stderr[-400:])
    return time.perf_counter() - started


def bench_validate() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        n1000 = Path(tmp) / "paper-n1000.toml"
        made = subprocess.run([sys.executable, str(ROOT / "scenarios" / "tools" / "make_sized.py"), "1000"],
                              capture_output=True, text=True, timeout=300, check=True)
        n1000.write_text(made.stdout)
        sizes = {"30": PAPER, "300": ROOT / "scenarios" / "paper-n300.toml", "1000": n1000}
        out = {n: {"check_s": _timed("check", str(path)), "bounds_s": _timed("bounds", str(path))}
               for n, path in sizes.items()}
    out["note"] = ("wall seconds of one `tasknet check` and one `tasknet bounds`; bounds includes the tight bound "
                   "up to 8 GiB of noise maps (N = 300: ~6 GiB, most of the time), past it (N = 1000) only eq. (6)")
    return out
