"""Object File Format (OFF, with the optional ``C``/``N``/``ST`` prefixes): ascii only.

Vertex lines may carry colours or normals after the position, face lines a
colour after the indices; both are read past. Comments (``#``) are allowed
anywhere.
"""

from __future__ import annotations

import io
from itertools import chain

import numpy as np

from ..errors import MeshError
from .base import FULL_DIGITS, Mesh, fan_corners, parse_numbers, text_format


def _content_lines(data: bytes):
    """``(line number, tokens)`` of every non-empty line, comments removed."""
    for number, line in enumerate(data.splitlines(), 1):
        tokens = line.split(b"#", 1)[0].split()
        if tokens:
            yield number, tokens


def read(data: bytes) -> Mesh:
    r"""Parse OFF bytes into a :class:`~spectralc.formats.base.Mesh`.

    Examples
    --------
    >>> read(b"OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n").faces.tolist()
    [[0, 1, 2], [0, 2, 3]]
    """
    lines = list(_content_lines(data))
    if not lines or not lines[0][1][0].endswith(b"OFF"):
        raise MeshError("not an OFF file (no OFF header)")
    if b"BINARY" in lines[0][1][1:]:
        raise MeshError("binary OFF is not supported; convert it to ascii OFF, PLY or OBJ")
    header_tokens = lines[0][1][1:]
    rest = lines[1:]
    if len(header_tokens) < 2:  # the counts are on the next line
        if not rest:
            raise MeshError("truncated: no vertex and face counts after the OFF header")
        header_tokens, rest = rest[0][1], rest[1:]
    try:
        n_vertices, n_faces = int(header_tokens[0]), int(header_tokens[1])
    except (ValueError, IndexError):
        raise MeshError("OFF counts line is not 'vertices faces edges'") from None
    if len(rest) < n_vertices + n_faces:
        raise MeshError(f"truncated: the header declares {n_vertices} vertices and {n_faces} faces, "
                        f"the file has {len(rest)} data lines")
    vertex_lines = rest[:n_vertices]
    short = [no for no, t in vertex_lines if len(t) < 3]
    if short:
        raise MeshError(f"line {short[0]}: a vertex needs 3 coordinates")
    xyz = list(chain.from_iterable(t[:3] for _, t in vertex_lines))
    vertices = parse_numbers(xyz, np.float64, lambda i: f"line {vertex_lines[i // 3][0]}").reshape(-1, 3)
    bad = ~np.isfinite(vertices).all(axis=1)
    if np.any(bad):
        raise MeshError(f"line {vertex_lines[int(np.argmax(bad))][0]}: a NaN or infinite coordinate")

    face_lines = rest[n_vertices:n_vertices + n_faces]
    counts = parse_numbers([t[0] for _, t in face_lines], np.int64, lambda i: f"line {face_lines[i][0]}")
    for (no, tokens), k in zip(face_lines, counts):
        if k < 3 or len(tokens) < k + 1:
            raise MeshError(f"line {no}: a face needs at least 3 vertex indices and lists {len(tokens) - 1}"
                            if k < 3 or len(tokens) < 4 else f"line {no}: face declares {k} vertices, lists fewer")
    flat_tokens = list(chain.from_iterable(t[1:1 + k] for (_, t), k in zip(face_lines, counts)))
    line_of = np.repeat([no for no, _ in face_lines], counts)
    flat = parse_numbers(flat_tokens, np.int64, lambda i: f"line {line_of[i]}")
    bad = (flat < 0) | (flat >= n_vertices)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise MeshError(f"line {line_of[i]}: face refers to vertex {flat[i]}, but the file has "
                        f"{n_vertices} vertices (0-based indices)")
    faces = flat[fan_corners(counts)] if len(counts) else np.empty((0, 3), np.int64)
    return Mesh(vertices, faces)


def write(vertices, faces, digits: int = FULL_DIGITS) -> bytes:
    """OFF text with ``digits`` significant digits per coordinate."""
    out = io.StringIO()
    out.write(f"OFF\n{len(vertices)} {len(faces)} 0\n")
    np.savetxt(out, vertices, fmt=text_format(digits, 3))
    np.savetxt(out, faces, fmt="3 %d %d %d")
    return out.getvalue().encode("ascii")
