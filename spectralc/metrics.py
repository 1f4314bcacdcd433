"""The surface error metric every figure of the project is quoted in.

Distances are measured by pymeshlab's ``get_hausdorff_distance`` filter
(closest point on the other surface), in both directions, and reported
relative to the reference's bounding-box diagonal:

* RMS and mean over area-uniform face samples (``sampleface``), the two
  directions combined as ``sqrt((RMS_r->t**2 + RMS_t->r**2) / 2)``;
* max over vertex, edge and face samples in both directions.

The samples are drawn here, with a fixed seed, and handed to the filter as a
point cloud that it samples vertex by vertex. pymeshlab's own Monte Carlo
sampler draws from one process-wide generator that cannot be seeded, so its
result would depend on how many distances were computed before; ours gives
the same number for the same meshes every time. The sample distributions are
the filter's: faces picked with probability proportional to their area and a
uniform point inside, edges sampled at even arc-length spacing.
"""

from __future__ import annotations

import functools
import threading

import numpy as np

from .errors import ParameterError
from .mesh_io import validate
from .quiet import native_stdout_to_stderr

MIN_SAMPLES = 60000
SAMPLING_SEED = 0
#: Distances are searched exactly (by pymeshlab) up to this fraction of the
#: larger bbox diagonal. A sample whose nearest vertex or sample of the other
#: mesh is farther is "far": its distance is that nearest-point distance, an
#: upper bound within the other mesh's sample spacing. pymeshlab's grid
#: search costs up to milliseconds per sample far from its mesh (a figure
#: against a horse took over 15 minutes), and no decoded mesh comes near this.
SEARCH_RADIUS = 0.05
#: ... and up to this many median edge lengths: pymeshlab's cost per sample
#: grows as the cube of the reach in grid cells, which follow the edges.
SEARCH_EDGES = 16
#: The near/far split queries a KD-tree of a subset of the other surface's
#: points (the full set makes radius queries crawl): at least this many, and
#: enough that their spacing is at most a quarter of the search radius.
SPLIT_POINTS = 16384
SPLIT_SPACING = 0.25
#: Far samples: at most this many per point set are measured, as an evenly
#: strided subset of the (already random) samples, with nearest-point queries
#: accurate to FAR_TOLERANCE (a KD-tree's exact query degrades to a scan
#: for points far outside its data).
FAR_SAMPLES = 4096
FAR_TOLERANCE = 0.02


def bbox_diagonal(vertices):
    """Length of the axis-aligned bounding box diagonal of a point set.

    Parameters
    ----------
    vertices : (n, 3) float array

    Returns
    -------
    float

    Examples
    --------
    >>> bbox_diagonal(np.array([[0., 0, 0], [3, 4, 0]]))
    5.0
    """
    V = np.asarray(vertices, dtype=np.float64)
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def face_samples(vertices, faces, count, seed=SAMPLING_SEED):
    """Points drawn uniformly by area on a triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    count : int
        Number of points.
    seed : int
        Seed of the generator; the same seed gives the same points.

    Returns
    -------
    (count, 3) float array

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> P = face_samples(V, np.array([[0, 1, 2]]), 100)
    >>> bool(np.all(P[:, 0] + P[:, 1] <= 1 + 1e-12))
    True
    """
    V = np.asarray(vertices, dtype=np.float64)
    return within_faces(V, faces, *face_sample_coordinates(V, faces, count, seed))


def within_faces(X, faces, face, bary):
    """A per-vertex field ``X`` at the points of :func:`face_sample_coordinates`, linearly within each face."""
    F = np.asarray(faces)[face]
    return bary[:, :1] * X[F[:, 0]] + bary[:, 1:2] * X[F[:, 1]] + bary[:, 2:] * X[F[:, 2]]


def face_sample_coordinates(vertices, faces, count, seed=SAMPLING_SEED):
    """Where :func:`face_samples` puts its points: each point's face and barycentric coordinates.

    Returns
    -------
    face : (count,) int array
    bary : (count, 3) float array
    """
    return _draw_in_faces(_cumulative_areas(vertices, faces), count, seed)


def _cumulative_areas(vertices, faces):
    """Running sum of the faces' areas, from which :func:`_draw_in_faces` picks faces."""
    V, F = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
    first = V[F[:, 0]]
    return np.cumsum(0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - first, V[F[:, 2]] - first), axis=1))


