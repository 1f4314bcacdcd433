"""Analysis stage: a mesh taken apart once, for any number of encodings.

:func:`analyse` runs the encoder's expensive stages (connectivity coding,
partition, per-patch eigendecomposition and projection) once; everything
that depends on the kept coefficients and the step (:func:`kept_counts`,
:func:`quantize_analysis`, :func:`probe_sums`, :func:`reconstruct`) reuses
it, which is what lets rate control try many settings on one
eigendecomposition.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from . import bitstream, connectivity, outliers, transform
from .eigenbasis import cluster_aligned_count, lowest_pairs_patches, parse_count, resolve_count
from .mesh_io import validate
from .quantization import Quantizer, step_unit

#: Target vertices per patch (cost grows as its square per vertex).
DEFAULT_PATCH_SIZE = 600
#: :func:`analyse` keeps the patch bases in memory up to this many bytes.
KEEP_BASES_LIMIT = 1 << 30
#: When not every basis fits in :data:`KEEP_BASES_LIMIT`, even as float16
#: (above about 900,000 vertices at the default patch size), only a spread
#: sample of float16 bases this large stays in memory: rate control estimates
#: on it (:func:`basis_sample`). The others go to a temporary
#: :class:`transform.BasisFile`, read back only for a file it codes and
#: measures (or, where they cannot be written, are solved again then). On
#: the 1M-vertex benchmark mesh that is 373 of 1,712 patches in memory
#: (bench/RESULTS.md, issue 10).
SAMPLE_BASES_LIMIT = 1 << 28


@dataclass
class Analysis:
    """A mesh in the decoder's vertex order, partitioned and spectrally analysed.

    Everything :func:`spectralc.encoder.encode_analysis` needs to write a
    container for any ``keep`` and ``step`` without another eigendecomposition.
    """

    vertices: np.ndarray  # decoder order, not centred
    faces: np.ndarray  # decoder order
    connectivity: bytes
    origin: np.ndarray
    diagonal: float
    patch_size: int
    laplacian: str
    members: list
    patches: list  # of transform.PatchAnalysis
    timings: dict = field(default_factory=dict)
    order: np.ndarray | None = None  # input vertex of each decoder-order vertex
    #: What is derived from the analysis once and reused (:func:`basis_sample`, :func:`spectral_positions`).
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_vertices(self):
        return len(self.vertices)

    def quantizer(self, step):
        """The :class:`Quantizer` of relative ``step`` on this mesh."""
        return Quantizer(step, self.diagonal)


@dataclass
class Ordered:
    """A mesh in the decoder's vertex order with its connectivity payload: what every geometry mode starts from.

    :class:`Analysis` has the same attributes (and the spectral analysis on top).
    """

    vertices: np.ndarray  # decoder order, not centred
    faces: np.ndarray  # decoder order
    connectivity: bytes
    origin: np.ndarray
    diagonal: float
    patch_size: int
    laplacian: str
    order: np.ndarray | None = None  # input vertex of each decoder-order vertex

    @property
    def n_vertices(self):
        return len(self.vertices)


def split_unreferenced(vertices, faces):
    """The vertices some face uses, with the faces renumbered, and the others.

    Returns
    -------
    surface : (k, 3) float array
        The referenced vertices, in input order.
    faces : (m, 3) int64 array
        ``faces`` indexing ``surface``.
    unreferenced : (n − k,) int64 array
        Input indices of the vertices no face uses, ascending.

    Examples
    --------
    >>> S, F, u = split_unreferenced(np.eye(4, 3), [[0, 2, 3]])
    >>> F.tolist(), u.tolist()
    ([[0, 1, 2]], [1])
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    if used.all():  # the usual case: no copies (73 MB on a 1M-vertex mesh)
        return V, F, np.zeros(0, dtype=np.int64)
    new = np.cumsum(used) - 1
    return V[used], new[F], np.flatnonzero(~used)


def decoder_order(vertices, faces, patch_size=DEFAULT_PATCH_SIZE, laplacian="kirchhoff", preserve_order=False):
    """Check a mesh, code its connectivity and renumber it in the order the decoder will return.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    patch_size : int
    laplacian : {"kirchhoff", "tutte"}
        Recorded in PARM (checked here).
    preserve_order : bool
        See :func:`analyse`.

    Returns
    -------
    Ordered
    """
    V, F = validate(vertices, faces)
    bitstream.check_laplacian(laplacian)
    patch_size = bitstream.check_patch_size(patch_size)
    bitstream.check_mesh_size(len(V), len(F))
    conn, order = connectivity.encode(F, len(V), preserve_order=preserve_order)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    V, F = V[order], inverse[F]
    lo, hi = V.min(axis=0), V.max(axis=0)
    return Ordered(V, F, conn, (lo + hi) / 2.0, step_unit(V), patch_size, laplacian, order)


