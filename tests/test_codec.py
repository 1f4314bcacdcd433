"""End-to-end codec tests: round trips with error bounds, determinism, canonical bases."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

import spectralc
from spectralc import bitstream, codec, container, eigenbasis, transform
from spectralc.analysis import DEFAULT_PATCH_SIZE, analyse
from spectralc.encoder import encode_analysis
from spectralc.errors import ContainerError

import meshgen

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


def canonical_triangles(F):
    """Triangles as a sorted array, each rotated to start at its smallest index (keeps winding)."""
    F = np.asarray(F)
    r = np.argmin(F, axis=1)
    rows = np.arange(len(F))[:, None]
    rot = F[rows, (r[:, None] + np.arange(3)) % 3]
    return rot[np.lexsort(rot.T[::-1])]


def roundtrip(V, F, **kw):
    a = analyse(V, F, kw.pop("patch_size", DEFAULT_PATCH_SIZE), kw.pop("laplacian", "kirchhoff"))
    blob = encode_analysis(a, **kw)
    Vd, Fd = codec.decode(blob)
    return a, blob, Vd, Fd


def vertex_rms(a, Vd):
    return np.sqrt(np.mean(np.sum((Vd - a.vertices) ** 2, axis=1))) / a.diagonal


@pytest.fixture(scope="module")
def spot():
    m = spectralc.read(SAMPLES / "spot.obj")
    return m.vertices, m.faces


def test_spot_default_roundtrip_keeps_topology_and_meets_the_default_error(spot):
    from spectralc.metrics import surface_error

    V, F = spot
    a = analyse(V, F)
    Vd, Fd = codec.decode(spectralc.encode(V, F))
    assert len(Vd) == len(V) == 2930 and len(Fd) == len(F)
    assert np.array_equal(canonical_triangles(Fd), canonical_triangles(a.faces))
    # decoder order is a permutation of the input's vertices
    assert np.array_equal(np.sort(a.vertices, axis=0), np.sort(V, axis=0))
    err = surface_error(V, F, Vd, Fd)
    assert err["rms"] <= codec.DEFAULT_MAX_ERROR
    assert err["rms"] >= 0.5 * codec.DEFAULT_MAX_ERROR  # it did not waste bits far below the bound


@pytest.mark.parametrize("make", [
    lambda: meshgen.sphere(3),
    lambda: meshgen.torus(),
    lambda: meshgen.grid(30, 25),
    meshgen.components,
    lambda: meshgen.with_isolated_vertices(*meshgen.sphere(2)),
    lambda: meshgen.noisy(*meshgen.torus(30, 12), sigma=0.02),
], ids=["sphere", "torus", "open-grid", "components", "isolated-vertices", "noisy-torus"])
def test_synthetic_roundtrips_within_bounds(make):
    V, F = make()
    a, blob, Vd, Fd = roundtrip(V, F, keep=0.5, step=1e-4, patch_size=200)
    assert Vd.shape == V.shape and len(Fd) == len(F)
    assert np.array_equal(canonical_triangles(Fd), canonical_triangles(a.faces))
    # Half the spectrum of a smooth shape: small but non-zero error.
    assert vertex_rms(a, Vd) < 0.02


def test_keep_all_reconstructs_within_quantization_error(spot):
    V, F = spot
    step = 1e-5
    a, blob, Vd, Fd = roundtrip(V, F, keep=1.0, step=step)
    err = Vd - a.vertices
    # Orthonormal bases: per-axis RMS error equals the coefficients' RMS error,
    # which the dead-zone quantizer bounds by (1 - offset) · step.
    per_axis_rms = np.sqrt(np.mean(err**2, axis=0))
    bound = (1 - spectralc.quantization.ROUNDING_OFFSET) * step * a.diagonal
    assert np.all(per_axis_rms <= bound)
    assert np.all(per_axis_rms > step * a.diagonal / 20)  # it did quantize


def test_tutte_laplacian_roundtrip(spot):
    V, F = spot
    a, blob, Vd, Fd = roundtrip(V, F, keep=1.0, step=1e-5, laplacian="tutte")
    assert vertex_rms(a, Vd) < 1e-4


def test_more_coefficients_and_finer_steps_cost_more_and_err_less(spot):
    V, F = spot
    a = analyse(V, F)
    sizes, errs = [], []
    for keep, step in [(0.1, 1e-3), (0.3, 3e-4), (1.0, 1e-5)]:
        blob = encode_analysis(a, keep, step)
        sizes.append(len(blob))
        errs.append(vertex_rms(a, codec.decode(blob)[0]))
    assert sizes[0] < sizes[1] < sizes[2]
    assert errs[0] > errs[1] > errs[2]


def test_two_decodes_are_byte_identical(spot, tmp_path):
    V, F = spot
    blob = spectralc.encode(V, F, step=1e-3)
    a = spectralc.mesh_io.to_bytes(*codec.decode(blob, workers=1), "ply")
    b = spectralc.mesh_io.to_bytes(*codec.decode(blob, workers=2), "ply")
    assert a == b


DECODE_SCRIPT = """
import sys, numpy as np, spectralc
V, F = spectralc.decode(open(sys.argv[1], 'rb').read(), workers=1)
np.save(sys.argv[2], V)
"""


def test_decode_agrees_across_blas_thread_counts(spot, tmp_path):
    V, F = spot
    path = tmp_path / "spot.spc"
    path.write_bytes(spectralc.encode(V, F, keep=1.0, step=1e-5))
    outs = []
    for threads in ("1", "2"):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads)
        out = tmp_path / f"v{threads}.npy"
        subprocess.run([sys.executable, "-c", DECODE_SCRIPT, str(path), str(out)], env=env, check=True)
        outs.append(np.load(out))
    diag = spectralc.metrics.bbox_diagonal(outs[0])
    assert np.abs(outs[0] - outs[1]).max() <= 1e-9 * diag


def _grid_patch_operator(n=12):
    """Kirchhoff operator of an n×n square lattice (a quad-grid patch): λ_i + λ_j of two paths, so many repeats."""
    idx = np.arange(n * n).reshape(n, n)
    E = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                        np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1)])
    return transform.patch_operator("kirchhoff", E, n * n)


def test_regular_grid_has_repeated_eigenvalues_and_a_solver_independent_canonical_basis():
    K, M, scale = _grid_patch_operator()
    lam1, E1 = sla.eigh(K, driver="evd")
    lam2, E2 = sla.eigh(K, driver="evr")
    bounds = eigenbasis.eigenvalue_clusters(lam1, scale)
    assert (np.diff(bounds) > 1).sum() >= 10  # the square grid's symmetric spectrum
    # A random rotation inside every cluster: a third, equally valid eigenbasis.
    rng = np.random.default_rng(7)
    E3 = E1.copy()
    for a, b in zip(bounds[:-1], bounds[1:]):
        Q, _ = np.linalg.qr(rng.standard_normal((b - a, b - a)))
        E3[:, a:b] = E1[:, a:b] @ Q
    n = len(lam1)
    B1, m1, _ = eigenbasis.canonical_basis(lam1, E1, n, scale)
    B2, _, _ = eigenbasis.canonical_basis(lam2, E2, n, scale)
    B3, _, _ = eigenbasis.canonical_basis(lam1, E3, n, scale)
    assert not np.allclose(E1, E3, atol=1e-6)
    assert np.abs(B1 - B2).max() < 1e-9
    assert np.abs(B1 - B3).max() < 1e-9
    assert np.allclose(B1.T @ B1, np.eye(n), atol=1e-10)
    assert np.allclose(K @ B1, B1 * lam1, atol=1e-9)


def test_thin_margin_clusters_get_recorded_probe_seeds(spot, monkeypatch):
    V, F = spot
    # Pretend every margin is thin: every cluster gets an explicit seed, and decoding must honour them.
    monkeypatch.setattr(eigenbasis, "SAFE_MARGIN", 0.02)
    a = analyse(V, F, workers=1)
    assert sum(len(p.seeds) for p in a.patches) > 10
    blob = encode_analysis(a, 0.5, 1e-5)
    Vd, _ = codec.decode(blob, workers=1)
    assert vertex_rms(a, Vd) < 2e-3
    # Without the recorded seeds the decoder builds another basis: the checksum must catch it.
    sections = container.unpack(blob)
    no_seeds = dict(sections, SEED=bitstream.pack_seeds([{} for _ in a.patches]))
    with pytest.raises(ContainerError, match="checksum"):
        codec.decode(container.pack(no_seeds), workers=1)


def test_wrong_basis_is_detected_by_the_checksum(spot):
    V, F = spot
    blob = spectralc.encode(V, F, keep=0.5, step=1e-4, progressive=False)
    sections = container.unpack(blob)
    # A checksum that does not match the rebuilt geometry must fail loudly
    # (version 1's CHCK; version 2's BAND sums: tests/test_progressive.py).
    tampered = dict(sections, CHCK=np.frombuffer(sections["CHCK"], "<f8").__add__(1e-3).tobytes())
    with pytest.raises(ContainerError, match="checksum"):
        codec.decode(container.pack(tampered, version=1))


def test_encode_rejects_bad_parameters(spot):
    V, F = spot
    with pytest.raises(spectralc.errors.ParameterError):
        spectralc.encode(V, F, keep=0)
    with pytest.raises(spectralc.errors.ParameterError):
        spectralc.encode(V, F, step=-1)
    with pytest.raises(spectralc.errors.ParameterError):
        spectralc.encode(V, F, laplacian="cotangent")