def _draw_in_faces(cumulative, count, seed):
    """:func:`face_sample_coordinates` from the faces' :func:`_cumulative_areas` (a mesh drawn from twice sums once)."""
    rng = np.random.default_rng(seed)
    picked = np.searchsorted(cumulative, rng.random(count) * cumulative[-1], side="right")
    picked = np.minimum(picked, len(cumulative) - 1)
    # Square-root warping of two uniforms gives uniform barycentric coordinates.
    r1 = np.sqrt(rng.random(count))
    r2 = rng.random(count)
    return picked, np.column_stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2])


def used_vertices(faces, n_vertices):
    """The vertices some face uses, ascending (``np.unique(faces)``, by a mask: O(m), not a sort).

    Examples
    --------
    >>> used_vertices(np.array([[0, 2, 3]]), 5).tolist()
    [0, 2, 3]
    """
    used = np.zeros(n_vertices, dtype=bool)
    used[np.asarray(faces).ravel()] = True
    return np.flatnonzero(used)


def edge_samples(vertices, faces, count, edges=None):
    """``count`` points evenly spaced by arc length along the mesh's edges.

    The undirected edges are laid end to end and sampled every
    ``total length / count``, so long edges get several points and short ones
    may get none (their end points are covered by vertex samples).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    count : int
        Number of points over all edges.
    edges : (e, 2) int array, optional
        :func:`spectralc.laplacian.edges` of the faces, when the caller has them.

    Returns
    -------
    (count, 3) float array (empty if every edge has zero length)

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [2, 0, 0], [0, 1, 0]])
    >>> P = edge_samples(V, np.array([[0, 1, 2]]), 30)
    >>> int(np.count_nonzero(P[:, 1] == 0))  # the edge of length 2 holds 2/(3+sqrt 5)
    11
    """
    V = np.asarray(vertices, dtype=np.float64)
    return along_edges(V, *edge_sample_coordinates(V, faces, count, edges))


def along_edges(X, edges, edge, t):
    """A per-vertex field ``X`` at the points of :func:`edge_sample_coordinates`, linearly along each edge."""
    t = t[:, None]
    return (1.0 - t) * X[edges[edge, 0]] + t * X[edges[edge, 1]]


def edge_sample_coordinates(vertices, faces, count, edges=None):
    """Where :func:`edge_samples` puts its points: the edges, and each point's edge and parameter along it.

    Returns
    -------
    edges : (e, 2) int array
    edge : (k,) int array
        Row of ``edges`` of each point (``k`` is ``count``, or 0).
    t : (k,) float array
        Its parameter from the edge's first vertex (0) to its second (1).
    """
    from .laplacian import edges as mesh_edges

    V = np.asarray(vertices, dtype=np.float64)
    E = mesh_edges(faces) if edges is None else edges
    lengths = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    ends = np.cumsum(lengths)
    if count <= 0 or len(E) == 0 or ends[-1] == 0.0:
        return E, np.zeros(0, dtype=np.int64), np.zeros(0)
    arc = (np.arange(count) + 0.5) * (ends[-1] / count)
    edge = np.minimum(np.searchsorted(ends, arc, side="right"), len(E) - 1)
    t = np.clip((arc - (ends[edge] - lengths[edge])) / np.where(lengths[edge] > 0, lengths[edge], 1.0), 0.0, 1.0)
    return E, edge, t


class FaceGeometry:
    """A mesh's face normals, areas and bounding-box diagonal, computed once.

    Rate control compares many reconstructions with one original: its
    normals and areas (half of :func:`displacement_error`'s work, and of
    :func:`flipped_fraction`'s), and the distance grid of :func:`vertex_max`,
    are the same every time.

    Attributes
    ----------
    vertices : (n, 3) float64 array
    faces : (m, 3) int array
    cross : (m, 3) float array
        Each face's ``(b - a) x (c - a)``.
    area2 : (m,) float array
        Its length, twice the face's area.
    unit : (m, 3) float array
        The unit normal (zero for a degenerate face).
    diag : float
        :func:`bbox_diagonal` of the vertices.

    Examples
    --------
    >>> g = FaceGeometry(np.array([[0., 0, 0], [2, 0, 0], [0, 2, 0]]), np.array([[0, 1, 2]]))
    >>> g.area2.tolist(), g.unit.tolist()
    ([4.0], [[0.0, 0.0, 1.0]])
    """

    def __init__(self, vertices, faces):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces)
        T = self.vertices[self.faces]
        self.cross = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        self.area2 = np.linalg.norm(self.cross, axis=1)
        self.unit = self.cross / np.where(self.area2 > 0, self.area2, 1.0)[:, None]
        self.diag = bbox_diagonal(self.vertices)
        self._grid = None

    @property
    def grid(self):
        """The :class:`spectralc._distance.Grid` of the surface, made on first use."""
        if self._grid is None:
            from ._distance import Grid

            self._grid = Grid(self.vertices, self.faces)
        return self._grid

    @functools.cached_property
    def median_edge(self):
        """:func:`_median_edge` of the surface, computed on first use."""
        return _median_edge(self.vertices, self.faces)


