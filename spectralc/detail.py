"""Detail stage: a low-frequency base in x/y/z and the rest in local frames (section ``DETL``).

The surface metric barely sees motion along the surface, and at high rates
tangential accuracy is most of a spectral file's bits. So the geometry is
coded in two layers on the same patch bases:

* the **base**: the lowest coefficients of each patch in x/y/z, coded by the
  ordinary sections (KEEP holds its counts, GEOM its levels, at step ``s``);
* the **detail**: position minus base, split at every vertex into one normal
  and two tangential scalar fields of a frame computed from the decoded base
  (:func:`vertex_frames`), projected on the patch basis; the normal
  coefficients take step ``s`` and the tangential ones ``alpha · s``.

Open boundaries keep their in-plane accuracy: each boundary vertex gets its
tangential residual quantized at ``s`` (boundary vertices are derived from
the connectivity, so only the levels are stored). The decoder rebuilds base
and detail with one basis rebuild per patch (width-6 coefficients in
:func:`transform.synthesise`).

Measured at equal surface RMS (geometry bits, P = 600; the prototype in
``../shared/experiments/normal_detail.py``): bunny at 1e-4 8.54 → 5.60 bpv,
horse 7.22 → 3.97 with ``alpha = 4`` and a base of 1/8. The price is
maximum error and vertex drift along the surface, so rate control
(:mod:`spectralc.rate_control`) chooses the layer, and none for the
``vertex`` error kind.

Examples
--------
>>> import trimesh
>>> s = trimesh.creation.icosphere(3)
>>> N, T1, T2 = vertex_frames(s.vertices, s.faces)
>>> bool(np.allclose(np.einsum("ij,ij->i", N, T1), 0) and np.allclose(np.linalg.norm(T2, axis=1), 1))
True
"""

from __future__ import annotations

import struct
import weakref
from dataclasses import dataclass, replace

import numpy as np

from . import entropy, outliers, varint
from .analysis import quantize_analysis, spectral_positions, trim_trailing_zeros
from .encoder import encode_levels
from .errors import ContainerError, ParameterError
from .surface import VertexDeviation, area_weighted_normals

#: DETL's fixed part: alpha (f64), base fraction (f64), byte lengths (u32) of
#: the detail-count table and of the detail levels' payload; those two and the
#: boundary levels' payload follow.
DETL_HEADER = struct.Struct("<ddII")
#: A vertex normal shorter than this (relative to the squared mean edge
#: length, the scale of a face cross product) is degenerate: the frame falls back to +z.
DEGENERATE_NORMAL = 1e-12
#: The tangent's reference axis is x unless the normal is within this cosine of ±x, then y.
AXIS_SWITCH_COSINE = 0.9
#: Layers rate control tries (base fraction, alpha), in this order, the next
#: only once the previous was set aside (flips, or max > 10x RMS). With the
#: outliers chosen by surface deviation (:func:`outlier_corrections`) the max
#: no longer holds alpha 8 back on dense meshes: at equal RMS near 1e-4 it
#: was 9 % smaller than alpha 4 on the bunny, 12 % on horse, 3 % on spot
#: (cheburashka: 5 %, but its max reached 14x the RMS, so alpha 4 there); near
#: 3e-4 within 1 % on bunny and horse.
#: Alpha 16 was within 2 % of alpha 8 on bunny and horse and broke 10x on
#: cheburashka; a base of 1/16 was 8 % smaller on the bunny at 3e-4 but 5 %
#: larger at 1e-4, and flipped more; a base of 1/4 was 3-9 % larger.
#: The base at 4 steps (third field, :attr:`Layer.base_step`): its tangential
#: error is still under the detail's (8 steps) and the detail's normal field
#: codes its normal error again; at equal surface RMS (alpha 8, bench/RESULTS.md)
#: bunny -8 % at 7e-5, -10 % at 1e-4, -15 % at 3e-4, horse -9 %, -12 %, -17 %;
#: a base at 8 steps was within 2 % of that and flipped 1.2e-3 of the bunny's
#: faces at 3e-4. Where the coarse base flips faces, the next layer competes.
CANDIDATES = ((0.125, 8.0, 4.0), (0.125, 8.0, 1.0), (0.125, 4.0, 1.0), (0.125, 2.0, 1.0))
#: Dead-zone rounding offset of the layer's own levels (detail, boundary and
#: outlier corrections; the base keeps :data:`quantization.ROUNDING_OFFSET`).
#: The decoder only multiplies by the step, so this is the encoder's choice.
#: Against 0.25 at equal RMS with alpha 8: bunny -1.5 % near 1e-4 (0.38 -1.2 %,
#: 0.5 +3 %) and -1.1 % near 3e-4, horse -1.2 %, spot -1.5 % near 1e-4.
DETAIL_ROUNDING_OFFSET = 0.32
#: From this many vertices a layer's per-patch products (projecting the detail fields, synthesising
#: them back) run on two threads: numpy's products release the GIL, and rate control codes a
#: layer four to six times on a mesh like horse (about 0.1 s of products each).
THREADED_VERTICES = 20000
#: Tangential step factors a file may hold (alpha = 1 is plain x/y/z accuracy).
ALPHA_RANGE = (1.0, 64.0)
#: Base step factors a layer may have (DSTP holds the inverse, the detail's step relative to PARM's).
BASE_STEP_RANGE = (1.0, 64.0)
#: DSTP: the detail's step relative to PARM's (the base's), f64 in [1/64, 1).
DSTP_FORMAT = struct.Struct("<d")


