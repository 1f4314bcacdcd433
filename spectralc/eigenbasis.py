"""Laplacian eigenbases: dense and sparse solvers, and a canonical (reproducible) basis.

A codec's decoder must rebuild *exactly* the basis its encoder used, from the
connectivity alone, on another machine and another BLAS. Eigenvectors are
defined only up to sign, and up to a rotation inside the subspace of a
repeated (or nearly repeated) eigenvalue; :func:`canonical_basis` removes both
freedoms with fixed pseudo-random probe vectors, and reports its margins so an
encoder can record the few cases where round-off could tip a decision.
"""

from __future__ import annotations

import ctypes
import functools

import numpy as np

# scipy is imported inside the functions that use it, so that importing the codec
# (``spectralc encode --help``, ``info``) does not cost scipy's ~0.2 s.

from . import _band
from .errors import ContainerError, InternalError, ParameterError

# Eigenvalues closer than this (relative to the largest in the patch) are one
# cluster: their eigenvectors mix under round-off, so only their span is stable.
CLUSTER_RTOL = 1e-7
# A probe projection smaller than this (relative) could change sign under
# round-off (~1e-13 here); the encoder then stores which probe set to use.
SAFE_MARGIN = 1e-6

#: Optional section (format version 3) by which a file lets its decoder solve
#: low-rate patches for their kept pairs only (:func:`lowest_pairs_patches`).
SOLVER_TAG = "SOLV"
#: Such patches keep at most this many 256ths of their coefficients: MRRR for
#: the lowest pairs beat divide and conquer for all of them up to ~18 % kept
#: on horse's 600-vertex patches (0.29x the time at 5 %, 0.61x at 10 %).
LOWEST_PAIRS_MAX_256THS = 38
#: How far that route's decoded positions may be from the default route's,
#: relative to the bbox diagonal (round-off; the tests hold it to this).
LOWEST_PAIRS_TOLERANCE = 1e-11
#: The encoder writes the section only when the patches it covers hold at
#: least this many vertices: below that it saves milliseconds and costs 13 bytes.
LOWEST_PAIRS_MIN_VERTICES = 10_000
#: A lowest-pairs patch wanting at most this many pairs is solved by
#: shift-invert Lanczos on the sparse operator (:func:`lowest_sparse_eigenpairs`)
#: instead of dsytrd + MRRR: 0.66-0.75x their time for 42-71 pairs of 600, but
#: 1.44x for 112 (bench/RESULTS.md), where ARPACK's reorthogonalisation grows.
SHIFT_INVERT_MAX_PAIRS = 80
#: The shift, below the spectrum, relative to the spectrum bound: ``σ = −1e-3 · scale``
#: keeps ``K − σI`` positive definite (``λ₀ = 0``) and the lowest pairs far apart after inversion.
SHIFT_INVERT_SHIFT = 1e-3
#: At least this many Lanczos vectors beyond the pairs wanted (:func:`shift_invert_basis_size`).
SHIFT_INVERT_EXTRA_VECTORS = 20
#: The shift-invert route takes a patch whose band (reverse Cuthill–McKee, :func:`_band.lower_band`) is at
#: most this fraction of its vertices wide; a wider one solves like a dense matrix, which the dense route does
#: as fast (a 602-vertex capped cylinder with a 591-wide band: 66 ms by band factors, 33 by SuperLU's).
SHIFT_INVERT_MAX_BAND = 0.25
#: Probe seed of the Lanczos start vector (fixed: the same start gives the same answer).
SHIFT_INVERT_SEED = 3
#: The inertia check counts the eigenvalues below the ``k``-th plus this times the
#: spectrum bound (a tenth of :data:`CLUSTER_RTOL`, so one the cluster rule would join is seen).
INERTIA_MARGIN = 1e-8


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
    import scipy.linalg as sla

    # A sparse matrix has toarray(); a dense patch operator needs no scipy.sparse import to tell.
    A = L.toarray() if hasattr(L, "toarray") else np.asarray(L, dtype=np.float64)
    B = None
    if M is not None:
        B = M.toarray() if hasattr(M, "toarray") else np.asarray(M, dtype=np.float64)
    n = A.shape[0]
    if k is None or k >= n:
        lam, E = sla.eigh(A, B, driver="evd" if B is None else "gvd", check_finite=False)
    else:
        lam, E = sla.eigh(A, B, subset_by_index=[0, max(int(k), 1) - 1], check_finite=False)
    return lam, E


