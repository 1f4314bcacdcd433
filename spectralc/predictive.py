"""Predictive geometry stage: parallelogram prediction on a uniform grid (section ``PRED``).

The mode that does not lose where spectral coding does not pay (small,
low-poly and CAD-like meshes): every vertex position is rounded to a uniform
grid (:class:`~spectralc.quantization.Quantizer` owns the step; the grid is
centred on PARM's origin), and each vertex's grid levels are predicted from
vertices that come before it in the decoded vertex order, which is the
connectivity coder's Edgebreaker traversal order, so the decoder repeats
every prediction from the decoded connectivity alone (Touma & Gotsman 1998,
as Draco does). Modes 2 and 3 code the vertices in another order the decoder
derives from the faces, :func:`degree_order` (vertices with more
parallelograms among the coded ones first, as Draco's compression level 10
does): there most vertices have two parallelograms instead of one:

* **parallelogram**: for each triangle ``(a, b, v)`` whose last-coded vertex
  is ``v`` and whose edge ``(a, b)`` has a triangle ``(a, b, c)`` on its
  other side with ``c`` coded before ``v``, the prediction ``a + b − c``; a
  vertex with several such triangles gets the rounded mean of all of them,
  or (a coded choice) one of them alone;
* else the rounded mean of its neighbours before it;
* else (the first vertex of a component) the vertex just before it.

The residuals, level minus prediction, are coded by :mod:`spectralc.entropy`
with one context per axis and prediction kind (:data:`KINDS`): averaged
parallelograms miss by less than a single one, which misses by less than a
neighbour mean. Modes 2 and 3 also split the contexts by how much a vertex's
parallelograms disagree (:data:`SPREAD_BUCKETS`), which the decoder knows
before it decodes the vertex, and code a choice only where they disagree;
their values are stored grouped by context (:func:`_pack_classed`). All
arithmetic is on integers, so the prediction is exact on every machine.

Against the Edgebreaker order (modes 0, 1), PRED at 11 bits went from 10.75 to
8.92 bpv on fandisk, 15.20 to 14.18 on spot, 9.36 to 8.19 on the bunny and
8.31 to 7.54 on horse (``bench/bench_predictive.py``, ``bench/RESULTS.md``).

The codec (:func:`spectralc.codec.encode`) writes this mode when it gives
the smaller file under the same measured error bound as rate control
(:func:`rate_control.encode_predictive_for_error`). A file in this mode has a ``PRED`` section and
empty spectral sections (``docs/container.md``).

Examples
--------
>>> import trimesh
>>> from spectralc import analysis, decoder
>>> s = trimesh.creation.icosphere(2)
>>> mesh = analysis.decoder_order(s.vertices, s.faces)
>>> blob = encode(mesh, step=1e-3)
>>> V, F = decoder.decode(blob)
>>> bool(np.abs(V - mesh.vertices).max() <= 0.5e-3 * mesh.diagonal * (1 + 1e-9))
True
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

import numpy as np

from . import bitstream, entropy, laplacian, varint
from .errors import ContainerError, ParameterError
from .quantization import Quantizer

#: Prediction kinds, one entropy context each (per axis).
KINDS = ("previous vertex", "neighbour mean", "parallelogram", "averaged parallelograms", "chosen parallelogram")
N_CONTEXTS = 3 * len(KINDS)
#: First byte of the PRED payload.
PAYLOAD_VERSION = 1
#: Second byte: the vertex order and how vertices with several parallelograms are predicted.
#: 0, 1: index order, averaged or chosen, residuals by kind; 2, 3: the
#: prediction-degree order (:func:`degree_order`), averaged or chosen, residuals
#: and choices by vertex class (:data:`N_CLASSES`). Old files keep decoding.
AVERAGED, CHOSEN, DEGREE_AVERAGED, DEGREE_CHOSEN = 0, 1, 2, 3
#: Modes that code in :func:`degree_order`, and those of them with choices.
DEGREE_MODES, CHOICE_MODES = (DEGREE_AVERAGED, DEGREE_CHOSEN), (CHOSEN, DEGREE_CHOSEN)
#: The traversal ranks vertices by parallelograms available up to this many
#: (more than 3 gained nothing measurable: bench/RESULTS.md).
DEGREE_CAP = 3
#: Spread buckets: ``min(bit_length(s), SPREAD_BUCKETS − 1)`` of the largest
#: disagreement ``s`` (over the axes, in grid cells) between a vertex's
#: parallelograms; where they disagree, a choice pays and the residual is large.
SPREAD_BUCKETS = 12
#: Vertex classes of modes 2 and 3: 0 previous vertex, 1 neighbour mean, 2 one
#: parallelogram, ``3 + b`` averaged with spread bucket ``b``, ``3 + SPREAD_BUCKETS + b`` chosen.
N_CLASSES = 3 + 2 * SPREAD_BUCKETS
#: Meshes with fewer vertices than this are also tried in modes 0 and 1
#: (:func:`coding_plans`): on the regular synthetic low-poly meshes of
#: ``bench/bench_predictive.py`` (98-578 vertices) the Edgebreaker order gave
#: exact single parallelograms and modes 2, 3 were up to 1.8x larger; from
#: 2,903 vertices up (the shared meshes) modes 2, 3 were smaller at every grid
#: measured, and the second plan and packing would add ~70 % to the predictive
#: stage of a large mesh.
INDEX_MODES_BELOW = 20_000
#: Byte length of the class counts (u16 LE) in modes 2 and 3.
COUNTS_LENGTH = struct.Struct("<H")
#: Mode 3: bit ``b`` set (u16 LE) codes bucket ``b``'s choices signed (:func:`signed_choices`).
SIGNED_MASK = struct.Struct("<H")
#: Contexts of the choices: vertices with 2, 3, and 4 or more parallelograms.
CHOICE_CONTEXTS = 3
#: Byte length of the coded choices (u32 LE), with :data:`CHOSEN`.
CHOICE_LENGTH = struct.Struct("<I")
#: Counts and byte lengths in PNTS (u32 LE).
COUNT = struct.Struct("<I")
#: Rounding to nearest: a grid cell's error is symmetric, unlike the
#: coefficients' dead zone (:data:`quantization.ROUNDING_OFFSET`).
GRID_ROUNDING = 0.5
#: Levels beyond this (2³⁰ cells a side) come only from a corrupted payload.
MAX_LEVEL = 1 << 40
#: The spectral sections a predictive file holds empty (they are required in version 2 and 3).
EMPTY_SECTIONS = ("KEEP", "SEED", "BAND", "GEOM", "OUTL")
#: First guess of the relative surface RMS error of a grid of step ``s``,
#: as a fraction of ``s``: a uniform rounding error along the normal has
#: RMS ``s / √12``; rate control measures the real figure.
RMS_PER_STEP = 1.0 / np.sqrt(12.0)


@dataclass(frozen=True)
class Plan:
    """What predicts each vertex, derived from the faces alone (:func:`prediction_plan`).

    Attributes
    ----------
    term_ptr : (n + 1,) int64 array
        Vertex ``v``'s parallelograms are rows ``term_ptr[v]:term_ptr[v + 1]`` of ``term_abc``.
    term_abc : (t, 3) int64 array
        ``(a, b, c)``: predicts ``a + b − c``; all before ``v``.
    nb_ptr, nb_idx : int64 arrays
        Vertex ``v``'s neighbours before it: ``nb_idx[nb_ptr[v]:nb_ptr[v + 1]]``.
    kinds : (n,) int64 array
        Index into :data:`KINDS`.
    order : (n,) int64 array or None
        The coding order (``order[i]``: the decoded vertex coded ``i``-th;
        :func:`degree_order`), None for index order. The other fields number
        vertices by their rank in it.
    """

    term_ptr: np.ndarray
    term_abc: np.ndarray
    nb_ptr: np.ndarray
    nb_idx: np.ndarray
    kinds: np.ndarray
    order: np.ndarray | None = None

    def contexts(self, choice):
        """Entropy context of each residual, ``(n, 3)`` ravelled: ``3 · kind + axis`` (``choice``: :func:`choose`)."""
        kinds = np.where(choice > 0, KINDS.index("chosen parallelogram"), self.kinds)
        return (3 * kinds[:, None] + np.arange(3)).ravel()

    def choosers(self):
        """The vertices with several parallelograms (the ones a choice is coded for), and their counts."""
        counts = np.diff(self.term_ptr)
        chooser = np.flatnonzero(counts > 1)
        return chooser, counts[chooser]


def _pointers(owner, n):
    """CSR pointers of rows sorted by ``owner``."""
    return np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=n))]).astype(np.int64)


def canonical_faces(faces):
    """What the decoder knows of ``faces``: the distinct triangles with three distinct corners.

    Each triangle's corners sorted, the rows sorted.
    """
    F = np.sort(np.asarray(faces, dtype=np.int64).reshape(-1, 3), axis=1)
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2])]
    F = F[np.lexsort((F[:, 2], F[:, 1], F[:, 0]))]
    distinct = np.ones(len(F), dtype=bool)
    distinct[1:] = np.any(F[1:] != F[:-1], axis=1)
    return F[distinct]


def degree_order(faces, n_vertices):
    """The prediction-degree coding order of the vertices, from the faces alone.

    Vertices with more parallelograms among those already coded go first
    (Draco's ``MESH_TRAVERSAL_PREDICTION_DEGREE``, on vertices rather than
    corners): a vertex coded with two parallelograms misses by less than one
    coded with one, and the Edgebreaker order gives most vertices one. The
    rule is :func:`_predictive_kernels.degree_order` on
    :func:`canonical_faces` with :data:`DEGREE_CAP`; ``docs/container.md``
    states it.

    Returns
    -------
    (n,) int64 array
        ``order[i]`` is the vertex coded ``i``-th.

    Examples
    --------
    >>> degree_order(np.array([[0, 1, 2], [2, 1, 3], [3, 1, 4]]), 5).tolist()
    [0, 2, 1, 3, 4]
    """
    from . import _predictive_kernels as kernels

    n = int(n_vertices)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    return kernels.degree_order(np.ascontiguousarray(canonical_faces(faces)), n, DEGREE_CAP)


def prediction_plan(faces, n_vertices, traversal="degree"):
    """The parallelograms and earlier neighbours that predict every vertex.

    Depends only on the set of triangles (not their order or starting
    corners), so the encoder's plan from its faces and the decoder's from the
    decoded connectivity are the same.

    Parameters
    ----------
    faces : (m, 3) int array
    n_vertices : int
    traversal : {"degree", "index"}
        The coding order: :func:`degree_order` (modes 2, 3) or the decoded
        vertex order (modes 0, 1).

    Returns
    -------
    Plan

    Examples
    --------
    >>> p = prediction_plan(np.array([[0, 1, 2], [2, 1, 3]]), 4, traversal="index")
    >>> p.term_abc.tolist(), p.kinds.tolist()
    ([[1, 2, 0]], [0, 1, 1, 2])
    """
    n = int(n_vertices)
    coding_order = None
    if traversal == "degree":
        coding_order = degree_order(faces, n)
        rank = np.empty(n, dtype=np.int64)
        rank[coding_order] = np.arange(n)
        faces = rank[np.asarray(faces, dtype=np.int64)] if len(faces) else faces
    elif traversal != "index":
        raise ParameterError(f"unknown traversal {traversal!r}")
    F = np.sort(np.asarray(faces, dtype=np.int64).reshape(-1, 3), axis=1)
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2])]
    lo, mid, hi = F.T
    # Every face side with the face's third vertex, sorted by an edge key.
    side_a = np.concatenate([lo, lo, mid])
    side_b = np.concatenate([mid, hi, hi])
    third = np.concatenate([hi, mid, lo])
    key = side_a * n + side_b
    order = np.argsort(key, kind="stable")
    key, third = key[order], third[order]
    # Each face predicts its last vertex across its (lo, mid) side.
    target_key = lo * n + mid
    start = np.searchsorted(key, target_key, "left")
    count = np.searchsorted(key, target_key, "right") - start
    owner = np.repeat(np.arange(len(F)), count)
    rows = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count) + np.repeat(start, count)
    c = third[rows]
    good = c < hi[owner]  # drops the face itself (its third vertex is hi)
    owner, c = owner[good], c[good]
    target = hi[owner]
    term_abc = np.stack([lo[owner], mid[owner], c], axis=1)
    # A canonical order within each vertex: the choices index into it.
    order = np.lexsort((term_abc[:, 2], term_abc[:, 1], term_abc[:, 0], target))
    target, term_abc = target[order], term_abc[order]
    term_ptr = _pointers(target, n)

    E = laplacian.edges(F) if len(F) else np.zeros((0, 2), dtype=np.int64)
    E = E[np.argsort(E[:, 1], kind="stable")]
    nb_ptr = _pointers(E[:, 1], n)
    n_terms, n_nb = np.diff(term_ptr), np.diff(nb_ptr)
    kinds = np.where(n_terms > 1, 3, np.where(n_terms == 1, 2, np.where(n_nb > 0, 1, 0)))
    return Plan(term_ptr, term_abc, nb_ptr, E[:, 0].copy(), kinds.astype(np.int64), coding_order)


def coding_plans(faces, n_vertices):
    """The plans the encoder tries (:func:`pack`).

    The degree order, and the index order too below :data:`INDEX_MODES_BELOW`
    vertices. Those small meshes' plans are remembered per process by the
    faces' bytes (the last mesh only): auto mode's two predictive searches
    ask for the same plans (0.016 s each on 1,002 vertices).
    """
    small = n_vertices < INDEX_MODES_BELOW
    if small:
        F = np.ascontiguousarray(faces, dtype=np.int64)
        key = (int(n_vertices), F.shape, hashlib.blake2b(F.tobytes(), digest_size=16).digest())
        if _LAST_PLANS.get("key") == key:
            return list(_LAST_PLANS["plans"])
    plans = [prediction_plan(faces, n_vertices, "degree")]
    if small:
        plans.append(prediction_plan(faces, n_vertices, "index"))
        _LAST_PLANS.update(key=key, plans=tuple(plans))
    return plans


#: :func:`coding_plans`' last small mesh: ``key`` (vertex count, faces' shape and digest) and its ``plans``.
_LAST_PLANS = {}


def grid_levels(vertices, quantizer, origin):
    """Grid levels (int64) of ``vertices``: ``round((V − origin) / absolute step)``."""
    return quantizer.quantize(np.asarray(vertices, dtype=np.float64) - origin, GRID_ROUNDING)


def choose(levels, plan):
    """Per vertex, the prediction that misses ``levels`` least (L1): 0 the average, ``i`` its ``i``-th parallelogram.

    Vertices with fewer than two parallelograms get 0. Where a crease
    separates them, one parallelogram lies in the vertex's own plane and the
    average does not: on fandisk choosing saved more than the choices cost,
    on smooth meshes it did not, so :func:`pack` keeps whichever is smaller.
    """
    from . import _predictive_kernels as kernels

    n = len(levels)
    q = np.ascontiguousarray(levels, dtype=np.int64)
    averaged = np.zeros(n, dtype=np.int64)
    miss = np.abs(kernels.residuals(q, plan.term_ptr, plan.term_abc, plan.nb_ptr, plan.nb_idx, averaged)).sum(1)
    counts = np.diff(plan.term_ptr)
    owner = np.repeat(np.arange(n), counts)
    a, b, c = plan.term_abc.T
    term_miss = np.abs(q[owner] - (q[a] + q[b] - q[c])).sum(1)
    best = np.lexsort((term_miss, owner))[plan.term_ptr[:-1][counts > 0]]  # each vertex's best term
    v = owner[best]
    better = (counts[v] > 1) & (term_miss[best] < miss[v])
    choice = np.zeros(n, dtype=np.int64)
    choice[v[better]] = best[better] - plan.term_ptr[v[better]] + 1
    return choice


def pack(levels, plan):
    """PRED payload of grid ``levels`` (decoder vertex order), the smallest of the modes ``plan`` allows.

    ``plan`` may be a sequence of plans (:func:`coding_plans`): the smallest payload of any.

    With a plan in index order (``plan.order`` None) the modes are
    :data:`AVERAGED` and :data:`CHOSEN`, with a :func:`degree_order` plan
    :data:`DEGREE_AVERAGED` and :data:`DEGREE_CHOSEN`.

    Layout of modes 0, 1: version byte, mode byte; with :data:`CHOSEN`, the
    counted choices (:data:`CHOICE_LENGTH`, then :func:`entropy.encode_integers`
    of the choices of :meth:`Plan.choosers`); then the entropy-coded
    residuals. Modes 2, 3: :func:`_pack_classed`.

    Examples
    --------
    >>> F = np.array([[0, 1, 2], [2, 1, 3]])
    >>> q = np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [4, 4, 1]])
    >>> for traversal in ("index", "degree"):
    ...     plan = prediction_plan(F, 4, traversal)
    ...     print(unpack(pack(q, plan), plan).tolist() == q.tolist())
    True
    True
    """
    from . import _predictive_kernels as kernels

    if not isinstance(plan, Plan):
        return min((pack(levels, p) for p in plan), key=len)
    levels = np.ascontiguousarray(levels, dtype=np.int64)
    if plan.order is not None:
        q = np.ascontiguousarray(levels[plan.order])
        choice = choose(q, plan) if len(plan.choosers()[0]) else None
        payloads = [_pack_classed(q, plan, DEGREE_AVERAGED, None)]
        if choice is not None:
            payloads.append(_pack_classed(q, plan, DEGREE_CHOSEN, choice))
        return min(payloads, key=len)
    q = levels
    chooser, counts = plan.choosers()
    options = [(AVERAGED, np.zeros(len(q), dtype=np.int64), b"")]
    if chooser.size:
        choice = choose(q, plan)
        coded = entropy.encode_integers(choice[chooser], _choice_contexts(counts), CHOICE_CONTEXTS)
        options.append((CHOSEN, choice, CHOICE_LENGTH.pack(len(coded)) + coded))
    payloads = []
    for mode, choice, head in options:
        r = kernels.residuals(q, plan.term_ptr, plan.term_abc, plan.nb_ptr, plan.nb_idx, choice)
        body = entropy.encode_integers(r.ravel(), plan.contexts(choice), N_CONTEXTS)
        payloads.append(bytes([PAYLOAD_VERSION, mode]) + head + body)
    return min(payloads, key=len)


def _pack_classed(q, plan, mode, choice):
    """Payload of mode 2 or 3 for levels ``q`` in coding order.

    Every vertex has a class (:data:`N_CLASSES`) the decoder derives from
    the vertices before it, its choice and the spread of its parallelograms
    (:func:`_predictive_kernels.classed_residuals`); residual ``(v, axis)``
    has context ``3 · class + axis``. The values are stored grouped by
    context, in coding order within one, so the decoder can take each
    vertex's next value of its context while it reconstructs.

    Layout: version byte, mode byte, :data:`COUNTS_LENGTH` and the LEB128
    varints of the :data:`N_CLASSES` class counts; with
    :data:`DEGREE_CHOSEN`, :data:`SIGNED_MASK`, :data:`CHOICE_LENGTH` and
    the entropy payload of the coded choices grouped by spread bucket
    (context = bucket, of :data:`SPREAD_BUCKETS`), signed in the buckets of
    the mask (where that codes smaller: choices 0, 1, 2 have no symmetric
    shape around their median, 0, −1, 1 often do); then the entropy payload
    of the residuals grouped by context (of ``3 · N_CLASSES``).
    """
    from . import _predictive_kernels as kernels

    with_choices = mode == DEGREE_CHOSEN
    choice = np.zeros(len(q), dtype=np.int64) if choice is None else choice
    r, classes, coded = kernels.classed_residuals(q, plan.term_ptr, plan.term_abc, plan.nb_ptr, plan.nb_idx,
                                                  choice, with_choices, SPREAD_BUCKETS)
    ctx = (3 * classes[:, None] + np.arange(3)).ravel()
    by_ctx = np.argsort(ctx, kind="stable")
    counts = varint.pack(np.bincount(classes, minlength=N_CLASSES))
    parts = [bytes([PAYLOAD_VERSION, mode]), COUNTS_LENGTH.pack(len(counts)), counts]
    if with_choices:
        at = np.flatnonzero(coded >= 0)
        by_bucket = at[np.argsort(coded[at], kind="stable")]
        buckets, plain = coded[by_bucket], choice[by_bucket]
        signed = signed_choices(plain)
        use_signed = (entropy.estimate_bits(signed, buckets, SPREAD_BUCKETS)
                      < entropy.estimate_bits(plain, buckets, SPREAD_BUCKETS))
        values = np.where(use_signed[buckets], signed, plain)
        body = entropy.encode_integers(values, buckets, SPREAD_BUCKETS)
        mask = int(np.sum(use_signed << np.arange(SPREAD_BUCKETS)))
        parts += [SIGNED_MASK.pack(mask), CHOICE_LENGTH.pack(len(body)), body]
    parts.append(entropy.encode_integers(r.ravel()[by_ctx], ctx[by_ctx], 3 * N_CLASSES))
    return b"".join(parts)


def signed_choices(choice):
    """Choices as signed values: 0, 1, 2, 3, 4 → 0, −1, 1, −2, 2 (the inverse of :func:`unsigned_choices`)."""
    c = np.asarray(choice, dtype=np.int64)
    return np.where(c % 2 == 1, -(c + 1) // 2, c // 2)


def unsigned_choices(values):
    """Inverse of :func:`signed_choices`."""
    s = np.asarray(values, dtype=np.int64)
    return np.where(s < 0, -2 * s - 1, 2 * s)


def _choice_contexts(counts):
    return np.minimum(counts, CHOICE_CONTEXTS + 1) - 2


def _corrupted(what):
    return ContainerError(f"predictive geometry section PRED is corrupted ({what})")


def _take_counted(body, what):
    """Split ``body`` after a :data:`CHOICE_LENGTH`-counted part: (part, rest)."""
    head = CHOICE_LENGTH.size
    if len(body) < head or CHOICE_LENGTH.unpack_from(body)[0] > len(body) - head:
        raise ContainerError(f"predictive geometry section PRED is truncated ({what})")
    length = CHOICE_LENGTH.unpack_from(body)[0]
    return body[head : head + length], body[head + length :]


def payload_mode(payload):
    """The mode byte of a PRED payload; :class:`ContainerError` if it is not one."""
    if len(payload) < 2 or payload[0] != PAYLOAD_VERSION or payload[1] > DEGREE_CHOSEN:
        raise ContainerError("predictive geometry section PRED is corrupted (unknown version or mode)")
    return payload[1]


def unpack(payload, plan):
    """Grid levels of a PRED payload in decoder vertex order, ``(n, 3)`` int64.

    ``plan`` must be in the payload's traversal (:func:`payload_mode`,
    :data:`DEGREE_MODES`); :class:`ContainerError` if the payload is not one.
    """
    from . import _predictive_kernels as kernels

    mode = payload_mode(payload)
    if (mode in DEGREE_MODES) != (plan.order is not None):
        raise ValueError("the plan's traversal is not the payload's")
    if mode in DEGREE_MODES:
        q_coded = _unpack_classed(payload, plan, mode)
        q = np.empty_like(q_coded)
        q[plan.order] = q_coded
        return q
    n = len(plan.kinds)
    choice, body = np.zeros(n, dtype=np.int64), payload[2:]
    if mode == CHOSEN:
        chooser, counts = plan.choosers()
        coded, body = _take_counted(body, "choices")
        choice[chooser] = entropy.decode_integers(coded, _choice_contexts(counts), CHOICE_CONTEXTS)
        if np.any(choice[chooser] < 0) or np.any(choice[chooser] > counts):
            raise _corrupted("choices")
    r = entropy.decode_integers(body, plan.contexts(choice), N_CONTEXTS).reshape(-1, 3)
    if r.size and np.abs(r).max() > MAX_LEVEL:
        raise _corrupted("residuals out of range")
    q = kernels.reconstruct(np.ascontiguousarray(r), plan.term_ptr, plan.term_abc, plan.nb_ptr, plan.nb_idx, choice)
    if q.size and np.abs(q).max() > MAX_LEVEL:
        raise _corrupted("levels out of range")
    return q


def _unpack_classed(payload, plan, mode):
    """Levels in coding order of a mode 2 or 3 payload (:func:`_pack_classed`)."""
    from . import _predictive_kernels as kernels

    n = len(plan.kinds)
    if len(payload) < 2 + COUNTS_LENGTH.size:
        raise ContainerError("predictive geometry section PRED is truncated (class counts)")
    (length,) = COUNTS_LENGTH.unpack_from(payload, 2)
    at = 2 + COUNTS_LENGTH.size
    if length > len(payload) - at:
        raise ContainerError("predictive geometry section PRED is truncated (class counts)")
    counts = varint.unpack(payload[at : at + length], N_CLASSES, "PRED class counts").astype(np.int64)
    if np.any(counts > n) or counts.sum() != n:  # each bounded first: the sum cannot wrap around
        raise _corrupted("class counts")
    body = payload[at + length :]
    choices, choice_ptr = np.zeros(0, dtype=np.int64), np.zeros(SPREAD_BUCKETS + 1, dtype=np.int64)
    if mode == DEGREE_CHOSEN:
        if len(body) < SIGNED_MASK.size:
            raise ContainerError("predictive geometry section PRED is truncated (choices)")
        (mask,) = SIGNED_MASK.unpack_from(body)
        coded, body = _take_counted(body[SIGNED_MASK.size :], "choices")
        per_bucket = counts[3 : 3 + SPREAD_BUCKETS] + counts[3 + SPREAD_BUCKETS :]
        per_bucket[0] = 0  # agreeing parallelograms code no choice
        buckets = np.repeat(np.arange(SPREAD_BUCKETS), per_bucket)
        choice_ptr = _pointers(buckets, SPREAD_BUCKETS)
        values = entropy.decode_integers(coded, buckets, SPREAD_BUCKETS)
        signed = ((mask >> buckets) & 1).astype(bool)
        choices = np.where(signed, unsigned_choices(values), values)
    res_ctx = np.repeat(np.arange(3 * N_CLASSES), np.repeat(counts, 3))
    res = entropy.decode_integers(body, res_ctx, 3 * N_CLASSES)
    if res.size and np.abs(res).max() > MAX_LEVEL:
        raise _corrupted("residuals out of range")
    q, ok = kernels.classed_reconstruct(res, _pointers(res_ctx, 3 * N_CLASSES), choices, choice_ptr,
                                        mode == DEGREE_CHOSEN, plan.term_ptr, plan.term_abc, plan.nb_ptr,
                                        plan.nb_idx, n, SPREAD_BUCKETS)
    if not ok:
        raise _corrupted("classes do not match the counts, or levels out of range")
    return q


def _empirical_bits(values, contexts):
    """Σ −log2 of each value's frequency within its context: no static per-context code is shorter."""
    values, contexts = np.asarray(values, dtype=np.int64), np.asarray(contexts, dtype=np.int64)
    if not values.size:
        return 0.0
    pairs = np.stack([contexts, values], axis=1)
    _, pair_of, pair_count = np.unique(pairs, axis=0, return_inverse=True, return_counts=True)
    _, context_of, context_count = np.unique(contexts, return_inverse=True, return_counts=True)
    return float(-np.log2(pair_count[pair_of.ravel()] / context_count[context_of.ravel()]).sum())


