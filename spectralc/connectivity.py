"""Connectivity stage: lossless coding of the triangle list.

Triangles are coded with Edgebreaker (CLERS symbols on a corner table,
:mod:`spectralc._connectivity_edgebreaker`) followed by an adaptive binary
range coder (:mod:`spectralc._connectivity_symbols`) that codes the symbols
last to first, so that its contexts -- the two previous symbols and how
many already coded triangles touch each end of the gate -- are exact
vertex valences, as in Draco's valence coder. Boundaries are closed
with one dummy vertex per hole before coding and removed after decoding.
Vertices where several fans meet (non-manifold "bowties") come out of the
decoder split and are merged back from a short list of splits.

Whatever Edgebreaker cannot take (degenerate or duplicate triangles,
non-manifold edges, inconsistent winding, components the traversal does
not reproduce) is coded per component by the simple fallback: delta coded
indices compressed with lzma. The decoded vertex order is the Edgebreaker
order, then vertices only used by fallback triangles, then unreferenced
vertices; the geometry coder works in that order so no permutation is
stored unless ``preserve_order`` is asked for.

Payload layout (all integers are LEB128 varints)::

    b"SCEB" version flags
    n_vertices n_faces
    n_eb_components n_eb_triangles n_fallback_components
    skipped pops, handle gluings, dummy vertices, vertex splits  (counted lists)
    range-coded CLERS symbols, last to first                     (counted bytes)
    fallback faces (lzma)                                        (count, bytes)
    permutation (lzma, only with preserve_order)                 (bytes)
"""

from __future__ import annotations

import lzma

import numpy as np

from . import _kernels, varint
from .errors import ContainerError, MeshError

# The kernels (``_connectivity_*``, :mod:`._kernels`) are imported inside the functions
# that run them: importing numba costs ~0.2 s, which `spectralc info` and
# `describe` should not pay.

_MAGIC = b"SCEB"
_VERSION = 2
_FLAG_PRESERVE_ORDER = 1
# Allocation limits derived from the payload: the decoder refuses streams
# claiming more output per byte than this, and the encoder pads the rare
# streams that would be denser (very regular meshes, runs of equal faces),
# so memory stays proportional to the payload length.
_MAX_TRIS_PER_BYTE = 256
_MAX_LZMA_EXPANSION = 256
_MAX_COUNT = (1 << 31) - 1
_FALLBACK_RETRIES = 4


# --------------------------------------------------------------------------
# public API


def encode(faces, n_vertices, preserve_order=False):
    """Code a triangle list.

    Parameters
    ----------
    faces : (m, 3) int array
        Triangles, indices in ``0 .. n_vertices - 1``; degenerate and
        duplicate triangles are allowed.
    n_vertices : int
        Number of vertices (unreferenced ones included).
    preserve_order : bool
        Keep the input vertex order (``order`` is the identity) at the cost
        of storing the permutation.

    Returns
    -------
    payload : bytes
    order : (n_vertices,) int64 array
        ``order[k]`` is the input index of decoded vertex ``k``.

    Example
    -------
    >>> F = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    >>> payload, order = encode(F, 4)
    >>> G, n = decode(payload)
    >>> sorted(map(tuple, np.sort(order[G], axis=1).tolist())) == sorted(
    ...     map(tuple, np.sort(F, axis=1).tolist()))
    True
    """
    F = _check_faces(faces, n_vertices)
    n = int(n_vertices)
    eb_faces_mask, O = _edgebreaker_candidates(F, n)
    for _ in range(_FALLBACK_RETRIES):
        coded = _encode_edgebreaker(F[eb_faces_mask], n, O)
        if coded["failed_faces"] is None:
            break
        O = None
        # Drop the components the decoder would not reproduce and retry.
        idx = np.flatnonzero(eb_faces_mask)
        eb_faces_mask[idx[coded["failed_faces"]]] = False
    else:
        eb_faces_mask[:] = False
        coded = _encode_edgebreaker(F[:0], n)
    eb_order = coded["order"]
    fallback = F[~eb_faces_mask]
    order, fallback_local = _complete_order(eb_order, fallback, n)
    fallback_blob = _lzma_pack(np.diff(fallback_local.ravel(), prepend=0))
    header = {
        "n_vertices": n,
        "n_faces": len(F),
        "n_eb_components": coded["n_components"],
        "n_eb_triangles": coded["n_triangles"],
        "n_fallback_components": _count_components(fallback, n),
    }
    parts = [
        _MAGIC,
        bytes([_VERSION, _FLAG_PRESERVE_ORDER if preserve_order else 0]),
        varint.pack(list(header.values())),
        _counted_list(coded["skipped_pops"].ravel()),
        _counted_list(coded["handle_pairs"].ravel()),
        _counted_list(np.diff(coded["dummies"], prepend=0)),
        _counted_list(coded["splits"].ravel()),
        _counted_bytes(coded["symbols"]),
        varint.pack([len(fallback)]),
        _counted_bytes(fallback_blob),
    ]
    if preserve_order:
        parts.append(_lzma_pack(np.diff(order, prepend=0)))
        order = np.arange(n, dtype=np.int64)
    return b"".join(parts), order


