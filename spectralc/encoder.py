"""Encoder stage: an :class:`~spectralc.analysis.Analysis`, a kept count and a step to container bytes.

Quantize the coefficients (:mod:`spectralc.analysis`), pick the outlier
corrections, entropy-code the levels and assemble every stage's section
(:mod:`spectralc.bitstream`). Cheap next to :func:`analysis.analyse`, so rate
control calls it once per candidate setting.
"""

from __future__ import annotations

import numpy as np

from . import bitstream, entropy, outliers, partition
from .analysis import outlier_corrections, probe_sums, quantize_analysis
from .eigenbasis import parse_count


def encode_analysis(analysis, keep, step, outlier_factor=outliers.DEFAULT_FACTOR):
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
    values = np.concatenate([q.ravel() for q in levels]) if levels else np.zeros(0, np.int64)
    params = bitstream.Params(analysis.n_vertices, len(analysis.faces), len(analysis.patches), analysis.patch_size,
                              analysis.laplacian, quantizer, analysis.origin, keep, partition.metis_version())
    return bitstream.assemble({
        "PARM": bitstream.pack_params(params),
        "CONN": analysis.connectivity,
        "KEEP": bitstream.pack_keep(counts, sizes, keep),
        "SEED": bitstream.pack_seeds([p.seeds for p in analysis.patches]),
        "GEOM": entropy.encode_integers(values, contexts, n_contexts),
        "CHCK": bitstream.pack_checksum(probe_sums(analysis, counts, levels, quantizer)),
        "OUTL": outliers.pack(fix_idx, fix_levels),
    })
