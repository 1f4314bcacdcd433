"""Sparse mesh Laplacians, built with vectorised scipy code (a patch's graph operator also dense, in numpy).

Sign convention: every operator returned here is positive semi-definite
(``L = D - W``), so its eigenvalues are ``0 = λ_1 <= λ_2 <= ...`` and the
chapter's Laplacian vector is ``δ = -D⁻¹ L X``.

Operators
---------
kirchhoff_laplacian
    ``K = D - W`` with the 0/1 adjacency ``W`` (graph Laplacian). Depends on
    connectivity only, so a decoder can rebuild it.
tutte_laplacian
    ``T = I - D⁻¹ W`` (eq. 10 of the reference chapter), the random-walk
    normalisation of ``K``; also connectivity only.
cotangent_laplacian
    ``L = D_cot - W_cot`` with ``w_ij = ½(cot α_ij + cot β_ij)``; needs geometry.
mass_matrix
    Lumped (barycentric) vertex areas, for the generalised problem ``L e = λ M e``.

:data:`OPERATORS` names the operators the other stages may ask for, and
:func:`operator_pair` builds any of them as the symmetric pair ``(L, mass)``
that the filter solves; :func:`graph_operator_pair` builds the
connectivity-only ones from an edge list, as the codec does per patch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# scipy is imported inside the functions that use it, so that importing the codec
# (``spectralc encode --help``, ``info``) does not cost scipy's ~0.2 s.

from .errors import ParameterError


def edges(faces, return_counts=False):
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : (m, 3) int array
    return_counts : bool
        Also return how many face sides use each edge (1 on a boundary,
        2 inside a manifold, more on a non-manifold edge).

    Returns
    -------
    (e, 2) int64 array
        Each edge once, as ``(i, j)`` with ``i < j``, sorted lexicographically.
        Degenerate face sides (``i == j``) are left out.
    counts : (e,) int64 array
        Only with ``return_counts``.

    Examples
    --------
    >>> edges(np.array([[0, 1, 2]])).tolist()
    [[0, 1], [0, 2], [1, 2]]
    >>> edges(np.array([[0, 1, 2], [0, 2, 3]]), return_counts=True)[1].tolist()
    [1, 2, 1, 1, 1]
    """
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    # Each face side as (smaller, larger) end: minimum and maximum of two columns, not a row sort
    # (np.sort(axis=1) of 6M two-element rows took 0.24 s of 0.43 on the 1M-vertex mesh).
    a, b = F.T.reshape(-1), F[:, [1, 2, 0]].T.reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    proper = lo != hi
    if not proper.all():
        lo, hi = lo[proper], hi[proper]
    if len(lo) == 0:
        E = np.zeros((0, 2), dtype=np.int64)
        return (E, np.zeros(0, dtype=np.int64)) if return_counts else E
    # One int64 key per edge: sorting keys is several times faster than np.unique(axis=0).
    n = int(F.max()) + 1
    key = lo * n
    key += hi
    key.sort()
    first = np.empty(len(key), dtype=bool)
    first[0] = True
    np.not_equal(key[1:], key[:-1], out=first[1:])
    unique = np.stack(np.divmod(key[first], n), axis=1)
    if not return_counts:
        return unique
    return unique, np.diff(np.append(np.flatnonzero(first), len(key)))


def adjacency_matrix(faces, n_vertices):
    """Symmetric 0/1 vertex adjacency matrix ``W`` (CSR, float64).

    Parameters
    ----------
    faces : (m, 3) int array
    n_vertices : int

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
    """
    import scipy.sparse as sp

    E = edges(faces)
    i = np.concatenate([E[:, 0], E[:, 1]])
    j = np.concatenate([E[:, 1], E[:, 0]])
    W = sp.csr_matrix((np.ones(i.size), (i, j)), shape=(n_vertices, n_vertices))
    W.sum_duplicates()
    return W


def kirchhoff_laplacian(faces, n_vertices):
    """Graph (Kirchhoff) Laplacian ``K = D - W``.

    Parameters
    ----------
    faces : (m, 3) int array
    n_vertices : int

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        Symmetric positive semi-definite; its null space is spanned by the
        indicator vectors of the connected components.

    Examples
    --------
    >>> K = kirchhoff_laplacian(np.array([[0, 1, 2]]), 3)
    >>> K.toarray().tolist()
    [[2.0, -1.0, -1.0], [-1.0, 2.0, -1.0], [-1.0, -1.0, 2.0]]
    """
    import scipy.sparse as sp

    W = adjacency_matrix(faces, n_vertices)
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()