def analyse(vertices, faces, patch_size=DEFAULT_PATCH_SIZE, laplacian="kirchhoff", workers=None,
            keep_bases="auto", progress=None, preserve_order=False):
    """Run the encoder's expensive stages once: connectivity, partition, eigenbases, projection.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    patch_size : int
        Target vertices per patch (cost grows as its square per vertex).
    laplacian : {"kirchhoff", "tutte"}
        A codec operator (:data:`bitstream.LAPLACIAN_CODES`).
    workers : int, optional
        Processes for the per-patch eigendecompositions (default: all CPUs).
    keep_bases : bool or "auto"
        Keep every patch basis (8·Σn_p² bytes) so that :func:`reconstruct`
        needs no second eigendecomposition; "auto" keeps what fits in
        :data:`KEEP_BASES_LIMIT` (:func:`transform.basis_dtypes`: rounded
        bases, then only some of them, for big meshes).
    progress : callable, optional
        Called as ``progress(done, total)`` after each patch (for a progress bar).
    preserve_order : bool
        Keep the input vertex order in the decoded mesh (the connectivity
        coder then stores a permutation, which costs bits).

    Returns
    -------
    Analysis
    """
    timings = {}
    t = time.perf_counter()
    ordered = decoder_order(vertices, faces, patch_size, laplacian, preserve_order)
    V, F, conn, patch_size = ordered.vertices, ordered.faces, ordered.connectivity, ordered.patch_size
    timings["connectivity"] = time.perf_counter() - t

    t = time.perf_counter()
    members, local_edges = transform.patch_layout(F, len(V), patch_size)
    timings["partition"] = time.perf_counter() - t

    t = time.perf_counter()
    origin = ordered.origin
    X = V - origin
    R = bitstream.checksum_probes(len(V))
    spill = None
    if keep_bases == "auto":
        storage = transform.basis_dtypes([len(idx) for idx in members], KEEP_BASES_LIMIT, SAMPLE_BASES_LIMIT)
        # The patches outside the sample are solved without forming their basis, which
        # rate control only reads rounded, once or twice (0.72x their solve's time).
        # Which ones is a function of the mesh alone, so the file does not depend on
        # where the patches are solved.
        reducible = transform.reducible(laplacian)
        reduced = [dt is None and reducible for dt in storage]
        if None in storage and transform.solved_here():
            spill = transform.BasisFile([len(idx) for idx in members], reducible)
            storage = [spill.slot(i) if dt is None else dt for i, dt in enumerate(storage)]
    else:
        storage = [np.float64 if keep_bases else None] * len(members)
        reduced = [False] * len(members)
    jobs = [(laplacian, e, X[idx], R[idx], dt, r) for idx, e, dt, r in zip(members, local_edges, storage, reduced)]
    patches = transform.run_patches(transform.analyse_patch, jobs, transform.workers_for(len(V), workers), progress)
    for p in patches:
        if isinstance(p.basis, transform.SpilledBasis):
            p.basis.owner = spill  # its descriptor stays open while a basis needs it
    timings["transform"] = time.perf_counter() - t
    return Analysis(V, F, conn, origin, ordered.diagonal, patch_size, laplacian, members, patches, timings,
                    ordered.order)


def kept_counts(analysis, keep):
    """Coefficients kept per patch for ``keep`` (:func:`eigenbasis.parse_count`), cluster-aligned.

    Returns
    -------
    (n_patches,) int array
    """
    keep = parse_count(keep)
    return np.array([cluster_aligned_count(p.cluster_bounds, resolve_count(keep, len(p.eigenvalues)))
                     for p in analysis.patches], dtype=np.int64)


def quantize_analysis(analysis, keep, step):
    """Kept coefficient counts and integer levels of every patch for ``keep`` and ``step``.

    Parameters
    ----------
    analysis : Analysis
    keep : float or int
        Fraction of each patch's coefficients to keep (``0 < keep <= 1``) or
        a count per patch (a whole number > 1). Rounded up to whole
        eigenvalue clusters; all-zero high-frequency tails are dropped.
    step : float
        Quantization step relative to the bounding-box diagonal.

    Returns
    -------
    counts : (n_patches,) int array
    levels : list of (counts[p], 3) int arrays
    """
    quantizer = analysis.quantizer(step)
    counts = kept_counts(analysis, keep)
    levels = [quantizer.quantize(p.coefficients[:k]) for p, k in zip(analysis.patches, counts)]
    return trim_trailing_zeros(analysis, levels)


