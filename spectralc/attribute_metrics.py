"""Attribute errors between two meshes: UV error and normal angle error at matched surface samples.

Points are drawn uniformly by area on the reference A (the same seeded
sampler as the surface metric, :func:`metrics.face_samples`), each is
matched to its closest point on B, and the attribute is interpolated
(barycentrically, per corner) at both: UVs compare as the distance between
the two UVs relative to A's UV range (the larger side of its UV bounding
box, the unit of ``--uv-error``), normals as the angle between the two
interpolated, normalised normals. A mesh without normals is given the
area-weighted vertex normals of its surface
(:func:`attributes.normals.vertex_normals`), what a viewer computes.

The closest point on B is exact: a k-d tree of B's triangle centroids gives
a first distance, and every triangle whose centroid is within that distance
plus its own radius is measured (:func:`closest_points`). A sample whose match falls
across a UV seam (the two sides of the seam are one surface point with two
UVs) would count a whole chart jump. Where B moved, the closest point is
only known to within how far B moved, along the surface as well as across
it, so among the candidates no farther than the closest plus
:data:`SEAM_FACTOR` times the RMS closest distance of all samples (plus
:data:`SEAM_TOLERANCE` for round-off) the one with the nearest UV is used;
on identical meshes that is the closest triangle alone.

Colours are interpolated linearly at both ends of a match and compared as
fractions of their type's range (:func:`spectralc.attributes.color.sample_error`).
"""

from __future__ import annotations

import numpy as np

from .attributes import color
from .attributes.normals import vertex_normals
from .metrics import face_sample_coordinates

#: Samples on the reference (at least; one per face if there are more faces).
MIN_SAMPLES = 20000
#: Closest triangles kept per sample (the seam rule chooses among them).
CANDIDATES = 16
#: Samples per batch of the exact search (bounds its memory).
CHUNK = 2048
#: Candidates this many RMS sample distances farther than the closest still count as closest (seams).
SEAM_FACTOR = 5.0
#: ... and this much of A's bbox diagonal more (round-off).
SEAM_TOLERANCE = 1e-9

__all__ = ["attribute_error", "uv_error", "normal_error", "closest_points"]


def attribute_error(reference, test, samplenum=None):
    """UV and normal errors of ``test`` against ``reference`` (two :class:`~spectralc.formats.base.Mesh`).

    Returns
    -------
    dict
        ``uv``: :func:`uv_error` or None when either mesh has no UVs;
        ``normals``: :func:`normal_error` or None when neither has normals;
        ``colors``: :func:`spectralc.attributes.color.sample_error` when
        both meshes have per-vertex colours, else None.
    """
    samples = _samples(reference, samplenum)
    match = closest_points(test.vertices, test.faces, samples[1], _diagonal(reference.vertices))
    out = {"uv": None, "normals": None, "colors": None}
    if _has(reference, "uv") and _has(test, "uv"):
        out["uv"] = uv_error(reference, test, samples, match)
    if _has(reference, "normals") or _has(test, "normals"):
        out["normals"] = normal_error(reference, test, samples, match)
    if reference.colors is not None and test.colors is not None:
        out["colors"] = color.sample_error(reference, test, samples, match)
    return out


def _has(mesh, name):
    index = {"uv": "uv_indices", "normals": "normal_indices"}[name]
    return getattr(mesh, name, None) is not None and getattr(mesh, index, None) is not None


def _diagonal(V):
    return float(np.linalg.norm(np.ptp(np.asarray(V, dtype=np.float64), axis=0)))


def _samples(mesh, samplenum=None):
    """``(face index, points, barycentric coordinates)`` of area-uniform samples on ``mesh``."""
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    face, bary = face_sample_coordinates(V, F, int(samplenum or max(MIN_SAMPLES, len(F))))
    return face, np.einsum("kj,kjd->kd", bary, V[F[face]]), bary


