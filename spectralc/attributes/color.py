"""Per-vertex colours coded spectrally on the geometry's patch bases (section ``COLR``).

A scan's colour is a smooth signal on the same mesh as its positions, so it
is coded the way the positions are: each patch's colours are projected on
the patch's canonical Laplacian eigenbasis (:mod:`spectralc.transform`),
quantized with one dead-zone step (:mod:`spectralc.quantization`) and
entropy-coded per frequency band (:mod:`spectralc.entropy`). The decoder
rebuilds each patch basis once for the positions and the colours together
(:func:`spectralc.transform.synthesise` takes coefficient arrays of any
width).

Colour space
------------
Before the transform, RGB in units of the colour range (0..1) is rotated
into an *orthonormal* luma/chroma basis, the axes of YCoCg scaled to unit
length::

    Y  = (R + G + B) / √3,   Co = (R − B) / √2,   Cg = (2G − R − B) / √6

The axes decorrelate like YCoCg's (luma, orange–blue and green–magenta
opponents, as JPEG's YCbCr does); being orthonormal, a coefficient error is
an RGB error of the same size (Parseval twice: the colour rotation and the
patch basis), so the step is chosen in coefficient space for a bound that
holds in RGB, and one step for all three axes is the MSE-optimal split of
the bits. Plain YCoCg's inverse would amplify errors unequally (R and B get
3σ², G 2σ² from three errors of variance σ²). Integer reversibility
(YCoCg-R) is not needed: the coding is lossy to a step. Alpha, when present,
is a fourth axis of its own.

Error
-----
``max_error`` bounds the RMS over vertices and channels of decoded minus
input colour, as a fraction of the colour type's range (255 for uint8, 65535
for uint16, 1 for floats), *after* the decoder's rounding to the input's
type. :func:`code_colors` finds the step in coefficient space (exact for
the orthonormal Kirchhoff basis, less the rounding's expected share), then
verifies it on the decoder's reconstruction, rounding included, and moves it
until the bound holds with little to spare. The decoder rebuilds as many
basis vectors as the geometry keeps in each patch, or all of them where the
colours need more (:func:`kept_counts`).

Payload (``COLR``)
------------------
``channels u8`` (3 or 4), ``sample type u8`` (:data:`SAMPLE_TYPES`),
``colour space u8`` (0: the orthonormal rotation above), ``reserved u8`` (0),
``step f64`` (in range units, in the rotated space), then one bit per patch
(``⌈P/8⌉`` bytes, LSB first): 0 if the patch keeps as many colour
coefficients as its geometry (the ``KEEP`` table's count), 1 if it keeps all
``n_p`` (:func:`kept_counts`). Then the levels: every patch's kept rows in
patch order, then eigenvalue order, ``channels`` values a row, coded by
:func:`spectralc.entropy.encode_integers` with the contexts
:func:`spectralc.entropy.band_contexts` gives for ``n_axes = channels``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..errors import ContainerError, MeshError, ParameterError
from ..quantization import ROUNDING_OFFSET, dequantize, quantize

#: Sample type codes of the payload -> numpy dtype the decoder writes.
SAMPLE_TYPES = {0: np.dtype("u1"), 1: np.dtype("u2"), 2: np.dtype("f4"), 3: np.dtype("f8")}
TYPE_CODES = {dtype: code for code, dtype in SAMPLE_TYPES.items()}
#: Colour space code 0: the orthonormal luma/chroma rotation (module docstring).
ORTHONORMAL_YCOCG = 0
ROTATION = np.array([[1.0, 1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 2.0, -1.0]]) / np.sqrt([[3.0], [2.0], [6.0]])
HEADER = struct.Struct("<BBBBd")
#: Each verification moves the step by the ratio of bound to error times this.
STEP_MARGIN = 0.99
#: A verified error at least this fraction of the bound ends the search.
CLOSE_ENOUGH = 0.97
#: Verifications before giving up on the bound (each is one reconstruction).
MAX_VERIFICATIONS = 12
#: The step search's bracket ends at this many times the bound, and stops when its ends are this close.
SEARCH_CEILING = 64.0
SEARCH_TOLERANCE = 1e-3


def value_range(dtype):
    """The range colour values of ``dtype`` span: the largest value of an unsigned type, 1 for floats.

    Examples
    --------
    >>> value_range(np.uint8), value_range(np.float32)
    (255.0, 1.0)
    """
    dtype = np.dtype(dtype)
    if dtype.kind == "u":
        return float(np.iinfo(dtype).max)
    if dtype.kind == "f":
        return 1.0
    raise ParameterError(f"colours must be unsigned integers or floats, got {dtype}")


def output_type(dtype):
    """The payload's sample type for colours of ``dtype``: integer types up to 16 bits, else float64.

    Signed integer colours (rare) that passed :func:`check` are non-negative and stored as uint8/uint16.
    """
    dtype = np.dtype(dtype)
    if dtype in TYPE_CODES:
        return dtype
    if dtype.kind in "iu":
        return np.dtype("u1") if np.iinfo(dtype).max <= 255 else np.dtype("u2")
    return np.dtype("f8")


def check(colors, n_vertices):
    """Colours as they may be coded, or :class:`MeshError` saying in one line what is wrong.

    Parameters
    ----------
    colors : (n, 3) or (n, 4) array
        RGB or RGBA per vertex: unsigned integers (their full range) or floats in [0, 1].
    n_vertices : int

    Returns
    -------
    (n, c) array of :func:`output_type`

    Examples
    --------
    >>> check(np.array([[0.5, 0.2, 1.5]]), 1)
    Traceback (most recent call last):
    spectralc.errors.MeshError: vertex 0 has colour 1.5, outside 0..1 (float colours are fractions of full intensity)
    """
    C = np.asarray(colors)
    if C.ndim != 2 or C.shape[1] not in (3, 4) or len(C) != n_vertices:
        raise MeshError(f"colours must be an (n, 3) or (n, 4) array for {n_vertices} vertices, got shape {C.shape}")
    if C.dtype.kind not in "iuf":
        raise MeshError(f"colours must be numbers, got {C.dtype}")
    if C.dtype.kind == "f":
        bad = ~np.isfinite(C)
        if bad.any():
            v = int(np.argmax(bad.any(axis=1)))
            raise MeshError(f"vertex {v} has a NaN or infinite colour")
        hi = 1.0
    else:
        hi = value_range(output_type(C.dtype)) if C.dtype.kind == "i" else value_range(C.dtype)
    bad = (C < 0) | (C > hi)
    if bad.any():
        v, ch = np.argwhere(bad)[0]
        what = "0..1 (float colours are fractions of full intensity)" if C.dtype.kind == "f" else f"0..{hi:g}"
        raise MeshError(f"vertex {v} has colour {C[v, ch]:g}, outside {what}")
    return C.astype(output_type(C.dtype), copy=False)


def to_signal(colors):
    """Colours (checked) as the coded signal: range units, rotated to orthonormal luma/chroma.

    Returns
    -------
    (n, c) float64 array
    """
    C = np.asarray(colors, np.float64) / value_range(np.asarray(colors).dtype)
    S = C.copy()
    S[:, :3] = C[:, :3] @ ROTATION.T
    return S


def from_signal(signal, dtype):
    """Inverse of :func:`to_signal`, clipped to the range and rounded to ``dtype`` (what the decoder writes)."""
    C = np.array(signal, np.float64)
    C[:, :3] = signal[:, :3] @ ROTATION  # the inverse of an orthonormal matrix is its transpose
    C = np.clip(C, 0.0, 1.0) * value_range(dtype)
    dtype = np.dtype(dtype)
    return np.rint(C).astype(dtype) if dtype.kind == "u" else C.astype(dtype)


def rms_error(reference, decoded):
    """RMS over vertices and channels of ``decoded − reference``, as a fraction of the range.

    Examples
    --------
    >>> rms_error(np.array([[0, 0, 0]], np.uint8), np.array([[3, 0, 0]], np.uint8)) * 255
    1.7320508075688772
    """
    scale = value_range(np.asarray(reference).dtype)
    d = (np.asarray(decoded, np.float64) - np.asarray(reference, np.float64)) / scale
    return float(np.sqrt(np.mean(d * d))) if d.size else 0.0


@dataclass
class ColorCode:
    """The coded colours of one mesh, as :func:`encode` chose them.

    Attributes
    ----------
    payload : bytes
        The ``COLR`` section.
    counts : (P,) int array
        Kept colour coefficients per patch (cluster-aligned).
    levels : list of (counts[p], c) int arrays
    step : float
        In range units, in the rotated colour space.
    decoded : (n, c) array
        What the decoder returns, in the analysis's vertex order and the colours' type.
    error : float
        :func:`rms_error` of ``decoded``.
    """

    payload: bytes
    counts: np.ndarray
    levels: list
    step: float
    decoded: np.ndarray
    error: float


def _coefficient_error(coefficients, step):
    """Squared error summed over every coefficient: Parseval's RMS² × (n·c) for an orthonormal basis."""
    total = 0.0
    for c in coefficients:
        total += float(np.sum((c - dequantize(quantize(c, step), step)) ** 2))
    return total


