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

A second layout (flags bit 1, :func:`pack` with ``positions``; the UV
coder's) codes the seams themselves: one bit per edge shared with an
earlier face, "seam or not" (the two faces' values differ at one of its
ends), with an adaptive binary model per context: how many seam edges each
end already has, whether each end already carries several values, and the
dihedral angle of the two faces (charts are cut along creases). A corner
across a non-seam edge takes that corner's value; a corner bordered only by
seams (or by no earlier face) at a vertex that has values codes "new or
which one". A CRC32 of the decoded corner ids guards the result. At the
default bounds this is 159 bytes of ``UVSM`` on spot where the walk's
symbols took 510, 441 for 1378 on an xatlas atlas of cow (bench/RESULTS.md).
The normals' seams keep the walk symbols.
"""

from __future__ import annotations

import lzma
import struct
import zlib

import numpy as np

from .. import entropy
from ..errors import ContainerError

#: Seam symbol contexts: 3 ranks (1, 2, 3 or more earlier corners at the vertex) x 3 adjacency counts.
SEAM_CONTEXTS = 9
_FLAG_MASK = 1
#: Flags bit 1: the seams are coded as edge bits (:func:`_edge_symbols`), not walk symbols.
FLAG_EDGES = 2
#: Edge-bit contexts: 6 (seam edges already at the two ends, 0/1/2+ each, unordered) x 3 (ends already
#: carrying several values: 0, 1, 2) x 4 dihedral classes (:data:`DIHEDRAL_COSINES`).
EDGE_CONTEXTS = 72
#: Cosines of the angle between the two faces' normals that split the dihedral classes 0..3.
DIHEDRAL_COSINES = (0.98, 0.9, 0.5)
#: "New value" contexts of a corner bordered only by seams: 3 (values at the vertex: 1, 2, 3+) x 2
#: (some edge of the corner coded a seam bit, or none has an earlier face), after the edge contexts.
NEW_CONTEXTS = 6
#: Contexts of "is it candidate t" (t = 0, 1, 2+) when the corner reuses a value, after those.
PICK_CONTEXTS = 3
_PAIR_INDEX = {(0, 0): 0, (0, 1): 1, (0, 2): 2, (1, 1): 3, (1, 2): 4, (2, 2): 5}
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


def _unit_normals(positions, faces):
    """Unit face normals (zero where a face has no area)."""
    P = np.asarray(positions, dtype=np.float64)
    N = np.cross(P[faces[:, 1]] - P[faces[:, 0]], P[faces[:, 2]] - P[faces[:, 0]])
    length = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, length, out=np.zeros_like(N), where=length > 0)


class _EdgeWalk:
    """The edge-bit layout's walk, shared by encoder and decoder: contexts from what is decoded so far.

    ``code(ctx, bit)`` is the coder: the encoder's returns ``bit`` (and
    records it), the decoder's ignores ``bit`` and returns the decoded one.
    """

    def __init__(self, faces, has, positions, code):
        self.faces, self.has, self.code = faces, has, code
        self.normals = _unit_normals(positions, faces)
        self.edge_first = {}  # undirected edge -> (face, {vertex: value id there})
        self.seam_ends = {}   # vertex -> seam edges decided so far
        self.lists = {}       # vertex -> value ids it carries so far
        self.out = np.full(faces.shape, -1, dtype=np.int64)
        self.next_id = 0

    def _edge_context(self, r, g, a, b):
        ends = tuple(sorted((min(self.seam_ends.get(a, 0), 2), min(self.seam_ends.get(b, 0), 2))))
        several = (len(self.lists.get(a, ())) >= 2) + (len(self.lists.get(b, ())) >= 2)
        cosine = float(self.normals[r] @ self.normals[g])
        if not (self.normals[r].any() and self.normals[g].any()):
            cosine = 1.0
        dihedral = sum(cosine < c for c in DIHEDRAL_COSINES)
        return (_PAIR_INDEX[ends] * 3 + several) * 4 + dihedral

    def face(self, r, wanted=None):
        """Decide face ``r``'s corners; ``wanted`` (encoder) are its input value ids."""
        f = self.faces[r].tolist()
        across = ([], [], [])  # per corner: (seam, value id across) for its edges with earlier faces
        for j in range(3):
            a, b = f[j], f[(j + 1) % 3]
            hit = self.edge_first.get((a, b) if a < b else (b, a))
            if hit is None or a == b:
                continue
            g, there = hit
            seam = None
            if wanted is not None:
                seam = int(there[a] != wanted[j] or there[b] != wanted[(j + 1) % 3])
            seam = self.code(self._edge_context(r, g, a, b), seam)
            if seam:
                self.seam_ends[a] = self.seam_ends.get(a, 0) + 1
                self.seam_ends[b] = self.seam_ends.get(b, 0) + 1
            across[j].append((seam, there[a]))
            across[(j + 1) % 3].append((seam, there[b]))
        for j in range(3):
            v = f[j]
            values = self.lists.setdefault(v, [])
            same = [x for seam, x in across[j] if not seam]
            if same:
                value = same[0]
            elif not values:
                value = None
            else:
                value = self._pick(values, [x for _, x in across[j]], None if wanted is None else wanted[j])
            if value is None:
                value = self.next_id
                self.next_id += 1
            if value not in values:
                values.append(value)
            self.out[r, j] = value
        for j in range(3):
            a, b = f[j], f[(j + 1) % 3]
            self.edge_first.setdefault((a, b) if a < b else (b, a), (r, {a: self.out[r, j], b: self.out[r, (j + 1) % 3]}))

    def _pick(self, values, seam_across, wanted):
        """A corner bordered only by seams: None for a new value, else which of the vertex's values."""
        candidates = list(dict.fromkeys([x for x in seam_across if x in values] + values))
        ctx = EDGE_CONTEXTS + 2 * (min(len(values), 3) - 1) + (len(seam_across) > 0)
        if self.code(ctx, None if wanted is None else int(wanted not in candidates)):
            return None
        for t, x in enumerate(candidates[:-1]):
            if self.code(EDGE_CONTEXTS + NEW_CONTEXTS + min(t, PICK_CONTEXTS - 1),
                         None if wanted is None else int(wanted == x)):
                return x
        return candidates[-1]


