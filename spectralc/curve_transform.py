"""The spectral transform of a contour: the 1D Laplacian's eigenbasis by FFT (chapter §1–3).

A contour of ``n`` points needs no eigendecomposition. Its Laplacian is
fixed by ``n`` and whether it is closed, and its eigenvectors are known
in closed form:

* **closed** — the circulant Laplacian of eq. 3, ``L = I − ½(P + Pᵀ)``
  (``P`` the cyclic shift). Its eigenvectors are the real DFT basis and its
  eigenvalues are eq. 9, ``λ_i = 2 sin²(π ⌊i/2⌋ / n)`` for ``i = 1..n``.
  The basis order is the constant vector, then a cosine/sine pair per
  frequency ``f = 1, 2, …`` (indices ``2f`` and ``2f + 1``; they share
  ``λ``), then, for even ``n``, the alternating Nyquist vector alone.
* **open** — ``J(1, 1, 0)`` with ``α = ½``, the same stencil with
  reflecting ends (diagonal ``½`` at both ends). Its eigenvectors are the
  DCT-II basis, ``λ_k = 1 − cos(π k / n)`` for ``k = 0..n−1``, all simple.

Both are half the Kirchhoff Laplacian of the cycle or the path, so the
eigenvalues lie in ``[0, 2]`` and ``(1 − λ/2)^m`` is ``m`` steps of the
chapter's Laplacian smoothing (eq. 8). Every basis is orthonormal, so
coefficients and positions share the Euclidean norm (Parseval), and both
directions run in ``O(n log n)`` with ``scipy.fft``.

Coefficient arrays have one row per basis vector, in the order above
(ascending ``λ``), and one column per coordinate.
"""

from __future__ import annotations

import numpy as np

# scipy is imported inside the functions that use it, so that importing the curve codec
# (which ``decode`` and ``info`` load to tell curves from meshes) does not cost scipy's ~0.2 s.

from .errors import ParameterError