def trim_trailing_zeros(analysis, levels):
    """Drop each patch's all-zero high-frequency tail (kept cluster-aligned, at least one coefficient).

    The dead-zone quantizer zeroes most high frequencies; not storing them
    saves their bits, and the cut is recorded in the KEEP table.

    Returns
    -------
    counts : (n_patches,) int array
    levels : list of (counts[p], 3) int arrays
    """
    trimmed_counts, trimmed = [], []
    for p, q in zip(analysis.patches, levels):
        nz = np.flatnonzero(np.any(q != 0, axis=1))
        k = cluster_aligned_count(p.cluster_bounds, int(nz[-1]) + 1 if nz.size else 1)
        trimmed_counts.append(k)
        trimmed.append(q[:k])
    return np.array(trimmed_counts, dtype=np.int64), trimmed


def probe_sums(analysis, counts, levels, quantizer):
    """The CHCK sums of the centred reconstruction, computed in coefficient space.

    ``probe_projection[:, 3j + a] = Bᵀ R[:, 3j + a]``, so
    ``Σ R[:, 3j + a] · X_a = Σ_a (Bᵀ R_a)ᵀ c_a`` with no basis in memory.
    """
    sums = np.zeros(bitstream.CHECKSUM_PROBES)
    for p, k, q in zip(analysis.patches, counts, levels):
        P = p.probe_projection[:k].reshape(k, bitstream.CHECKSUM_PROBES, 3)
        sums += np.einsum("kja,ka->j", P, quantizer.dequantize(q))
    return sums


def coefficient_terms(analysis, counts, levels, quantizer):
    """What each kept coefficient adds to the probe-0 checksum sum and takes off the squared error.

    Parseval in coefficient space: a decode from any subset of the kept
    coefficients has squared error ``total − Σ gain`` over the subset, where
    ``total = Σ c²`` over every coefficient (kept or not) and a kept
    coefficient's gain is ``c² − (c − ĉ)²`` (``ĉ`` dequantized). Exact for
    the orthonormal Kirchhoff basis, in the ``M`` norm for Tutte's.

    Returns
    -------
    probe : (Σ counts,) float array
        Rows in patch order, then eigenvalue order (as :func:`entropy.band_contexts`).
    gain : (Σ counts,) float array
    total : float
    """
    probe, gain = [], []
    total = 0.0
    for p, k, q in zip(analysis.patches, counts, levels):
        c, c_hat = p.coefficients[:k], quantizer.dequantize(q)
        probe.append(np.einsum("ka,ka->k", p.probe_projection[:k, :3], c_hat))
        gain.append(np.sum(c**2 - (c - c_hat) ** 2, axis=1))
        total += float(np.sum(p.coefficients**2))
    return np.concatenate(probe), np.concatenate(gain), total


def outlier_corrections(analysis, counts, levels, quantizer, factor, workers=None):
    """Indices and residual levels of :mod:`spectralc.outliers` for this reconstruction (none for ``factor <= 0``)."""
    if factor <= 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    X = spectral_positions(analysis, counts, levels, quantizer, workers)
    return outliers.corrections(analysis.vertices - analysis.origin, X, quantizer, factor)


def reconstruct(analysis, keep, step, outlier_factor=outliers.DEFAULT_FACTOR, workers=None):
    """The positions the decoder would return for these settings, without a container.

    Uses the bases kept by :func:`analyse` (``keep_bases``); without them it
    rebuilds each patch basis the way the decoder does.

    Returns
    -------
    (n, 3) float array, in the analysis's (decoder's) vertex order
    """
    quantizer = analysis.quantizer(step)
    counts, levels = quantize_analysis(analysis, keep, step)
    X = spectral_positions(analysis, counts, levels, quantizer, workers)
    if outlier_factor > 0:
        idx, fix = outliers.corrections(analysis.vertices - analysis.origin, X, quantizer, outlier_factor)
        outliers.apply(X, idx, fix, quantizer)
    return X + analysis.origin


