"""What every format reader returns, and the parsing helpers they share.

A reader turns a file's bytes into a :class:`Mesh` exactly as the file says
(polygons triangulated, nothing merged or dropped); :func:`spectralc.mesh_io.read`
then validates and cleans it. Readers raise :class:`~spectralc.errors.MeshError`
with messages that name the line or record but not the file: the caller
prefixes the file name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import MeshError

#: Significant digits that reproduce any float64 exactly (the lossless text default).
FULL_DIGITS = 17


@dataclass
class Mesh:
    """A triangle mesh as read from a file, with what the file carried besides positions.

    Attributes
    ----------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array
        Triangles (polygons are fan-triangulated), 0-based.
    normals, uv : (k, 3) / (k, 2) float arrays or None
        Normals and texture coordinates, indexed per triangle corner by
        ``normal_indices`` / ``uv_indices`` ((m, 3) int arrays, -1 where a corner
        has none). Per-vertex attributes (PLY) are stored the same way, with
        the file's face indices as corner indices, so they survive vertex merging.
    colors : (n, 3) or (n, 4) array or None
        Per-vertex colours, in the file's type (uint8 or float).
    lines : list of int arrays
        OBJ ``l`` polylines, 0-based vertex indices.
    properties : dict of str to array
        Other per-element properties, keyed ``"element.property"`` (``"vertex.quality"``).
    elements : dict of str to int
        Other elements (PLY ``material``, ``edge``...) and their record counts.
    mtllib : list of str
        Material library files the file names (OBJ ``mtllib``), in order.
    material_names : list of str
        Materials the faces use (OBJ ``usemtl``), in order of first use.
    face_materials : (m,) int array or None
        Each triangle's index into ``material_names`` (-1: none), or None
        when the file assigns no materials.
    warnings : list of str
        What the reader repaired (e.g. texture indices past the end), for the caller to say.
    merged : int
        Vertices removed because they shared a position with another.
    unreferenced : int
        Vertices removed because no face used them.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    normal_indices: np.ndarray | None = None
    uv: np.ndarray | None = None
    uv_indices: np.ndarray | None = None
    colors: np.ndarray | None = None
    lines: list = field(default_factory=list)
    properties: dict = field(default_factory=dict)
    elements: dict = field(default_factory=dict)
    mtllib: list = field(default_factory=list)
    material_names: list = field(default_factory=list)
    face_materials: np.ndarray | None = None
    warnings: list = field(default_factory=list)
    merged: int = 0
    unreferenced: int = 0

    @property
    def materials(self) -> bool:
        """The file names a material library or assigns materials."""
        return bool(self.mtllib) or self.face_materials is not None

    @property
    def dropped(self) -> list:
        """Names of what the file carried and spectralc does not code, e.g. ``["normals", "uv"]``."""
        names = [name for name, value in (("normals", self.normals), ("uv", self.uv), ("colors", self.colors))
                 if value is not None]
        if self.materials:
            names.append("materials")
        if self.lines:
            names.append(f"lines ({len(self.lines)})")
        names += sorted(self.properties)
        names += [f"element {name} ({count})" for name, count in sorted(self.elements.items())]
        return names

    def take_vertices(self, keep: np.ndarray, remap: np.ndarray) -> None:
        """Keep the vertices ``keep`` (in that order); ``remap[old]`` is each old vertex's new index."""
        n = len(self.vertices)
        self.vertices = self.vertices[keep]
        self.faces = remap[self.faces]
        self.lines = [remap[line] for line in self.lines]
        if self.colors is not None:
            self.colors = self.colors[keep]
        self.properties = {k: (v[keep] if k.startswith("vertex.") and len(v) == n else v)
                           for k, v in self.properties.items()}


def parse_numbers(tokens, dtype, where):
    """Parse byte tokens as numbers; ``where(i)`` names the place of token ``i`` for the error message.

    Examples
    --------
    >>> parse_numbers([b"1", b"2.5", b"-3e1"], np.float64, str).tolist()
    [1.0, 2.5, -30.0]
    """
    try:
        return np.array(tokens, dtype=bytes).astype(dtype) if len(tokens) else np.empty(0, dtype)
    except ValueError:
        cast = float if np.dtype(dtype).kind == "f" else int
        for i, token in enumerate(tokens):
            try:
                cast(token)
            except ValueError:
                raise MeshError(f"{where(i)}: {token.decode('latin-1')!r} is not a number") from None
        raise


def fan_corners(counts: np.ndarray) -> np.ndarray:
    """Corner positions of the fan triangulation of polygons with ``counts`` corners each.

    The corners of all polygons are stored one after another; the result
    indexes that flat storage, so vertex, UV and normal indices are
    triangulated alike.

    Parameters
    ----------
    counts : (k,) int array, every entry at least 3

    Returns
    -------
    (t, 3) int64 array
        ``t = sum(counts - 2)`` triangles ``(c0, c_i, c_{i+1})``.

    Examples
    --------
    >>> fan_corners(np.array([3, 4])).tolist()
    [[0, 1, 2], [3, 4, 5], [3, 5, 6]]
    """
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.cumsum(counts) - counts
    n_tri = counts - 2
    polygon = np.repeat(np.arange(len(counts)), n_tri)
    first = np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
    i = np.arange(len(polygon)) - first + 1
    a = starts[polygon]
    return np.stack([a, a + i, a + i + 1], axis=1)


def strip_triangles(indices: np.ndarray) -> np.ndarray:
    """Triangles of triangle strips, with ``-1`` separating strips (PLY ``tristrips``).

    Strip triangle ``j`` is ``(s[j], s[j+1], s[j+2])``, with the first two
    swapped for odd ``j`` to keep the orientation, as in OpenGL. Triangles
    with a repeated vertex (the joints between strips) are left out.

    Examples
    --------
    >>> strip_triangles(np.array([0, 1, 2, 3, -1, 4, 5, 6])).tolist()
    [[0, 1, 2], [2, 1, 3], [4, 5, 6]]
    """
    s = np.asarray(indices, dtype=np.int64)
    if len(s) < 3:
        return np.empty((0, 3), np.int64)
    pos = np.arange(len(s))
    restart = s < 0
    run_start = np.maximum.accumulate(np.where(restart, pos + 1, 0))
    j = pos[:-2]
    ok = ~(restart[:-2] | restart[1:-1] | restart[2:])
    j = j[ok]
    odd = (j - run_start[j]) % 2 == 1
    a, b, c = s[j], s[j + 1], s[j + 2]
    tri = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    return tri[keep]


def text_format(digits: int, columns: int, prefix: str = "") -> str:
    """A ``%g`` row format with ``digits`` significant digits, as :func:`numpy.savetxt` takes it.

    Examples
    --------
    >>> text_format(6, 3, "v ")
    'v %.6g %.6g %.6g'
    """
    return prefix + " ".join([f"%.{int(digits)}g"] * columns)
