"""Attribute stage: what a mesh carries besides positions and triangles, as optional container sections.

The geometry and connectivity stages code positions and triangles; this
stage codes the rest (UVs with their seams, normals, materials, colours)
into the optional sections of format version 3 (``bitstream.OPTIONAL_TAGS``)
and gives it back. :func:`encode_mesh` runs ``codec.encode`` and then this
stage once (:func:`attach`, after the geometry is chosen); :func:`decode_mesh`
hands ``codec.decode`` a :class:`Decoding`, which the decoder calls before
the patch bases are rebuilt (:meth:`Decoding.columns`) and after
(:meth:`Decoding.finish`). Coders know nothing of either's internals
beyond the :class:`Context` they get. The bounds are ``codec.Settings``
fields (``uv_error``, ``uv_predictor``, ``normals``, ``normal_error``).

Coders
------
:data:`CODERS` (in :mod:`spectralc.attributes.coders`) maps a name to a *coder*: a module (or any object) with

``TAGS``
    The optional section tags it writes (each listed in
    ``bitstream.OPTIONAL_TAGS`` with the coder as owner).
``encode(source, context) -> {tag: bytes}``
    Code what ``source`` (a :class:`~spectralc.formats.base.Mesh`, in the
    input's indexing) carries; an empty dict when it has nothing to store.
    ``context.settings`` holds the bounds (``uv_error``, ``normals``, ...).
``decode(sections, context) -> {field: value}``
    Given the coder's own sections (only those present), the
    :class:`~spectralc.formats.base.Mesh` fields it restores, indexed like the
    decoded mesh (per decoded vertex, per decoded corner, per decoded face).
``carries(source, settings) -> list of str``
    The names (as in ``Mesh.dropped``) of what it will carry from ``source``.
``columns(sections, context) -> list of (k_p, d) arrays or None`` (optional)
    Spectral coders only: per patch, the dequantized coefficients of the
    signal the decoder should synthesise on the patch bases together with
    the geometry (``transform.synthesise`` with extra columns: each basis is
    rebuilt once). Row ``j`` of patch ``p`` multiplies basis vector ``j``;
    ``k_p`` is the geometry's kept count ``context.counts[p]`` (fewer rows
    are padded with zeros) or more, up to the patch size, if the count is
    a cluster boundary (the patch size always is): the decoder then
    rebuilds that many vectors. The synthesised signal is then
    ``context.signals[name]`` ((n, d), decoded vertex order) in ``decode``.

A spectral coder projects on the encoder side with
:meth:`Context.project`, which uses the bases the analysis kept, and
rebuilds what the decoder will with ``Context.synthesise_on``.

Indexing
--------
The connectivity coder renumbers vertices and reorders (and may rotate)
triangles. ``context.order[k]`` is the input vertex of decoded vertex ``k``
(per-vertex values: ``colors[context.order]``); ``context.corners[f, j]``
is the input's flat corner index (``3 * face + corner``) of decoded corner
``j`` of decoded face ``f`` (per-corner values:
``uv_indices.ravel()[context.corners]``; per-face ones:
``face_materials[context.corners[:, 0] // 3]``). Both exist on the encoder
side only; the decoder's context has the decoded mesh alone.

Examples
--------
>>> from spectralc import mesh_io
>>> mesh = mesh_io.read("sample_meshes/spot.obj")
>>> blob = encode_mesh(mesh, codec.Settings(step=1e-3)).blob
>>> decoded = decode_mesh(blob)
>>> decoded.uv is not None, decoded.uv_indices.shape == decoded.faces.shape
(True, True)
"""

from __future__ import annotations


import time
from dataclasses import dataclass, field, replace

import numpy as np

from .. import bitstream, codec, connectivity, transform
from ..errors import ParameterError
from ..formats.base import Mesh
from .coders import CODERS

__all__ = ["CODERS", "Context", "Decoding", "attach", "encode_mesh", "decode_mesh", "encode", "columns", "decode", "carried",
           "dropped", "section_owner", "corner_map"]