def degrees(faces, n_vertices):
    """Number of distinct neighbours of each vertex, as float64."""
    return np.asarray(adjacency_matrix(faces, n_vertices).sum(axis=1)).ravel()


def tutte_laplacian(faces, n_vertices):
    """Random-walk (Tutte) Laplacian ``T = I - D⁻¹W`` of eq. (10).

    Isolated vertices (degree 0) get a zero row, so they do not move under
    smoothing.

    Parameters
    ----------
    faces : (m, 3) int array
    n_vertices : int

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        Not symmetric; ``T = D⁻¹K``. Its eigenvectors are those of the
        generalised symmetric problem ``K e = λ D e``.

    Examples
    --------
    >>> T = tutte_laplacian(np.array([[0, 1, 2]]), 3)
    >>> T.toarray()[0].tolist()
    [1.0, -0.5, -0.5]
    """
    import scipy.sparse as sp

    W = adjacency_matrix(faces, n_vertices)
    d = np.asarray(W.sum(axis=1)).ravel()
    inv = np.divide(1.0, d, out=np.zeros_like(d), where=d > 0)
    return (sp.diags((d > 0).astype(float)) - sp.diags(inv) @ W).tocsr()


def cotangent_weights(vertices, faces):
    """Per-face-corner cotangents, ``cot`` of the angle at each corner.

    Returns
    -------
    (m, 3) float array
        Entry ``[f, k]`` is the cotangent of the angle at corner ``k`` of face
        ``f``, i.e. opposite the edge ``(F[f, k+1], F[f, k+2])``. Degenerate
        (zero-area) faces contribute 0.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    cots = np.zeros(F.shape)
    for k in range(3):
        a = V[F[:, (k + 1) % 3]] - V[F[:, k]]
        b = V[F[:, (k + 2) % 3]] - V[F[:, k]]
        dot = np.einsum("ij,ij->i", a, b)
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        np.divide(dot, cross, out=cots[:, k], where=cross > 1e-300)
    return cots


def cotangent_laplacian(vertices, faces):
    """Cotangent Laplacian ``L = D_cot - W_cot`` (Pinkall & Polthier 1993).

    ``w_ij = ½(cot α_ij + cot β_ij)``, with the single opposite angle on
    boundary edges.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        Symmetric; positive semi-definite on Delaunay meshes.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> L = cotangent_laplacian(V, np.array([[0, 1, 2]]))
    >>> np.allclose(L.toarray() @ np.ones(3), 0)
    True
    """
    import scipy.sparse as sp

    n = len(vertices)
    F = np.asarray(faces, dtype=np.int64)
    cots = cotangent_weights(vertices, F)
    i = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    j = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    w = 0.5 * np.concatenate([cots[:, 0], cots[:, 1], cots[:, 2]])
    W = sp.csr_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    W.sum_duplicates()
    W.setdiag(0)
    W.eliminate_zeros()
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()


def mass_matrix(vertices, faces):
    """Lumped barycentric mass matrix: a third of the adjacent faces' area per vertex.

    Isolated vertices get a tiny positive mass so that ``M`` stays invertible.

    Returns
    -------
    (n, n) scipy.sparse.dia_matrix
    """
    import scipy.sparse as sp

    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    m = np.bincount(F.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(V))
    floor = max(m.max(), 1.0) * 1e-12 if m.size else 1e-12
    return sp.diags(np.maximum(m, floor))


# --- the operator registry ----------------------------------------------------


@dataclass(frozen=True)
class Operator:
    """A Laplacian as the spectral stages use it: the symmetric pair of ``L e = λ M e``.

    Attributes
    ----------
    name : str
    needs_geometry : bool
        False when connectivity alone defines it, so a decoder can rebuild it
        (only those can be codec operators; their format codes are
        :data:`spectralc.bitstream.LAPLACIAN_CODES`).
    description : str
    """

    name: str
    needs_geometry: bool
    description: str


#: Every operator the filter, the smoother and the codec know, by name.
OPERATORS = {
    "kirchhoff": Operator("kirchhoff", False, "graph Laplacian K = D - W, identity mass"),
    "tutte": Operator("tutte", False, "K with mass D: the eigenproblem of T = I - D^-1 W"),
    "cotangent": Operator("cotangent", True, "cotangent Laplacian with lumped mass (manifold harmonics)"),
}


def operator(name):
    """The registered :class:`Operator` called ``name``, or :class:`ParameterError`."""
    try:
        return OPERATORS[name]
    except (KeyError, TypeError):
        raise ParameterError(f"unknown Laplacian {name!r} (use {', '.join(OPERATORS)})") from None


def _graph_degrees(name, E, n_vertices):
    """Row sums of the 0/1 adjacency ``W`` of edge list ``E`` (float64), for a connectivity-only operator ``name``."""
    if operator(name).needs_geometry:
        raise ParameterError(f"the {name} Laplacian needs vertex positions")
    # W's entries are the edges' 1s (summed where an edge repeats), so a count is its row sum exactly.
    return np.bincount(E.ravel(), minlength=n_vertices).astype(np.float64)


def graph_mass(name, edge_list, n_vertices):
    """The ``mass`` of :func:`graph_operator_pair` alone, without building ``K``.

    Examples
    --------
    >>> graph_mass("tutte", np.array([[0, 1], [1, 2]]), 4).tolist(), graph_mass("kirchhoff", [[0, 1]], 2)
    ([1.0, 2.0, 1.0, 1.0], None)
    """
    d = _graph_degrees(name, np.asarray(edge_list, dtype=np.int64).reshape(-1, 2), n_vertices)
    return None if name == "kirchhoff" else np.maximum(d, 1.0)


def graph_operator_pair(name, edge_list, n_vertices, dense=False):
    """``(K, mass)`` of a connectivity-only operator from a unique undirected edge list.

    Parameters
    ----------
    name : {"kirchhoff", "tutte"}
    edge_list : (e, 2) int array
        Each edge once (as :func:`edges` returns them).
    n_vertices : int
    dense : bool
        Return ``K`` as a dense array, built in numpy: the same values as
        the sparse matrix's ``toarray()`` (a patch is solved dense; this
        spares a small mesh's encode and decode the import of scipy.sparse).

    Returns
    -------
    K : (n, n) scipy.sparse.csr_matrix, or float array with ``dense``
        ``D - W``.
    mass : (n,) float array or None
        None for Kirchhoff (the identity); the degrees for Tutte, with 1 for
        an isolated vertex, which keeps ``D`` invertible and gives it ``λ = 0``
        as ``T`` does.

    Examples
    --------
    >>> K, m = graph_operator_pair("tutte", np.array([[0, 1], [1, 2]]), 3)
    >>> K.toarray()[1].tolist(), m.tolist()
    ([-1.0, 2.0, -1.0], [1.0, 2.0, 1.0])
    >>> graph_operator_pair("kirchhoff", np.array([[0, 1], [1, 2]]), 3, dense=True)[0][1].tolist()
    [-1.0, 2.0, -1.0]
    """
    E = np.asarray(edge_list, dtype=np.int64).reshape(-1, 2)
    i = np.concatenate([E[:, 0], E[:, 1]])
    j = np.concatenate([E[:, 1], E[:, 0]])
    d = _graph_degrees(name, E, n_vertices)
    mass = None if name == "kirchhoff" else np.maximum(d, 1.0)
    if dense:
        W = np.bincount(i * n_vertices + j, minlength=n_vertices * n_vertices).astype(np.float64)
        return np.diag(d) - W.reshape(n_vertices, n_vertices), mass
    import scipy.sparse as sp

    W = sp.csr_matrix((np.ones(i.size), (i, j)), shape=(n_vertices, n_vertices))
    return (sp.diags(d) - W).tocsr(), mass


def operator_pair(name, vertices, faces):
    """The symmetric pair ``(L, mass)`` of ``L e = λ diag(mass) e`` for a registered operator.

    Parameters
    ----------
    name : {"kirchhoff", "tutte", "cotangent"}
    vertices : (n, 3) float array
        Only the cotangent operator reads the positions.
    faces : (m, 3) int array

    Returns
    -------
    L : (n, n) scipy.sparse.csr_matrix, symmetric positive semi-definite
    mass : (n,) float array, positive

    Examples
    --------
    >>> L, m = operator_pair("tutte", np.eye(3), np.array([[0, 1, 2]]))
    >>> m.tolist()
    [2.0, 2.0, 2.0]
    """
    n = len(vertices)
    if operator(name).needs_geometry:
        return cotangent_laplacian(vertices, faces), mass_matrix(vertices, faces).diagonal()
    K, mass = graph_operator_pair(name, edges(faces), n)
    return K, (np.ones(n) if mass is None else mass)
