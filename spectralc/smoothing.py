"""Laplacian, Taubin and implicit smoothing of triangle meshes.

All explicit methods iterate ``X ← X − λ·U X`` with the *umbrella operator*
``U = D⁻¹L`` (row sums zero), so that ``−U X`` is the chapter's Laplacian
vector ``δ(v_i) = Σ_j w_ij v_j / Σ_j w_ij − v_i`` (eqs. 1, 2, 11). With
uniform weights ``U`` is the Tutte Laplacian ``T = I − D⁻¹W`` whose spectrum
lies in ``[0, 2]``; that is what makes ``0 < λ ≤ 1`` the stable range and
``m`` steps with ``λ = ½`` the spectral filter ``(1 − μ/2)^m`` (see
:mod:`spectralc.filtering`).

Implicit fairing (Desbrun et al. 1999) solves ``(M + t·L) X' = M X`` with the
cotangent Laplacian ``L`` (positive semi-definite here, hence the ``+``) and
the lumped mass matrix ``M``. ``M⁻¹L`` has units of 1/length², and its
eigenvalues grow like 1/h² with the edge length h, so ``t`` is given in units of
the mean squared edge length h̄²: the same ``time`` then does the same to a mesh
whatever its scale and resolution.

The defaults are gentle: on the sample meshes of 2,900 vertices and more they
keep the bounding-box diagonal within 3 % and a closed mesh's volume within 5 %,
and they lose no more volume than MeshLab's default Laplacian smoothing (see
``tests/test_smoothing.py`` and ``bench/RESULTS.md``).
"""

from __future__ import annotations

import numpy as np

# scipy is imported inside the functions that use it: the detail layer's rate
# control takes boundary_vertices from here on every small encode.

from . import laplacian as lap
from .errors import ParameterError
from .mesh_io import validate

METHODS = ("laplacian", "taubin", "implicit")
WEIGHTS = ("uniform", "cotangent")
# Taubin's λ|μ pairs do not shrink, so it is the default method.
DEFAULT_METHOD = "taubin"
# Per method: Laplacian steps shrink (spot loses 12 % of its volume in 10), so only MeshLab's 3;
# Taubin pairs do not; one implicit solve already removes the highest frequencies.
DEFAULT_ITERATIONS = {"laplacian": 3, "taubin": 10, "implicit": 1}
# Implicit time step in units of the mean squared edge length. At ½ one solve moves an icosphere of
# n vertices inward by about 14.5/n of its radius (0.57 % at 2,562), while the top of the spectrum
# (λ_max·h̄² is 46 on fandisk, 220 on horse) is damped by a factor of 20 or more.
DEFAULT_FAIRING_TIME = 0.5


def boundary_vertices(faces, n_vertices):
    """Mask of the vertices on a boundary edge (an edge used by exactly one face).

    Parameters
    ----------
    faces : (m, 3) int array
    n_vertices : int

    Returns
    -------
    (n,) bool array

    Examples
    --------
    >>> boundary_vertices(np.array([[0, 1, 2], [0, 2, 3]]), 5).tolist()
    [True, True, True, True, False]
    """
    E, counts = lap.edges(faces, return_counts=True)
    mask = np.zeros(n_vertices, dtype=bool)
    mask[E[counts == 1].ravel()] = True
    return mask


def umbrella_operator(vertices, faces, weights="uniform", fixed=None):
    """Normalised Laplacian ``U = D⁻¹L`` with ``−U X = δ(X)``, the Laplacian vectors.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    weights : {"uniform", "cotangent"}
        ``"uniform"`` gives the Tutte Laplacian ``T = I − D⁻¹W`` (eq. 10);
        ``"cotangent"`` normalises ``w_ij = ½(cot α_ij + cot β_ij)`` by their
        row sum.
    fixed : (n,) bool array, optional
        Vertices whose rows are zeroed, so that smoothing never moves them.

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix

    Examples
    --------
    >>> U = umbrella_operator(np.eye(3), np.array([[0, 1, 2]]))
    >>> U.toarray()[0].tolist()
    [1.0, -0.5, -0.5]
    """
    import scipy.sparse as sp

    n = len(vertices)
    if weights == "uniform":
        U = lap.tutte_laplacian(faces, n)
    elif weights == "cotangent":
        L = lap.cotangent_laplacian(vertices, faces)
        d = L.diagonal()
        # A non-positive weight sum (degenerate fan) has no meaningful average: leave the vertex alone.
        inv = np.divide(1.0, d, out=np.zeros_like(d), where=d > 0)
        U = (sp.diags(inv) @ L).tocsr()
    else:
        raise ParameterError(f"unknown weights {weights!r} (use {' or '.join(WEIGHTS)})")
    if fixed is not None and np.any(fixed):
        U = (sp.diags((~np.asarray(fixed)).astype(np.float64)) @ U).tocsr()
    return U


