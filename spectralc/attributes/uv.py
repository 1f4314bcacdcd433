"""Texture coordinates with their seams: sections ``UVSM`` (which corners share a UV) and ``UVCO`` (the values).

A vertex on a texture seam carries several UVs, one per chart that meets
there. Both sections walk the decoded triangles in order, corner by corner.

Seams (``UVSM``)
    Which corners share a UV: a seam payload of :mod:`spectralc.attributes.seams`
    (one symbol per corner after the first at a vertex, nearly always "the
    same as across the edge"). Faces where the input has a corner without a
    UV have no UVs at all; a mask marks them when there are any.
Values (``UVCO``)
    UVs are quantized on a grid of step ``2 · uv_error · range`` (range: the
    larger side of the UV bounding box), so every coordinate is within
    ``uv_error · range`` of the input. A new UV is predicted from the UVs
    its triangle already has. With two (the common case) there are two
    predictors (:data:`PREDICTORS`), and the encoder keeps whichever codes
    the mesh smaller (unless ``Settings.uv_predictor`` names one): the
    parallelogram rule in UV space, across the edge to an earlier triangle
    with the same UVs on it (else the edge's midpoint), and Draco's
    texture-coordinate prediction, which carries the new corner's decoded 3D
    position, projected on the opposite edge, into UV space along that edge,
    with the orientation of the last triangle whose UVs were complete. The
    first wins on charts that stretch the surface (spot, a torus's angle
    chart), the second on nearly isometric atlases (xatlas on cow):
    bench/RESULTS.md. With one known UV the prediction is that UV, with none
    the last UV decoded. Residuals on the grid are entropy-coded
    (:func:`spectralc.entropy.encode_integers`), one context per predictor
    kind and axis.

Payload layouts::

    UVSM: a seam payload (seams.pack)
    UVCO: n_uv (u32 LE), predictor (u8), u_min v_min step (f64 LE), residuals (entropy payload)
"""

from __future__ import annotations

import struct

import numpy as np

from .. import entropy
from . import seams
from ..errors import ContainerError, ParameterError

TAGS = ("UVSM", "UVCO")
#: Value predictors: "projection" (Draco's, from decoded positions), "parallelogram" (UV space only).
PREDICTORS = {"projection": 0, "parallelogram": 1}
_HEAD = struct.Struct("<IBddd")
# Predictor kinds per new UV (contexts): both other corners known, one, none.
_TWO, _ONE, _NONE = 0, 1, 2


#: Triangle edges whose UV-per-length stretch :func:`tangential_bound` takes (a high quantile, not
#: the maximum, which a sliver triangle decides).
STRETCH_QUANTILE = 0.95


def tangential_bound(source, uv_error):
    """How far a vertex may move along the surface before its texture moves by ``uv_error`` (mesh units).

    The hook for geometry stages that code tangential and normal offsets
    apart (issue 11 item 4): moving a point by ``t`` along a triangle moves
    its UV by about ``t`` times the triangle's stretch ``|Δuv| / |Δx|``; the
    bound is ``uv_error · range`` over the :data:`STRETCH_QUANTILE` of the
    stretch of the UV edges. None when ``source`` has no UVs.

    Examples
    --------
    >>> from spectralc.formats.base import Mesh
    >>> V = np.array([[0., 0, 0], [2, 0, 0], [0, 2, 0]])
    >>> mesh = Mesh(V, np.array([[0, 1, 2]]), uv=V[:, :2] / 2, uv_indices=np.array([[0, 1, 2]]))
    >>> tangential_bound(mesh, 1 / 4096) * 4096   # UV range 1, stretch 1/2: 2 units per UV unit
    2.0
    """
    if not _has_uv(source):
        return None
    has = np.all(source.uv_indices >= 0, axis=1)
    F, T = source.faces[has], source.uv_indices[has]
    uv, V = np.asarray(source.uv, dtype=np.float64), np.asarray(source.vertices, dtype=np.float64)
    du = np.linalg.norm(uv[T] - uv[np.roll(T, 1, axis=1)], axis=2).ravel()
    dx = np.linalg.norm(V[F] - V[np.roll(F, 1, axis=1)], axis=2).ravel()
    stretch = np.quantile(du[dx > 0] / dx[dx > 0], STRETCH_QUANTILE)
    extent = float(np.ptp(uv[np.unique(T)], axis=0).max())
    return float(uv_error * extent / stretch) if stretch > 0 else float("inf")


def carries(source, settings):
    """``["uv"]`` when ``source`` has texture coordinates on some triangle."""
    return ["uv"] if _has_uv(source) else []


