"""The partition stage's connected components (numpy) against scipy's, and the patches they give."""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

import meshgen
import spectralc
from spectralc import laplacian, partition

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


def _scipy_components(E, n):
    """scipy's components, renumbered by their smallest vertex (the labels partition.connected_components gives)."""
    E = np.asarray(E, dtype=np.int64).reshape(-1, 2)
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    _, comp = csgraph.connected_components(A, directed=False)
    lowest = np.full(comp.max(initial=-1) + 1, n, dtype=np.int64)
    np.minimum.at(lowest, comp, np.arange(n))
    return lowest[comp]


def _edge_cases():
    rng = np.random.default_rng(0)
    cases = []
    for V, F in (meshgen.components(), meshgen.with_isolated_vertices(*meshgen.sphere(2)), meshgen.grid(30, 4)):
        cases.append((laplacian.edges(F), len(V)))
    V, F = meshgen.grid(40, 40)
    shuffled = rng.permutation(len(V))  # a random numbering: long chains of labels to merge
    cases.append((laplacian.edges(shuffled[F]), len(V)))
    cases.append((np.zeros((0, 2), dtype=np.int64), 4))  # no edges: every vertex alone
    for _ in range(100):  # random graphs: self-loops, repeated edges, isolated vertices
        n = int(rng.integers(1, 40))
        cases.append((rng.integers(0, n, (int(rng.integers(0, 60)), 2)), n))
    return cases


def test_the_numpy_components_are_scipys():
    for E, n in _edge_cases():
        got = partition.connected_components(E, n)
        assert got.dtype == np.int64 and np.array_equal(got, _scipy_components(E, n)), (E.tolist(), n)


@pytest.mark.parametrize("name", ["suzanne.obj", "spot.obj", "fandisk.obj"])
def test_patches_are_the_connected_pieces_of_the_metis_parts(name):
    mesh = spectralc.read(SAMPLES / name)
    n, E = len(mesh.vertices), laplacian.edges(mesh.faces)
    for patch_size in (100, 700):
        labels = partition._metis_labels(E, n, int(np.ceil(n / patch_size)))
        ids = partition.connected_patches(labels, E, n)
        # scipy's components of the edges inside parts, numbered in the order of their smallest vertex
        intra = E[labels[E[:, 0]] == labels[E[:, 1]]]
        lowest = _scipy_components(intra, n)
        expected = np.unique(lowest, return_inverse=True)[1].ravel()
        assert np.array_equal(ids, expected)
        assert np.array_equal(partition.partition(mesh.faces, n, patch_size), ids)
