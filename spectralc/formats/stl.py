"""STL, binary and ascii: a triangle soup (each triangle has its own three vertices).

:func:`spectralc.mesh_io.read` merges the soup into a shared-vertex mesh.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import MeshError
from .base import Mesh, parse_numbers

HEADER_SIZE = 84  # 80-byte comment and a uint32 triangle count
RECORD = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
_VERTEX = re.compile(rb"\bvertex\s+(\S+)\s+(\S+)\s+(\S+)")


def is_binary(data: bytes) -> bool:
    """True if the size is exactly what the binary header's triangle count says."""
    return len(data) >= HEADER_SIZE and HEADER_SIZE + RECORD.itemsize * int.from_bytes(data[80:84], "little") == len(data)


def read(data: bytes) -> Mesh:
    """Parse STL bytes (binary or ascii) into an unmerged :class:`~spectralc.formats.base.Mesh`."""
    if is_binary(data):
        rec = np.frombuffer(data, RECORD, offset=HEADER_SIZE)
        vertices = rec["vertices"].reshape(-1, 3).astype(np.float64)
    elif data.lstrip().startswith(b"solid") and b"\0" not in data[:HEADER_SIZE]:
        coords = [c for m in _VERTEX.findall(data) for c in m]
        vertices = parse_numbers(coords, np.float64, lambda i: f"vertex {i // 3 + 1}").reshape(-1, 3)
        if len(vertices) % 3:
            raise MeshError(f"truncated: {len(vertices)} vertices is not a whole number of triangles")
    elif len(data) >= HEADER_SIZE:
        n = int.from_bytes(data[80:84], "little")
        raise MeshError(f"truncated binary STL: the header declares {n} triangles, "
                        f"the data holds {(len(data) - HEADER_SIZE) / RECORD.itemsize:.1f}")
    else:
        raise MeshError("not an STL file (too short for a binary STL, no 'solid' line)")
    bad = ~np.isfinite(vertices).all(axis=1)
    if np.any(bad):
        raise MeshError(f"triangle {int(np.argmax(bad)) // 3 + 1} has a NaN or infinite coordinate")
    return Mesh(vertices, np.arange(len(vertices), dtype=np.int64).reshape(-1, 3))


def write(vertices, faces) -> bytes:
    """Binary STL (float32, the only precision the format has), with unit face normals."""
    tri = np.asarray(vertices, np.float64)[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, norm, out=np.zeros_like(normals), where=norm > 0)
    rec = np.zeros(len(faces), dtype=RECORD)
    rec["normal"] = normals
    rec["vertices"] = tri
    return b"spectralc".ljust(80, b" ") + np.uint32(len(faces)).tobytes() + rec.tobytes()