def laplacian(n, closed):
    """The 1D discrete Laplacian of an ``n``-point contour, as a sparse matrix.

    ``(L X)_i = X_i − ½(X_{i−1} + X_{i+1})``, i.e. minus eq. 2's ``δ``.
    Closed: circulant (eq. 3). Open: ``J(1, 1, 0)`` with ``α = ½``, whose
    end rows are ``½ X_0 − ½ X_1``.

    Parameters
    ----------
    n : int
        Number of points (at least 2; a closed contour needs 3).
    closed : bool

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix

    Examples
    --------
    >>> laplacian(4, closed=True).toarray().tolist()[0]
    [1.0, -0.5, 0.0, -0.5]
    >>> laplacian(3, closed=False).toarray().tolist()[0]
    [0.5, -0.5, 0.0]
    """
    import scipy.sparse as sp

    _check_size(n, closed)
    i = np.arange(n)
    if closed:
        rows = np.concatenate([i, i, i])
        cols = np.concatenate([i, (i - 1) % n, (i + 1) % n])
        vals = np.concatenate([np.ones(n), np.full(2 * n, -0.5)])
    else:
        j = np.arange(n - 1)
        diag = np.ones(n)
        diag[[0, -1]] = 0.5
        rows = np.concatenate([i, j, j + 1])
        cols = np.concatenate([i, j + 1, j])
        vals = np.concatenate([diag, np.full(2 * (n - 1), -0.5)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def eigenvalues(n, closed):
    """Eigenvalues of :func:`laplacian` in basis order (ascending).

    Examples
    --------
    >>> eigenvalues(4, closed=True).round(6).tolist()      # eq. 9
    [0.0, 1.0, 1.0, 2.0]
    >>> eigenvalues(2, closed=False).round(6).tolist()
    [0.0, 1.0]
    """
    _check_size(n, closed)
    if closed:
        return 2.0 * np.sin(np.pi * frequencies(n) / n) ** 2
    return 1.0 - np.cos(np.pi * np.arange(n) / n)


def frequencies(n):
    """Frequency ``⌊i/2⌋`` of each basis vector of a closed contour (``i`` 1-based).

    Examples
    --------
    >>> frequencies(6).tolist()
    [0, 1, 1, 2, 2, 3]
    """
    return np.arange(1, n + 1) // 2


def analyse(X, closed):
    """Spectral coefficients of a contour's coordinates: ``Eᵀ X`` (eqs. 5–6), by FFT.

    Parameters
    ----------
    X : (n, d) float array
        Coordinates in contour order.
    closed : bool

    Returns
    -------
    (n, d) float array
        Coefficients in basis order (see the module docstring).

    Examples
    --------
    >>> X = np.random.default_rng(0).normal(size=(7, 2))
    >>> np.allclose(synthesise(analyse(X, True), True), X)
    True
    """
    import scipy.fft

    X = np.asarray(X, dtype=np.float64)
    n = len(X)
    _check_size(n, closed)
    if not closed:
        return scipy.fft.dct(X, type=2, norm="ortho", axis=0)
    c = scipy.fft.rfft(X, axis=0, norm="ortho")
    C = np.empty_like(X)
    C[0] = c[0].real
    pairs = (n - 1) // 2
    # <x, √(2/n) cos> = √2 Re c_f and <x, √(2/n) sin> = −√2 Im c_f for ortho-normed c_f.
    C[1 : 2 * pairs + 1 : 2] = np.sqrt(2.0) * c[1 : pairs + 1].real
    C[2 : 2 * pairs + 2 : 2] = -np.sqrt(2.0) * c[1 : pairs + 1].imag
    if n % 2 == 0:
        C[n - 1] = c[n // 2].real
    return C


def synthesise(C, closed):
    """Positions from spectral coefficients: ``E C`` (eq. 7), the inverse of :func:`analyse`.

    Parameters
    ----------
    C : (n, d) float array
        Coefficients in basis order; rows past a truncation may be zero.
    closed : bool

    Returns
    -------
    (n, d) float array
    """
    import scipy.fft

    C = np.asarray(C, dtype=np.float64)
    n = len(C)
    _check_size(n, closed)
    if not closed:
        return scipy.fft.idct(C, type=2, norm="ortho", axis=0)
    c = np.zeros((n // 2 + 1,) + C.shape[1:], dtype=np.complex128)
    c[0] = C[0]
    pairs = (n - 1) // 2
    c[1 : pairs + 1] = (C[1 : 2 * pairs + 1 : 2] - 1j * C[2 : 2 * pairs + 2 : 2]) / np.sqrt(2.0)
    if n % 2 == 0:
        c[n // 2] = C[n - 1]
    return scipy.fft.irfft(c, n=n, axis=0, norm="ortho")


def pair_aligned(count, n, closed):
    """The smallest count ``>= count`` that cuts no cosine/sine pair (a closed contour's eigenspace).

    Examples
    --------
    >>> pair_aligned(4, 9, closed=True), pair_aligned(5, 9, closed=True), pair_aligned(4, 9, closed=False)
    (5, 5, 4)
    """
    count = int(min(max(int(count), 1), n))
    if closed and count < n and count % 2 == 0:
        count += 1
    return min(count, n)


def pair_gains(gains, closed):
    """Give both members of every cosine/sine pair the gain of its first member.

    A filter that depends on the index (a lowpass cut, an enhanced band)
    could otherwise split an eigenspace, and the result would depend on the
    contour's starting point. Gains that depend on ``λ`` alone are unchanged.
    """
    gains = np.array(gains, dtype=np.float64)
    if closed:
        n = len(gains)
        pairs = (n - 1) // 2
        gains[2 : 2 * pairs + 2 : 2] = gains[1 : 2 * pairs + 1 : 2]
    return gains


def apply_gains(X, closed, gains):
    """``E diag(gains) Eᵀ X``: filter a contour's coordinates (eq. 8 with any ``f``).

    Parameters
    ----------
    X : (n, d) float array
    closed : bool
    gains : (n,) float array
        One gain per basis vector, in basis order.

    Returns
    -------
    (n, d) float array
    """
    C = analyse(X, closed)
    return synthesise(C * np.asarray(gains, dtype=np.float64)[:, None], closed)


def _check_size(n, closed):
    smallest = 3 if closed else 2
    if int(n) < smallest:
        raise ParameterError(f"a{' closed' if closed else 'n open'} contour needs at least {smallest} points, got {n}")