@dataclass
class Context:
    """What a coder may know about the mesh it codes attributes of.

    Attributes
    ----------
    faces : (m, 3) int64 array
        The decoded triangles (decoded vertex numbering, decoded face order,
        decoded first corner): what every per-corner and per-face value is
        indexed by.
    n_vertices : int
    members, local_edges : lists
        The patch layout (``transform.patch_layout``): decoded vertex indices
        of each patch, its inner edges in local indices.
    laplacian : str
    seeds : list of dicts
        Per patch, the probe seeds the basis is rebuilt with.
    counts : (n_patches,) int array
        Basis vectors the decoder rebuilds per patch (the geometry's kept counts).
    settings : codec.Settings or None
        The encode's settings (encoder side only).
    order : (n,) int array or None
        Input vertex of each decoded vertex (encoder side only).
    corners : (m, 3) int array or None
        Input flat corner index of each decoded corner (encoder side only).
    signals : dict
        Decoder side: name -> (n, d) signal synthesised from the coder's :func:`columns`.
    notes : list of str
        Lines a coder wants said to the user (the library prints nothing).
    positions_of : callable
        Returns the decoded positions ((n, 3), decoded vertex order); called
        lazily by :attr:`positions` (the encoder computes them only when a
        coder asks).
    project_on : callable or None
        Encoder side: ``project_on(signal)`` -> per-patch coefficients on the
        whole basis (``(n_p, d)`` each); see :meth:`project`.
    synthesise_on : callable or None
        Encoder side: ``synthesise_on(counts, coefficients)`` -> the (n, d)
        signal the decoder rebuilds from each patch's lowest ``counts[p]``
        coefficients (to verify a bound after the decoder's rounding).
    """

    faces: np.ndarray
    n_vertices: int
    members: list
    local_edges: list
    laplacian: str
    seeds: list
    counts: np.ndarray
    positions_of: object
    settings: object = None
    order: np.ndarray | None = None
    corners: np.ndarray | None = None
    project_on: object = None
    synthesise_on: object = None
    signals: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    _positions: np.ndarray | None = field(default=None, repr=False)

    @property
    def positions(self):
        """The decoded positions, (n, 3) in decoded vertex order (computed once, when first asked)."""
        if self._positions is None:
            self._positions = np.asarray(self.positions_of(), dtype=np.float64)
        return self._positions

    def project(self, signal):
        """Encoder side: a per-vertex signal ((n, d), decoded order) on every patch basis.

        Returns
        -------
        list of (n_p, d) float arrays
            All the coefficients of each patch; the decoder can use the first
            ``counts[p]`` of them (:func:`columns`).
        """
        if self.project_on is None:
            raise ValueError("projection is only available when encoding")
        return self.project_on(np.asarray(signal, dtype=np.float64))


def carried(source, settings):
    """Names (as in ``Mesh.dropped``) of what the attribute coders carry from ``source``.

    Nothing for format version 1 (``settings.progressive`` False), which has no optional sections.
    """
    if source is None or not getattr(settings, "progressive", True):
        return []
    return [name for coder in CODERS.values() for name in coder.carries(source, settings)]


def dropped(source, settings):
    """Names of what ``source`` carries that an encode with ``settings`` does not keep (for the warning)."""
    keep = set(carried(source, settings))
    return [name for name in source.dropped if name not in keep]


def encode(source, context):
    """The optional sections of every coder that has something of ``source`` to store.

    Parameters
    ----------
    source : formats.base.Mesh or None
        The mesh as read (input indexing); None codes nothing.
    context : Context
        Encoder side (``order``, ``corners``, ``settings`` set).

    Returns
    -------
    dict {tag: bytes}
        In :data:`CODERS` order; empty when there is nothing to store (the
        file then stays format version 2).
    """
    sections = {}
    if source is None:
        return sections
    for coder in CODERS.values():
        sections.update(coder.encode(source, context))
    return sections