def payload_bits_lower_bound(levels, plan):
    """A lower bound of the bits of :func:`pack`'s payload, without entropy-coding it.

    The smallest, over the modes ``plan`` allows (a plan or a sequence),
    of the empirical entropy of the choices and the residuals in their
    contexts: :mod:`spectralc.entropy` codes each context with one static
    model, which cannot code the values in fewer bits. Costs the predictions
    of :func:`pack` but none of its model fits (most of its time on large meshes).
    """
    from . import _predictive_kernels as kernels

    if not isinstance(plan, Plan):
        return min(payload_bits_lower_bound(levels, p) for p in plan)
    levels = np.ascontiguousarray(levels, dtype=np.int64)
    chooser, counts = plan.choosers()
    bounds = []
    if plan.order is not None:
        q = np.ascontiguousarray(levels[plan.order])
        options = [(False, np.zeros(len(q), dtype=np.int64))] + ([(True, choose(q, plan))] if len(chooser) else [])
        for with_choices, choice in options:
            r, classes, coded = kernels.classed_residuals(q, plan.term_ptr, plan.term_abc, plan.nb_ptr, plan.nb_idx,
                                                          choice, with_choices, SPREAD_BUCKETS)
            at = coded >= 0
            bounds.append(_empirical_bits(r.ravel(), (3 * classes[:, None] + np.arange(3)).ravel())
                          + _empirical_bits(choice[at], coded[at]))
        return min(bounds)
    options = [(False, np.zeros(len(levels), dtype=np.int64))]
    options += [(True, choose(levels, plan))] if chooser.size else []
    for with_choices, choice in options:
        r = kernels.residuals(levels, plan.term_ptr, plan.term_abc, plan.nb_ptr, plan.nb_idx, choice)
        bits = _empirical_bits(r.ravel(), plan.contexts(choice))
        bounds.append(bits + (_empirical_bits(choice[chooser], _choice_contexts(counts)) if with_choices else 0.0))
    return min(bounds)


