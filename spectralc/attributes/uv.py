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
#: Value predictors: "projection" (Draco's, from decoded positions), "parallelogram" (UV space only),
#: "multiprojection" (the mean of the projections from every triangle of the UV whose other two UVs are
#: known, oriented per chart), "affine" (the affine map of the triangle across the edge, else as 2).
PREDICTORS = {"projection": 0, "parallelogram": 1, "multiprojection": 2, "affine": 3}
#: What the encoder tries when ``Settings.uv_predictor`` is None (it keeps the smallest); "projection"
#: is read but no longer tried: "multiprojection" coded smaller on every mesh of bench/bench_uv.py.
TRIED = ("parallelogram", "multiprojection", "affine")
#: An affine map from a triangle is not used when its Gram determinant is below this fraction of the
#: product of its squared edge lengths (a sliver: the map would amplify the positions' error).
AFFINE_MIN_SINE2 = 1e-6
_SURFACE = ("multiprojection", "affine")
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
    seams_payload, first, corner_uv = seams.pack(context.faces, ids, has, positions=context.positions)
    bound = context.settings.uv_error  # codec.Settings checked it
    lo = uv[used].min(axis=0)
    extent = float(np.ptp(uv[used], axis=0).max())
    step = 2.0 * bound * extent if extent > 0 else 1.0
    grid = np.rint((uv[first] - lo) / step).astype(np.int64)
    chosen = context.settings.uv_predictor
    if chosen is not None and chosen not in PREDICTORS:
        raise ParameterError(f"unknown UV predictor {chosen!r} (use {', '.join(PREDICTORS)})")
    candidates = []
    for predictor in TRIED if chosen is None else (chosen,):
        if predictor in _SURFACE:
            residuals, kinds = _surface_residuals(context.faces, corner_uv, has, grid, lo, step, context.positions,
                                                  predictor == "affine")
        else:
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
    corner_uv, has = seams.unpack(sections["UVSM"], F, "UV seam", positions=lambda: context.positions)
    if len(values) < _HEAD.size:
        raise ContainerError("UV value section is truncated")
    n_uv, code, u0, v0, step = _HEAD.unpack_from(values)
    if code not in PREDICTORS.values():
        raise ContainerError(f"unknown UV predictor {code}")
    if not (np.isfinite([u0, v0, step]).all() and step > 0):
        raise ContainerError("UV value section is corrupted")
    if corner_uv.size and corner_uv.max() + 1 != n_uv:
        raise ContainerError("UV seam and value sections disagree (corrupted?)")
    predictor = {c: name for name, c in PREDICTORS.items()}[code]
    lo = np.array([u0, v0])
    if predictor in _SURFACE:
        walk = _SurfaceWalk(F, corner_uv, has, n_uv, context.positions, predictor == "affine")
        kinds = walk.kinds()
        residuals = entropy.decode_integers(values[_HEAD.size :], _axis_contexts(kinds), 6).reshape(-1, 2)
        grid = walk.values(residuals, lo, step)
    else:
        kinds = _kinds(F, corner_uv, has, n_uv)
        residuals = entropy.decode_integers(values[_HEAD.size :], _axis_contexts(kinds), 6).reshape(-1, 2)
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
        return _projection(ua, ub, P[a], P[b], P[j], self.orientation)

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


# --- predictors 2 and 3: from every known triangle of the surface ------------------------


def _signed_area(u):
    return (u[1, 0] - u[0, 0]) * (u[2, 1] - u[0, 1]) - (u[2, 0] - u[0, 0]) * (u[1, 1] - u[0, 1])


def _projection(ua, ub, pa, pb, pj, orientation):
    """Draco's rule: ``pj`` projected on edge ``pa pb``, carried into UV space along ``ua ub``."""
    e, w = pb - pa, pj - pa
    ee = float(e @ e)
    d = ub - ua
    if ee == 0.0 or not d.any():
        return ua
    s = float(w @ e) / ee
    h = np.sqrt(max(float(w @ w) / ee - s * s, 0.0))
    return ua + s * d + orientation * h * np.array([-d[1], d[0]])