def closest_points(V, F, points, diagonal=None):
    """Closest points on ``(V, F)`` for each of ``points``: the :data:`CANDIDATES` nearest triangles, exactly.

    A triangle with centroid ``c`` and radius ``r`` (farthest corner from
    ``c``) can only hold a point within ``d`` of ``p`` if ``|p − c| ≤ d + r``;
    ``d`` starts as the distance to the triangles of the nearest centroids,
    and every triangle that passes the test is measured.

    Returns
    -------
    faces : (k, c) int array
        Candidate triangles, closest first (``valid`` marks those that count
        as closest, see the module's description).
    bary : (k, c, 3) float array
        Barycentric coordinates of the closest point on each candidate.
    valid : (k, c) bool array

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> f, b, ok = closest_points(V, np.array([[0, 1, 2]]), np.array([[0.25, 0.25, 1.0]]))
    >>> int(f[0, 0]), np.round(b[0, 0], 6).tolist()
    (0, [0.5, 0.25, 0.25])
    """
    from scipy.spatial import cKDTree  # not at import: encode --help loads no scipy

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64)
    k = min(CANDIDATES, len(F))
    centroids = V[F].mean(axis=1)
    radius = np.linalg.norm(V[F] - centroids[:, None, :], axis=2).max(axis=1)
    tree = cKDTree(centroids)
    near = tree.query(points, k=k)[1].reshape(len(points), k)
    bound = _distances(points, V, F, near)[1].min(axis=1)
    faces = np.empty((len(points), k), dtype=np.int64)
    bary = np.empty((len(points), k, 3))
    d = np.empty((len(points), k))
    for start in range(0, len(points), CHUNK):
        part = slice(start, start + CHUNK)
        balls = tree.query_ball_point(points[part], bound[part] + radius.max())
        counts = np.array([len(b) for b in balls])
        rows = np.repeat(np.arange(len(counts)), counts)
        cand = np.concatenate([np.asarray(b, dtype=np.int64) for b in balls])
        gap = np.linalg.norm(points[part][rows] - centroids[cand], axis=1)
        keep = gap <= bound[part][rows] + radius[cand] + 1e-12 * (1 + bound[part][rows])
        rows, cand = rows[keep], cand[keep]
        b_all, d_all = _distances(points[part][rows][:, None, :], V, F, cand[:, None])
        d_all = d_all[:, 0]
        order = np.lexsort((d_all, rows))
        rows, cand, b_all, d_all = rows[order], cand[order], b_all[order, 0], d_all[order]
        rank = np.arange(len(rows)) - np.searchsorted(rows, rows)
        top = rank < k
        faces[part] = -1
        d[part] = np.inf
        faces[part][rows[top], rank[top]] = cand[top]
        bary[part][rows[top], rank[top]] = b_all[top]
        d[part][rows[top], rank[top]] = d_all[top]
    # Fewer than k triangles passed for a point: repeat its closest (never valid twice over).
    missing = faces < 0
    faces[missing] = np.broadcast_to(faces[:, :1], faces.shape)[missing]
    bary[missing] = np.broadcast_to(bary[:, :1], bary.shape)[missing]
    tolerance = SEAM_TOLERANCE * (diagonal if diagonal else _diagonal(V))
    spread = SEAM_FACTOR * float(np.sqrt(np.mean(d[:, 0] ** 2))) if len(d) else 0.0
    return faces, bary, (d <= d[:, :1] + spread + tolerance) & ~missing


def _distances(P, V, F, candidates):
    """Barycentric coordinates and distance of the closest point on each candidate triangle.

    ``P`` is (k, 3) or (k, 1, 3), ``candidates`` (k, c).
    """
    P = P.reshape(len(P), 1, 3)
    A, B, C = (V[F[candidates, j]] for j in range(3))
    bary = _closest_barycentric(np.broadcast_to(P, A.shape), A, B, C)
    Q = bary[..., :1] * A + bary[..., 1:2] * B + bary[..., 2:] * C
    return bary, np.linalg.norm(Q - P, axis=2)


