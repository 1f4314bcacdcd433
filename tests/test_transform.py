"""The transform stage's solvers and kept bases against the encoder's own basis and the decoder."""

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

import spectralc
from spectralc import analysis, eigenbasis, encoder, quantization, transform

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


def patch_ids(a):
    ids = np.empty(a.n_vertices, dtype=np.int64)
    for p, idx in enumerate(a.members):
        ids[idx] = p
    return ids


@pytest.fixture(scope="module")
def spot_analysis():
    mesh = spectralc.read(SAMPLES / "spot.obj")
    return analysis.analyse(mesh.vertices, mesh.faces, keep_bases=True)


def test_tridiagonal_route_gives_evds_eigenpairs(spot_analysis):
    a = spot_analysis
    ids = patch_ids(a)
    K, _, _ = transform.patch_operator("kirchhoff", transform.patch_edges(a.faces, ids, a.members)[0],
                                       len(a.members[0]))
    lam, E = sla.eigh(K, driver="evd")
    t = eigenbasis.Tridiagonalisation(K)
    lam_t, Z = eigenbasis.tridiagonal_eigenpairs(t.d, t.e)
    # The same LAPACK routines as evd, up to the last matrix product.
    assert np.array_equal(lam_t, lam)
    assert np.abs(t.apply(Z) - E).max() < 1e-12
    X = np.random.default_rng(0).standard_normal((len(K), 3))
    assert np.abs(t.apply(t.apply_transpose(X)) - X).max() < 1e-12


def test_decoder_solve_rebuilds_the_encoders_basis(spot_analysis):
    a = spot_analysis
    ids = patch_ids(a)
    edges = transform.patch_edges(a.faces, ids, a.members)
    for p, e, idx in zip(a.patches, edges, a.members):
        n = len(idx)
        for k in sorted({p.cluster_bounds[len(p.cluster_bounds) // 10], n}):
            c = p.coefficients[:k]
            X, _ = transform.synthesise_patch("kirchhoff", e, n, c, p.seeds)
            assert np.abs(X - p.basis[:, :k] @ c).max() <= 1e-13 * a.diagonal


def test_rounded_and_partly_kept_bases_reconstruct_like_the_decoder(spot_analysis, monkeypatch):
    mesh = spectralc.read(SAMPLES / "spot.obj")
    a = spot_analysis
    sizes = [len(idx) for idx in a.members]
    # A budget for float16 bases of only some of the patches.
    budget = 2 * sum(s * s for s in sizes) // 2
    dtypes = transform.basis_dtypes(sizes, budget)
    assert np.float16 in dtypes and None in dtypes
    monkeypatch.setattr(analysis, "KEEP_BASES_LIMIT", budget)
    small = analysis.analyse(mesh.vertices, mesh.faces)
    assert [None if p.basis is None else p.basis.dtype.type for p in small.patches] == dtypes

    step = 1e-3
    exact = analysis.reconstruct(a, 1.0, step, outlier_factor=0)
    rounded = analysis.reconstruct(small, 1.0, step, outlier_factor=0)
    decoded, _ = spectralc.decode(encoder.encode_analysis(a, 1.0, step, outlier_factor=0))
    err = np.sqrt(np.mean(np.sum((exact - a.vertices) ** 2, axis=1)))
    for p, idx, dt in zip(small.patches, small.members, dtypes):
        gap = np.abs(rounded[idx] - decoded[idx]).max()
        if dt is None:  # solved again, the decoder's way
            assert gap <= 1e-13 * a.diagonal
        else:  # error form: rounding scales with the coding error
            assert 0 < gap <= 2e-3 * err
        assert np.abs(exact[idx] - decoded[idx]).max() <= 1e-13 * a.diagonal


def test_float16_basis_in_error_form_beats_it_in_direct_form(spot_analysis):
    p = spot_analysis.patches[0]
    X = p.basis @ p.coefficients
    c = quantization.dequantize(quantization.quantize(p.coefficients, 1e-3), 1e-3)
    want = p.basis @ c
    rounded = transform.PatchAnalysis(p.eigenvalues, p.coefficients, p.probe_projection, p.seeds,
                                      p.cluster_bounds, p.basis.astype(np.float16))
    error_form = np.abs(rounded.synthesise(X, c) - want).max()
    direct = np.abs(rounded.basis.astype(np.float64) @ c - want).max()
    assert error_form < direct / 20