def _edge_symbols(faces, ids, has, positions):
    """Encoder of the edge-bit layout: the (context, bit) list and the decoded value id of each input id.

    Returns ``(contexts, bits, first, corner_ids)``; ``ids`` are the input's value ids per decoded corner.
    """
    contexts, bits = [], []

    def record(ctx, bit):
        contexts.append(ctx)
        bits.append(bit)
        return bit

    walk = _EdgeWalk(faces, has, positions, record)
    decoded_of = {}  # (vertex, input id) -> decoded id
    first = []
    for r in np.flatnonzero(has).tolist():
        f = faces[r].tolist()
        wanted = [decoded_of.get((f[j], int(ids[r, j])), -1 - j) for j in range(3)]
        # A value not decoded yet is "new": a distinct placeholder that matches nothing decoded.
        walk.face(r, wanted)
        for j in range(3):
            key = (f[j], int(ids[r, j]))
            if key not in decoded_of:
                decoded_of[key] = int(walk.out[r, j])
                first.append(int(ids[r, j]))
    return contexts, bits, np.array(first, dtype=np.int64), walk.out


def _encode_bits(contexts, bits):
    from .. import _connectivity_rangecoder as rc  # here: the CLI's light commands (info) load no numba

    probs = rc.new_probs(EDGE_CONTEXTS + NEW_CONTEXTS + PICK_CONTEXTS)
    state = rc.encoder_state()
    out = np.zeros(2 * len(bits) + 16, dtype=np.uint8)  # a bit costs at most ~11 bits (PROB_MIN)
    for ctx, bit in zip(contexts, bits):
        rc.encode_bit(state, out, probs, ctx, bit)
    return out[: rc.encoder_finish(state, out)].tobytes()