def size_lower_bound(mesh, step, plan=None):
    """Bytes that :func:`encode` of ``mesh`` on the grid of relative ``step`` cannot go under.

    The container without PRED's payload plus :func:`payload_bits_lower_bound`.
    """
    quantizer = grid_quantizer(mesh, step)
    plan = coding_plans(mesh.faces, mesh.n_vertices) if plan is None else plan
    params = bitstream.Params(mesh.n_vertices, len(mesh.faces), 0, mesh.patch_size, mesh.laplacian, quantizer,
                              mesh.origin, 1.0, "")
    sections = {"PARM": bitstream.pack_params(params), "CONN": mesh.connectivity,
                **{tag: b"" for tag in EMPTY_SECTIONS}, "PRED": b""}
    bits = payload_bits_lower_bound(grid_levels(mesh.vertices, quantizer, mesh.origin), plan)
    return len(bitstream.assemble(sections)) + int(np.floor(bits / 8))


def grid_quantizer(mesh, step=None, bits=None):
    """The :class:`Quantizer` of the grid of relative ``step``, or of Draco's ``bits``, on ``mesh``."""
    if (step is None) == (bits is None):
        raise ParameterError("give one of step and bits")
    return Quantizer.from_bits(bits, mesh.vertices) if bits is not None else Quantizer(step, mesh.diagonal)


