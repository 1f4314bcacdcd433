"""Connectivity stage: lossless coding of the triangle list.

PLACEHOLDER simple coding (to be replaced by a real connectivity coder):
int32 faces compressed with lzma; vertex order unchanged.
"""

from __future__ import annotations

import lzma
import struct

import numpy as np

from .errors import ContainerError


def encode(faces, n_vertices):
    """Code ``faces``; return ``(payload, order)`` where ``order[k]`` is the input index of decoded vertex ``k``."""
    F = np.ascontiguousarray(faces, dtype="<i4")
    payload = struct.pack("<II", int(n_vertices), len(F)) + lzma.compress(F.tobytes())
    return payload, np.arange(n_vertices, dtype=np.int64)


def decode(payload):
    """Inverse of :func:`encode`: return ``(faces, n_vertices)``."""
    if len(payload) < 8:
        raise ContainerError("connectivity section is truncated")
    n, m = struct.unpack_from("<II", payload)
    try:
        raw = lzma.decompress(payload[8:])
    except lzma.LZMAError:
        raise ContainerError("connectivity section is corrupted") from None
    if len(raw) != 12 * m:
        raise ContainerError("connectivity section is corrupted")
    F = np.frombuffer(raw, dtype="<i4").reshape(m, 3).astype(np.int64)
    if m and (F.min() < 0 or F.max() >= n):
        raise ContainerError("connectivity section is corrupted")
    return F, n