def _closest_barycentric(P, A, B, C):
    """Barycentric coordinates of the closest point of triangle ABC to P (Ericson 5.1.5), vectorised."""
    ab, ac, ap = B - A, C - A, P - A
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = P - B
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = P - C
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        out = np.stack([1 - v - w, v, w], axis=-1)
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
    edge_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    out = np.where(edge_bc[..., None], np.stack([0 * t_bc, 1 - t_bc, t_bc], axis=-1), out)
    edge_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out = np.where(edge_ac[..., None], np.stack([1 - t_ac, 0 * t_ac, t_ac], axis=-1), out)
    edge_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out = np.where(edge_ab[..., None], np.stack([1 - t_ab, t_ab, 0 * t_ab], axis=-1), out)
    corner = [((d6 >= 0) & (d5 <= d6), (0, 0, 1)), ((d3 >= 0) & (d4 <= d3), (0, 1, 0)),
              ((d1 <= 0) & (d2 <= 0), (1, 0, 0))]
    for mask, value in corner:
        out = np.where(mask[..., None], np.array(value, dtype=np.float64), out)
    return out


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _interpolate(values, indices, faces, bary):
    """Per-corner ``values[indices]`` interpolated at barycentric ``bary`` of ``faces``; NaN where missing."""
    idx = np.asarray(indices, dtype=np.int64)[faces]  # (..., 3)
    ok = np.all(idx >= 0, axis=-1)
    got = np.einsum("...j,...jd->...d", bary, np.asarray(values, dtype=np.float64)[np.where(idx >= 0, idx, 0)])
    got[~ok] = np.nan
    return got


def uv_error(reference, test, samples=None, match=None):
    """UV distance at matched samples, relative to the reference's UV range.

    Returns
    -------
    dict
        ``rms_rel``, ``max_rel`` (fractions of ``range``), ``range``, ``samples``
        (samples where both meshes have UVs).
    """
    samples = _samples(reference) if samples is None else samples
    faces_b, bary_b, valid = closest_points(test.vertices, test.faces, samples[1]) if match is None else match
    used = np.unique(reference.uv_indices[reference.uv_indices >= 0])
    extent = float(np.ptp(np.asarray(reference.uv, dtype=np.float64)[used], axis=0).max()) or 1.0
    a = _interpolate(reference.uv, reference.uv_indices, samples[0], samples[2])
    b = _interpolate(test.uv, test.uv_indices, faces_b, bary_b)  # (k, c, 2)
    d = np.linalg.norm(b - a[:, None, :], axis=2)
    d = np.where(valid & np.isfinite(d), d, np.inf).min(axis=1)
    d = d[np.isfinite(d)] / extent
    if not d.size:
        return None
    return {"rms_rel": float(np.sqrt(np.mean(d * d))), "max_rel": float(d.max()), "range": extent,
            "samples": int(d.size)}


def normal_error(reference, test, samples=None, match=None):
    """Angle between the interpolated normals at matched samples, in degrees (seams as for UVs: the nearest).

    Returns
    -------
    dict
        ``rms_deg``, ``mean_deg``, ``max_deg``, ``samples``, and
        ``a_normals``/``b_normals``: ``"file"`` or ``"recomputed"`` (the mesh had none).
    """
    samples = _samples(reference) if samples is None else samples
    faces_b, bary_b, valid = closest_points(test.vertices, test.faces, samples[1]) if match is None else match
    Na, ia, sa = _normals_of(reference)
    Nb, ib, sb = _normals_of(test)
    a = _unit(_interpolate(Na, ia, samples[0], samples[2]))
    b = _unit(_interpolate(Nb, ib, faces_b, bary_b))  # (k, c, 3): every candidate, as for UVs
    cosine = np.clip(np.einsum("kd,kcd->kc", a, b), -1.0, 1.0)
    angle = np.degrees(np.arccos(np.where(valid & np.isfinite(cosine), cosine, -np.inf).max(axis=1)))
    angle = angle[np.isfinite(angle)]
    if not angle.size:
        return None
    return {"rms_deg": float(np.sqrt(np.mean(angle**2))), "mean_deg": float(angle.mean()),
            "max_deg": float(angle.max()), "samples": int(angle.size), "a_normals": sa, "b_normals": sb}


def _normals_of(mesh):
    if mesh.normals is not None and mesh.normal_indices is not None:
        return mesh.normals, mesh.normal_indices, "file"
    return vertex_normals(mesh.vertices, mesh.faces), mesh.faces, "recomputed"


def _unit(N):
    with np.errstate(invalid="ignore", divide="ignore"):
        return N / np.linalg.norm(N, axis=-1, keepdims=True)
