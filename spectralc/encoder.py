"""Encoder stage: an :class:`~spectralc.analysis.Analysis`, a kept count and a step to container bytes.

Quantize the coefficients (:mod:`spectralc.analysis`), pick the outlier
corrections, entropy-code the levels, in the band-ordered chunks of
:mod:`spectralc.progressive` (format version 2) or as one payload (version
1), and assemble every stage's section (:mod:`spectralc.bitstream`). Cheap
next to :func:`analysis.analyse`, so rate control calls it once per
candidate setting.
"""

from __future__ import annotations

import numpy as np

from . import bitstream, entropy, outliers, partition, predictive, progressive
from .analysis import coefficient_terms, outlier_corrections, probe_sums, quantize_analysis
from .eigenbasis import SOLVER_TAG, parse_count, solver_section


def encode_analysis(analysis, keep, step, outlier_factor=outliers.DEFAULT_FACTOR, progressive_layout=True):
    """Quantize, entropy-code and pack an :class:`~spectralc.analysis.Analysis` into container bytes.

    Parameters
    ----------
    analysis : Analysis
    keep : float or int
        See :func:`analysis.quantize_analysis`.
    step : float
        Quantization step relative to the bounding-box diagonal.
    outlier_factor : float
        Vertices displaced more than this many times the RMS displacement get
        an explicit residual (:mod:`spectralc.outliers`); 0 turns it off.
    progressive_layout : bool
        Write format version 2, whose prefixes decode (:mod:`spectralc.progressive`);
        False writes version 1 (one geometry payload).

    Returns
    -------
    bytes
    """
    keep = parse_count(keep)
    quantizer = analysis.quantizer(step)
    counts, levels = quantize_analysis(analysis, keep, step)
    fixes = outlier_corrections(analysis, counts, levels, quantizer, outlier_factor)
    return encode_levels(analysis, keep, quantizer, counts, levels, fixes, progressive_layout)


def encode_levels(analysis, keep, quantizer, counts, levels, fixes, progressive_layout=True, extra=None,
                  synthesis_counts=None):
    """Container bytes of quantized levels: the sections of :func:`encode_analysis` from its quantization on.

    Parameters
    ----------
    analysis : Analysis
    keep : float or int
        The KEEP table's target (PARM's keep code).
    quantizer : quantization.Quantizer
    counts, levels : from :func:`analysis.quantize_analysis`
    fixes : (indices, levels)
        The outlier corrections (:mod:`spectralc.outliers`).
    progressive_layout : bool
    extra : dict {tag: payload}, optional
        Optional sections (:data:`bitstream.OPTIONAL_TAGS`; they need the progressive layout).
    synthesis_counts : (P,) int array, optional
        Basis vectors the decoder rebuilds per patch, when more than ``counts``
        (a detail layer's); they decide the solver section (``SOLV``).

    Returns
    -------
    bytes
    """
    fix_idx, fix_levels = fixes
    sizes = np.array([len(m) for m in analysis.members], dtype=np.int64)
    contexts, n_contexts = entropy.band_contexts(sizes, counts)
    rows = np.concatenate(levels) if levels else np.zeros((0, 3), np.int64)
    params = bitstream.Params(analysis.n_vertices, len(analysis.faces), len(analysis.patches), analysis.patch_size,
                              analysis.laplacian, quantizer, analysis.origin, keep, partition.metis_version())
    sections = {
        "PARM": bitstream.pack_params(params),
        "CONN": analysis.connectivity,
        "KEEP": bitstream.pack_keep(counts, sizes, keep),
        "SEED": bitstream.pack_seeds([p.seeds for p in analysis.patches]),
        "OUTL": outliers.pack(fix_idx, fix_levels),
    }
    if not progressive_layout:
        if extra:
            raise ValueError("optional sections need the progressive layout (format version 3)")
        sections["GEOM"] = entropy.encode_integers(rows.ravel(), contexts, n_contexts)
        sections["CHCK"] = bitstream.pack_checksum(probe_sums(analysis, counts, levels, quantizer))
        sections["PARM"] = bitstream.pack_params(params, version=1)
        return bitstream.assemble(sections, version=1)
    ranks = progressive.band_ranks(contexts, n_contexts)
    order = np.argsort(ranks, kind="stable")
    last_ranks = progressive.plan_chunks(rows[order], contexts[order], n_contexts, ranks[order])
    chunks = progressive.chunk_of(ranks[order], last_ranks)
    payloads = progressive.encode_chunks(rows[order], contexts[order], n_contexts, chunks, len(last_ranks))
    probe, gain, total = coefficient_terms(analysis, counts, levels, quantizer)
    n_chunks = len(last_ranks)
    remaining = np.maximum(total - np.cumsum(np.bincount(chunks, gain[order], n_chunks)), 0.0)
    sums = np.cumsum(np.bincount(chunks, probe[order], n_chunks))
    table = progressive.ChunkTable(last_ranks, np.array([len(b) for b in payloads]), total, remaining, sums)
    sections["BAND"] = progressive.pack_table(table)
    sections["GEOM"] = b"".join(payloads)
    solver = solver_section(analysis.laplacian, counts if synthesis_counts is None else synthesis_counts, sizes)
    if solver is not None:
        sections[SOLVER_TAG] = solver
    return bitstream.assemble({**sections, **(extra or {})})


def encode_predictive(mesh, step=None, bits=None):
    """The predictive mode's container (:mod:`spectralc.predictive`) on a fixed grid, and its relative step.

    Parameters
    ----------
    mesh : analysis.Analysis or analysis.Ordered
    step, bits : optional
        The grid: relative step, or Draco's ``bits``.

    Returns
    -------
    blob : bytes
    step : float
    """
    return predictive.encode(mesh, step=step, bits=bits), predictive.grid_quantizer(mesh, step, bits).step


def attach_points(blob, vertices, faces, points, indices=None):
    """Add vertices no face uses to a surface's container, as a point cloud (PNTS, :mod:`spectralc.predictive`).

    Parameters
    ----------
    blob : bytes
        A version-2, 3 or 4 container of the surface.
    vertices, faces : arrays
        The surface in its decoded order (what the decoder returns for ``blob``).
    points : (p, 3) float array
    indices : (p,) int array, optional
        Where the points go in the decoded vertex array (ascending; with
        ``preserve_order``, their input indices); by default after the surface.

    Returns
    -------
    blob : bytes
    vertices, faces : arrays
        The whole mesh in the order the decoder returns it.
    """
    version, sections, _ = bitstream.read_sections(blob)
    params = bitstream.unpack_params(sections["PARM"], version)
    payload, order = predictive.pack_points(points, params.quantizer, params.origin, indices)
    V, F = predictive.merge_points(vertices, faces, np.asarray(points)[order], indices)
    return bitstream.add_sections(blob, {"PNTS": payload}), V, F
