"""One module per mesh file format, all behind the same two functions.

Each format module has ``read(data: bytes) -> Mesh`` and ``write(vertices,
faces, ...) -> bytes``; :mod:`spectralc.mesh_io` picks the module and does
the validation and clean-up common to all of them. No format module imports
anything heavier than numpy.
"""

from __future__ import annotations

from . import obj, off, ply, stl
from .base import Mesh

#: Format name -> module with ``read`` and ``write``.
MODULES = {"obj": obj, "ply": ply, "off": off, "stl": stl}
FORMATS = tuple(MODULES)
#: The article each format name takes in a sentence ("an OBJ", "a PLY").
ARTICLES = {"obj": "an", "ply": "a", "off": "an", "stl": "an"}

__all__ = ["MODULES", "FORMATS", "ARTICLES", "Mesh", "sniff"]


def sniff(data: bytes) -> str | None:
    r"""Tell the mesh format from a file's bytes, or None.

    Examples
    --------
    >>> sniff(b"ply\nformat ascii 1.0\n"), sniff(b"OFF\n3 1 0\n"), sniff(b"v 0 0 0\n")
    ('ply', 'off', 'obj')
    """
    head = data[:4096]
    if head.startswith(b"ply"):
        return "ply"
    stripped = head.lstrip()
    first = stripped.split(None, 1)[0] if stripped else b""
    if first.endswith(b"OFF") and len(first) <= 6:
        return "off"
    if stl.is_binary(data) or (stripped.startswith(b"solid") and b"\0" not in head[:stl.HEADER_SIZE]):
        return "stl"
    for line in head.splitlines():
        token = line.split(b"#", 1)[0].split()
        if token and token[0] in (b"v", b"vn", b"vt", b"f", b"l", b"o", b"g", b"mtllib", b"usemtl", b"s"):
            return "obj"
        if token:
            break
    return None