def search_step(coefficients, n_values, max_error):
    """The largest step whose coefficient-space RMS error is at most ``max_error`` (bisection on log step).

    Exact for the orthonormal Kirchhoff basis, before the decoder's rounding.
    Which coefficients :func:`kept_counts` keeps does not change it: it only
    drops levels that are zero.

    Parameters
    ----------
    coefficients : list of (n_p, c) float arrays
        Every patch's whole spectrum of the signal.
    n_values : int
        Vertices × channels.
    max_error : float
    """
    budget = max_error**2 * n_values
    # The dead zone moves no coefficient by more than (1 - offset) steps, so
    # this step always meets the bound; the search only grows it.
    lo, hi = max_error / (1.0 - ROUNDING_OFFSET), max_error * SEARCH_CEILING
    while hi / lo > 1.0 + SEARCH_TOLERANCE:
        mid = np.sqrt(lo * hi)
        if _coefficient_error(coefficients, mid) <= budget:
            lo = mid
        else:
            hi = mid
    return lo


def kept_counts(levels, geometry_counts):
    """Colour coefficients kept per patch: the geometry's count, or the whole patch when it needs more.

    Both are cluster boundaries of the patch spectrum (the decoder checks
    that), so no cluster table is needed; the levels past the geometry's
    count are zero in the first case, so nothing is lost. One bit a patch
    says which.

    Parameters
    ----------
    levels : list of (n_p, c) int arrays
        The whole spectrum, quantized.
    geometry_counts : (P,) int array

    Returns
    -------
    (P,) int array

    Examples
    --------
    >>> kept_counts([np.array([[3], [0], [0]]), np.array([[1], [0], [2]])], [1, 2]).tolist()
    [1, 3]
    """
    return np.array([k if not np.any(q[int(k):]) else len(q) for q, k in zip(levels, geometry_counts)],
                    dtype=np.int64)