def decode(payload):
    """Decode a payload written by :func:`encode`.

    Parameters
    ----------
    payload : bytes

    Returns
    -------
    faces : (m, 3) int64 array
        Triangles in decoded vertex numbering, same orientation as encoded.
    n_vertices : int

    Raises
    ------
    ContainerError
        If the payload is truncated, corrupted or not a connectivity payload.

    Example
    -------
    >>> F = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    >>> decode(encode(F, 4)[0])[0].shape
    (4, 3)
    """
    reader = _Reader(payload)
    header, lists, symbols, n_fallback, fallback_blob, flags = _read_sections(reader)
    n = header["n_vertices"]
    eb_faces, n_eb_vertices = _decode_edgebreaker(header, lists, symbols)
    if n_eb_vertices > n:
        raise ContainerError("connectivity section is corrupted (vertex count)")
    fallback = _lzma_unpack(fallback_blob, 3 * n_fallback).reshape(-1, 3)
    fallback = np.cumsum(fallback.ravel()).reshape(-1, 3) if fallback.size else fallback
    if fallback.size and (fallback.min() < 0 or fallback.max() >= n):
        raise ContainerError("connectivity section is corrupted (fallback indices)")
    faces = np.concatenate([eb_faces, fallback]).astype(np.int64)
    if len(faces) != header["n_faces"]:
        raise ContainerError("connectivity section is corrupted (face count)")
    if flags & _FLAG_PRESERVE_ORDER:
        perm = np.cumsum(_lzma_unpack(reader.rest(), n))
        if perm.size != n or np.any(np.bincount(perm.clip(0, n), minlength=n + 1)[:n] != 1):
            raise ContainerError("connectivity section is corrupted (permutation)")
        faces = perm[faces] if faces.size else faces
    return faces, n


def describe(payload):
    """Summarise how a payload coded its triangles.

    Parameters
    ----------
    payload : bytes

    Returns
    -------
    dict
        ``edgebreaker_components``, ``edgebreaker_triangles`` (dummy hole
        fans included), ``fallback_components``, ``fallback_faces``,
        ``holes``, ``handles``, ``split_vertices``, ``preserve_order`` and
        ``symbol_bytes``.

    Example
    -------
    >>> F = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    >>> describe(encode(F, 4)[0])["edgebreaker_components"]
    1
    """
    header, lists, symbols, n_fallback, _, flags = _read_sections(_Reader(payload))
    return {
        "edgebreaker_components": header["n_eb_components"],
        "edgebreaker_triangles": header["n_eb_triangles"],
        "fallback_components": header["n_fallback_components"],
        "fallback_faces": n_fallback,
        "holes": len(lists["dummies"]),
        "handles": len(lists["skipped_pops"]) // 2,
        "handle_gluings": len(lists["handle_pairs"]) // 2,
        "split_vertices": len(lists["splits"]) // 2,
        "preserve_order": bool(flags & _FLAG_PRESERVE_ORDER),
        "symbol_bytes": len(symbols),
    }


