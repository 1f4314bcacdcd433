"""The codec pipeline: connectivity → partition → transform → quantization → entropy → container.

``encode``/``decode`` are the public API; ``analyse`` + ``encode_analysis``
split encoding so that rate control can try many settings on one
eigendecomposition.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field

import numpy as np

from . import connectivity, container, entropy, outliers, partition, quantization, transform, varint
from .errors import ContainerError, ParameterError
from .mesh_io import validate
from .metrics import bbox_diagonal

DEFAULT_PATCH_SIZE = 600
# The dead-zone quantizer zeroes what does not pay for itself, so nothing is
# truncated up front by default.
DEFAULT_KEEP = 1.0
# With no step given, rate control finds the coarsest step whose measured
# relative surface RMS error is at most this (Draco's default file is ~7e-5).
DEFAULT_MAX_ERROR = 1.9e-4
# Rate control keeps the patch bases in memory up to this many bytes.
KEEP_BASES_LIMIT = 1 << 30
MAX_VERTICES = 200_000_000
MAX_FACES = 400_000_000
CHECKSUM_PROBES = 2
_CHECKSUM_SEED = 0x5EC7
# Decoded positions whose checksum is off by more than this (× diagonal × √(3n))
# come from a different basis than the encoder's; round-off is ~1e-15.
CHECKSUM_RTOL = 1e-10

_PARAMS = struct.Struct("<IIIIBBxxd3dd")
_LAPLACIAN_CODES = {name: i for i, name in enumerate(transform.LAPLACIANS)}


@dataclass
class Analysis:
    """A mesh in the decoder's vertex order, partitioned and spectrally analysed.

    Everything :func:`encode_analysis` needs to write a container for any
    ``keep`` and ``step`` without another eigendecomposition.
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

    @property
    def n_vertices(self):
        return len(self.vertices)


def _checksum_probes(n):
    from .eigenbasis import probe_vectors

    return probe_vectors(n, 3 * CHECKSUM_PROBES, _CHECKSUM_SEED)


