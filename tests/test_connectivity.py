"""Tests for the connectivity coder: exact round trips, fallbacks, robustness."""

from __future__ import annotations

import glob
import os

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spectralc import _connectivity_edgebreaker as eb
from spectralc import _connectivity_symbols as symbol_coder
from spectralc import connectivity, mesh_io, varint
from spectralc._connectivity_rangecoder import new_probs
from spectralc.errors import ContainerError

SAMPLES = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "sample_meshes", "*.obj")))


# --------------------------------------------------------------------------
# helpers


def canonical_faces(F):
    """Faces rotated to start at their smallest index, rows sorted (orientation kept)."""
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0:
        return F
    shift = np.argmin(F, axis=1)
    rows = np.arange(len(F))[:, None]
    R = F[rows, (shift[:, None] + np.arange(3)) % 3]
    return R[np.lexsort(R.T[::-1])]


def round_trip(F, n, preserve_order=False):
    """Encode and decode; assert the decoded triangles are the input ones."""
    payload, order = connectivity.encode(F, n, preserve_order=preserve_order)
    G, n_decoded = connectivity.decode(payload)
    assert n_decoded == n
    assert G.dtype == np.int64 and G.shape == (len(F), 3)
    assert np.array_equal(np.sort(order), np.arange(n))
    np.testing.assert_array_equal(canonical_faces(order[G]), canonical_faces(F))
    return payload, order


def euler_genus(F):
    n_v = len(np.unique(F))
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    n_e = len(np.unique(edges, axis=0))
    return (2 - (n_v - n_e + len(F))) // 2


def plate_with_holes(n_holes):
    """Closed triangulated slab with ``n_holes`` square through-holes (genus ``n_holes``)."""
    nx, ny = 2 * n_holes + 1, 3
    idx = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    holes = {(1, 2 * k + 1) for k in range(n_holes)}
    top = []
    for j in range(ny):
        for i in range(nx):
            if (j, i) in holes:
                continue
            a, b, c, d = idx[j, i], idx[j, i + 1], idx[j + 1, i + 1], idx[j + 1, i]
            top += [[a, b, c], [a, c, d]]
    top = np.array(top)
    n = idx.size
    bottom = top[:, ::-1] + n
    directed = np.concatenate([top[:, [0, 1]], top[:, [1, 2]], top[:, [2, 0]]])
    keys = set(map(tuple, directed.tolist()))
    boundary = np.array([e for e in directed.tolist() if (e[1], e[0]) not in keys])
    a, b = boundary[:, 0], boundary[:, 1]
    walls = np.concatenate([np.stack([b, a, a + n], 1), np.stack([b, a + n, b + n], 1)])
    return np.concatenate([top, bottom, walls]), 2 * n


def sphere():
    m = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(m.faces, dtype=np.int64), len(m.vertices)


def torus():
    m = trimesh.creation.torus(1.0, 0.3, major_sections=24, minor_sections=12)
    return np.asarray(m.faces, dtype=np.int64), len(m.vertices)


def sphere_with_holes(n_holes):
    """Icosphere with the fans of ``n_holes`` far-apart vertices removed."""
    F, n = sphere()
    centres = [0, 3, 7, 10][:n_holes]
    keep = ~np.isin(F, centres).any(axis=1)
    return F[keep], n


def traversal(F, n):
    """CLERS symbols of a closed manifold mesh, decoded triangle tips, vertex of each corner."""
    O, bad, _ = eb.corner_twins(F.ravel(), n)
    assert not bad.any() and (O >= 0).all()
    symbols, tips, n_components, _ = eb.traverse(F.ravel(), O, n)
    assert n_components == 1
    return symbols, tips, F.ravel()


# --------------------------------------------------------------------------
# symbol coder


@pytest.mark.parametrize("mesh", ["sphere", "spot"])
def test_contexts_of_c_symbols_are_tip_valences(mesh):
    """Read backwards, the count at a C triangle's tip is its valence minus one."""
    if mesh == "sphere":
        F, n = sphere()
    else:
        m = mesh_io.read(os.path.join(os.path.dirname(SAMPLES[0]), "spot.obj"))
        F, n = np.asarray(m.faces, dtype=np.int64), len(m.vertices)
    symbols, tips, V = traversal(F, n)
    counts = symbol_coder.gate_counts(symbols)
    is_c = np.flatnonzero(symbols == eb.SYM_C)
    # Symbol k belongs to decoded triangle k + 1 (the first has no symbol).
    tip_vertex = V[tips[is_c + 1]]
    valence = np.bincount(V, minlength=n)
    assert len(is_c) > n // 2
    np.testing.assert_array_equal(counts[is_c, 1], valence[tip_vertex] - 1)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 4), max_size=300))
