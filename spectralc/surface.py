"""Geometric primitives of a triangle surface that several stages share.

The detail layer's frames (:mod:`spectralc.detail`) and the recomputed normals
of the attribute stage (:mod:`spectralc.attributes.normals`) are both built on
the area-weighted vertex normal; each applies its own rule for degenerate
vertices, which its section of ``docs/container.md`` specifies.
"""

from __future__ import annotations

import numpy as np

from .laplacian import edges as mesh_edges


def area_weighted_normals(vertices, faces):
    """Per vertex, the sum of its faces' ``(P1 − P0) × (P2 − P0)`` (twice each face's area times its unit normal).

    Not normalised: a vertex no face uses, or only zero-area faces, sums to 0.
    Faces are added in order, corner 0, 1, 2, so encoder and decoder round alike.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (n, 3) float64 array

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [2, 0, 0], [0, 1, 0]])
    >>> area_weighted_normals(V, np.array([[0, 1, 2]])).tolist()
    [[0.0, 0.0, 2.0], [0.0, 0.0, 2.0], [0.0, 0.0, 2.0]]
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros((n, 3))
    for corner in range(3):
        for axis in range(3):
            N[:, axis] += np.bincount(F[:, corner], cross[:, axis], minlength=n)
    return N


class VertexDeviation:
    """Per vertex, the largest distance seen at it between a reference mesh and test meshes of its connectivity.

    Both directions, at the vertices, the edge midpoints and the face
    centroids: the distance of the test vertex (and of the test midpoints
    of its edges and centroids of its faces) to the reference surface, and
    of the reference vertex (midpoints, centroids) to the test surface. The metric (:func:`spectralc.metrics.surface_error`) takes
    its maximum over vertex, edge and face samples of both directions, so
    these are where a vertex's error shows; a displacement along the surface
    costs nothing here, unlike its length.

    Parameters
    ----------
    reference : (n, 3) float array
    faces : (m, 3) int array
        The reference's grid and edges are built once, for any number of tests.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    >>> F = np.array([[0, 1, 2], [2, 1, 3]])
    >>> deviation = VertexDeviation(V, F)
    >>> deviation(V + [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0.2]]).round(3).tolist()  # one corner lifted
    [0.0, 0.1, 0.1, 0.2]
    """

    def __init__(self, reference, faces):
        # Imported here: the distance kernels are for encoders that measure, not for every user of the normals.
        from ._distance import Grid

        self.reference = np.ascontiguousarray(reference, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self.edges = mesh_edges(self.faces)  # a degenerate side's midpoint is its vertex, sampled already
        self.grid = Grid(self.reference, self.faces)
        ref, F, (a, b) = self.reference, self.faces, self.edges.T
        # The reference's samples, the same every call (and the same doubles as the test's, made alike).
        self._reference_samples = (ref, 0.5 * (ref[a] + ref[b]), ref[F].mean(axis=1))
        # Per sample, a face that holds it (-1: a vertex no face uses). Both meshes share the faces,
        # so that face of the other mesh is near: the compiled search measures it first (the
        # distances are exact either way, the same doubles; the seed only lets it skip the far
        # triangles sooner). The numpy search takes no hints.
        self._hints = (None, None, None) if self.grid.in_numpy else _sample_faces(F, self.edges, len(ref))

    def __call__(self, test):
        from ._distance import Grid

        test = np.ascontiguousarray(test, dtype=np.float64)
        test_grid = Grid(test, self.faces)
        a, b, F = self.edges[:, 0], self.edges[:, 1], self.faces
        samples = (test, 0.5 * (test[a] + test[b]), test[F].mean(axis=1))
        at_vertices, at_edges, at_faces = (
            np.maximum(self.grid.distances(sample, hint), test_grid.distances(reference, hint))
            for sample, reference, hint in zip(samples, self._reference_samples, self._hints))
        np.maximum.at(at_vertices, a, at_edges)
        np.maximum.at(at_vertices, b, at_edges)
        for corner in range(3):
            np.maximum.at(at_vertices, F[:, corner], at_faces)
        return at_vertices


def _sample_faces(faces, edges, n_vertices):
    """A face holding each vertex (-1: none), each edge of ``laplacian.edges(faces)``, and each face."""
    n = max(int(n_vertices), 1)
    owner = np.repeat(np.arange(len(faces), dtype=np.int64), 3)
    at_vertex = np.full(int(n_vertices), -1, dtype=np.int64)
    at_vertex[faces.ravel()] = owner
    sides = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    proper = sides[:, 0] != sides[:, 1]  # the edges leave out degenerate sides
    at_edge = np.empty(len(edges), dtype=np.int64)
    at_edge[np.searchsorted(edges[:, 0] * n + edges[:, 1], sides[proper, 0] * n + sides[proper, 1])] = owner[proper]
    return at_vertex, at_edge, np.arange(len(faces), dtype=np.int64)