@functools.lru_cache(maxsize=None)
def _dstedc():
    """LAPACK's ``dstedc`` (tridiagonal divide and conquer), which ``scipy.linalg.lapack`` does not wrap.

    It is the solver inside ``eigh(driver="evd")``; ``scipy.linalg.cython_lapack``
    exports it, and ctypes calls it through that capsule.
    """
    import scipy.linalg.cython_lapack as cython_lapack

    capsule = cython_lapack.__pyx_capi__["dstedc"]
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    get_pointer.restype, get_pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    address = get_pointer(capsule, get_name(capsule))
    dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    return ctypes.CFUNCTYPE(None, ctypes.c_char_p, ip, dp, dp, dp, ip, dp, ip, ip, ip, ip)(address)


def tridiagonal_eigenpairs(d, e):
    """All eigenpairs of the symmetric tridiagonal matrix with diagonal ``d`` and off-diagonal ``e``.

    LAPACK divide and conquer (``dstedc``), the same routine and results as
    the tridiagonal step of ``scipy.linalg.eigh(driver="evd")``.

    Returns
    -------
    lam : (n,) float array, ascending
    Z : (n, n) float array, orthonormal eigenvectors (Fortran order)

    Examples
    --------
    >>> lam, Z = tridiagonal_eigenpairs(np.array([2.0, 2.0]), np.array([-1.0]))
    >>> np.round(lam, 12).tolist()
    [1.0, 3.0]
    """
    n = len(d)
    lam = np.array(d, dtype=np.float64, copy=True)
    off = np.zeros(max(n, 1), dtype=np.float64)
    off[: n - 1] = e
    Z = np.zeros((n, n), dtype=np.float64, order="F")
    if n == 0:
        return lam, Z
    lwork, liwork = 1 + 4 * n + n * n, 3 + 5 * n
    work = np.empty(lwork)
    iwork = np.empty(liwork, dtype=np.intc)
    info = ctypes.c_int(0)
    dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)

    def ref(x):
        return ctypes.byref(ctypes.c_int(x))

    _dstedc()(b"I", ref(n), lam.ctypes.data_as(dp), off.ctypes.data_as(dp), Z.ctypes.data_as(dp), ref(n),
              work.ctypes.data_as(dp), ref(lwork), iwork.ctypes.data_as(ip), ref(liwork), ctypes.byref(info))
    if info.value:
        raise InternalError(f"dstedc failed (info {info.value})")
    return lam, Z


def lowest_tridiagonal_eigenpairs(d, e, k):
    """The lowest ``k`` eigenpairs of a symmetric tridiagonal matrix, by MRRR (LAPACK ``dstemr``).

    O(n·k) instead of divide and conquer's O(n²) and more for all pairs:
    on 600-vertex patches 0.3x :func:`tridiagonal_eigenpairs`' time for 5 %
    of the pairs, 0.6x for 10 %, break-even near 18 %. Its vectors differ
    from divide and conquer's by round-off (~1e-13), so a decoder uses it
    only where the file says so (:data:`SOLVER_TAG`).

    Returns
    -------
    lam : (k,) float array, ascending
    Z : (n, k) float array, orthonormal eigenvectors

    Examples
    --------
    >>> lam, Z = lowest_tridiagonal_eigenpairs(np.array([2.0, 2.0, 2.0]), np.array([-1.0, -1.0]), 2)
    >>> np.round(lam, 12).tolist(), Z.shape
    ([0.585786437627, 2.0], (3, 2))
    """
    n, k = len(d), int(k)
    if not 1 <= k <= n:
        raise InternalError(f"asked for {k} of {n} eigenpairs")
    import scipy.linalg.lapack as lapack

    d = np.array(d, dtype=np.float64)
    off = np.zeros(n, dtype=np.float64)  # dstemr wants length n
    off[: n - 1] = e
    lwork, liwork, info = lapack.dstemr_lwork(d, off, 2, 0.0, 0.0, 1, k, compute_v=1)
    if info:
        raise InternalError(f"dstemr workspace query failed (info {info})")
    m, lam, Z, info = lapack.dstemr(d, off, 2, 0.0, 0.0, 1, k, compute_v=1, lwork=lwork, liwork=liwork)
    if info or m != k:
        raise InternalError(f"dstemr failed (info {info}, {m} of {k} pairs)")
    return lam[:k], Z[:, :k]