def displacement_error(V_ref, V_test, faces, reference=None, test=None):
    """First-order surface error of a displaced copy of a mesh, in closed form.

    For two meshes with the same faces (a decoded mesh and its original), a
    point with barycentric coordinates ``b`` on face ``f`` moves by
    ``sum(b_i * delta_i)``; to first order its distance to the other surface
    is the component of that motion along the face normal. Over area-uniform
    samples ``b`` is Dirichlet(1, 1, 1), whose moments give the mean square
    (``h2(a) / 6``) and the fourth moment (``h4(a) / 15``) of that distance
    on each face exactly, with ``a_i = n_f . delta_i`` and ``h_k`` the
    complete homogeneous symmetric polynomial. Each direction uses its own
    faces' normals and areas, as the metric samples each surface in turn.

    This is what rate control searches on: O(m), deterministic, and within
    about 1 % of :func:`surface_error`'s RMS on the sample meshes; the maximum
    is the largest normal component at a face corner (within about 6 % with
    the full spectrum, up to 20 % with a truncated one).

    Parameters
    ----------
    V_ref, V_test : (n, 3) float arrays
        Positions of the same vertices; ``V_ref``'s bbox diagonal normalises.
    faces : (m, 3) int array
    reference : FaceGeometry, optional
        ``FaceGeometry(V_ref, faces)``, made once when many test meshes are
        compared with one reference (rate control's candidates): the same
        result, without recomputing the reference's normals.
    test : FaceGeometry, optional
        ``FaceGeometry(V_test, faces)``, when the caller has it (rate control
        also passes it to :func:`flipped_fraction`).

    Returns
    -------
    dict
        ``rms``, ``max`` relative to ``diag`` (combined as in
        :func:`surface_error`); ``cv2``: per direction, the coefficient of
        variation of the squared distance over area-uniform samples, which
        sets the sampling noise of a measured RMS
        (:func:`rms_relative_se`); ``diag``.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> e = displacement_error(V, V + [0, 0, 0.1], np.array([[0, 1, 2]]))
    >>> round(e["rms"] * e["diag"], 12), round(e["max"] * e["diag"], 12)
    (0.1, 0.1)
    """
    ref = reference if reference is not None else FaceGeometry(V_ref, faces)
    V_test = np.asarray(V_test, dtype=np.float64)
    F = ref.faces
    delta = (V_test - ref.vertices)[F]  # (m, 3 corners, 3)
    mean_sq, cv2, peak = [], [], 0.0
    test = FaceGeometry(V_test, F) if test is None else test
    for area2, unit in ((ref.area2, ref.unit), (test.area2, test.unit)):
        a = np.einsum("fij,fj->fi", delta, unit)
        a2 = a * a  # products, not a ** k: float powers were half of this function's time
        power = [a.sum(axis=1), a2.sum(axis=1), (a2 * a).sum(axis=1), (a2 * a2).sum(axis=1)]
        h1 = power[0]
        h2 = (power[0] * h1 + power[1]) / 2
        h3 = (power[0] * h2 + power[1] * h1 + power[2]) / 3
        h4 = (power[0] * h3 + power[1] * h2 + power[2] * h1 + power[3]) / 4
        w = area2 / max(float(area2.sum()), np.finfo(float).tiny)
        m2, m4 = float(w @ (h2 / 6)), float(w @ (h4 / 15))
        mean_sq.append(m2)
        cv2.append(float(np.sqrt(max(m4 - m2 * m2, 0.0))) / m2 if m2 > 0 else 0.0)
        peak = max(peak, float(np.abs(a).max(initial=0.0)))
    diag = ref.diag
    scale = 1.0 / diag if diag > 0 else float("nan")
    return {"rms": float(np.sqrt(sum(mean_sq) / 2)) * scale, "max": peak * scale,
            "mean_sq": mean_sq, "cv2": cv2, "diag": diag}


