"""The exact distance search (:mod:`spectralc._distance`) and the surface deviation built on it.

Pruning, hints and threads only decide which triangles are measured and
where: every variant must return the exact minimum over all triangles, the
same doubles as a brute force, in the compiled kernel and in numpy alike
(files depend on these distances through rate control and the detail layer).
"""

import multiprocessing

import numpy as np
import pytest

import spectralc
from spectralc import _distance, metrics
from spectralc._distance import Grid, point_triangle_sqdist
from spectralc.laplacian import edges as mesh_edges
from spectralc.surface import VertexDeviation

import meshgen
from test_kernels import SAMPLES


def _brute_force(P, V, F):
    """Distance of each point to every triangle, the smallest: no grid, no pruning."""
    d = point_triangle_sqdist(np.repeat(P, len(F), axis=0), V, np.tile(F, (len(P), 1)))
    return np.sqrt(d.reshape(len(P), len(F)).min(axis=1))


def _soup():
    """A small mesh with the awkward cases: a sphere, a flat grid apart, a sliver and collapsed triangles."""
    V, F = meshgen.sphere(2)
    G, H = meshgen.grid(6, 5)
    V = np.concatenate([V, G * 0.5 + [2.0, 0, 0]])
    F = np.concatenate([F, H + len(meshgen.sphere(2)[0])])
    n = len(V)
    V = np.concatenate([V, [[0, 0, 1.5], [0, 0, 1.5], [1e-9, 0, 1.5], [0.5, 0.5, -1.4]]])
    F = np.concatenate([F, [[n, n + 1, n + 2], [n, n, n], [n + 3, n + 3, 0]]])  # sliver, a point, a segment
    return V, F


def _points(V, F, rng):
    """On the surface, near it, at its vertices and edges, and far from it."""
    diag = metrics.bbox_diagonal(V)
    return np.concatenate([metrics.face_samples(V, F, 400) + rng.normal(scale=1e-4 * diag, size=(400, 3)),
                           V, metrics.edge_samples(V, F, 200),
                           rng.uniform(-1, 1, (150, 3)) * diag])


@pytest.fixture
def two_threads(monkeypatch):
    """Searches of more than 50 points split over two threads."""
    monkeypatch.setattr(_distance, "THREADS", 2)
    monkeypatch.setattr(_distance, "THREAD_POINTS", 50)
    monkeypatch.setattr(_distance.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)


@pytest.mark.parametrize("threads", [1, 2])
def test_every_search_is_the_brute_force_bit_for_bit(threads, monkeypatch, two_threads):
    if threads == 1:
        monkeypatch.setattr(_distance, "THREADS", 1)
    assert _distance._threads_for(1000) == threads
    V, F = _soup()
    rng = np.random.default_rng(4)
    P = _points(V, F, rng)
    expected = _brute_force(P, V, F)
    # Hints: the right triangle, a wrong one (a far triangle, which must not be taken for the answer), none.
    nearest = np.argmin(point_triangle_sqdist(np.repeat(P, len(F), axis=0), V, np.tile(F, (len(P), 1)))
                        .reshape(len(P), len(F)), axis=1)
    hints = [None, nearest, rng.integers(0, len(F), len(P)), np.where(rng.random(len(P)) < 0.5, -1, nearest)]
    for in_numpy in (False, True):
        grid = Grid(V, F, in_numpy=in_numpy)
        for hint in hints:
            got = grid.distances(P, hint)
            assert np.array_equal(got, expected), (in_numpy, None if hint is None else hint[:5])


def test_the_kernel_and_numpy_agree_on_a_real_mesh_with_hints(two_threads):
    m = spectralc.read(SAMPLES / "suzanne.obj")
    V, F = m.vertices, m.faces
    rng = np.random.default_rng(5)
    X = V + rng.normal(scale=3e-4 * metrics.bbox_diagonal(V), size=V.shape)
    centroids = X[F].mean(axis=1)
    own = np.arange(len(F))
    results = [Grid(V, F, in_numpy=in_numpy).distances(centroids, hint)
               for in_numpy in (False, True) for hint in (None, own)]
    assert all(np.array_equal(r, results[0]) for r in results[1:])
    assert np.array_equal(results[0][:200], _brute_force(centroids[:200], V, F))


def test_a_hint_count_that_does_not_match_the_points_is_an_error():
    V, F = meshgen.sphere(1)
    with pytest.raises(ValueError, match="3 hints for 2 points"):
        Grid(V, F).distances(V[:2], np.zeros(3, dtype=np.int64))


def _deviation_by_brute_force(reference, faces, test):
    """:class:`VertexDeviation`'s definition, every distance by brute force, at every face side's midpoint."""
    E = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)  # degenerate sides too
    dist = []
    for ours, theirs in ((test, reference), (reference, test)):
        samples = (ours, 0.5 * (ours[E[:, 0]] + ours[E[:, 1]]), ours[faces].mean(axis=1))
        dist.append([_brute_force(s, theirs, faces) for s in samples])
    at_vertices, at_edges, at_faces = (np.maximum(a, b) for a, b in zip(*dist))
    for corner in range(2):
        np.maximum.at(at_vertices, E[:, corner], at_edges)
    for corner in range(3):
        np.maximum.at(at_vertices, faces[:, corner], at_faces)
    return at_vertices


@pytest.mark.parametrize("degenerate", [False, True])
@pytest.mark.parametrize("in_numpy", [False, True])
def test_vertex_deviation_is_its_definition_by_brute_force(in_numpy, degenerate, monkeypatch, two_threads):
    # A vertex no face uses (no hint), a displaced copy and a far one (hints far from the answer).
    V, F = meshgen.with_isolated_vertices(*meshgen.torus(14, 8), count=2)
    if degenerate:  # sides (i, i) have no edge of their own: their midpoint is a vertex, measured as one
        last = int(F.max())  # (last, last) sorts after every edge: no edge slot to point a hint at
        F = np.concatenate([F, [[0, 0, 1], [5, 9, 9], [7, 7, 7], [last, last, last - 1]]])
        assert len(mesh_edges(F)) < len(np.unique(np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0))
    monkeypatch.setattr(_distance, "NUMPY_FACES", len(F) if in_numpy else 0)
    monkeypatch.setattr(_distance._kernels, "compiled", lambda: not in_numpy)
    deviation = VertexDeviation(V, F)
    assert deviation.grid.in_numpy == in_numpy
    rng = np.random.default_rng(6)
    for scale in (1e-3, 0.3):
        test = V + rng.normal(scale=scale, size=V.shape)
        assert np.array_equal(deviation(test), _deviation_by_brute_force(V, F, test)), scale


def test_a_worker_process_searches_on_one_thread(two_threads):
    context = multiprocessing.get_context("fork")
    with context.Pool(1) as pool:
        assert pool.apply(_distance._threads_for, (10**6,)) == 1
    assert _distance._threads_for(10**6) == 2


def test_a_hint_past_the_last_triangle_is_an_error():
    V, F = meshgen.sphere(1)
    with pytest.raises(ValueError, match=f"triangle {len(F)} of {len(F)}"):
        Grid(V, F, in_numpy=False).distances(V[:2], np.array([0, len(F)]))