def _decode_edges(data, faces, has, positions, what):
    from .. import _connectivity_rangecoder as rc  # here: see _encode_bits

    data = np.frombuffer(data, dtype=np.uint8)
    probs = rc.new_probs(EDGE_CONTEXTS + NEW_CONTEXTS + PICK_CONTEXTS)
    state = rc.decoder_state(data)
    walk = _EdgeWalk(faces, has, positions, lambda ctx, _: rc.decode_bit(state, data, probs, ctx))
    for r in np.flatnonzero(has).tolist():
        walk.face(r)
        if state[3] > 8:  # read past the end: cut short, or a corrupted stream that lost its way
            raise ContainerError(f"{what} section is truncated or corrupted")
    return walk.out


def _checksum(corner_ids):
    """CRC32 of the decoded value id of every corner (int64 LE, faces in order, -1 without values)."""
    return zlib.crc32(np.ascontiguousarray(corner_ids, dtype="<i8").tobytes())


def pack(faces, ids, has, positions=None):
    """A seam payload of per-corner value ids (input numbering), and the decoded numbering.

    Parameters
    ----------
    faces : (m, 3) int array
        Decoded triangles.
    ids : (m, 3) int array
        The input's value id of every decoded corner.
    has : (m,) bool array
        Faces whose corners all have a value (the others get none).
    positions : (n, 3) float array, optional
        The decoded positions: with them the seams are coded as edge bits
        (flags bit 1, :data:`FLAG_EDGES`), whose contexts include the
        dihedral angle; without, as walk symbols.

    Returns
    -------
    payload : bytes
        ``flags`` (u8; bit 0: a face mask follows, bit 1: edge bits), [mask
        length (u32 LE), the mask (lzma of the packed bits)], the symbols
        (entropy payload), or the CRC32 of the decoded corner ids (u32 LE)
        and the edge bits (adaptive binary range coder).
    first : (k,) int array
        The input id of each decoded value, in the order they appear.
    corner_ids : (m, 3) int array
        The decoded value id of every corner (-1 on faces without values).
    """
    flags = (0 if has.all() else _FLAG_MASK) | (0 if positions is None else FLAG_EDGES)
    head = bytes([flags])
    if not has.all():
        mask = lzma.compress(np.packbits(has).tobytes(), preset=9)
        head += _LENGTH.pack(len(mask)) + mask
    if positions is not None:
        contexts, bits, first, out = _edge_symbols(faces, ids, has, positions)
        return head + _LENGTH.pack(_checksum(out)) + _encode_bits(contexts, bits), first, out
    symbols, first = seam_symbols(faces, ids, has)
    payload = head + entropy.encode_integers(symbols[1], symbols[0], SEAM_CONTEXTS)
    return payload, first, corner_ids(faces, symbols, has)


def unpack(payload, faces, what="seam", positions=None):
    """Inverse of :func:`pack`: ``(corner_ids, has)``; ``what`` names the attribute in errors.

    ``positions`` (the decoded positions, or a callable returning them) are
    needed by the edge-bit layout only.
    """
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
    if payload[0] & ~(_FLAG_MASK | FLAG_EDGES):
        raise ContainerError(f"{what} section has unknown flags")
    if payload[0] & FLAG_EDGES:
        if positions is None:
            raise ContainerError(f"{what} section is corrupted (edge bits where none are expected)")
        positions = positions() if callable(positions) else positions
        if len(payload) < pos + _LENGTH.size:
            raise ContainerError(f"{what} section is truncated")
        (expected,) = _LENGTH.unpack_from(payload, pos)
        out = _decode_edges(payload[pos + _LENGTH.size :], faces, has, positions, what)
        if _checksum(out) != expected:
            # A corrupted stream, or decoded positions that put a dihedral on the other side of a class
            # border than the encoder's did: either way the seams would be wrong without a word.
            raise ContainerError(f"{what} section is corrupted (checksum)")
        return out, has
    contexts = seam_contexts(faces, has)
    symbols = entropy.decode_integers(payload[pos:], contexts, SEAM_CONTEXTS)
    return corner_ids(faces, (contexts, symbols), has), has
