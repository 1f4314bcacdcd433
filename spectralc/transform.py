"""Geometry transform stage: per-patch spectral analysis and synthesis.

Each patch gets a Laplacian of its own connectivity (no geometry: the decoder
must rebuild it), a dense eigendecomposition and the canonical basis of
:mod:`spectralc.eigenbasis`. Analysis projects the patch's coordinates on the
whole basis once (rate control reuses it for any truncation and step);
synthesis rebuilds positions from the kept coefficients.

Patches are independent, so both run in worker processes
(:mod:`spectralc.process_pool`; LAPACK holds the GIL in scipy's wrappers,
threads do not help), or on any other executor given by :func:`patches_on`
(a dask cluster, see :mod:`spectralc.cluster`).
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os
from dataclasses import dataclass

import numpy as np

from . import eigenbasis, partition, process_pool
from .errors import ContainerError, InternalError
from .laplacian import edges, graph_mass, graph_operator_pair

# Seeds tried for a cluster whose default probes have a thin margin.
MAX_PROBE_SEED = 15
# How a kept basis may be stored, most precise first: exact float64 when all
# of them fit the memory budget, else rounded (used in error form, see
# PatchAnalysis.synthesise), else not at all for the patches past the budget.
BASIS_DTYPES = (np.float64, np.float32, np.float16)


@dataclass
class PatchAnalysis:
    """What the encoder learns about one patch.

    Attributes
    ----------
    eigenvalues : (n,) float array
    coefficients : (n, 3) float array
        Coordinates projected on the canonical basis, all of it.
    probe_projection : (n, q) float array
        ``Bᵀ R`` for the checksum probes ``R`` restricted to the patch, so a
        checksum of any truncated reconstruction is a dot product.
    seeds : dict {cluster start: probe seed}
        Overrides for clusters whose default probe margin was thin.
    cluster_bounds : (c + 1,) int array
        Where a truncation may cut (see :func:`eigenbasis.eigenvalue_clusters`).
    basis : (n, n) float array, SpilledBasis or None
        The canonical basis itself, kept only on request (rate control uses it
        to reconstruct without another eigendecomposition; it costs n² entries
        of its dtype, see :func:`basis_dtypes`), in memory or rounded in a
        :class:`BasisFile`.
    """

    eigenvalues: np.ndarray
    coefficients: np.ndarray
    probe_projection: np.ndarray
    seeds: dict
    cluster_bounds: np.ndarray
    basis: np.ndarray | None = None

    def synthesise(self, X, coefficients):
        """The patch rebuilt from its lowest ``k`` coefficients with the kept basis.

        A float64 basis gives ``B[:, :k] c``, what the decoder computes. A
        rounded one is used in error form, ``X − B (a − c)`` with ``a`` all the
        analysed coefficients (``c`` padded with zeros): then its rounding
        scales with the coding error (about 3e-4 of it for float16), not with
        the coordinates.

        Parameters
        ----------
        X : (n, 3) float array
            The patch's coordinates as analysed (centred).
        coefficients : (k, 3) float array
        """
        return synthesise_kept(self.basis, X, self.coefficients, coefficients)


def synthesise_kept(basis, X, analysed, coefficients):
    """:meth:`PatchAnalysis.synthesise` of a patch with this kept ``basis`` and ``analysed`` coefficients.

    A function of its own, so that bases in a :class:`BasisFile` are
    synthesised in worker processes (:func:`run_patches`).
    """
    k = len(coefficients)
    if isinstance(basis, np.ndarray) and basis.dtype == np.float64:
        return basis[:, :k] @ coefficients
    residual = analysed.copy()
    residual[:k] -= coefficients
    if isinstance(basis, SpilledBasis):
        basis = basis.load()
    if isinstance(basis, ReducedBasis):
        return X - basis.product(residual)
    return X - basis.astype(np.float64) @ residual


class ReducedBasis:
    """A rounded basis kept as ``Q C``, where the encoder never formed it: see :func:`analyse_patch`.

    ``C`` is the canonical basis in the coordinates of the patch operator's
    tridiagonal form (rounded to float16, as a formed basis would be); ``Q``
    is that reduction's Householder reflectors, kept in float32 because the
    product of ``n`` of them accumulates their rounding (float16 reflectors
    would be off by ~1e-2 of the coding error on 600-vertex patches, float32
    ones by ~1e-6). It costs ``4n²`` bytes against a formed float16 basis's
    ``2n²``, and saves forming ``Q C``: 15 of the 45 ms of a 600-vertex solve.

    Parameters
    ----------
    coordinates : (n, n) float array
        ``C``, any float dtype (it is kept as given).
    reflectors : (n(n-1)/2,) float32 array
        The lower triangle of ``dsytrd``'s reflector block, column by column
        (:meth:`pack_reflectors`).
    tau : (n - 1,) float array
        Their scalar factors.

    Examples
    --------
    >>> A = np.array([[2.0, -1, -1, 0], [-1, 3, -1, -1], [-1, -1, 3, -1], [0, -1, -1, 2]])
    >>> t = eigenbasis.Tridiagonalisation(A)
    >>> lam, Z = eigenbasis.tridiagonal_eigenpairs(t.d, t.e)
    >>> basis = ReducedBasis(Z, ReducedBasis.pack_reflectors(t), t.tau)
    >>> bool(np.allclose(basis.product(np.eye(4)), t.apply(Z), atol=1e-6))
    True
    """

    def __init__(self, coordinates, reflectors, tau):
        self.coordinates, self.reflectors = coordinates, np.asarray(reflectors, dtype=np.float32)
        self.tau = np.asarray(tau, dtype=np.float32)

    @property
    def dtype(self):
        return self.coordinates.dtype

    @property
    def shape(self):
        return self.coordinates.shape

    @staticmethod
    def pack_reflectors(t):
        """The reflectors of a :class:`eigenbasis.Tridiagonalisation`, as :class:`ReducedBasis` keeps them."""
        H = t.reflectors[1:, :-1]
        return np.ascontiguousarray(H.T).ravel()[_upper_triangle(len(H))].astype(np.float32)

    def product(self, Y):
        """``Q C Y`` for an ``(n, m)`` array ``Y``, computed in float32 (returned as float64).

        Single precision costs nothing here: ``C`` is rounded further, and
        rate control uses the product in error form (see
        :meth:`PatchAnalysis.synthesise`), where rounding scales with the
        coding error. 1.6 ms for three columns on a 600-vertex patch.
        """
        import scipy.linalg.lapack as lapack

        C = np.asfortranarray(self.coordinates.astype(np.float32) @ np.asarray(Y, dtype=np.float32))
        n = len(C)
        if n > 1 and C.shape[1]:
            # Unpacked transposed into a C-order array: its transpose is the Fortran-order
            # block LAPACK reads, which saves the copy a C-order block would cost.
            Ht = np.zeros((n - 1) * (n - 1), dtype=np.float32)
            Ht[_upper_triangle(n - 1)] = self.reflectors
            C[1:], _, info = lapack.sormqr(b"L", b"N", Ht.reshape(n - 1, n - 1).T, self.tau, C[1:],
                                           lwork=64 * C.shape[1], overwrite_c=1)
            if info:
                raise InternalError(f"sormqr failed (info {info})")
        return C.astype(np.float64)


@functools.lru_cache(maxsize=64)
def _upper_triangle(m):
    """Flat indices of an ``(m, m)`` C-order array's upper triangle, diagonal included, row by row."""
    return np.flatnonzero(np.tri(m, dtype=bool).T.ravel()).astype(np.int32)