def _trial(coefficients, geometry_counts, colors, step, synthesise):
    """Quantize at ``step`` and decode as the decoder would: ``(step, counts, levels, decoded, error)``."""
    full = [quantize(c, step) for c in coefficients]
    counts = kept_counts(full, geometry_counts)
    levels = [q[:k] for q, k in zip(full, counts)]
    decoded = from_signal(synthesise(counts, [dequantize(q, step) for q in levels]), np.asarray(colors).dtype)
    return step, counts, levels, decoded, rms_error(colors, decoded)


def code_colors(coefficients, geometry_counts, colors, max_error, synthesise):
    """Code per-vertex colours, given their spectrum on the patch bases, within ``max_error``.

    Parameters
    ----------
    coefficients : list of (n_p, c) float arrays
        Every patch's whole spectrum of :func:`to_signal` of ``colors``
        (``Context.project``).
    geometry_counts : (P,) int array
        Basis vectors the decoder rebuilds for the geometry.
    colors : (n, 3) or (n, 4) array
        Checked colours (:func:`check`), in the decoder's vertex order.
    max_error : float
        RMS bound as a fraction of the colour range, after the decoder's rounding.
    synthesise : callable
        ``synthesise(counts, coefficients) -> (n, c)``: the signal the decoder
        rebuilds from each patch's lowest ``counts[p]`` coefficients
        (:func:`spectralc.analysis.synthesise_signal`).

    Returns
    -------
    ColorCode

    Raises
    ------
    ParameterError
        ``max_error`` is not positive, or cannot be met.
    """
    if not (np.isfinite(max_error) and max_error > 0):
        raise ParameterError(f"colour error must be positive, got {max_error}")
    dtype = np.asarray(colors).dtype
    n_values = int(np.asarray(colors).size)
    # Rounding to an integer type adds about a quantum²/12 of squared error
    # to what the coefficients carry: aim below the bound by that much.
    quantum = 1.0 / value_range(dtype) if np.dtype(dtype).kind == "u" else 0.0
    target = np.sqrt(max(max_error**2 - quantum**2 / 12.0, max_error**2 / 4.0))
    step = search_step(coefficients, n_values, target)
    # Verify on the decoder's reconstruction: rounding to an integer type is
    # far from linear (small errors round away entirely), so search the step
    # between the largest that met the bound and the smallest that did not.
    best, failed = None, None
    for _ in range(MAX_VERIFICATIONS):
        trial = _trial(coefficients, geometry_counts, colors, step, synthesise)
        error = trial[-1]
        if error <= max_error:
            best = trial
            if error >= CLOSE_ENOUGH * max_error:
                break
        else:
            failed = step
        if best is not None and failed is not None:
            if failed / best[0] < 1.0 + SEARCH_TOLERANCE * 10:
                break
            step = np.sqrt(best[0] * failed)
        else:  # error grows about linearly with the step: aim just under the bound
            step *= np.clip(STEP_MARGIN * max_error / max(error, 1e-300), 0.25, 4.0)
    if best is None:
        raise ParameterError(f"cannot meet colour error {max_error:g}: {error:.3g} after "
                             f"{MAX_VERIFICATIONS} tries (is it below what {dtype} colours can hold?)")
    step, counts, levels, decoded, error = best
    sizes = [len(c) for c in coefficients]
    return ColorCode(pack(counts, geometry_counts, sizes, levels, step, dtype), counts, levels, step, decoded, error)