def _check_iterations(iterations):
    if int(iterations) != iterations or iterations < 0:
        raise ParameterError(f"iterations must be a non-negative integer, got {iterations}")
    return int(iterations)


def _check_step(lam, n):
    step = np.asarray(lam, dtype=np.float64)
    if step.ndim not in (0, 1) or (step.ndim == 1 and step.size != n):
        raise ParameterError(f"lambda must be a number or one per vertex ({n}), got shape {step.shape}")
    if not np.all(np.isfinite(step)) or np.any(step <= 0) or np.any(step > 1):
        raise ParameterError(
            f"lambda must be in (0, 1] for stable explicit steps (the umbrella operator's "
            f"spectrum is [0, 2]), got {lam if step.ndim == 0 else 'values outside it'}"
        )
    # A per-vertex step scales the rows of the update: shape (n, 1) broadcasts over x, y, z.
    return float(step) if step.ndim == 0 else step[:, None]


def _fixed_mask(faces, n, fix_boundary):
    return boundary_vertices(faces, n) if fix_boundary else None


def laplacian_smooth(vertices, faces, iterations=DEFAULT_ITERATIONS["laplacian"], lam=0.5, weights="uniform",
                     fix_boundary=False):
    """Explicit Laplacian smoothing, ``v_i ← v_i + λ·δ(v_i)`` repeated ``iterations`` times.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    iterations : int, >= 0
    lam : float or (n,) float array
        Step in ``(0, 1]``; ``½`` is the chapter's step (two midpoint
        smoothings). A per-vertex array allows e.g. MeshLab's convention.
    weights : {"uniform", "cotangent"}
    fix_boundary : bool
        Keep the vertices on boundary edges in place.

    Returns
    -------
    (n, 3) float array
        New vertex positions (the input is not modified).

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(2)
    >>> V = laplacian_smooth(s.vertices, s.faces, iterations=5)
    >>> bool(np.linalg.norm(V, axis=1).max() < 1)
    True
    """
    V, F = validate(vertices, faces)
    iterations = _check_iterations(iterations)
    step = _check_step(lam, len(V))
    U = umbrella_operator(V, F, weights, _fixed_mask(F, len(V), fix_boundary))
    X = V.copy()
    for _ in range(iterations):
        X -= step * (U @ X)
    return X


def _check_taubin(lam, mu):
    lam, mu = float(lam), float(mu)
    # For an operator with spectrum [0, 2] one λ|μ pair multiplies frequency k by
    # (1 − λk)(1 − μk); past its pass-band bump it is largest in magnitude at k = 2.
    if not (lam > 0 > mu) or abs((1 - 2 * lam) * (1 - 2 * mu)) > 1:
        raise ParameterError(
            f"Taubin smoothing needs lambda > 0 > mu with |(1 - 2 lambda)(1 - 2 mu)| <= 1 "
            f"(stable on the spectrum [0, 2]), got lambda={lam}, mu={mu}"
        )
    return lam, mu


def taubin_smooth(vertices, faces, iterations=DEFAULT_ITERATIONS["taubin"], lam=0.5, mu=-0.53, weights="uniform",
                  fix_boundary=False):
    """Taubin's shrink-free λ|μ smoothing: each iteration is a λ step then a μ step.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    iterations : int, >= 0
        Number of λ|μ *pairs* (MeshLab's convention; trimesh's ``filter_taubin``
        counts single steps, so its ``iterations`` is twice ours).
    lam, mu : float
        ``lam > 0 > mu``; the defaults give Taubin's pass-band
        ``1/λ + 1/μ ≈ 0.11``.
    weights : {"uniform", "cotangent"}
    fix_boundary : bool

    Returns
    -------
    (n, 3) float array

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(2)
    >>> V = taubin_smooth(s.vertices, s.faces, iterations=5)
    >>> bool(abs(np.linalg.norm(V, axis=1).mean() - 1) < 1e-2)
    True
    """
    V, F = validate(vertices, faces)
    iterations = _check_iterations(iterations)
    lam, mu = _check_taubin(lam, mu)
    U = umbrella_operator(V, F, weights, _fixed_mask(F, len(V), fix_boundary))
    X = V.copy()
    for _ in range(iterations):
        X -= lam * (U @ X)
        X -= mu * (U @ X)
    return X