class BasisFile:
    """A temporary file that holds patch bases out of memory, rounded to float16.

    Bases past the memory budget are written here by whoever solves the
    patch (a forked worker inherits the descriptor; each writes its own
    range) and read back per patch when a reconstruction needs them: the
    page cache holds them, not the encoder's heap. The file has no name
    (:func:`tempfile.TemporaryFile`), so nothing is left behind however the
    process ends.

    Parameters
    ----------
    sizes : sequence of int
        Vertices of each patch to hold, in order.
    reduced : bool
        The slots hold :class:`ReducedBasis` objects (their reflectors too).

    Examples
    --------
    >>> f = BasisFile([2, 3])
    >>> f.slot(1).write(np.eye(3)) and bool(np.array_equal(f.slot(1).load(), np.eye(3)))
    True
    """

    DTYPE = np.float16

    def __init__(self, sizes, reduced=False):
        import tempfile

        self.file = tempfile.TemporaryFile(prefix="spectralc-bases-")
        self.sizes, self.reduced = [int(n) for n in sizes], bool(reduced)
        nbytes = [SpilledBasis.slot_bytes(n, reduced) for n in self.sizes]
        self.offsets = np.concatenate([[0], np.cumsum(nbytes, dtype=np.int64)])

    def slot(self, i):
        """Where the ``i``-th basis goes: a :class:`SpilledBasis` (picklable; it travels to the worker)."""
        return SpilledBasis(self.file.fileno(), int(self.offsets[i]), self.sizes[i], self, self.reduced)


