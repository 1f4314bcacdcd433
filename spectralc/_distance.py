"""Exact point-to-mesh distances on a uniform grid (numba kernels for :mod:`spectralc.metrics`).

The grid holds every triangle in each cell its bounding box overlaps; a
query visits cells in growing shells around the point's cell and stops once
the best distance found is no more than the distance to the next shell, so
the answer is the exact closest-point distance (Ericson, *Real-Time
Collision Detection*, 5.1.5, for the point-triangle part). It is what
pymeshlab's Hausdorff filter computes, without a MeshSet round trip.
"""

from __future__ import annotations

from ._kernels import kernel
import numpy as np

#: Cells per face, about: fewer cells hold more triangles each, more cost memory.
CELLS_PER_FACE = 1.0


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
def _query(P, V, F, origin, cell, shape, starts, entries, out):
    nx, ny, nz = shape[0], shape[1], shape[2]
    rings = max(nx, max(ny, nz))
    for q in range(P.shape[0]):
        px, py, pz = P[q, 0], P[q, 1], P[q, 2]
        ci = min(max(int((px - origin[0]) / cell), 0), nx - 1)
        cj = min(max(int((py - origin[1]) / cell), 0), ny - 1)
        ck = min(max(int((pz - origin[2]) / cell), 0), nz - 1)
        best = np.inf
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
                            a, b, d = F[t, 0], F[t, 1], F[t, 2]
                            s = _point_triangle_sqdist(px, py, pz, V[a, 0], V[a, 1], V[a, 2],
                                                       V[b, 0], V[b, 1], V[b, 2], V[d, 0], V[d, 1], V[d, 2])
                            if s < best:
                                best = s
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

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> Grid(V, np.array([[0, 1, 2]])).distances(np.array([[0.2, 0.2, 0.5], [2.0, 0, 0]]))
    array([0.5, 1. ])
    """

    def __init__(self, V, F):
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.F = np.ascontiguousarray(F, dtype=np.int64)
        T = self.V[self.F]
        lo, hi = T.min(axis=1), T.max(axis=1)
        self.origin = self.V.min(axis=0)
        extent = np.maximum(self.V.max(axis=0) - self.origin, 0.0)
        # Cells about the size of the triangles, as many as faces (flat or
        # thin meshes: the volume rule alone would give huge cells).
        diag = float(np.linalg.norm(extent)) or 1.0
        by_volume = (np.prod(np.maximum(extent, diag * 1e-3)) / max(CELLS_PER_FACE * len(F), 1)) ** (1 / 3)
        by_edges = float(np.median(np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2))) if len(F) else diag
        self.cell = max(min(by_volume, 4 * by_edges), by_edges, diag * 1e-6)
        self.shape = np.maximum(np.ceil(extent / self.cell).astype(np.int64), 1)
        starts = np.zeros(int(np.prod(self.shape)) + 1, dtype=np.int64)
        _fill_grid(lo, hi, self.origin, self.cell, self.shape, True, starts, starts[:0])
        np.cumsum(starts, out=starts)
        self.entries = np.empty(int(starts[-1]), dtype=np.int64)
        _fill_grid(lo, hi, self.origin, self.cell, self.shape, False, starts, self.entries)
        self.starts = starts

    def distances(self, P):
        """Exact distance from each point of ``P`` ((k, 3) array) to the surface."""
        P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(P))
        _query(P, self.V, self.F, self.origin, self.cell, self.shape, self.starts, self.entries, out)
        return out