def mean_edge_length(vertices, faces):
    """Mean length of the mesh's edges, each counted once: the unit of the fairing time is its square.

    Examples
    --------
    >>> round(mean_edge_length(np.eye(3), np.array([[0, 1, 2]])), 6)
    1.414214
    """
    E = lap.edges(faces)
    if len(E) == 0:
        return 0.0
    V = np.asarray(vertices, dtype=np.float64)
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean())


def implicit_fairing(vertices, faces, time=DEFAULT_FAIRING_TIME, iterations=DEFAULT_ITERATIONS["implicit"],
                     fix_boundary=False, rebuild=False):
    """Implicit fairing: ``iterations`` backward-Euler steps of ``(M + t·L) X' = M X``.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    time : float, >= 0
        Time step in units of the mean squared edge length h̄²
        (:func:`mean_edge_length`): ``t = time · h̄²``. The default ½ is
        about as gentle as three steps of MeshLab's Laplacian smoothing.
    iterations : int, >= 0
        Number of steps, one sparse factorisation-and-solve each.
    fix_boundary : bool
        Keep boundary vertices in place (Dirichlet condition).
    rebuild : bool
        Recompute ``L`` and ``M`` on the current shape before each step
        (mean-curvature flow, as Desbrun et al.). By default the input's
        operators are kept, which makes the method a linear spectral filter
        ``(1 + tλ)^-m`` in the manifold-harmonic basis.

    Returns
    -------
    (n, 3) float array

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(4)  # 2,562 vertices: one default step shrinks it by 0.57 %
    >>> V = implicit_fairing(s.vertices, s.faces)
    >>> bool(0.99 < np.linalg.norm(V, axis=1).mean() < 1)
    True
    """
    import scipy.sparse.linalg as spla

    V, F = validate(vertices, faces)
    iterations = _check_iterations(iterations)
    relative = float(time)
    if not np.isfinite(relative) or relative < 0:
        raise ParameterError(f"time must be a non-negative number (in mean squared edge lengths), got {time}")
    t = relative * mean_edge_length(V, F) ** 2
    free = ~boundary_vertices(F, len(V)) if fix_boundary else np.ones(len(V), dtype=bool)
    X = V.copy()
    solve = None
    for _ in range(iterations):
        if solve is None or rebuild:
            M = lap.mass_matrix(X, F).tocsr()
            A_free = (M + t * lap.cotangent_laplacian(X, F)).tocsr()[free]
            solve = spla.factorized(A_free[:, free].tocsc())
            coupling = A_free[:, ~free]
        # Fixed vertices move to the right-hand side: A_ff X_f = (M X)_f − A_fb X_b.
        rhs = (M @ X)[free] - coupling @ X[~free]
        X[free] = np.column_stack([solve(np.ascontiguousarray(rhs[:, c])) for c in range(3)])
    return X


def smooth(vertices, faces, method=DEFAULT_METHOD, iterations=None, lam=0.5, mu=-0.53, weights="uniform",
           time=DEFAULT_FAIRING_TIME, fix_boundary=False):
    """Smooth a mesh with the named method; returns new vertex positions.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    method : {"laplacian", "taubin", "implicit"}
        See :func:`laplacian_smooth`, :func:`taubin_smooth`, :func:`implicit_fairing`.
    iterations : int, optional
        Steps (λ|μ pairs for Taubin, implicit solves for ``"implicit"``);
        by default the method's entry in :data:`DEFAULT_ITERATIONS`.
    lam, mu : float
        Step sizes of the explicit methods (``mu`` for Taubin only).
    weights : {"uniform", "cotangent"}
        Explicit methods only; implicit fairing always uses cotangent weights.
    time : float
        Implicit time step in mean squared edge lengths.
    fix_boundary : bool

    Returns
    -------
    (n, 3) float array

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(2)
    >>> smooth(s.vertices, s.faces, method="taubin").shape
    (162, 3)
    """
    if method not in METHODS:
        raise ParameterError(f"unknown smoothing method {method!r} (use {', '.join(METHODS)})")
    if iterations is None:
        iterations = DEFAULT_ITERATIONS[method]
    if method == "laplacian":
        return laplacian_smooth(vertices, faces, iterations, lam, weights, fix_boundary)
    if method == "taubin":
        return taubin_smooth(vertices, faces, iterations, lam, mu, weights, fix_boundary)
    return implicit_fairing(vertices, faces, time, iterations, fix_boundary)
