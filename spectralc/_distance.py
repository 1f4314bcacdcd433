"""Exact point-to-mesh distances on a uniform grid (numba kernels for :mod:`spectralc.metrics`).

The grid holds every triangle in each cell its bounding box overlaps; a
query visits cells in growing shells around the point's cell and stops once
the best distance found is no more than the distance to the next shell, so
the answer is the exact closest-point distance (Ericson, *Real-Time
Collision Detection*, 5.1.5, for the point-triangle part). It is what
pymeshlab's Hausdorff filter computes, without a MeshSet round trip.

Within the shells a triangle whose bounding sphere lies farther than the
best distance so far is skipped (with :data:`SPHERE_SLACK` of margin, so it
cannot have been the closer one), and the best is seeded first by a triangle
the caller knows to be near (a *hint*: the sample's own face, for meshes of
the same connectivity) or by the one with the nearest centroid in the
point's cell. Pruning and seeding only decide which triangles are measured,
never the shells or the stopping rule, so the minimum and its double are
those of a search without them (and of a brute force over every triangle,
``tests/test_distance.py``). A large compiled search splits its points
over :data:`THREADS` threads (the kernel releases the GIL).

The grid is filled and searched by numba kernels, or, for a small mesh in a
process that has not loaded numba (:mod:`spectralc._kernels`), by the same
arithmetic vectorised in numpy, shell by shell over all points at once (a
point usually stops in its own cell, the rare far one is measured against
every triangle): the same grid, the same squared distances bit for bit, no
numba import.
"""

from __future__ import annotations

import os

import numpy as np

from . import _kernels
from ._kernels import kernel

#: Cells per face, about: fewer cells hold more triangles each, more cost memory (4 rather than 1:
#: a quarter faster for both searches on the 1,002-vertex spot and fandisk, the same distances).
CELLS_PER_FACE = 4.0
#: Up to this many faces a process without numba searches in numpy (:class:`Grid`).
NUMPY_FACES = 20000
#: The numpy search visits shells up to this ring around a point's cell, then
#: measures the points left against every triangle (in chunks of
#: :data:`BRUTE_FORCE_PAIRS` point-triangle pairs).
NUMPY_RINGS = 2
BRUTE_FORCE_PAIRS = 1 << 20
#: Points per vectorised step of the numpy search (keeps its temporaries in cache).
QUERY_CHUNK = 4096
#: Shells up to this ring are searched in one vectorised step each (the
#: 1,002-vertex spot's surface-deviation queries, points within a cell of the
#: surface: 16.1 -> 8.2 ms; the same distances).
MERGED_RINGS = 1
#: Threads a compiled search runs on, at most (the machine's cores, if fewer), ...
THREADS = 2
#: ... each with at least this many points (a thread costs ~0.1 ms to start; a
#: point ~0.3 us to search).
THREAD_POINTS = 20000
#: Relative slack of the bounding-sphere test (round-off of the centroid distance and radius is ~1e-16).
SPHERE_SLACK = 1e-9


@kernel(cache=True)
def _point_triangle_sqdist(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        vc = d1 * d4 - d3 * d2
        cpx, cpy, cpz = px - cx, py - cy, pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3) if d1 > d3 else 0.0  # both 0: a triangle with a == b
            qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = cx, cy, cz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6) if d2 > d6 else 0.0
            qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6)) if (d4 - d3) + (d5 - d6) > 0.0 else 0.0
            qx, qy, qz = bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
        else:
            denom = va + vb + vc
            if denom <= 0.0:  # degenerate triangle: its edges were all handled above
                qx, qy, qz = ax, ay, az
            else:
                v = vb / denom
                w = vc / denom
                qx, qy, qz = ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w
    dx, dy, dz = px - qx, py - qy, pz - qz
    return dx * dx + dy * dy + dz * dz