def columns(sections, context):
    """Decoder side, before the bases are rebuilt: every spectral coder's coefficients, side by side.

    Returns
    -------
    names : list of (name, width)
        Which coder owns which extra columns, in order.
    coefficients : list of (k_p, w) float arrays or None
        Per patch, all the extra columns, zero-padded to ``k_p`` rows: the
        geometry's ``counts[p]``, or a coder's own count if larger (the
        decoder then rebuilds that many basis vectors and pads the
        geometry's coefficients with zeros); None when no coder has any.
    """
    names, parts = [], []
    for name, coder in CODERS.items():
        own = {tag: sections[tag] for tag in coder.TAGS if tag in sections}
        get = getattr(coder, "columns", None)
        if not own or get is None:
            continue
        per_patch = get(own, context)
        if per_patch is None:
            continue
        per_patch = [np.asarray(c, dtype=np.float64).reshape(len(c), -1) for c in per_patch]
        names.append((name, per_patch[0].shape[1] if per_patch else 0))
        parts.append(per_patch)
    if not parts:
        return [], None
    # Rows past a coder's own count, or past the geometry's, are zeros; the
    # longest is a cluster boundary, as every coder's and the geometry's count is.
    rows = [max(int(k), *(len(c) for c in row)) for k, row in zip(context.counts, zip(*parts))]
    return names, [np.hstack([np.vstack([c, np.zeros((r - len(c), c.shape[1]))]) for c in row])
                   for r, row in zip(rows, zip(*parts))]


def decode(sections, context, synthesised=None, names=()):
    """Decoder side: the Mesh fields every coder restores from its sections.

    Parameters
    ----------
    sections : dict {tag: bytes}
        The file's sections (only the coders' tags are looked at).
    context : Context
        Decoder side.
    synthesised : (n, w) float array, optional
        The extra columns :func:`columns` asked for, synthesised.
    names : list of (name, width)
        From :func:`columns`.

    Returns
    -------
    dict
        ``Mesh`` field -> value (``uv``, ``uv_indices``, ``normals``, ...).
    """
    start = 0
    for name, width in names:
        context.signals[name] = synthesised[:, start : start + width]
        start += width
    fields = {}
    for coder in CODERS.values():
        own = {tag: sections[tag] for tag in coder.TAGS if tag in sections}
        if own:
            fields.update(coder.decode(own, context))
    return fields


def attach(blob, analysis, source, settings, positions_of):
    """Encoder side, once: ``blob`` with the attribute sections of ``source`` added.

    Parameters
    ----------
    blob : bytes
        A version-2 container of ``analysis`` (:mod:`spectralc.encoder`).
    analysis : analysis.Analysis or analysis.Ordered
        What ``blob`` codes (``EncodeResult.ordered``).
    source : formats.base.Mesh or None
        The mesh the analysis came from (input indexing); None adds nothing.
    settings : codec.Settings
    positions_of : callable
        Returns the positions the decoder computes from ``blob``.

    Returns
    -------
    blob : bytes
        Version 3 when a coder stored something, else ``blob`` itself.
    notes : list of str
        What the coders want said (e.g. that normals are recomputed).
    """
    if source is None or not carried(source, settings):
        return blob, []
    context = encoder_context(blob, analysis, settings, positions_of)
    sections = encode(source, context)
    return (bitstream.add_sections(blob, sections) if sections else blob), context.notes