def encode(mesh, step=None, bits=None, plan=None):
    """Container bytes of ``mesh`` in the predictive mode, on a grid of relative ``step`` (or ``bits``).

    Parameters
    ----------
    mesh : analysis.Analysis or analysis.Ordered
        The mesh in the decoder's vertex order, with its connectivity
        payload, origin and diagonal.
    step : float, optional
        Grid step relative to the bbox diagonal.
    bits : int, optional
        Instead of ``step``: a ``bits``-bit grid over the longest bbox side
        (Draco's ``-qp``, :meth:`Quantizer.from_bits`).
    plan : Plan or sequence of Plan, optional
        What to try (:func:`pack`); :func:`coding_plans` of the mesh when not given.

    Returns
    -------
    bytes
    """
    quantizer = grid_quantizer(mesh, step, bits)
    plan = coding_plans(mesh.faces, mesh.n_vertices) if plan is None else plan
    params = bitstream.Params(mesh.n_vertices, len(mesh.faces), 0, mesh.patch_size, mesh.laplacian, quantizer,
                              mesh.origin, 1.0, "")
    sections = {"PARM": bitstream.pack_params(params), "CONN": mesh.connectivity,
                **{tag: b"" for tag in EMPTY_SECTIONS},
                "PRED": pack(grid_levels(mesh.vertices, quantizer, mesh.origin), plan)}
    return bitstream.assemble(sections)


