"""Which corners share a value: the seams of a per-corner attribute (UVs, normals).

A vertex on a seam carries several values, one per side. The decoded
triangles are walked in order, corner by corner; the first corner at a
vertex opens the vertex's list of values, and every later corner codes one
symbol: the position of its value in that list, or the list's length for a
new value. The context of a symbol is how many corners of the vertex came
before (capped at :data:`SEAM_CONTEXTS`), which the decoder knows from the
connectivity alone, so almost every symbol is 0 and costs a few hundredths
of a bit. Value ids are numbered in the order they first appear.
"""

from __future__ import annotations

import lzma
import struct

import numpy as np

from .. import entropy
from ..errors import ContainerError

#: Seam symbols get a context per count of earlier corners at the vertex, up to this.
SEAM_CONTEXTS = 4
_FLAG_MASK = 1
_LENGTH = struct.Struct("<I")


def seam_contexts(faces, has):
    """Context of each seam symbol: earlier corners at the corner's vertex (capped), for corners after the first.

    Known to the decoder from the connectivity (and the face mask) alone.
    """
    corners = faces[has].ravel()
    order = np.argsort(corners, kind="stable")
    rank = np.empty(len(corners), dtype=np.int64)
    sorted_v = corners[order]
    starts = np.searchsorted(sorted_v, sorted_v, side="left")
    rank[order] = np.arange(len(corners)) - starts
    later = rank > 0
    return np.minimum(rank[later], SEAM_CONTEXTS) - 1


def seam_symbols(faces, ids, has):
    """Seam symbols of the corners (input UV ids per decoded corner) and each new UV's input id.

    Returns
    -------
    symbols : (contexts, values)
        For every corner after the first at its vertex, in walking order.
    first : (k,) int array
        The input UV id of each decoded UV, in the order they appear.
    """
    lists = {}
    values, first = [], []
    for v, i in zip(faces[has].ravel().tolist(), ids[has].ravel().tolist()):
        seen = lists.get(v)
        if seen is None:
            lists[v] = [i]
            first.append(i)
            continue
        try:
            values.append(seen.index(i))
        except ValueError:
            values.append(len(seen))
            seen.append(i)
            first.append(i)
    contexts = seam_contexts(faces, has)
    return (contexts, np.array(values, dtype=np.int64)), np.array(first, dtype=np.int64)


def corner_ids(faces, symbols, has):
    """The decoded UV id of every corner ((m, 3), -1 on faces without UVs) from the seam symbols."""
    values = np.asarray(symbols[1]).tolist()
    lists = {}
    out = np.full(faces.shape, -1, dtype=np.int64)
    k, next_id = 0, 0
    rows = np.flatnonzero(has)
    flat = faces[rows].tolist()
    for r, face in zip(rows.tolist(), flat):
        for j, v in enumerate(face):
            seen = lists.get(v)
            if seen is None:
                lists[v] = [next_id]
                out[r, j] = next_id
                next_id += 1
                continue
            s = values[k]
            k += 1
            if s == len(seen):
                seen.append(next_id)
                next_id += 1
            elif not 0 <= s < len(seen):
                raise ContainerError("UV seam section is corrupted (symbol out of range)")
            out[r, j] = seen[s]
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
