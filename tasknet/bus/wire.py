"""The two messages a tick sends most, est and y, each in one fixed byte layout: read without msgpack.

Each stays a msgpack map of codec's schema (any msgpack reader, Codec's general decoder included,
reads it the same), written with its fields in a fixed order, every int as a uint32 and the vector
last, as bin8 of little-endian float64:

    est  {"v": 1, "k": "est", "i": i, "t": t, "l": l, "x": x}
    y    {"v": 1, "k": "y", "i": i, "t": t, "d": [eta, t_eta, s, s_next], "h": held, "t0": t0, "y": y}

So a payload is one struct's header and the vector after it.  A sensor decodes ~4.5 of these a
tick on caches its 32 neighbour processes have just emptied; unpacking a map into a dict, then
validating the dict, cost it 2-3x what reading the header does (docs/performance.md, "The receive path").
`read_est` / `read_y` give the fields of a payload in this layout, or None for anything else (a null
message, a held y without a decision, a vector too long for bin8, garbage), which bus/codec.py
decodes the general way; either way it applies the same checks.
"""

from __future__ import annotations

import struct
from math import isfinite

import numpy as np

U32_MAX = 2 ** 32 - 1
VECTOR_MAX = 255 // 8   # floats in a bin8

# the constant bytes between the fields: map header, keys, and the type byte of the value after each key
EST_OPEN, EST_T, EST_L, EST_X = b"\x86\xa1v\x01\xa1k\xa3est\xa1i\xce", b"\xa1t\xce", b"\xa1l\xce", b"\xa1x\xc4"
EST_HEAD = struct.Struct(">13sI3sI3sI3sB")
Y_OPEN, Y_T, Y_D, Y_INT, Y_H, Y_T0, Y_Y = (b"\x88\xa1v\x01\xa1k\xa1y\xa1i\xce", b"\xa1t\xce", b"\xa1d\x94\xce",
                                          b"\xce", b"\xa1h", b"\xa2t0\xcb", b"\xa1y\xc4")
Y_HEAD = struct.Struct(">11sI3sI4sI1sI1sI1sI2sB4sd3sB")
_BOOL = {0xc2: False, 0xc3: True}   # msgpack's false and true
_VECTORS = [struct.Struct(f"<{k}d") for k in range(VECTOR_MAX + 1)]


def _ids_fit(*ids: int) -> bool:
    for v in ids:   # (a loop, not all() of a generator: compiled, that allocates at every message sent)
        if type(v) is not int or not 0 <= v <= U32_MAX:
            return False
    return True


def est_bytes(i: int, t: int, l: int, x: np.ndarray) -> bytes | None:
    """xbar_{i,l}(t) in the est layout; None if it does not fit one (the caller packs it the general way)."""
    raw = np.ascontiguousarray(x, dtype="<f8").tobytes()
    if len(raw) > 8 * VECTOR_MAX or not _ids_fit(i, t, l):
        return None
    return EST_HEAD.pack(EST_OPEN, i, EST_T, t, EST_L, l, EST_X, len(raw)) + raw


def read_est(payload: bytes, n: int) -> tuple[int, int, int] | None:
    """(i, t, l) of an est payload in this layout carrying n floats, all finite; else None."""
    if len(payload) != EST_HEAD.size + 8 * n:
        return None
    opening, i, key_t, t, key_l, l, key_x, size = EST_HEAD.unpack_from(payload)
    if opening != EST_OPEN or key_t != EST_T or key_l != EST_L or key_x != EST_X or size != 8 * n \
            or not _finite(payload, EST_HEAD.size, n):
        return None
    return i, t, l


def y_bytes(i: int, t: int, y: np.ndarray, decision: list[int] | tuple[int, ...] | None, t0: float,
            held: bool) -> bytes | None:
    """y_i(t) with tick(t) in the y layout; None if it has no decision of four ints or does not fit."""
    raw = np.ascontiguousarray(y, dtype="<f8").tobytes()
    if decision is None or len(decision) != 4 or len(raw) > 8 * VECTOR_MAX or not _ids_fit(i, t, *decision) \
            or type(t0) is not float or type(held) is not bool:
        return None
    eta, t_eta, s, s_next = decision
    return Y_HEAD.pack(Y_OPEN, i, Y_T, t, Y_D, eta, Y_INT, t_eta, Y_INT, s, Y_INT, s_next,
                       Y_H, 0xc3 if held else 0xc2, Y_T0, t0, Y_Y, len(raw)) + raw


def read_y(payload: bytes) -> tuple[int, int, int, int, int, int, bool, float, int] | None:
    """(i, t, eta, t_eta, s, s_next, held, t0, m) of a y payload in this layout carrying m floats, all
    finite; else None."""
    if len(payload) < Y_HEAD.size or not payload.startswith(Y_OPEN):
        return None
    (_, i, key_t, t, key_d, eta, int1, t_eta, int2, s, int3, s_next,
     key_h, h, key_t0, t0, key_y, size) = Y_HEAD.unpack_from(payload)
    m = size // 8
    held = _BOOL.get(h)
    if key_t != Y_T or key_d != Y_D or int1 != Y_INT or int2 != Y_INT or int3 != Y_INT or key_h != Y_H \
            or held is None or key_t0 != Y_T0 or key_y != Y_Y or size != 8 * m \
            or len(payload) != Y_HEAD.size + size or not _finite(payload, Y_HEAD.size, m):
        return None
    return i, t, eta, t_eta, s, s_next, held, t0, m


def _finite(payload: bytes, offset: int, count: int) -> bool:
    return all(map(isfinite, _VECTORS[count].unpack_from(payload, offset)))
