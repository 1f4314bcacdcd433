"""The error metric for contours: two-sided distance between polylines (point to segment).

The curve counterpart of :func:`spectralc.metrics.surface_error`, with the
same result keys so that reports and ``compare`` read the same:

* each direction samples its source polylines uniformly by arc length
  (``samples`` stratified points, deterministic, no seed) and measures
  every sample's distance to the nearest segment of the other side (see
  below); RMS and mean are over those samples;
* the max also covers every vertex of the source (``with_max``);
* the two directions combine as ``sqrt((RMS_a->b**2 + RMS_b->a**2) / 2)``,
  relative figures are over the reference's bounding-box diagonal.

Nearest segments are found with a k-d tree of segment midpoints: the
distance to the nearest of :data:`CANDIDATES` segments by midpoint is
measured exactly. It is exact whenever the two sides are closer than a few
segment lengths; farther apart it can exceed the true distance, by at most
``h`` (half the longest segment of the other side; the nearest segment's
midpoint is within ``d + h``), and in practice by about ``h²/2d``, which is
small exactly where it can happen.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .errors import ParameterError
from .metrics import bbox_diagonal

MIN_SAMPLES = 20000
#: Nearest segment midpoints whose segments are measured exactly, per point.
CANDIDATES = 4
#: Points per k-d tree query (bounds the candidate arrays' memory).
CHUNK = 1 << 17


def segments(curves):
    """Start and end points of every segment of a list of polylines: two (m, 3) arrays."""
    starts, ends = [], []
    for c in curves:
        P = c.points
        Q = np.roll(P, -1, axis=0) if c.closed else P[1:]
        starts.append(P if c.closed else P[:-1])
        ends.append(Q)
    return np.concatenate(starts), np.concatenate(ends)


def arc_samples(curves, count):
    """``count`` points spread uniformly by arc length over the polylines (stratified, deterministic).

    Examples
    --------
    >>> from spectralc.curve_io import Curve
    >>> line = Curve(np.array([[0., 0, 0], [4, 0, 0]]), closed=False)
    >>> arc_samples([line], 4)[:, 0].tolist()
    [0.5, 1.5, 2.5, 3.5]
    """
    A, B = segments(curves)
    length = np.linalg.norm(B - A, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    if cum[-1] == 0:
        return A[:1].repeat(count, axis=0)
    s = (np.arange(count) + 0.5) * (cum[-1] / count)
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(A) - 1)
    t = np.divide(s - cum[seg], length[seg], out=np.zeros(count), where=length[seg] > 0)
    return A[seg] + t[:, None] * (B[seg] - A[seg])


def point_segment_distance(points, starts, ends):
    """Distance from each point to the segment of the same row (arrays broadcasting to (..., 3))."""
    d = ends - starts
    w = points - starts
    dd = (d * d).sum(axis=-1)
    t = np.clip(np.divide((w * d).sum(axis=-1), dd, out=np.zeros(dd.shape), where=dd > 0), 0.0, 1.0)
    r = w - t[..., None] * d
    return np.sqrt((r * r).sum(axis=-1))


def distance_to_polylines(points, curves):
    """Exact distance from each point to the nearest segment of ``curves``.

    Parameters
    ----------
    points : (k, 3) float array
    curves : list of Curve

    Returns
    -------
    (k,) float array
    """
    A, B = segments(curves)
    # An unbalanced tree builds twice as fast and queries about as fast.
    tree = cKDTree(0.5 * (A + B), balanced_tree=False, compact_nodes=False)
    k = min(CANDIDATES, len(A))
    dist = np.empty(len(points))
    for lo in range(0, len(points), CHUNK):
        chunk = points[lo : lo + CHUNK]
        _, j = tree.query(chunk, k=k, workers=-1)
        j = j.reshape(len(chunk), k)
        dist[lo : lo + CHUNK] = point_segment_distance(chunk[:, None, :], A[j], B[j]).min(axis=1)
    return dist


def _one_direction(source, target, count, with_max):
    on_arc = distance_to_polylines(arc_samples(source, count), target)
    worst = float(on_arc.max())
    if with_max:
        worst = max(worst, float(distance_to_polylines(np.concatenate([c.points for c in source]), target).max()))
    return {"rms": float(np.sqrt(np.mean(on_arc**2))), "mean": float(np.mean(on_arc)), "max": worst}


def polyline_error(reference, test, samples=None, with_max=True):
    """Two-sided distance between two sets of polylines.

    Parameters
    ----------
    reference, test : list of Curve
        The reference (its bounding-box diagonal normalises the relative
        figures) and the polylines compared with it. Point counts need not match.
    samples : int, optional
        Arc-length samples per direction; default ``max(20000, points)``.
    with_max : bool
        Also measure every vertex for the maximum (doubles the cost); when
        False, ``max`` is over the arc-length samples only.

    Returns
    -------
    dict
        Keys as :func:`spectralc.metrics.surface_error`: ``rms``, ``mean``,
        ``max`` (relative), ``rms_abs``, ``mean_abs``, ``max_abs``,
        ``ref_to_test``, ``test_to_ref``, ``diag``, ``samples``, and
        ``vertex_rms``: the per-point displacement RMS over ``diag`` when both
        sides have the same polylines' point counts (else None).

    Examples
    --------
    >>> from spectralc.curve_io import Curve
    >>> a = Curve(np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0]]), closed=False)
    >>> b = Curve(a.points + [0, 0, 0.01], closed=False)
    >>> round(polyline_error([a], [b])["max_abs"], 6)
    0.01
    """
    n = max(sum(len(c) for c in reference), sum(len(c) for c in test))
    samples = max(MIN_SAMPLES, n) if samples is None else int(samples)
    if samples < 1:
        raise ParameterError(f"samples must be positive, got {samples}")
    P = np.concatenate([c.points for c in reference])
    diag = bbox_diagonal(P)
    forward = _one_direction(reference, test, samples, with_max)
    backward = _one_direction(test, reference, samples, with_max)
    rms_abs = float(np.sqrt((forward["rms"] ** 2 + backward["rms"] ** 2) / 2.0))
    mean_abs = (forward["mean"] + backward["mean"]) / 2.0
    max_abs = max(forward["max"], backward["max"])
    scale = 1.0 / diag if diag > 0 else float("nan")
    same = [len(c) for c in reference] == [len(c) for c in test]
    vertex_rms = None
    if same:
        Q = np.concatenate([c.points for c in test])
        vertex_rms = float(np.sqrt(np.mean(np.sum((Q - P) ** 2, axis=1)))) * scale
    return {"rms": rms_abs * scale, "mean": mean_abs * scale, "max": max_abs * scale,
            "rms_abs": rms_abs, "mean_abs": mean_abs, "max_abs": max_abs,
            "ref_to_test": forward, "test_to_ref": backward, "diag": diag, "samples": samples,
            "vertex_rms": vertex_rms}
