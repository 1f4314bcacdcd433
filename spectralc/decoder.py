"""Decoder stage: container bytes to ``(vertices, faces)``.

Read the sections (:mod:`spectralc.bitstream`), decode the connectivity,
recompute the encoder's patches from it, decode the coefficients (one payload
in version 1; the band-ordered chunks of :mod:`spectralc.progressive` in
version 2, as many as arrived or were asked for), rebuild each patch basis,
verify the checksum, compose the detail layer (section DETL, :mod:`spectralc.detail`)
when the file has one, and add the outlier corrections (to a complete decode
only). Nothing is trusted before it is checked against what the file itself
backs.
"""

from __future__ import annotations

import time

import numpy as np

from . import bitstream, connectivity, detail, entropy, predictive, progressive, transform
from .errors import ContainerError, ParameterError


@transform.with_one_blas_thread
def decode(data, workers=None, timings=None, progress=None, partial=False, bands=None, report=None,
           attributes=None):
    """Decompress ``.spc`` container bytes into ``(vertices, faces)``.

    The triangles are the input's, each with its orientation, in the
    connectivity coder's traversal order (a triangle may start at another
    corner); the vertices are in that order too unless the file was encoded
    with ``preserve_order``. Decoding is deterministic.

    Parameters
    ----------
    data : bytes
    workers : int, optional
    timings : dict, optional
        Filled with seconds per stage.
    progress : callable, optional
        Called as ``progress(done, total)`` after each patch rebuilt.
    partial : bool
        Accept a prefix of a version-2 file: the geometry chunks that arrived
        whole decode, the missing coefficients count as zero. Without it a
        truncated file is an error.
    bands : int, optional
        Decode only the first ``bands`` frequency bands (in the file's
        order: patch means first, then low to high frequency), for level of
        detail; version 2 only.
    report : dict, optional
        Filled with ``complete`` (all the geometry and the outlier
        corrections were used) and, for a version-2 file, what the decode
        used against what the file holds (``geometry_bytes``, ``chunks``,
        ``bands``, ``coefficients``, each also ``..._in_file``) and
        ``predicted_rms``: the RMS vertex error against the original mesh,
        relative to the bbox diagonal, that Parseval predicts from the band
        table (before outlier corrections; exact for Kirchhoff, in the
        degree-weighted norm for Tutte).
    attributes : spectralc.attributes.Decoding, optional
        The attribute stage's collector: given one, the attributes the file
        carries are decoded too (from a complete file only) and end up in its
        ``fields`` (:func:`spectralc.attributes.decode_mesh` does this).
        Without it they are not decoded.

    Returns
    -------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array

    Raises
    ------
    ContainerError
        On any corrupted, truncated (unless ``partial``) or foreign input, and
        when the rebuilt basis does not reproduce the encoder's checksum.

    Examples
    --------
    >>> import trimesh
    >>> from spectralc import codec
    >>> s = trimesh.creation.icosphere(3)
    >>> blob = codec.encode(s.vertices, s.faces, codec.Settings(step=1e-3)).blob
    >>> info = {}
    >>> V, F = decode(blob[: len(blob) // 2], partial=True, report=info)
    >>> F.shape, info["complete"], info["geometry_bytes"] < info["geometry_bytes_in_file"]
    ((1280, 3), False, True)
    """
    if bands is not None and (isinstance(bands, bool) or int(bands) != bands or bands < 1):
        raise ParameterError(f"bands must be a whole number of at least 1, got {bands}")
    timings = {} if timings is None else timings
    report = {} if report is None else report
    t = time.perf_counter()
    version, sections, complete = bitstream.read_sections(data, partial=partial)
    params = bitstream.unpack_params(sections["PARM"], version)
    n, m = params.n_vertices, params.n_faces
    workers = transform.workers_for(n, workers)
    faces, n_conn = connectivity.decode(sections["CONN"])
    if n_conn != n or len(faces) != m:
        raise ContainerError("connectivity does not match the header's vertex/face counts")
    if "PRED" in sections or params.n_patches == 0:
        return _decode_predictive(sections, params, faces, complete, bands, report, timings, attributes)
    # Every unreferenced vertex is a patch of its own, and every patch has a
    # byte in KEEP: this bounds the vertex count by the file's content before
    # the partitioner allocates for it. (Counted by bincount: np.unique's sort took 1.3 s on a 1M-vertex file.)
    unreferenced = n - (np.count_nonzero(np.bincount(faces.ravel(), minlength=n)) if m else 0)
    if unreferenced > params.n_patches or params.n_patches > len(sections["KEEP"]):
        raise ContainerError("header vertex count is not backed by the file's content (corrupted?)")
    timings["connectivity"] = time.perf_counter() - t

    t = time.perf_counter()
    members, local_edges = transform.patch_layout(faces, n, params.patch_size)
    timings["partition"] = time.perf_counter() - t
    bitstream.check_patch_count(params, len(members))
    sizes = np.array([len(idx) for idx in members], dtype=np.int64)
    counts = bitstream.unpack_keep(sections["KEEP"], sizes, params.keep)
    seeds = bitstream.unpack_seeds(sections["SEED"], len(members))

    t = time.perf_counter()
    contexts, n_contexts = entropy.band_contexts(sizes, counts)
    if version == 1:
        if bands is not None:
            raise ContainerError("this is a version-1 file, which has no band layout: decode it whole")
        values = entropy.decode_integers(sections["GEOM"], contexts, n_contexts)
        if len(values) != 3 * int(counts.sum()):
            raise ContainerError("geometry section has the wrong number of coefficients")
        rows, shown, used = values.reshape(-1, 3), None, None
    else:
        rows, shown, used = _decode_bands(sections, contexts, n_contexts, bands, complete)
    timings["entropy"] = time.perf_counter() - t

    t = time.perf_counter()
    wanted = attributes is not None and complete and any(tag in sections for tag in bitstream.OPTIONAL_TAGS)
    extra = attributes.columns(sections, faces, n, members, local_edges, params.laplacian, seeds,
                               counts) if wanted else None
    levels = rows if shown is None else np.hstack([rows, shown])
    splits = np.cumsum(counts)[:-1]
    coeffs = [params.quantizer.dequantize(q) for q in np.split(levels, splits)]
    # The detail layer needs the whole file; a prefix or a level of detail decodes the base.
    layer = None
    if "DSTP" in sections and "DETL" not in sections:
        raise ContainerError("file has a detail step section (DSTP) but no detail layer (DETL): corrupted")
    if "DETL" in sections and complete and bands is None:
        layer = detail.read(sections["DETL"], sizes, faces, n, params.quantizer, params.keep, sections.get("DSTP"))
        coeffs = layer.stack(coeffs)
    width = coeffs[0].shape[1] if coeffs else levels.shape[1]
    if extra is not None:  # an attribute may keep more basis vectors than the geometry, or fewer
        coeffs = [_side_by_side(c, e) for c, e in zip(coeffs, extra)]
    X = transform.synthesise(params.laplacian, members, local_edges, coeffs, seeds, workers, progress,
                             sections.get("SOLV"))
    X, signals = X[:, :width], X[:, width:]
    timings["transform"] = time.perf_counter() - t

    if version == 1:
        bitstream.verify_checksum(sections["CHCK"], X, params)
        whole = True
    else:
        table, n_chunks, energy, facts = used
        if n_chunks:
            bitstream.check_probe_sums(table.probe_sums[n_chunks - 1 : n_chunks], X[:, :3], params)
        if shown is not None:
            energy += float(np.sum(params.quantizer.dequantize(rows - shown) ** 2))
        whole = complete and n_chunks == table.n_chunks and shown is None
        mass = transform.basis_mass(params.laplacian, members, local_edges)
        report.update(facts, predicted_rms=progressive.predicted_rms(energy, mass, params.quantizer.diagonal))
    if shown is not None:
        X = X[:, 3:]
    X = detail.finish(X, faces, layer, sections["OUTL"] if whole else None, params.quantizer)
    report["complete"] = whole
    if wanted and whole:
        t = time.perf_counter()
        attributes.finish(X + params.origin, signals)
        timings["attributes"] = time.perf_counter() - t
    return _with_points(X + params.origin, faces, sections, params)