def vertex_rms(V_ref, V_test, diag=None):
    """RMS per-vertex displacement ``sqrt(mean |V_test − V_ref|²)``, relative to ``V_ref``'s bbox diagonal.

    The error of users whose vertices carry meaning (UVs, skinning, ids):
    motion along the surface counts as much as motion off it. ``diag``
    replaces the diagonal (for part of a mesh, relative to the whole).

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [3, 4, 0]])
    >>> float(vertex_rms(V, V + [0.5, 0, 0]))
    0.1
    """
    V_ref = np.asarray(V_ref, dtype=np.float64)
    d = np.asarray(V_test, dtype=np.float64) - V_ref
    diag = (bbox_diagonal(V_ref) if diag is None else diag) or 1.0
    return float(np.sqrt(np.mean(np.einsum("ij,ij->i", d, d)))) / diag if len(d) else 0.0


def flipped_fraction(V_ref, V_test, faces, angle=np.pi / 2, reference=None, test=None):
    """Fraction of the non-degenerate faces whose normal turns by more than ``angle`` (default 90°).

    A flipped triangle is the visible failure of a reconstruction that
    moves vertices along the surface (:mod:`spectralc.detail`).
    ``reference`` and ``test``, :class:`FaceGeometry` of ``(V_ref, faces)``
    and ``(V_test, faces)``, save recomputing their normals.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> flipped_fraction(V, V * [1, -1, 1], np.array([[0, 1, 2]]))
    1.0
    """
    F = np.asarray(faces, dtype=np.int64)
    ref = reference if reference is not None else FaceGeometry(V_ref, F)
    test = test if test is not None else FaceGeometry(V_test, F)
    a, b = ref.cross, test.cross
    la, lb = ref.area2, test.area2
    valid = la > 0
    if not valid.any():
        return 0.0
    cos = np.einsum("ij,ij->i", a[valid], b[valid]) / np.maximum(la[valid] * lb[valid], np.finfo(float).tiny)
    return float(np.count_nonzero(cos < np.cos(angle))) / int(valid.sum())


#: :func:`vertex_max` measures the vertices in batches, the most displaced
#: first: this many, doubling, until no vertex left can be farther.
VERTEX_MAX_BATCH = 256


def vertex_max(V_ref, V_test, faces, reference=None):
    """The largest distance of a vertex of either mesh to the other surface, exactly, relative to the diagonal.

    For two meshes with the same faces: the vertex samples of
    :func:`surface_error`'s ``max`` (which also samples edges and faces, so
    this is a lower bound of it, usually equal: the maximum sits on a
    vertex). A vertex's distance to the other surface is at most its
    displacement, since its image lies on that surface, so the vertices are
    measured in order of displacement until the next cannot beat the
    largest distance found: a few hundred exact queries instead of all.

    Parameters
    ----------
    V_ref, V_test : (n, 3) float arrays
        Positions of the same vertices; ``V_ref``'s bbox diagonal normalises.
    faces : (m, 3) int array
    reference : FaceGeometry, optional
        ``FaceGeometry(V_ref, faces)``, whose distance grid is then built once.

    Returns
    -------
    float

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> F = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    >>> W = V.copy(); W[3, 2] += 0.5
    >>> round(vertex_max(V, W, F) * bbox_diagonal(V), 12)
    0.5
    """
    ref = reference if reference is not None else FaceGeometry(V_ref, faces)
    V_ref, F = ref.vertices, ref.faces
    V_test = np.asarray(V_test, dtype=np.float64)
    used = used_vertices(F, len(V_ref))
    moved = np.linalg.norm(V_test[used] - V_ref[used], axis=1)
    peak = 0.0
    # Each mesh's vertices against the other surface (the test's grid only if one is needed).
    for points, other in ((V_ref, lambda: FaceGeometry(V_test, F).grid), (V_test, lambda: ref.grid)):
        if moved.max(initial=0.0) > peak:
            peak = _farthest_first_max(other().distances, points[used], moved, peak)
    return peak / ref.diag if ref.diag > 0 else float("nan")


def _farthest_first_max(distances, points, bounds, peak=0.0):
    """The largest of ``peak`` and the distances of ``points``, each at most its bound.

    The points with the largest bounds are measured first, in doubling
    batches (:data:`VERTEX_MAX_BATCH` first), each batch picked by a
    partition rather than a sort of them all, until no bound left can beat
    the largest distance found: the same maximum as measuring them all, in a
    few hundred queries where a few points moved most.
    """
    left, batch = np.flatnonzero(bounds > peak), VERTEX_MAX_BATCH
    while len(left):
        if len(left) > batch:
            top = np.argpartition(bounds[left], len(left) - batch)[len(left) - batch:]
            first, left = left[top], np.delete(left, top)
        else:
            first, left = left, left[:0]
        peak = max(peak, float(distances(points[first]).max(initial=0.0)))
        left, batch = left[bounds[left] > peak], 2 * batch
    return peak


