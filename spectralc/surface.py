"""Geometric primitives of a triangle surface that several stages share.

The detail layer's frames (:mod:`spectralc.detail`) and the recomputed normals
of the attribute stage (:mod:`spectralc.attributes.normals`) are both built on
the area-weighted vertex normal; each applies its own rule for degenerate
vertices, which its section of ``docs/container.md`` specifies.
"""

from __future__ import annotations

import numpy as np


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