# --------------------------------------------------------------------------
# the compiled kernels' on-disk cache

#: The numba kernel modules, whose compiled code numba caches on disk.
KERNEL_MODULES = ("_connectivity_edgebreaker", "_connectivity_rangecoder", "_connectivity_symbols")

#: File, in numba's cache folder, holding the fingerprint of the sources the cached kernels came from.
KERNEL_STAMP = "spectralc-kernels.stamp"


def kernels_ready() -> bool:
    """Whether the connectivity kernels will load from numba's on-disk cache (no compilation).

    Loads numba (:func:`spectralc._kernels.load`). numba keys a cached kernel
    on its own source file only, so a kernel that inlines one from another
    module would keep running the old code after that module changed. A
    stamp of every kernel source (and of numba's and Python's versions)
    guards the cache: when the stamp does not match, every cached kernel is
    deleted and this returns False; :func:`compile_kernels` then compiles
    them afresh (about 10 s) and writes the stamp.

    Examples
    --------
    >>> compile_kernels(); kernels_ready()  # doctest: +SKIP
    True
    """
    _import_kernel_modules()
    return _kernels.stamp_current(__package__, KERNEL_MODULES, KERNEL_STAMP)


def compile_kernels() -> None:
    """Compile (or load from the cache) every kernel the codec runs, then stamp the cache.

    Codes and decodes a tetrahedron and an open fan, which runs the
    Edgebreaker, hole-filling and range-coder kernels with the argument
    types real meshes use (compiled, whatever their size).
    """
    _import_kernel_modules()
    _kernels.load(write_stamp=False)
    _warm_up()
    _kernels.write_stamp_of(__package__, KERNEL_MODULES, KERNEL_STAMP)


def while_compiling(hook):
    """Run a compile of stale connectivity kernels inside ``hook()``, a context manager.

    A process that loads numba for a big input finds a stale or empty cache
    (after installing or upgrading) and compiles the kernels then, 10-20 s:
    the CLI says so and holds Ctrl-C there (numba's compiler does not let an
    interrupt through cleanly).
    """
    _kernels.COMPILING[0] = hook


def _warm_up():
    """Code and decode a tetrahedron and an open fan: every kernel, with the argument types real meshes use."""
    closed = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    open_fan = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4]])
    for F in (closed, open_fan):
        for preserve_order in (False, True):
            decode(encode(F, int(F.max()) + 1, preserve_order)[0])


def _kernel_cache_folder():
    _import_kernel_modules()
    return _kernels.cache_folder(__package__, KERNEL_MODULES[0])


def _import_kernel_modules():
    from . import _connectivity_edgebreaker, _connectivity_symbols  # noqa: F401  (the range coder with them)


_kernels.guard_cache(__package__, KERNEL_MODULES, KERNEL_STAMP, warm_up=_warm_up)


# --------------------------------------------------------------------------
# encoder


def _check_faces(faces, n_vertices):
    F = np.asarray(faces)
    if F.size == 0:
        F = F.reshape(0, 3)
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"faces must be an (m, 3) array, got shape {F.shape}")
    F = F.astype(np.int64)
    if not 0 <= int(n_vertices) <= _MAX_COUNT:
        raise MeshError(f"vertex count {n_vertices} is out of range")
    if F.size and (F.min() < 0 or F.max() >= n_vertices):
        raise MeshError("faces index vertices outside the vertex range")
    return F


def _count_components(F, n):
    from . import _connectivity_edgebreaker as eb
    if len(F) == 0:
        return 0
    _, _, face_label = eb.corner_twins(F.ravel(), n)
    return len(np.unique(face_label))


