"""The band form of a patch operator and the inertia count of the shift-invert solver (:mod:`spectralc._band`)."""

import numpy as np
import pytest
import scipy.sparse as sp

from spectralc import _band, laplacian

import meshgen


def _patch_laplacian(V, F):
    K, _ = laplacian.graph_operator_pair("kirchhoff", laplacian.edges(F), len(V))
    return sp.csr_matrix(K)


MATRICES = {
    "grid": _patch_laplacian(*meshgen.grid(20, 15)),
    "sphere": _patch_laplacian(*meshgen.sphere(2)),  # closed: no ordering gives a narrow band
    "components": _patch_laplacian(*meshgen.components()),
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