class SpilledBasis:
    """One basis in a :class:`BasisFile`: a float16 array, or a :class:`ReducedBasis`, when loaded.

    Pickled (to a forked worker and back) it keeps the descriptor number, which
    the worker inherited; :func:`spectralc.analysis.analyse` gives each one
    back its file, which keeps the descriptor open as long as a basis needs it.
    """

    dtype = np.dtype(BasisFile.DTYPE)

    def __init__(self, fd, offset, n, owner=None, reduced=False):
        self.fd, self.offset, self.n, self.owner, self.reduced = fd, offset, n, owner, reduced

    def __getstate__(self):
        return {"fd": self.fd, "offset": self.offset, "n": self.n, "owner": None, "reduced": self.reduced}

    @staticmethod
    def slot_bytes(n, reduced=False):
        """Bytes of one basis: ``n²`` float16 entries, and for a reduced one its float32 reflectors and factors."""
        return n * n * np.dtype(BasisFile.DTYPE).itemsize + (4 * (n * (n - 1) // 2 + max(n - 1, 0)) if reduced else 0)

    @property
    def shape(self):
        return (self.n, self.n)

    def write(self, B):
        """Store ``B`` (rounded); False if the disk refused it (the basis is then solved again when needed)."""
        # Already rounded by whoever made them (then no copy is made here).
        if isinstance(B, ReducedBasis):
            parts = (np.asarray(B.coordinates, dtype=self.dtype), B.reflectors, B.tau)
        else:
            parts = (np.asarray(B, dtype=self.dtype),)
        data = b"".join(np.ascontiguousarray(a).tobytes() for a in parts)
        try:
            return os.pwrite(self.fd, data, self.offset) == len(data)
        except OSError:
            return False

    def load(self):
        """The basis: a float16 array, or a :class:`ReducedBasis` with float16 coordinates."""
        n = self.n
        data = os.pread(self.fd, self.slot_bytes(n, self.reduced), self.offset)
        square = n * n * self.dtype.itemsize
        C = np.frombuffer(data, dtype=self.dtype, count=n * n).reshape(n, n)
        if not self.reduced:
            return C
        packed = n * (n - 1) // 2
        reflectors = np.frombuffer(data, dtype=np.float32, count=packed, offset=square)
        tau = np.frombuffer(data, dtype=np.float32, count=max(n - 1, 0), offset=square + 4 * packed)
        return ReducedBasis(C, reflectors, tau)

    def astype(self, dtype):
        return self.load().astype(dtype)


def basis_dtypes(sizes, limit, sample_limit=None):
    """How to keep each patch basis within ``limit`` bytes: a dtype per patch, or None.

    The most precise of :data:`BASIS_DTYPES` in which all of them fit;
    otherwise the least precise one for a sample of the patches spread evenly
    over them (every k-th, in order) within ``sample_limit`` bytes (default
    ``limit``), and None for the rest (those are solved again when needed).
    An even spread is what lets rate control estimate on the sample
    (:func:`spectralc.analysis.basis_sample`): the first patches in order
    would be one end of the mesh.

    Examples
    --------
    >>> basis_dtypes([600, 600], 8 * 2 * 600**2)
    [<class 'numpy.float64'>, <class 'numpy.float64'>]
    >>> basis_dtypes([600, 600], 2 * 600**2)
    [<class 'numpy.float16'>, None]
    >>> basis_dtypes([10] * 6, 2 * 10**2 * 3)
    [<class 'numpy.float16'>, None, <class 'numpy.float16'>, None, <class 'numpy.float16'>, None]
    """
    entries = np.asarray(sizes, dtype=np.int64) ** 2
    for dtype in BASIS_DTYPES:
        if np.dtype(dtype).itemsize * entries.sum() <= limit:
            return [dtype] * len(entries)
    dtype = BASIS_DTYPES[-1]
    budget = limit if sample_limit is None else min(limit, sample_limit)
    nbytes = entries * np.dtype(dtype).itemsize
    stride = max(1, int(np.ceil(nbytes.sum() / max(budget, 1))))
    picked = np.zeros(len(entries), dtype=bool)
    picked[::stride] = True
    picked &= np.cumsum(np.where(picked, nbytes, 0)) <= budget
    return [dtype if p else None for p in picked]


def patch_edges(faces, patch_ids, members, mesh_edges=None):
    """Local edge lists of every patch: edges with both ends in the patch, in local indices.

    Parameters
    ----------
    faces : (m, 3) int array
    patch_ids : (n,) int array
    members : list of (n_p,) int arrays, ascending (from :func:`partition.patch_members`)
    mesh_edges : (e, 2) int array, optional
        ``laplacian.edges(faces)``, if the caller has it already.

    Returns
    -------
    list of (e_p, 2) int arrays
    """
    E = edges(faces) if mesh_edges is None else mesh_edges
    local = np.empty(len(patch_ids), dtype=np.int64)
    for idx in members:
        local[idx] = np.arange(len(idx))
    E = E[patch_ids[E[:, 0]] == patch_ids[E[:, 1]]]
    owner = patch_ids[E[:, 0]]
    order = np.argsort(owner, kind="stable")
    E, owner = E[order], owner[order]
    cuts = np.searchsorted(owner, np.arange(len(members) + 1))
    return [local[E[cuts[p] : cuts[p + 1]]] for p in range(len(members))]


def patch_operator(kind, local_edges, n):
    """Dense ``(K, M, scale)`` of a patch for a connectivity-only operator of :data:`laplacian.OPERATORS`.

    Kirchhoff is ``K = D − W`` with ``M = None``; the Tutte operator
    ``I − D⁻¹W`` is solved as ``K e = λ D e``, which has its eigenvalues and a
    D-orthonormal eigenbasis with a constant first vector.

    Returns
    -------
    K : (n, n) float array
    M : (n, n) float array or None
    scale : float
        A bound on the spectrum, known to both encoder and decoder:
        Gershgorin's ``2·max degree`` for ``K``, 2 for the normalised ``D⁻¹K``.
    """
    K, mass = graph_operator_pair(kind, local_edges, n, dense=True)
    if mass is None:
        return K, None, _kirchhoff_bound(K)
    return K, np.diag(mass), 2.0


def _kirchhoff_bound(K):
    """Gershgorin's bound on a Kirchhoff operator's spectrum, ``2·max degree`` (at least 2)."""
    return 2.0 * max(K.diagonal().max(initial=0.0), 1.0)


def _probe_seeds(lam, E, scale, M, to_coordinates=None):
    """Canonical basis plus seed overrides for clusters whose margin is thin (``to_coordinates``: see
    :func:`eigenbasis.canonical_basis`)."""
    n = len(lam)
    B, margins, starts = eigenbasis.canonical_basis(lam, E, n, scale, M=M, to_coordinates=to_coordinates)
    bounds = np.append(starts, n)
    seeds = {}
    for c in np.flatnonzero(margins < eigenbasis.SAFE_MARGIN):
        a, b = int(bounds[c]), int(bounds[c + 1])
        seeds[a] = max(range(1, MAX_PROBE_SEED + 1),
                       key=lambda s: eigenbasis.cluster_basis(E[:, a:b], s, M, to_coordinates)[1])
    if seeds:
        B, _, _ = eigenbasis.canonical_basis(lam, E, n, scale, seeds=seeds, M=M, to_coordinates=to_coordinates)
    return B, seeds


def analyse_patch(kind, local_edges, X, R, keep_basis=False, reduced=False):
    """Spectral analysis of one patch (encoder side).

    Parameters
    ----------
    kind : {"kirchhoff", "tutte"}
        A connectivity-only operator of :data:`laplacian.OPERATORS`.
    local_edges : (e, 2) int array
    X : (n, 3) float array
        Patch coordinates (already centred).
    R : (n, q) float array
        Checksum probes on the patch's vertices.
    keep_basis : bool, numpy dtype or SpilledBasis
        Return the basis too (see :attr:`PatchAnalysis.basis`), in this dtype
        (True: float64), or write it to that place of a :class:`BasisFile`.
    reduced : bool
        Solve as the decoder does, never forming the basis (for an operator
        :func:`reducible` says can, and a basis kept rounded or not at all): the
        tridiagonal reduction, all its eigenpairs, the canonical basis in its
        coordinates, and the reflectors applied to ``X`` and ``R`` only. The
        coefficients are the same to round-off (1e-14 of the coordinates on
        horse's patches) for 0.72x the time; a kept basis is then a rounded
        :class:`ReducedBasis`, so this is for bases that would be rounded anyway.

    Returns
    -------
    PatchAnalysis
    """
    n = len(X)
    K, M, scale = patch_operator(kind, local_edges, n)
    if reduced:
        if M is not None or keep_basis is True or (keep_basis is not False and keep_basis is not None
                                                    and not isinstance(keep_basis, SpilledBasis)
                                                    and np.dtype(keep_basis) == np.float64):
            raise InternalError("the reduced solve is for the Kirchhoff operator and rounded bases")
        t = eigenbasis.Tridiagonalisation(K)
        lam, Z = eigenbasis.tridiagonal_eigenpairs(t.d, t.e)
        C, seeds = _probe_seeds(lam, Z, scale, None, t.apply_transpose)
        kept = _stored(lambda dtype: ReducedBasis(rounded(C, dtype), ReducedBasis.pack_reflectors(t), t.tau),
                       keep_basis)
        return PatchAnalysis(eigenvalues=lam, coefficients=C.T @ t.apply_transpose(X),
                             probe_projection=C.T @ t.apply_transpose(R), seeds=seeds,
                             cluster_bounds=eigenbasis.eigenvalue_clusters(lam, scale), basis=kept)
    # The whole spectrum, by divide and conquer: on 600-vertex patches it beat
    # LAPACK's subset drivers (evr, evx) unless fewer than ~10 % of the pairs
    # are wanted, and the decoder needs the gap after the last kept one anyway.
    lam, E = eigenbasis.dense_eigenpairs(K, M)
    B, seeds = _probe_seeds(lam, E, scale, M)
    BtM = (B.T @ M) if M is not None else B.T
    return PatchAnalysis(
        eigenvalues=lam,
        coefficients=BtM @ X,
        probe_projection=B.T @ R,
        seeds=seeds,
        cluster_bounds=eigenbasis.eigenvalue_clusters(lam, scale),
        basis=_stored(lambda dtype: B if dtype == np.float64 else rounded(B, dtype), keep_basis),
    )


#: Half float16's smallest subnormal: anything smaller in magnitude rounds to (signed) zero.
_FLOAT16_ZERO = 2.0 ** -25


def rounded(A, dtype):
    """``A.astype(dtype)``, the same bits, faster for float16.

    numpy converts a value that is subnormal in float16 on a slow path, and
    a basis in tridiagonal coordinates is full of them (its eigenvectors
    decay along the chain: 23 % of a 589-vertex patch's entries, 21 % so
    small that they round to zero). Those are zeroed first, keeping their
    sign: 3.0 ms instead of 5.5-7.7 ms for that patch.

    Examples
    --------
    >>> A = np.array([1.0, -1e-9, 3e-6, 2.0 ** -25, -2.0 ** -24])
    >>> rounded(A, np.float16).view(np.uint16).tolist() == A.astype(np.float16).view(np.uint16).tolist()
    True
    """
    dtype = np.dtype(dtype)
    if dtype != np.float16:
        return A.astype(dtype)
    return (A * (np.abs(A) >= _FLOAT16_ZERO)).astype(dtype)


def _stored(make, keep_basis):
    """The basis to keep for ``keep_basis``; ``make(dtype)`` makes it in a dtype."""
    if keep_basis is None or keep_basis is False:
        return None
    if isinstance(keep_basis, SpilledBasis):
        return keep_basis if keep_basis.write(make(keep_basis.dtype)) else None
    return make(np.dtype(np.float64 if keep_basis is True else keep_basis))


def synthesise_patch(kind, local_edges, n, coefficients, seeds, lowest_pairs=False):
    """Rebuild a patch's coordinates from its kept coefficients (decoder side).

    Parameters
    ----------
    kind : {"kirchhoff", "tutte"}
        A connectivity-only operator of :data:`laplacian.OPERATORS`.
    local_edges : (e, 2) int array
    n : int
        Patch vertex count.
    coefficients : (k, 3) float array
        Dequantized coefficients of the lowest ``k`` canonical basis vectors.
    seeds : dict {cluster start: probe seed}
    lowest_pairs : bool
        Solve for the lowest ``k + 1`` pairs only (one more eigenvalue to see
        that ``k`` ends a cluster), as a ``SOLV`` section allows: by
        shift-invert Lanczos on the sparse operator for at most
        :data:`eigenbasis.SHIFT_INVERT_MAX_PAIRS` pairs when its answer passes
        the inertia check, else by MRRR after the dense reduction.
        Positions then differ from the default route by round-off (at most
        :data:`eigenbasis.LOWEST_PAIRS_TOLERANCE` of the diagonal in the tests).

    Returns
    -------
    X : (n, 3) float array
    eigenvalues : (k,) float array
    """
    k = len(coefficients)
    pairs, M = None, None
    if lowest_pairs and kind == "kirchhoff" and k + 1 <= eigenbasis.SHIFT_INVERT_MAX_PAIRS and k + 1 < n - 1:
        # Few pairs: shift-invert Lanczos on the sparse operator, no dense
        # reduction; None when its answer is not verified (then as below).
        K_sparse, _ = graph_operator_pair(kind, local_edges, n)
        scale = _kirchhoff_bound(K_sparse)
        pairs = eigenbasis.lowest_sparse_eigenpairs(K_sparse, k + 1, scale)
    if pairs is not None:
        lam, E = pairs
        to_coordinates, back = None, (lambda Y: Y)
    else:
        K, M, scale = patch_operator(kind, local_edges, n)
        if M is None:
            # The encoder's solver (eigh, driver evd) is dsytrd + dstedc + forming
            # Q Z; the decoder needs Q applied to a few vectors only, which skips
            # a quarter of the work and rounds the same up to the last products.
            # MRRR for only the kept pairs (dstemr) is faster at low rates but
            # rounds differently (up to 8e-13 of the diagonal on horse), so only
            # files that ask for it (a SOLV section) get it.
            t = eigenbasis.Tridiagonalisation(K)
            if lowest_pairs and k < n:
                lam, E = eigenbasis.lowest_tridiagonal_eigenpairs(t.d, t.e, k + 1)
            else:
                lam, E = eigenbasis.tridiagonal_eigenpairs(t.d, t.e)
            to_coordinates, back = t.apply_transpose, t.apply
        else:
            lam, E = eigenbasis.dense_eigenpairs(K, M)
            to_coordinates, back = None, (lambda Y: Y)
    # The encoder only cuts at cluster boundaries, so k must be one here too.
    if k not in eigenbasis.eigenvalue_clusters(lam, scale):
        raise ContainerError("basis mismatch: a kept coefficient count cuts an eigenvalue cluster")
    B, _, _ = eigenbasis.canonical_basis(lam, E, k, scale, seeds=seeds, M=M, to_coordinates=to_coordinates)
    return back(B @ coefficients), lam[:k]


def reducible(kind):
    """Whether ``kind``'s patches can be solved by :func:`analyse_patch`'s reduced route (identity mass)."""
    return graph_mass(kind, np.zeros((0, 2), dtype=np.int64), 1) is None


def basis_mass(kind, members, local_edges):
    """Total mass of the patch bases: ``n`` for Kirchhoff (``M = I``), the summed degrees for Tutte.

    Parseval's ``Σ c² = ‖X‖²_M`` divided by it is a mean squared displacement per vertex.
    """
    if reducible(kind):
        # The identity mass is the operator's, not the patch's: no operator per patch (0.59 s of
        # serial CPU in a 1,712-patch decode, bench/RESULTS.md).
        return float(sum(len(idx) for idx in members))
    total = 0.0
    for idx, e in zip(members, local_edges):
        mass = graph_mass(kind, e, len(idx))
        total += len(idx) if mass is None else float(mass.sum())
    return total


def patch_layout(faces, n_vertices, patch_size):
    """The patches of a mesh, as encoder and decoder both compute them from the connectivity.

    Returns
    -------
    members : list of (n_p,) int arrays
        Vertices of each patch (:func:`partition.patch_members`).
    local_edges : list of (e_p, 2) int arrays
        Each patch's inner edges in its local indices (:func:`patch_edges`).
    """
    E = edges(faces)
    ids = partition.partition(faces, n_vertices, patch_size, E)
    members = partition.patch_members(ids)
    return members, patch_edges(faces, ids, members, E)


def synthesise(kind, members, local_edges, coefficients, seeds, workers=None, progress=None, solver_section=None):
    """Positions of a whole mesh from every patch's kept coefficients (decoder side).

    Parameters
    ----------
    kind : str
        The patch operator.
    members, local_edges : lists from :func:`patch_layout`
    coefficients : list of (k_p, d) float arrays
        ``d = 3`` for one set of positions; several sets side by side
        (``d = 6``: two) share one basis rebuild.
    seeds : list of dicts, per patch (see :func:`synthesise_patch`)
    workers : int, optional
    progress : callable, optional
    solver_section : bytes, optional
        The file's ``SOLV`` payload: the patches it covers
        (:func:`eigenbasis.lowest_pairs_patches`) are solved for their kept pairs only.

    Returns
    -------
    (n, d) float array
        Centred positions.
    """
    n = sum(len(idx) for idx in members)
    lowest = eigenbasis.lowest_pairs_patches([len(c) for c in coefficients], [len(idx) for idx in members],
                                             eigenbasis.unpack_solver_section(solver_section))
    jobs = [(kind, e, len(idx), c, s, bool(low))
            for idx, e, c, s, low in zip(members, local_edges, coefficients, seeds, lowest)]
    X = np.empty((n, coefficients[0].shape[1] if coefficients else 3))
    for idx, (Xp, _) in zip(members, run_patches(synthesise_patch, jobs, workers, progress)):
        X[idx] = Xp
    return X


# The executor set by :func:`patches_on`. A context variable, not a parameter,
# so that it reaches every stage that solves patches (analysis, rate control's
# reconstructions, decoding) without each API growing an argument, as
# ``joblib.parallel_config`` does.
_PATCH_EXECUTOR = contextvars.ContextVar("spectralc_patch_executor", default=None)
# The process whose BLAS was limited to one thread, so that is done once per process.
_blas_limited_pid = None


def solved_here():
    """Whether patches are solved in this process or its forked workers (not on :func:`patches_on`'s executor).

    Only then can a worker write a basis to this process's :class:`BasisFile`.
    """
    return _PATCH_EXECUTOR.get() is None


@contextlib.contextmanager
def patches_on(executor):
    """Run every patch solve inside the block on ``executor``.

    Parameters
    ----------
    executor : concurrent.futures.Executor
        Anything with ``submit``, whose workers are other processes: a
        ``ProcessPoolExecutor``, or ``distributed.Client.get_executor()``
        (see :func:`spectralc.cluster.executor`). Each worker process is
        limited to one BLAS thread for good on its first patch, which keeps
        results bit-identical to a local run.

    Examples
    --------
    >>> from spectralc import cluster, decode, transform
    >>> with cluster.connect("tcp://10.0.0.5:8786") as client:  # doctest: +SKIP
    ...     with transform.patches_on(cluster.executor(client)):
    ...         V, F = decode(blob)
    """
    token = _PATCH_EXECUTOR.set(executor)
    try:
        yield executor
    finally:
        _PATCH_EXECUTOR.reset(token)


def one_blas_thread():
    """Limit every BLAS loaded so far to one thread; also a context manager that restores them.

    It does not load scipy's BLAS: scipy's wheels carry their own OpenBLAS,
    loaded with ``scipy.linalg``, which only the patch solvers use, and
    :func:`run_patches` limits it where it solves (:func:`_solver_blas_thread`).
    A predictive file's decode thus never imports ``scipy.linalg`` (0.19 s of
    a small file's decode process, bench/RESULTS.md).

    Examples
    --------
    >>> with one_blas_thread():
    ...     pass
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


def _solver_blas_thread():
    """:func:`one_blas_thread` with scipy's BLAS loaded first, so that a patch solve uses one thread in both."""
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS, see above)

    return one_blas_thread()


def with_one_blas_thread(func):
    """Decorator: ``func`` runs under :func:`one_blas_thread`.

    :func:`spectralc.decoder.decode` uses it, and ``spectralc encode`` runs
    the codec under :func:`one_blas_thread`. Every patch is solved with one
    thread anyway; what is left are many small products (the entropy coder's
    model fits), for which waking a second BLAS thread on a shared machine
    took 3-12 ms each, 0.3-1.5 s of a 1,000-vertex encode
    (bench/RESULTS.md). Results are the same bytes.
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with one_blas_thread():
            return func(*args, **kwargs)

    return wrapper


def _limit_blas_threads():
    global _blas_limited_pid
    if _blas_limited_pid != os.getpid():
        _solver_blas_thread()
        _blas_limited_pid = os.getpid()


def _one_blas_thread(func, job):
    _limit_blas_threads()
    return func(*job)


def default_workers():
    """Worker processes to use: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover
        return max(1, os.cpu_count() or 1)


#: Meshes of at most this many vertices (about three default patches) solve
#: their patches in this process when no worker count is given: in a profile of
#: a 1,002-vertex encode, starting the pool took about 0.1 s, as long as solving
#: both of its patches (bench/RESULTS.md, issue 13).
IN_PROCESS_VERTICES = 2000


def workers_for(n_vertices, workers=None):
    """The ``workers`` for :func:`run_patches` on a mesh of ``n_vertices``: 1 for a small mesh, else as given.

    Examples
    --------
    >>> workers_for(1000), workers_for(1000, 2), workers_for(50000)
    (1, 2, None)
    """
    if workers is None and n_vertices <= IN_PROCESS_VERTICES:
        return 1
    return workers


def run_patches(func, jobs, workers=None, progress=None, here=False):
    """Apply ``func(*job)`` to every job, in worker processes when there is enough work.

    Inside :func:`patches_on`, the jobs run on that executor instead, and
    ``workers`` is not used, unless ``here`` keeps them on this machine
    (jobs that read this process's files: forked workers inherit its descriptors).

    The order of results matches ``jobs``. Every patch is solved with a
    single BLAS thread wherever it runs, so results are bit-identical for any
    number of workers (a multithreaded BLAS rounds differently).

    Parameters
    ----------
    func : callable
    jobs : iterable of tuples
    workers : int, optional
        Processes (default: the CPUs available); 1 runs in this process.
    progress : callable, optional
        Called as ``progress(done, total)`` after each finished job.
    """
    # Here too, wherever the jobs run: scipy's BLAS is loaded by now and stays at one thread.
    with _solver_blas_thread():
        return _run_patches(func, list(jobs), workers, progress, here)


def _run_patches(func, jobs, workers, progress, here=False):
    workers = default_workers() if workers is None else max(1, int(workers))
    results = []
    executor = None if here else _PATCH_EXECUTOR.get()
    if executor is not None and len(jobs) >= 2:
        futures = [executor.submit(_one_blas_thread, func, job) for job in jobs]
        for future in futures:
            results.append(future.result())
            if progress:
                progress(len(results))
        return results
    if workers == 1 or len(jobs) < 2:
        for job in jobs:
            results.append(func(*job))
            if progress:
                progress(len(results), len(jobs))
        return results
    on_result = None if progress is None else (lambda done: progress(done, len(jobs)))
    return process_pool.ordered_map(func, jobs, workers, initializer=_limit_blas_threads, on_result=on_result)
