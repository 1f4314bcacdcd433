"""Stanford PLY: ascii and binary (both endiannesses), any elements and property types.

``vertex`` gives positions and, when present, normals, colours and UVs;
``face`` gives polygons (fan-triangulated, per-corner ``texcoord`` kept);
``tristrips`` gives triangle strips with ``-1`` restarts. Every other
element (``material``, ``edge``, custom ones) and every other property is
read past, and named on the :class:`~spectralc.formats.base.Mesh` so that
the warning can say what was dropped.

Fixed-size records are read with one structured :func:`numpy.frombuffer`;
list properties are read the same way when every record has the first
record's list length (all triangles, say), and walked record by record
otherwise.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..errors import MeshError
from .base import Mesh, fan_corners, parse_numbers, strip_triangles

#: PLY type names and their numpy codes (both spellings of the spec).
TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
ENCODINGS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
#: Vertex properties that spectralc understands, by role; any spelling in a tuple.
NORMAL_NAMES = ("nx", "ny", "nz")
COLOR_NAMES = (("red", "green", "blue", "alpha"), ("r", "g", "b", "a"),
               ("diffuse_red", "diffuse_green", "diffuse_blue", "diffuse_alpha"))
UV_NAMES = (("u", "v"), ("s", "t"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))
INDEX_NAMES = ("vertex_indices", "vertex_index")


@dataclass
class Property:
    name: str
    dtype: str  # numpy code of the value
    count_dtype: str | None = None  # numpy code of a list's length, None for a scalar


@dataclass
class Element:
    name: str
    count: int
    properties: list


def parse_header(data: bytes):
    """Split a PLY file into its header (encoding, elements) and the offset of its body."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshError("not a PLY file (no 'ply' ... 'end_header' header)")
    body = data.find(b"\n", end) + 1 or len(data)
    encoding, elements = None, []
    for number, raw in enumerate(data[:end].splitlines()[1:], 2):
        words = raw.decode("latin-1").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2 and words[1] in ENCODINGS:
            encoding = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append(Element(words[1], int(words[2]), []))
        elif words[0] == "property" and elements and len(words) == 3 and words[1] in TYPES:
            elements[-1].properties.append(Property(words[2], TYPES[words[1]]))
        elif (words[0] == "property" and elements and len(words) == 5 and words[1] == "list"
              and words[2] in TYPES and words[3] in TYPES):
            elements[-1].properties.append(Property(words[4], TYPES[words[3]], TYPES[words[2]]))
        else:
            raise MeshError(f"PLY header line {number} is not understood: {raw.decode('latin-1').strip()!r}")
    if encoding is None:
        raise MeshError("PLY header has no valid 'format' line")
    return encoding, elements, body


def _truncated(element, record):
    return MeshError(f"truncated: the header declares {element.count} '{element.name}' records "
                     f"but the data ends at record {record}")


