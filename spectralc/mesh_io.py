"""Reading and writing triangle meshes (OBJ, PLY, OFF, STL): the one entry point for files.

The parsers live in :mod:`spectralc.formats`, one module per format, with
numpy only (no trimesh at import or at read time). This module picks the
format, names the file in every message, checks that the result is a
usable surface, drops vertices no face uses and merges vertices that share
a position. Writers are deterministic byte for byte; their precision is
either lossless or derived from a quantization step (:func:`to_bytes`).
Everything in the package speaks plain ``(V, F)`` numpy arrays; the only
object here is :class:`Mesh`, which adds what the file carried besides.
"""

from __future__ import annotations

import os

import numpy as np

from . import formats
from .errors import LinesOnlyError, MeshError, ParameterError, PointCloudError
from .formats.base import FULL_DIGITS, Mesh

FORMATS = formats.FORMATS
#: Output rounding may add at most this fraction of the quantization step (``precision="auto"``).
ROUNDING_FRACTION_OF_STEP = 0.01
#: Faces looked at before all of them, when checking that not every face is degenerate.
DEGENERACY_PROBE = 1024
PRECISIONS = ("auto", "float32", "float64")
#: Significant digits of texture coordinates for ``precision="auto"``: UVs are
#: of order 1, so rounding stays under 5e-9, far below any UV grid step.
UV_DIGITS_AUTO = 8

__all__ = ["Mesh", "FORMATS", "read", "write", "to_bytes", "validate", "merge_duplicate_vertices",
           "format_from_name", "sniff_format", "parse_precision", "writable_attributes"]


def format_from_name(name: str) -> str | None:
    """Return the mesh format implied by a file name's extension, or None."""
    ext = os.path.splitext(str(name))[1].lower().lstrip(".")
    return ext if ext in FORMATS else None


def sniff_format(data: bytes) -> str | None:
    r"""Tell the mesh format from a file's first bytes, for input without a telling name.

    Examples
    --------
    >>> sniff_format(b"ply\nformat ascii 1.0\n"), sniff_format(b"OFF\n3 1 0\n"), sniff_format(b"v 0 0 0\n")
    ('ply', 'off', 'obj')
    """
    return formats.sniff(data)


#: Odd 64-bit multipliers that mix a row's three coordinate bit patterns into one key.
_ROW_HASH = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9], dtype=np.uint64)


def _first_occurrences(vertices):
    """Indices of the distinct positions in order of first occurrence, and each vertex's new index."""
    # Rows compared as bit patterns (exact equality; +0.0 turns -0.0 into 0.0
    # so that the two zeros merge); a stable lexsort keeps the first occurrence
    # first in each run of equal rows, and is several times faster than
    # np.unique(axis=0).
    bits = np.ascontiguousarray(np.asarray(vertices, np.float64) + 0.0).view(np.uint64).reshape(-1, 3)
    # Distinct hashes prove distinct rows: the common case (nothing to merge)
    # then costs one sort of one key instead of a three-key lexsort.
    hashes = np.sort(bits @ _ROW_HASH)
    if not np.any(hashes[1:] == hashes[:-1]):
        return np.arange(len(bits)), np.arange(len(bits))
    order = np.lexsort(bits.T[::-1])
    ordered = bits[order]
    new = np.ones(len(bits), dtype=bool)
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    group = np.empty(len(bits), dtype=np.int64)
    group[order] = np.cumsum(new) - 1
    first = order[new]
    by_position = np.argsort(first, kind="stable")
    rank = np.empty_like(by_position)
    rank[by_position] = np.arange(by_position.size)
    return first[by_position], rank[group]