@dataclass(frozen=True)
class Layer:
    """How a detail layer splits the geometry.

    Attributes
    ----------
    base_fraction : float in (0, 1]
        The base keeps ``ceil(base_fraction · n_p)`` coefficients of each patch
        (rounded up to whole eigenvalue clusters; the KEEP table's target).
    alpha : float
        Tangential coefficients are quantized with ``alpha`` times the step.
    base_step : float
        The base is quantized with ``base_step`` times the step (section
        DSTP when it is not 1): its tangential error is far under the
        detail's (``alpha`` steps), and its normal error is coded again by
        the detail's normal field at the step.
    """

    base_fraction: float = 0.125
    alpha: float = 4.0
    base_step: float = 1.0

    def __post_init__(self):
        if not 0 < self.base_fraction <= 1:
            raise ParameterError(f"base fraction must be in (0, 1], got {self.base_fraction}")
        if not ALPHA_RANGE[0] <= self.alpha <= ALPHA_RANGE[1]:
            raise ParameterError(f"alpha must be in [{ALPHA_RANGE[0]:g}, {ALPHA_RANGE[1]:g}], got {self.alpha}")
        if not BASE_STEP_RANGE[0] <= self.base_step <= BASE_STEP_RANGE[1]:
            raise ParameterError(f"the base's step factor must be in [{BASE_STEP_RANGE[0]:g}, "
                                 f"{BASE_STEP_RANGE[1]:g}], got {self.base_step}")

    def steps(self, step):
        """``(base step, detail step)`` of a layer at ``step``, relative, as encoder and decoder compute them.

        The base (PARM's step) is ``base_step · step``; the detail's normal
        step is that times the DSTP ratio ``1 / base_step`` (the decoder's
        product, bit for bit; exactly ``step`` when ``base_step`` is 1).
        """
        base = float(self.base_step * step)
        return base, base * (1.0 / self.base_step)


@dataclass
class CodedLayer:
    """What the encoder writes for one layer, and what the decoder will return.

    Attributes
    ----------
    base_counts, detail_counts : (P,) int arrays
    base_levels, detail_levels : lists of (k_p, 3) int arrays
        Base in x/y/z; detail as (normal, t1, t2) levels.
    boundary_levels : (b, 2) int array
        Tangential corrections of the boundary vertices, at the step.
    positions : (n, 3) float array
        The decoded (centred) positions, before outlier corrections.
    """

    base_counts: np.ndarray
    base_levels: list
    detail_counts: np.ndarray
    detail_levels: list
    boundary_levels: np.ndarray
    positions: np.ndarray


def available(analysis):
    """Whether a layer can be coded for this analysis: Kirchhoff bases, all kept in float64."""
    return analysis.laplacian == "kirchhoff" and all(
        p.basis is not None and p.basis.dtype == np.float64 for p in analysis.patches)