def _decode_predictive(sections, params, faces, complete, bands, report, timings, attributes=None):
    """A predictive-mode file (:mod:`spectralc.predictive`): positions from PRED, no bands, no prefixes."""
    if "PRED" not in sections or not complete:
        raise ContainerError("file is truncated before the end of its predictive geometry (PRED), "
                             "which has no prefix to decode")
    if bands is not None:
        raise ContainerError("this is a predictive-mode file, which has no band layout: decode it whole")
    t = time.perf_counter()
    V = predictive.decode(sections, params, faces)
    timings["geometry"] = time.perf_counter() - t
    report["complete"] = True
    if attributes is not None and any(tag in sections for tag in bitstream.OPTIONAL_TAGS):
        t = time.perf_counter()  # no patch bases in this mode: only coders that need none
        attributes.columns(sections, faces, params.n_vertices, None, None, params.laplacian, None, None)
        attributes.finish(V, None)
        timings["attributes"] = time.perf_counter() - t
    return _with_points(V, faces, sections, params)


def _side_by_side(geometry, attribute):
    """One patch's geometry and attribute coefficients as one array, the shorter zero-padded.

    Both counts cut at eigenvalue-cluster boundaries, so their maximum does too.
    """
    c = np.zeros((max(len(geometry), len(attribute)), geometry.shape[1] + attribute.shape[1]))
    c[: len(geometry), : geometry.shape[1]] = geometry
    c[: len(attribute), geometry.shape[1]:] = attribute
    return c


