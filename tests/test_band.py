"""The band form of a patch operator and the inertia count of the shift-invert solver (:mod:`spectralc._band`)."""

import numpy as np
import pytest
import scipy.sparse as sp

from spectralc import _band, laplacian

import meshgen


def _graph_laplacian(V, F):
    return laplacian.kirchhoff_laplacian(F, len(V))


MATRICES = {
    "grid": _graph_laplacian(*meshgen.grid(20, 15)),
    "sphere": _graph_laplacian(*meshgen.sphere(2)),  # closed: no ordering gives a narrow band
    "components": _graph_laplacian(*meshgen.components()),
}


def _dense_band(band, perm):
    """The band storage back as a dense symmetric matrix, in K's order."""
    b, n = band.shape[0] - 1, band.shape[1]
    A = np.zeros((n, n))
    for d in range(b + 1):
        j = np.arange(n - d)
        A[j + d, j] = band[d, : n - d]
        A[j, j + d] = band[d, : n - d]
    out = np.empty_like(A)
    out[np.ix_(perm, perm)] = A
    return out


@pytest.mark.parametrize("name", MATRICES)
def test_the_band_form_is_the_reordered_matrix(name):
    K = MATRICES[name]
    perm, band = _band.lower_band(K)
    assert np.array_equal(np.sort(perm), np.arange(K.shape[0]))
    assert band.flags.f_contiguous
    assert np.array_equal(_dense_band(band, perm), K.toarray())
    # Reverse Cuthill-McKee narrows the band well below the matrix (the grid's rows are 15 long).
    assert band.shape[0] - 1 < K.shape[0] // 3


@pytest.mark.parametrize("name", MATRICES)
def test_the_negative_pivots_count_the_eigenvalues_below_the_shift(name):
    K = MATRICES[name]
    lam = np.linalg.eigvalsh(K.toarray())
    perm, band = _band.lower_band(K)
    # Shifts between eigenvalues (midpoints of distinct gaps) and below the spectrum.
    distinct = np.unique(np.round(lam, 9))
    shifts = np.concatenate([[-0.5], (distinct[:-1] + distinct[1:])[:: max(1, len(distinct) // 12)] / 2])
    for mu in shifts:
        shifted = band.copy(order="F")
        shifted[0] -= mu
        assert _band.negative_pivots(shifted) == np.count_nonzero(lam < mu), mu


def test_a_zero_pivot_is_reported_not_counted():
    # The path graph's Laplacian has λ = 0: with no shift, the last pivot of its LDLᵀ is exactly zero.
    path = sp.diags([[-1.0] * 5, [1.0] + [2.0] * 4 + [1.0], [-1.0] * 5], [-1, 0, 1], format="csr")
    _, band = _band.lower_band(path)
    assert _band.negative_pivots(band) == -1
    nan = np.array([[1.0, np.nan], [0.0, 0.0]], order="F")
    assert _band.negative_pivots(nan) == -1


def capped_cylinder(ring, rows):
    """A tube of ``rows`` rings of ``ring`` vertices, each end closed by a fan around one hub (a CAD-like cap)."""
    idx = lambda r, i: r * ring + i % ring
    F = [[idx(r, i), idx(r + 1, i), idx(r + 1, i + 1)] for r in range(rows - 1) for i in range(ring)]
    F += [[idx(r, i), idx(r + 1, i + 1), idx(r, i + 1)] for r in range(rows - 1) for i in range(ring)]
    F += [[rows * ring + 1, idx(0, i + 1), idx(0, i)] for i in range(ring)]
    F += [[rows * ring, idx(rows - 1, i), idx(rows - 1, i + 1)] for i in range(ring)]
    return np.array(F)


def test_a_band_too_wide_to_pay_is_left_to_the_dense_route(monkeypatch):
    import scipy.sparse.linalg as spla

    from spectralc import eigenbasis, transform

    F = capped_cylinder(300, 2)  # two hubs of valence 300: no ordering narrows the band
    E, n = laplacian.edges(F), int(F.max()) + 1
    K = laplacian.kirchhoff_laplacian(F, n)
    _, band = _band.lower_band(K)
    assert band.shape[0] - 1 > eigenbasis.SHIFT_INVERT_MAX_BAND * n

    def no_lanczos(*args, **kwargs):
        raise AssertionError("a wide band went to shift-invert Lanczos")

    monkeypatch.setattr(spla, "eigsh", no_lanczos)
    assert eigenbasis.lowest_sparse_eigenpairs(K, 30, 4.0 * 301) is None
    dense, _, scale = transform.patch_operator("kirchhoff", E, n)
    bounds = eigenbasis.eigenvalue_clusters(np.linalg.eigvalsh(dense), scale)
    k = int(bounds[bounds <= 10][-1])  # the symmetric tube's eigenvalues come in pairs: k must end a cluster
    X, _ = transform.synthesise_patch("kirchhoff", E, n, np.ones((k, 3)), {}, lowest_pairs=True)
    X0, _ = transform.synthesise_patch("kirchhoff", E, n, np.ones((k, 3)), {}, lowest_pairs=False)
    assert np.abs(X - X0).max() < 1e-11
