"""Curve files in and out: OBJ polylines (``v`` + ``l``) and plain ``x y [z]`` text.

OBJ
    Vertices (``v x y z``) and line elements (``l i j k …``, 1-based,
    negative indices count back from the last vertex, ``i/t`` forms allowed).
    A line element whose last index repeats its first (``l 1 2 … n 1``) is a
    *closed* contour of ``n`` points; any other is *open*. A file holds any
    number of polylines and is written back the same way: each polyline's
    points, then its ``l`` element. An OBJ with faces is a mesh, not a curve
    file.
Text (``.xy``, ``.xyz``, ``.txt``)
    One point per line, ``x y`` or ``x y z`` (missing ``z`` is 0); ``#``
    starts a comment; a blank line separates polylines. The text form does
    not say whether a contour is closed: the reader is told (closed unless
    ``closed=False``, the CLI's ``--open``). A 2D file (every ``z`` exactly
    0) is written back with two columns.

Points are never merged or reordered: order *is* the contour.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass

import numpy as np

from .errors import MeshError

CURVE_FORMATS = ("obj", "xy")
TEXT_EXTENSIONS = (".xy", ".xyz", ".txt")
# What tells a polyline OBJ from a mesh OBJ without parsing it.
_FACE_LINE = re.compile(rb"^[ \t]*f[ \t]", re.M)
_LINE_LINE = re.compile(rb"^[ \t]*l[ \t]", re.M)


@dataclass
class Curve:
    """One polyline: points in order, and whether the last joins the first.

    Attributes
    ----------
    points : (n, 3) float64 array
    closed : bool
    """

    points: np.ndarray
    closed: bool

    def __len__(self):
        return len(self.points)


def format_from_name(name) -> str | None:
    """``"obj"`` or ``"xy"`` from a file name's extension, or None.

    Examples
    --------
    >>> format_from_name("outline.xy"), format_from_name("a.OBJ"), format_from_name("a.ply")
    ('xy', 'obj', None)
    """
    ext = os.path.splitext(str(name))[1].lower()
    if ext == ".obj":
        return "obj"
    return "xy" if ext in TEXT_EXTENSIONS else None


def is_curve_file(path) -> bool:
    """True for a text curve file, or an OBJ with line elements and no faces.

    Only the file's name and bytes are looked at (no parsing); ``-`` (stdin)
    is never a curve file, because telling would consume it.
    """
    fmt = format_from_name(path)
    if fmt is None or str(path) == "-" or not os.path.isfile(path):
        return False
    if fmt == "xy":
        return True
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError:
        return False
    # Faces come first: a mesh OBJ usually shows one long before its end.
    return _FACE_LINE.search(data) is None and _LINE_LINE.search(data) is not None


def read_curves(path, closed=True) -> list:
    """Read the polylines of a curve file.

    Parameters
    ----------
    path : str or os.PathLike
        ``.obj``, or ``.xy``/``.xyz``/``.txt`` text.
    closed : bool
        For text files only: whether each polyline is a closed contour.
        OBJ files say it themselves.

    Returns
    -------
    list of Curve

    Raises
    ------
    MeshError
        Unreadable file, no polyline, a bad number or index (with its line).

    Examples
    --------
    >>> curves = read_curves("sample_meshes/contours/heart.obj")   # doctest: +SKIP
    >>> len(curves[0]), curves[0].closed                       # doctest: +SKIP
    (401, True)
    """
    fmt = format_from_name(path)
    if fmt is None:
        raise MeshError(f"{path}: not a curve file (use .obj, .xy, .xyz or .txt)")
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        curves = parse_obj(data) if fmt == "obj" else parse_text(data, closed)
    except MeshError as exc:
        raise MeshError(f"{path}: {exc}") from None
    return curves


def parse_obj(data: bytes) -> list:
    """Polylines of OBJ bytes (see the module docstring); :class:`MeshError` names the line."""
    lines = data.split(b"\n")
    vertex_rows, elements = [], []
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if line.startswith(b"v ") or line.startswith(b"v\t"):
            vertex_rows.append(number)
        elif line.startswith(b"l ") or line.startswith(b"l\t"):
            elements.append((number, len(vertex_rows), line[1:].split()))
        elif line.startswith(b"f ") or line.startswith(b"f\t"):
            raise MeshError(f"line {number}: faces in a curve file (this is a mesh; read it as one)")
    if not elements:
        raise MeshError("no polyline ('l' element) found")
    V = _vertex_block(lines, vertex_rows)
    curves = []
    for number, seen, tokens in elements:
        idx = _indices(tokens, seen, number)
        closed = len(idx) >= 4 and idx[0] == idx[-1]
        if closed:
            idx = idx[:-1]
        if len(idx) < 2:
            raise MeshError(f"line {number}: a polyline needs at least 2 points")
        curves.append(Curve(V[idx], bool(closed)))
    return curves


def _vertex_block(lines, rows):
    """(n, 3) positions of the ``v`` lines; fast when every line has three numbers."""
    body = b" ".join(lines[r - 1].strip()[1:] for r in rows)
    try:
        flat = np.array(body.split(), dtype=np.float64)
    except ValueError:
        flat = None
    if flat is not None and flat.size == 3 * len(rows):
        V = flat.reshape(-1, 3)
    else:
        V = np.empty((len(rows), 3))
        for k, r in enumerate(rows):
            V[k] = _point(lines[r - 1].strip().split()[1:], r, allow_extra=True)
    bad = ~np.all(np.isfinite(V), axis=1)
    if bad.any():
        raise MeshError(f"line {rows[int(np.argmax(bad))]}: coordinates are not finite")
    return V


def _point(tokens, number, allow_extra=False):
    if len(tokens) < 2 or (len(tokens) > 3 and not allow_extra):
        raise MeshError(f"line {number}: expected 'x y' or 'x y z', got {b' '.join(tokens).decode(errors='replace')!r}")
    try:
        values = [float(t) for t in tokens[:3]]
    except ValueError:
        raise MeshError(f"line {number}: not a number in {b' '.join(tokens).decode(errors='replace')!r}") from None
    return values + [0.0] * (3 - len(values))


def _indices(tokens, n_vertices, number):
    try:
        idx = np.array([int(t.split(b"/")[0]) for t in tokens], dtype=np.int64)
    except ValueError:
        raise MeshError(f"line {number}: bad vertex index in 'l' element") from None
    idx = np.where(idx < 0, idx + n_vertices, idx - 1)
    if idx.size and (idx.min() < 0 or idx.max() >= n_vertices):
        raise MeshError(f"line {number}: vertex index out of range (1..{n_vertices} defined so far)")
    return idx


def parse_text(data: bytes, closed=True) -> list:
    """Polylines of ``x y [z]`` text (blank lines separate them); :class:`MeshError` names the line."""
    curves, current = [], []

    def flush():
        if current:
            if len(current) < (3 if closed else 2):
                raise MeshError(f"line {current[0][0]}: a{' closed' if closed else 'n open'} polyline needs at "
                                f"least {3 if closed else 2} points, this one has {len(current)}")
            curves.append(_text_block(current, closed))
            current.clear()

    for number, raw in enumerate(data.split(b"\n"), start=1):
        line = raw.split(b"#", 1)[0].strip()
        if not line:
            if not raw.strip():
                flush()
            continue
        current.append((number, line))
    flush()
    if not curves:
        raise MeshError("no points found")
    return curves


def _text_block(rows, closed):
    widths = {len(line.split()) for _, line in rows}
    if len(widths) == 1 and widths <= {2, 3}:
        try:
            flat = np.array(b" ".join(line for _, line in rows).split(), dtype=np.float64)
        except ValueError:
            flat = None
        if flat is not None and np.all(np.isfinite(flat)):
            width = widths.pop()
            return Curve(np.pad(flat.reshape(-1, width), ((0, 0), (0, 3 - width))), closed)
    # Slow path: find and name the bad line.
    P = np.array([_point(line.split(), number) for number, line in rows])
    bad = ~np.all(np.isfinite(P), axis=1)
    if bad.any():
        raise MeshError(f"line {rows[int(np.argmax(bad))][0]}: coordinates are not finite")
    return Curve(P, closed)


def to_bytes(curves, file_type: str) -> bytes:
    """Serialise polylines as OBJ (``v`` + ``l``, closed ones repeating their first index) or text.

    Examples
    --------
    >>> sq = Curve(np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0]]), closed=True)
    >>> print(to_bytes([sq], "obj").decode().splitlines()[-1])
    l 1 2 3 1
    """
    if file_type not in CURVE_FORMATS:
        raise MeshError(f"curves are written as OBJ or text (.obj, .xy, .xyz, .txt), not {file_type!r}")
    out = io.StringIO()
    if file_type == "obj":
        out.write("# written by spectralc: polylines\n")
        start = 1
        for c in curves:
            _write_rows(out, c.points, "v ")
            idx = list(range(start, start + len(c))) + ([start] if c.closed else [])
            out.write("l " + " ".join(map(str, idx)) + "\n")
            start += len(c)
    else:
        flat = all(np.all(c.points[:, 2] == 0) for c in curves)
        for k, c in enumerate(curves):
            if k:
                out.write("\n")
            _write_rows(out, c.points[:, :2] if flat else c.points, "")
    return out.getvalue().encode("ascii")


def _write_rows(out, P, prefix):
    # repr is the shortest text that reads back to the same double.
    out.write("".join(prefix + " ".join(map(repr, row)) + "\n" for row in P.tolist()))


def write_curves(path, curves, file_type: str | None = None) -> None:
    """Write polylines to ``path`` (format from the extension unless given)."""
    file_type = file_type or format_from_name(path)
    if file_type is None:
        raise MeshError(f"{path}: cannot tell the curve format; use .obj, .xy, .xyz or .txt")
    data = to_bytes(curves, file_type)
    with open(path, "wb") as fh:
        fh.write(data)