def encoder_context(blob, ordered, settings, positions_of):
    """The :class:`Context` of ``ordered`` encoded as ``blob``: the decoder's view plus the input's indexing.

    ``ordered`` is the ``analysis.Analysis`` (patches and bases known) or
    the ``analysis.Ordered`` mesh the file was written from. A predictive-mode
    file (``PRED``) has no patches: ``members``, ``counts``... are then None
    and :meth:`Context.project` is not available.
    """
    from ..analysis import synthesise_signal  # here: the CLI's light commands import this package

    faces = connectivity.decode(ordered.connectivity)[0]
    common = dict(faces=faces, n_vertices=ordered.n_vertices, laplacian=ordered.laplacian,
                  positions_of=positions_of, settings=settings, order=ordered.order,
                  corners=corner_map(ordered.faces, faces))
    version, sections, _ = bitstream.read_sections(blob)
    if "PRED" in sections or not hasattr(ordered, "patches"):  # the predictive mode won: no bases in the file
        return Context(members=None, local_edges=None, seeds=None, counts=None, **common)
    sizes = np.array([len(m) for m in ordered.members], dtype=np.int64)
    keep = bitstream.unpack_params(sections["PARM"], version).keep
    ids = np.empty(ordered.n_vertices, dtype=np.int64)
    for p, idx in enumerate(ordered.members):
        ids[idx] = p
    local_edges = transform.patch_edges(ordered.faces, ids, ordered.members)
    return Context(members=ordered.members, local_edges=local_edges, seeds=[p.seeds for p in ordered.patches],
                   counts=bitstream.unpack_keep(sections["KEEP"], sizes, keep),
                   project_on=lambda X: _project(ordered, local_edges, X),
                   synthesise_on=lambda counts, coefficients: synthesise_signal(ordered, counts, coefficients),
                   **common)


def _project(analysis, local_edges, X):
    """A per-vertex signal (decoder order) on every patch basis: ``Bᵀ M x`` per patch.

    Uses the bases :func:`analysis.analyse` kept in float64, else solves the patch again.
    """
    out = []
    for idx, e, p in zip(analysis.members, local_edges, analysis.patches):
        x = X[idx]
        if p.basis is not None and p.basis.dtype == np.float64:
            M = transform.patch_operator(analysis.laplacian, e, len(idx))[1]
            out.append(p.basis.T @ (x if M is None else M @ x))
        else:
            out.append(transform.analyse_patch(analysis.laplacian, e, x, np.zeros((len(idx), 0))).coefficients)
    return out


def encode_mesh(mesh, settings=None, progress=None, status=None):
    """Compress a :class:`~spectralc.formats.base.Mesh` with its UVs, normals and materials.

    ``codec.encode`` of its positions and triangles, then :func:`attach` of
    what it carries (format version 3 when there is something; a mesh
    without attributes gives ``codec.encode``'s bytes exactly).

    Returns
    -------
    codec.EncodeResult
        With ``notes`` from the coders; ``timings["attributes"]``.
    """
    settings = codec.Settings() if settings is None else settings
    kept = carried(mesh, settings)
    if "uv" in kept and settings.detail_layers:
        # Issue 11 item 4: a detail layer moves vertices along the surface by
        # more than the UV bound allows (its tangential step is a multiple of
        # the normal one), so a textured mesh keeps isotropic x/y/z coding.
        settings = replace(settings, detail_layers=False)
    on_bases = [name for coder in CODERS.values() if getattr(coder, "NEEDS_PATCH_BASES", False)
                for name in coder.carries(mesh, settings)]
    if on_bases and settings.mode != "spectral":
        # Such attributes are coded on the geometry's patch bases, which a
        # predictive-mode file does not have.
        if settings.mode == "predictive":
            raise ParameterError(f"{', '.join(on_bases)} are coded on the spectral patch bases: "
                                 "the predictive mode cannot carry them (use --mode spectral or auto)")
        settings = replace(settings, mode="spectral")
    result = codec.encode(mesh.vertices, mesh.faces, settings, progress=progress, status=status)
    if not kept:
        return result
    if result.ordered is None:
        result.notes.append("attributes are not carried together with unreferenced vertices "
                            "(--keep-unreferenced); dropped " + ", ".join(carried(mesh, settings)))
        return result
    t = time.perf_counter()
    blob = result.blob
    result.blob, result.notes = attach(blob, result.ordered, mesh, settings,
                                       lambda: codec.decode(blob, workers=settings.workers)[0])
    result.timings["attributes"] = time.perf_counter() - t
    return result