def decode(sections, params, faces):
    """Positions of a predictive file from its sections, PARM and decoded faces.

    Raises
    ------
    ContainerError
        The spectral sections are not empty, or PRED is corrupted.
    """
    if params.n_patches != 0 or any(sections[tag] for tag in EMPTY_SECTIONS):
        raise ContainerError("predictive file holds spectral geometry too (corrupted?)")
    payload = sections["PRED"]
    traversal = "degree" if payload_mode(payload) in DEGREE_MODES else "index"
    q = unpack(payload, prediction_plan(faces, params.n_vertices, traversal))
    if len(q) != params.n_vertices:
        raise ContainerError("predictive geometry section PRED has the wrong vertex count")
    return params.quantizer.dequantize(q) + params.origin


def positions(mesh, step):
    """The positions a predictive file of relative grid ``step`` decodes to (no container)."""
    quantizer = Quantizer(step, mesh.diagonal)
    return quantizer.dequantize(grid_levels(mesh.vertices, quantizer, mesh.origin)) + mesh.origin


# --- unreferenced vertices: a point cloud on the same grid (section PNTS) ------

#: First byte of the PNTS payload.
POINTS_VERSION = 1
#: PNTS flag: the points' indices in the decoded vertex array follow (``preserve_order``).
POINTS_INDEXED = 1
#: Bits per axis of the Morton code that orders a point cloud (levels beyond it share cells).
MORTON_BITS = 21