def _read_binary(data, offset, element, order):
    """Read one element's records; scalars as arrays, lists as ``(counts, flat values)``."""
    buf = memoryview(data)
    n = element.count
    props = element.properties
    if all(p.count_dtype is None for p in props):
        dtype = np.dtype([(p.name, order + p.dtype) for p in props])
        if offset + n * dtype.itemsize > len(data):
            raise _truncated(element, (len(data) - offset) // max(dtype.itemsize, 1))
        rec = np.frombuffer(buf, dtype, count=n, offset=offset)
        return {p.name: rec[p.name] for p in props}, offset + n * dtype.itemsize
    if n == 0:
        return {p.name: ((np.zeros(0, np.int64), np.zeros(0, p.dtype)) if p.count_dtype else
                         np.zeros(0, p.dtype)) for p in props}, offset
    guessed = _uniform_lengths(buf, offset, props, order)
    if guessed is not None:
        dtype = np.dtype([item for p in props for item in _fields(p, guessed, order)])
        if offset + n * dtype.itemsize <= len(data):
            rec = np.frombuffer(buf, dtype, count=n, offset=offset)
            if all(np.all(rec[f"{p.name}#n"] == guessed[p.name]) for p in props if p.count_dtype):
                out = {}
                for p in props:
                    if p.count_dtype:
                        out[p.name] = (np.full(n, guessed[p.name], np.int64), rec[p.name].reshape(-1))
                    else:
                        out[p.name] = rec[p.name]
                return out, offset + n * dtype.itemsize
    return _walk_binary(buf, offset, element, order)


def _fields(p, lengths, order):
    if p.count_dtype is None:
        return [(p.name, order + p.dtype)]
    return [(f"{p.name}#n", order + p.count_dtype), (p.name, order + p.dtype, (lengths[p.name],))]


def _uniform_lengths(buf, offset, props, order):
    """The list lengths of the first record, as the guess for all records (None past the end)."""
    lengths, pos = {}, offset
    for p in props:
        size = np.dtype(p.count_dtype or p.dtype).itemsize
        if pos + size > len(buf):
            return None
        if p.count_dtype:
            k = int(np.frombuffer(buf, order + p.count_dtype, count=1, offset=pos)[0])
            lengths[p.name] = k
            pos += size + k * np.dtype(p.dtype).itemsize
        else:
            pos += size
    return lengths


def _walk_binary(buf, offset, element, order):
    """Records of varying list lengths: find each record's start, then gather every property at once."""
    props, n = element.properties, element.count
    sizes = [np.dtype(p.count_dtype or p.dtype).itemsize for p in props]
    readers = [struct.Struct(order + np.dtype(p.count_dtype).char).unpack_from if p.count_dtype else None
               for p in props]
    item_sizes = [np.dtype(p.dtype).itemsize for p in props]
    if offset + n * sum(sizes) > len(buf):  # before allocating for a count the file cannot hold
        raise _truncated(element, (len(buf) - offset) // sum(sizes))
    starts = np.empty((n, len(props)), np.int64)
    lengths = np.zeros((n, len(props)), np.int64)
    pos, end = offset, len(buf)
    for r in range(n):
        for j in range(len(props)):
            starts[r, j] = pos
            if pos + sizes[j] > end:
                raise _truncated(element, r)
            if readers[j] is None:
                pos += sizes[j]
            else:
                k = readers[j](buf, pos)[0]
                if k < 0:
                    raise MeshError(f"'{element.name}' record {r} has a negative list length")
                lengths[r, j] = k
                pos += sizes[j] + k * item_sizes[j]
    if pos > end:
        raise _truncated(element, n - 1)
    raw = np.frombuffer(buf, np.uint8)
    out = {}
    for j, p in enumerate(props):
        size = item_sizes[j]
        if p.count_dtype is None:
            at = starts[:, j]
            k = np.ones(n, np.int64)
        else:
            k = lengths[:, j]
            first = np.repeat(starts[:, j] + sizes[j], k)
            at = first + (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) * size
        values = raw[at[:, None] + np.arange(size)].reshape(-1).view(order + p.dtype)
        out[p.name] = values if p.count_dtype is None else (k, values)
    return out, pos


def _read_ascii(tokens, pos, element, line_of):
    """The ascii twin of :func:`_read_binary`, over the body's whitespace-separated tokens."""
    props, n = element.properties, element.count
    width = len(props)
    if all(p.count_dtype is None for p in props):
        if pos + n * width > len(tokens):
            raise _truncated(element, (len(tokens) - pos) // max(width, 1))
        values = parse_numbers(tokens[pos:pos + n * width], np.float64, lambda i: line_of(pos + i))
        values = values.reshape(n, width)
        return {p.name: _cast(values[:, j], p) for j, p in enumerate(props)}, pos + n * width
    if pos + n * width > len(tokens):
        raise _truncated(element, (len(tokens) - pos) // width)
    starts = np.empty((n, width), np.int64)
    lengths = np.zeros((n, width), np.int64)
    for r in range(n):
        for j, p in enumerate(props):
            if pos >= len(tokens):
                raise _truncated(element, r)
            starts[r, j] = pos
            if p.count_dtype is None:
                pos += 1
            else:
                try:
                    k = int(tokens[pos])
                except ValueError:
                    raise MeshError(f"{line_of(pos)}: list length {tokens[pos].decode('latin-1')!r} "
                                    "is not an integer") from None
                lengths[r, j] = k
                pos += 1 + k
    if pos > len(tokens):
        raise _truncated(element, n - 1)
    out = {}
    for j, p in enumerate(props):
        if p.count_dtype is None:
            at = starts[:, j]
        else:
            k = lengths[:, j]
            at = np.repeat(starts[:, j] + 1, k) + np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)
        values = parse_numbers([tokens[i] for i in at], np.float64, lambda i: line_of(at[i]))
        values = _cast(values, p)
        out[p.name] = values if p.count_dtype is None else (lengths[:, j], values)
    return out, pos


def _cast(values, prop):
    """Ascii values (parsed as float64) in the property's kind: its float type, or int64."""
    if np.dtype(prop.dtype).kind == "f":
        return values.astype(prop.dtype)
    return values.astype(np.int64)


def _ascii_line_finder(data, body):
    """``line_of(token_index)`` -> ``"line N"``, computed only when an error needs it."""

    def line_of(index):
        seen = 0
        for number, line in enumerate(data[body:].splitlines(), data[:body].count(b"\n") + 1):
            seen += len(line.split())
            if seen > index:
                return f"line {number}"
        return "end of file"

    return line_of


def read_elements(data: bytes):
    """All elements of a PLY file: ``{name: {property: array or (counts, flat values)}}``, in file order."""
    encoding, elements, pos = parse_header(data)
    order = ENCODINGS[encoding]
    result = {}
    if order is None:
        tokens = data[pos:].split()
        line_of = _ascii_line_finder(data, pos)
        pos = 0
        for element in elements:
            result[element.name], pos = _read_ascii(tokens, pos, element, line_of)
    else:
        for element in elements:
            result[element.name], pos = _read_binary(data, pos, element, order)
    return result, {e.name: e.count for e in elements}


def read(data: bytes) -> Mesh:
    r"""Parse PLY bytes into a :class:`~spectralc.formats.base.Mesh` (nothing merged or dropped).

    Examples
    --------
    >>> m = read(b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
    ...          b"property float z\nelement tristrips 1\nproperty list int int vertex_indices\n"
    ...          b"end_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n4 0 1 2 3\n")
    >>> m.faces.tolist()
    [[0, 1, 2], [2, 1, 3]]
    """
    elements, counts = read_elements(data)
    vertex = elements.pop("vertex", None)
    if vertex is None or not all(c in vertex for c in "xyz"):
        raise MeshError("PLY has no vertex element with x, y, z properties")
    vertices = np.stack([np.asarray(vertex.pop(c), np.float64) for c in "xyz"], axis=1)
    bad = ~np.isfinite(vertices).all(axis=1)
    if np.any(bad):
        raise MeshError(f"vertex {int(np.argmax(bad))} (0-based) has a NaN or infinite coordinate")
    normals = colors = uv = None
    if all(c in vertex for c in NORMAL_NAMES):
        normals = np.stack([vertex.pop(c) for c in NORMAL_NAMES], axis=1)
    for spelling in COLOR_NAMES:
        if all(c in vertex for c in spelling[:3]):
            names = [c for c in spelling if c in vertex]
            colors = _declared_type(np.stack([vertex.pop(c) for c in names], axis=1), names, data)
            break
    for spelling in UV_NAMES:
        if all(c in vertex for c in spelling):
            uv = np.stack([vertex.pop(c) for c in spelling], axis=1)
            break
    properties = {f"vertex.{k}": (v[1] if isinstance(v, tuple) else v) for k, v in vertex.items()}

    triangles, uv_corners = [], None
    face = elements.pop("face", None)
    if face is not None:
        key = next((k for k in INDEX_NAMES if k in face and isinstance(face[k], tuple)), None)
        if key is None and counts["face"]:
            raise MeshError("PLY face element has no vertex_indices list")
        if key is not None:
            n_corners, flat = face.pop(key)
            if len(n_corners) and n_corners.min() < 3:
                i = int(np.argmax(n_corners < 3))
                raise MeshError(f"face {i} (0-based) has {n_corners[i]} vertices; a face needs at least 3")
            if np.all(n_corners == 3):  # triangles only: no fan to build
                corners = np.arange(len(flat)).reshape(-1, 3)
                triangles.append(flat.astype(np.int64).reshape(-1, 3))
            else:
                corners = fan_corners(n_corners)
                triangles.append(flat.astype(np.int64)[corners])
            texcoord = face.pop("texcoord", None)
            if isinstance(texcoord, tuple) and np.array_equal(texcoord[0], 2 * n_corners):
                uv = texcoord[1].reshape(-1, 2)
                uv_corners = corners
        properties.update({f"face.{k}": (v[1] if isinstance(v, tuple) else v) for k, v in face.items()})
    strips = elements.pop("tristrips", None)
    if strips is not None:
        key = next((k for k in INDEX_NAMES if k in strips and isinstance(strips[k], tuple)), None)
        if key is not None:
            lengths, flat = strips.pop(key)
            # Each record is a strip sequence of its own: restart between records.
            ends = np.cumsum(lengths)
            joined = np.insert(flat.astype(np.int64), ends[:-1], -1)
            triangles.append(strip_triangles(joined))
        properties.update({f"tristrips.{k}": (v[1] if isinstance(v, tuple) else v) for k, v in strips.items()})
    faces = np.concatenate(triangles) if triangles else np.empty((0, 3), np.int64)
    n_face_triangles = len(triangles[0]) if face is not None and triangles else 0
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        bad = (faces < 0) | (faces >= len(vertices))
        t = int(np.argmax(bad.any(axis=1)))
        what = "face" if t < n_face_triangles else "triangle strip"
        value = int(faces[bad][0])
        raise MeshError(f"{what} refers to vertex {value}, but the file has {len(vertices)} vertices "
                        f"(0-based indices 0..{len(vertices) - 1})")
    normal_indices = faces.copy() if normals is not None else None
    if uv is not None and uv_corners is None:
        uv_indices = faces.copy()
    elif uv is not None:
        uv_indices = np.concatenate([uv_corners, np.full((len(faces) - len(uv_corners), 3), -1)])
    else:
        uv_indices = None
    others = {name: counts[name] for name in elements}
    return Mesh(vertices, faces, normals=normals, normal_indices=normal_indices, uv=uv, uv_indices=uv_indices,
                colors=colors, properties=properties, elements=others)


def _declared_type(colors, names, data):
    """Colours in the type the header declares them (ascii values are parsed as int64 or float).

    An ascii value that does not fit its declared integer type is an error,
    rather than wrapped around.
    """
    declared = {p.name: p.dtype for e in parse_header(data)[1] if e.name == "vertex" for p in e.properties}
    dtype = np.dtype(declared[names[0]])
    if colors.dtype == dtype or dtype.kind != "u" or any(declared[c] != declared[names[0]] for c in names):
        return colors
    bad = (colors < 0) | (colors > np.iinfo(dtype).max)
    if bad.any():
        v, c = np.argwhere(bad)[0]
        raise MeshError(f"vertex {v} (0-based): {names[c]} {colors[v, c]} does not fit its type "
                        f"{PLY_NAMES[dtype.str[1:]]} (0..{np.iinfo(dtype).max})")
    return colors.astype(dtype)


#: numpy codes -> the PLY type name the writer uses.
PLY_NAMES = {"u1": "uchar", "u2": "ushort", "f4": "float", "f8": "double", "i1": "char", "i2": "short",
             "i4": "int", "u4": "uint"}
#: Colour property names the writer uses, in order (alpha only for RGBA).
COLOR_PROPERTIES = COLOR_NAMES[0]
#: The :class:`~spectralc.formats.base.Mesh` fields :func:`write` can write.
ATTRIBUTES = ("colors",)


def write(vertices, faces, dtype: str = "f8", colors=None) -> bytes:
    """Binary little-endian PLY with ``float`` (``dtype="f4"``) or ``double`` (``"f8"``) positions.

    ``colors``, an (n, 3) or (n, 4) array, become ``red green blue [alpha]``
    properties of their own type (uint8 colours are ``uchar``).

    Examples
    --------
    >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1 / 3, 0]])
    >>> bool(read(write(V, [[0, 1, 2]], dtype="f4")).vertices[2, 1] == np.float32(1 / 3))
    True
    >>> read(write(V, [[0, 1, 2]], colors=np.full((3, 3), 7, np.uint8))).colors.dtype
    dtype('uint8')
    """
    code = np.dtype(dtype).str[1:]
    ply_type = {"f4": "float", "f8": "double"}[code]
    fields = [(c, "<" + code) for c in "xyz"]
    properties = "".join(f"property {ply_type} {c}\n" for c in "xyz")
    if colors is not None:
        colors = np.asarray(colors)
        color_code = colors.dtype.str[1:]
        names = COLOR_PROPERTIES[: colors.shape[1]]
        fields += [(c, "<" + color_code) for c in names]
        properties += "".join(f"property {PLY_NAMES[color_code]} {c}\n" for c in names)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by spectralc\n"
        f"element vertex {len(vertices)}\n{properties}"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    face_rec = np.zeros(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face_rec["n"] = 3
    face_rec["idx"] = faces
    if colors is None:  # one contiguous block, as before colours were carried
        return header + np.ascontiguousarray(vertices, dtype="<" + code).tobytes() + face_rec.tobytes()
    vertex_rec = np.zeros(len(vertices), dtype=fields)
    for a, c in enumerate("xyz"):
        vertex_rec[c] = np.asarray(vertices)[:, a]
    for a, c in enumerate(names):
        vertex_rec[c] = colors[:, a]
    return header + vertex_rec.tobytes() + face_rec.tobytes()
