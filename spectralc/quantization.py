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
same as a vertex quantizer with that step; :meth:`Quantizer.from_bits` uses
that to give ``--bits`` the meaning it has in Draco. A step growing with
frequency measured no better (within 0.5 %) and is not offered.

The step has one unit everywhere outside this module: a fraction of the
mesh's bounding-box diagonal (the CLI's ``--step``, the settings, the PARM
section). :class:`Quantizer` holds that relative step with the diagonal and
is the only place that turns it into an absolute step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .metrics import bbox_diagonal

MAX_ABS_LEVEL = 2**52  # beyond this, float64 no longer holds every integer


#: Dead-zone rounding offset (see the module docstring); 0.5 would be rounding to nearest.
ROUNDING_OFFSET = 0.25
#: ``--bits`` range: 1 bit is the coarsest grid, 30 keeps levels far inside int64.
BITS_RANGE = (1, 30)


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


def check_step(step):
    """A relative quantization step as a positive finite float, or :class:`ParameterError`."""
    try:
        value = float(step)
    except (TypeError, ValueError):
        raise ParameterError(f"quantization step must be a number, got {step!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"quantization step must be positive, got {step}")
    return value


def check_bits(bits):
    """``--bits`` as an int in :data:`BITS_RANGE`, or :class:`ParameterError`."""
    lo, hi = BITS_RANGE
    if isinstance(bits, bool) or int(bits) != bits or not lo <= int(bits) <= hi:
        raise ParameterError(f"--bits must be between {lo} and {hi}, got {bits}")
    return int(bits)


def step_unit(vertices):
    """The length a relative step is a fraction of: the bounding-box diagonal (1 for a single point)."""
    # A mesh collapsed to a point still needs a unit for the step.
    return bbox_diagonal(vertices) or 1.0


@dataclass(frozen=True)
class Quantizer:
    """The uniform dead-zone quantizer of one file: a step relative to the bbox diagonal.

    Attributes
    ----------
    step : float
        Relative step (what PARM stores and ``--step`` means).
    diagonal : float
        The unit (:func:`step_unit` of the mesh; PARM stores it too).

    Examples
    --------
    >>> q = Quantizer(step=0.01, diagonal=50.0)
    >>> q.absolute_step
    0.5
    >>> q.quantize(np.array([0.26, -0.74, 1.0])).tolist()
    [0, -1, 2]
    >>> q.dequantize(np.array([0, -1, 2])).tolist()
    [0.0, -0.5, 1.0]
    """

    step: float
    diagonal: float

    def __post_init__(self):
        object.__setattr__(self, "step", check_step(self.step))
        if not (np.isfinite(self.diagonal) and self.diagonal > 0):
            raise ParameterError(f"the step's unit (bbox diagonal) must be positive, got {self.diagonal}")

    @classmethod
    def for_mesh(cls, step, vertices):
        """Relative ``step`` on the mesh ``vertices`` (its unit is :func:`step_unit`)."""
        return cls(step, step_unit(vertices))

    @classmethod
    def from_bits(cls, bits, vertices):
        """The step of a ``bits``-bit uniform grid over the longest bounding-box side (Draco's ``--bits``).

        Examples
        --------
        >>> q = Quantizer.from_bits(2, np.array([[0., 0, 0], [3, 0, 4]]))
        >>> q.absolute_step, q.diagonal
        (1.3333333333333333, 5.0)
        """
        bits = check_bits(bits)
        V = np.asarray(vertices, dtype=np.float64)
        extent = float(np.ptp(V, axis=0).max()) if len(V) else 1.0
        diagonal = step_unit(V)
        return cls(((extent if extent > 0 else 1.0) / (2**bits - 1)) / diagonal, diagonal)

    @property
    def absolute_step(self):
        """The step in the mesh's units: ``step × diagonal``."""
        return self.step * self.diagonal

    def quantize(self, values, rounding_offset=ROUNDING_OFFSET):
        """Integer levels of ``values`` (mesh units): :func:`quantize` with :attr:`absolute_step`."""
        return quantize(values, self.absolute_step, rounding_offset)

    def dequantize(self, levels):
        """Values (mesh units) of integer ``levels``."""
        return dequantize(levels, self.absolute_step)
