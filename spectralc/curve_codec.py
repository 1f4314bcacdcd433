"""The codec for contours: FFT transform → quantization → entropy → container.

The same stages as the mesh codec (:mod:`spectralc.codec`) minus the ones a
contour does not need: there is no connectivity to code (a polyline's is its
point count and whether it is closed), no partition (a million points are one
transform) and no eigensolver (:mod:`spectralc.curve_transform` is the
closed-form eigenbasis). The quantizer (:mod:`spectralc.quantization`), the
entropy coder with band contexts (:mod:`spectralc.entropy`) and the container
(:mod:`spectralc.container`) are the mesh codec's. Encoding at a step or under an error bound, from
polylines, is :func:`spectralc.curve_rate_control.encode`.

Sections (spec: ``docs/container.md``): ``CRVH`` the curve header (step,
origin, diagonal, then per polyline its point count, closed flag and kept
coefficient count), ``CRVG`` the entropy-coded coefficients.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from . import container, curve_transform, entropy, varint
from .curve_io import Curve
from .eigenbasis import parse_count, resolve_count
from .errors import ContainerError, ParameterError
from .quantization import Quantizer, step_unit

HEADER_TAG, GEOMETRY_TAG = "CRVH", "CRVG"
CURVE_FORMAT = 1
_HEAD = struct.Struct("<BBd3dd")
MAX_POINTS = 200_000_000
# The entropy coder's band contexts take patches below 2^24 points.
MAX_CURVE_POINTS = 2**entropy.MAX_PATCH_LOG2
#: Coordinates per coefficient (x, y, z; a 2D contour's z levels are all zero and cost a few bits).
N_AXES = 3


@dataclass
class CurveAnalysis:
    """Polylines and their spectral coefficients, ready to quantize at any step.

    Attributes
    ----------
    curves : list of Curve
        The input.
    origin : (3,) array
        Bounding-box centre of all points (subtracted before the transform).
    diagonal : float
        Bounding-box diagonal of all points (the unit of ``step`` and errors).
    coefficients : list of (n_c, 3) arrays
        Per polyline, in :mod:`~spectralc.curve_transform` basis order.
    """

    curves: list
    origin: np.ndarray
    diagonal: float
    coefficients: list

    @property
    def sizes(self):
        return np.array([len(c) for c in self.curves], dtype=np.int64)

    @property
    def n_points(self):
        return int(self.sizes.sum())


def analyse(curves):
    """Transform every polyline of ``curves`` (list of :class:`~spectralc.curve_io.Curve`).

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    >>> a = analyse([Curve(np.c_[np.cos(t), np.sin(t), 0 * t], True)])
    >>> a.coefficients[0].shape, round(a.diagonal, 3)
    ((50, 3), 2.826)
    """
    curves = list(curves)
    if not curves:
        raise ParameterError("no polyline to encode")
    total = sum(len(c) for c in curves)
    if total > MAX_POINTS or max(len(c) for c in curves) >= MAX_CURVE_POINTS:
        raise ParameterError(f"too many points for the container format ({total}; at most {MAX_POINTS} in all "
                             f"and {MAX_CURVE_POINTS - 1} per polyline)")
    P = np.concatenate([c.points for c in curves])
    origin = (P.min(axis=0) + P.max(axis=0)) / 2.0
    coefficients = [curve_transform.analyse(c.points - origin, c.closed) for c in curves]
    return CurveAnalysis(curves, origin, step_unit(P), coefficients)


def kept_counts(analysis, keep):
    """Coefficients kept per polyline for ``keep`` (a fraction in (0, 1] or a count above 1), pair-aligned."""
    keep = parse_count(keep, "keep")
    return np.array([curve_transform.pair_aligned(resolve_count(keep, len(c)), len(c), c.closed)
                     for c in analysis.curves], dtype=np.int64)


def quantize(analysis, keep, step):
    """Kept counts and integer levels per polyline; all-zero tails are dropped (pairs kept whole).

    Parameters
    ----------
    analysis : CurveAnalysis
    keep : float or int
        Fraction of each polyline's coefficients, or a count.
    step : float
        Quantization step relative to the bounding-box diagonal.

    Returns
    -------
    counts : (n_curves,) int array
    levels : list of (counts[c], 3) int64 arrays
    """
    quantizer = Quantizer(step, analysis.diagonal)
    counts, levels = [], []
    for curve, C, k in zip(analysis.curves, analysis.coefficients, kept_counts(analysis, keep)):
        q = quantizer.quantize(C[:k])
        nz = np.flatnonzero(np.any(q != 0, axis=1))
        k = curve_transform.pair_aligned(int(nz[-1]) + 1 if nz.size else 1, len(curve), curve.closed)
        counts.append(k)
        levels.append(q[:k])
    return np.array(counts, dtype=np.int64), levels


def point_rms_error(analysis, keep, step):
    """Per-point RMS displacement of the decoded polylines, relative to the diagonal, without decoding.

    Exact by Parseval: each basis is orthonormal, so a polyline's squared
    position error is its coefficients' squared error, dropped ones included.
    """
    counts, levels = quantize(analysis, keep, step)
    quantizer = Quantizer(step, analysis.diagonal)
    total = 0.0
    for C, k, q in zip(analysis.coefficients, counts, levels):
        err = C[:k] - quantizer.dequantize(q)
        total += float(np.sum(err**2) + np.sum(C[k:] ** 2))
    return float(np.sqrt(total / max(analysis.n_points, 1))) / analysis.diagonal


def encode_analysis(analysis, keep, step):
    """Quantize, entropy-code and pack an analysis into container bytes."""
    counts, levels = quantize(analysis, keep, step)
    contexts, n_contexts = entropy.band_contexts(analysis.sizes, counts, n_axes=N_AXES)
    values = np.concatenate([q.ravel() for q in levels])
    return container.pack({
        HEADER_TAG: _pack_header(analysis, counts, step),
        GEOMETRY_TAG: entropy.encode_integers(values, contexts.ravel(), n_contexts),
    })


def reconstruct(analysis, keep, step):
    """The polylines :func:`decode` would return for these settings, without a container."""
    _, levels = quantize(analysis, keep, step)
    quantizer = Quantizer(step, analysis.diagonal)
    return [_synthesise(q, quantizer, len(c), c.closed, analysis.origin)
            for c, q in zip(analysis.curves, levels)]


def _synthesise(levels, quantizer, n, closed, origin):
    C = np.zeros((n, N_AXES))
    C[: len(levels)] = quantizer.dequantize(levels)
    return Curve(curve_transform.synthesise(C, closed) + origin, closed)


def is_curve_container(sections) -> bool:
    """True when unpacked container sections hold polylines rather than a mesh."""
    return HEADER_TAG in sections


def decode(data):
    """Decompress container bytes (or unpacked sections) written by :func:`encode` into polylines.

    Returns
    -------
    list of Curve
        Same point counts, order and closed flags as the input.

    Raises
    ------
    ContainerError
        Corrupted, truncated or foreign input.
    """
    sections = data if isinstance(data, dict) else container.unpack(data)
    for tag in (HEADER_TAG, GEOMETRY_TAG):
        if tag not in sections:
            raise ContainerError(f"missing section {tag}")
    head = read_header(sections[HEADER_TAG])
    sizes, closed, counts = head["sizes"], head["closed"], head["kept"]
    quantizer = Quantizer(head["step"], head["diagonal"])
    contexts, n_contexts = entropy.band_contexts(sizes, counts, n_axes=N_AXES)
    values = entropy.decode_integers(sections[GEOMETRY_TAG], contexts.ravel(), n_contexts)
    if len(values) != N_AXES * int(counts.sum()):
        raise ContainerError("curve geometry section has the wrong number of coefficients")
    splits = np.cumsum(N_AXES * counts)[:-1]
    return [_synthesise(q.reshape(-1, N_AXES), quantizer, int(n), bool(c), head["origin"])
            for q, n, c in zip(np.split(values, splits), sizes, closed)]


def _pack_header(analysis, counts, step):
    head = _HEAD.pack(CURVE_FORMAT, 0, float(step), *analysis.origin, analysis.diagonal)
    table = np.stack([analysis.sizes, [int(c.closed) for c in analysis.curves], counts], axis=1)
    return head + varint.pack([len(analysis.curves)]) + varint.pack(table.ravel())


def read_header(payload):
    """The ``CRVH`` section as a dict: ``step``, ``origin``, ``diagonal``, ``sizes``, ``closed``, ``kept``."""
    if len(payload) < _HEAD.size + 1:
        raise ContainerError("curve header is truncated")
    version, _flags, step, ox, oy, oz, diagonal = _HEAD.unpack_from(payload)
    if version != CURVE_FORMAT:
        raise ContainerError(f"unsupported curve section version {version} (this spectralc reads {CURVE_FORMAT})")
    values = np.array([step, ox, oy, oz, diagonal])
    if not np.all(np.isfinite(values)) or step <= 0 or diagonal <= 0:
        raise ContainerError("curve header parameters are out of range (corrupted?)")
    rest = payload[_HEAD.size :]
    n_curves, used = _first_varint(rest)
    if n_curves < 1 or 3 * n_curves > len(rest) - used:
        raise ContainerError("curve header has a bad polyline count (corrupted?)")
    table = varint.unpack(rest[used:], 3 * n_curves, "curve table").astype(np.int64).reshape(-1, 3)
    sizes, closed, kept = table[:, 0], table[:, 1], table[:, 2]
    if (np.any(closed > 1) or np.any(sizes < 2 + closed) or sizes.sum() > MAX_POINTS
            or np.any(sizes >= MAX_CURVE_POINTS)
            or np.any(kept < 1) or np.any(kept > sizes)):
        raise ContainerError("curve table is corrupted")
    return {"step": step, "origin": np.array([ox, oy, oz]), "diagonal": diagonal,
            "sizes": sizes, "closed": closed.astype(bool), "kept": kept}


def _first_varint(payload):
    value, shift = 0, 0
    for used, byte in enumerate(payload[:10], start=1):
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, used
    raise ContainerError("curve header is corrupted (varint too long)")


def describe(data):
    """Header, parameters and section sizes of a curve container, as a JSON-ready dict."""
    sections = container.unpack(data)
    head = read_header(sections.get(HEADER_TAG, b""))
    n = max(int(head["sizes"].sum()), 1)
    return {
        "format_version": container.version(data),
        "kind": "curves",
        "bytes": len(data),
        "sections": {tag: framed for tag, (_, _, framed) in container.layout(data).items()},
        "curves": len(head["sizes"]),
        "points": int(head["sizes"].sum()),
        "closed": head["closed"].tolist(),
        "kept": head["kept"].tolist(),
        "step": head["step"],
        "origin": head["origin"].tolist(),
        "diagonal": head["diagonal"],
        "bpp": 8 * len(data) / n,
    }
