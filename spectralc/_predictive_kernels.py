"""Parallelogram prediction kernels (numba) for :mod:`spectralc.predictive`.

Both directions run the same :func:`_predict_one`, in integer arithmetic
only, so the encoder's predictions and the decoder's are identical on every
machine. The encoder knows every level up front (:func:`residuals`); the
decoder needs each vertex's predecessors first, which is why the vertex loop
is sequential (:func:`reconstruct`).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _predict_one(q, v, axis, term_ptr, term_abc, nb_ptr, nb_idx, choice):
    """Prediction of level ``q[v, axis]`` from the levels of vertices before ``v``.

    ``choice[v]`` 0 averages every parallelogram of ``v``; ``i > 0`` takes its ``i``-th alone.
    """
    if choice[v] > 0:
        t = term_ptr[v] + choice[v] - 1
        return q[term_abc[t, 0], axis] + q[term_abc[t, 1], axis] - q[term_abc[t, 2], axis]
    k = term_ptr[v + 1] - term_ptr[v]
    if k > 0:
        total = 0
        for t in range(term_ptr[v], term_ptr[v + 1]):
            total += q[term_abc[t, 0], axis] + q[term_abc[t, 1], axis] - q[term_abc[t, 2], axis]
        return (total + k // 2) // k
    k = nb_ptr[v + 1] - nb_ptr[v]
    if k > 0:
        total = 0
        for t in range(nb_ptr[v], nb_ptr[v + 1]):
            total += q[nb_idx[t], axis]
        return (total + k // 2) // k
    return q[v - 1, axis] if v > 0 else 0


@numba.njit(cache=True)
def residuals(q, term_ptr, term_abc, nb_ptr, nb_idx, choice):
    """Levels minus their predictions, ``(n, 3)`` int64 (the encoder's side)."""
    n = q.shape[0]
    r = np.empty_like(q)
    for v in range(n):
        for axis in range(3):
            r[v, axis] = q[v, axis] - _predict_one(q, v, axis, term_ptr, term_abc, nb_ptr, nb_idx, choice)
    return r


@numba.njit(cache=True)
def reconstruct(r, term_ptr, term_abc, nb_ptr, nb_idx, choice):
    """Levels from residuals, vertex by vertex in index order (the decoder's side)."""
    n = r.shape[0]
    q = np.zeros_like(r)
    for v in range(n):
        for axis in range(3):
            q[v, axis] = r[v, axis] + _predict_one(q, v, axis, term_ptr, term_abc, nb_ptr, nb_idx, choice)
    return q
