"""Which messages a loss fault loses: decided by the message's identity, never by when it is sent (I27).

A message of the emulated network is named by its kind, tick t, sender i and round l (bus/codec.lost_msg).  A
loss of probability p loses it when draw(salt, kind, t, i, l) < p, where the salt names the run (seed, Monte
Carlo run) and the node that applies the loss: the sender for a node's outgoing loss (every neighbour misses
the same iterate), the receiver for one link's loss.  The draw is splitmix64 of those integers, written once for
Python ints and numpy uint64 arrays alike, so a role deciding one message and the engine deciding a whole
batch of runs at once lose exactly the same messages.
"""

from __future__ import annotations

import zlib

import numpy as np

KIND_CODES = {"y": 1, "est": 2, "u": 3}   # codec.LOSSY, the only kinds a loss fault may lose
_MASK = (1 << 64) - 1
_GOLDEN, _MIX1, _MIX2 = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
_UNIT = 1.0 / (1 << 53)


def salt(seed: int, run: int, role: str, side: str) -> int:
    """The salt of the loss `role` applies to its outgoing ("out") or incoming ("in") messages in a run."""
    return zlib.crc32(f"{seed}/{run}/{role}/{side}".encode())


def _splitmix(z):
    z = (z + _GOLDEN) & _MASK
    z = ((z ^ (z >> 30)) * _MIX1) & _MASK
    z = ((z ^ (z >> 27)) * _MIX2) & _MASK
    return z ^ (z >> 31)


def draw(salt_: int | np.ndarray, kind: str, t: int, i: int | np.ndarray, l: int) -> float | np.ndarray:
    """The message's uniform draw in [0, 1): lost by a loss p when below p (salt_, i: ints or uint64 arrays)."""
    if isinstance(salt_, np.ndarray) or isinstance(i, np.ndarray):
        salt_, i = np.asarray(salt_, dtype=np.uint64), np.asarray(i, dtype=np.uint64)
    z = _splitmix(salt_ ^ ((KIND_CODES[kind] << 56) | (l << 40) | t))
    z = _splitmix(z ^ i)
    return (z >> 11) * _UNIT


def is_lost(salt_: int, loss: float, kind: str, t: int, i: int | None = None, l: int | None = None) -> bool:
    """Whether a loss of probability `loss` loses the message (kind, t, i, l) (y has no l, u neither i nor l)."""
    return loss > 0 and draw(salt_, kind, t, i or 0, l or 0) < loss
