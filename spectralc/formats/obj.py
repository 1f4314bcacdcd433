"""Wavefront OBJ: ``v``, ``vt``, ``vn``, ``f`` (any ``v/vt/vn`` form, polygons, negative indices), ``l``,
``mtllib`` and ``usemtl``.

The file is grouped by keyword in one pass over its lines; each group is
then parsed with numpy at once. ``o``, ``g``, ``s`` and unknown keywords are
skipped. ``mtllib`` lines are kept as written, and ``usemtl`` gives every
triangle its material. The writer writes UVs (``vt``), normals (``vn``) and
materials back when it is given them (:data:`ATTRIBUTES`).
"""

from __future__ import annotations

import io
import warnings
import numpy as np

from ..errors import MeshError
from .base import FULL_DIGITS, Mesh, fan_corners, parse_numbers, text_format

#: The keywords whose lines are parsed; every other line is skipped.
PARSED = (b"v", b"vt", b"vn", b"f", b"l", b"usemtl", b"mtllib")
#: The :class:`~spectralc.formats.base.Mesh` fields :func:`write` can write.
ATTRIBUTES = ("uv", "uv_indices", "normals", "normal_indices", "mtllib", "material_names", "face_materials",
              "colors")
#: Significant digits of colours in ``v x y z r g b``: float32's precision, far below any colour step.
COLOR_DIGITS = 9


def looks_binary(data: bytes) -> bool:
    """True if ``data`` cannot be a text file: it has NUL bytes or mostly non-text bytes at the start."""
    head = data[:4096]
    if b"\0" in head:
        return True
    text = sum(32 <= b < 127 or b in (9, 10, 13) for b in head)
    return len(head) > 0 and text < 0.9 * len(head)


_WHITESPACE = np.array([32, 9, 10, 13, 11, 12], dtype=np.uint8)


def _keyword_lines(data: bytes):
    """The file's lines (comments cut, leading blanks stripped) and the first three bytes of each.

    The bytes come from one numpy pass over the file; only the rare lines
    with a comment or leading blanks are touched in Python.
    """
    if b"\n" not in data:
        data = data.replace(b"\r", b"\n")  # classic Mac line ends
    lines = data.split(b"\n")
    raw = np.frombuffer(data + b"   ", dtype=np.uint8)
    starts = np.zeros(len(lines), dtype=np.int64)
    starts[1:] = np.flatnonzero(raw[:len(data)] == 10) + 1
    heads = raw[starts[:, None] + np.arange(3)]
    irregular = np.isin(heads[:, 0], _WHITESPACE)
    irregular[np.searchsorted(starts, np.flatnonzero(raw[:len(data)] == ord("#")), side="right") - 1] = True
    for i in np.flatnonzero(irregular).tolist():
        lines[i] = lines[i].split(b"#", 1)[0].strip()
        heads[i] = np.frombuffer(lines[i][:3].ljust(3), dtype=np.uint8)
    heads[:, 1:][np.isin(heads[:, 1:], _WHITESPACE)] = 32
    return lines, heads


def _group_lines(data: bytes):
    """``{keyword: (line numbers, the lines' values as text, values per line)}`` for :data:`PARSED`."""
    lines, heads = _keyword_lines(data)
    groups = {}
    for keyword in PARSED:
        if len(keyword) <= 2:
            pattern = np.frombuffer(keyword.ljust(3)[:3], dtype=np.uint8)
            width = len(keyword) + 1
            index = np.flatnonzero(np.all(heads[:, :width] == pattern[:width], axis=1))
        else:  # a long keyword: filter the candidates in Python
            index = np.flatnonzero(np.all(heads == np.frombuffer(keyword[:3], dtype=np.uint8), axis=1))
            index = np.array([i for i in index.tolist() if lines[i].split(None, 1)[0] == keyword], dtype=np.int64)
        cut = len(keyword) + 1  # the keyword and the blank after it
        text = b"\n".join([lines[i][cut:] for i in index.tolist()])
        groups[keyword] = (index + 1, text, _values_per_line(text, len(index)))
    return groups


def _values_per_line(text: bytes, n_lines: int) -> np.ndarray:
    """Whitespace-separated values on each ``\\n``-separated line of ``text``, counted in numpy."""
    raw = np.frombuffer(text, dtype=np.uint8)
    blank = (raw == 32) | ((raw >= 9) & (raw <= 13))  # what bytes.split() splits on
    starts = ~blank
    starts[1:] &= blank[:-1]
    line = np.searchsorted(np.flatnonzero(raw == 10), np.flatnonzero(starts))
    return np.bincount(line, minlength=n_lines)[:n_lines]