@kernel(size=None, cache=True)
def _fill_grid(lo, hi, origin, cell, shape, count_only, starts, entries):
    """Count (``count_only``) or write the triangles of every cell their bounding box overlaps."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    fill = starts.copy() if not count_only else starts
    for t in range(lo.shape[0]):
        i0 = min(max(int((lo[t, 0] - origin[0]) / cell), 0), nx - 1)
        j0 = min(max(int((lo[t, 1] - origin[1]) / cell), 0), ny - 1)
        k0 = min(max(int((lo[t, 2] - origin[2]) / cell), 0), nz - 1)
        i1 = min(max(int((hi[t, 0] - origin[0]) / cell), 0), nx - 1)
        j1 = min(max(int((hi[t, 1] - origin[1]) / cell), 0), ny - 1)
        k1 = min(max(int((hi[t, 2] - origin[2]) / cell), 0), nz - 1)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    c = (i * ny + j) * nz + k
                    if count_only:
                        starts[c + 1] += 1
                    else:
                        entries[fill[c]] = t
                        fill[c] += 1


@kernel(size=None, cache=True)
def _triangle_tables(V, F, corners, lo, hi, centre, radius, edges):
    """Per triangle: its corners ``(ax, ay, az, bx, ..., cz)``, bounding box, centroid, bounding radius, edges.

    One pass instead of numpy's reductions along an axis of three (horse's
    bounding boxes alone took 14 ms of its 41-54 ms grid that way); the same
    doubles as ``V[F].min(axis=1)``, ``.mean(axis=1)`` and
    ``np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2)``, so the same cells.
    """
    for t in range(F.shape[0]):
        for c in range(3):
            v = F[t, c]
            for k in range(3):
                corners[t, 3 * c + k] = V[v, k]
        for k in range(3):
            a, b, d = corners[t, k], corners[t, 3 + k], corners[t, 6 + k]
            lo[t, k] = min(min(a, b), d)
            hi[t, k] = max(max(a, b), d)
            centre[t, k] = (a + b + d) / 3.0
        r2 = 0.0
        for c in range(3):
            dx = corners[t, 3 * c] - centre[t, 0]
            dy = corners[t, 3 * c + 1] - centre[t, 1]
            dz = corners[t, 3 * c + 2] - centre[t, 2]
            r2 = max(r2, dx * dx + dy * dy + dz * dz)
            p = (c + 2) % 3  # np.roll(T, 1, axis=1): corner c minus corner c - 1
            ex = corners[t, 3 * c] - corners[t, 3 * p]
            ey = corners[t, 3 * c + 1] - corners[t, 3 * p + 1]
            ez = corners[t, 3 * c + 2] - corners[t, 3 * p + 2]
            edges[t, c] = np.sqrt(ex * ex + ey * ey + ez * ez)
        radius[t] = np.sqrt(r2)


@kernel(size=None, cache=True, inline="always")
def _triangle_sqdist(px, py, pz, corners, t):
    """:func:`_point_triangle_sqdist` to triangle ``t`` of a corner table (:func:`_triangle_tables`)."""
    return _point_triangle_sqdist(px, py, pz, corners[t, 0], corners[t, 1], corners[t, 2], corners[t, 3],
                                  corners[t, 4], corners[t, 5], corners[t, 6], corners[t, 7], corners[t, 8])


@kernel(size=None, cache=True, nogil=True)
def _query(P, hint, corners, centre, radius, origin, cell, shape, starts, entries, out):
    """Distance of each point of ``P`` to the nearest triangle, into ``out``.

    ``hint`` (one triangle per point, -1 for none, or empty): a triangle
    measured first, else the one with the nearest centroid in the point's
    cell; either only seeds ``best``. A triangle whose bounding sphere lies
    farther than ``best`` (with :data:`SPHERE_SLACK`) cannot be closer and
    is skipped; the shells and the stop rule are the same as without, so the
    minimum, and its double, are too. Runs without the GIL, so that
    :meth:`Grid.distances` can search on several threads.
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    rings = max(nx, max(ny, nz))
    shrink = (1.0 - SPHERE_SLACK) * (1.0 - SPHERE_SLACK)
    grow = 1.0 + SPHERE_SLACK
    hinted = hint.shape[0] > 0
    for q in range(P.shape[0]):
        px, py, pz = P[q, 0], P[q, 1], P[q, 2]
        ci = min(max(int((px - origin[0]) / cell), 0), nx - 1)
        cj = min(max(int((py - origin[1]) / cell), 0), ny - 1)
        ck = min(max(int((pz - origin[2]) / cell), 0), nz - 1)
        seed = hint[q] if hinted else -1
        if seed < 0:
            c = (ci * ny + cj) * nz + ck
            nearest = np.inf
            for e in range(starts[c], starts[c + 1]):
                t = entries[e]
                gx, gy, gz = px - centre[t, 0], py - centre[t, 1], pz - centre[t, 2]
                gap = gx * gx + gy * gy + gz * gz
                if gap < nearest:
                    nearest, seed = gap, t
        best = np.inf if seed < 0 else _triangle_sqdist(px, py, pz, corners, seed)
        reach_best = np.sqrt(best)
        for r in range(rings + 1):
            for i in range(max(ci - r, 0), min(ci + r, nx - 1) + 1):
                for j in range(max(cj - r, 0), min(cj + r, ny - 1) + 1):
                    edge_ij = abs(i - ci) == r or abs(j - cj) == r
                    for k in range(max(ck - r, 0), min(ck + r, nz - 1) + 1):
                        if not edge_ij and abs(k - ck) != r:
                            continue  # inside the shells already visited
                        c = (i * ny + j) * nz + k
                        for e in range(starts[c], starts[c + 1]):
                            t = entries[e]
                            # Skipped when |p - centroid| - radius > sqrt(best), with a margin far
                            # above the round-off of both sides (then it cannot be closer).
                            gx, gy, gz = px - centre[t, 0], py - centre[t, 1], pz - centre[t, 2]
                            limit = reach_best + radius[t] * grow
                            if (gx * gx + gy * gy + gz * gz) * shrink > limit * limit:
                                continue
                            s = _triangle_sqdist(px, py, pz, corners, t)
                            if s < best:
                                best = s
                                reach_best = np.sqrt(best)
            # Any triangle not met yet lies outside the box of shells 0..r
            # (nothing lies beyond the grid's own walls).
            reach = np.inf
            if ci - r > 0:
                reach = min(reach, px - (origin[0] + (ci - r) * cell))
            if ci + r < nx - 1:
                reach = min(reach, origin[0] + (ci + r + 1) * cell - px)
            if cj - r > 0:
                reach = min(reach, py - (origin[1] + (cj - r) * cell))
            if cj + r < ny - 1:
                reach = min(reach, origin[1] + (cj + r + 1) * cell - py)
            if ck - r > 0:
                reach = min(reach, pz - (origin[2] + (ck - r) * cell))
            if ck + r < nz - 1:
                reach = min(reach, origin[2] + (ck + r + 1) * cell - pz)
            if best <= reach * reach:
                break
        out[q] = np.sqrt(best)