def lowest_sparse_eigenpairs(K, k, scale):
    """The lowest ``k`` eigenpairs of a sparse symmetric positive semi-definite matrix, or None.

    Shift-invert Lanczos (ARPACK, ``eigsh``) on a band Cholesky of ``K − σI``
    (reverse Cuthill–McKee order, :func:`_band.lower_band`) with
    ``σ = −`` :data:`SHIFT_INVERT_SHIFT` ``· scale``, started from a fixed
    probe vector (so the result is deterministic), to machine precision.
    Lanczos may miss an eigenvalue (a start vector without a component in
    its eigenspace, a multiple eigenvalue), so the answer is checked by
    Sylvester's law of inertia: the band LDLᵀ of ``K − μI`` without pivoting
    (:func:`_band.negative_pivots`) just above the ``k``-th eigenvalue must
    have exactly ``k`` negative pivots. When it has not, or ARPACK does not
    converge, or the band is wider than :data:`SHIFT_INVERT_MAX_BAND` of the
    matrix, the answer is None and the caller solves densely.

    On the 1M-vertex benchmark's 600-vertex patches keeping ~10 % it took
    0.7x the time of ``dsytrd`` + MRRR with SuperLU's factors, less in the
    band form (bench/RESULTS.md); its vectors differ from MRRR's by
    round-off, as MRRR's differ from divide and conquer's.

    Parameters
    ----------
    K : (n, n) scipy.sparse matrix
    k : int
        Pairs wanted, ``1 <= k < n - 1``.
    scale : float
        A bound on the spectrum (:func:`transform.patch_operator`'s).

    Returns
    -------
    (lam, E) with lam (k,) ascending and E (n, k) orthonormal, or None

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> path = sp.diags([[-1.0] * 9, [1.0] + [2.0] * 8 + [1.0], [-1.0] * 9], [-1, 0, 1])
    >>> lam, E = lowest_sparse_eigenpairs(path, 3, 4.0)
    >>> np.round(lam, 12).tolist()[0], E.shape
    (0.0, (10, 3))
    """
    import scipy.sparse.linalg as spla
    from scipy.linalg import lapack

    n, k = K.shape[0], int(k)
    if not 1 <= k < n - 1:
        raise InternalError(f"asked for {k} of {n} eigenpairs by shift-invert")
    perm, band = _band.lower_band(K)  # why the band form: :mod:`_band`
    if band.shape[0] - 1 > SHIFT_INVERT_MAX_BAND * n:
        return None
    sigma = -SHIFT_INVERT_SHIFT * scale
    shifted = band.copy(order="F")
    shifted[0] -= sigma
    factor, info = lapack.dpbtrf(shifted, lower=1)
    if info != 0:  # not positive definite: not a Laplacian's K − σI
        return None
    inverse = spla.LinearOperator((n, n), matvec=lambda x: lapack.dpbtrs(factor, x, lower=1)[0], dtype=np.float64)
    try:
        # In shift-invert mode ARPACK applies OPinv only (K gives the shape): it runs in the band order.
        lam, Y = spla.eigsh(K, k=k, sigma=sigma, which="LM", OPinv=inverse, tol=0,
                            ncv=shift_invert_basis_size(k, n), v0=probe_vectors(n, 1, SHIFT_INVERT_SEED)[perm, 0])
    except spla.ArpackError:  # includes ArpackNoConvergence
        return None
    order = np.argsort(lam)
    lam = lam[order]
    E = np.empty((n, k))
    E[perm] = Y[:, order]
    # Exactly k eigenvalues below mu, or some were missed (or mu met the next one: solve densely).
    mu = lam[-1] + INERTIA_MARGIN * scale
    band[0] -= mu
    if _band.negative_pivots(band) != k:
        return None
    return lam, E