def _edgebreaker_candidates(F, n):
    """Faces Edgebreaker may take (the non-degenerate ones) and their opposite corners.

    Non-manifold edges (more than two faces, or two faces with the same
    direction, as with flipped or duplicated faces) get no twin: they are
    cut open into boundaries, filled like holes, and the vertices this
    splits are merged back from the recorded splits.
    """
    from . import _connectivity_edgebreaker as eb
    ok = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])
    if not ok.any():
        return ok, None
    O, _, _ = eb.corner_twins(F[ok].ravel(), n)
    return ok, O


def _fill_holes(F, O, n):
    """Close every boundary loop with a fan around a new dummy vertex.

    Parameters
    ----------
    F : (m, 3) int64 array
        Edge-manifold, consistently oriented faces.
    O : (3m,) int64 array
        Their opposite corners (-1 on boundary edges).
    n : int

    Returns
    -------
    closed : (m + b, 3) int64 array
        Input faces, then one fan triangle ``(end, start, dummy)`` per
        boundary half-edge ``start -> end``.
    O_closed : (3 (m + b),) int64 array
        Opposite corners of ``closed`` (-1 where a loop did not close).
    n_total : int
        Vertex count including the dummies ``n .. n_total - 1``.
    """
    from . import _connectivity_edgebreaker as eb
    V = F.ravel()
    boundary = np.flatnonzero(O < 0)
    start = V[boundary - boundary % 3 + (boundary + 1) % 3]
    end = V[boundary - boundary % 3 + (boundary + 2) % 3]
    loop, successor, n_loops = eb.boundary_loops(start, end, n)
    closed = np.concatenate([F, np.stack([end, start, n + loop], axis=1)])
    fan = 3 * (len(F) + np.arange(len(boundary)))
    O_closed = np.concatenate([O, np.full(3 * len(boundary), -1, dtype=np.int64)])
    O_closed[boundary] = fan + 2
    O_closed[fan + 2] = boundary
    # Corner "start" of a fan faces dummy -> end, twin of the next fan's corner "end".
    closes = successor >= 0
    O_closed[fan[closes] + 1] = fan[successor[closes]]
    O_closed[fan[successor[closes]]] = fan[closes] + 1
    return closed, O_closed, n + n_loops