class Decoding:
    """The decoder's handle on the attribute stage: collects the decoded attributes in :attr:`fields`.

    :func:`spectralc.decoder.decode` calls :meth:`columns` with the decoded
    connectivity and patch layout before it rebuilds the bases, and
    :meth:`finish` with the positions after.
    """

    def __init__(self):
        self.fields = {}
        self.context = None
        self._sections = None
        self._names = []

    def columns(self, sections, faces, n_vertices, members, local_edges, laplacian, seeds, counts):
        """Per patch, the extra coefficient columns to synthesise with the geometry (None: none)."""
        self._sections = sections
        self.context = Context(faces, n_vertices, members, local_edges, laplacian, seeds, counts,
                               positions_of=lambda: self._positions)
        self._names, extra = columns(sections, self.context)
        return extra

    def finish(self, positions, signals):
        """Decode every coder's sections now that the positions (and extra columns) are known."""
        self._positions = positions
        self.fields.update(decode(self._sections, self.context, signals, self._names))


def decode_mesh(data, **options):
    """Decompress ``.spc`` bytes into a :class:`~spectralc.formats.base.Mesh` with its attributes.

    ``options`` are ``codec.decode``'s. The mesh's
    ``uv``/``uv_indices``, ``normals``/``normal_indices``,
    ``mtllib``/``material_names``/``face_materials`` are what the file
    carries (None or empty otherwise), indexed like its vertices and faces.

    Examples
    --------
    >>> from spectralc import mesh_io
    >>> m = mesh_io.read("sample_meshes/spot.obj")
    >>> out = decode_mesh(encode_mesh(m, codec.Settings(step=1e-3)).blob)
    >>> len(out.uv) == len(np.unique(m.uv_indices)), out.normals
    (True, None)
    """
    collector = Decoding()
    V, F = codec.decode(data, attributes=collector, **options)
    return Mesh(V, F, **collector.fields)


def section_owner(tag):
    """The name of the coder that writes section ``tag``, or None."""
    for name, coder in CODERS.items():
        if tag in coder.TAGS:
            return name
    return None


def corner_map(input_faces, decoded_faces):
    """For each decoded corner, the input's flat corner index (``3 * face + corner``).

    The connectivity coder keeps every triangle and its orientation but
    reorders triangles and may start one at another corner; equal
    triangles are matched in order.

    Parameters
    ----------
    input_faces : (m, 3) int array
        The input's triangles in decoded vertex numbering (input face order).
    decoded_faces : (m, 3) int array

    Returns
    -------
    (m, 3) int64 array

    Examples
    --------
    >>> corner_map(np.array([[0, 1, 2], [2, 1, 3]]), np.array([[1, 3, 2], [1, 2, 0]])).tolist()
    [[4, 5, 3], [1, 2, 0]]
    """
    a, sa = _canonical_rotation(np.asarray(input_faces, np.int64))
    b, sb = _canonical_rotation(np.asarray(decoded_faces, np.int64))
    oa = np.lexsort(a.T[::-1])
    ob = np.lexsort(b.T[::-1])
    if not np.array_equal(a[oa], b[ob]):
        raise ValueError("decoded triangles are not the input's")
    face_of = np.empty(len(b), dtype=np.int64)
    face_of[ob] = oa
    # decoded corner j is canonical corner (j - sb) of its face, input corner (j - sb + sa).
    j = np.arange(3)
    corner = (j[None, :] - sb[:, None] + sa[face_of][:, None]) % 3
    return 3 * face_of[:, None] + corner


def _canonical_rotation(F):
    """Each triangle rotated to its lexicographically smallest rotation, and the rotation used."""
    rotations = np.stack([np.roll(F, -s, axis=1) for s in range(3)], axis=1)  # (m, 3 rotations, 3)
    best = np.zeros(len(F), dtype=np.int64)
    for s in (1, 2):
        cand, cur = rotations[np.arange(len(F)), s], rotations[np.arange(len(F)), best]
        smaller = (cand[:, 0] < cur[:, 0]) | ((cand[:, 0] == cur[:, 0]) & (
            (cand[:, 1] < cur[:, 1]) | ((cand[:, 1] == cur[:, 1]) & (cand[:, 2] < cur[:, 2]))))
        best[smaller] = s
    return rotations[np.arange(len(F)), best], best
