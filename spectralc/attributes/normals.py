"""Normals: recomputed from the decoded geometry (default), or coded (``normals="keep"``): section ``NRML``.

By default only the fact that the input had normals is stored (one byte):
the decoder gives every vertex the area-weighted normal of the decoded
surface (:func:`vertex_normals`), which is what a viewer would compute, so
nothing is spent on a signal the geometry already determines.

With ``normals="keep"``, the input's normals are coded with their seams
(hard edges: a vertex may carry several normals, coded like UV seams by
:mod:`spectralc.attributes.seams`) and their values octahedral-quantized
(:func:`octahedral`): on a ``2^bits``-level grid of the octahedral square,
as a residual against the recomputed normal's grid point. ``bits`` is the
smallest that keeps every decoded normal within ``normal_error`` degrees
of the input's (measured by the encoder on the data itself).

Payload layout::

    mode (u8: 0 recomputed, 1 kept)
    kept: bits (u8), seams (seams.pack payload length u32 LE + payload), residuals (entropy payload)
"""

from __future__ import annotations

import struct

import numpy as np

from .. import entropy
from ..errors import ContainerError, ParameterError
from ..surface import area_weighted_normals
from . import seams

TAGS = ("NRML",)
#: Grid resolutions tried for kept normals (bits per octahedral axis).
BITS_RANGE = (4, 20)
_RECOMPUTED, _KEPT = 0, 1
_LENGTH = struct.Struct("<I")


def carries(source, settings):
    """``["normals"]`` when ``source`` has normals (recomputed or kept, the output has normals)."""
    return ["normals"] if _has_normals(source) else []


def _has_normals(source):
    return source.normals is not None and source.normal_indices is not None and np.any(source.normal_indices >= 0)


def vertex_normals(vertices, faces):
    """Area-weighted unit vertex normals (a vertex no face touches, or on zero area only, gets +z).

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> vertex_normals(V, np.array([[0, 1, 2]])).tolist()
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    return _unit(area_weighted_normals(vertices, faces))


def _unit(N):
    length = np.linalg.norm(N, axis=1, keepdims=True)
    out = np.divide(N, length, out=np.zeros_like(N), where=length > 0)
    out[length[:, 0] == 0] = (0.0, 0.0, 1.0)
    return out


def octahedral(N):
    """Unit vectors ((k, 3)) to the octahedral square [-1, 1]² ((k, 2)), as Draco and glTF do.

    Examples
    --------
    >>> octahedral(np.array([[0., 0, 1], [0, 0, -1]])).tolist()
    [[0.0, 0.0], [1.0, 1.0]]
    """
    N = np.asarray(N, dtype=np.float64)
    p = N[:, :2] / np.abs(N).sum(axis=1, keepdims=True)
    lower = N[:, 2] < 0
    folded = (1.0 - np.abs(p[:, ::-1])) * np.where(p >= 0, 1.0, -1.0)
    return np.where(lower[:, None], folded, p)


def from_octahedral(P):
    """Inverse of :func:`octahedral`: points of [-1, 1]² to unit vectors."""
    P = np.asarray(P, dtype=np.float64)
    z = 1.0 - np.abs(P).sum(axis=1)
    t = np.clip(-z, 0.0, None)
    xy = P - t[:, None] * np.where(P >= 0, 1.0, -1.0)
    return _unit(np.column_stack([xy, z]))


def angle_degrees(A, B):
    """Angle between unit vectors row by row, in degrees."""
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", A, B), -1.0, 1.0)))


def _grid(P, bits):
    levels = (1 << bits) - 1
    return np.rint((np.clip(P, -1.0, 1.0) + 1.0) * (levels / 2.0)).astype(np.int64)


def _ungrid(G, bits):
    levels = (1 << bits) - 1
    return G * (2.0 / levels) - 1.0


def encode(source, context):
    """``{"NRML": ...}``: one byte (recompute) or the coded normals (keep); empty without normals."""
    if not _has_normals(source):
        return {}
    if context.settings.normals == "recompute":  # codec.Settings checked the mode and the bound
        context.notes.append("normals are not stored: the decoder recomputes them from the decoded geometry "
                             "(--normals keep stores them)")
        return {"NRML": bytes([_RECOMPUTED])}
    bound = context.settings.normal_error
    N = np.asarray(source.normals, dtype=np.float64)
    ids = np.asarray(source.normal_indices, dtype=np.int64).ravel()[context.corners]
    has = np.all(ids >= 0, axis=1)
    used = np.unique(ids[has])
    if not np.all(np.isfinite(N[used])) or np.any(np.linalg.norm(N[used], axis=1) == 0):
        raise ParameterError("some normals are NaN, infinite or zero")
    payload, first, corner_n = seams.pack(context.faces, ids, has)
    target = _unit(N[first])
    reference = _reference(context, corner_n, len(first))
    P = octahedral(target)
    for bits in range(BITS_RANGE[0], BITS_RANGE[1] + 1):
        G = _grid(P, bits)
        if angle_degrees(from_octahedral(_ungrid(G, bits)), target).max() <= bound:
            break
    worst = float(angle_degrees(from_octahedral(_ungrid(G, bits)), target).max())
    context.notes.append(f"normals kept: {len(first)} normals on a {bits}-bit octahedral grid, "
                         f"at most {worst:.2f} degrees off (bound {bound:g})")
    residuals = G - _grid(octahedral(reference), bits)
    coded = entropy.encode_integers(residuals.ravel(), np.tile(np.arange(2), len(residuals)), 2)
    return {"NRML": bytes([_KEPT, bits]) + _LENGTH.pack(len(payload)) + payload + coded}


def _reference(context, corner_ids, n):
    """The recomputed normal at the vertex of each coded normal's first corner."""
    R = vertex_normals(context.positions, context.faces)
    vertex = np.zeros(n, dtype=np.int64)
    flat = corner_ids.ravel()
    ok = flat >= 0
    # np.unique's first index = the first corner that carries each id (ids appear in walking order).
    ids, first = np.unique(flat[ok], return_index=True)
    vertex[ids] = context.faces.ravel()[ok][first]
    return R[vertex]


def decode(sections, context):
    """``{"normals", "normal_indices"}`` of the decoded mesh."""
    data = sections["NRML"]
    if not data or data[0] not in (_RECOMPUTED, _KEPT):
        raise ContainerError("normal section is corrupted")
    if data[0] == _RECOMPUTED:
        if len(data) != 1:
            raise ContainerError("normal section has unexpected bytes")
        return {"normals": vertex_normals(context.positions, context.faces), "normal_indices": context.faces.copy()}
    if len(data) < 2 + _LENGTH.size:
        raise ContainerError("normal section is truncated")
    bits = data[1]
    (n_seam,) = _LENGTH.unpack_from(data, 2)
    start = 2 + _LENGTH.size
    if not BITS_RANGE[0] <= bits <= BITS_RANGE[1] or start + n_seam > len(data):
        raise ContainerError("normal section is corrupted")
    corner_n, has = seams.unpack(data[start : start + n_seam], context.faces, "normal seam")
    n = int(corner_n.max()) + 1 if corner_n.size else 0
    residuals = entropy.decode_integers(data[start + n_seam :], np.tile(np.arange(2), n), 2).reshape(-1, 2)
    reference = _reference(context, corner_n, n)
    G = _grid(octahedral(reference), bits) + residuals
    return {"normals": from_octahedral(_ungrid(G, bits)), "normal_indices": np.where(has[:, None], corner_n, -1)}
