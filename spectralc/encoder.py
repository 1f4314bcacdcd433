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

from . import attributes, bitstream, entropy, outliers, partition, progressive
from .analysis import coefficient_terms, outlier_corrections, probe_sums, quantize_analysis
from .eigenbasis import parse_count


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
    fix_idx, fix_levels = outlier_corrections(analysis, counts, levels, quantizer, outlier_factor)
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
        sections["GEOM"] = entropy.encode_integers(rows.ravel(), contexts, n_contexts)
        sections["CHCK"] = bitstream.pack_checksum(probe_sums(analysis, counts, levels, quantizer))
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
    return bitstream.assemble(sections, version=2)



def encode_attributes(blob, analysis, source, settings, positions_of):
    """``blob`` with the attribute sections of ``source`` added, and the coders' notes.

    The attribute stage (:func:`spectralc.attributes.attach`), called once
    after the geometry is chosen; ``positions_of()`` returns the positions
    the decoder computes from ``blob`` (asked for only by a coder that needs them).
    """
    return attributes.attach(blob, analysis, source, settings, positions_of)