def rms_relative_se(estimate, samples):
    """Relative standard error of a measured RMS with ``samples`` face samples per direction.

    The metric's RMS is a Monte Carlo estimate: with ``N`` independent
    area-uniform samples per direction, the mean square of each direction
    has variance ``(cv * ms)^2 / N``, and the RMS's relative error is half
    the mean square's (delta method).

    Parameters
    ----------
    estimate : dict
        From :func:`displacement_error` (``mean_sq`` and ``cv2`` per direction).
    samples : int

    Returns
    -------
    float

    Examples
    --------
    >>> round(rms_relative_se({"mean_sq": [1.0, 1.0], "cv2": [2.0, 2.0]}, 40000), 6)
    0.003536
    """
    ms, cv = np.asarray(estimate["mean_sq"]), np.asarray(estimate["cv2"])
    total = float(ms.sum())
    if total <= 0:
        return 0.0
    var = float(np.sum((cv * ms) ** 2)) / samples
    return 0.5 * float(np.sqrt(var)) / total


def _area(V, F):
    """Total area of the faces."""
    T = V[F]
    return 0.5 * float(np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1).sum())


def _median_edge(V, F):
    """Median length of the faces' edges (each interior edge counted twice)."""
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F)
    corners = [V[F[:, i]] for i in range(3)]  # three gathers: V[F] and a rolled copy cost twice the memory
    lengths = np.concatenate([np.sqrt(np.einsum("ij,ij->i", d, d)) for d in
                              (corners[0] - corners[2], corners[1] - corners[0], corners[2] - corners[1])])
    return float(np.median(lengths))


def _pymeshlab_stats(V, F, point_sets, maxdist):
    """pymeshlab's RMS, mean, max and found count of the distances from each point set to the mesh ``(V, F)``."""
    import pymeshlab

    meshset = pymeshlab.MeshSet(verbose=False)
    meshset.add_mesh(pymeshlab.Mesh(V, F))
    target_id = meshset.current_mesh_id()
    stats = []
    for points in point_sets:
        if len(points) == 0:
            stats.append({"rms": 0.0, "mean": 0.0, "max": 0.0, "found": 0})
            continue
        meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=points))
        sampled_id = meshset.current_mesh_id()
        result = meshset.get_hausdorff_distance(
            sampledmesh=sampled_id, targetmesh=target_id, samplevert=True, sampleedge=False, sampleface=False,
            samplenum=len(points), maxdist=pymeshlab.PureValue(maxdist))
        meshset.set_current_mesh(sampled_id)
        meshset.delete_current_mesh()
        found = int(result["n_samples"])
        stats.append({"rms": float(result["RMS"]) if found else 0.0, "mean": float(result["mean"]) if found else 0.0,
                      "max": float(result["max"]), "found": found})
    return stats


def _interruptible(func, *args):
    """``func(*args)`` in a daemon thread, so that Ctrl-C is not held up by a long native call.

    pymeshlab releases the GIL while it computes, so the main thread keeps
    waiting in short, interruptible joins; on KeyboardInterrupt the worker is
    abandoned (it dies with the process).
    """
    box = {}

    def run():
        try:
            box["result"] = func(*args)
        except BaseException as exc:  # re-raised in the caller's thread
            box["error"] = exc

    worker = threading.Thread(target=run, name="spectralc-metric", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.05)
    if "error" in box:
        raise box["error"]
    return box["result"]


