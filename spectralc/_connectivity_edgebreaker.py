"""Edgebreaker kernels on a corner table (numba).

Conventions follow Rossignac, Safonova & Szymczak, "3D compression made
simple: Edgebreaker on a corner-table" (2001): corner ``c`` lies in
triangle ``c // 3``; ``nxt(c)`` and ``prv(c)`` are the next and previous
corners of that triangle; ``O[c]`` is the corner opposite ``c`` across the
edge ``(V[nxt(c)], V[prv(c)])``; the right and left neighbours of the
triangle entered through the edge opposite ``c`` are ``O[nxt(c)]`` and
``O[prv(c)]``.

The compressor (:func:`traverse`) walks a closed, oriented, edge-manifold
corner table and emits one CLERS symbol per triangle after the first of each
component. The decompressor (:func:`replay`) rebuilds the opposite table
from the symbols alone by attaching triangles to the gate and "zipping"
the edges that L, R and E declare glued; vertices are the corner orbits of
the finished table (:func:`vertex_orbits`). The encoder runs the same
:func:`replay` to check the reconstruction. The symbols themselves are
entropy-coded separately (:mod:`._connectivity_symbols`).
"""

from __future__ import annotations

from ._kernels import kernel
import numpy as np

SYM_C, SYM_L, SYM_R, SYM_E, SYM_S = 0, 1, 2, 3, 4

# Opposite-table markers used while decoding (all negative):
_FREE = -1  # boundary edge waiting for a partner
_GLUE = -2  # edge known to be glued, partner not found yet
_GATE = -3  # edge not processed yet (a pending gate)

STATUS_OK = 0
STATUS_CORRUPT = 1
STATUS_BUDGET = 2


@kernel(cache=True, inline="always")
def nxt(c):
    return c - 2 if c % 3 == 2 else c + 1


@kernel(cache=True, inline="always")
def prv(c):
    return c + 2 if c % 3 == 0 else c - 1