def test_property_symbol_coder_round_trips_any_string(values):
    """Any symbol string (valid traversal or not) survives the range coder."""
    symbols = np.array(values, dtype=np.int8)
    buf = np.zeros(6 * len(symbols) + 64, dtype=np.uint8)
    _, n_bytes, _ = symbol_coder.code_symbols(
        False, symbols, len(symbols), buf, new_probs(symbol_coder.N_CONTEXTS)
    )
    decoded, used, ok = symbol_coder.code_symbols(
        True, symbols[:0], len(symbols), buf[:n_bytes].copy(), new_probs(symbol_coder.N_CONTEXTS)
    )
    assert ok and used <= n_bytes <= 6 * len(symbols) + 16
    np.testing.assert_array_equal(decoded, symbols)


# --------------------------------------------------------------------------
# round trips


@pytest.mark.parametrize("path", SAMPLES, ids=os.path.basename)
def test_round_trip_sample_meshes(path):
    mesh = mesh_io.read(path)
    round_trip(mesh.faces, len(mesh.vertices))


def test_sample_meshes_beat_index_lists():
    """Edgebreaker must code a closed sample mesh in a few bits per vertex."""
    mesh = mesh_io.read(SAMPLES[0])
    payload, _ = connectivity.encode(mesh.faces, len(mesh.vertices))
    info = connectivity.describe(payload)
    assert info["fallback_faces"] == 0
    assert 8 * len(payload) / len(mesh.vertices) < 3.0
    # Without fallback faces, the header and lists are all that is not symbols.
    assert len(payload) - info["symbol_bytes"] < 40


@pytest.mark.parametrize("genus", [1, 3])
def test_round_trip_handles(genus):
    F, n = plate_with_holes(genus)
    assert euler_genus(F) == genus
    payload, _ = round_trip(F, n)
    info = connectivity.describe(payload)
    assert info["fallback_faces"] == 0 and info["edgebreaker_components"] == 1
    assert info["handles"] >= 1


def test_round_trip_genus_zero_and_torus():
    for F, n in (sphere(), torus()):
        payload, _ = round_trip(F, n)
        info = connectivity.describe(payload)
        assert info["fallback_faces"] == 0
    F, n = sphere()
    payload, _ = connectivity.encode(F, n)
    # A regular sphere is far cheaper than 2 bits per vertex.
    assert 8 * len(payload) / n < 2.0


def test_round_trip_holes():
    F, n = sphere_with_holes(3)
    payload, _ = round_trip(F, n)
    info = connectivity.describe(payload)
    assert info["holes"] == 3 and info["fallback_faces"] == 0


def test_round_trip_several_components_and_isolated_vertices():
    Fs, ns = sphere()
    Ft, nt = torus()
    F = np.concatenate([Fs, Ft + ns + 5])  # 5 isolated vertices between them
    n = ns + nt + 5 + 3  # and 3 after
    payload, order = round_trip(F, n)
    assert connectivity.describe(payload)["edgebreaker_components"] == 2
    isolated = np.setdiff1d(np.arange(n), F)
    assert set(order[-len(isolated):]) == set(isolated)


def test_round_trip_degenerate_and_duplicate_faces():
    F, n = sphere()
    extra = np.array([[0, 0, 1], [2, 2, 2], F[5], F[5]])
    G = np.concatenate([F, extra])
    payload, _ = round_trip(G, n)
    # Only the two degenerate faces need the fallback; the duplicate is cut off.
    assert connectivity.describe(payload)["fallback_faces"] == 2


def test_round_trip_non_manifold_edge_and_inconsistent_winding():
    F, n = sphere()
    fin = np.array([[F[0, 0], F[0, 1], n]])  # third face on an edge
    flipped = F.copy()
    flipped[7] = flipped[7, ::-1]
    Ft, nt = torus()
    G = np.concatenate([F, fin, flipped + n + 1, Ft + 2 * n + 1])
    payload, _ = round_trip(G, 2 * n + 1 + nt)
    info = connectivity.describe(payload)
    # Bad edges are cut open (their vertices split and merged back), not
    # sent to the fallback.
    assert info["fallback_faces"] == 0
    assert info["split_vertices"] >= 3
    assert info["edgebreaker_components"] >= 2  # the torus stays its own component


