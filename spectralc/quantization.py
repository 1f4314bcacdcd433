"""Quantization stage: spectral coefficients to integers and back.

One uniform step for all coefficients, with a dead zone: a coefficient is
rounded down unless its fractional part exceeds ``1 - ROUNDING_OFFSET``.
Spectral coefficients are Laplace-distributed and mostly small, so pulling
the marginal ones to zero saves far more bits than the error it adds
(measured on stanford-bunny, P = 600, at equal surface error: offset 0.25
gave 0.61 geometry bpv at 1e-3 where plain rounding (0.5) needed 0.74; 0.1
and 0.0 were worse again). The decoder just multiplies by the step.

Because each patch basis is
orthonormal, a coefficient error is a position error of the same size
(Parseval), so step ``s`` gives a per-coordinate RMS error of ``s/√12``, the
same as a vertex quantizer with that step; ``step_from_bits`` uses that to
give ``--bits`` the meaning it has in Draco. A step growing with frequency
measured no better (within 0.5 %) and is not offered.
"""

from __future__ import annotations

import numpy as np

from .errors import ParameterError

MAX_ABS_LEVEL = 2**52  # beyond this, float64 no longer holds every integer


def step_from_bits(bits, vertices):
    """Step of an ``bits``-bit uniform grid over the longest bounding-box side.

    Parameters
    ----------
    bits : int, 1..30
    vertices : (n, 3) array

    Returns
    -------
    float

    Examples
    --------
    >>> step_from_bits(2, np.array([[0., 0, 0], [3, 1, 1]]))
    1.0
    """
    if not 1 <= int(bits) <= 30:
        raise ParameterError(f"--bits must be between 1 and 30, got {bits}")
    extent = float(np.ptp(np.asarray(vertices), axis=0).max()) if len(vertices) else 1.0
    return (extent if extent > 0 else 1.0) / (2 ** int(bits) - 1)


ROUNDING_OFFSET = 0.25


def quantize(coefficients, step, rounding_offset=ROUNDING_OFFSET):
    """Dead-zone quantization: ``sign(c) · floor(|c| / step + rounding_offset)`` as int64.

    Parameters
    ----------
    coefficients : array of float
    step : float
    rounding_offset : float in [0, 0.5]
        0.5 is rounding to nearest; smaller values widen the zero bin.

    Returns
    -------
    array of int64

    Examples
    --------
    >>> quantize(np.array([0.26, -0.74, 1.0, 0.6]), 0.5).tolist()
    [0, -1, 2, 1]
    >>> quantize(np.array([0.26, -0.74]), 0.5, rounding_offset=0.5).tolist()
    [1, -1]
    """
    if not np.isfinite(step) or step <= 0:
        raise ParameterError(f"quantization step must be positive, got {step}")
    c = np.asarray(coefficients, dtype=np.float64) / step
    levels = np.sign(c) * np.floor(np.abs(c) + rounding_offset)
    if levels.size and np.abs(levels).max() > MAX_ABS_LEVEL:
        raise ParameterError("quantization step too small for the coordinates' range")
    return levels.astype(np.int64)


def dequantize(levels, step):
    """Inverse of :func:`quantize` up to its error (at most ``(1 - rounding_offset) · step``): ``levels · step``."""
    return np.asarray(levels, dtype=np.float64) * step