def morton_order(levels):
    """Order of grid ``levels`` along a Morton (Z-order) curve: near points end up next to each other."""
    q = np.asarray(levels, dtype=np.int64)
    if not len(q):
        return np.zeros(0, dtype=np.int64)
    u = np.minimum(q - q.min(axis=0), (1 << MORTON_BITS) - 1).astype(np.uint64)
    code = np.zeros(len(q), dtype=np.uint64)
    for bit in range(MORTON_BITS):
        for axis in range(3):
            code |= ((u[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return np.lexsort((np.arange(len(q)), code))


def pack_points(points, quantizer, origin, indices=None):
    """PNTS payload: points on the file's grid, each predicted by the one before it.

    Without ``indices`` the points are stored in Morton order (their order
    is free, as the surface's is); with them (the decoded vertex indices of
    the points, ascending) in the given order, and the indices are stored.

    Layout: version byte, flags byte (:data:`POINTS_INDEXED`), the count
    (u32), with the flag the index gaps (:func:`entropy.encode_integers`, one
    context; counted by a u32 byte length), then the entropy-coded differences
    of consecutive points' levels (the first from 0; context = axis).

    Returns
    -------
    payload : bytes
    order : (k,) int64 array
        The order the decoder returns the points in (indices into ``points``).

    Examples
    --------
    >>> q = Quantizer(0.01, 1.0)
    >>> P = np.array([[0.5, 0.5, 0.5], [0.0, 0.0, 0.0], [0.51, 0.5, 0.5]])
    >>> payload, order = pack_points(P, q, np.zeros(3))
    >>> W, idx = unpack_points(payload, q, np.zeros(3), 0)
    >>> bool(np.abs(W - P[order]).max() <= 0.005 + 1e-12), idx is None
    (True, True)
    """
    levels = grid_levels(points, quantizer, origin)
    order = np.arange(len(levels)) if indices is not None else morton_order(levels)
    levels = levels[order]
    deltas = np.diff(levels, axis=0, prepend=np.zeros((1, 3), dtype=np.int64))
    parts = [bytes([POINTS_VERSION, POINTS_INDEXED if indices is not None else 0]), COUNT.pack(len(levels))]
    if indices is not None:
        gaps = np.diff(np.asarray(indices, dtype=np.int64), prepend=0)
        coded = entropy.encode_integers(gaps, np.zeros(len(gaps), dtype=np.int64), 1)
        parts += [COUNT.pack(len(coded)), coded]
    parts.append(entropy.encode_integers(deltas.ravel(), np.tile(np.arange(3), len(levels)), 3))
    return b"".join(parts), order


def unpack_points(payload, quantizer, origin, n_surface):
    """Inverse of :func:`pack_points`: positions, and their vertex indices (None unless stored).

    Raises
    ------
    ContainerError
        A payload :func:`pack_points` cannot have written (indices must be
        ascending and below ``n_surface`` plus the point count).
    """
    head = 2 + COUNT.size
    if len(payload) < head or payload[0] != POINTS_VERSION or payload[1] not in (0, POINTS_INDEXED):
        raise ContainerError("unreferenced-vertex section PNTS is corrupted (unknown version or flags)")
    (count,) = COUNT.unpack_from(payload, 2)
    if count > bitstream.MAX_VERTICES or count > 8 * len(payload):
        raise ContainerError("unreferenced-vertex section PNTS is corrupted (count)")
    body, indices = payload[head:], None
    if payload[1] == POINTS_INDEXED:
        if len(body) < COUNT.size or COUNT.unpack_from(body)[0] > len(body) - COUNT.size:
            raise ContainerError("unreferenced-vertex section PNTS is truncated")
        length = COUNT.unpack_from(body)[0]
        gaps = entropy.decode_integers(body[COUNT.size : COUNT.size + length], np.zeros(count, dtype=np.int64), 1)
        indices = np.cumsum(gaps)
        if count and (gaps[0] < 0 or np.any(gaps[1:] < 1) or indices[-1] >= n_surface + count):
            raise ContainerError("unreferenced-vertex section PNTS is corrupted (indices)")
        body = body[COUNT.size + length :]
    deltas = entropy.decode_integers(body, np.tile(np.arange(3), count), 3).reshape(-1, 3)
    if deltas.size and np.abs(deltas).max() > MAX_LEVEL:
        raise ContainerError("unreferenced-vertex section PNTS is corrupted (levels out of range)")
    return quantizer.dequantize(np.cumsum(deltas, axis=0)) + origin, indices


def merge_points(surface, faces, points, indices):
    """The decoded vertex array: ``surface`` then ``points``, or the points at their ``indices``.

    Returns
    -------
    vertices : (k + p, 3) float array
    faces : (m, 3) int64 array
        ``faces`` renumbered into ``vertices``.
    """
    if indices is None:
        return np.concatenate([surface, points]), faces
    n = len(surface) + len(points)
    is_point = np.zeros(n, dtype=bool)
    is_point[indices] = True
    V = np.empty((n, 3))
    V[is_point], V[~is_point] = points, surface
    return V, np.flatnonzero(~is_point)[faces] if len(faces) else faces