def _has_uv(source):
    return source.uv is not None and source.uv_indices is not None and np.any(np.all(source.uv_indices >= 0, axis=1))


def encode(source, context):
    """``{"UVSM": ..., "UVCO": ...}`` for ``source``'s UVs (empty when it has none)."""
    if not _has_uv(source):
        return {}
    uv = np.asarray(source.uv, dtype=np.float64)
    ids = np.asarray(source.uv_indices, dtype=np.int64).ravel()[context.corners]
    has = np.all(ids >= 0, axis=1)
    used = np.unique(ids[has])
    if not np.all(np.isfinite(uv[used])):
        bad = int(used[np.argmax(~np.isfinite(uv[used]).all(axis=1))])
        raise ParameterError(f"texture coordinate {bad + 1} is NaN or infinite")
    seams_payload, first, corner_uv = seams.pack(context.faces, ids, has)
    bound = context.settings.uv_error  # codec.Settings checked it
    lo = uv[used].min(axis=0)
    extent = float(np.ptp(uv[used], axis=0).max())
    step = 2.0 * bound * extent if extent > 0 else 1.0
    grid = np.rint((uv[first] - lo) / step).astype(np.int64)
    chosen = context.settings.uv_predictor
    if chosen is not None and chosen not in PREDICTORS:
        raise ParameterError(f"unknown UV predictor {chosen!r} (use {', '.join(PREDICTORS)})")
    candidates = []
    for predictor in PREDICTORS if chosen is None else (chosen,):
        positions = context.positions if predictor == "projection" else None
        residuals, kinds = _residuals(context.faces, corner_uv, has, grid, lo, step, positions)
        candidates.append(_HEAD.pack(len(first), PREDICTORS[predictor], *lo, step)
                          + entropy.encode_integers(residuals.ravel(), _axis_contexts(kinds), 6))
    values = min(candidates, key=len)
    return {"UVSM": seams_payload, "UVCO": values}


def decode(sections, context):
    """``{"uv": (k, 2), "uv_indices": (m, 3)}`` of the decoded mesh (-1 on faces without UVs)."""
    if set(sections) != set(TAGS):
        raise ContainerError("UV sections come in pairs (UVSM and UVCO)")
    F = context.faces
    values = sections["UVCO"]
    corner_uv, has = seams.unpack(sections["UVSM"], F, "UV seam")
    if len(values) < _HEAD.size:
        raise ContainerError("UV value section is truncated")
    n_uv, code, u0, v0, step = _HEAD.unpack_from(values)
    if code not in PREDICTORS.values():
        raise ContainerError(f"unknown UV predictor {code}")
    if not (np.isfinite([u0, v0, step]).all() and step > 0):
        raise ContainerError("UV value section is corrupted")
    if corner_uv.size and corner_uv.max() + 1 != n_uv:
        raise ContainerError("UV seam and value sections disagree (corrupted?)")
    kinds = _kinds(F, corner_uv, has, n_uv)
    residuals = entropy.decode_integers(values[_HEAD.size :], _axis_contexts(kinds), 6).reshape(-1, 2)
    lo = np.array([u0, v0])
    predictor = {c: name for name, c in PREDICTORS.items()}[code]
    positions = context.positions if predictor == "projection" else None
    grid = _values(F, corner_uv, has, residuals, lo, step, positions, n_uv)
    return {"uv": lo + grid * step, "uv_indices": np.where(has[:, None], corner_uv, -1)}


# --- values ----------------------------------------------------------------------


def _axis_contexts(kinds):
    return (2 * np.asarray(kinds, dtype=np.int64)[:, None] + np.arange(2)).ravel()


def _walk(faces, corner_uv, has, n_uv):
    """In walking order, each new UV's corner and its face's corners whose UVs came before it.

    Yields ``(face row, corner, known corners)`` per new UV.
    """
    done = np.zeros(n_uv, dtype=bool)
    for r in np.flatnonzero(has).tolist():
        ids = corner_uv[r]
        fresh = [j for j in range(3) if not done[ids[j]]]
        for j in fresh:
            if done[ids[j]]:  # the same new UV twice in one face (a degenerate triangle)
                continue
            known = [i for i in range(3) if i != j and done[ids[i]]]
            yield r, j, known
            done[ids[j]] = True


def _kinds(faces, corner_uv, has, n_uv):
    kinds = np.empty(n_uv, dtype=np.int64)
    for k, (_, _, known) in enumerate(_walk(faces, corner_uv, has, n_uv)):
        kinds[k] = (_TWO, _ONE, _NONE)[2 - min(len(known), 2)]
    return kinds


