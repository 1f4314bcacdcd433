"""Partition stage: cut the vertex graph into connected patches of about P vertices.

Dense eigendecomposition costs O(n³), so a mesh is coded patch by patch
(Karni & Gotsman 2000). The decoder recomputes the very same partition from
the decoded connectivity, so no patch membership is stored: METIS is
deterministic for a given graph, options and version, and the version is
pinned (``pyproject.toml``) and recorded in the container.
"""

from __future__ import annotations

import numpy as np

from .laplacian import edges

METIS_SEED = 20001


def metis_version() -> str:
    """Version string of the installed pymetis (recorded in containers)."""
    # Imported here: importlib.metadata loads email, zipfile and more (0.015 s), which a decode without METIS
    # (one patch, or a predictive file) does not need.
    import importlib.metadata

    try:
        return importlib.metadata.version("pymetis")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover
        return "unknown"


def _metis_labels(E, n_vertices, n_parts):
    import pymetis

    # Both directions of every edge, sorted by (i, j): one sort of i·n + j
    # (unique keys) gives the order of a lexsort in a third of the time.
    key = np.concatenate([E[:, 0] * n_vertices + E[:, 1], E[:, 1] * n_vertices + E[:, 0]])
    key.sort()
    i, j = np.divmod(key, n_vertices)
    adjncy = j.astype(np.int32)
    xadj = np.zeros(n_vertices + 1, dtype=np.int32)
    np.cumsum(np.bincount(i, minlength=n_vertices), out=xadj[1:])
    options = pymetis.Options(seed=METIS_SEED)
    graph = pymetis.CSRAdjacency(adj_starts=xadj, adjacent=adjncy)
    _, labels = pymetis.part_graph(n_parts, adjacency=graph, options=options)
    return np.asarray(labels, dtype=np.int64)


def connected_components(E, n_vertices):
    """Connected component of every vertex, labelled by the component's smallest vertex.

    Label propagation in numpy (no scipy.sparse.csgraph, whose import loads
    the sparse eigensolvers: 0.03 s of a small mesh's encode): every edge
    hooks the larger of its endpoints' labels onto the smaller, then the
    labels are shortcut to their roots, until no edge joins two labels
    (as fast as scipy's on horse and the bunny's patches, 2x slower on a
    1,000,000-vertex grid numbered at random: 0.2 s). A
    label only ever decreases and stays in its vertex's component, so each
    component ends at its smallest vertex.

    Parameters
    ----------
    E : (e, 2) int array
        Undirected edges.
    n_vertices : int

    Returns
    -------
    (n,) int64 array

    Examples
    --------
    >>> connected_components(np.array([[3, 1], [1, 4], [0, 2]]), 6).tolist()
    [0, 1, 0, 1, 1, 5]
    """
    label = np.arange(n_vertices, dtype=np.int64)
    i, j = np.asarray(E, dtype=np.int64).reshape(-1, 2).T
    while True:
        a, b = label[i], label[j]
        joins = a != b
        if not joins.any():
            return label
        # An edge within one label stays so (labels merge, never split): only the others are looked at again.
        i, j, a, b = i[joins], j[joins], a[joins], b[joins]
        np.minimum.at(label, np.maximum(a, b), np.minimum(a, b))
        while True:  # shortcut every label to its root
            root = label[label]
            if np.array_equal(root, label):
                break
            label = root


def connected_patches(labels, E, n_vertices):
    """Split each labelled part into its connected components.

    Parameters
    ----------
    labels : (n,) int array
        A part id per vertex.
    E : (e, 2) int array
        Undirected edges.
    n_vertices : int

    Returns
    -------
    (n,) int64 array
        Patch id per vertex, numbered in order of each patch's lowest vertex,
        so the numbering depends on the graph only.
    """
    intra = E[labels[E[:, 0]] == labels[E[:, 1]]]
    lowest = connected_components(intra, n_vertices)
    # Number the components in the order of their smallest vertex (a canonical order).
    roots = lowest == np.arange(n_vertices)
    rank = np.cumsum(roots) - 1
    return rank[lowest]


def partition(faces, n_vertices, patch_size, mesh_edges=None):
    """Patch id of every vertex: METIS parts of about ``patch_size``, split into connected pieces.

    Parameters
    ----------
    faces : (m, 3) int array
    n_vertices : int
    patch_size : int
        Target vertices per patch.
    mesh_edges : (e, 2) int array, optional
        ``laplacian.edges(faces)``, if the caller has it already.

    Returns
    -------
    (n,) int64 array
        Patch ids ``0 .. n_patches-1``; every patch is connected in the
        vertex graph (isolated vertices are patches of their own).

    Examples
    --------
    >>> from spectralc.laplacian import edges
    >>> F = np.array([[0, 1, 2], [3, 4, 5]])
    >>> partition(F, 6, 1000).tolist()
    [0, 0, 0, 1, 1, 1]
    """
    E = edges(faces) if mesh_edges is None else mesh_edges
    n_parts = int(np.ceil(n_vertices / max(int(patch_size), 1)))
    if n_parts <= 1 or len(E) == 0:
        labels = np.zeros(n_vertices, dtype=np.int64)
    else:
        labels = _metis_labels(E, n_vertices, n_parts)
    return connected_patches(labels, E, n_vertices)


def patch_members(patch_ids):
    """Vertex indices of each patch, ascending, as a list of arrays."""
    order = np.argsort(patch_ids, kind="stable")
    counts = np.bincount(patch_ids)
    return np.split(order, np.cumsum(counts)[:-1])