def _affine(P, U, pj):
    """``pj`` through the affine map of triangle ``P`` (3 x 3) onto ``U`` (3 x 2), anchored at corner 0.

    None for a sliver (:data:`AFFINE_MIN_SINE2`).
    """
    e1, e2, w = P[1] - P[0], P[2] - P[0], pj - P[0]
    m11, m12, m22 = float(e1 @ e1), float(e1 @ e2), float(e2 @ e2)
    det = m11 * m22 - m12 * m12
    if not det > AFFINE_MIN_SINE2 * m11 * m22:
        return None
    w1, w2 = float(w @ e1), float(w @ e2)
    c1, c2 = (m22 * w1 - m12 * w2) / det, (m11 * w2 - m12 * w1) / det
    return U[0] + c1 * (U[1] - U[0]) + c2 * (U[2] - U[0])


class _SurfaceWalk:
    """Predictors 2 and 3: the walk of :func:`_walk`, predicting each new UV from every triangle that can.

    The seams are decoded first, so every triangle holding a UV is known
    before its value is; a triangle whose other two UVs are already decoded
    predicts it. Kind 0: some triangle of the new UV has its other two UVs
    (this one, or another: the mean of their projections); kind 1: only one
    known UV in its triangle (the affine map of the first complete triangle
    holding that UV, else that UV); kind 2: none (the last UV decoded).
    """

    def __init__(self, faces, corner_uv, has, n_uv, positions, affine):
        self.faces, self.corner_uv, self.has, self.n_uv = faces, corner_uv, has, n_uv
        self.P = np.asarray(positions, dtype=np.float64)
        self.use_affine = affine
        self.rows = np.flatnonzero(has).tolist()
        self.faces_of = [[] for _ in range(n_uv)]  # per UV id: (face, corner) in walking order
        for r in self.rows:
            for j, i in enumerate(corner_uv[r].tolist()):
                self.faces_of[i].append((r, j))
        self.edges = _edge_faces(faces)

    def _complete(self, g, done):
        return bool(done[self.corner_uv[g]].all())

    def _others_known(self, i, r, done):
        """Triangles holding UV ``i``, other than ``r``, whose two other UVs are decoded."""
        cu = self.corner_uv
        return [(g, k) for g, k in self.faces_of[i]
                if g != r and done[cu[g, (k + 1) % 3]] and done[cu[g, (k + 2) % 3]]]

    def _kind(self, r, j, known, done):
        if len(known) == 2:
            return _TWO
        if len(known) == 1:
            return _TWO if self._others_known(self.corner_uv[r, j], r, done) else _ONE
        return _NONE

    def _walk(self):
        """``(r, j, known, kind)`` per new UV in walking order, with ``done`` updated by the caller."""
        done = np.zeros(self.n_uv, dtype=bool)
        self.done = done
        for r, j, known in _walk(self.faces, self.corner_uv, self.has, self.n_uv):
            yield r, j, known, self._kind(r, j, known, done)
            done[self.corner_uv[r, j]] = True

    def kinds(self):
        return np.array([kind for *_, kind in self._walk()], dtype=np.int64)

    def _orientation(self, ids, uv, fallback):
        """The sign of the UV area of the first complete triangle holding one of ``ids`` (its chart's)."""
        for i in ids:
            for g, _ in self.faces_of[i]:
                if self._complete(g, self.done):
                    area = _signed_area(uv[self.corner_uv[g]])
                    if area:
                        return 1.0 if area > 0 else -1.0
        return fallback

    def _predict(self, r, j, known, kind, uv, last, fallback):
        cu, F, P, done = self.corner_uv, self.faces, self.P, self.done
        i = cu[r, j]
        pj = P[F[r, j]]
        if kind == _NONE:
            return last
        if len(known) == 1:
            ua = uv[cu[r, known[0]]]
            if kind == _ONE:
                for g, k in self.faces_of[cu[r, known[0]]]:
                    if self._complete(g, done):
                        order = [k, (k + 1) % 3, (k + 2) % 3]
                        q = _affine(P[F[g, order]], uv[cu[g, order]], pj)
                        if q is not None:
                            return q
                return ua
            o = self._orientation([cu[r, known[0]]], uv, fallback)
            return np.mean([_projection(uv[cu[g, (k + 1) % 3]], uv[cu[g, (k + 2) % 3]], P[F[g, (k + 1) % 3]],
                                        P[F[g, (k + 2) % 3]], P[F[g, k]], o) for g, k in self._others_known(i, r, done)],
                           axis=0)
        a, b = (j + 1) % 3, (j + 2) % 3
        ua, ub = uv[cu[r, a]], uv[cu[r, b]]
        o = self._orientation([cu[r, a], cu[r, b]], uv, fallback)
        across = None
        for g, k in self.edges.get((F[r, b], F[r, a]), ()):
            if g != r and self.has[g] and cu[g, (k + 1) % 3] == cu[r, b] and cu[g, (k + 2) % 3] == cu[r, a] \
                    and done[cu[g, k]]:
                across = (g, k)
                break
        if across is not None:
            opposite = uv[cu[across]]
            d = ub - ua
            side = d[0] * (opposite[1] - ua[1]) - d[1] * (opposite[0] - ua[0])
            if side:
                o = -1.0 if side > 0 else 1.0  # the new UV lies across the edge from the opposite one
            if self.use_affine:
                g, k = across
                order = [(k + 1) % 3, (k + 2) % 3, k]
                q = _affine(P[F[g, order]], uv[cu[g, order]], pj)
                if q is not None:
                    return q
        predictions = [_projection(ua, ub, P[F[r, a]], P[F[r, b]], pj, o)]
        for g, k in self._others_known(i, r, done):
            predictions.append(_projection(uv[cu[g, (k + 1) % 3]], uv[cu[g, (k + 2) % 3]], P[F[g, (k + 1) % 3]],
                                           P[F[g, (k + 2) % 3]], P[F[g, k]], o))
        return np.mean(predictions, axis=0)

    def _run(self, lo, step, grid=None, residuals=None):
        """Encoder (``grid`` given): the residuals; decoder (``residuals`` given): the grid."""
        uv = np.zeros((self.n_uv, 2))
        out = np.empty((self.n_uv, 2), dtype=np.int64)
        last = np.zeros(2)
        orientation, previous = 1.0, None
        for k, (r, j, known, kind) in enumerate(self._walk()):
            if previous is not None and previous != r:
                area = _signed_area(uv[self.corner_uv[previous]])
                if area and self._complete(previous, self.done):
                    orientation = 1.0 if area > 0 else -1.0
            previous = r
            guess = np.rint((self._predict(r, j, known, kind, uv, last, orientation) - lo) / step).astype(np.int64)
            i = self.corner_uv[r, j]
            if grid is not None:
                out[k] = grid[i] - guess
                value = grid[i]
            else:
                out[i] = value = guess + residuals[k]
            uv[i] = last = lo + value * step
        return out

    def residuals(self, grid, lo, step):
        return self._run(lo, step, grid=grid)

    def values(self, residuals, lo, step):
        return self._run(lo, step, residuals=residuals)


def _surface_residuals(faces, corner_uv, has, grid, lo, step, positions, affine):
    """Encoder, predictors 2 and 3: residuals of every new UV and each one's kind."""
    walk = _SurfaceWalk(faces, corner_uv, has, len(grid), positions, affine)
    residuals = walk.residuals(grid, lo, step)
    return residuals, walk.kinds()