def _split_near_far(V, F, point_sets, other, other_area, radius):
    """Per point set on the surface ``(V, F)``: ``(near points, far distances, far count)``.

    Near points lie within ``radius`` of ``other``, points on the other
    surface, so that pymeshlab finds them within that reach. The other
    surface's points bound the surface distance from above; the far
    distances are measured on at most :data:`FAR_SAMPLES` of the far points
    (``far count`` says how many they stand for), each within
    :data:`FAR_TOLERANCE` of its nearest point's distance.
    """
    from scipy.spatial import cKDTree

    # n points spread over an area A are about sqrt(A / n) apart.
    wanted = max(SPLIT_POINTS, other_area / (SPLIT_SPACING * radius) ** 2)
    coarse = cKDTree(other[:: max(1, int(len(other) // wanted))])
    # A sample is within its longest edge of a vertex of its face: when every
    # vertex is that much inside the reach, so is every sample.
    used = V[used_vertices(F, len(V))]
    T = V[F]
    longest = float(np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2).max(initial=0.0))
    if np.all(coarse.query(used, distance_upper_bound=radius)[0] <= radius - longest):
        return [(P, np.zeros(0), 0) for P in point_sets]
    fine = cKDTree(other)
    split = []
    for points in point_sets:
        near = np.isfinite(coarse.query(points, distance_upper_bound=radius)[0]) if len(points) else \
            np.zeros(0, dtype=bool)
        far = np.flatnonzero(~near)
        count = len(far)
        if count > FAR_SAMPLES:
            far = far[np.linspace(0, count - 1, FAR_SAMPLES).astype(np.int64)]
        distances = fine.query(points[far], eps=FAR_TOLERANCE)[0] if len(far) else np.zeros(0)
        split.append((points[near], distances, count))
    return split


def _exact_direction(V, F, point_sets, corner_groups=None, faces_in_max=True, grid=None):
    """RMS, mean and max of the exact distances from ``(face samples, corners)`` to the mesh ``(V, F)``.

    ``corner_groups``, for meshes that share their faces, stand for the
    corners: pairs ``(reach, take)`` of a cheap upper bound of each corner's
    distance and a function giving the corners at some indices with tighter
    bounds (each corner's displacement from its own image on ``(V, F)``).
    They are searched as :func:`vertex_max` searches vertices, the
    farthest-displaced first, until none left can beat the largest distance
    found; a corner whose reach cannot is never formed. The maximum is the
    same; on a 1M-vertex mesh millions of corner queries become a few
    thousand. ``faces_in_max``: whether the face samples count for the
    maximum (not when a group holds the maximum's own face samples).
    ``grid``: the :class:`spectralc._distance.Grid` of ``(V, F)``, when the caller has it.
    """
    from ._distance import Grid

    grid = Grid(V, F) if grid is None else grid
    faces_, corners = point_sets
    d = grid.distances(faces_)
    peak = float(d.max(initial=0.0)) if faces_in_max else 0.0
    if corner_groups is None:
        peak = max(peak, float(grid.distances(corners).max(initial=0.0)))
    for reach, take in corner_groups or ():
        points, bounds = take(np.flatnonzero(reach > peak))
        peak = _farthest_first_max(grid.distances, points, bounds, peak)
    return {"rms": float(np.sqrt(np.mean(d * d))), "mean": float(np.mean(d)), "max": peak, "face_distances": d}


def _direction_stats(near_stats, far, corner_stats=None, corner_far=None):
    """Combine pymeshlab's figures on the near samples with the nearest-point distances of the far ones."""
    found = near_stats["found"]
    _, distances, count = far
    weight = count / max(len(distances), 1)
    total = max(found + count, 1)
    stats = {
        "rms": float(np.sqrt((found * near_stats["rms"] ** 2 + weight * float(distances @ distances)) / total)),
        "mean": (found * near_stats["mean"] + weight * float(distances.sum())) / total,
        "max": max(near_stats["max"], float(distances.max(initial=0.0))),
    }
    if corner_stats is not None:
        stats["max"] = max(stats["max"], corner_stats["max"], float(corner_far[1].max(initial=0.0)))
    return stats


def surface_error(V_ref, F_ref, V_test, F_test, samplenum=None, with_max=True,
                  seed=SAMPLING_SEED, engine="pymeshlab", max_samplenum=None, reference=None):
    """Two-sided surface distance between a reference and a test mesh.

    Parameters
    ----------
    V_ref, F_ref : (n, 3) float array, (m, 3) int array
        The reference (e.g. the original mesh); its bounding-box diagonal
        normalises every relative figure.
    V_test, F_test : (k, 3) float array, (l, 3) int array
        The mesh compared with it (e.g. the decoded mesh). Vertex order and
        count need not match.
    samplenum : int, optional
        Face samples per direction (and target edge samples per direction);
        default ``max(60000, n, k)``, the project's standard.
    with_max : bool
        Also sample vertices and edges for the maximum (doubles the cost);
        when False, ``max`` is over the face samples only.
    seed : int
        Seed of the face sampling.
    engine : {"pymeshlab", "exact"}
        Who measures the distances of the same samples: pymeshlab's
        Hausdorff filter (the reference, and what ``compare`` uses), or
        :class:`spectralc._distance.Grid`'s exact closest-point queries,
        which skip pymeshlab's import and round trip (a few times faster on
        small meshes; rate control's fast path) but search every distance,
        so they are for meshes that line up.
    max_samplenum : int, optional
        Face and edge samples per direction for the maximum, when it should
        be ``compare``'s while the RMS is measured on fewer (rate control's
        verification: the RMS needs a few thousand samples for its confidence,
        the sampled maximum keeps growing with the count). Default
        ``samplenum``. More than ``samplenum`` needs the exact engine and
        meshes that share their faces: the maximum's face samples are then
        searched as the corners are, farthest-displaced first (on
        cheburashka at the default, 256 exact queries per direction instead
        of 126,669). The maximum is the same as measuring
        ``max_samplenum`` samples in full.
    reference : FaceGeometry, optional
        ``FaceGeometry(V_ref, F_ref)``, when the caller compares several meshes
        with one reference (rate control): its distance grid and median edge
        are made once (a second each on a 1M-vertex mesh). The same figures.

    Returns
    -------
    dict
        ``rms``, ``mean``, ``max``: relative to ``diag``; ``rms_abs``,
        ``mean_abs``, ``max_abs``: in the meshes' units; ``ref_to_test`` and
        ``test_to_ref``: absolute ``rms``, ``mean``, ``max`` of each direction;
        ``diag``: the reference's bounding-box diagonal; ``samples``: face
        samples per direction (``max_samples`` for the maximum); ``vertex_rms``: RMS of the per-vertex
        displacement over ``diag`` when both meshes have the same faces
        (same vertex correspondence), else None. Per-vertex displacement is
        not the surface error (it also counts motion along the surface).
        ``search_radius``: the exact search's reach over ``diag``
        (:data:`SEARCH_RADIUS` × the larger diagonal, or
        :data:`SEARCH_EDGES` median edges if less); ``far_fraction``: the
        fraction of face samples (both directions) farther than it from
        the other surface, whose distances are nearest-point bounds on a
        subset (nonzero: the meshes do not line up).

    Examples
    --------
    >>> err = surface_error(V, F, V + [0, 0, 1e-3], F)  # doctest: +SKIP
    >>> err["rms"] <= 1e-3 / err["diag"]                # doctest: +SKIP
    True
    """
    V_ref, F_ref = validate(V_ref, F_ref)
    V_test, F_test = validate(V_test, F_test)
    if samplenum is None:
        samplenum = max(MIN_SAMPLES, len(V_ref), len(V_test))
    if int(samplenum) < 1:
        raise ParameterError(f"samplenum must be positive, got {samplenum}")
    samplenum = int(samplenum)
    max_samplenum = samplenum if max_samplenum is None else int(max_samplenum)
    diag = bbox_diagonal(V_ref)
    if reference is not None and (reference.vertices.shape != V_ref.shape or len(reference.faces) != len(F_ref)):
        raise ParameterError("reference is not the FaceGeometry of V_ref, F_ref")
    median_ref = reference.median_edge if reference is not None else _median_edge(V_ref, F_ref)
    radius = max(min(SEARCH_RADIUS * max(diag, bbox_diagonal(V_test)),
                     SEARCH_EDGES * max(median_ref, _median_edge(V_test, F_test))),
                 np.finfo(float).tiny)

    meshes = ((V_ref, F_ref), (V_test, F_test))
    # A decoded mesh and its original share their faces: their vertices and edges are found once.
    shared = len(V_ref) == len(V_test) and (F_ref is F_test or np.array_equal(F_ref, F_test))
    if max_samplenum < samplenum or (max_samplenum > samplenum and not (with_max and shared and engine == "exact")):
        raise ParameterError(f"max_samplenum ({max_samplenum}) must be at least samplenum ({samplenum}), and more "
                             "needs with_max, the exact engine and meshes that share their faces")
    topology = {}

    def sample_sets(V, F, grouped=False):
        """One mesh's ``(face samples, corners)``; with ``grouped`` and shared faces, its corners as groups by bound."""
        cumulative = _cumulative_areas(V, F)
        faces_ = within_faces(V, F, *_draw_in_faces(cumulative, samplenum, seed))
        if not with_max:
            return (faces_, V[:0]), None
        if not topology or not shared:
            from .laplacian import edges as mesh_edges

            topology.update(used=used_vertices(F, len(V)), edges=mesh_edges(F))
        used = topology["used"]
        E, edge, t = edge_sample_coordinates(V, F, max_samplenum, topology["edges"])
        if not (shared and grouped):
            return (faces_, np.concatenate([V[used], along_edges(V, E, edge, t)])), None
        # A corner's image on the other mesh (same vertex, or same edge and parameter, or same face and
        # barycentric coordinates) lies on that surface, so its distance is at most how far the pair moved
        # there, and a point of an edge or a face moved at most as far as the farthest of its vertices.
        moved = topology.setdefault("moved", V_test - V_ref)
        reach = topology.setdefault("reach", np.sqrt(np.einsum("ij,ij->i", moved, moved)))

        def norms(X):
            return np.sqrt(np.einsum("ij,ij->i", X, X))

        groups = [(reach[used], lambda i: (V[used[i]], reach[used[i]])),
                  (np.maximum(reach[E[:, 0]], reach[E[:, 1]])[edge],
                   lambda i: (along_edges(V, E, edge[i], t[i]), norms(along_edges(moved, E, edge[i], t[i]))))]
        if max_samplenum > samplenum:
            face, bary = _draw_in_faces(cumulative, max_samplenum, seed)
            groups.append((reach[F].max(axis=1)[face], lambda i: (
                within_faces(V, F, face[i], bary[i]), norms(within_faces(moved, F, face[i], bary[i])))))
        return (faces_, None), groups

    if engine == "exact":
        # One direction's samples at a time, each against the other surface (a 1M-vertex pair's samples and
        # grid are several hundred MB).
        apart = max_samplenum > samplenum  # the maximum's face samples are corners
        forward = _exact_direction(V_test, F_test, *sample_sets(V_ref, F_ref, True), faces_in_max=not apart)
        backward = _exact_direction(V_ref, F_ref, *sample_sets(V_test, F_test, True), faces_in_max=not apart,
                                    grid=None if reference is None else reference.grid)
        far = sum(int(np.count_nonzero(d > radius)) for d in (forward.pop("face_distances"),
                                                               backward.pop("face_distances")))
    elif engine == "pymeshlab":
        points = [sample_sets(V, F)[0] for V, F in meshes]
        # Every one of a surface's vertices and samples lies on it.
        on_surface = [np.concatenate([V, *sets]) for (V, _), sets in zip(meshes, points)]
        areas = [_area(V, F) for V, F in meshes]
        split = [_split_near_far(V, F, sets, other, area, radius)
                 for (V, F), sets, other, area in zip(meshes, points, on_surface[::-1], areas[::-1])]
        # Every near sample is within ``radius`` of the other surface, so pymeshlab finds it before this.
        maxdist = radius * (1.0 + 1e-4)
        with native_stdout_to_stderr():
            # Loaded in the main thread: pymeshlab set up from a worker thread
            # corrupts the heap at exit (Qt's per-thread state dies with it).
            import pymeshlab  # noqa: F401

            near = _interruptible(lambda: (
                _pymeshlab_stats(V_test, F_test, [part[0] for part in split[0]], maxdist),
                _pymeshlab_stats(V_ref, F_ref, [part[0] for part in split[1]], maxdist)))
        forward, backward = (
            _direction_stats(stats[0], parts[0], *((stats[1], parts[1]) if with_max else ()))
            for stats, parts in zip(near, split))
        far = sum(parts[0][2] for parts in split)
    else:
        raise ParameterError(f"unknown metric engine {engine!r} (use pymeshlab or exact)")

    rms_abs = float(np.sqrt((forward["rms"] ** 2 + backward["rms"] ** 2) / 2.0))
    mean_abs = (forward["mean"] + backward["mean"]) / 2.0
    max_abs = max(forward["max"], backward["max"])
    scale = 1.0 / diag if diag > 0 else float("nan")
    same_correspondence = V_ref.shape == V_test.shape and np.array_equal(F_ref, F_test)
    vertex_rms = (
        float(np.sqrt(np.mean(np.sum((V_test - V_ref) ** 2, axis=1)))) * scale
        if same_correspondence else None
    )
    return {
        "rms": rms_abs * scale,
        "mean": mean_abs * scale,
        "max": max_abs * scale,
        "rms_abs": rms_abs,
        "mean_abs": mean_abs,
        "max_abs": max_abs,
        "ref_to_test": forward,
        "test_to_ref": backward,
        "diag": diag,
        "samples": samplenum,
        "max_samples": max_samplenum,
        "vertex_rms": vertex_rms,
        "search_radius": radius * scale,
        "far_fraction": far / (2 * samplenum),
        "far_apart": far > 0,
    }
