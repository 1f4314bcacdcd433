"""Which corners share a value: the seams of a per-corner attribute (UVs, normals).

A vertex on a seam carries several values, one per side. The decoded
triangles are walked in order, corner by corner; the first corner at a
vertex opens the vertex's list of values, and every later corner codes one
symbol: the position of its value in that list, reordered so that the value
of the corner across its first edge shared with an earlier face comes first
(away from seams that is the answer), or the list's length for a new value.
The context of a symbol (:func:`seam_contexts`) comes from the connectivity
alone, so the decoder knows it before it decodes; almost every symbol is 0
and costs a few hundredths of a bit. Value ids are numbered in the order
they first appear.
"""

from __future__ import annotations

import lzma
import struct

import numpy as np

from .. import entropy
from ..errors import ContainerError

#: Seam symbol contexts: 3 ranks (1, 2, 3 or more earlier corners at the vertex) x 3 adjacency counts.
SEAM_CONTEXTS = 9
_FLAG_MASK = 1
_LENGTH = struct.Struct("<I")


def _adjacent(faces, has):
    """Per corner of the faces with values (walking order): the earlier corners at its vertex across its two edges.

    For corner ``j`` of face ``r`` at vertex ``v``, the faces before ``r``
    (with values) that hold the edge from ``v`` to the next corner, then to
    the previous one, give the corner they have at ``v`` (the first such face
    per edge). Yields ``(r, j, v, rank, across)``: ``rank`` is how many
    corners at ``v`` came before, ``across`` the list of ``(face, corner)``.
    """
    rows = np.flatnonzero(has).tolist()
    edge_faces = {}
    seen = {}
    for r in rows:
        face = faces[r].tolist()
        for j, v in enumerate(face):
            across = []
            for w in (face[(j + 1) % 3], face[(j + 2) % 3]):
                hit = edge_faces.get((v, w) if v < w else (w, v))
                if hit is not None:
                    g = hit
                    across.append((g, faces[g].tolist().index(v)))
            rank = seen.get(v, 0)
            seen[v] = rank + 1
            yield r, j, v, rank, across
        for j in range(3):
            u, w = face[j], face[(j + 1) % 3]
            edge_faces.setdefault((u, w) if u < w else (w, u), r)


def _context(rank, across):
    return 3 * (min(rank, 3) - 1) + min(len(across), 2)


def seam_contexts(faces, has):
    """Context of each seam symbol (corners after the first at their vertex, walking order).

    ``3 (min(rank, 3) − 1) + min(adjacent, 2)``: how many corners of the
    vertex came before, and across how many of the corner's two edges an
    earlier face lies. Both come from the connectivity (and the face mask) alone.
    """
    return np.array([_context(rank, across) for _, _, _, rank, across in _adjacent(faces, has) if rank > 0],
                    dtype=np.int64)


def _candidates(lists, v, out, across):
    """The vertex's values, the one of the first adjacent earlier corner first (the likely one)."""
    values = lists[v]
    if across:
        predicted = out[across[0][0], across[0][1]]
        return [predicted] + [x for x in values if x != predicted]
    return list(values)


def seam_symbols(faces, ids, has):
    """Seam symbols of the corners (input value ids per decoded corner) and each decoded value's input id.

    A later corner at a vertex codes the position of its value among the
    vertex's values, the one across its first edge with an earlier face
    first (so 0 is "no seam here"), or their count for a new value.

    Returns
    -------
    symbols : (contexts, values)
        For every corner after the first at its vertex, in walking order.
    first : (k,) int array
        The input id of each decoded value, in the order they appear.
    """
    lists, decoded_of = {}, {}
    out = np.full(faces.shape, -1, dtype=np.int64)
    contexts, values, first = [], [], []
    for r, j, v, rank, across in _adjacent(faces, has):
        i = int(ids[r, j])
        key = (v, i)
        if rank == 0:
            lists[v] = []
        else:
            options = _candidates(lists, v, out, across)
            known = decoded_of.get(key)
            contexts.append(_context(rank, across))
            values.append(options.index(known) if known is not None else len(options))
        if key not in decoded_of:
            decoded_of[key] = len(first)
            lists[v].append(len(first))
            first.append(i)
        out[r, j] = decoded_of[key]
    return (np.array(contexts, dtype=np.int64), np.array(values, dtype=np.int64)), np.array(first, dtype=np.int64)


def corner_ids(faces, symbols, has):
    """The decoded value id of every corner ((m, 3), -1 on faces without values) from the seam symbols."""
    values = np.asarray(symbols[1]).tolist()
    lists = {}
    out = np.full(faces.shape, -1, dtype=np.int64)
    k, next_id = 0, 0
    for r, j, v, rank, across in _adjacent(faces, has):
        if rank == 0:
            lists[v] = [next_id]
            out[r, j] = next_id
            next_id += 1
            continue
        options = _candidates(lists, v, out, across)
        if k >= len(values):
            raise ContainerError("seam section is corrupted (too few symbols)")
        s = values[k]
        k += 1
        if s == len(options):
            lists[v].append(next_id)
            out[r, j] = next_id
            next_id += 1
        elif 0 <= s < len(options):
            out[r, j] = options[s]
        else:
            raise ContainerError("seam section is corrupted (symbol out of range)")
    return out


def pack(faces, ids, has):
    """A seam payload of per-corner value ids (input numbering), and the decoded numbering.

    Parameters
    ----------
    faces : (m, 3) int array
        Decoded triangles.
    ids : (m, 3) int array
        The input's value id of every decoded corner.
    has : (m,) bool array
        Faces whose corners all have a value (the others get none).

    Returns
    -------
    payload : bytes
        ``flags`` (u8; bit 0: a face mask follows), [mask length (u32 LE),
        the mask (lzma of the packed bits)], the symbols (entropy payload).
    first : (k,) int array
        The input id of each decoded value, in the order they appear.
    corner_ids : (m, 3) int array
        The decoded value id of every corner (-1 on faces without values).
    """
    symbols, first = seam_symbols(faces, ids, has)
    head = bytes([0 if has.all() else _FLAG_MASK])
    if not has.all():
        mask = lzma.compress(np.packbits(has).tobytes(), preset=9)
        head += _LENGTH.pack(len(mask)) + mask
    payload = head + entropy.encode_integers(symbols[1], symbols[0], SEAM_CONTEXTS)
    return payload, first, corner_ids(faces, symbols, has)


def unpack(payload, faces, what="seam"):
    """Inverse of :func:`pack`: ``(corner_ids, has)``; ``what`` names the attribute in errors."""
    if not payload:
        raise ContainerError(f"{what} section is empty")
    pos = 1
    if payload[0] & _FLAG_MASK:
        if len(payload) < pos + _LENGTH.size:
            raise ContainerError(f"{what} section is truncated")
        (n_mask,) = _LENGTH.unpack_from(payload, pos)
        pos += _LENGTH.size
        if len(payload) < pos + n_mask:
            raise ContainerError(f"{what} section is truncated")
        try:
            bits = np.unpackbits(np.frombuffer(lzma.decompress(payload[pos : pos + n_mask]), dtype=np.uint8))
        except lzma.LZMAError:
            raise ContainerError(f"{what} face mask is corrupted") from None
        if len(bits) < len(faces):
            raise ContainerError(f"{what} face mask is too short")
        has = bits[: len(faces)].astype(bool)
        pos += n_mask
    else:
        has = np.ones(len(faces), dtype=bool)
    contexts = seam_contexts(faces, has)
    symbols = entropy.decode_integers(payload[pos:], contexts, SEAM_CONTEXTS)
    return corner_ids(faces, (contexts, symbols), has), has
