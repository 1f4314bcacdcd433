"""Laplacian eigenbases: dense and sparse solvers, and a canonical (reproducible) basis.

A codec's decoder must rebuild *exactly* the basis its encoder used, from the
connectivity alone, on another machine and another BLAS. Eigenvectors are
defined only up to sign, and up to a rotation inside the subspace of a
repeated (or nearly repeated) eigenvalue; :func:`canonical_basis` removes both
freedoms with fixed pseudo-random probe vectors, and reports its margins so an
encoder can record the few cases where round-off could tip a decision.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import SpectralcError

# Eigenvalues closer than this (relative to the largest in the patch) are one
# cluster: their eigenvectors mix under round-off, so only their span is stable.
CLUSTER_RTOL = 1e-7
# A probe projection smaller than this (relative) could change sign under
# round-off (~1e-13 here); the encoder then stores which probe set to use.
SAFE_MARGIN = 1e-4


def dense_eigenpairs(L, M=None, k=None):
    """Lowest eigenpairs of a symmetric operator with a dense LAPACK solver.

    Solves ``L e = λ e`` or, with a mass matrix, ``L e = λ M e`` (eigenvectors
    then orthonormal in the ``M`` inner product: ``EᵀME = I``).

    Parameters
    ----------
    L : (n, n) array or sparse matrix, symmetric
    M : (n, n) array or sparse matrix, optional
        Symmetric positive definite (a diagonal mass matrix in practice).
    k : int, optional
        Number of eigenpairs, lowest first; all of them when omitted.

    Returns
    -------
    lam : (k,) float array, ascending
    E : (n, k) float array

    Examples
    --------
    >>> from spectralc.laplacian import kirchhoff_laplacian
    >>> lam, E = dense_eigenpairs(kirchhoff_laplacian(np.array([[0, 1, 2]]), 3))
    >>> np.round(lam, 12).tolist()
    [0.0, 3.0, 3.0]
    """
    A = L.toarray() if sp.issparse(L) else np.asarray(L, dtype=np.float64)
    B = None
    if M is not None:
        B = M.toarray() if sp.issparse(M) else np.asarray(M, dtype=np.float64)
    n = A.shape[0]
    if k is None or k >= n:
        lam, E = sla.eigh(A, B, driver="evd" if B is None else "gvd", check_finite=False)
    else:
        lam, E = sla.eigh(A, B, subset_by_index=[0, max(int(k), 1) - 1], check_finite=False)
    return lam, E


def sparse_lowest_eigenpairs(L, k, M=None, sigma=None):
    """Lowest ``k`` eigenpairs of a large sparse symmetric operator (shift-invert Lanczos).

    Parameters
    ----------
    L : (n, n) sparse matrix, symmetric positive semi-definite
    k : int
    M : (n, n) sparse matrix, optional
        Mass matrix of the generalised problem.
    sigma : float, optional
        Shift, slightly below the spectrum's bottom; defaults to a small
        negative multiple of the operator's scale so that ``L - σM`` is
        positive definite (the zero eigenvalue makes ``σ = 0`` singular).

    Returns
    -------
    lam : (k,) float array, ascending
    E : (n, k) float array
    """
    n = L.shape[0]
    if k >= n - 1:
        return dense_eigenpairs(L, M, k)
    if sigma is None:
        scale = abs(L.diagonal()).max() if n else 1.0
        if M is not None:
            scale /= max(abs(M.diagonal()).max(), 1e-300)
        sigma = -1e-6 * scale
    lam, E = spla.eigsh(L.tocsc(), k=int(k), M=None if M is None else M.tocsc(), sigma=sigma, which="LM")
    order = np.argsort(lam)
    return lam[order], E[:, order]
