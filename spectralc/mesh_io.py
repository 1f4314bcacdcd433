"""Reading and writing triangle meshes (OBJ, PLY, OFF, STL).

Reading goes through trimesh; writing uses small writers of our own so that
the output is byte-for-byte deterministic and keeps full float precision.
Everything in the package speaks plain ``(V, F)`` numpy arrays; the only
object here is :class:`Mesh`, which adds what the reader had to drop.
"""

from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass, field

import numpy as np

from .errors import MeshError

FORMATS = ("obj", "ply", "off", "stl")


@dataclass
class Mesh:
    """A triangle mesh as read from a file.

    Attributes
    ----------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array
    dropped : list of str
        Attributes present in the file that spectralc does not carry
        (e.g. ``"normals"``, ``"uv"``, ``"colors"``).
    merged : int
        Number of vertices removed because they shared a position with another.
    """

    vertices: np.ndarray
    faces: np.ndarray
    dropped: list = field(default_factory=list)
    merged: int = 0


def format_from_name(name: str) -> str | None:
    """Return the mesh format implied by a file name's extension, or None."""
    ext = os.path.splitext(str(name))[1].lower().lstrip(".")
    return ext if ext in FORMATS else None


def sniff_format(data: bytes) -> str | None:
    r"""Tell the mesh format from a file's first bytes, for input without a name (stdin).

    Examples
    --------
    >>> sniff_format(b"ply\nformat ascii 1.0\n"), sniff_format(b"OFF\n3 1 0\n"), sniff_format(b"v 0 0 0\n")
    ('ply', 'off', 'obj')
    """
    head = data[:4096]
    if head.startswith(b"ply"):
        return "ply"
    stripped = head.lstrip()
    if stripped.startswith((b"OFF", b"COFF", b"NOFF")):
        return "off"
    if len(data) >= 84 and 84 + 50 * int.from_bytes(data[80:84], "little") == len(data):
        return "stl"  # binary STL: the size is exactly what the triangle count says
    if stripped.startswith(b"solid"):
        return "stl"
    for line in head.splitlines():
        token = line.split(b"#", 1)[0].split()
        if token and token[0] in (b"v", b"vn", b"vt", b"f", b"o", b"g", b"mtllib", b"usemtl", b"s"):
            return "obj"
        if token:
            break
    return None


