"""Spectral filtering of mesh geometry: ``X' = E·diag(f(λ))·Eᵀ M X`` (chapter §2.2, §4.2).

The basis ``E`` solves a symmetric (generalised) eigenproblem ``L e = λ M e``:

=============  ==========================  ==========================
``laplacian``  ``L``                       ``M`` (inner product)
=============  ==========================  ==========================
kirchhoff      ``K = D − W``               ``I``
tutte          ``K``                       ``D`` (so ``λ`` are the eigenvalues of ``T = I − D⁻¹W``)
cotangent      ``L_cot``                   lumped mass (manifold harmonics, Vallet & Lévy 2008)
=============  ==========================  ==========================

``E`` is ``M``-orthonormal (``EᵀME = I``), so the spectral coefficients are
``Eᵀ M X`` and ``E⁻¹ = EᵀM``. For the Tutte operator this makes
``E·diag((1 − λ/2)^m)·EᵀD`` *equal* to ``(I − ½T)^m``, i.e. ``m`` steps of the
chapter's Laplacian smoothing.

A :class:`Response` says how many of the lowest eigenpairs it depends on and
what gain applies past them (its ``tail``), so that on large meshes only those
are computed with a sparse solver: with ``E_k`` the lowest ``k``,
``X' = tail·X + E_k·diag(f − tail)·E_kᵀ M X``.

A response that is a function of ``λ`` alone (heat, smoothing steps, an
expression without ``i``) is a function of the operator ``A = M⁻¹L`` itself,
``X' = f(A) X``, and needs no eigenpairs: :func:`chebyshev_fit` finds a
Chebyshev polynomial ``p`` with ``|f − p| ≤ ε·max|f|`` on ``[0, λ_max]``
(``λ_max`` a Gershgorin bound), and ``p(A) X`` costs ``deg p`` sparse products.
``A`` is self-adjoint in the ``M`` inner product, so the filtered positions
are within ``ε·max|f|·‖X − c‖_M`` of the exact spectral result.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp

from . import laplacian as lap
from .eigenbasis import dense_eigenpairs, parse_count, requested_count, sparse_lowest_eigenpairs
from .errors import ParameterError
from .mesh_io import validate

LAPLACIANS = tuple(lap.OPERATORS)
# Largest mesh for a dense LAPACK solve (O(n³) time, 8n² bytes: ~130 MB and tens of seconds at 4000).
DENSE_LIMIT = 4000
# Most eigenpairs asked of shift-invert Lanczos; its workspace is ≈ 2k vectors of length n.
SPARSE_LIMIT = 1500
# Largest gain error a polynomial filter may make on the operator's spectrum, relative to max |f|:
# far below any file's precision, and the filtered positions inherit it (module docstring).
CHEBYSHEV_TOLERANCE = 1e-10
# Highest polynomial degree tried; each degree is one sparse product (about 1 ms on horse's 48k vertices).
MAX_CHEBYSHEV_DEGREE = 2048
# The fit is checked on this many points per degree (and at least 4096) spread over [0, λ_max].
CHEBYSHEV_CHECKS_PER_DEGREE = 16


@dataclass(frozen=True)
class Response:
    """A spectral filter: gains ``f(λ, i)`` and the part of the spectrum they need.

    Attributes
    ----------
    gains : callable ``(lam, i, n) -> (k,) array``
        ``lam`` the ascending eigenvalues, ``i`` their 1-based indices (the
        chapter's ``i = 1..n``), ``n`` the number of vertices. When
        ``eigenvalue_only``, ``i`` may be None and ``lam`` any values ``>= 0``.
    description : str
        Human-readable, e.g. ``"lowpass 300"``.
    count : int or float or None
        The filter depends only on the lowest ``count`` eigenpairs (a float in
        ``(0, 1]`` is a fraction of ``n``); ``None`` means the whole spectrum.
    tail : float
        Gain applied to everything past the computed eigenpairs.
    eigenvalue_only : bool
        The gains are a function of ``λ`` (and ``n``) alone, not of the
        index: the filter is a function of the operator and can be applied
        without eigenpairs (:func:`chebyshev_filter`).
    """

    gains: Callable
    description: str
    count: int | float | None = None
    tail: float = 0.0
    eigenvalue_only: bool = False

    def needed(self, n):
        """Number of lowest eigenpairs this response needs on an ``n``-vertex mesh, or None for all."""
        return None if self.count is None else _resolve_count(self.count, n, self.description)


def _resolve_count(count, n, description):
    """:func:`eigenbasis.requested_count` (the codec's rule), checked against ``n``."""
    k = requested_count(count, n)
    if k > n:
        raise ParameterError(f"{description} needs {k} coefficients but the mesh has {n} vertices")
    return k


def lowpass_response(keep):
    """Ideal lowpass: keep the first ``keep`` coefficients, zero the rest.

    Parameters
    ----------
    keep : int or float
        A fraction in ``(0, 1]`` of the vertex count (so 1 keeps everything),
        or a whole count above 1: :func:`eigenbasis.parse_count`, the rule of
        the codec's ``--keep`` too.

    Returns
    -------
    Response

    Examples
    --------
    >>> r = lowpass_response(0.5)
    >>> r.gains(np.zeros(4), np.arange(1, 5), 8).tolist()
    [1.0, 1.0, 1.0, 1.0]
    >>> r.needed(8)
    4
    """
    count = parse_count(keep, "lowpass")
    text = f"lowpass {count}" if isinstance(count, int) else f"lowpass {count:g} of the spectrum"

    def gains(lam, i, n):
        return (np.asarray(i) <= _resolve_count(count, n, text)).astype(np.float64)

    return Response(gains, text, count, tail=0.0)


def heat_response(t):
    """Heat kernel ``f = exp(−tλ)``: diffusion for time ``t`` (whole spectrum).

    Examples
    --------
    >>> heat_response(1.0).gains(np.array([0.0, 1.0]), np.array([1, 2]), 2).round(4).tolist()
    [1.0, 0.3679]
    """
    t = float(t)
    if not np.isfinite(t) or t < 0:
        raise ParameterError(f"heat time must be a non-negative number, got {t}")
    return Response(lambda lam, i, n: np.exp(-t * np.asarray(lam, dtype=np.float64)), f"heat t={t:g}",
                    eigenvalue_only=True)


def smooth_steps_response(m, step=0.5):
    """``f = (1 − step·λ)^m``: ``m`` explicit Laplacian-smoothing steps (eq. 8; ``step = ½``).

    Equals :func:`spectralc.smoothing.laplacian_smooth` with uniform weights when
    used with the Tutte operator.

    Examples
    --------
    >>> smooth_steps_response(2).gains(np.array([0.0, 1.0, 2.0]), np.arange(1, 4), 3).tolist()
    [1.0, 0.25, 0.0]
    """
    if int(m) != m or m < 0:
        raise ParameterError(f"smooth-steps must be a non-negative integer, got {m}")
    m, step = int(m), float(step)
    if not 0 < step <= 1:
        raise ParameterError(f"the smoothing step must be in (0, 1], got {step}")
    return Response(
        lambda lam, i, n: (1.0 - step * np.asarray(lam, dtype=np.float64)) ** m,
        f"{m} smoothing steps (f = (1 - {step:g} lam)^{m})",
        eigenvalue_only=True,
    )


def enhance_response(gain, band):
    """Multiply the coefficients ``a ≤ i ≤ b`` (1-based, inclusive) by ``gain``, keep the others.

    A gain above 1 on a middle band exaggerates features. Only the lowest
    ``b`` eigenpairs are needed.

    Parameters
    ----------
    gain : float
    band : (int, int)
        ``(a, b)`` with ``1 <= a <= b``.

    Examples
    --------
    >>> enhance_response(2.0, (2, 3)).gains(np.zeros(4), np.arange(1, 5), 4).tolist()
    [1.0, 2.0, 2.0, 1.0]
    """
    gain = float(gain)
    a, b = (int(x) for x in band)
    if not np.isfinite(gain):
        raise ParameterError(f"enhance gain must be finite, got {gain}")
    if not 1 <= a <= b:
        raise ParameterError(f"band must be a:b with 1 <= a <= b, got {a}:{b}")

    def gains(lam, i, n):
        i = np.asarray(i)
        return np.where((i >= a) & (i <= b), gain, 1.0)

    return Response(gains, f"enhance x{gain:g} on {a}:{b}", count=b, tail=1.0)


# --- user expressions -------------------------------------------------------

_MAX_EXPRESSION = 500
_BINARY = {
    ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide,
    ast.Pow: np.power, ast.Mod: np.mod,
}
_UNARY = {ast.USub: np.negative, ast.UAdd: np.positive}
_COMPARE = {
    ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater, ast.GtE: np.greater_equal,
    ast.Eq: np.equal, ast.NotEq: np.not_equal,
}
_FUNCTIONS = {
    "exp": np.exp, "log": np.log, "sqrt": np.sqrt, "abs": np.abs, "sin": np.sin, "cos": np.cos,
    "tanh": np.tanh, "min": np.minimum, "max": np.maximum, "where": np.where, "clip": np.clip,
}
_CONSTANTS = {"pi": math.pi, "e": math.e}
_VARIABLES = ("lam", "i", "n")


def _compile(node, text):
    """Turn a whitelisted AST node into a function of the variables dict (no ``eval``)."""

    def refuse(what):
        raise ParameterError(f"cannot use {what} in response {text!r} (allowed: numbers, "
                             f"{', '.join(_VARIABLES)}, {', '.join(_CONSTANTS)}, + - * / ** %, "
                             f"comparisons, and/or, x if c else y, {', '.join(_FUNCTIONS)})")

    if isinstance(node, ast.Expression):
        return _compile(node.body, text)
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            refuse(f"the constant {node.value!r}")
        value = float(node.value)
        if not math.isfinite(value):
            refuse(f"the non-finite number {node.value!r}")
        return lambda env: value
    if isinstance(node, ast.Name):
        if node.id in _VARIABLES:
            return lambda env, name=node.id: env[name]
        if node.id in _CONSTANTS:
            value = _CONSTANTS[node.id]
            return lambda env: value
        refuse(f"the name {node.id!r}")
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        f, a, b = _BINARY[type(node.op)], _compile(node.left, text), _compile(node.right, text)
        return lambda env: f(a(env), b(env))
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
        f, a = _UNARY[type(node.op)], _compile(node.operand, text)
        return lambda env: f(a(env))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
        a = _compile(node.operand, text)
        return lambda env: np.logical_not(a(env)).astype(np.float64)
    if isinstance(node, ast.Compare):
        if not all(type(op) in _COMPARE for op in node.ops):
            refuse("that comparison")
        terms = [_compile(x, text) for x in [node.left, *node.comparators]]
        ops = [_COMPARE[type(op)] for op in node.ops]

        def chained(env):
            values = [t(env) for t in terms]
            result = np.ones(np.broadcast(*values).shape, dtype=bool)
            for op, x, y in zip(ops, values, values[1:]):
                result &= op(x, y)
            return result.astype(np.float64)

        return chained
    if isinstance(node, ast.BoolOp):
        f = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
        terms = [_compile(x, text) for x in node.values]

        def combined(env):
            result = terms[0](env)
            for t in terms[1:]:
                result = f(result, t(env))
            return np.asarray(result, dtype=np.float64)

        return combined
    if isinstance(node, ast.IfExp):
        c, a, b = (_compile(x, text) for x in (node.test, node.body, node.orelse))
        return lambda env: np.where(np.asarray(c(env)) != 0, a(env), b(env))
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in _FUNCTIONS or node.keywords:
            refuse("that call")
        f, args = _FUNCTIONS[node.func.id], [_compile(x, text) for x in node.args]
        return lambda env: f(*[a(env) for a in args])
    refuse(f"'{type(node).__name__}' syntax")


def expression_response(text):
    """A user filter ``f(lam, i, n)`` from an arithmetic expression, parsed safely.

    The expression is parsed with :mod:`ast` and only a whitelist of nodes is
    compiled into numpy calls; nothing is passed to ``eval``. Variables:
    ``lam`` (eigenvalue), ``i`` (1-based index), ``n`` (vertex count).

    Parameters
    ----------
    text : str
        E.g. ``"exp(-50*lam)"``, ``"1 + (i > 20)*(i <= 200)"``, ``"1/(1 + (lam/0.01)**4)"``.

    Returns
    -------
    Response
        Needs the whole spectrum; without ``i`` it is a function of the
        operator (``eigenvalue_only``).

    Examples
    --------
    >>> r = expression_response("where(i <= 2, 1, 0.5) * exp(-lam)")
    >>> r.gains(np.array([0.0, 0.0, 0.0]), np.array([1, 2, 3]), 3).tolist()
    [1.0, 1.0, 0.5]
    """
    text = str(text).strip()
    if not text or len(text) > _MAX_EXPRESSION:
        raise ParameterError(f"a response expression must have 1 to {_MAX_EXPRESSION} characters")
    try:
        tree = ast.parse(text, mode="eval")
        evaluate = _compile(tree, text)
    except SyntaxError as exc:
        raise ParameterError(f"cannot parse response {text!r}: {exc.msg}") from None
    except (RecursionError, MemoryError):
        raise ParameterError(f"response {text!r} is nested too deeply") from None
    except OverflowError:
        raise ParameterError(f"response {text!r} has a number too large for a float") from None

    def values(lam, i, n):
        lam = np.asarray(lam, dtype=np.float64)
        env = {"lam": lam, "i": np.asarray(i, dtype=np.float64), "n": float(n)}
        with np.errstate(all="ignore"):
            try:
                return np.array(np.broadcast_to(np.asarray(evaluate(env), dtype=np.float64), lam.shape))
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"cannot evaluate response {text!r}: {_one_line(exc)}") from None

    def gains(lam, i, n):
        f = values(lam, i, n)
        if not np.all(np.isfinite(f)):
            raise ParameterError(f"response {text!r} is not finite on this spectrum")
        return f

    # Wrong argument counts and the like surface now, before any eigensolve.
    values(np.array([0.0, 1.0]), np.array([1, 2]), 2)
    uses_index = any(isinstance(node, ast.Name) and node.id == "i" for node in ast.walk(tree))
    return Response(gains, f"response {text}", eigenvalue_only=not uses_index)


def _one_line(exc):
    """First line of an exception's message."""
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


# --- eigenbasis and filtering -------------------------------------------------

@dataclass(frozen=True)
class SpectralBasis:
    """The lowest eigenpairs of ``L e = λ M e`` on a mesh.

    Attributes
    ----------
    eigenvalues : (k,) float array, ascending
    vectors : (n, k) float array, ``M``-orthonormal
    mass : (n,) float array
        Diagonal of ``M`` (ones for the Kirchhoff operator).
    solver : str
        ``"dense"`` (LAPACK) or ``"sparse"`` (shift-invert Lanczos).
    """

    eigenvalues: np.ndarray
    vectors: np.ndarray
    mass: np.ndarray
    solver: str

    def coefficients(self, X):
        """Spectral coefficients ``Eᵀ M X``: ``(k, 3)`` for ``(n, 3)`` positions."""
        return self.vectors.T @ (self.mass[:, None] * X)


def plan_eigenpairs(n, response, k=None, dense_limit=DENSE_LIMIT, sparse_limit=SPARSE_LIMIT):
    """Decide how many eigenpairs to compute and with which solver.

    Parameters
    ----------
    n : int
        Vertex count.
    response : Response
    k : int, optional
        Use only the lowest ``k`` eigenpairs (the rest get ``response.tail``);
        by default as many as the response needs.
    dense_limit, sparse_limit : int

    Returns
    -------
    k : int
    solver : {"dense", "sparse"}

    Raises
    ------
    ParameterError
        When ``k > n``, or the filter needs more of the spectrum than a
        sparse solver can give on a mesh too large for a dense one.

    Examples
    --------
    >>> plan_eigenpairs(48485, lowpass_response(300))
    (300, 'sparse')
    """
    needed = response.needed(n)
    if k is not None:
        if int(k) != k or not 1 <= k <= n:
            raise ParameterError(f"the number of eigenpairs must be in 1..{n} (the vertex count), got {k}")
        needed = int(k) if needed is None else min(int(k), needed)
    if n <= dense_limit:
        return (n if needed is None else needed), "dense"
    if needed is None:
        raise ParameterError(
            f"{response.description} needs the whole spectrum, and {n} vertices is above the dense "
            f"limit of {dense_limit}; limit the eigenpairs (--eigenpairs K)"
            + ("" if response.eigenvalue_only else ", or write it in lam alone (it is then a polynomial "
               "of the operator and needs no eigenpairs)")
        )
    if needed > sparse_limit:
        raise ParameterError(
            f"{response.description} needs {needed} eigenpairs of a {n}-vertex mesh; the sparse solver "
            f"is limited to {sparse_limit} (and the dense one to {dense_limit} vertices)"
        )
    return needed, "sparse"


def spectral_basis(vertices, faces, laplacian="tutte", k=None, solver="dense"):
    """Lowest ``k`` eigenpairs of the named operator with the chosen solver.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    laplacian : {"kirchhoff", "tutte", "cotangent"}
    k : int, optional
        All of them when omitted.
    solver : {"dense", "sparse"}

    Returns
    -------
    SpectralBasis

    Examples
    --------
    >>> B = spectral_basis(np.eye(3), np.array([[0, 1, 2]]), "kirchhoff")
    >>> B.eigenvalues.round(12).tolist()
    [0.0, 3.0, 3.0]
    """
    L, mass = lap.operator_pair(laplacian, vertices, faces)
    M = sp.diags(mass)
    k = L.shape[0] if k is None else int(k)
    if solver == "dense":
        lam, E = dense_eigenpairs(L, M, k)
    elif solver == "sparse":
        lam, E = sparse_lowest_eigenpairs(L.tocsc(), k, M.tocsc())
    else:
        raise ParameterError(f"unknown eigensolver {solver!r} (use dense or sparse)")
    return SpectralBasis(lam, E, mass, solver)


def apply_response(basis, X, response):
    """Filter positions in a basis: ``tail·X + E·diag(f − tail)·Eᵀ M X``.

    Parameters
    ----------
    basis : SpectralBasis
    X : (n, 3) float array
    response : Response

    Returns
    -------
    (n, 3) float array
    """
    n, k = basis.vectors.shape
    f = response.gains(basis.eigenvalues, np.arange(1, k + 1), n)
    filtered = basis.vectors @ ((f - response.tail)[:, None] * basis.coefficients(X))
    return filtered + response.tail * X if response.tail else filtered


# --- filters as functions of the operator ---------------------------------------------

def spectrum_bound(L, mass):
    """Gershgorin bound on the largest eigenvalue of ``M⁻¹L``: ``max_i Σ_j |L_ij| / m_i``.

    Examples
    --------
    >>> from spectralc.laplacian import operator_pair
    >>> L, m = operator_pair("tutte", np.eye(3), np.array([[0, 1, 2]]))
    >>> spectrum_bound(L, m)
    2.0
    """
    if L.shape[0] == 0:
        return 0.0
    return float((np.asarray(abs(L).sum(axis=1)).ravel() / mass).max())


@dataclass(frozen=True)
class ChebyshevFit:
    """A Chebyshev polynomial standing in for a response on ``[0, lam_max]``.

    Attributes
    ----------
    coefficients : (d + 1,) float array
        In the Chebyshev basis of ``[0, lam_max]``.
    lam_max : float
    error : float
        Bound on ``max |f − p|`` relative to ``max |f|``: measured on the
        check grid, plus the sum of the coefficients dropped after it.
    """

    coefficients: np.ndarray
    lam_max: float
    error: float

    @property
    def degree(self):
        return len(self.coefficients) - 1


def chebyshev_fit(f, lam_max, tolerance=CHEBYSHEV_TOLERANCE, max_degree=MAX_CHEBYSHEV_DEGREE):
    """Chebyshev interpolant of ``f`` on ``[0, lam_max]`` within tolerance, its negligible tail dropped.

    Degrees 8, 16, ... are tried in turn; the first one within ``tolerance``
    is kept, shortened while the dropped coefficients still fit in it.

    Parameters
    ----------
    f : callable ``(lam) -> array``
    lam_max : float, >= 0
    tolerance : float
        Largest ``max |f − p| / max |f|`` accepted, checked on
        ``max(4096, 16·degree)`` evenly spread points.
    max_degree : int

    Returns
    -------
    ChebyshevFit or None
        None when no degree up to ``max_degree`` is close enough (a response
        that is not smooth on the interval) or ``f`` is not finite there.

    Examples
    --------
    >>> fit = chebyshev_fit(lambda lam: np.exp(-5 * lam), 2.0)
    >>> fit.degree, bool(fit.error < 1e-10)
    (17, True)
    """
    def finite(x):
        """``f`` at the points ``x`` of [−1, 1] mapped onto [0, lam_max], or None where it is not finite."""
        try:
            values = np.asarray(f((x + 1) * (lam_max / 2)), dtype=np.float64)
        except ParameterError:
            return None
        return values if np.all(np.isfinite(values)) else None

    if lam_max <= 0:
        value = finite(-np.ones(1))
        return None if value is None else ChebyshevFit(value[:1].copy(), 0.0, 0.0)
    degree = 8
    while degree <= max_degree:
        # Interpolation at the Chebyshev points of the first kind (discrete orthogonality of T_k there).
        nodes = np.polynomial.chebyshev.chebpts1(degree + 1)
        at_nodes = finite(nodes)
        x = np.linspace(-1.0, 1.0, max(4096, CHEBYSHEV_CHECKS_PER_DEGREE * degree))
        exact = finite(x)
        if at_nodes is None or exact is None:
            return None
        coefficients = np.polynomial.chebyshev.chebvander(nodes, degree).T @ at_nodes * (2.0 / (degree + 1))
        coefficients[0] /= 2
        scale = max(float(np.abs(exact).max()), np.finfo(float).tiny)
        error = float(np.abs(np.polynomial.chebyshev.chebval(x, coefficients) - exact).max()) / scale
        if error <= tolerance:
            # |T_k| ≤ 1 on the interval, so dropping a tail adds at most its coefficients' sum.
            dropped = np.cumsum(np.abs(coefficients[::-1]))[::-1] / scale  # dropped[j]: cost of keeping c[:j]
            keep = int(np.argmax(error + np.append(dropped[1:], 0.0) <= tolerance)) + 1
            bound = error + (dropped[keep] if keep < len(coefficients) else 0.0)
            return ChebyshevFit(coefficients[:keep].copy(), float(lam_max), float(bound))
        degree *= 2
    return None


def chebyshev_filter(L, mass, X, fit, gain_at_zero):
    """``p(M⁻¹L) X`` for a fitted polynomial, by the three-term Chebyshev recurrence.

    The bounding-box centre ``c`` is filtered exactly (``A·1 = 0``, so
    ``f(A) c = f(0) c``), which keeps the error relative to the shape, not to
    its distance from the origin.

    Parameters
    ----------
    L : (n, n) sparse matrix
    mass : (n,) float array
    X : (n, 3) float array
    fit : ChebyshevFit
    gain_at_zero : float
        ``f(0)``.

    Returns
    -------
    (n, 3) float array
    """
    centre = (X.max(axis=0) + X.min(axis=0)) / 2 if len(X) else np.zeros(X.shape[1])
    Y = X - centre
    c = fit.coefficients
    if fit.degree == 0:
        return c[0] * Y + gain_at_zero * centre
    # Â = (2/λ_max)·M⁻¹L − I maps the spectrum onto [−1, 1], where |T_k| ≤ 1.
    scale = (2.0 / fit.lam_max) / mass[:, None]

    def shifted(Z):
        return scale * (L @ Z) - Z

    previous, current = Y, shifted(Y)
    out = c[0] * previous + c[1] * current
    for ck in c[2:]:
        previous, current = current, 2.0 * shifted(current) - previous
        out += ck * current
    return out + gain_at_zero * centre


@dataclass(frozen=True)
class FilteredMesh:
    """The result of :func:`filter_mesh`: new positions and how they were computed.

    Attributes
    ----------
    vertices : (n, 3) float array
    solver : {"dense", "sparse", "chebyshev"}
    eigenpairs : int
        Number computed (0 for ``"chebyshev"``).
    fit : ChebyshevFit or None
        The polynomial, for ``"chebyshev"``.
    basis : SpectralBasis or None
        The eigenpairs, for ``"dense"`` and ``"sparse"``.
    """

    vertices: np.ndarray
    solver: str
    eigenpairs: int
    fit: ChebyshevFit | None = None
    basis: SpectralBasis | None = None


def filter_mesh(vertices, faces, response, laplacian="tutte", k=None, dense_limit=DENSE_LIMIT):
    """Filter a mesh's geometry; say how (see :func:`spectral_filter` for the parameters).

    A response of ``λ`` alone, with no ``k``, is applied as a Chebyshev
    polynomial of the operator at any mesh size; one that no polynomial of
    degree ``MAX_CHEBYSHEV_DEGREE`` follows falls back to the dense eigenbasis
    on small meshes and is refused on large ones. Other responses use the
    eigenpairs they need (:func:`plan_eigenpairs`).

    Returns
    -------
    FilteredMesh
    """
    V, F = validate(vertices, faces)
    n = len(V)
    if k is None and response.eigenvalue_only:
        L, mass = lap.operator_pair(laplacian, V, F)
        lam_max = spectrum_bound(L, mass)
        fit = chebyshev_fit(lambda lam: response.gains(lam, None, n), lam_max)
        if fit is not None:
            gain_at_zero = float(response.gains(np.zeros(1), None, n)[0])
            return FilteredMesh(chebyshev_filter(L, mass, V, fit, gain_at_zero), "chebyshev", 0, fit=fit)
        if n > dense_limit:
            raise ParameterError(
                f"{response.description} is not within {CHEBYSHEV_TOLERANCE:g} of a polynomial of degree "
                f"{MAX_CHEBYSHEV_DEGREE} on this operator's spectrum [0, {lam_max:.3g}], and {n} vertices is "
                f"above the dense limit of {dense_limit}; filter with the lowest K eigenpairs instead "
                f"(--eigenpairs K), or use a smoother response"
            )
    k, solver = plan_eigenpairs(n, response, k, dense_limit)
    basis = spectral_basis(V, F, laplacian, k, solver)
    return FilteredMesh(apply_response(basis, V, response), solver, k, basis=basis)


def spectral_filter(vertices, faces, response, laplacian="tutte", k=None, dense_limit=DENSE_LIMIT):
    """Filter a mesh's geometry in a Laplacian eigenbasis; returns new vertices.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    response : Response
        From :func:`lowpass_response`, :func:`heat_response`,
        :func:`smooth_steps_response`, :func:`enhance_response` or
        :func:`expression_response`.
    laplacian : {"kirchhoff", "tutte", "cotangent"}
    k : int, optional
        Use only the lowest ``k`` eigenpairs.
    dense_limit : int
        Meshes up to this many vertices may use the dense solver; larger ones
        the sparse shift-invert solver, for responses that need few
        eigenpairs. Responses of ``λ`` alone need none at any size: they are
        applied as a polynomial of the operator, within
        ``CHEBYSHEV_TOLERANCE`` of the exact filter.

    Returns
    -------
    (n, 3) float array

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(1)
    >>> V = spectral_filter(s.vertices, s.faces, lowpass_response(1.0))
    >>> bool(np.allclose(V, s.vertices))
    True
    """
    return filter_mesh(vertices, faces, response, laplacian, k, dense_limit).vertices


def filter_spectrum(vertices, faces, response, laplacian="tutte", k=None, dense_limit=DENSE_LIMIT, basis=None):
    """Eigenvalues, spectral coefficients and filter gains, for plots like the chapter's Figure 8.

    Parameters
    ----------
    vertices, faces, response, laplacian, k, dense_limit
        As for :func:`spectral_filter`.
    basis : SpectralBasis, optional
        Eigenpairs already computed (e.g. :attr:`FilteredMesh.basis`), used
        instead of solving again.

    Returns
    -------
    eigenvalues : (k,) float array
    coefficients : (k, 3) float array
        ``Eᵀ M X`` for x, y, z.
    gains : (k,) float array
        ``f(λ_i, i)``.
    """
    V, F = validate(vertices, faces)
    if basis is None:
        k, solver = plan_eigenpairs(len(V), response, k, dense_limit)
        basis = spectral_basis(V, F, laplacian, k, solver)
    gains = response.gains(basis.eigenvalues, np.arange(1, len(basis.eigenvalues) + 1), len(V))
    return basis.eigenvalues, basis.coefficients(V), gains