def _encode_edgebreaker(F, n, O=None):
    """Edgebreaker-code faces that passed :func:`_edgebreaker_candidates`.

    ``O`` (their opposite corners) is computed when not given.

    Returns a dict; ``failed_faces`` lists (local) faces whose component the
    decoder would not reproduce, or is None on success.
    """
    from . import _connectivity_edgebreaker as eb
    empty = np.zeros(0, dtype=np.int64)
    result = {
        "n_components": 0, "n_triangles": 0, "skipped_pops": empty.reshape(0, 2),
        "handle_pairs": empty.reshape(0, 2), "dummies": empty,
        "splits": empty.reshape(0, 2), "symbols": b"", "order": empty,
        "failed_faces": None,
    }
    if len(F) == 0:
        return result
    m = len(F)
    if O is None:
        O, _, _ = eb.corner_twins(F.ravel(), n)
    closed, O, n_total = _fill_holes(F, O, n)
    V = closed.ravel()
    if not eb.is_complete_involution(O):
        # Cannot happen for balanced boundaries; be safe rather than wrong.
        result["failed_faces"] = np.arange(m)
        return result
    # Traverse the abstract surface: a vertex pinched by cut edges or holes
    # is one vertex per fan there.
    fan_vertex, n_fans = eb.vertex_orbits(O)
    symbols, tips, n_comp, skipped = eb.traverse(fan_vertex, O, n_fans)
    n_tris = len(tips)
    orig, dec_of_orig = eb.decoded_corner_map(tips)
    skipped[:, 1] = dec_of_orig[skipped[:, 1]]
    status, O_dec, n_dec = eb.replay(symbols, n_comp, n_tris, skipped)
    if status != eb.STATUS_OK or n_dec != n_tris:
        result["failed_faces"] = np.arange(m)
        return result
    wrong_tri, pairs = eb.check_reconstruction(orig, dec_of_orig, O, O_dec)
    if wrong_tri.any():
        face_label = eb.face_components(O)
        result["failed_faces"] = _faces_of_bad_components(face_label, wrong_tri, m)
        return result
    # Edges the zipping could not close (handles) are glued explicitly.
    O_dec[pairs[:, 0]] = pairs[:, 1]
    O_dec[pairs[:, 1]] = pairs[:, 0]
    vid, n_dec_vertices = eb.vertex_orbits(O_dec)
    vertex_of_dec = np.empty(n_dec_vertices, dtype=np.int64)
    vertex_of_dec[vid] = V[orig]
    if not np.array_equal(vertex_of_dec[vid], V[orig]):
        # Corner fans that mix input vertices: the table was not a surface.
        result["failed_faces"] = np.arange(m)
        return result
    dummies = np.flatnonzero(vertex_of_dec >= n)
    real = np.flatnonzero(vertex_of_dec < n)
    first_dec = np.full(n, -1, dtype=np.int64)
    first_dec[vertex_of_dec[real][::-1]] = real[::-1]
    is_split = first_dec[vertex_of_dec[real]] != real
    splits = np.stack([real[is_split], first_dec[vertex_of_dec[real[is_split]]]], axis=1)
    result.update(
        n_components=int(n_comp), n_triangles=int(n_tris), skipped_pops=skipped,
        handle_pairs=pairs, dummies=dummies, splits=splits,
        symbols=_padded_symbols(_range_code(symbols), n_tris), order=vertex_of_dec[real[~is_split]],
    )
    return result


def _range_code(symbols):
    from ._connectivity_rangecoder import new_probs
    from ._connectivity_symbols import N_CONTEXTS, code_symbols
    buf = np.zeros(6 * len(symbols) + 64, dtype=np.uint8)
    _, n_bytes, _ = code_symbols(False, symbols, len(symbols), buf, new_probs(N_CONTEXTS))
    return buf[:n_bytes]