def vertex_frames(vertices, faces):
    """Unit normal and two unit tangents at every vertex, identical in encoder and decoder.

    The normal is the area-weighted mean of the incident faces' normals; a
    vertex with no faces, or whose normals cancel, gets +z. The first tangent
    is the reference axis (x, or y where the normal is close to ±x) made
    orthogonal to the normal; the second is ``N × T1``.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    N, T1, T2 : (n, 3) float arrays
        Orthonormal at each vertex.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    n = len(V)
    N = area_weighted_normals(V, F)
    length = np.linalg.norm(N, axis=1)
    scale = float(np.mean(np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1)) ** 2) if len(F) else 1.0
    bad = ~np.isfinite(length) | (length <= DEGENERATE_NORMAL * max(scale, np.finfo(float).tiny))
    N[bad] = (0.0, 0.0, 1.0)
    N[~bad] /= length[~bad, None]
    reference = np.zeros((n, 3))
    near_x = np.abs(N[:, 0]) >= AXIS_SWITCH_COSINE
    reference[~near_x, 0] = 1.0
    reference[near_x, 1] = 1.0
    T1 = reference - np.einsum("ij,ij->i", reference, N)[:, None] * N
    T1 /= np.linalg.norm(T1, axis=1, keepdims=True)
    return N, T1, np.cross(N, T1)


def boundary_vertices(faces, n_vertices):
    """Mask of the vertices whose tangential residual is corrected: :func:`smoothing.boundary_vertices`."""
    # Imported here: smoothing loads scipy.sparse.linalg, which `encode --help` must not pay for.
    from .smoothing import boundary_vertices as mask

    return mask(faces, n_vertices)


def _scales(alpha):
    return np.array([1.0, alpha, alpha])


def compose(base, fields, frames):
    """Positions ``base + f_n N + f_1 T1 + f_2 T2`` from the detail fields ``(n, 3)`` in ``frames``."""
    N, T1, T2 = frames
    return base + fields[:, :1] * N + fields[:, 1:2] * T1 + fields[:, 2:3] * T2


def _per_patch(func, threads, *per_patch):
    """``[func(*args) for args in zip(*per_patch)]``, on ``threads`` threads when more than one.

    Each patch's products are the same operations on either path, so the same doubles.
    """
    if threads <= 1:
        return [func(*args) for args in zip(*per_patch)]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(func, *per_patch))


def code_layer(analysis, layer, step):
    """Quantize an analysis as base + detail for ``layer`` at ``step`` (encoder side).

    Parameters
    ----------
    analysis : analysis.Analysis
        With float64 bases kept (:func:`available`).
    layer : Layer
    step : float
        Relative quantization step of the normal field (the base's is
        ``layer.base_step`` times it, :meth:`Layer.steps`).

    Returns
    -------
    CodedLayer
    """
    if not available(analysis):
        raise ParameterError("a detail layer needs the Kirchhoff Laplacian and every patch basis kept")
    base_step, fine = layer.steps(step)
    base_counts, base_levels = quantize_analysis(analysis, layer.base_fraction, base_step)
    base = spectral_positions(analysis, base_counts, base_levels, analysis.quantizer(base_step))
    quantizer = analysis.quantizer(fine)
    frames = vertex_frames(base, analysis.faces)
    residual = analysis.vertices - analysis.origin - base
    fields = np.stack([np.einsum("ij,ij->i", residual, T) for T in frames], axis=1)
    scales = _scales(layer.alpha)
    threads = 2 if analysis.n_vertices >= THREADED_VERTICES else 1
    levels = _per_patch(lambda idx, p: quantizer.quantize((p.basis.T @ fields[idx]) / scales, DETAIL_ROUNDING_OFFSET),
                        threads, analysis.members, analysis.patches)
    detail_counts, detail_levels = trim_trailing_zeros(analysis, levels)
    decoded = np.empty_like(fields)
    parts = _per_patch(lambda p, k, q: p.basis[:, :k] @ (quantizer.dequantize(q) * scales),
                       threads, analysis.patches, detail_counts, detail_levels)
    for idx, part in zip(analysis.members, parts):
        decoded[idx] = part
    X = compose(base, decoded, frames)
    boundary = _boundary(analysis)
    boundary_levels = _boundary_levels(analysis.vertices - analysis.origin - X, frames, boundary, quantizer)
    X = _apply_boundary(X, frames, boundary, boundary_levels, quantizer)
    return CodedLayer(base_counts, base_levels, detail_counts, detail_levels, boundary_levels, X)


def outlier_corrections(analysis, coded, quantizer, factor, chosen=None):
    """:mod:`spectralc.outliers` corrections of a coded layer's positions (none for ``factor <= 0``).

    A layer moves every vertex along the surface by about ``alpha`` times
    what it moves it off it, so the plain rule (the vertices displaced most)
    spends the corrections on drift the metric does not see. Here a vertex
    is chosen by how far the surfaces are apart at it
    (:class:`surface.VertexDeviation`: at the vertex, its edges' midpoints
    and its faces' centroids, both directions), with :func:`outliers.select`'s
    threshold and cap, and corrected by its whole residual (the OUTL section
    is the plain files'; the decoder does not know the difference). Measured
    with alpha 4 and a base of 1/8 (1 % of the vertices either way, vertices
    and edges only): max/RMS on horse at step 3.5e-4 23.2 -> 6.8 (15.4 with
    the displacement rule), the bunny 12.8 -> 6.0, cheburashka 11.6 -> 9.2,
    fandisk 12.1 -> 7.7 at step 1e-3, for the same section size or less and
    a lower RMS. The centroids: cheburashka's rate-controlled file at 1e-4,
    max/RMS on ``compare``'s samples 10.25 -> 8.8.

    Parameters
    ----------
    chosen : (k,) int array, optional
        The vertices to correct (default: :func:`select_outliers` of the
        coded positions); rate control's estimates pass a nearby step's.

    Returns
    -------
    indices : (k,) int64 array
        The chosen vertices whose residual is at least a step.
    levels : (k, 3) int array
    """
    if factor <= 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    if chosen is None:
        chosen = select_outliers(analysis, coded.positions, factor)
    residual = analysis.vertices - analysis.origin - coded.positions
    levels = quantizer.quantize(residual[chosen], DETAIL_ROUNDING_OFFSET)
    keep = np.any(levels != 0, axis=1)  # a residual below the step is not worth its index
    return chosen[keep], levels[keep]


def _boundary(analysis):
    """:func:`boundary_vertices` of an analysis, found once (:func:`_per_analysis`)."""
    cache = _per_analysis(analysis)
    if "boundary" not in cache:
        cache["boundary"] = boundary_vertices(analysis.faces, analysis.n_vertices)
    return cache["boundary"]


def select_outliers(analysis, positions, factor):
    """The vertices :func:`outlier_corrections` corrects: :func:`outliers.select` of the surface deviation.

    ``positions`` are centred (the analysis's origin removed), as :attr:`CodedLayer.positions`.
    """
    if factor <= 0:
        return np.zeros(0, dtype=np.int64)
    original = analysis.vertices - analysis.origin
    return outliers.select(_deviation(analysis, original)(positions), factor)


#: What the layer derives from the last analysis it coded and keeps (rate control codes one
#: analysis many times): its :class:`surface.VertexDeviation` and boundary mask, dropped with
#: the analysis's vertex array.
_PER_ANALYSIS = {}


def _per_analysis(analysis):
    """The cache dict of ``analysis`` (a new one when the analysis is not the last one seen)."""
    key = _PER_ANALYSIS.get("key")
    if key is None or key[0]() is not analysis.vertices or key[1]() is not analysis.faces:
        _PER_ANALYSIS.clear()
        _PER_ANALYSIS["key"] = (weakref.ref(analysis.vertices), weakref.ref(analysis.faces))
        weakref.finalize(analysis.vertices, _drop_dead_analysis)
    return _PER_ANALYSIS


def _drop_dead_analysis():
    """Empty :data:`_PER_ANALYSIS` once its analysis's vertices are gone (an older analysis's end keeps it)."""
    key = _PER_ANALYSIS.get("key")
    if key is not None and key[0]() is None:
        _PER_ANALYSIS.clear()


def _deviation(analysis, original):
    cache = _per_analysis(analysis)
    if "meter" not in cache:
        cache["meter"] = VertexDeviation(original, analysis.faces)
    return cache["meter"]


@dataclass
class LayerFile:
    """An analysis coded as one layer at one step: what the container holds and what the decoder returns.

    Attributes
    ----------
    layer : Layer
    step : float
    coded : CodedLayer
    corrections : (indices, levels)
        The OUTL corrections (:func:`outlier_corrections`).
    selected : (s,) int64 array
        The vertices chosen for correction (:func:`select_outliers`, or the caller's).
    positions : (n, 3) float array
        The decoded positions (with the analysis's origin, corrections applied).
    """

    layer: Layer
    step: float
    coded: CodedLayer
    corrections: tuple
    selected: np.ndarray
    positions: np.ndarray


def code(analysis, layer, step, outlier_factor=outliers.DEFAULT_FACTOR, chosen=None):
    """Code an analysis as base + detail for ``layer`` at ``step``, with its outlier corrections.

    Parameters
    ----------
    analysis : analysis.Analysis
    layer : Layer
    step : float
    outlier_factor : float
    chosen : (k,) int array, optional
        Vertices to correct instead of choosing them (:func:`outlier_corrections`).

    Returns
    -------
    LayerFile
    """
    quantizer = analysis.quantizer(layer.steps(step)[1])
    coded = code_layer(analysis, layer, step)
    selected = select_outliers(analysis, coded.positions, outlier_factor) if chosen is None else chosen
    idx, fix = outlier_corrections(analysis, coded, quantizer, outlier_factor, selected)
    X = coded.positions.copy()
    outliers.apply(X, idx, fix, quantizer)
    return LayerFile(layer, step, coded, (idx, fix), selected, X + analysis.origin)


def container(analysis, coding):
    """Container bytes of a :class:`LayerFile` (format version 3, sections DETL and DSTP).

    The required sections hold the base (keep code ``layer.base_fraction``,
    PARM's step the base's), written by :func:`encoder.encode_levels`; DETL
    holds the rest, DSTP the detail's step relative to the base's when they differ.
    """
    coded, layer = coding.coded, coding.layer
    sizes = np.array([len(m) for m in analysis.members], dtype=np.int64)
    extra = {"DETL": pack(coded, layer, sizes)}
    if layer.base_step != 1.0:
        extra["DSTP"] = DSTP_FORMAT.pack(1.0 / layer.base_step)
    return encode_levels(analysis, layer.base_fraction, analysis.quantizer(layer.steps(coding.step)[0]),
                         coded.base_counts, coded.base_levels, coding.corrections, extra=extra,
                         synthesis_counts=np.maximum(coded.base_counts, coded.detail_counts))


def encode(analysis, layer, step, outlier_factor=outliers.DEFAULT_FACTOR):
    """Container bytes of an analysis coded as base + detail: :func:`container` of :func:`code`."""
    return container(analysis, code(analysis, layer, step, outlier_factor))


def reconstruct(analysis, layer, step, outlier_factor=outliers.DEFAULT_FACTOR):
    """The positions the decoder returns for a layer at ``step``, without a container (as :func:`analysis.reconstruct`)."""
    return code(analysis, layer, step, outlier_factor).positions


def _boundary_levels(residual, frames, boundary, quantizer):
    """Tangential residual of the boundary vertices, quantized at the step: ``(b, 2)`` levels."""
    _, T1, T2 = frames
    r = residual[boundary]
    return quantizer.quantize(np.stack([np.einsum("ij,ij->i", r, T[boundary]) for T in (T1, T2)], axis=1),
                              DETAIL_ROUNDING_OFFSET)


def _apply_boundary(X, frames, boundary, levels, quantizer):
    _, T1, T2 = frames
    t = quantizer.dequantize(levels)
    X = X.copy()
    X[boundary] += t[:, :1] * T1[boundary] + t[:, 1:] * T2[boundary]
    return X


def pack(coded, layer, sizes):
    """DETL payload: :data:`DETL_HEADER`, the detail counts, the detail levels, the boundary levels.

    The detail counts are KEEP-style zigzag varints relative to the whole
    patch; both level streams are entropy-coded (:mod:`spectralc.entropy`),
    the detail with band contexts of its own (normal and tangential fields
    are separate axes), the boundary with one context per tangent.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    counts = varint.pack(varint.zigzag(sizes - np.asarray(coded.detail_counts, dtype=np.int64)))
    contexts, n_contexts = entropy.band_contexts(sizes, coded.detail_counts)
    rows = np.concatenate(coded.detail_levels) if coded.detail_levels else np.zeros((0, 3), np.int64)
    detail_payload = entropy.encode_integers(rows.ravel(), contexts, n_contexts)
    boundary_payload = entropy.encode_integers(coded.boundary_levels.ravel(), *_tangent_contexts(len(coded.boundary_levels)))
    header = DETL_HEADER.pack(layer.alpha, layer.base_fraction, len(counts), len(detail_payload))
    return header + counts + detail_payload + boundary_payload


def unpack(payload, sizes, n_boundary):
    """Inverse of :func:`pack`: ``(layer, detail_counts, detail_levels (N, 3), boundary_levels (b, 2))``."""
    if len(payload) < DETL_HEADER.size:
        raise ContainerError("detail section is truncated")
    alpha, base_fraction, counts_len, detail_len = DETL_HEADER.unpack_from(payload)
    try:
        layer = Layer(base_fraction, alpha)
    except ParameterError as exc:
        raise ContainerError(f"detail section is corrupted ({exc})") from None
    sizes = np.asarray(sizes, dtype=np.int64)
    rest = payload[DETL_HEADER.size :]
    used = counts_len
    if counts_len + detail_len > len(rest):
        raise ContainerError("detail section is corrupted")
    counts = sizes - varint.unzigzag(varint.unpack(rest[:counts_len], len(sizes), "detail-count table"))
    if np.any(counts < 1) or np.any(counts > sizes):
        raise ContainerError("detail section is corrupted")
    contexts, n_contexts = entropy.band_contexts(sizes, counts)
    detail = entropy.decode_integers(rest[used : used + detail_len], contexts, n_contexts)
    if len(detail) != 3 * int(counts.sum()):
        raise ContainerError("detail section has the wrong number of coefficients")
    boundary = entropy.decode_integers(rest[used + detail_len :], *_tangent_contexts(n_boundary))
    return layer, counts, detail.reshape(-1, 3), boundary.reshape(n_boundary, 2)


def _tangent_contexts(count):
    return np.tile(np.arange(2, dtype=np.int64), count), 2


@dataclass
class StoredLayer:
    """A DETL section as the decoder uses it (:func:`read`)."""

    layer: Layer
    counts: np.ndarray
    levels: np.ndarray  # (Σ counts, 3): normal, t1, t2
    boundary_levels: np.ndarray
    quantizer: object

    def stack(self, base_coefficients):
        """Per patch, base (x/y/z) and detail (as lengths) side by side, zero-padded to one count.

        The width-6 arrays let :func:`transform.synthesise` rebuild both
        layers on one basis rebuild; the larger of the two counts is
        cluster-aligned since both are.
        """
        scales = _scales(self.layer.alpha)
        details = np.split(self.quantizer.dequantize(self.levels) * scales, np.cumsum(self.counts)[:-1])
        stacked = []
        for b, d in zip(base_coefficients, details):
            c = np.zeros((max(len(b), len(d)), 6))
            c[: len(b), :3] = b
            c[: len(d), 3:] = d
            stacked.append(c)
        return stacked

    def positions(self, synthesised, faces):
        """Centred positions from the width-6 synthesis (base, detail fields) and the boundary corrections."""
        base = synthesised[:, :3]
        frames = vertex_frames(base, faces)
        X = compose(base, synthesised[:, 3:], frames)
        boundary = boundary_vertices(faces, len(base))
        return _apply_boundary(X, frames, boundary, self.boundary_levels, self.quantizer)


def finish(synthesised, faces, layer, corrections, quantizer):
    """Decoded centred positions: the layer composed (when the file has one), then the OUTL corrections.

    Parameters
    ----------
    synthesised : (n, 3) or (n, 6) float array
        The patch synthesis: positions, or base and detail fields side by side (:meth:`StoredLayer.stack`).
    faces : (m, 3) int array
    layer : StoredLayer or None
    corrections : bytes or None
        The OUTL payload, for a complete decode (its residuals are against the composed positions,
        at the layer's step when there is a layer).
    quantizer : quantization.Quantizer
        PARM's.
    """
    X = synthesised if layer is None else layer.positions(synthesised, faces)
    if corrections is not None:
        fix_idx, fix_levels = outliers.unpack(corrections, len(X))
        outliers.apply(X, fix_idx, fix_levels, quantizer if layer is None else layer.quantizer)
    return X


def read(payload, sizes, faces, n_vertices, quantizer, keep, step_ratio=None):
    """The DETL section of a file, checked against its patches, boundary and PARM's keep code (decoder side).

    ``step_ratio`` is the DSTP payload, if the file has one: the detail's
    step relative to PARM's ``quantizer`` (the base's); else they are equal.
    """
    n_boundary = int(np.count_nonzero(boundary_vertices(faces, n_vertices)))
    if step_ratio is not None:
        if len(step_ratio) != DSTP_FORMAT.size:
            raise ContainerError("detail step section has the wrong length (corrupted?)")
        (ratio,) = DSTP_FORMAT.unpack(step_ratio)
        if not 1.0 / BASE_STEP_RANGE[1] <= ratio < 1.0:
            raise ContainerError(f"detail step section is corrupted (ratio {ratio!r})")
        quantizer = replace(quantizer, step=quantizer.step * ratio)  # PARM's quantizer at the detail's step
    stored = StoredLayer(*unpack(payload, sizes, n_boundary), quantizer)
    if stored.layer.base_fraction != keep:
        raise ContainerError("detail section does not match the parameters' base fraction (corrupted?)")
    return stored