def _numbers(text, counts, numbers, dtype):
    """All the values of a group, parsed by numpy at C speed; token by token only to name a bad one."""
    expected = int(counts.sum())
    if expected == 0:
        return np.empty(0, dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns, and stops early, at a value it cannot parse
        try:
            values = np.fromstring(text, dtype=dtype, sep=" ")
        except (ValueError, DeprecationWarning):
            values = None
    if values is not None and len(values) == expected:
        return values
    line_of = np.repeat(numbers, counts)
    return parse_numbers(text.split(), dtype, lambda i: f"line {line_of[i]}")


def _rows(keyword, numbers, text, counts, min_columns):
    """Parse the float rows of ``keyword`` lines: ``(values (n, k), columns per line)``."""
    if len(counts) and counts.min() < min_columns:
        i = int(np.argmax(counts < min_columns))
        raise MeshError(f"line {numbers[i]}: '{keyword}' needs at least {min_columns} numbers")
    values = _numbers(text, counts, numbers, np.float64)
    if len(counts) and np.all(counts == counts[0]):
        return values.reshape(len(counts), int(counts[0])), counts
    starts = np.cumsum(counts) - counts
    return values[starts[:, None] + np.arange(min_columns)], counts


def _corner_indices(keyword, numbers, text, counts, defined, warnings=None):
    """Split ``f``/``l`` corners: 0-based (vertex, uv, normal) indices, -1 where absent.

    ``defined[kind]`` holds the line numbers of the ``v``/``vt``/``vn`` lines,
    which is what negative (relative) indices count back from. A texture or
    normal index past the end loses that attribute (a line is appended to
    ``warnings``), a vertex index past the end is an error.
    """
    line_of = np.repeat(numbers, counts)
    n_corners = len(line_of)
    if b"/" in text:
        tokens = np.array(text.split(), dtype=bytes)
        vertex, _, rest = np.strings.partition(tokens, b"/")
        uv, _, normal = np.strings.partition(rest, b"/")
    else:  # plain "f 1 2 3": no texture or normal indices to split off
        vertex, uv, normal = _numbers(text, counts, numbers, np.int64), None, None
    result = []
    for column, kind in zip((vertex, uv, normal), (b"v", b"vt", b"vn")):
        if column is None or (column.dtype.kind == "S" and not np.any(column != b"")):
            result.append(np.full(n_corners, -1, np.int64))
            continue
        if column.dtype.kind == "S":
            column = np.where(column == b"", b"0", column)
            raw = parse_numbers(column, np.int64, lambda i: f"line {line_of[i]}")
        else:
            raw = column
        before = np.searchsorted(defined[kind], line_of)  # entries defined above each corner
        idx = np.where(raw < 0, raw + before, raw - 1)
        idx[raw == 0] = -1
        bad = (idx >= len(defined[kind])) | ((raw != 0) & (idx < 0))
        if np.any(bad) and kind != b"v":
            idx[bad] = -1  # a broken UV or normal index loses that attribute, not the surface
            if warnings is not None:
                i = int(np.argmax(bad))
                what = "texture coordinate" if kind == b"vt" else "normal"
                warnings.append(f"line {int(line_of[i])}: {keyword.decode()} refers to {what} {raw[i]}, but "
                                f"{len(defined[kind])} are defined; {int(np.count_nonzero(bad))} corner(s) "
                                f"lose their {what}s")
        elif np.any(bad):
            i = int(np.argmax(bad))
            line = int(line_of[i])
            written = text.split(b"\n")[int(np.searchsorted(numbers, line))].decode("latin-1").strip()
            defined_here = int(before[i]) if raw[i] < 0 else len(defined[kind])
            raise MeshError(f"line {line}: {keyword.decode()} refers to vertex {raw[i]}, but "
                            f"{defined_here} {'are' if defined_here != 1 else 'is'} defined "
                            f"({keyword.decode()} {written})")
        result.append(idx)
    if np.any(result[0] < 0):
        i = int(np.argmax(result[0] < 0))
        raise MeshError(f"line {line_of[i]}: {keyword.decode()} corner without a vertex index")
    return counts, result


def read(data: bytes) -> Mesh:
    """Parse OBJ bytes into a :class:`~spectralc.formats.base.Mesh` (nothing merged or dropped).

    Examples
    --------
    >>> m = read(b"v 0 0 0\\nv 1 0 0\\nv 1 1 0\\nv 0 1 0\\nvt 0 0\\nf 1/1 2/1 3/1 -1/1\\n")
    >>> m.faces.tolist(), m.uv_indices.tolist()
    ([[0, 1, 2], [0, 2, 3]], [[0, 0, 0], [0, 0, 0]])
    """
    if looks_binary(data):
        raise MeshError("is binary data, not a text OBJ file")
    groups = _group_lines(data)
    defined = {k: groups[k][0] for k in (b"v", b"vt", b"vn")}
    rows, columns = _rows("v", *groups[b"v"], 3)
    vertices = rows[:, :3]
    bad = ~np.isfinite(vertices).all(axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise MeshError(f"line {groups[b'v'][0][i]}: vertex {i + 1} has a NaN or infinite coordinate")
    colors = None
    if len(columns) and np.all(columns == columns[0]) and columns[0] in (6, 7):
        colors = rows[:, 3:]  # the common "v x y z r g b [a]" extension
    uv = _finite("vt", groups[b"vt"][0], _rows("vt", *groups[b"vt"], 1)[0][:, :2]) if len(groups[b"vt"][0]) else None
    normals = _finite("vn", groups[b"vn"][0], _rows("vn", *groups[b"vn"], 3)[0][:, :3]) if len(groups[b"vn"][0]) else None

    numbers = groups[b"f"][0]
    repaired = []
    counts, (v, t, n) = _corner_indices(b"f", *groups[b"f"], defined, repaired)
    if len(counts) and counts.min() < 3:
        i = int(np.argmax(counts < 3))
        raise MeshError(f"line {numbers[i]}: a face needs at least 3 vertices, this one has {counts[i]}")
    corners = fan_corners(counts)
    faces = v[corners]
    uv_indices = t[corners] if uv is not None else None
    normal_indices = n[corners] if normals is not None else None

    names, face_materials = _materials(groups[b"usemtl"], numbers, counts)
    mtllib = [line.decode("utf-8", "replace").strip() for line in groups[b"mtllib"][1].split(b"\n")
              if line.strip()] if len(groups[b"mtllib"][0]) else []
    lines = []
    if len(groups[b"l"][0]):
        counts, (lv, _, _) = _corner_indices(b"l", *groups[b"l"], defined)
        lines = np.split(lv, np.cumsum(counts)[:-1])
    return Mesh(vertices, faces, normals=normals, normal_indices=normal_indices, uv=uv,
                uv_indices=uv_indices, colors=colors, lines=lines, mtllib=mtllib, material_names=names,
                face_materials=face_materials, warnings=repaired)


def _finite(keyword, numbers, values):
    """``values`` if every row is finite, else a MeshError naming the first bad line."""
    bad = ~np.isfinite(values).all(axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise MeshError(f"line {numbers[i]}: {keyword} {i + 1} has a NaN or infinite coordinate")
    return values


def _materials(usemtl, face_lines, counts):
    """Material names in order of first use and each triangle's index into them (None without ``usemtl``)."""
    numbers, text, _ = usemtl
    if not len(numbers):
        return [], None
    written = [line.decode("utf-8", "replace").strip() for line in text.split(b"\n")]
    names = list(dict.fromkeys(written))
    index = np.array([names.index(name) for name in written] + [-1], dtype=np.int64)
    polygon = index[np.searchsorted(numbers, face_lines) - 1]  # the last usemtl above; -1 before the first
    return names, np.repeat(polygon, np.asarray(counts) - 2)


def write(vertices, faces, digits: int = FULL_DIGITS, uv=None, uv_indices=None, normals=None, normal_indices=None,
          mtllib=(), material_names=(), face_materials=None, uv_digits: int = FULL_DIGITS, colors=None) -> bytes:
    """OBJ text with ``digits`` significant digits per coordinate (1-based ``f`` lines).

    With UVs (``uv`` and per-corner ``uv_indices``) and normals the faces are
    written ``f v/vt/vn`` (``v/vt``, ``v//vn``; a face with a -1 index gets
    neither of that attribute); with materials, ``mtllib`` lines come first
    and the faces are grouped by material (stable), each group after its
    ``usemtl`` line. ``uv_digits`` are the significant digits of ``vt`` values.
    Per-vertex ``colors`` ((n, 3) or (n, 4); integer types as fractions of
    their range) are written as the common ``v x y z r g b`` extension, in 0..1.

    Examples
    --------
    >>> write(np.array([[0.5, 1 / 3, 2.0]]), np.array([[0, 0, 0]]), digits=4)
    b'# written by spectralc\\nv 0.5 0.3333 2\\nf 1 1 1\\n'
    >>> write(np.array([[0.5, 1 / 3, 2.0]]), np.array([[0, 0, 0]]), digits=4,
    ...       colors=np.array([[255, 0, 51]], np.uint8)).splitlines()[1]
    b'v 0.5 0.3333 2 1 0 0.2'
    >>> print(write(np.eye(3), [[0, 1, 2]], uv=[[0, 0], [1, 0], [0, 1]], uv_indices=[[0, 1, 2]],
    ...             mtllib=["m.mtl"], material_names=["skin"], face_materials=[0]).decode(), end="")
    # written by spectralc
    mtllib m.mtl
    v 1 0 0
    v 0 1 0
    v 0 0 1
    vt 0 0
    vt 1 0
    vt 0 1
    usemtl skin
    f 1/1 2/2 3/3
    """
    out = io.StringIO()
    out.write("# written by spectralc\n")
    for library in mtllib:
        out.write(f"mtllib {library}\n")
    if colors is not None:
        colors = np.asarray(colors)
        scale = float(np.iinfo(colors.dtype).max) if colors.dtype.kind == "u" else 1.0
        fmt = text_format(digits, 3, "v ") + " " + " ".join([f"%.{COLOR_DIGITS}g"] * colors.shape[1])
        np.savetxt(out, np.hstack([np.asarray(vertices, np.float64), colors / scale]), fmt=fmt)
    else:
        np.savetxt(out, vertices, fmt=text_format(digits, 3, "v "))
    F = np.asarray(faces, dtype=np.int64) + 1
    columns = [F]
    if uv is not None and uv_indices is not None:
        np.savetxt(out, np.asarray(uv, dtype=np.float64), fmt=text_format(uv_digits, 2, "vt "))
        columns.append(np.asarray(uv_indices, dtype=np.int64) + 1)
    else:
        columns.append(None)
    if normals is not None and normal_indices is not None:
        np.savetxt(out, np.asarray(normals, dtype=np.float64), fmt=text_format(6, 3, "vn "))
        columns.append(np.asarray(normal_indices, dtype=np.int64) + 1)
    else:
        columns.append(None)
    if face_materials is None or not len(material_names):
        _write_faces(out, columns, np.arange(len(F)))
        return out.getvalue().encode("utf-8")
    groups = np.asarray(face_materials, dtype=np.int64)
    order = np.argsort(groups, kind="stable")
    starts = np.flatnonzero(np.diff(groups[order], prepend=-2))
    for begin, end in zip(starts, [*starts[1:], len(order)]):
        group = int(groups[order[begin]])
        if group >= 0:
            out.write(f"usemtl {material_names[group]}\n")
        _write_faces(out, columns, order[begin:end])
    return out.getvalue().encode("utf-8")


def _write_faces(out, columns, rows):
    """The ``f`` lines of ``rows``: ``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn`` per face, as it has them."""
    F, T, N = (None if c is None else c[rows] for c in columns)
    has_t = np.zeros(len(rows), bool) if T is None else np.all(T > 0, axis=1)
    has_n = np.zeros(len(rows), bool) if N is None else np.all(N > 0, axis=1)
    kinds = has_t.astype(int) + 2 * has_n
    # Runs of one kind keep the file's face order and stay one savetxt each.
    bounds = np.flatnonzero(np.diff(kinds, prepend=-1))
    for begin, end in zip(bounds, [*bounds[1:], len(rows)]):
        kind = int(kinds[begin])
        part = slice(begin, end)
        if kind == 0:
            table, fmt = F[part], "f %d %d %d"
        elif kind == 1:
            table, fmt = np.stack([F[part], T[part]], axis=2).reshape(-1, 6), "f %d/%d %d/%d %d/%d"
        elif kind == 2:
            table, fmt = np.stack([F[part], N[part]], axis=2).reshape(-1, 6), "f %d//%d %d//%d %d//%d"
        else:
            table, fmt = np.stack([F[part], T[part], N[part]], axis=2).reshape(-1, 9), "f %d/%d/%d %d/%d/%d %d/%d/%d"
        np.savetxt(out, table, fmt=fmt)