@kernel(cache=True)
def traverse(V, O, n_vertices):
    """Edgebreaker compression of a closed oriented edge-manifold corner table.

    Parameters
    ----------
    V : (3t,) int64 array
        Vertex of each corner.
    O : (3t,) int64 array
        Opposite corner of each corner (an involution without fixed points).
    n_vertices : int
        Number of vertices referenced by ``V``.

    Returns
    -------
    symbols : (t - k,) int8 array
        CLERS symbols, one per triangle but the first of each component.
    tips : (t,) int64 array
        For decoded triangle ``i``, the input corner that decoded corner
        ``3 i`` corresponds to (``3 i + 1`` is its ``nxt``, ``3 i + 2`` its
        ``prv``).
    n_components : int
    skipped_pops : (h, 2) int64 array
        Stack pops whose gate triangle was already reached through a handle:
        pop ordinal and the input corner across the gate (the decoder skips
        these pops and glues the gate to that corner's decoded twin).
    """
    n_tris = V.shape[0] // 3
    visited_tri = np.zeros(n_tris, dtype=np.bool_)
    visited_vtx = np.zeros(n_vertices, dtype=np.bool_)
    symbols = np.empty(n_tris, dtype=np.int8)
    tips = np.empty(n_tris, dtype=np.int64)
    stack = np.empty(n_tris + 1, dtype=np.int64)
    skipped = np.empty((n_tris + 1, 2), dtype=np.int64)
    n_sym = 0
    n_dec = 0
    n_comp = 0
    n_pops = 0
    n_skipped = 0
    for t0 in range(n_tris):
        if visited_tri[t0]:
            continue
        n_comp += 1
        s = 3 * t0
        visited_tri[t0] = True
        visited_vtx[V[s]] = True
        visited_vtx[V[s + 1]] = True
        visited_vtx[V[s + 2]] = True
        tips[n_dec] = s
        n_dec += 1
        c = O[s + 1]
        sp = 0
        while True:
            visited_tri[c // 3] = True
            tips[n_dec] = c
            n_dec += 1
            right = O[nxt(c)]
            left = O[prv(c)]
            if not visited_vtx[V[c]]:
                visited_vtx[V[c]] = True
                symbols[n_sym] = SYM_C
                c = right
            elif visited_tri[right // 3]:
                if visited_tri[left // 3]:
                    symbols[n_sym] = SYM_E
                    n_sym += 1
                    # Resume the most recent S branch whose left triangle is
                    # still unvisited; on a handle it was reached already.
                    c = -1
                    while sp > 0:
                        sp -= 1
                        n_pops += 1
                        if visited_tri[stack[sp] // 3]:
                            skipped[n_skipped, 0] = n_pops - 1
                            skipped[n_skipped, 1] = stack[sp]
                            n_skipped += 1
                        else:
                            c = stack[sp]
                            break
                    if c < 0:
                        break
                    continue
                symbols[n_sym] = SYM_R
                c = left
            elif visited_tri[left // 3]:
                symbols[n_sym] = SYM_L
                c = right
            else:
                symbols[n_sym] = SYM_S
                stack[sp] = left
                sp += 1
                c = right
            n_sym += 1
    return symbols[:n_sym], tips[:n_dec], n_comp, skipped[:n_skipped]


@kernel(cache=True, inline="always")
def _find(parent, x):
    """Union-find root with path halving."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@kernel(cache=True, inline="always")
def _link(O, c, b):
    """Make the edges opposite ``c`` and ``b`` twins."""
    O[c] = b
    O[b] = c


@kernel(cache=True)
def _zip(O, c, budget):
    """Glue the edge opposite ``c`` (marked _GLUE) and every edge it closes."""
    while True:
        b = nxt(c)
        while O[b] >= 0:
            b = nxt(O[b])
            budget[0] -= 1
            if budget[0] < 0:
                return
        if O[b] != _FREE:
            return
        _link(O, c, b)
        c = prv(c)
        while O[c] >= 0 and c != b:
            c = prv(O[c])
            budget[0] -= 1
            if budget[0] < 0:
                return
        if O[c] != _GLUE:
            return


@kernel(cache=True)
def _glue(O, a, b, budget):
    """Glue the edges opposite ``a`` and ``b`` (a handle), then zip on from both."""
    _link(O, a, b)
    for x in (a, b):
        start = prv(x)
        c = start
        while O[c] >= 0:
            c = prv(O[c])
            budget[0] -= 1
            if budget[0] < 0 or c == start:
                break
        if O[c] == _GLUE:
            _zip(O, c, budget)


@kernel(cache=True)
def replay(symbols, n_components, max_tris, skipped_pops):
    """Rebuild the opposite table from CLERS symbols (Wrap&Zip).

    Parameters
    ----------
    symbols : (s,) int8 array
        CLERS symbols in traversal order (any values; unknown ones are
        reported as corruption).
    n_components : int
    max_tris : int
        Upper bound on the number of triangles (allocation size).
    skipped_pops : (h, 2) int64 array
        Pop ordinals to skip (increasing) and the decoded corner to glue
        each skipped gate to (see :func:`traverse`).

    Returns
    -------
    status : int
        STATUS_OK, STATUS_CORRUPT (symbols left over or missing, bad handle
        gluing) or STATUS_BUDGET (zipping took too long).
    O : (3 t,) int64 array
        Rebuilt opposite table (negative where no partner was found).
    n_tris : int

    Example
    -------
    >>> status, O, t = replay(np.array([3], dtype=np.int8), 1, 2, np.zeros((0, 2), np.int64))
    >>> status == STATUS_OK, t, is_complete_involution(O)
    (True, 2, True)
    """
    O = np.full(3 * max_tris, _GATE, dtype=np.int64)
    stack = np.empty(max_tris + 1, dtype=np.int64)
    budget = np.array([64 * 3 * max_tris + 4096], dtype=np.int64)
    n_tris = 0
    n_sym = 0
    n_pops = 0
    next_skip = 0
    status = STATUS_OK
    for _ in range(n_components):
        if n_tris >= max_tris:
            status = STATUS_CORRUPT
            break
        t0 = n_tris
        n_tris += 1
        O[3 * t0] = _FREE
        O[3 * t0 + 2] = _FREE
        gate = 3 * t0 + 1
        sp = 0
        while True:
            if n_tris >= max_tris or n_sym >= symbols.shape[0]:
                status = STATUS_CORRUPT
                break
            t = n_tris
            n_tris += 1
            c = 3 * t
            O[gate] = c
            O[c] = gate
            sym = symbols[n_sym]
            n_sym += 1
            if sym == SYM_C:
                O[c + 2] = _FREE
                gate = c + 1
            elif sym == SYM_L:
                O[c + 2] = _GLUE
                _zip(O, c + 2, budget)
                gate = c + 1
            elif sym == SYM_R:
                O[c + 1] = _GLUE
                gate = c + 2
            elif sym == SYM_S:
                stack[sp] = c + 2
                sp += 1
                gate = c + 1
            elif sym == SYM_E:
                O[c + 1] = _GLUE
                O[c + 2] = _GLUE
                _zip(O, c + 2, budget)
                gate = -1
                while sp > 0:
                    sp -= 1
                    n_pops += 1
                    if next_skip < skipped_pops.shape[0] and skipped_pops[next_skip, 0] == n_pops - 1:
                        partner = skipped_pops[next_skip, 1]
                        next_skip += 1
                        if partner < 0 or partner >= 3 * n_tris or O[partner] == _GATE or O[partner] >= 0:
                            status = STATUS_CORRUPT
                            break
                        _glue(O, stack[sp], partner, budget)
                    else:
                        gate = stack[sp]
                        break
                if gate < 0:
                    break
            else:
                status = STATUS_CORRUPT
            if budget[0] < 0:
                status = STATUS_BUDGET
            if status != STATUS_OK:
                break
        if status != STATUS_OK:
            break
    if status == STATUS_OK and n_sym != symbols.shape[0]:
        status = STATUS_CORRUPT
    return status, O[: 3 * n_tris], n_tris


@kernel(cache=True)
def is_complete_involution(O):
    """True if every corner has a partner and ``O`` is a fixed-point-free involution."""
    n = O.shape[0]
    for c in range(n):
        o = O[c]
        if o < 0 or o >= n or o == c or O[o] != c or o // 3 == c // 3:
            return False
    return True


@kernel(cache=True)
def vertex_orbits(O):
    """Number the vertices of a complete corner table by first corner.

    Parameters
    ----------
    O : (3t,) int64 array
        Complete opposite table (see :func:`is_complete_involution`).

    Returns
    -------
    vertex_of_corner : (3t,) int64 array
    n_vertices : int
    """
    n = O.shape[0]
    vid = np.full(n, -1, dtype=np.int64)
    nv = 0
    for c in range(n):
        if vid[c] >= 0:
            continue
        d = c
        while True:
            vid[d] = nv
            d = nxt(O[nxt(d)])
            if d == c:
                break
        nv += 1
    return vid, nv


@is_complete_involution.vectorised
def _is_complete_involution_numpy(O):
    """:func:`is_complete_involution` in numpy, for Python runs."""
    O = np.asarray(O, dtype=np.int64)
    n = O.shape[0]
    if n == 0:
        return True
    if O.min() < 0 or O.max() >= n:
        return False
    c = np.arange(n)
    return bool(np.all((O != c) & (O[O] == c) & (O // 3 != c // 3)))


@vertex_orbits.vectorised
def _vertex_orbits_numpy(O):
    """:func:`vertex_orbits` in numpy, for Python runs (the loops cost 3 ms per 1,000 vertices).

    A vertex is an orbit of ``d -> nxt(O[nxt(d)])``; the loops number them in
    the order of their first corner. Here every corner takes the smallest
    corner of its orbit by doubling (after ``k`` rounds, the smallest of the
    next ``2^k`` along it) until no label changes: then the labels agree
    along each orbit, and their windows cover it.
    """
    O = np.asarray(O, dtype=np.int64)
    n = O.shape[0]
    corner = np.arange(n)
    step = corner - corner % 3 + (corner + 1) % 3  # nxt
    step = step[O[step]]
    label = corner.copy()
    while True:
        lower = np.minimum(label, label[step])
        if np.array_equal(lower, label):
            break
        label, step = lower, step[step]
    first = label == corner
    return (np.cumsum(first) - 1)[label], int(first.sum())


@kernel(cache=True)
def boundary_loops(start, end, n_vertices):
    """Chain boundary half-edges ``start[i] -> end[i]`` into loops.

    Parameters
    ----------
    start, end : (b,) int64 arrays
    n_vertices : int

    Returns
    -------
    loop_of_edge : (b,) int64 array
    successor : (b,) int64 array
        Next half-edge of the same loop (-1 where a chain does not close).
    n_loops : int
    """
    nb = start.shape[0]
    order = np.argsort(start, kind="mergesort")
    first = np.zeros(n_vertices + 1, dtype=np.int64)
    for i in range(nb):
        first[start[i] + 1] += 1
    for v in range(n_vertices):
        first[v + 1] += first[v]
    cursor = first[:-1].copy()
    loop = np.full(nb, -1, dtype=np.int64)
    successor = np.full(nb, -1, dtype=np.int64)
    n_loops = 0
    for h0 in order:
        if loop[h0] >= 0:
            continue
        h = h0
        while True:
            loop[h] = n_loops
            v = end[h]
            nxt_edge = -1
            while cursor[v] < first[v + 1]:
                cand = order[cursor[v]]
                cursor[v] += 1
                if loop[cand] < 0:
                    nxt_edge = cand
                    break
            if nxt_edge < 0:
                if v == start[h0]:
                    successor[h] = h0
                break
            successor[h] = nxt_edge
            h = nxt_edge
        n_loops += 1
    return loop, successor, n_loops


@kernel(cache=True)
def decoded_corner_map(tips):
    """Input corner of each decoded corner, and its inverse (see :func:`traverse`)."""
    n = 3 * tips.shape[0]
    orig = np.empty(n, dtype=np.int64)
    dec_of_orig = np.empty(n, dtype=np.int64)
    for i in range(tips.shape[0]):
        c = tips[i]
        base = c - c % 3
        for k in range(3):
            o = base + (c % 3 + k) % 3
            orig[3 * i + k] = o
            dec_of_orig[o] = 3 * i + k
    return orig, dec_of_orig


@kernel(cache=True)
def check_reconstruction(orig, dec_of_orig, O, O_dec):
    """Compare a replayed opposite table with the input one.

    Returns
    -------
    wrong_tri : (t,) bool array
        Input triangles with a corner glued to the wrong twin.
    open_pairs : (h, 2) int64 array
        Decoded twin corners the replay left open (handles), first < second.
    """
    n = orig.shape[0]
    wrong_tri = np.zeros(n // 3, dtype=np.bool_)
    pairs = np.empty((n // 2 + 1, 2), dtype=np.int64)
    n_pairs = 0
    for d in range(n):
        truth = dec_of_orig[O[orig[d]]]
        if O_dec[d] >= 0:
            if O_dec[d] != truth:
                wrong_tri[orig[d] // 3] = True
        elif O_dec[truth] >= 0:
            wrong_tri[orig[d] // 3] = True
        elif d < truth:
            pairs[n_pairs, 0] = d
            pairs[n_pairs, 1] = truth
            n_pairs += 1
    return wrong_tri, pairs[:n_pairs]


@decoded_corner_map.vectorised
def _decoded_corner_map_numpy(tips):
    """:func:`decoded_corner_map` in numpy, for Python runs."""
    tips = np.asarray(tips, dtype=np.int64)
    n = 3 * tips.shape[0]
    orig = (tips - tips % 3)[:, None] + (tips[:, None] % 3 + np.arange(3)) % 3
    orig = orig.ravel()
    dec_of_orig = np.empty(n, dtype=np.int64)
    dec_of_orig[orig] = np.arange(n)
    return orig, dec_of_orig


@check_reconstruction.vectorised
def _check_reconstruction_numpy(orig, dec_of_orig, O, O_dec):
    """:func:`check_reconstruction` in numpy, for Python runs (the same triangles and pairs, in the same order)."""
    n = orig.shape[0]
    d = np.arange(n)
    truth = dec_of_orig[O[orig]]
    glued = O_dec >= 0
    twin_glued = O_dec[truth] >= 0
    wrong_tri = np.zeros(n // 3, dtype=np.bool_)
    wrong_tri[orig[np.where(glued, O_dec != truth, twin_glued)] // 3] = True
    open_pair = ~glued & ~twin_glued & (d < truth)
    return wrong_tri, np.stack([d[open_pair], truth[open_pair]], axis=1)


@kernel(cache=True)
def corner_twins(V, n_vertices):
    """Opposite corners of a triangle list, with manifoldness checks.

    Corner ``c`` faces the directed edge ``V[nxt(c)] -> V[prv(c)]``; its twin
    is the corner facing the reversed edge.

    Parameters
    ----------
    V : (3t,) int64 array
        Vertex of each corner (``faces.ravel()``).
    n_vertices : int

    Returns
    -------
    O : (3t,) int64 array
        Twin corner, or -1 on a boundary edge or a non-manifold one.
    bad : (3t,) bool array
        Corner whose edge is duplicated in the same direction or shared by
        more than two triangles.
    face_label : (t,) int64 array
        Component of each triangle (triangles sharing any edge are joined),
        labelled by its smallest triangle.

    Example
    -------
    >>> O, bad, lab = corner_twins(np.array([0, 1, 2, 0, 2, 3]), 4)
    >>> O.tolist(), bool(bad.any()), lab.tolist()
    ([-1, 5, -1, -1, -1, 1], False, [0, 0])
    """
    n_corners = V.shape[0]
    start = np.zeros(n_vertices + 1, dtype=np.int64)
    for c in range(n_corners):
        start[V[nxt(c)] + 1] += 1
    for v in range(n_vertices):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    by_start = np.empty(n_corners, dtype=np.int64)
    for c in range(n_corners):
        s = V[nxt(c)]
        by_start[fill[s]] = c
        fill[s] += 1
    parent = np.arange(n_corners // 3, dtype=np.int64)
    O = np.full(n_corners, -1, dtype=np.int64)
    bad = np.zeros(n_corners, dtype=np.bool_)
    for c in range(n_corners):
        s = V[nxt(c)]
        t = V[prv(c)]
        n_twins = 0
        twin = -1
        for k in range(start[t], start[t + 1]):
            d = by_start[k]
            if V[prv(d)] == s:
                n_twins += 1
                twin = d
                _union_faces(parent, c // 3, d // 3)
        for k in range(start[s], start[s + 1]):
            d = by_start[k]
            if d != c and V[prv(d)] == t:
                bad[c] = True
                _union_faces(parent, c // 3, d // 3)
        if n_twins > 1:
            bad[c] = True
        elif n_twins == 1:
            O[c] = twin
    for c in range(n_corners):
        if bad[c] and O[c] >= 0:
            O[O[c]] = -1
            O[c] = -1
    face_label = np.empty(n_corners // 3, dtype=np.int64)
    for f in range(n_corners // 3):
        face_label[f] = _find(parent, f)
    return O, bad, face_label


@corner_twins.vectorised
def _corner_twins_numpy(V, n_vertices):
    """:func:`corner_twins` in numpy, for Python runs (the loops cost 0.2 s on 2,000 triangles).

    The same matches: corners sorted by directed edge; a corner's twins are
    the corners of its reversed edge, its duplicates the others of its own;
    a twin pair is cut when either corner is bad (twins are mutual, so the
    kernel's sequential cut is order-free). Triangles joined by a match form
    the components, each labelled by its smallest triangle (the kernel's
    union-find keeps the smaller root).
    """
    V = np.asarray(V, dtype=np.int64)
    n_corners = V.shape[0]
    corner = np.arange(n_corners)
    base = corner - corner % 3
    start, end = V[base + (corner + 1) % 3], V[base + (corner + 2) % 3]
    n = np.int64(max(n_vertices, 1))
    key, reverse = start * n + end, end * n + start
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    same = np.searchsorted(ordered, key, "right") - np.searchsorted(ordered, key, "left")
    first_twin = np.searchsorted(ordered, reverse, "left")
    n_twins = np.searchsorted(ordered, reverse, "right") - first_twin
    bad = (same > 1) | (n_twins > 1)
    O = np.where(n_twins == 1, order[np.minimum(first_twin, n_corners - 1)], -1)
    cut = bad | (bad[np.maximum(O, 0)] & (O >= 0))
    O[cut] = -1
    # Triangles joined by a twin or a duplicate: one edge per match class is enough for the components.
    faces = corner // 3
    run = np.flatnonzero(ordered[1:] == ordered[:-1])
    has_twin = n_twins > 0
    a = np.concatenate([faces[order[run]], faces[has_twin]])
    b = np.concatenate([faces[order[run + 1]], faces[order[first_twin[has_twin]]]])
    label = np.arange(n_corners // 3, dtype=np.int64)
    while True:
        low = np.minimum(label[a], label[b])
        previous = label.copy()
        np.minimum.at(label, a, low)
        np.minimum.at(label, b, low)
        label = label[label]
        if np.array_equal(label, previous):
            return O.astype(np.int64), bad, label


@kernel(cache=True, inline="always")
def _union_faces(parent, a, b):
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra < rb:
        parent[rb] = ra
    elif rb < ra:
        parent[ra] = rb


@kernel(cache=True)
def face_components(O):
    """Component of each triangle of a complete corner table, labelled by its smallest triangle."""
    n_tris = O.shape[0] // 3
    parent = np.arange(n_tris, dtype=np.int64)
    for c in range(O.shape[0]):
        _union_faces(parent, c // 3, O[c] // 3)
    label = np.empty(n_tris, dtype=np.int64)
    for t in range(n_tris):
        label[t] = _find(parent, t)
    return label
