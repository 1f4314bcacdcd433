"""Outlier stage: explicit corrections for the few vertices the spectral reconstruction misses most.

Truncation and dead-zone quantization smooth away sharp features, so the
maximum error of a spectral reconstruction sits far above its RMS (about 12×
on horse at the default setting, where Draco's is about 4×). Sending a
quantized residual for the vertices displaced more than 1.5× the RMS (capped
at 1 % of them) cut the maximum surface error by 10–45 % for 1–1.5 % more
bytes (horse 2.1e-3 → 1.2e-3, fandisk 1.7e-3 → 1.1e-3 of the diagonal at
step 8.6e-4); a finer step buys the same maximum for far more bits.

The stage picks the vertices, and codes their indices (as gaps) and their
residual levels with the entropy stage's coder.
"""

from __future__ import annotations

import struct

import numpy as np

from . import entropy
from .errors import ContainerError

#: Vertices displaced more than this many times the RMS displacement are corrected.
DEFAULT_FACTOR = 1.5
#: At most this fraction of the vertices is corrected.
MAX_FRACTION = 0.01


def select(displacement, factor=DEFAULT_FACTOR, max_fraction=MAX_FRACTION):
    """Indices (ascending) of the vertices worth correcting.

    Parameters
    ----------
    displacement : (n,) float array
        Distance of each reconstructed vertex from its original position.
    factor : float
        Threshold in units of the RMS displacement; 0 selects nothing.
    max_fraction : float
        Cap on the share of vertices selected (the largest displacements win).

    Returns
    -------
    (m,) int64 array

    Examples
    --------
    >>> select(np.array([1.0, 1.0, 1.0, 1.0, 9.0]), factor=1.5, max_fraction=0.5).tolist()
    [4]
    """
    d = np.asarray(displacement, dtype=np.float64)
    if factor <= 0 or d.size == 0:
        return np.zeros(0, dtype=np.int64)
    rms = np.sqrt(np.mean(d**2))
    candidates = np.flatnonzero(d > factor * rms)
    cap = int(max_fraction * d.size)
    if candidates.size > cap:
        candidates = candidates[np.argsort(d[candidates], kind="stable")[::-1][:cap]]
    return np.sort(candidates).astype(np.int64)


def corrections(original, reconstructed, quantizer, factor=DEFAULT_FACTOR):
    """Indices and quantized residuals that bring the worst vertices back.

    Parameters
    ----------
    original, reconstructed : (n, 3) float arrays
    quantizer : quantization.Quantizer
        Quantizes the residuals (the coefficients' quantizer).
    factor : float
        See :func:`select`.

    Returns
    -------
    indices : (m,) int64 array
    levels : (m, 3) int64 array
    """
    residual = np.asarray(original) - np.asarray(reconstructed)
    idx = select(np.linalg.norm(residual, axis=1), factor)
    levels = quantizer.quantize(residual[idx])
    keep = np.any(levels != 0, axis=1)  # a residual below the step is not worth its index
    return idx[keep], levels[keep]


def apply(X, indices, levels, quantizer):
    """Add the decoded residuals (dequantized by ``quantizer``) to the reconstruction, in place; returns ``X``."""
    X[indices] += quantizer.dequantize(levels)
    return X


def pack(indices, levels):
    """Section payload: ``count : u32``, entropy-coded index gaps, entropy-coded levels."""
    indices = np.asarray(indices, dtype=np.int64)
    gaps = np.diff(indices, prepend=-1) - 1
    gap_payload = entropy.encode_integers(gaps, np.zeros(len(gaps), dtype=np.int64), 1)
    level_payload = entropy.encode_integers(np.asarray(levels).ravel(), *_axis_contexts(len(indices)))
    return struct.pack("<II", len(indices), len(gap_payload)) + gap_payload + level_payload


def unpack(payload, n_vertices):
    """Inverse of :func:`pack`, checked against the vertex count: ``(indices, levels)``."""
    if len(payload) < 8:
        raise ContainerError("outlier section is truncated")
    count, gap_len = struct.unpack_from("<II", payload)
    if count > n_vertices or gap_len > len(payload) - 8:
        raise ContainerError("outlier section is corrupted")
    gaps = entropy.decode_integers(payload[8 : 8 + gap_len], np.zeros(count, dtype=np.int64), 1)
    if np.any(gaps < 0):
        raise ContainerError("outlier section is corrupted")
    indices = np.cumsum(gaps + 1) - 1
    if count and (indices[-1] >= n_vertices or indices.min() < 0):
        raise ContainerError("outlier section indexes missing vertices")
    levels = entropy.decode_integers(payload[8 + gap_len :], *_axis_contexts(count))
    return indices, levels.reshape(count, 3)


def _axis_contexts(count):
    return np.tile(np.arange(3, dtype=np.int64), count), 3