def spectral_positions(analysis, counts, levels, quantizer, workers=None):
    """Centred reconstruction from integer levels, with kept bases or by re-solving each patch.

    Where some bases are not in memory (solved again, or read from a
    :class:`transform.BasisFile`), the last result is remembered
    (``analysis.cache``): rate control codes a file and then measures the
    same reconstruction.
    """
    unsolved = [i for i, p in enumerate(analysis.patches) if p.basis is None]
    key = None
    if unsolved or basis_sample(analysis) is not None:
        digest = hashlib.blake2b(np.asarray(counts, dtype=np.int64).tobytes(), digest_size=16)
        for q in levels:
            digest.update(np.ascontiguousarray(q, dtype=np.int64).data)
        key = (quantizer.step, quantizer.diagonal, digest.digest())
        cached = analysis.cache.get("positions")
        if cached is not None and cached[0] == key:
            return cached[1].copy()
    coeffs = [quantizer.dequantize(q) for q in levels]
    X = np.empty((analysis.n_vertices, 3))
    centred = analysis.vertices - analysis.origin
    spilled = []
    for i, (idx, p, c) in enumerate(zip(analysis.members, analysis.patches, coeffs)):
        if isinstance(p.basis, transform.SpilledBasis):
            spilled.append(i)
        elif p.basis is not None:
            X[idx] = p.synthesise(centred[idx], c)
    if spilled:
        # Read and applied by this machine's workers, which inherit the file's descriptor
        # (each basis is megabytes, read once per reconstruction), never by a cluster's.
        jobs = [(analysis.patches[i].basis, centred[analysis.members[i]], analysis.patches[i].coefficients,
                 coeffs[i]) for i in spilled]
        for i, Xp in zip(spilled, transform.run_patches(transform.synthesise_kept, jobs, workers, here=True)):
            X[analysis.members[i]] = Xp
    if unsolved:
        _synthesise_unsolved(analysis, unsolved, coeffs, X, workers)
    if key is not None:
        analysis.cache["positions"] = (key, X.copy())
    return X


def basis_sample(analysis):
    """The patches whose bases are in memory, as an :class:`Analysis` of their own; None if every basis is.

    What rate control estimates on when the bases did not all fit
    (:data:`SAMPLE_BASES_LIMIT`): the sampled patches' vertices and the faces
    between them, in the analysis's coordinates (same origin, same diagonal,
    so steps and relative errors mean the same). Made once per analysis.

    Returns
    -------
    Analysis or None
        ``order`` maps each sample vertex to its vertex in ``analysis``.
    """
    in_memory = [isinstance(p.basis, np.ndarray) for p in analysis.patches]
    if all(in_memory):
        return None
    if "sample" not in analysis.cache:
        picked = np.flatnonzero(in_memory).tolist()
        idx = np.concatenate([analysis.members[i] for i in picked])
        local = np.full(analysis.n_vertices, -1, dtype=np.int64)
        local[idx] = np.arange(len(idx))
        F = local[analysis.faces]
        F = F[np.all(F >= 0, axis=1)]
        starts = np.cumsum([0] + [len(analysis.members[i]) for i in picked])
        members = [np.arange(a, b) for a, b in zip(starts[:-1], starts[1:])]
        analysis.cache["sample"] = Analysis(
            analysis.vertices[idx], F, b"", analysis.origin, analysis.diagonal, analysis.patch_size,
            analysis.laplacian, members, [analysis.patches[i] for i in picked], order=idx)
    return analysis.cache["sample"]


def _local_edges(analysis):
    """Every patch's inner edges in local indices (:func:`transform.patch_edges`)."""
    ids = np.empty(analysis.n_vertices, dtype=np.int64)
    for p, idx in enumerate(analysis.members):
        ids[idx] = p
    return transform.patch_edges(analysis.faces, ids, analysis.members)


def _synthesise_unsolved(analysis, patches, coeffs, X, workers):
    """Fill ``X`` on ``patches`` from their coefficients by rebuilding each basis as the decoder does.

    A patch keeping few coefficients is solved for its kept pairs only, as
    a file's ``SOLV`` section lets the decoder (the same positions up to
    round-off, in 0.6-0.75x the time).
    """
    local_edges = _local_edges(analysis)
    low = lowest_pairs_patches([len(c) for c in coeffs], [len(idx) for idx in analysis.members])
    jobs = [(analysis.laplacian, local_edges[i], len(analysis.members[i]), coeffs[i], analysis.patches[i].seeds,
             bool(low[i])) for i in patches]
    for i, (Xp, _) in zip(patches, transform.run_patches(transform.synthesise_patch, jobs, workers)):
        X[analysis.members[i]] = Xp


def synthesise_signal(analysis, counts, coefficients, workers=None):
    """A per-vertex signal rebuilt from each patch's lowest ``counts[p]`` coefficients, as the decoder does.

    Parameters
    ----------
    analysis : Analysis
    counts : (P,) int array
        Cluster-aligned (:func:`trim_trailing_zeros`).
    coefficients : list of (counts[p], d) float arrays
    workers : int, optional

    Returns
    -------
    (n, d) float array, in the analysis's vertex order
    """
    d = coefficients[0].shape[1] if coefficients else 1
    S = np.empty((analysis.n_vertices, d))
    unsolved = []
    with threadpool_limits(1):  # many small products: threads only contend
        for i, (idx, p, k, c) in enumerate(zip(analysis.members, analysis.patches, counts, coefficients)):
            if p.basis is not None and p.basis.dtype == np.float64:
                S[idx] = p.basis[:, :k] @ c
            else:
                unsolved.append(i)
    if unsolved:
        _synthesise_unsolved(analysis, unsolved, coefficients, S, workers)
    return S