def merge_duplicate_vertices(vertices, faces):
    """Merge vertices with bit-identical positions, keeping first-occurrence order.

    OBJ files split vertices along UV and normal seams; left split, the seams
    would cut the vertex graph (and so every Laplacian) into separate pieces.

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
    # +0.0 turns -0.0 into 0.0 so that the two zeros merge.
    _, first, inverse = np.unique(vertices + 0.0, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return vertices[first[order]], rank[inverse][np.asarray(faces, dtype=np.int64)]


def validate(vertices, faces):
    """Check that ``(V, F)`` is a usable triangle mesh; raise :class:`MeshError` if not.

    Parameters
    ----------
    vertices : (n, 3) array
    faces : (m, 3) integer array

    Returns
    -------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array
    """
    V = np.asarray(vertices)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(f"vertices must be an (n, 3) array, got shape {V.shape}")
    if F.size == 0:
        raise MeshError("mesh has no faces (a point cloud?)")
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"faces must be an (m, 3) array of triangles, got shape {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.equal(np.mod(F, 1), 0)):
            raise MeshError("face indices must be integers")
    F = F.astype(np.int64)
    V = V.astype(np.float64)
    if not np.all(np.isfinite(V)):
        bad = int(np.count_nonzero(~np.isfinite(V).all(axis=1)))
        raise MeshError(f"{bad} vertices have NaN or infinite coordinates")
    if F.min() < 0 or F.max() >= len(V):
        raise MeshError(
            f"faces index vertices outside 0..{len(V) - 1} (found {F.min()}..{F.max()})"
        )
    return V, F


def _dropped_attributes(tm) -> list:
    """UVs and colours trimesh found (normals are told from the file itself, see :func:`_has_normals`)."""
    visual = getattr(tm, "visual", None)
    kind = getattr(visual, "kind", None)
    if kind == "texture" and getattr(visual, "uv", None) is not None:
        return ["uv"]
    if kind in ("vertex", "face"):
        return ["colors"]
    return []


def _has_normals(data: bytes, fmt: str) -> bool:
    head = data[:4096]
    if fmt == "obj":
        return b"\nvn " in data or data.startswith(b"vn ")
    if fmt == "ply":
        return b"property float nx" in head or b"property double nx" in head
    return False


def read(source, file_type: str | None = None, merge: bool = True) -> Mesh:
    """Read a triangle mesh.

    Parameters
    ----------
    source : str, os.PathLike, bytes or binary file object
        A path, the file's bytes, or an open binary stream.
    file_type : {"obj", "ply", "off", "stl"}, optional
        Format; by default from the extension, else from the first bytes.
    merge : bool
        Merge vertices that share a position (see :func:`merge_duplicate_vertices`).

    Returns
    -------
    Mesh

    Examples
    --------
    >>> m = read("sample_meshes/spot.obj")  # doctest: +SKIP
    >>> m.vertices.shape, m.dropped          # doctest: +SKIP
    ((2930, 3), ['uv'])
    """
    import trimesh

    if isinstance(source, (str, os.PathLike)):
        file_type = file_type or format_from_name(source)
        try:
            with open(source, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            raise MeshError(f"cannot read {source}: {exc.strerror or exc}") from None
    elif isinstance(source, (bytes, bytearray)):
        data = bytes(source)
    else:
        data = source.read()
    file_type = file_type or sniff_format(data)
    if file_type is None:
        raise MeshError("cannot tell the mesh format; name it (obj, ply, off, stl)")
    file_type = file_type.lower()
    if file_type not in FORMATS:
        raise MeshError(f"unsupported mesh format {file_type!r} (use one of {', '.join(FORMATS)})")
    if not data.strip():
        raise MeshError("file is empty")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(
                io.BytesIO(data), file_type=file_type, process=False, force="mesh"
            )
    except Exception as exc:  # trimesh raises many types on malformed input
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MeshError(f"not a readable {file_type.upper()} mesh ({msg})") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))))
    if vertices.size == 0 and faces.size == 0:
        raise MeshError(f"not a {file_type.upper()} mesh (no vertices or faces found)")
    faces = faces.reshape(-1, 3) if faces.size else np.empty((0, 3), np.int64)
    vertices, faces = validate(vertices, faces)
    dropped = sorted(_dropped_attributes(loaded) + (["normals"] if _has_normals(data, file_type) else []))
    merged = 0
    if merge:
        n_before = len(vertices)
        vertices, faces = merge_duplicate_vertices(vertices, faces)
        merged = n_before - len(vertices)
    return Mesh(vertices, faces, dropped, merged)


def _obj_bytes(V, F) -> bytes:
    out = io.StringIO()
    out.write("# written by spectralc\n")
    np.savetxt(out, V, fmt="v %.17g %.17g %.17g")
    np.savetxt(out, F + 1, fmt="f %d %d %d")
    return out.getvalue().encode("ascii")


def _off_bytes(V, F) -> bytes:
    out = io.StringIO()
    out.write(f"OFF\n{len(V)} {len(F)} 0\n")
    np.savetxt(out, V, fmt="%.17g %.17g %.17g")
    np.savetxt(out, F, fmt="3 %d %d %d")
    return out.getvalue().encode("ascii")


def _ply_bytes(V, F) -> bytes:
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by spectralc\n"
        f"element vertex {len(V)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    face_rec = np.zeros(len(F), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face_rec["n"] = 3
    face_rec["idx"] = F
    return header + np.ascontiguousarray(V, dtype="<f8").tobytes() + face_rec.tobytes()


def _stl_bytes(V, F) -> bytes:
    tri = V[F]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, norm, out=np.zeros_like(normals), where=norm > 0)
    rec = np.zeros(len(F), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"] = normals
    rec["v"] = tri
    return b"spectralc".ljust(80, b" ") + np.uint32(len(F)).tobytes() + rec.tobytes()


_WRITERS = {"obj": _obj_bytes, "off": _off_bytes, "ply": _ply_bytes, "stl": _stl_bytes}


def to_bytes(vertices, faces, file_type: str) -> bytes:
    """Serialise ``(V, F)`` in the given format (OBJ/OFF ascii, PLY/STL binary).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    file_type : {"obj", "ply", "off", "stl"}

    Returns
    -------
    bytes
    """
    file_type = file_type.lower()
    if file_type not in _WRITERS:
        raise MeshError(f"unsupported output format {file_type!r} (use one of {', '.join(FORMATS)})")
    return _WRITERS[file_type](np.asarray(vertices, np.float64), np.asarray(faces, np.int64))


def write(path, vertices, faces, file_type: str | None = None) -> None:
    """Write ``(V, F)`` to ``path``; the format comes from the extension unless given."""
    file_type = file_type or format_from_name(path)
    if file_type is None:
        raise MeshError(f"cannot tell the output format of {path}; use .obj, .ply, .off or .stl")
    data = to_bytes(vertices, faces, file_type)
    with open(path, "wb") as fh:
        fh.write(data)