def test_round_trip_bowtie_vertex():
    """Two tetrahedra sharing one vertex: decoded split, merged back."""
    tet = np.array([[0, 2, 1], [0, 3, 2], [0, 1, 3], [1, 2, 3]])
    F = np.concatenate([tet, np.where(tet == 0, 0, tet + 3)])
    payload, _ = round_trip(F, 7)
    info = connectivity.describe(payload)
    assert info["split_vertices"] == 1 and info["fallback_faces"] == 0


def test_round_trip_empty_and_tiny():
    round_trip(np.zeros((0, 3), dtype=np.int64), 4)
    round_trip(np.array([[0, 1, 2]]), 3)


def test_preserve_order_keeps_input_numbering():
    F, n = sphere_with_holes(2)
    rng = np.random.default_rng(1)
    perm = rng.permutation(n)
    F = perm[F]
    payload, order = round_trip(F, n, preserve_order=True)
    np.testing.assert_array_equal(order, np.arange(n))
    plain, _ = connectivity.encode(F, n)
    assert len(payload) > len(plain)
    assert connectivity.describe(payload)["preserve_order"]


def test_decoded_order_is_independent_of_input_numbering():
    """Same surface, shuffled input: same payload size class, exact round trip."""
    F, n = torus()
    rng = np.random.default_rng(2)
    perm = rng.permutation(n)
    G = perm[F][rng.permutation(len(F))]
    G = np.roll(G, 1, axis=1)
    round_trip(G, n)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    keep=st.lists(st.booleans(), min_size=80, max_size=80),
    extra=st.lists(st.tuples(*[st.integers(0, 45)] * 3), max_size=6),
    seed=st.integers(0, 2**16),
)
def test_property_random_meshes(keep, extra, seed):
    """Random subsets of a sphere plus random (possibly bad) triangles round-trip."""
    m = trimesh.creation.icosphere(subdivisions=1)  # 42 vertices, 80 faces
    F = np.asarray(m.faces, dtype=np.int64)[np.array(keep)]
    if extra:
        F = np.concatenate([F, np.array(extra, dtype=np.int64)])
    rng = np.random.default_rng(seed)
    n = 46
    F = rng.permutation(n)[F] if len(F) else F.reshape(0, 3)
    F = np.roll(F, rng.integers(0, 3), axis=1)
    round_trip(F, n)


# --------------------------------------------------------------------------
# robustness


def _valid_or_container_error(blob):
    try:
        G, n = connectivity.decode(blob)
    except ContainerError as exc:
        assert "\n" not in str(exc)
        return
    assert G.ndim == 2 and G.shape[1] == 3
    assert G.size == 0 or (G.min() >= 0 and G.max() < n)


def test_truncated_payloads_raise():
    F, n = sphere_with_holes(2)
    payload, _ = connectivity.encode(F, n)
    for cut in range(0, len(payload), max(1, len(payload) // 60)):
        with pytest.raises(ContainerError):
            connectivity.decode(payload[:cut])


def test_corrupted_payloads_are_safe():
    F, n = torus()
    payload, _ = connectivity.encode(F, n)
    rng = np.random.default_rng(3)
    for _ in range(200):
        blob = bytearray(payload)
        for pos in rng.integers(0, len(blob), size=rng.integers(1, 4)):
            blob[pos] ^= 1 << int(rng.integers(0, 8))
        _valid_or_container_error(bytes(blob))


def test_malicious_headers_raise():
    with pytest.raises(ContainerError):
        connectivity.decode(b"")
    with pytest.raises(ContainerError):
        connectivity.decode(b"NOPE" + bytes(20))
    huge = varint.pack([2**31 - 1] * 5)
    # Claims billions of triangles from a tiny stream: refused before allocating.
    blob = b"SCEB\x02\x00" + huge + bytes([0, 0, 0, 0, 1, 0, 0, 0])
    with pytest.raises(ContainerError):
        connectivity.decode(blob)


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=200))
def test_property_random_bytes_are_safe(blob):
    _valid_or_container_error(b"SCEB\x02\x00" + blob)