def merge_duplicate_vertices(vertices, faces):
    """Merge vertices with bit-identical positions, keeping first-occurrence order.

    OBJ files split vertices along UV and normal seams, and STL files store
    every triangle's corners apart; left split, the seams would cut the
    vertex graph (and so every Laplacian) into separate pieces.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    vertices : (k, 3) float array
        The distinct positions, in order of first occurrence.
    faces : (m, 3) int array
        Faces re-indexed into the merged vertices.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]])
    >>> F = np.array([[0, 1, 2], [3, 2, 0]])
    >>> merge_duplicate_vertices(V, F)[1].tolist()
    [[0, 1, 2], [1, 2, 0]]
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    keep, remap = _first_occurrences(vertices)
    return vertices[keep], remap[np.asarray(faces, dtype=np.int64)]


def _no_area_message(V, F):
    """Why the faces of ``(V, F)`` cover no area at all, or None if some face has area."""
    for part in (F[:DEGENERACY_PROBE], F):  # a nondegenerate face is almost always among the first
        T = V[part]
        if np.any(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])):
            return None
    if len(F) == 1:
        return "the only face is degenerate (zero area: its vertices are collinear or repeated)"
    return f"all {len(F)} faces are degenerate (zero area: their vertices are collinear or repeated)"


def validate(vertices, faces):
    """Check that ``(V, F)`` is a usable triangle mesh; raise :class:`MeshError` if not.

    A usable mesh has finite coordinates, faces that index its vertices, and
    some extent: not every vertex at one point. (Degenerate triangles are
    allowed: filters use them to write polygons as ``(i, i+1, i+1)``.)

    Parameters
    ----------
    vertices : (n, 3) array
    faces : (m, 3) integer array

    Returns
    -------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array

    Examples
    --------
    >>> validate(np.zeros((3, 3)), [[0, 1, 2]])
    Traceback (most recent call last):
    spectralc.errors.MeshError: all 3 vertices coincide (the mesh has no extent)
    """
    V = np.asarray(vertices)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(f"vertices must be an (n, 3) array, got shape {V.shape}")
    if F.size == 0:
        raise MeshError(f"mesh has no faces ({len(V)} vertices)")
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"faces must be an (m, 3) array of triangles, got shape {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.equal(np.mod(F, 1), 0)):
            raise MeshError("face indices must be integers")
    F = np.asarray(F, dtype=np.int64)
    V = np.asarray(V, dtype=np.float64)
    if not np.all(np.isfinite(V)):
        bad = ~np.isfinite(V).all(axis=1)
        raise MeshError(f"{int(np.count_nonzero(bad))} vertices have NaN or infinite coordinates "
                        f"(the first is vertex {int(np.argmax(bad))}, 0-based)")
    if F.min() < 0 or F.max() >= len(V):
        raise MeshError(f"faces index vertices outside 0..{len(V) - 1} (found {F.min()}..{F.max()})")
    if np.ptp(V, axis=0).max() == 0:
        raise MeshError(f"all {len(V)} vertices coincide (the mesh has no extent)")
    return V, F


def _source_bytes(source):
    """``(bytes, name for messages, format from the name)`` of a path, bytes or binary stream."""
    if isinstance(source, (str, os.PathLike)):
        try:
            with open(source, "rb") as fh:
                return fh.read(), os.fspath(source), format_from_name(source)
        except OSError as exc:
            raise MeshError(f"{os.fspath(source)}: cannot read: {exc.strerror or exc}") from None
    if isinstance(source, (bytes, bytearray, memoryview)):
        return bytes(source), None, None
    return source.read(), getattr(source, "name", None), None


def _parse(data, file_type, subject):
    """Run the format's reader; every failure becomes a :class:`MeshError` naming ``subject``."""
    try:
        return formats.MODULES[file_type].read(data)
    except MeshError as exc:
        message = str(exc)
    except (ValueError, IndexError, TypeError, OverflowError) as exc:  # malformed beyond what the parser checks
        message = f"not a readable {file_type.upper()} file ({exc})"
    sniffed = formats.sniff(data)
    if sniffed not in (None, file_type):
        message += f" (its content looks like {formats.ARTICLES[sniffed]} {sniffed.upper()} file)"
    raise MeshError(f"{subject}: {message}") from None