def _padded_symbols(coded, n_tris):
    """Range-coded bytes, zero-padded (ignored by the decoder) up to the allocation limit."""
    needed = -(-(n_tris - 16) // _MAX_TRIS_PER_BYTE)
    return coded.tobytes() + bytes(max(0, needed - len(coded)))


def _faces_of_bad_components(face_label, bad_face, m):
    """Input faces (the first ``m``) in a component holding a bad face."""
    return np.flatnonzero(np.isin(face_label[:m], face_label[bad_face]))


def _complete_order(eb_order, fallback, n):
    """Append fallback-only vertices (first use order) and unreferenced ones.

    Returns the full ``order`` and the fallback faces in decoded numbering.
    """
    new_id = np.full(n, -1, dtype=np.int64)
    new_id[eb_order] = np.arange(len(eb_order))
    flat = fallback.ravel()
    unseen = flat[new_id[flat] < 0]
    _, first = np.unique(unseen, return_index=True)
    fallback_only = unseen[np.sort(first)]
    new_id[fallback_only] = len(eb_order) + np.arange(len(fallback_only))
    rest = np.flatnonzero(new_id < 0)
    new_id[rest] = len(eb_order) + len(fallback_only) + np.arange(len(rest))
    order = np.empty(n, dtype=np.int64)
    order[new_id] = np.arange(n)
    return order, new_id[fallback] if fallback.size else fallback.reshape(0, 3)


# --------------------------------------------------------------------------
# decoder


def _decode_edgebreaker(header, lists, symbols):
    from . import _connectivity_edgebreaker as eb
    from ._connectivity_rangecoder import new_probs
    from ._connectivity_symbols import N_CONTEXTS, code_symbols
    n_comp, n_tris = header["n_eb_components"], header["n_eb_triangles"]
    if n_tris == 0:
        if n_comp or any(len(v) for v in lists.values()):
            raise ContainerError("connectivity section is corrupted (empty Edgebreaker part)")
        return np.zeros((0, 3), dtype=np.int64), 0
    if n_comp < 1 or n_tris < 2 * n_comp or n_tris > _MAX_TRIS_PER_BYTE * len(symbols) + 16:
        raise ContainerError("connectivity section is corrupted (triangle count)")
    skipped = lists["skipped_pops"].reshape(-1, 2)
    if skipped.size and np.any(np.diff(skipped[:, 0]) <= 0):
        raise ContainerError("connectivity section is corrupted (handle list)")
    data = np.frombuffer(symbols, dtype=np.uint8).copy()
    clers, _, ok = code_symbols(
        True, np.zeros(0, dtype=np.int8), n_tris - n_comp, data, new_probs(N_CONTEXTS)
    )
    if not ok:
        raise ContainerError("connectivity section is corrupted (symbol stream)")
    status, O, n_dec = eb.replay(clers, n_comp, n_tris, skipped)
    if status != eb.STATUS_OK or n_dec != n_tris:
        raise ContainerError("connectivity section is corrupted (symbol stream)")
    pairs = lists["handle_pairs"].reshape(-1, 2)
    if pairs.size:
        if pairs.max() >= len(O) or np.any(O[pairs.ravel()] >= 0):
            raise ContainerError("connectivity section is corrupted (handle gluing)")
        O[pairs[:, 0]] = pairs[:, 1]
        O[pairs[:, 1]] = pairs[:, 0]
    if not eb.is_complete_involution(O):
        raise ContainerError("connectivity section is corrupted (open surface)")
    vid, n_dec_vertices = eb.vertex_orbits(O)
    new_id = _compaction(lists["dummies"], lists["splits"].reshape(-1, 2), n_dec_vertices)
    faces = new_id[vid].reshape(-1, 3)
    faces = faces[(faces >= 0).all(axis=1)]
    return faces, int(new_id.max()) + 1 if new_id.size else 0


def _compaction(dummies, splits, n_dec_vertices):
    """Map decoded orbit ids to final ids: dummies to -1, splits to their target."""
    dummy_ids = np.cumsum(dummies)
    if dummy_ids.size and (dummy_ids.max() >= n_dec_vertices or np.any(dummies[1:] <= 0)):
        raise ContainerError("connectivity section is corrupted (dummy vertices)")
    keep = np.ones(n_dec_vertices, dtype=bool)
    keep[dummy_ids] = False
    if splits.size:
        dup, target = splits[:, 0], splits[:, 1]
        if dup.max() >= n_dec_vertices or np.any(target >= dup) or not keep[dup].all():
            raise ContainerError("connectivity section is corrupted (vertex splits)")
        keep[dup] = False
        if not keep[target].all():
            raise ContainerError("connectivity section is corrupted (vertex splits)")
    new_id = np.full(n_dec_vertices, -1, dtype=np.int64)
    new_id[keep] = np.arange(int(keep.sum()))
    if splits.size:
        new_id[splits[:, 0]] = new_id[splits[:, 1]]
    return new_id


# --------------------------------------------------------------------------
# byte-level helpers


def _counted_list(values):
    values = np.asarray(values, dtype=np.int64).ravel()
    return varint.pack([len(values)]) + varint.pack(values.tolist())


def _counted_bytes(blob):
    return varint.pack([len(blob)]) + bytes(blob)


def _lzma_pack(values):
    """Zigzag int32 little-endian values, byte planes split, lzma compressed.

    Padded with zero bytes (ignored by the reader) so that the blob is never
    smaller than ``4 * len(values) / _MAX_LZMA_EXPANSION``. No values give
    an empty blob (an empty xz stream would still cost some 60 bytes).
    """
    z = varint.zigzag(values).astype("<u4")
    if z.size == 0:
        return b""
    planes = z.view(np.uint8).reshape(-1, 4).T.copy()
    blob = lzma.compress(planes.tobytes(), preset=9 | lzma.PRESET_EXTREME)
    return blob + bytes(max(0, -(-4 * z.size // _MAX_LZMA_EXPANSION) - len(blob)))


def _lzma_unpack(blob, count):
    """Inverse of :func:`_lzma_pack` for exactly ``count`` values (bounded)."""
    if 4 * count > _MAX_LZMA_EXPANSION * len(blob):
        raise ContainerError("connectivity section is corrupted (count too large for its data)")
    if count == 0:
        if len(blob):
            raise ContainerError("connectivity section is corrupted (lzma length)")
        return np.zeros(0, dtype=np.int64)
    try:
        dec = lzma.LZMADecompressor()
        raw = dec.decompress(bytes(blob), max_length=4 * count + 1)
    except lzma.LZMAError:
        raise ContainerError("connectivity section is corrupted (lzma)") from None
    if len(raw) != 4 * count or not dec.eof or any(dec.unused_data):
        raise ContainerError("connectivity section is corrupted (lzma length)")
    planes = np.frombuffer(raw, dtype=np.uint8).reshape(4, count)
    z = planes.T.copy().view("<u4").ravel().astype(np.int64)
    return varint.unzigzag(z)


class _Reader:
    """Bounds-checked cursor over a payload."""

    def __init__(self, payload):
        if not isinstance(payload, (bytes, bytearray, memoryview)):
            raise ContainerError("connectivity section is not bytes")
        self.data = bytes(payload)
        self.pos = 0

    def take(self, k):
        if k < 0 or self.pos + k > len(self.data):
            raise ContainerError("connectivity section is truncated")
        out = self.data[self.pos : self.pos + k]
        self.pos += k
        return out

    def varint(self):
        value, shift = 0, 0
        while True:
            byte = self.take(1)[0]
            value |= (byte & 0x7F) << shift
            if not byte & 0x80:
                break
            shift += 7
            if shift > 63:
                raise ContainerError("connectivity section is corrupted (varint)")
        if value > _MAX_COUNT:
            raise ContainerError("connectivity section is corrupted (count too large)")
        return value

    def counted_list(self):
        k = self.varint()
        if k > len(self.data) - self.pos:
            raise ContainerError("connectivity section is truncated")
        return np.array([self.varint() for _ in range(k)], dtype=np.int64)

    def counted_bytes(self):
        return self.take(self.varint())

    def rest(self):
        out = self.data[self.pos :]
        self.pos = len(self.data)
        return out


def _read_sections(reader):
    if reader.take(4) != _MAGIC:
        raise ContainerError("connectivity section has an unknown format")
    version, flags = reader.take(2)
    if version != _VERSION:
        raise ContainerError(f"connectivity section version {version} is not supported")
    if flags & ~_FLAG_PRESERVE_ORDER:
        raise ContainerError("connectivity section has unknown flags")
    names = ("n_vertices", "n_faces", "n_eb_components", "n_eb_triangles", "n_fallback_components")
    header = {name: reader.varint() for name in names}
    lists = {
        name: reader.counted_list()
        for name in ("skipped_pops", "handle_pairs", "dummies", "splits")
    }
    if any(len(lists[k]) % 2 for k in ("skipped_pops", "handle_pairs", "splits")):
        raise ContainerError("connectivity section is corrupted (odd pair list)")
    symbols = reader.counted_bytes()
    n_fallback = reader.varint()
    if n_fallback > header["n_faces"]:
        raise ContainerError("connectivity section is corrupted (fallback count)")
    fallback_blob = reader.counted_bytes()
    if not flags & _FLAG_PRESERVE_ORDER and reader.pos != len(reader.data):
        raise ContainerError("connectivity section has trailing bytes")
    return header, lists, symbols, n_fallback, fallback_blob, flags
