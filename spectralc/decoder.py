"""Decoder stage: container bytes to ``(vertices, faces)``.

Read the sections (:mod:`spectralc.bitstream`), decode the connectivity,
recompute the encoder's patches from it, decode the coefficients, rebuild each
patch basis, verify the checksum and add the outlier corrections. Nothing is
trusted before it is checked against what the file itself backs.
"""

from __future__ import annotations

import time

import numpy as np

from . import bitstream, connectivity, entropy, outliers, partition, transform
from .errors import ContainerError


def decode(data, workers=None, timings=None, progress=None):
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
    sections = bitstream.read_sections(data)
    params = bitstream.unpack_params(sections["PARM"])
    n, m = params.n_vertices, params.n_faces
    faces, n_conn = connectivity.decode(sections["CONN"])
    if n_conn != n or len(faces) != m:
        raise ContainerError("connectivity does not match the header's vertex/face counts")
    # Every unreferenced vertex is a patch of its own, and every patch has a
    # byte in KEEP: this bounds the vertex count by the file's content before
    # the partitioner allocates for it.
    unreferenced = n - (np.unique(faces).size if m else 0)
    if unreferenced > params.n_patches or params.n_patches > len(sections["KEEP"]):
        raise ContainerError("header vertex count is not backed by the file's content (corrupted?)")
    timings["connectivity"] = time.perf_counter() - t

    t = time.perf_counter()
    members, local_edges = transform.patch_layout(faces, n, params.patch_size)
    timings["partition"] = time.perf_counter() - t
    if len(members) != params.n_patches:
        raise ContainerError(
            f"patch count mismatch ({len(members)} vs {params.n_patches}): "
            f"the file was written with pymetis {params.metis}, this is {partition.metis_version()}"
        )
    sizes = np.array([len(idx) for idx in members], dtype=np.int64)
    counts = bitstream.unpack_keep(sections["KEEP"], sizes, params.keep)
    seeds = bitstream.unpack_seeds(sections["SEED"], len(members))

    t = time.perf_counter()
    contexts, n_contexts = entropy.band_contexts(sizes, counts)
    values = entropy.decode_integers(sections["GEOM"], contexts, n_contexts)
    if len(values) != 3 * int(counts.sum()):
        raise ContainerError("geometry section has the wrong number of coefficients")
    timings["entropy"] = time.perf_counter() - t

    t = time.perf_counter()
    splits = np.cumsum(3 * counts)[:-1]
    coeffs = [params.quantizer.dequantize(q.reshape(-1, 3)) for q in np.split(values, splits)]
    X = transform.synthesise(params.laplacian, members, local_edges, coeffs, seeds, workers, progress)
    timings["transform"] = time.perf_counter() - t

    bitstream.verify_checksum(sections["CHCK"], X, params)
    fix_idx, fix_levels = outliers.unpack(sections["OUTL"], n)
    outliers.apply(X, fix_idx, fix_levels, params.quantizer)
    return X + params.origin, faces