def shift_invert_basis_size(k, n):
    """Lanczos vectors ARPACK keeps for ``k`` shift-inverted pairs of ``n``: ``k + max(20, k // 3)``.

    ARPACK's default, ``2k + 1``, makes every restart reorthogonalise twice
    as many vectors; on the 1M-vertex benchmark's 600-vertex patches wanting
    40-80 pairs this basis took 0.8x the default's time for the same pairs
    (eigenvalues within 7e-15, bench/RESULTS.md).

    Examples
    --------
    >>> shift_invert_basis_size(60, 600), shift_invert_basis_size(5, 600), shift_invert_basis_size(5, 12)
    (80, 25, 11)
    """
    return int(min(n - 1, k + max(SHIFT_INVERT_EXTRA_VECTORS, k // 3)))


def lowest_pairs_patches(counts, sizes, limit=LOWEST_PAIRS_MAX_256THS):
    """Which patches a decoder may solve for their kept pairs only: ``256·k <= limit·n`` (bool array).

    Examples
    --------
    >>> lowest_pairs_patches([10, 200], [600, 600]).tolist()
    [True, False]
    """
    return 256 * np.asarray(counts, dtype=np.int64) <= int(limit) * np.asarray(sizes, dtype=np.int64)


def solver_section(kind, counts, sizes):
    """The ``SOLV`` payload for these kept counts, or None when the file is better without it.

    One byte: :data:`LOWEST_PAIRS_MAX_256THS`. Kirchhoff patches only (the
    Tutte operator's generalised problem has no tridiagonal route here).
    """
    chosen = lowest_pairs_patches(counts, sizes)
    if kind != "kirchhoff" or int(np.asarray(sizes)[chosen].sum()) < LOWEST_PAIRS_MIN_VERTICES:
        return None
    return bytes([LOWEST_PAIRS_MAX_256THS])


def unpack_solver_section(payload):
    """The 256ths limit a ``SOLV`` payload sets (0, no patch, when the file has none)."""
    if payload is None:
        return 0
    if len(payload) != 1 or payload[0] >= 256:
        raise ContainerError("SOLV section must be one byte")
    return payload[0]


class Tridiagonalisation:
    """``A = Q T Qᵀ`` of a dense symmetric matrix (LAPACK ``dsytrd``), with ``Q`` kept as reflectors.

    The eigenvectors of ``A`` are ``Q Z`` for those ``Z`` of ``T``. A decoder
    needs ``Q`` applied to a few vectors only (coefficients and probes), which
    costs O(n²) per vector instead of the O(n³) of forming ``Q Z``.

    Examples
    --------
    >>> A = np.array([[2.0, -1, -1], [-1, 2, -1], [-1, -1, 2]])
    >>> t = Tridiagonalisation(A)
    >>> lam, Z = tridiagonal_eigenpairs(t.d, t.e)
    >>> E = t.apply(Z)
    >>> bool(np.allclose(A @ E, E * lam))
    True
    """

    def __init__(self, A):
        import scipy.linalg.lapack as lapack

        A = np.asarray(A, dtype=np.float64)
        n = A.shape[0]
        lwork = int(lapack.dsytrd_lwork(n, lower=1)[0]) if n > 1 else 1
        self.reflectors, self.d, self.e, self.tau, info = lapack.dsytrd(A, lower=1, lwork=max(lwork, 1))
        if info:
            raise InternalError(f"dsytrd failed (info {info})")
        self.n = n

    def _multiply(self, C, trans):
        import scipy.linalg.lapack as lapack

        C = np.array(C, dtype=np.float64, order="F", copy=True)
        if self.n < 2 or C.shape[1] == 0:
            return C
        H = self.reflectors[1:, :-1]
        lwork = max(1, C.shape[1]) * 64
        C[1:], _, info = lapack.dormqr(b"L", trans, H, self.tau, C[1:], lwork=lwork, overwrite_c=1)
        if info:
            raise InternalError(f"dormqr failed (info {info})")
        return C

    def apply(self, C):
        """``Q C`` for an ``(n, m)`` array."""
        return self._multiply(C, b"N")

    def apply_transpose(self, C):
        """``Qᵀ C`` for an ``(n, m)`` array."""
        return self._multiply(C, b"T")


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
    import scipy.sparse.linalg as spla  # ARPACK: the big-mesh filters need it, the codec does not

    n = L.shape[0]
    if k >= n - 1:
        return dense_eigenpairs(L, M, k)
    if sigma is None:
        scale = abs(L.diagonal()).max() if n else 1.0
        if M is not None:
            scale /= max(abs(M.diagonal()).max(), 1e-300)
        sigma = -1e-6 * scale
    # ARPACK's default basis of 2k+1 Lanczos vectors makes each restart cost
    # O(n·(2k)²); about 4k/3 vectors and a 1e-10 tolerance (far below what a
    # filter can show) measured 19 s instead of 24 s for k = 300 on horse.
    ncv = min(n - 1, int(k) + max(100, int(k) // 3))
    lam, E = spla.eigsh(L.tocsc(), k=int(k), M=None if M is None else M.tocsc(), sigma=sigma, which="LM",
                        ncv=ncv, tol=1e-10)
    order = np.argsort(lam)
    return lam[order], E[:, order]


def _splitmix64(x):
    """SplitMix64 finaliser on uint64 arrays: a fixed, platform-independent hash."""
    # In place after the first sum (uint64 arithmetic wraps): one buffer instead of six, which took
    # the 1M-vertex checksum probes from 0.09 to 0.06 s.
    x = np.asarray(x, dtype=np.uint64) + np.uint64(0x9E3779B97F4A7C15)
    x ^= x >> np.uint64(30)
    x *= np.uint64(0xBF58476D1CE4E5B9)
    x ^= x >> np.uint64(27)
    x *= np.uint64(0x94D049BB133111EB)
    x ^= x >> np.uint64(31)
    return x


def probe_vectors(n, m, seed=0):
    """``m`` fixed pseudo-random probe vectors of length ``n`` with entries in [-1, 1).

    They depend only on ``(n, m, seed)`` through integer hashing, so encoder
    and decoder (any machine, any numpy) get bit-identical probes.

    Returns
    -------
    (n, m) float64 array
    """
    with np.errstate(over="ignore"):
        j = np.arange(n, dtype=np.uint64)[:, None]
        c = np.arange(m, dtype=np.uint64)[None, :]
        # The column's and the seed's terms first: one (n, m) sum (uint64 addition wraps, so the order is free).
        key = j * np.uint64(0x100000001B3) + (c * np.uint64(0x1000193) + np.uint64(seed) * np.uint64(0x5851F42D4C957F2D))
        h = _splitmix64(key)
    h >>= np.uint64(11)
    out = h.astype(np.float64)
    out *= 2.0 / 2.0**53
    out -= 1.0
    return out


def eigenvalue_clusters(lam, scale, rtol=CLUSTER_RTOL):
    """Split ascending eigenvalues into runs whose consecutive gaps are below ``rtol·scale``.

    ``scale`` must be a bound on the spectrum known to encoder and decoder
    alike (e.g. twice the maximum degree for a Kirchhoff Laplacian), not the
    largest *computed* eigenvalue, which depends on how many were computed.

    Returns
    -------
    (c + 1,) int array
        Cluster boundaries: cluster ``i`` is ``lam[b[i]:b[i+1]]``.

    Examples
    --------
    >>> eigenvalue_clusters(np.array([0.0, 1.0, 1.0, 2.0]), 2.0).tolist()
    [0, 1, 3, 4]
    """
    lam = np.asarray(lam, dtype=np.float64)
    if lam.size == 0:
        return np.zeros(1, dtype=np.int64)
    tol = rtol * scale
    cuts = np.flatnonzero(np.diff(lam) > tol) + 1
    return np.concatenate([[0], cuts, [lam.size]]).astype(np.int64)


def canonical_basis(lam, E, k, scale, seeds=None, M=None, to_coordinates=None):
    """Canonical eigenbasis of the lowest ``k`` eigenpairs, independent of the solver's choices.

    Inside each cluster of (nearly) equal eigenvalues the basis is the
    Gram–Schmidt orthonormalisation of fixed probe vectors projected on the
    cluster's eigenspace: that projection depends on the subspace only, not
    on the basis the solver returned, and a positive diagonal in the QR
    factor fixes every sign. A simple eigenvector is signed so that its
    product with the first probe is positive.

    Parameters
    ----------
    lam : (n_computed,) float array, ascending
        Must extend past ``k`` far enough to see whether ``k`` cuts a cluster
        (pass all computed eigenvalues).
    E : (n, n_computed) float array
        Eigenvectors, orthonormal (``M``-orthonormal when ``M`` is given).
    k : int
        Number of basis vectors wanted; must sit on a cluster boundary (see
        :func:`cluster_aligned_count`).
    scale : float
        Spectrum bound for :func:`eigenvalue_clusters`.
    seeds : dict {cluster_start: seed}, optional
        Probe-set overrides recorded by an encoder for low-margin clusters.
    M : (n, n) sparse or dense matrix, optional
        Mass matrix of a generalised problem.
    to_coordinates : callable, optional
        When ``E`` holds eigenvectors in other orthonormal coordinates
        (``Qᵀe`` for a :class:`Tridiagonalisation`), the map ``G ↦ QᵀG`` of
        probe vectors into them; ``B`` is then in those coordinates too, and
        ``Q B`` is the canonical basis.

    Returns
    -------
    B : (n, k) float array
        The canonical basis.
    margins : (n_clusters,) float array
        Per cluster (within the first ``k``), the smallest normalised pivot;
        below :data:`SAFE_MARGIN` round-off might change the result.
    starts : (n_clusters,) int array
        First index of each cluster.

    Examples
    --------
    >>> from spectralc.laplacian import kirchhoff_laplacian
    >>> lam, E = dense_eigenpairs(kirchhoff_laplacian(np.array([[0, 1, 2]]), 3))
    >>> B, margins, starts = canonical_basis(lam, E, 3, scale=4.0)
    >>> starts.tolist(), bool(np.allclose(B.T @ B, np.eye(3)))
    ([0, 1], True)
    """
    seeds = seeds or {}
    n = E.shape[0]
    bounds = eigenvalue_clusters(lam, scale)
    bounds = bounds[bounds <= k]
    if bounds[-1] != k:
        raise InternalError("basis size cuts an eigenvalue cluster")
    starts, sizes = bounds[:-1], np.diff(bounds)
    B = np.array(E[:, :k], dtype=np.float64, copy=True)
    margins = np.ones(len(starts))
    inner = (lambda A: M @ A) if M is not None else (lambda A: A)
    mapped = to_coordinates or (lambda G: G)

    # Simple eigenvectors with the default probe: one matrix product for all.
    simple = np.flatnonzero((sizes == 1) & ~np.isin(starts, list(seeds)))
    if simple.size:
        g = probe_vectors(n, 1, 0)
        cols = starts[simple]
        dots = (inner(B[:, cols]).T @ mapped(g)).ravel() / np.linalg.norm(g)
        B[:, cols] *= np.where(dots < 0, -1.0, 1.0)
        margins[simple] = np.abs(dots)

    for c in np.flatnonzero((sizes > 1) | np.isin(starts, list(seeds))):
        a, m = starts[c], sizes[c]
        B[:, a : a + m], margins[c] = cluster_basis(E[:, a : a + m], seeds.get(int(a), 0), M, to_coordinates)
    return B, margins, starts


def cluster_basis(Ec, seed=0, M=None, to_coordinates=None):
    """Canonical basis of one eigenspace from probe set ``seed``, and its margin.

    Parameters
    ----------
    Ec : (n, m) float array
        Any (``M``-)orthonormal basis of the eigenspace.
    seed : int
    M : mass matrix, optional
    to_coordinates : callable, optional
        See :func:`canonical_basis`.

    Returns
    -------
    Q : (n, m) float array
    margin : float
        Smallest pivot of the Gram–Schmidt over the probe's norm.
    """
    n, m = Ec.shape
    G = probe_vectors(n, m, seed)
    MEc = M @ Ec if M is not None else Ec
    P = Ec @ (MEc.T @ (to_coordinates(G) if to_coordinates else G))  # probes projected on the eigenspace
    Q, R = _gram_schmidt(P, M)
    return Q, float(np.min(np.abs(np.diag(R)) / np.linalg.norm(G, axis=0)))


def _gram_schmidt(P, M=None):
    """QR factorisation ``P = QR`` with positive ``diag(R)``, ``Q`` orthonormal in the ``M`` product."""
    if M is None:
        Q, R = np.linalg.qr(P)
    else:
        # Cholesky-QR in the M inner product; P has few columns, so this is cheap and stable enough.
        G = P.T @ (M @ P)
        Lc = np.linalg.cholesky(G)
        R = Lc.T
        Q = np.linalg.solve(Lc, P.T).T
    s = np.where(np.diag(R) < 0, -1.0, 1.0)
    return Q * s, R * s[:, None]


def cluster_aligned_count(bounds, k):
    """Smallest count ``>= k`` that does not split a cluster of near-equal eigenvalues.

    Parameters
    ----------
    bounds : (c + 1,) int array
        Cluster boundaries from :func:`eigenvalue_clusters`.
    k : int

    Examples
    --------
    >>> cluster_aligned_count(eigenvalue_clusters(np.array([0.0, 1.0, 1.0, 2.0]), 2.0), 2)
    3
    """
    return int(bounds[np.searchsorted(bounds, k)])


# --- how many of the lowest eigenpairs ----------------------------------------
#
# One rule for "keep K coefficients" everywhere (codec --keep, filter --lowpass):
# a number in (0, 1] is a fraction of the spectrum, so 1 means all of it; a
# whole number above 1 is a count. A fraction is rounded up in float64,
# ceil(fraction * n), at least 1: the codec's KEEP table stores deviations
# from this target, so the rule is part of the container format (0.07 of 100
# is 7.000000000000001 in float64, hence 8) and cannot change without a
# version bump.


def parse_count(value, what="keep"):
    """Check a kept-coefficient request: a fraction in (0, 1] or a whole count above 1.

    Parameters
    ----------
    value : int or float
    what : str
        Names the option in the error message.

    Returns
    -------
    float or int
        The fraction as a float, or the count as an int.

    Raises
    ------
    ParameterError
        Not a number, not positive, or above 1 but not whole.

    Examples
    --------
    >>> parse_count(1), parse_count(0.25), parse_count(300.0)
    (1.0, 0.25, 300)
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{what} must be a fraction in (0, 1] or a count, got {value!r}")
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ParameterError(f"{what} must be positive, got {value:g}")
    if value > 1:
        if value != int(value):
            raise ParameterError(f"{what} above 1 is a count and must be whole, got {value:g}")
        return int(value)
    return value


def requested_count(keep, n):
    """Eigenpairs ``keep`` asks for out of ``n`` (see :func:`parse_count`), not capped at ``n``.

    Examples
    --------
    >>> requested_count(1, 10), requested_count(0.25, 10), requested_count(4, 3)
    (10, 3, 4)
    """
    keep = parse_count(keep)
    if isinstance(keep, int):
        return keep
    return max(int(np.ceil(keep * n)), 1)


def resolve_count(keep, n):
    """Eigenpairs ``keep`` keeps out of ``n``: :func:`requested_count` capped at ``n``.

    Examples
    --------
    >>> resolve_count(0.07, 100), resolve_count(1000, 600)
    (8, 600)
    """
    return int(min(requested_count(keep, n), n))