class Grid:
    """A uniform grid over the triangles of ``(V, F)`` for exact closest-point distances.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    in_numpy : bool, optional
        Search in numpy rather than with the numba kernels; by default when
        numba is not loaded and the mesh has at most :data:`NUMPY_FACES` faces.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> Grid(V, np.array([[0, 1, 2]])).distances(np.array([[0.2, 0.2, 0.5], [2.0, 0, 0]]))
    array([0.5, 1. ])
    """

    def __init__(self, V, F, in_numpy=None):
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.F = np.ascontiguousarray(F, dtype=np.int64)
        self.in_numpy = (not _kernels.compiled() and len(self.F) <= NUMPY_FACES) if in_numpy is None else in_numpy
        if self.in_numpy:
            T = self.V[self.F]
            lo, hi = T.min(axis=1), T.max(axis=1)
            edges = np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2)
            self._tables = None  # the numpy search's, made on first use
        else:
            m = len(self.F)
            self.corners, lo, hi = np.empty((m, 9)), np.empty((m, 3)), np.empty((m, 3))
            self.centre, self.radius, edges = np.empty((m, 3)), np.empty(m), np.empty((m, 3))
            _triangle_tables(self.V, self.F, self.corners, lo, hi, self.centre, self.radius, edges)
        self.origin = self.V.min(axis=0)
        extent = np.maximum(self.V.max(axis=0) - self.origin, 0.0)
        # Cells about the size of the triangles, as many as faces (flat or
        # thin meshes: the volume rule alone would give huge cells).
        diag = float(np.linalg.norm(extent)) or 1.0
        by_volume = (np.prod(np.maximum(extent, diag * 1e-3)) / max(CELLS_PER_FACE * len(F), 1)) ** (1 / 3)
        by_edges = float(np.median(edges)) if len(F) else diag
        self.cell = max(min(by_volume, 4 * by_edges), by_edges, diag * 1e-6)
        self.shape = np.maximum(np.ceil(extent / self.cell).astype(np.int64), 1)
        if self.in_numpy:
            self.starts, self.entries = _fill_grid_numpy(lo, hi, self.origin, self.cell, self.shape)
            return
        starts = np.zeros(int(np.prod(self.shape)) + 1, dtype=np.int64)
        _fill_grid(lo, hi, self.origin, self.cell, self.shape, True, starts, starts[:0])
        np.cumsum(starts, out=starts)
        self.entries = np.empty(int(starts[-1]), dtype=np.int64)
        _fill_grid(lo, hi, self.origin, self.cell, self.shape, False, starts, self.entries)
        self.starts = starts

    def distances(self, P, hint=None):
        """Exact distance from each point of ``P`` ((k, 3) array) to the surface.

        Parameters
        ----------
        P : (k, 3) float array
        hint : (k,) int array, optional
            Per point, a triangle (index into ``F``) likely to be near it, or
            -1: the compiled search measures it first, which lets it skip the
            farther triangles of the first cells sooner (the numpy search
            seeds each cell itself). The distances are the same doubles with
            or without it (the search is exact either way).
        """
        P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
        hint = _NO_HINT if hint is None else np.ascontiguousarray(hint, dtype=np.int64).reshape(-1)
        if len(hint) and len(hint) != len(P):
            raise ValueError(f"{len(hint)} hints for {len(P)} points")
        if len(hint) and int(hint.max()) >= len(self.F):  # the kernel does not check its indices
            raise ValueError(f"a hint names triangle {int(hint.max())} of {len(self.F)}")
        if self.in_numpy:
            return np.sqrt(self._query_numpy(P))
        out = np.empty(len(P))
        bounds = np.linspace(0, len(P), _threads_for(len(P)) + 1).astype(np.int64)

        def search(lo, hi):
            _query(P[lo:hi], hint[lo:hi] if len(hint) else hint, self.corners, self.centre, self.radius,
                   self.origin, self.cell, self.shape, self.starts, self.entries, out[lo:hi])

        if len(bounds) == 2:
            search(0, len(P))
            return out
        # The kernel releases the GIL: the other parts run on threads of their own meanwhile.
        import concurrent.futures  # here: a process that searches in numpy need not import it

        with concurrent.futures.ThreadPoolExecutor(len(bounds) - 2) as pool:
            parts = [pool.submit(search, lo, hi) for lo, hi in zip(bounds[1:-1], bounds[2:])]
            search(bounds[0], bounds[1])
            for part in parts:
                part.result()
        return out

    def _numpy_tables(self):
        """Per triangle, corners and centroid as one 1-D array per coordinate (gathers by triangle are fast), radius."""
        if self._tables is None:
            T = self.V[self.F]
            centre = T.mean(axis=1)
            radius = np.sqrt(((T - centre[:, None]) ** 2).sum(axis=2).max(axis=1))
            self._tables = ([np.ascontiguousarray(T[:, i, k]) for i in range(3) for k in range(3)],
                            [np.ascontiguousarray(centre[:, k]) for k in range(3)], radius)
        return self._tables

    def _query_numpy(self, P):
        """:func:`_query` in numpy: squared distances, the same shells and stopping rule.

        Without hints: each cell's nearest-centroid triangle, measured first
        (:meth:`_visit`), seeds about as well, and a hint would be measured
        twice (the 1,002-vertex spot's surface-deviation queries: 6.8 point-triangle
        distances per point without, 7.8 with).
        """
        shape, origin, cell = self.shape, self.origin, self.cell
        home = _cell_index(P, origin, cell, shape)
        best = np.full(len(P), np.inf)
        todo = np.arange(len(P))
        tables = self._numpy_tables()
        coords = [np.ascontiguousarray(P[:, k]) for k in range(3)]
        for r in range(NUMPY_RINGS + 1):
            if not len(todo):
                return best
            # Up to ring MERGED_RINGS a whole shell's cells at once (far fewer numpy calls than one
            # offset at a time, for points near the surface); beyond, one offset at a time, so that
            # the best distances found prune the next cells. The pruning is exact either way: the
            # same minima, the same doubles.
            shell = _shell(r)
            for offsets in ([shell] if r <= MERGED_RINGS else shell[:, None, :]):
                per_chunk = max(1, QUERY_CHUNK // len(offsets))
                for chunk in range(0, len(todo), per_chunk):
                    points = np.repeat(todo[chunk : chunk + per_chunk], len(offsets))
                    cells = home[points] + np.tile(offsets, (len(points) // len(offsets), 1))
                    self._visit(coords, best, points, cells, tables)
            # Any triangle not met yet lies outside the box of shells 0..r
            # (nothing lies beyond the grid's own walls).
            q, h = P[todo], home[todo]
            reach = np.full(len(todo), np.inf)
            for axis in range(3):
                low = np.where(h[:, axis] - r > 0, q[:, axis] - (origin[axis] + (h[:, axis] - r) * cell), np.inf)
                high = np.where(h[:, axis] + r < shape[axis] - 1,
                                origin[axis] + (h[:, axis] + r + 1) * cell - q[:, axis], np.inf)
                reach = np.minimum(reach, np.minimum(low, high))
            todo = todo[best[todo] > reach * reach]
        chunk = max(1, BRUTE_FORCE_PAIRS // max(len(self.F), 1))
        for i in range(0, len(todo), chunk):
            points = todo[i : i + chunk]
            d = point_triangle_sqdist(np.repeat(P[points], len(self.F), axis=0), self.V,
                                      np.tile(self.F, (len(points), 1)))
            best[points] = d.reshape(len(points), len(self.F)).min(axis=1)
        return best

    def _visit(self, coords, best, points, cells, tables):
        """Lower ``best[points[i]]`` by the triangles of grid cell ``cells[i]``, for every row ``i``.

        Only triangles whose bounding sphere (about the centroid) comes within
        the point's best distance so far, or that of the triangle with the
        nearest centroid, can be closer; the others are skipped exactly.
        """
        shape = self.shape
        corners, centre, radius = tables
        inside = np.all((cells >= 0) & (cells < shape), axis=1)
        points, c = points[inside], cells[inside]
        flat = (c[:, 0] * shape[1] + c[:, 1]) * shape[2] + c[:, 2]
        first, count = self.starts[flat], self.starts[flat + 1] - self.starts[flat]
        keep = count > 0
        points, first, count = points[keep], first[keep], count[keep]
        if not len(points):
            return
        ends = np.cumsum(count)
        pair_point = np.repeat(points, count)
        tri = self.entries[np.arange(int(ends[-1])) - np.repeat(ends - count - first, count)]
        p = [x[pair_point] for x in coords]
        gap = np.sqrt(sum((a - o[tri]) * (a - o[tri]) for a, o in zip(p, centre)))
        nearest = np.minimum.reduceat(gap, ends - count)
        seed = np.flatnonzero(gap == np.repeat(nearest, count))
        np.minimum.at(best, pair_point[seed], _sqdist([a[seed] for a in p], [x[tri[seed]] for x in corners]))
        reach = radius[tri]
        # (with a margin far above the round-off of gap and radius, so that no closer triangle is skipped)
        maybe = np.flatnonzero(gap - reach <= np.sqrt(best[pair_point]) + SPHERE_SLACK * (gap + reach))
        maybe = maybe[np.isin(maybe, seed, assume_unique=True, invert=True)]
        if len(maybe):
            np.minimum.at(best, pair_point[maybe], _sqdist([a[maybe] for a in p], [x[tri[maybe]] for x in corners]))


_NO_HINT = np.zeros(0, dtype=np.int64)


def _threads_for(points):
    """Threads for a compiled search of ``points`` points: one in a worker process, which has siblings busy."""
    import multiprocessing

    if multiprocessing.parent_process() is not None:
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(THREADS, cores, points // THREAD_POINTS))


def _cell_index(X, origin, cell, shape):
    """Cell of each point, clamped into the grid (as the kernels' ``min(max(int(...), 0), n - 1)``)."""
    return np.clip(((X - origin) / cell).astype(np.int64), 0, shape - 1)


def _shell(r):
    """Offsets of the cells at Chebyshev distance ``r`` from a cell, in the kernel's visiting order."""
    span = np.arange(-r, r + 1)
    offsets = np.stack(np.meshgrid(span, span, span, indexing="ij"), axis=-1).reshape(-1, 3)
    return offsets[np.abs(offsets).max(axis=1) == r]


def _fill_grid_numpy(lo, hi, origin, cell, shape):
    """:func:`_fill_grid` in numpy: ``(starts, entries)``, each cell's triangles in increasing order."""
    i0, i1 = _cell_index(lo, origin, cell, shape), _cell_index(hi, origin, cell, shape)
    span = i1 - i0 + 1
    count = span.prod(axis=1)
    tri = np.repeat(np.arange(len(lo)), count)
    local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    sy, sz = span[tri, 1], span[tri, 2]
    ijk = i0[tri] + np.stack([local // (sy * sz), (local // sz) % sy, local % sz], axis=1)
    flat = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
    order = np.argsort(flat, kind="stable")
    starts = np.zeros(int(np.prod(shape)) + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=int(np.prod(shape))), out=starts[1:])
    return starts, tri[order]


def point_triangle_sqdist(P, V, F):
    """Squared distance from each point ``P[i]`` to the triangle ``V[F[i]]``: :func:`_point_triangle_sqdist` in numpy.

    The same operations in the same order, so the same doubles.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> point_triangle_sqdist(np.array([[0.2, 0.2, 0.5], [2.0, 0, 0]]), V, np.array([[0, 1, 2], [0, 1, 2]]))
    array([0.25, 1.  ])
    """
    P = np.asarray(P, dtype=np.float64)
    V = np.asarray(V, dtype=np.float64)
    return _sqdist([P[:, k] for k in range(3)], [V[F[:, i], k] for i in range(3) for k in range(3)])


def _sqdist(p, corners):
    """:func:`point_triangle_sqdist` of coordinate arrays: ``p = [px, py, pz]``, ``corners = [ax, ..., cz]``."""
    px, py, pz = p
    ax, ay, az, bx, by, bz, cx, cy, cz = corners
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    vc = d1 * d4 - d3 * d2
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    # The kernel's regions in its order; each pair takes the first that holds (assigned last to first).
    conditions = [
        (d1 <= 0.0) & (d2 <= 0.0),
        (d3 >= 0.0) & (d4 <= d3),
        (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0),
        (d6 >= 0.0) & (d5 <= d6),
        (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0),
        (va <= 0.0) & ((d4 - d3) >= 0.0) & ((d5 - d6) >= 0.0),
    ]
    region = np.full(len(px), len(conditions), dtype=np.int8)
    for k in range(len(conditions) - 1, -1, -1):
        region[conditions[k]] = k
    qx, qy, qz = np.empty_like(px), np.empty_like(px), np.empty_like(px)
    for k in range(len(conditions) + 1):
        i = np.flatnonzero(region == k)
        if not len(i):
            continue
        if k == 0:
            q = ax[i], ay[i], az[i]
        elif k == 1:
            q = bx[i], by[i], bz[i]
        elif k == 2:
            v = np.where(d1[i] > d3[i], d1[i] / np.where(d1[i] > d3[i], d1[i] - d3[i], 1.0), 0.0)
            q = ax[i] + v * abx[i], ay[i] + v * aby[i], az[i] + v * abz[i]
        elif k == 3:
            q = cx[i], cy[i], cz[i]
        elif k == 4:
            w = np.where(d2[i] > d6[i], d2[i] / np.where(d2[i] > d6[i], d2[i] - d6[i], 1.0), 0.0)
            q = ax[i] + w * acx[i], ay[i] + w * acy[i], az[i] + w * acz[i]
        elif k == 5:
            e, f = d4[i] - d3[i], d5[i] - d6[i]
            w = np.where(e + f > 0.0, e / np.where(e + f > 0.0, e + f, 1.0), 0.0)
            q = bx[i] + w * (cx[i] - bx[i]), by[i] + w * (cy[i] - by[i]), bz[i] + w * (cz[i] - bz[i])
        else:
            denom = va[i] + vb[i] + vc[i]
            inner = denom > 0.0
            v = vb[i] / np.where(inner, denom, 1.0)
            w = vc[i] / np.where(inner, denom, 1.0)
            q = tuple(np.where(inner, o[i] + u[i] * v + t[i] * w, o[i])  # degenerate: its edges were all handled
                      for o, u, t in ((ax, abx, acx), (ay, aby, acy), (az, abz, acz)))
        qx[i], qy[i], qz[i] = q
    dx, dy, dz = px - qx, py - qy, pz - qz
    return dx * dx + dy * dy + dz * dz