def pack(counts, geometry_counts, sizes, levels, step, dtype):
    """The ``COLR`` payload (layout in the module docstring)."""
    from .. import entropy  # constriction loads scipy: not on the CLI's light paths (info, --help)

    channels = levels[0].shape[1] if levels else 3
    counts = np.asarray(counts, dtype=np.int64)
    whole = counts != np.asarray(geometry_counts, dtype=np.int64)
    contexts, n_contexts = entropy.band_contexts(sizes, counts, n_axes=channels)
    rows = np.concatenate(levels) if levels else np.zeros((0, channels), np.int64)
    head = HEADER.pack(channels, TYPE_CODES[np.dtype(dtype)], ORTHONORMAL_YCOCG, 0, step)
    return head + np.packbits(whole, bitorder="little").tobytes() + entropy.encode_integers(
        rows.ravel(), contexts.ravel(), n_contexts)


@dataclass
class ColorLevels:
    """What a ``COLR`` payload holds, checked against the patch layout.

    Attributes
    ----------
    counts : (P,) int array
    coefficients : list of (counts[p], c) float arrays
        Dequantized, in the rotated colour space.
    dtype : numpy dtype
        What the decoded colours are written as.
    """

    counts: np.ndarray
    coefficients: list
    dtype: np.dtype


def unpack(payload, sizes, geometry_counts):
    """Inverse of :func:`pack` for patches of ``sizes`` vertices; :class:`ContainerError` on anything else."""
    from .. import entropy

    sizes = np.asarray(sizes, dtype=np.int64)
    n_flag_bytes = (len(sizes) + 7) // 8
    if len(payload) < HEADER.size + n_flag_bytes:
        raise ContainerError("colour section is truncated")
    channels, type_code, space, reserved, step = HEADER.unpack_from(payload)
    if channels not in (3, 4) or type_code not in SAMPLE_TYPES or space != ORTHONORMAL_YCOCG or reserved:
        raise ContainerError("colour section header is corrupted (or from a newer spectralc)")
    if not (np.isfinite(step) and step > 0):
        raise ContainerError("colour section header is corrupted")
    flags = np.frombuffer(payload, np.uint8, n_flag_bytes, HEADER.size)
    whole = np.unpackbits(flags, count=len(sizes), bitorder="little").astype(bool)
    counts = np.where(whole, sizes, np.asarray(geometry_counts, dtype=np.int64))
    contexts, n_contexts = entropy.band_contexts(sizes, counts, n_axes=channels)
    values = entropy.decode_integers(payload[HEADER.size + n_flag_bytes :], contexts.ravel(), n_contexts)
    rows = values.reshape(-1, channels)
    coefficients = [dequantize(q, step) for q in np.split(rows, np.cumsum(counts)[:-1])]
    return ColorLevels(counts, coefficients, SAMPLE_TYPES[type_code])