class _Predictor:
    """The prediction of a new UV from what its triangle (and the mesh walked so far) has."""

    def __init__(self, faces, corner_uv, positions):
        self.faces, self.corner_uv, self.positions = faces, corner_uv, positions
        self.orientation = 1.0
        if positions is None:
            self.opposite = _edge_faces(faces)

    def __call__(self, r, j, known, uv, last):
        if not known:
            return last
        if len(known) == 1:
            return uv[self.corner_uv[r, known[0]]]
        a, b = (j + 1) % 3, (j + 2) % 3
        ua, ub = uv[self.corner_uv[r, a]], uv[self.corner_uv[r, b]]
        if self.positions is None:
            return self._parallelogram(r, j, a, b, ua, ub, uv)
        P = self.positions[self.faces[r]]
        e, w = P[b] - P[a], P[j] - P[a]
        ee = float(e @ e)
        d = ub - ua
        if ee == 0.0 or not d.any():
            return ua
        s = float(w @ e) / ee
        h = np.sqrt(max(float(w @ w) / ee - s * s, 0.0))
        return ua + s * d + self.orientation * h * np.array([-d[1], d[0]])

    def _parallelogram(self, r, j, a, b, ua, ub, uv):
        """``ua + ub − u_opposite`` across edge (a, b) from an earlier face with the same UVs there."""
        va, vb = self.faces[r, a], self.faces[r, b]
        for g, k in self.opposite.get((vb, va), ()):
            if g >= r:
                break
            ids = self.corner_uv[g]
            if ids[(k + 1) % 3] == self.corner_uv[r, b] and ids[(k + 2) % 3] == self.corner_uv[r, a] and ids[k] >= 0:
                return ua + ub - uv[ids[k]]
        return 0.5 * (ua + ub)

    def finished(self, r, uv):
        """Remember the orientation of triangle ``r`` once all its UVs are known."""
        u = uv[self.corner_uv[r]]
        area = (u[1, 0] - u[0, 0]) * (u[2, 1] - u[0, 1]) - (u[2, 0] - u[0, 0]) * (u[1, 1] - u[0, 1])
        if area:
            self.orientation = 1.0 if area > 0 else -1.0


def _edge_faces(faces):
    """``{(u, v): [(face, corner opposite the directed edge u→v)]}`` in face order."""
    table = {}
    for r, (x, y, z) in enumerate(faces.tolist()):
        for (u, v), k in (((x, y), 2), ((y, z), 0), ((z, x), 1)):
            table.setdefault((u, v), []).append((r, k))
    return table


def _residuals(faces, corner_uv, has, grid, lo, step, positions):
    """Encoder: grid residuals of every new UV against its prediction, and each one's predictor kind."""
    n_uv = len(grid)
    uv = np.zeros((n_uv, 2))
    predict = _Predictor(faces, corner_uv, positions)
    residuals = np.empty((n_uv, 2), dtype=np.int64)
    kinds = np.empty(n_uv, dtype=np.int64)
    last = np.zeros(2)
    k = 0
    previous = None
    for r, j, known in _walk(faces, corner_uv, has, n_uv):
        if previous is not None and previous != r:
            predict.finished(previous, uv)
        previous = r
        guess = np.rint((predict(r, j, known, uv, last) - lo) / step).astype(np.int64)
        i = corner_uv[r, j]
        residuals[k] = grid[i] - guess
        kinds[k] = (_TWO, _ONE, _NONE)[2 - min(len(known), 2)]
        uv[i] = last = lo + grid[i] * step
        k += 1
    return residuals, kinds


def _values(faces, corner_uv, has, residuals, lo, step, positions, n_uv):
    """Decoder: the grid UVs from the residuals (the mirror of :func:`_residuals`)."""
    uv = np.zeros((n_uv, 2))
    grid = np.zeros((n_uv, 2), dtype=np.int64)
    predict = _Predictor(faces, corner_uv, positions)
    last = np.zeros(2)
    previous = None
    for k, (r, j, known) in enumerate(_walk(faces, corner_uv, has, n_uv)):
        if previous is not None and previous != r:
            predict.finished(previous, uv)
        previous = r
        guess = np.rint((predict(r, j, known, uv, last) - lo) / step).astype(np.int64)
        i = corner_uv[r, j]
        grid[i] = guess + residuals[k]
        uv[i] = last = lo + grid[i] * step
    return grid