def _drop_unreferenced(mesh):
    used = np.zeros(len(mesh.vertices), dtype=bool)
    used[mesh.faces.reshape(-1)] = True
    for line in mesh.lines:
        used[line] = True
    if used.all():
        return 0
    keep = np.flatnonzero(used)
    remap = np.full(len(used), -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    mesh.take_vertices(keep, remap)
    return len(used) - len(keep)


def read(source, file_type: str | None = None, merge: bool = True, keep_unreferenced: bool = False) -> Mesh:
    """Read a triangle mesh from a file, its bytes or a binary stream.

    Parameters
    ----------
    source : str, os.PathLike, bytes or binary file object
    file_type : {"obj", "ply", "off", "stl"}, optional
        Format; by default from the extension, else from the first bytes.
    merge : bool
        Merge vertices that share a position (see :func:`merge_duplicate_vertices`);
        the count is ``Mesh.merged``.
    keep_unreferenced : bool
        Keep vertices that no face uses. By default they are dropped, as
        Draco and MeshLab do, and counted in ``Mesh.unreferenced``.

    Returns
    -------
    Mesh
        Positions and triangles, and the attributes the file carried
        (``Mesh.dropped`` names them).

    Raises
    ------
    PointCloudError
        The file has vertices but no faces.
    LinesOnlyError
        The file has line elements but no faces.
    MeshError
        Anything else unreadable or unusable; the message names the file
        (and the line, for text formats).

    Examples
    --------
    >>> m = read("sample_meshes/spot.obj")
    >>> m.vertices.shape, m.faces.shape, m.dropped
    ((2930, 3), (5856, 3), ['uv'])
    """
    data, name, named_type = _source_bytes(source)
    subject = name or "input"
    file_type = (file_type or named_type or formats.sniff(data) or "").lower()
    if not data.strip():
        raise MeshError(f"{subject}: file is empty")
    if not file_type:
        raise MeshError(f"{subject}: cannot tell the mesh format; name it (obj, ply, off, stl)")
    if file_type not in FORMATS:
        raise MeshError(f"{subject}: unsupported mesh format {file_type!r} (use one of {', '.join(FORMATS)})")
    mesh = _parse(data, file_type, subject)
    n = len(mesh.vertices)
    article = formats.ARTICLES[file_type]
    if len(mesh.faces) == 0:
        if mesh.lines:
            raise LinesOnlyError(f"{subject}: has only line elements ({len(mesh.lines)} polylines, "
                                 f"{n} vertices), no faces", mesh.vertices, mesh.lines)
        if n:
            raise PointCloudError(f"{subject}: is a point cloud ({n} vertices, no faces)", mesh.vertices)
        raise MeshError(f"{subject}: has no vertices and no faces (is it {article} {file_type.upper()} file?)")
    try:
        mesh.vertices, mesh.faces = validate(mesh.vertices, mesh.faces)
    except MeshError as exc:
        raise MeshError(f"{subject}: {exc}") from None
    reason = _no_area_message(mesh.vertices, mesh.faces)
    if reason:
        raise MeshError(f"{subject}: {reason}")
    if not keep_unreferenced:
        mesh.unreferenced = _drop_unreferenced(mesh)
    if merge:
        keep, remap = _first_occurrences(mesh.vertices)
        mesh.merged = len(mesh.vertices) - len(keep)
        if mesh.merged:
            mesh.take_vertices(keep, remap)
    return mesh


def parse_precision(precision):
    """Check an output precision: None (lossless), ``"auto"``, ``"float32"``, ``"float64"`` or 1..17 digits.

    Examples
    --------
    >>> parse_precision("7"), parse_precision("auto"), parse_precision(None)
    (7, 'auto', None)
    """
    if precision is None or precision in PRECISIONS:
        return precision
    try:
        digits = int(precision)
    except (TypeError, ValueError):
        digits = 0
    if not 1 <= digits <= FULL_DIGITS:
        raise ParameterError(f"precision must be auto, float32, float64 or a digit count 1..{FULL_DIGITS}, "
                             f"got {precision!r}")
    return digits


def _digits_for(tolerance, magnitude):
    """Fewest significant digits whose rounding error (half a last digit) is at most ``tolerance``."""
    if magnitude == 0 or not np.isfinite(tolerance) or tolerance <= 0:
        return FULL_DIGITS
    exponent = np.floor(np.log10(magnitude))
    return int(np.clip(np.ceil(exponent + 1 - np.log10(2 * tolerance)), 1, FULL_DIGITS))


def _writer_options(file_type, precision, step, vertices):
    """The writer's keyword arguments for a checked ``precision`` (see :func:`to_bytes`)."""
    if file_type == "stl":
        return {}
    magnitude = float(np.max(np.abs(vertices))) if len(vertices) else 0.0
    if precision is None or precision == "float64":
        tolerance = 0.0
    elif precision == "auto":
        if step is None:
            raise ParameterError("precision 'auto' needs the quantization step")
        tolerance = ROUNDING_FRACTION_OF_STEP * step
    elif precision == "float32":
        tolerance = magnitude * 2.0 ** -24
    else:
        tolerance = 0.5 * 10.0 ** (np.floor(np.log10(magnitude or 1.0)) - precision + 1)
    if file_type == "ply":
        single = tolerance > 0 and magnitude * 2.0 ** -24 <= tolerance
        return {"dtype": "f4" if single else "f8"}
    return {"digits": precision if isinstance(precision, int) else _digits_for(tolerance, magnitude)}


def writable_attributes(file_type: str) -> tuple:
    """The :class:`Mesh` attribute fields the writer of ``file_type`` writes (``uv``, ``normals``, ...).

    Examples
    --------
    >>> "uv" in writable_attributes("obj"), writable_attributes("stl")
    (True, ())
    """
    return tuple(getattr(formats.MODULES[file_type.lower()], "ATTRIBUTES", ()))


def to_bytes(vertices, faces, file_type: str, precision=None, step: float | None = None, attributes=None) -> bytes:
    """Serialise ``(V, F)`` in the given format (OBJ/OFF ascii, PLY/STL binary), deterministically.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    file_type : {"obj", "ply", "off", "stl"}
    precision : None, "auto", "float32", "float64" or int
        None and ``"float64"`` are lossless (17 significant digits, PLY
        doubles). ``"auto"`` writes just enough for positions that are only
        known to ``step`` anyway (decoded ones): rounding adds at most
        :data:`ROUNDING_FRACTION_OF_STEP` of ``step`` to any coordinate; PLY
        gets floats when they are that precise. An int is a count of
        significant digits for OBJ/OFF, and PLY floats when those are at
        least as precise; ``"float32"`` is float precision. STL is always float32.
    step : float, optional
        Absolute quantization step, for ``precision="auto"``.
    attributes : dict, optional
        :class:`Mesh` fields (``uv``, ``uv_indices``, ``normals``, ...); the
        ones the format can hold (:func:`writable_attributes`) are written,
        the others are not (the caller says so).

    Returns
    -------
    bytes

    Examples
    --------
    >>> V, F = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1 / 3, 0]]), np.array([[0, 1, 2]])
    >>> to_bytes(V, F, "obj", precision="auto", step=1e-3).splitlines()[3]
    b'v 0 0.333333 0'
    """
    file_type = file_type.lower()
    if file_type not in FORMATS:
        raise MeshError(f"unsupported output format {file_type!r} (use one of {', '.join(FORMATS)})")
    V, F = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    precision = parse_precision(precision)
    options = _writer_options(file_type, precision, step, V)
    fields = {k: v for k, v in (attributes or {}).items()
              if k in writable_attributes(file_type) and v is not None}
    if "uv" in fields:
        options["uv_digits"] = (UV_DIGITS_AUTO if precision == "auto" else options.get("digits", FULL_DIGITS))
    return formats.MODULES[file_type].write(V, F, **options, **fields)


def write(path, vertices, faces, file_type: str | None = None, precision=None, step=None) -> None:
    """Write ``(V, F)`` to ``path``; the format comes from the extension unless given (see :func:`to_bytes`)."""
    file_type = file_type or format_from_name(path)
    if file_type is None:
        raise MeshError(f"cannot tell the output format of {path}; use .obj, .ply, .off or .stl")
    data = to_bytes(vertices, faces, file_type, precision, step)
    with open(path, "wb") as fh:
        fh.write(data)