def _with_points(V, faces, sections, params):
    """The surface with the vertices no face uses (PNTS, when the file has them) merged in."""
    if "PNTS" not in sections:
        return V, faces
    points, indices = predictive.unpack_points(sections["PNTS"], params.quantizer, params.origin, len(V))
    return predictive.merge_points(V, faces, points, indices)


def _decode_bands(sections, contexts, n_contexts, bands, complete):
    """Levels of a version-2 file's rows (patch order) from the chunks that arrived or were asked for.

    Returns
    -------
    rows : (N, 3) int64 array
        Levels of the decoded chunks, 0 elsewhere.
    shown : (N, 3) int64 array or None
        ``rows`` with the bands past ``bands`` zeroed, when that cuts a chunk.
    used : (ChunkTable, int, float, dict)
        The table, the chunks decoded, the predicted squared error of
        ``rows`` and the decode's facts for the report.
    """
    ranks = progressive.band_ranks(contexts, n_contexts)
    table = progressive.unpack_table(sections["BAND"], n_contexts // 3 - 1)
    order = np.argsort(ranks, kind="stable")
    chunks = progressive.chunk_of(ranks[order], table.last_ranks)
    if chunks.size and (chunks[-1] != table.n_chunks - 1 or np.unique(chunks).size != table.n_chunks):
        raise ContainerError("band table does not match the kept coefficients (corrupted?)")
    geometry = sections["GEOM"]
    if complete and len(geometry) != int(table.lengths.sum()):
        raise ContainerError("geometry section does not match its band table (corrupted?)")
    n_chunks = progressive.received_chunks(table, len(geometry))
    present = np.unique(ranks)
    limit = present[min(bands, present.size) - 1] if bands is not None and present.size else None
    if limit is not None:
        n_chunks = min(n_chunks, int(progressive.chunk_of(limit, table.last_ranks)) + 1)
    decoded = progressive.decode_chunks(geometry, table, n_chunks, contexts[order], n_contexts, chunks)
    rows = np.empty_like(decoded)
    rows[order] = decoded
    energy = table.remaining[n_chunks - 1] if n_chunks else table.energy
    shown = None
    last = table.last_ranks[n_chunks - 1] if n_chunks else -1
    if limit is not None and limit < last:
        shown = np.where((ranks > limit)[:, None], 0, rows)
        last = limit
    facts = {"geometry_bytes": int(table.lengths[:n_chunks].sum()), "geometry_bytes_in_file": int(table.lengths.sum()),
             "chunks": n_chunks, "chunks_in_file": table.n_chunks,
             "bands": int(np.count_nonzero(present <= last)), "bands_in_file": int(present.size),
             "coefficients": 3 * int(np.count_nonzero(ranks <= last)), "coefficients_in_file": 3 * int(ranks.size)}
    return rows, shown, (table, n_chunks, energy, facts)