# --- the attribute stage's coder protocol (spectralc.attributes) ---------------------

#: The optional section this coder writes.
TAGS = ("COLR",)
NAME = "colors"


#: Colours are coded on the geometry's patch bases (:meth:`Context.project`),
#: so a coloured mesh is coded in the spectral mode.
NEEDS_PATCH_BASES = True


def carries(source, settings):
    """``["colors"]`` when ``source`` (a :class:`~spectralc.formats.base.Mesh`) has per-vertex colours."""
    return [NAME] if getattr(source, "colors", None) is not None else []


def encode(source, context):
    """The ``COLR`` section of ``source``'s colours, within ``context.settings.color_error``.

    Raises
    ------
    MeshError
        NaN or out-of-range colours (:func:`check`).
    """
    if source.colors is None:
        return {}
    colors = check(source.colors, len(source.vertices))[context.order]
    coefficients = context.project(to_signal(colors))
    code = code_colors(coefficients, context.counts, colors, context.settings.color_error, context.synthesise_on)
    return {"COLR": code.payload}


def columns(sections, context):
    """Per patch, the dequantized colour coefficients the decoder synthesises with the geometry."""
    sizes = [len(idx) for idx in context.members]
    return unpack(sections["COLR"], sizes, context.counts).coefficients


def decode(sections, context):
    """``{"colors": (n, c) array}`` from the synthesised signal, in the file's colour type."""
    payload = sections["COLR"]
    if len(payload) < HEADER.size:
        raise ContainerError("colour section is truncated")
    type_code = HEADER.unpack_from(payload)[1]
    if type_code not in SAMPLE_TYPES:
        raise ContainerError("colour section header is corrupted (or from a newer spectralc)")
    return {"colors": from_signal(context.signals[NAME], SAMPLE_TYPES[type_code])}


# --- the error metric ----------------------------------------------------------------


def sample_error(reference, test, samples, match):
    """Colour error of ``test`` against ``reference`` (two Meshes) at samples matched by closest point.

    The colours are interpolated linearly at the reference's samples and at
    their matches on ``test`` (:mod:`spectralc.attribute_metrics` draws and
    matches them), each as a fraction of its own type's range.

    Parameters
    ----------
    reference, test : formats.base.Mesh
        Both with per-vertex ``colors``.
    samples : (face, points, barycentric) on ``reference``
    match : (faces, barycentric, valid) on ``test``, closest candidate first

    Returns
    -------
    dict
        ``rms_rel``, ``max_rel``: over samples and channels, as fractions of
        the reference's colour range (the unit of ``--color-error``);
        ``range``: that range (255 for uint8); ``samples``.

    Raises
    ------
    MeshError
        One mesh has RGB and the other RGBA, or bad colours (:func:`check`).
    """
    A, B = check(reference.colors, len(reference.vertices)), check(test.colors, len(test.vertices))
    if A.shape[1] != B.shape[1]:
        raise MeshError(f"one mesh has {A.shape[1]} colour channels and the other {B.shape[1]}")
    face, _, bary = samples
    faces_b, bary_b = match[0][:, 0], match[1][:, 0]
    a = np.einsum("kj,kjc->kc", bary, A[np.asarray(reference.faces)[face]] / value_range(A.dtype))
    b = np.einsum("kj,kjc->kc", bary_b, B[np.asarray(test.faces)[faces_b]] / value_range(B.dtype))
    d = b - a
    return {"rms_rel": float(np.sqrt(np.mean(d * d))), "max_rel": float(np.abs(d).max(initial=0.0)),
            "range": value_range(A.dtype), "samples": int(len(d))}
