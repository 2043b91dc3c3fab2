"""`python -m tasknet.build_native`: compile the hot path (tasknet/native.py); `make native` runs it."""

from __future__ import annotations

import sys

from tasknet.native import HOT, build, native_dir


def main() -> int:
    try:
        n = build()
    except Exception as exc:   # a machine without a compiler runs the same sources interpreted
        print(f"tasknet: the compiled hot path was not built ({type(exc).__name__}: {exc}); "
              "every module runs interpreted", file=sys.stderr)
        return 1
    print(f"tasknet: compiled hot path in {native_dir()} ({n} of {len(HOT)} modules rebuilt)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
