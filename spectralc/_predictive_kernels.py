"""Parallelogram prediction kernels for :mod:`spectralc.predictive` (numba, or Python: :mod:`spectralc._kernels`).

Both directions run the same :func:`_predict_one`, in integer arithmetic
only, so the encoder's predictions and the decoder's are identical on every
machine. The encoder knows every level up front (:func:`residuals`); the
decoder needs each vertex's predecessors first, which is why the vertex loop
is sequential (:func:`reconstruct`).
"""

from __future__ import annotations

from ._kernels import kernel
import numpy as np


@kernel(cache=True, inline="always")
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


@kernel(cache=True)
def residuals(q, term_ptr, term_abc, nb_ptr, nb_idx, choice):
    """Levels minus their predictions, ``(n, 3)`` int64 (the encoder's side)."""
    n = q.shape[0]
    r = np.empty_like(q)
    for v in range(n):
        for axis in range(3):
            r[v, axis] = q[v, axis] - _predict_one(q, v, axis, term_ptr, term_abc, nb_ptr, nb_idx, choice)
    return r


def _segment_sums(values, ptr):
    """Sums of ``values[ptr[v]:ptr[v + 1]]`` for every ``v`` (int64; a cumulative sum's wrap-around cancels)."""
    total = np.zeros((len(values) + 1,) + values.shape[1:], np.int64)
    np.cumsum(values, axis=0, out=total[1:])
    return total[ptr[1:]] - total[ptr[:-1]]


