"""Banded forms of a patch operator, for the shift-invert solver (:func:`eigenbasis.lowest_sparse_eigenpairs`).

A patch's graph Laplacian, reordered by reverse Cuthill–McKee, is a band
matrix of half-bandwidth ~30 for a 600-vertex patch (22-50 on the 1M-vertex
benchmark's patches). In that form LAPACK's band Cholesky (``dpbtrf``/
``dpbtrs``) factors ``K − σI`` in ~0.2 ms and solves in ~25 us, where
SuperLU took 1.5 ms and 55 us (bench/RESULTS.md): a shift-invert Lanczos
solves about 150 times per patch. The inertia check's ``LDLᵀ`` of the
indefinite ``K − μI`` (no pivoting, which keeps the band and makes it a
congruence) is :func:`negative_pivots`, a kernel (:mod:`spectralc._kernels`).
"""

from __future__ import annotations

import math

import numpy as np

from ._kernels import kernel


def lower_band(K):
    """``K`` reordered by reverse Cuthill–McKee, in LAPACK's lower band storage.

    Parameters
    ----------
    K : (n, n) scipy.sparse matrix
        Symmetric.

    Returns
    -------
    perm : (n,) int array
        The ordering: row ``i`` of the band matrix is row ``perm[i]`` of ``K``.
    band : (b + 1, n) float array, column-major
        ``band[d, j] = K[perm[j + d], perm[j]]`` for ``0 <= d <= b``, the
        half-bandwidth (zeros past the last row).

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> path = sp.diags([[-1.0] * 3, [1.0, 2.0, 2.0, 1.0], [-1.0] * 3], [-1, 0, 1], format="csr")
    >>> perm, band = lower_band(path)
    >>> band.shape, sorted(band[0].tolist())
    ((2, 4), [1.0, 1.0, 2.0, 2.0])
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    K = sp.csr_matrix(K)
    n = K.shape[0]
    perm = reverse_cuthill_mckee(K, symmetric_mode=True).astype(np.int64)
    rank = np.empty(n, dtype=np.int64)
    rank[perm] = np.arange(n)
    entries = K.tocoo()
    rows, cols = rank[entries.row], rank[entries.col]
    lower = rows >= cols
    rows, cols = rows[lower], cols[lower]
    # Column-major, as LAPACK takes it (no copy) and :func:`negative_pivots` walks it.
    band = np.zeros((int((rows - cols).max(initial=0)) + 1, n), order="F")
    band[rows - cols, cols] = entries.data[lower]
    return perm, band


@kernel(size=0, cache=True)
def negative_pivots(band):
    """Negative pivots of the ``LDLᵀ`` (no pivoting) of a symmetric band matrix; -1 on a zero pivot.

    By Sylvester's law of inertia they are its negative eigenvalues. ``band``
    is in :func:`lower_band`'s storage and is overwritten (``L`` below the
    diagonal row, ``D`` on it).

    Examples
    --------
    >>> negative_pivots(np.array([[2.0, -1.0, 2.0], [1.0, 1.0, 0.0]]))  # [[2,1,0],[1,-1,1],[0,1,2]]
    1
    """
    b, n = band.shape[0] - 1, band.shape[1]
    negative = 0
    for j in range(n):
        pivot = band[0, j]
        if pivot == 0.0 or not np.isfinite(pivot):
            return -1
        if pivot < 0.0:
            negative += 1
        m = min(b, n - 1 - j)
        for p in range(1, m + 1):
            band[p, j] /= pivot
        # The trailing window A[j+q, j+p] -= l_p d l_q for 1 <= q <= p <= m.
        for q in range(1, m + 1):
            scaled = band[q, j] * pivot
            for p in range(q, m + 1):
                band[p - q, j + q] -= band[p, j] * scaled
    return negative


@negative_pivots.vectorised
def _negative_pivots_numpy(band):
    """:func:`negative_pivots` with each step's update as one numpy outer product (the same products).

    Columns are eliminated ``b`` at a time in a dense copy of the window they
    update (``2b`` rows and columns), so memory stays ``O(b²)``.
    """
    b, n = band.shape[0] - 1, band.shape[1]
    step = max(b, 1)
    negative = 0
    for j0 in range(0, n, step):
        j1, hi = min(n, j0 + step), min(n, j0 + step + b)  # columns eliminated, rows and columns they update
        rows, cols = np.tril_indices(hi - j0)
        inside = rows - cols <= b
        rows, cols = rows[inside], cols[inside]
        W = np.zeros((hi - j0, hi - j0))
        W[rows, cols] = band[rows - cols, cols + j0]
        for j in range(j1 - j0):
            pivot = float(W[j, j])
            if pivot == 0.0 or not math.isfinite(pivot):
                return -1
            negative += pivot < 0.0
            m = min(b, n - 1 - (j0 + j))
            l = W[j + 1 : j + m + 1, j]
            l /= pivot
            # Upper-triangle entries get products too; only the lower ones are read or kept.
            W[j + 1 : j + m + 1, j + 1 : j + m + 1] -= l[:, None] * (l * pivot)
        band[rows - cols, cols + j0] = W[rows, cols]
    return negative
