"""LEB128 varints and zigzag mapping: the small integer tables of the container sections."""

from __future__ import annotations

import numpy as np

from .errors import ContainerError


def zigzag(values):
    """Map signed to unsigned integers, small magnitudes to small codes: 0, -1, 1, -2 → 0, 1, 2, 3.

    Examples
    --------
    >>> zigzag(np.array([0, -1, 1, -2])).tolist()
    [0, 1, 2, 3]
    """
    x = np.asarray(values, dtype=np.int64)
    return ((x << 1) ^ (x >> 63)).astype(np.uint64)


def unzigzag(codes):
    """Inverse of :func:`zigzag`."""
    z = np.asarray(codes, dtype=np.uint64)
    return ((z >> np.uint64(1)).astype(np.int64)) ^ -((z & np.uint64(1)).astype(np.int64))


def pack(values):
    """Unsigned integers as LEB128 varints (7 bits a byte, high bit = more follows).

    Examples
    --------
    >>> pack([1, 300]).hex()
    '01ac02'
    """
    out = bytearray()
    for v in (int(x) for x in values):
        if v < 0:
            raise ValueError("varints are unsigned")
        while True:
            byte = v & 0x7F
            v >>= 7
            out.append(byte | (0x80 if v else 0))
            if not v:
                break
    return bytes(out)


def unpack(payload, count, what="table"):
    """Exactly ``count`` varints filling ``payload``; :class:`ContainerError` otherwise.

    Examples
    --------
    >>> unpack(bytes.fromhex("01ac02"), 2).tolist()
    [1, 300]
    """
    values, v, shift = [], 0, 0
    for byte in payload:
        v |= (byte & 0x7F) << shift
        shift += 7
        if shift > 63:
            raise ContainerError(f"{what} is corrupted (varint too long)")
        if not byte & 0x80:
            values.append(v)
            v, shift = 0, 0
    if len(values) != count or shift:
        raise ContainerError(f"{what} is corrupted")
    return np.array(values, dtype=np.uint64)