def _jobs_for_patches(faces, n_vertices, patch_size):
    ids = partition.partition(faces, n_vertices, patch_size)
    members = partition.patch_members(ids)
    return members, transform.patch_edges(faces, ids, members)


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
    workers : int, optional
        Processes for the per-patch eigendecompositions (default: all CPUs).
    keep_bases : bool or "auto"
        Keep every patch basis (8·Σn_p² bytes) so that :func:`reconstruct`
        needs no second eigendecomposition; "auto" keeps them when they fit
        in :data:`KEEP_BASES_LIMIT`.
    progress : callable, optional
        Called with the number of patches done after each one (for a progress bar).
    preserve_order : bool
        Keep the input vertex order in the decoded mesh (the connectivity
        coder then stores a permutation, which costs bits).

    Returns
    -------
    Analysis
    """
    V, F = validate(vertices, faces)
    if laplacian not in transform.LAPLACIANS:
        raise ParameterError(f"unknown Laplacian {laplacian!r} (use {', '.join(transform.LAPLACIANS)})")
    if not 2 <= int(patch_size) <= 20000:
        raise ParameterError(f"patch size must be between 2 and 20000, got {patch_size}")
    if len(V) > MAX_VERTICES or len(F) > MAX_FACES:
        raise ParameterError("mesh too large for the container format")
    timings = {}
    t = time.perf_counter()
    conn, order = connectivity.encode(F, len(V), preserve_order=preserve_order)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    V, F = V[order], inverse[F]
    timings["connectivity"] = time.perf_counter() - t

    t = time.perf_counter()
    members, local_edges = _jobs_for_patches(F, len(V), patch_size)
    timings["partition"] = time.perf_counter() - t

    t = time.perf_counter()
    lo, hi = V.min(axis=0), V.max(axis=0)
    origin = (lo + hi) / 2.0
    X = V - origin
    R = _checksum_probes(len(V))
    if keep_bases == "auto":
        keep_bases = 8 * sum(len(idx) ** 2 for idx in members) <= KEEP_BASES_LIMIT
    jobs = [(laplacian, e, X[idx], R[idx], keep_bases) for idx, e in zip(members, local_edges)]
    patches = transform.run_patches(transform.analyse_patch, jobs, workers, progress)
    timings["transform"] = time.perf_counter() - t
    # A mesh collapsed to a point still needs a unit for the step.
    diagonal = bbox_diagonal(V) or 1.0
    return Analysis(V, F, conn, origin, diagonal, int(patch_size), laplacian,
                    members, patches, timings)


def kept_counts(analysis, keep):
    """Coefficients kept per patch for ``keep`` (fraction in (0, 1] or a count > 1), cluster-aligned."""
    keep = _parse_keep(keep)
    counts = []
    for p in analysis.patches:
        n = len(p.eigenvalues)
        target = _target_count(keep, n)
        bounds = p.cluster_bounds
        counts.append(int(bounds[np.searchsorted(bounds, target)]))
    return np.array(counts, dtype=np.int64)


def _target_count(keep, n):
    if isinstance(keep, (int, np.integer)) or (isinstance(keep, float) and keep > 1):
        return int(min(max(int(keep), 1), n))
    return int(min(max(int(np.ceil(float(keep) * n)), 1), n))


def _parse_keep(keep):
    try:
        value = float(keep)
    except (TypeError, ValueError):
        raise ParameterError(f"--keep must be a fraction in (0, 1] or a count, got {keep!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise ParameterError(f"--keep must be positive, got {keep}")
    if value > 1:
        if value != int(value):
            raise ParameterError(f"--keep above 1 is a count and must be whole, got {keep}")
        return int(value)
    return value


def quantize_analysis(analysis, keep, step):
    """Kept coefficient counts and integer levels of every patch for ``keep`` and ``step``.

    Parameters
    ----------
    analysis : Analysis
    keep : float or int
        Fraction of each patch's coefficients to keep (``0 < keep <= 1``) or
        a count per patch (an integer > 1). Rounded up to whole eigenvalue
        clusters; all-zero high-frequency tails are dropped.
    step : float
        Quantization step relative to the bounding-box diagonal.

    Returns
    -------
    counts : (n_patches,) int array
    levels : list of (counts[p], 3) int arrays
    """
    keep = _parse_keep(keep)
    if not (np.isfinite(step) and step > 0):
        raise ParameterError(f"quantization step must be positive, got {step}")
    abs_step = float(step) * analysis.diagonal
    counts = kept_counts(analysis, keep)
    levels = [quantization.quantize(p.coefficients[:k], abs_step) for p, k in zip(analysis.patches, counts)]
    return _trim_trailing_zeros(analysis, counts, levels)


def encode_analysis(analysis, keep, step, outlier_factor=outliers.DEFAULT_FACTOR):
    """Quantize, entropy-code and pack an :class:`Analysis` into container bytes.

    Parameters
    ----------
    analysis : Analysis
    keep : float or int
        See :func:`quantize_analysis`.
    step : float
        Quantization step relative to the bounding-box diagonal.
    outlier_factor : float
        Vertices displaced more than this many times the RMS displacement get
        an explicit residual (:mod:`spectralc.outliers`); 0 turns it off.

    Returns
    -------
    bytes
    """
    keep = _parse_keep(keep)
    counts, levels = quantize_analysis(analysis, keep, step)
    abs_step = float(step) * analysis.diagonal
    checksum = _probe_sums(analysis, counts, levels, abs_step)
    fix_idx, fix_levels = _outlier_corrections(analysis, counts, levels, abs_step, outlier_factor)
    sizes = np.array([len(m) for m in analysis.members], dtype=np.int64)
    targets = np.array([_target_count(keep, n) for n in sizes], dtype=np.int64)
    contexts, n_contexts = entropy.band_contexts(sizes, counts)
    values = np.concatenate([q.ravel() for q in levels]) if levels else np.zeros(0, np.int64)
    sections = {
        "PARM": _pack_params(analysis, keep, step),
        "CONN": analysis.connectivity,
        "KEEP": _pack_counts(counts - targets),
        "SEED": _pack_seeds([p.seeds for p in analysis.patches]),
        "GEOM": entropy.encode_integers(values, contexts, n_contexts),
        "CHCK": np.asarray(checksum, dtype="<f8").tobytes(),
        "OUTL": outliers.pack(fix_idx, fix_levels),
    }
    return container.pack(sections)


def _outlier_corrections(analysis, counts, levels, abs_step, factor, workers=None):
    if factor <= 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    X = _spectral_positions(analysis, counts, levels, abs_step, workers)
    return outliers.corrections(analysis.vertices - analysis.origin, X, abs_step, factor)


def reconstruct(analysis, keep, step, outlier_factor=outliers.DEFAULT_FACTOR, workers=None):
    """The positions :func:`decode` would return for these settings, without a container.

    Uses the bases kept by :func:`analyse` (``keep_bases``); without them it
    rebuilds each patch basis the way the decoder does.

    Returns
    -------
    (n, 3) float array, in the analysis's (decoder's) vertex order
    """
    counts, levels = quantize_analysis(analysis, keep, step)
    abs_step = float(step) * analysis.diagonal
    X = _spectral_positions(analysis, counts, levels, abs_step, workers)
    if outlier_factor > 0:
        idx, fix = outliers.corrections(analysis.vertices - analysis.origin, X, abs_step, outlier_factor)
        outliers.apply(X, idx, fix, abs_step)
    return X + analysis.origin


def _spectral_positions(analysis, counts, levels, abs_step, workers=None):
    """Centred reconstruction from integer levels, with kept bases or by re-solving each patch."""
    coeffs = [quantization.dequantize(q, abs_step) for q in levels]
    X = np.empty((analysis.n_vertices, 3))
    if all(p.basis is not None for p in analysis.patches):
        for idx, p, k, c in zip(analysis.members, analysis.patches, counts, coeffs):
            X[idx] = p.basis[:, :k] @ c
        return X
    edges_ = transform.patch_edges(analysis.faces, _patch_ids(analysis), analysis.members)
    jobs = [(analysis.laplacian, e, len(idx), c, p.seeds)
            for idx, e, c, p in zip(analysis.members, edges_, coeffs, analysis.patches)]
    for idx, (Xp, _) in zip(analysis.members, transform.run_patches(transform.synthesise_patch, jobs, workers)):
        X[idx] = Xp
    return X


def _patch_ids(analysis):
    ids = np.empty(analysis.n_vertices, dtype=np.int64)
    for p, idx in enumerate(analysis.members):
        ids[idx] = p
    return ids


def _trim_trailing_zeros(analysis, counts, levels):
    """Drop each patch's all-zero high-frequency tail (kept cluster-aligned, at least one coefficient).

    The dead-zone quantizer zeroes most high frequencies; not storing them
    saves their bits, and the cut is recorded in the KEEP table.
    """
    trimmed_counts, trimmed = [], []
    for p, q in zip(analysis.patches, levels):
        nz = np.flatnonzero(np.any(q != 0, axis=1))
        last = int(nz[-1]) + 1 if nz.size else 1
        bounds = p.cluster_bounds
        k = int(bounds[np.searchsorted(bounds, last)])
        trimmed_counts.append(k)
        trimmed.append(q[:k])
    return np.array(trimmed_counts, dtype=np.int64), trimmed


def _probe_sums(analysis, counts, levels, abs_step):
    """Checksum probes applied to the centred reconstruction, computed in coefficient space.

    ``probe_projection[:, 3j + a] = Bᵀ R[:, 3j + a]``, so
    ``Σ R[:, 3j + a] · X_a = Σ_a (Bᵀ R_a)ᵀ c_a`` with no basis in memory.
    """
    sums = np.zeros(CHECKSUM_PROBES)
    for p, k, q in zip(analysis.patches, counts, levels):
        P = p.probe_projection[:k].reshape(k, CHECKSUM_PROBES, 3)
        sums += np.einsum("kja,ka->j", P, quantization.dequantize(q, abs_step))
    return sums


def encode(vertices, faces, keep=None, step=None, max_error=None, patch_size=DEFAULT_PATCH_SIZE,
           laplacian="kirchhoff", workers=None, preserve_order=False):
    """Compress a triangle mesh into ``.spc`` container bytes.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    keep : float or int, optional
        Fraction of each patch's spectral coefficients kept, or a count per
        patch. Unset: searched by rate control with ``max_error``, else all
        (:data:`DEFAULT_KEEP`).
    step : float, optional
        Quantization step relative to the bounding-box diagonal.
    max_error : float, optional
        Instead of a step: the relative surface RMS error to stay under; rate
        control picks the coarsest step that measures below it. The default
        (no ``step``, no ``max_error``) is :data:`DEFAULT_MAX_ERROR`.
    patch_size : int
        Target vertices per patch.
    laplacian : {"kirchhoff", "tutte"}
    workers : int, optional
        Processes for the eigendecompositions (default: all CPUs).
    preserve_order : bool
        Decode with the input's vertex order (costs the permutation's bits).

    Returns
    -------
    bytes

    Examples
    --------
    >>> import spectralc, trimesh
    >>> s = trimesh.creation.icosphere(3)
    >>> blob = spectralc.encode(s.vertices, s.faces, step=1e-3)
    >>> V, F = spectralc.decode(blob)
    >>> V.shape, F.shape
    ((642, 3), (1280, 3))
    """
    if step is not None and max_error is not None:
        raise ParameterError("give a quantization step or a maximum error, not both")
    if keep is not None:
        _parse_keep(keep)
    elif step is not None or max_error is None:
        keep = DEFAULT_KEEP
    if step is not None and not (np.isfinite(step) and step > 0):
        raise ParameterError(f"quantization step must be positive, got {step}")
    analysis = analyse(vertices, faces, patch_size, laplacian, workers, preserve_order=preserve_order)
    if step is not None:
        return encode_analysis(analysis, keep, step)
    from .rate_control import encode_for_error

    return encode_for_error(analysis, DEFAULT_MAX_ERROR if max_error is None else max_error, keep=keep).blob


def decode(data, workers=None, timings=None, progress=None):
    """Decompress ``.spc`` container bytes into ``(vertices, faces)``.

    The vertex order is the connectivity coder's (triangles are the input's,
    renumbered); decoding is deterministic.

    Parameters
    ----------
    data : bytes
    workers : int, optional
    timings : dict, optional
        Filled with seconds per stage.
    progress : callable, optional
        Called with the number of patches rebuilt after each one.

    Returns
    -------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array

    Raises
    ------
    ContainerError
        On any corrupted, truncated or foreign input, and when the rebuilt
        basis does not reproduce the encoder's checksum.
    """
    timings = {} if timings is None else timings
    t = time.perf_counter()
    sections = container.unpack(data)
    for tag in ("PARM", "CONN", "KEEP", "SEED", "GEOM", "CHCK", "OUTL"):
        if tag not in sections:
            raise ContainerError(f"missing section {tag}")
    params = _unpack_params(sections["PARM"])
    n, m = params["n_vertices"], params["n_faces"]
    faces, n_conn = connectivity.decode(sections["CONN"])
    if n_conn != n or len(faces) != m:
        raise ContainerError("connectivity does not match the header's vertex/face counts")
    # Every unreferenced vertex is a patch of its own, and every patch has a
    # byte in KEEP: this bounds the vertex count by the file's content before
    # the partitioner allocates for it.
    unreferenced = n - (np.unique(faces).size if m else 0)
    if unreferenced > params["n_patches"] or params["n_patches"] > len(sections["KEEP"]):
        raise ContainerError("header vertex count is not backed by the file's content (corrupted?)")
    timings["connectivity"] = time.perf_counter() - t

    t = time.perf_counter()
    members, local_edges = _jobs_for_patches(faces, n, params["patch_size"])
    timings["partition"] = time.perf_counter() - t
    if len(members) != params["n_patches"]:
        raise ContainerError(
            f"patch count mismatch ({len(members)} vs {params['n_patches']}): "
            f"the file was written with pymetis {params['metis']}, this is {partition.metis_version()}"
        )
    sizes = np.array([len(idx) for idx in members], dtype=np.int64)
    targets = np.array([_target_count(params["keep"], s) for s in sizes], dtype=np.int64)
    counts = targets + _unpack_counts(sections["KEEP"], len(members))
    if np.any(counts < 1) or np.any(counts > sizes):
        raise ContainerError("kept-coefficient table is corrupted")
    seeds = _unpack_seeds(sections["SEED"], len(members))

    t = time.perf_counter()
    abs_step = params["step"] * params["diagonal"]
    contexts, n_contexts = entropy.band_contexts(sizes, counts)
    values = entropy.decode_integers(sections["GEOM"], contexts, n_contexts)
    if len(values) != 3 * int(counts.sum()):
        raise ContainerError("geometry section has the wrong number of coefficients")
    timings["entropy"] = time.perf_counter() - t

    t = time.perf_counter()
    splits = np.cumsum(3 * counts)[:-1]
    coeffs = [quantization.dequantize(q.reshape(-1, 3), abs_step) for q in np.split(values, splits)]
    jobs = [(params["laplacian"], e, len(idx), c, s) for idx, e, c, s in zip(members, local_edges, coeffs, seeds)]
    results = transform.run_patches(transform.synthesise_patch, jobs, workers, progress)
    X = np.empty((n, 3))
    for idx, (Xp, _) in zip(members, results):
        X[idx] = Xp
    timings["transform"] = time.perf_counter() - t

    if len(sections["CHCK"]) != 8 * CHECKSUM_PROBES:
        raise ContainerError("checksum section has the wrong length")
    R = _checksum_probes(n).reshape(n, CHECKSUM_PROBES, 3)
    got = np.einsum("nja,na->j", R, X)
    expected = np.frombuffer(sections["CHCK"], dtype="<f8")
    tol = CHECKSUM_RTOL * params["diagonal"] * np.sqrt(3 * n + 1)
    if not np.all(np.abs(got - expected) <= tol):  # written so that a NaN fails too
        raise ContainerError(
            "decoded geometry fails its checksum: this machine rebuilt a different spectral basis "
            f"(file written with pymetis {params['metis']})"
        )
    fix_idx, fix_levels = outliers.unpack(sections["OUTL"], n)
    outliers.apply(X, fix_idx, fix_levels, abs_step)
    return X + params["origin"], faces


def _pack_params(analysis, keep, step):
    keep_code = float(keep) if isinstance(keep, float) else -float(keep)
    metis = partition.metis_version().encode("ascii")
    head = _PARAMS.pack(analysis.n_vertices, len(analysis.faces), len(analysis.patches), analysis.patch_size,
                        _LAPLACIAN_CODES[analysis.laplacian], 0, float(step), *analysis.origin, analysis.diagonal)
    return head + struct.pack("<d", keep_code) + bytes([len(metis)]) + metis


def _unpack_params(payload):
    if len(payload) < _PARAMS.size + 9:
        raise ContainerError("parameter section is truncated")
    n, m, n_patches, patch_size, lap, _flags, step, ox, oy, oz, diag = _PARAMS.unpack_from(payload)
    (keep_code,) = struct.unpack_from("<d", payload, _PARAMS.size)
    mlen = payload[_PARAMS.size + 8]
    metis = payload[_PARAMS.size + 9 : _PARAMS.size + 9 + mlen].decode("ascii", "replace")
    if n > MAX_VERTICES or m > MAX_FACES or n_patches > n or not 2 <= patch_size <= 20000:
        raise ContainerError("header counts are out of range (corrupted?)")
    if lap >= len(transform.LAPLACIANS):
        raise ContainerError(f"unknown Laplacian code {lap}")
    values = np.array([step, ox, oy, oz, diag, keep_code])
    if not np.all(np.isfinite(values)) or step <= 0 or diag <= 0 or keep_code == 0 or keep_code > 1:
        raise ContainerError("header parameters are out of range (corrupted?)")
    keep = keep_code if keep_code > 0 else int(-keep_code)
    return {"n_vertices": n, "n_faces": m, "n_patches": n_patches, "patch_size": patch_size,
            "laplacian": transform.LAPLACIANS[lap], "step": step, "origin": np.array([ox, oy, oz]),
            "diagonal": diag, "keep": keep, "metis": metis}


def read_params(data):
    """The parameter section of a container, as a dict (for ``spectralc info``)."""
    return _unpack_params(container.unpack(data)["PARM"])


def _pack_counts(deltas):
    """Per-patch deviations of the kept count from the target, as zigzag varints."""
    return varint.pack(varint.zigzag(deltas))


def _unpack_counts(payload, n):
    return varint.unzigzag(varint.unpack(payload, n, "kept-coefficient table"))


_SEED = struct.Struct("<IIB")


def _pack_seeds(seed_dicts):
    rows = [(p, a, s) for p, d in enumerate(seed_dicts) for a, s in sorted(d.items())]
    return struct.pack("<I", len(rows)) + b"".join(_SEED.pack(*r) for r in rows)


def _unpack_seeds(payload, n_patches):
    if len(payload) < 4:
        raise ContainerError("seed table is truncated")
    (count,) = struct.unpack_from("<I", payload)
    if len(payload) != 4 + count * _SEED.size:
        raise ContainerError("seed table is corrupted")
    seeds = [dict() for _ in range(n_patches)]
    for p, a, s in _SEED.iter_unpack(payload[4:]):
        if p >= n_patches:
            raise ContainerError("seed table is corrupted")
        seeds[p][a] = s
    return seeds


def describe(data):
    """Header, parameters and section sizes of a container, as a JSON-ready dict.

    ``geometry_bytes`` counts everything but the connectivity section
    (container header, parameters, patch table, coefficients, checksum).
    """
    sections = container.unpack(data)
    params = _unpack_params(sections.get("PARM", b""))
    sizes = {tag: len(p) + container.SECTION_HEADER_SIZE for tag, p in sections.items()}
    n = max(params["n_vertices"], 1)
    conn = sizes.get("CONN", 0)
    info = {
        "format_version": container.FORMAT_VERSION,
        "bytes": len(data),
        "sections": sizes,
        "connectivity_bytes": conn,
        "geometry_bytes": len(data) - conn,
        "bpv": 8 * len(data) / n,
        "geometry_bpv": 8 * (len(data) - conn) / n,
        "connectivity_bpv": 8 * conn / n,
        "connectivity": connectivity.describe(sections["CONN"]) if "CONN" in sections else None,
    }
    info.update({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in params.items()})
    return info
