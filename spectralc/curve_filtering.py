"""Filtering and smoothing of contours (chapter §1.1 and §2.2).

Filtering is eq. 8 with any response: ``X' = E diag(f(λ)) Eᵀ X`` in the
closed-form eigenbasis of :mod:`spectralc.curve_transform` (FFT, no
eigensolver, any length). The responses are the mesh filter's
(:mod:`spectralc.filtering`), evaluated at the 1D Laplacian's eigenvalues.

Smoothing is the chapter's Laplacian smoothing done in space, as written:
``v ← v + λ δ(v)`` with ``δ(v_i) = ½(v_{i−1} + v_{i+1}) − v_i`` (eq. 2),
i.e. ``X ← (I − λL) X`` with the sparse 1D Laplacian. For ``λ = ½`` and
``m`` steps that *is* the filter ``(1 − λ_i/2)^m`` (eq. 8), which the test
suite checks, and it converges to the centroid of a closed contour.
An open contour uses ``J(1, 1, 0)`` (reflecting ends), under which its end
points move too, unless they are fixed.
"""

from __future__ import annotations

import numpy as np

from . import curve_transform
from .curve_io import Curve
from .errors import ParameterError

METHODS = ("laplacian", "taubin")


def spectrum(curve):
    """Eigenvalues and spectral coefficients of one polyline: ``(n,)`` and ``(n, 3)`` arrays."""
    n = len(curve)
    return curve_transform.eigenvalues(n, curve.closed), curve_transform.analyse(curve.points, curve.closed)


def response_gains(response, n, closed):
    """Gains of a :class:`spectralc.filtering.Response` on an ``n``-point contour, pairs kept together.

    Examples
    --------
    >>> from spectralc.filtering import lowpass_response
    >>> response_gains(lowpass_response(4), 7, closed=True).tolist()   # 4 would split the pair (4, 5)
    [1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0]
    """
    response.needed(n)  # refuses a count larger than the contour
    lam = curve_transform.eigenvalues(n, closed)
    # The whole spectrum is at hand, so the gains apply everywhere (no tail).
    gains = np.asarray(response.gains(lam, np.arange(1, n + 1), n), dtype=np.float64)
    return curve_transform.pair_gains(np.broadcast_to(gains, (n,)), closed)


def spectral_filter(curves, response):
    """Filter every polyline with ``response`` (eq. 8 with any ``f``).

    Parameters
    ----------
    curves : list of Curve
    response : spectralc.filtering.Response

    Returns
    -------
    list of Curve
        Same point counts, order and closed flags.

    Examples
    --------
    >>> from spectralc.filtering import lowpass_response
    >>> t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> wobbly = Curve(np.c_[np.cos(t), np.sin(t) + 0.1 * np.sin(9 * t), 0 * t], closed=True)
    >>> out = spectral_filter([wobbly], lowpass_response(3))[0]
    >>> bool(np.allclose(out.points[:, 1], np.sin(t)))
    True
    """
    out = []
    for c in curves:
        gains = response_gains(response, len(c), c.closed)
        out.append(Curve(curve_transform.apply_gains(c.points, c.closed, gains), c.closed))
    return out


def laplacian_steps(points, closed, iterations, lam, mu=None, fix_ends=False):
    """``iterations`` steps of ``X ← (I − lam L) X`` (then ``(I − mu L)`` each, for Taubin's λ|μ)."""
    L = curve_transform.laplacian(len(points), closed)
    X = np.array(points, dtype=np.float64)
    ends = X[[0, -1]].copy()
    for _ in range(int(iterations)):
        for step in (lam,) if mu is None else (lam, mu):
            X -= step * (L @ X)
            if fix_ends and not closed:
                X[[0, -1]] = ends
    return X


def smooth(curves, method="laplacian", iterations=10, lam=0.5, mu=-0.53, fix_boundary=False):
    """Laplacian (eqs. 1–4) or Taubin λ|μ smoothing of every polyline, in space.

    Parameters
    ----------
    curves : list of Curve
    method : {"laplacian", "taubin"}
    iterations : int
        Steps (λ|μ pairs for Taubin).
    lam : float in (0, 1]
        Step size; ½ is the chapter's (two midpoint steps, eq. 1).
    mu : float
        Taubin's negative step.
    fix_boundary : bool
        Keep the end points of open polylines in place.

    Returns
    -------
    list of Curve

    Examples
    --------
    >>> sq = Curve(np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), closed=True)
    >>> smooth([sq], iterations=200)[0].points.round(6).tolist()[0]   # the centroid
    [0.5, 0.5, 0.0]
    """
    if method not in METHODS:
        raise ParameterError(f"contours are smoothed with {' or '.join(METHODS)}, not {method!r}")
    if int(iterations) != iterations or iterations < 0:
        raise ParameterError(f"iterations must be a non-negative integer, got {iterations}")
    if not (np.isfinite(lam) and 0 < lam <= 1):
        raise ParameterError(f"--lambda must be in (0, 1], got {lam}")
    if method == "taubin" and not (np.isfinite(mu) and mu < -lam):
        raise ParameterError(f"--mu must be negative and larger in magnitude than --lambda, got {mu}")
    return [Curve(laplacian_steps(c.points, c.closed, iterations, lam, mu if method == "taubin" else None,
                                  fix_boundary), c.closed) for c in curves]