def _predictions(q, term_ptr, term_abc, nb_ptr, nb_idx, choice):
    """Every vertex's :func:`_predict_one`, ``(n, 3)`` int64, from levels all known (the encoder's side) in numpy."""
    n = q.shape[0]
    term_abc = term_abc.reshape(-1, 3)
    parallelogram = q[term_abc[:, 0]] + q[term_abc[:, 1]] - q[term_abc[:, 2]]
    k = np.diff(term_ptr)
    k_nb = np.diff(nb_ptr)
    pred = np.zeros_like(q)
    pred[1:] = q[:-1]  # the first vertex of a component: the one before it (0 for vertex 0)
    mean = (k == 0) & (k_nb > 0)
    if mean.any():
        sums = _segment_sums(q[nb_idx], nb_ptr)[mean]
        pred[mean] = (sums + (k_nb[mean] // 2)[:, None]) // k_nb[mean][:, None]
    averaged = k > 0
    if averaged.any():
        sums = _segment_sums(parallelogram, term_ptr)[averaged]
        pred[averaged] = (sums + (k[averaged] // 2)[:, None]) // k[averaged][:, None]
    chosen = np.flatnonzero(choice > 0)
    pred[chosen] = parallelogram[term_ptr[chosen] + choice[chosen] - 1]
    return pred


@residuals.vectorised
def _residuals_numpy(q, term_ptr, term_abc, nb_ptr, nb_idx, choice):
    """:func:`residuals` in numpy, for Python runs (the loops cost 0.04 s on 1,000 vertices)."""
    return q - _predictions(q, term_ptr, term_abc, nb_ptr, nb_idx, choice)


@kernel(cache=True)
def reconstruct(r, term_ptr, term_abc, nb_ptr, nb_idx, choice):
    """Levels from residuals, vertex by vertex in index order (the decoder's side)."""
    n = r.shape[0]
    q = np.zeros_like(r)
    for v in range(n):
        for axis in range(3):
            q[v, axis] = r[v, axis] + _predict_one(q, v, axis, term_ptr, term_abc, nb_ptr, nb_idx, choice)
    return q


@reconstruct.vectorised
def _reconstruct_lists(r, term_ptr, term_abc, nb_ptr, nb_idx, choice):
    """:func:`reconstruct` on Python ints and lists, for Python runs (the loops on numpy scalars cost 3x more).

    Python's integers do not wrap where int64 does: unless every level,
    residual and sum of a vertex's terms provably stays inside int64 (the
    largest magnitude times ``3 k + 1`` for the most terms ``k`` a vertex
    averages), as every valid file's do, the loops decide instead.
    """
    n = r.shape[0]
    residual = r.tolist()
    ptr, abc = term_ptr.tolist(), term_abc.reshape(-1, 3).tolist()
    nbp, nbi, chosen = nb_ptr.tolist(), nb_idx.tolist(), choice.tolist()
    q = [(0, 0, 0)] * n
    largest = 0
    for v in range(n):
        rx, ry, rz = residual[v]
        c, first, last = chosen[v], ptr[v], ptr[v + 1]
        if c > 0:
            a, b, o = abc[first + c - 1]
            qa, qb, qo = q[a], q[b], q[o]
            level = (rx + qa[0] + qb[0] - qo[0], ry + qa[1] + qb[1] - qo[1], rz + qa[2] + qb[2] - qo[2])
        elif last > first:
            k = last - first
            sx = sy = sz = 0
            for t in range(first, last):
                a, b, o = abc[t]
                qa, qb, qo = q[a], q[b], q[o]
                sx += qa[0] + qb[0] - qo[0]
                sy += qa[1] + qb[1] - qo[1]
                sz += qa[2] + qb[2] - qo[2]
            level = (rx + (sx + k // 2) // k, ry + (sy + k // 2) // k, rz + (sz + k // 2) // k)
            largest = max(largest, k)
        elif nbp[v + 1] > nbp[v]:
            k = nbp[v + 1] - nbp[v]
            sx = sy = sz = 0
            for t in range(nbp[v], nbp[v + 1]):
                qa = q[nbi[t]]
                sx += qa[0]
                sy += qa[1]
                sz += qa[2]
            level = (rx + (sx + k // 2) // k, ry + (sy + k // 2) // k, rz + (sz + k // 2) // k)
            largest = max(largest, k)
        else:
            qp = q[v - 1] if v > 0 else (0, 0, 0)
            level = (rx + qp[0], ry + qp[1], rz + qp[2])
        q[v] = level
    try:
        levels = np.array(q, dtype=np.int64).reshape(n, 3)
        exact = not n or (max(-int(levels.min()), int(levels.max()), -int(r.min()), int(r.max()))
                          * (3 * max(largest, 1) + 1) < 1 << 63)
    except OverflowError:
        exact = False
    if exact:
        return levels
    with np.errstate(over="ignore"):  # int64 wraps, silently as in numba
        return reconstruct.py_func(r, term_ptr, term_abc, nb_ptr, nb_idx, choice)


# --- the prediction-degree traversal and the context-sequential coder (modes 2, 3) ----


@kernel(cache=True)
def _grown(pool):
    """``pool`` (2, k) with twice the columns (the stacks' linked entries)."""
    grown = np.empty((2, 2 * pool.shape[1]), np.int64)
    grown[:, : pool.shape[1]] = pool
    return grown


@kernel(cache=True)
def degree_order(faces, n, cap):
    """Coding order of the vertices: the one with the most parallelograms available first.

    ``faces`` are the distinct non-degenerate triangles, each sorted, rows
    sorted (the canonical face list of :func:`predictive.degree_order`). A
    vertex's *degree* is how many parallelograms it has among the visited
    vertices, its *contacts* how many (visited vertex, face) pairs it shares
    a face with. Buckets: with degree 0, ``min(contacts, 2)``; else
    ``2 + min(degree, cap)``. The next vertex is the top of the highest
    non-empty bucket's stack (last pushed first; an entry whose vertex is
    visited or now in another bucket skipped); with every stack empty, the
    lowest unvisited vertex.
    """
    m = faces.shape[0]
    ptr = np.zeros(n + 1, np.int64)
    for f in range(m):
        for k in range(3):
            ptr[faces[f, k] + 1] += 1
    for i in range(n):
        ptr[i + 1] += ptr[i]
    vf = np.empty(3 * m, np.int64)
    fill = ptr[:-1].copy()
    for f in range(m):
        for k in range(3):
            vf[fill[faces[f, k]]] = f
            fill[faces[f, k]] += 1
    visited = np.zeros(n, np.bool_)
    degree = np.zeros(n, np.int64)
    contacts = np.zeros(n, np.int64)
    n_buckets = cap + 3
    head = np.full(n_buckets, -1, np.int64)
    pool = np.empty((2, 4 * n + 16), np.int64)  # stack entries: vertex, next entry
    used = 0
    order = np.empty(n, np.int64)
    lowest = 0
    for it in range(n):
        v = -1
        for b in range(n_buckets - 1, 0, -1):
            while head[b] >= 0:
                u = pool[0, head[b]]
                head[b] = pool[1, head[b]]
                if not visited[u] and b == (min(contacts[u], 2) if degree[u] == 0 else 2 + min(degree[u], cap)):
                    v = u
                    break
            if v >= 0:
                break
        if v < 0:
            while visited[lowest]:
                lowest += 1
            v = lowest
        visited[v] = True
        order[it] = v
        for j in range(ptr[v], ptr[v + 1]):
            f = vf[j]
            for k in range(3):
                x = faces[f, k]
                if x == v or not visited[x]:
                    continue
                y = faces[f, 0] + faces[f, 1] + faces[f, 2] - v - x
                if not visited[y]:
                    # New visited edge (v, x): y gains one parallelogram per other face on it with a visited corner.
                    for jj in range(ptr[v], ptr[v + 1]):
                        g = vf[jj]
                        if g != f and (faces[g, 0] == x or faces[g, 1] == x or faces[g, 2] == x):
                            z = faces[g, 0] + faces[g, 1] + faces[g, 2] - v - x
                            if visited[z]:
                                degree[y] += 1
                                if used == pool.shape[1]:
                                    pool = _grown(pool)
                                pool[0, used], pool[1, used] = y, head[2 + min(degree[y], cap)]
                                head[2 + min(degree[y], cap)] = used
                                used += 1
                elif x < y:
                    # f is now whole: every other face on its edge (x, y) gives its third corner w one.
                    for jj in range(ptr[x], ptr[x + 1]):
                        g = vf[jj]
                        if g != f and (faces[g, 0] == y or faces[g, 1] == y or faces[g, 2] == y):
                            w = faces[g, 0] + faces[g, 1] + faces[g, 2] - x - y
                            if not visited[w]:
                                degree[w] += 1
                                if used == pool.shape[1]:
                                    pool = _grown(pool)
                                pool[0, used], pool[1, used] = w, head[2 + min(degree[w], cap)]
                                head[2 + min(degree[w], cap)] = used
                                used += 1
        for j in range(ptr[v], ptr[v + 1]):
            f = vf[j]
            for k in range(3):
                u = faces[f, k]
                if u != v and not visited[u]:
                    contacts[u] += 1
                    if degree[u] == 0 and contacts[u] <= 2:
                        if used == pool.shape[1]:
                            pool = _grown(pool)
                        pool[0, used], pool[1, used] = u, head[contacts[u]]
                        head[contacts[u]] = used
                        used += 1
    return order


@degree_order.vectorised
def _degree_order_lists(faces, n, cap):
    """:func:`degree_order` on flat Python lists, for Python runs (the loops on numpy scalars cost 0.04 s on 2,000 triangles).

    The same traversal step by step (it is sequential: each vertex's buckets
    depend on every vertex before it): a vertex's faces in ascending order,
    each bucket's stack a list (last pushed popped first). Flat lists of
    ints only, so that the traversal allocates no containers for the
    garbage collector to sweep (a full collection in a CLI process that
    has imported scipy tripled its time).
    """
    corners = np.asarray(faces, dtype=np.int64).reshape(-1)
    n_buckets = cap + 3
    # Each vertex's faces, ascending: its corners sorted stably by vertex.
    vf = (np.argsort(corners, kind="stable") // 3).tolist()
    ptr = np.concatenate([[0], np.cumsum(np.bincount(corners, minlength=n))]).tolist()
    c = corners.tolist()
    visited = [False] * n
    degree = [0] * n
    contacts = [0] * n
    stacks = [[] for _ in range(n_buckets)]
    order = [0] * n
    lowest = 0
    for it in range(n):
        v = -1
        for b in range(n_buckets - 1, 0, -1):
            stack = stacks[b]
            while stack:
                u = stack.pop()
                if not visited[u] and b == (min(contacts[u], 2) if degree[u] == 0 else 2 + min(degree[u], cap)):
                    v = u
                    break
            if v >= 0:
                break
        if v < 0:
            while visited[lowest]:
                lowest += 1
            v = lowest
        visited[v] = True
        order[it] = v
        first, last = ptr[v], ptr[v + 1]
        for j in range(first, last):
            f3 = 3 * vf[j]
            corner_sum = c[f3] + c[f3 + 1] + c[f3 + 2]
            for x in (c[f3], c[f3 + 1], c[f3 + 2]):
                if x == v or not visited[x]:
                    continue
                y = corner_sum - v - x
                if not visited[y]:
                    # New visited edge (v, x): y gains one parallelogram per other face on it with a visited corner.
                    for jj in range(first, last):
                        g3 = 3 * vf[jj]
                        if g3 != f3 and (c[g3] == x or c[g3 + 1] == x or c[g3 + 2] == x) and \
                                visited[c[g3] + c[g3 + 1] + c[g3 + 2] - v - x]:
                            degree[y] += 1
                            stacks[2 + min(degree[y], cap)].append(y)
                elif x < y:
                    # f is now whole: every other face on its edge (x, y) gives its third corner w one.
                    for jj in range(ptr[x], ptr[x + 1]):
                        g3 = 3 * vf[jj]
                        if g3 != f3 and (c[g3] == y or c[g3 + 1] == y or c[g3 + 2] == y):
                            w = c[g3] + c[g3 + 1] + c[g3 + 2] - x - y
                            if not visited[w]:
                                degree[w] += 1
                                stacks[2 + min(degree[w], cap)].append(w)
        for j in range(first, last):
            f3 = 3 * vf[j]
            for u in (c[f3], c[f3 + 1], c[f3 + 2]):
                if u != v and not visited[u]:
                    contacts[u] += 1
                    if degree[u] == 0 and contacts[u] <= 2:
                        stacks[contacts[u]].append(u)
    return np.array(order, dtype=np.int64)


@kernel(cache=True, inline="always")
def _spread_bucket(q, v, term_ptr, term_abc, n_buckets):
    """Spread bucket of ``v``: ``min(bit_length(s), n_buckets − 1)``, ``s`` the largest disagreement of its parallelograms.

    ``s`` is the largest, over the axes, of the range of the parallelograms' predictions.
    """
    spread = 0
    for axis in range(3):
        lo = hi = 0
        for t in range(term_ptr[v], term_ptr[v + 1]):
            p = q[term_abc[t, 0], axis] + q[term_abc[t, 1], axis] - q[term_abc[t, 2], axis]
            if t == term_ptr[v] or p < lo:
                lo = p
            if t == term_ptr[v] or p > hi:
                hi = p
        spread = max(spread, hi - lo)
    b = 0
    while spread > 0 and b < n_buckets - 1:
        spread >>= 1
        b += 1
    return b


@kernel(cache=True, inline="always")
def _vertex_class(q, v, term_ptr, nb_ptr, term_abc, n_buckets):
    """Class of ``v`` before its choice, and its spread bucket (−1 with fewer than two parallelograms)."""
    k = term_ptr[v + 1] - term_ptr[v]
    if k >= 2:
        b = _spread_bucket(q, v, term_ptr, term_abc, n_buckets)
        return 3 + b, b
    if k == 1:
        return 2, -1
    return (1 if nb_ptr[v + 1] > nb_ptr[v] else 0), -1


@kernel(cache=True)
def classed_residuals(q, term_ptr, term_abc, nb_ptr, nb_idx, choice, with_choices, n_buckets):
    """The encoder's side of modes 2 and 3: residuals, each vertex's class and its coded choice bucket.

    With ``with_choices``, a choice is coded (``coded[v]`` its spread
    bucket) for a vertex with two or more parallelograms that disagree
    (bucket > 0); elsewhere the choice is 0 and ``coded[v]`` is −1. Class ``3 + b`` averaged,
    ``3 + n_buckets + b`` chosen.
    """
    n = q.shape[0]
    r = np.empty_like(q)
    classes = np.empty(n, np.int64)
    coded = np.full(n, -1, np.int64)
    effective = np.zeros(n, np.int64)
    for v in range(n):
        cls, b = _vertex_class(q, v, term_ptr, nb_ptr, term_abc, n_buckets)
        if with_choices and b > 0:
            coded[v] = b
            if choice[v] > 0:
                effective[v] = choice[v]
                cls = 3 + n_buckets + b
        classes[v] = cls
        for axis in range(3):
            r[v, axis] = q[v, axis] - _predict_one(q, v, axis, term_ptr, term_abc, nb_ptr, nb_idx, effective)
    return r, classes, coded


def _spread_buckets(q, term_ptr, term_abc, n_buckets):
    """Every vertex's :func:`_spread_bucket`, in numpy (−1 for a vertex with fewer than two parallelograms)."""
    term_abc = term_abc.reshape(-1, 3)
    k = np.diff(term_ptr)
    bucket = np.full(len(k), -1, np.int64)
    several = k >= 2
    if not several.any():
        return bucket
    parallelogram = q[term_abc[:, 0]] + q[term_abc[:, 1]] - q[term_abc[:, 2]]
    starts = term_ptr[:-1][k > 0]  # every non-empty segment, so that each ends where the next starts
    spread = (np.maximum.reduceat(parallelogram, starts) - np.minimum.reduceat(parallelogram, starts)).max(axis=1)
    spread = spread[several[k > 0]]
    b = np.zeros(len(spread), np.int64)
    for _ in range(n_buckets - 1):  # min(bit_length(spread), n_buckets - 1)
        b += spread > 0
        spread = spread >> 1
    bucket[several] = b
    return bucket


@classed_residuals.vectorised
def _classed_residuals_numpy(q, term_ptr, term_abc, nb_ptr, nb_idx, choice, with_choices, n_buckets):
    """:func:`classed_residuals` in numpy, for Python runs (the loops cost 0.05 s on 1,000 vertices)."""
    k = np.diff(term_ptr)
    b = _spread_buckets(q, term_ptr, term_abc, n_buckets)
    classes = np.where(k >= 2, 3 + b, np.where(k == 1, 2, (np.diff(nb_ptr) > 0).astype(np.int64)))
    coded = np.full(len(k), -1, np.int64)
    effective = np.zeros(len(k), np.int64)
    if with_choices:
        disagree = b > 0
        coded[disagree] = b[disagree]
        chosen = disagree & (choice > 0)
        effective[chosen] = choice[chosen]
        classes[chosen] = 3 + n_buckets + b[chosen]
    r = q - _predictions(q, term_ptr, term_abc, nb_ptr, nb_idx, effective)
    return r, classes.astype(np.int64), coded


@kernel(cache=True)
def classed_reconstruct(res, res_ptr, choices, choice_ptr, with_choices, term_ptr, term_abc, nb_ptr, nb_idx,
                        n, n_buckets):
    """The decoder's side of modes 2 and 3: levels from residuals grouped by context.

    ``res[res_ptr[c]:res_ptr[c + 1]]`` are context ``c``'s residuals in
    coding order, ``choices[choice_ptr[b]:choice_ptr[b + 1]]`` bucket ``b``'s
    choices. Returns the levels and False when the groups do not match the
    classes the decoded levels give (a corrupted payload).
    """
    q = np.zeros((n, 3), np.int64)
    res_at = res_ptr[:-1].copy()
    choice_at = choice_ptr[:-1].copy()
    choice = np.zeros(n, np.int64)
    for v in range(n):
        cls, b = _vertex_class(q, v, term_ptr, nb_ptr, term_abc, n_buckets)
        if with_choices and b > 0:
            if choice_at[b] >= choice_ptr[b + 1]:
                return q, False
            c = choices[choice_at[b]]
            choice_at[b] += 1
            if c < 0 or c > term_ptr[v + 1] - term_ptr[v]:
                return q, False
            choice[v] = c
            if c > 0:
                cls = 3 + n_buckets + b
        for axis in range(3):
            ctx = 3 * cls + axis
            if res_at[ctx] >= res_ptr[ctx + 1]:
                return q, False
            q[v, axis] = res[res_at[ctx]] + _predict_one(q, v, axis, term_ptr, term_abc, nb_ptr, nb_idx, choice)
            res_at[ctx] += 1
            if abs(q[v, axis]) > (1 << 40):
                return q, False
    return q, True
