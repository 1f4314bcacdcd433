"""The transform stage's solvers and kept bases against the encoder's own basis and the decoder."""

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

import meshgen
import spectralc
from container_files import assert_same_file
from spectralc import analysis, bitstream, connectivity, container, eigenbasis, encoder, quantization, transform
from spectralc.errors import ContainerError, InternalError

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
    # A budget for float16 bases of only some of the patches: the others go to a temporary file.
    budget = 2 * sum(s * s for s in sizes) // 2
    dtypes = transform.basis_dtypes(sizes, budget, analysis.SAMPLE_BASES_LIMIT)
    assert np.float16 in dtypes and None in dtypes
    monkeypatch.setattr(analysis, "KEEP_BASES_LIMIT", budget)
    small = analysis.analyse(mesh.vertices, mesh.faces)
    assert [isinstance(p.basis, np.ndarray) for p in small.patches] == [dt is not None for dt in dtypes]
    assert all(isinstance(p.basis, transform.SpilledBasis) for p, dt in zip(small.patches, dtypes) if dt is None)
    # Those were solved without forming their basis (it comes back as Q C), the sample's the usual way.
    assert all(isinstance(p.basis.load(), transform.ReducedBasis) for p, dt in zip(small.patches, dtypes)
               if dt is None)
    assert analysis.basis_sample(small).n_vertices == sum(s for s, dt in zip(sizes, dtypes) if dt is not None)

    step = 1e-3
    exact = analysis.reconstruct(a, 1.0, step, outlier_factor=0)
    rounded = analysis.reconstruct(small, 1.0, step, outlier_factor=0)
    decoded, _ = spectralc.decode(encoder.encode_analysis(a, 1.0, step, outlier_factor=0))
    err = np.sqrt(np.mean(np.sum((exact - a.vertices) ** 2, axis=1)))
    for p, idx in zip(small.patches, small.members):
        # Error form, in memory or read back from the file: rounding scales with the coding error.
        assert 0 < np.abs(rounded[idx] - decoded[idx]).max() <= 2e-3 * err
        assert np.abs(exact[idx] - decoded[idx]).max() <= 1e-13 * a.diagonal
    # The same file whichever way the bases were kept and solved (those in the file without being
    # formed: their checksum floats round differently).
    assert_same_file(encoder.encode_analysis(small, 1.0, step), encoder.encode_analysis(a, 1.0, step))


def test_bases_the_disk_refuses_are_solved_again_by_the_decoders_route(spot_analysis, monkeypatch):
    mesh = spectralc.read(SAMPLES / "spot.obj")
    sizes = [len(idx) for idx in spot_analysis.members]
    monkeypatch.setattr(analysis, "KEEP_BASES_LIMIT", sum(s * s for s in sizes))
    monkeypatch.setattr(transform.SpilledBasis, "write", lambda self, B: False)  # a full disk
    small = analysis.analyse(mesh.vertices, mesh.faces)
    unsolved = [i for i, p in enumerate(small.patches) if p.basis is None]
    assert unsolved and not any(isinstance(p.basis, transform.SpilledBasis) for p in small.patches)
    step = 1e-3
    decoded, _ = spectralc.decode(encoder.encode_analysis(spot_analysis, 1.0, step, outlier_factor=0))
    rebuilt = analysis.reconstruct(small, 1.0, step, outlier_factor=0)
    for i in unsolved:
        idx = small.members[i]
        assert np.abs(rebuilt[idx] - decoded[idx]).max() <= 1e-13 * small.diagonal


def test_patches_without_a_kept_basis_are_solved_again_by_the_decoders_route(monkeypatch):
    """At a low rate the decoder solves for the kept pairs (SOLV); so does the encoder's reconstruction."""
    V, F = meshgen.grid(120, 100, noise=0.05)
    lean = analysis.analyse(V, F, keep_bases=False)
    assert all(p.basis is None for p in lean.patches)
    step = 1e-2
    blob = encoder.encode_analysis(lean, 1.0, step, outlier_factor=0)
    assert eigenbasis.SOLVER_TAG in container.unpack(blob)
    decoded, _ = spectralc.decode(blob)
    rebuilt = analysis.reconstruct(lean, 1.0, step, outlier_factor=0)
    assert np.abs(rebuilt - decoded).max() <= 1e-13 * lean.diagonal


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


def test_mrrr_gives_divide_and_conquers_lowest_pairs(spot_analysis):
    a = spot_analysis
    edges = transform.patch_edges(a.faces, patch_ids(a), a.members)
    K, _, _ = transform.patch_operator("kirchhoff", edges[0], len(a.members[0]))
    t = eigenbasis.Tridiagonalisation(K)
    lam, Z = eigenbasis.tridiagonal_eigenpairs(t.d, t.e)
    k = len(K) // 10
    lam_k, Z_k = eigenbasis.lowest_tridiagonal_eigenpairs(t.d, t.e, k)
    assert np.abs(lam_k - lam[:k]).max() <= 1e-12 * lam[-1]
    assert np.abs(Z_k.T @ Z_k - np.eye(k)).max() < 1e-12
    # Same eigenvectors up to sign (this patch's lowest eigenvalues are simple).
    assert np.abs(np.abs(np.sum(Z_k * Z[:, :k], axis=0)) - 1).max() < 1e-10


def _spot_patch(a):
    edges = transform.patch_edges(a.faces, patch_ids(a), a.members)[0]
    K, _, scale = transform.patch_operator("kirchhoff", edges, len(a.members[0]))
    return edges, K, scale


def test_shift_invert_gives_the_dense_lowest_pairs(spot_analysis):
    import scipy.sparse as sp

    _, K, scale = _spot_patch(spot_analysis)
    lam, E = sla.eigh(K, driver="evd")
    k = 40
    lam_k, E_k = eigenbasis.lowest_sparse_eigenpairs(sp.csr_matrix(K), k, scale)
    assert np.abs(lam_k - lam[:k]).max() <= 1e-12 * scale
    assert np.abs(E_k.T @ E_k - np.eye(k)).max() < 1e-12
    # Same canonical basis (signs and cluster rotations fixed by the probes).
    bounds = eigenbasis.eigenvalue_clusters(lam, scale)
    kept = int(bounds[bounds <= k - 1][-1])
    B, _, _ = eigenbasis.canonical_basis(lam, E, kept, scale)
    B_k, _, _ = eigenbasis.canonical_basis(lam_k, E_k, kept, scale)
    assert np.abs(B - B_k).max() < 1e-10


def test_shift_invert_refuses_an_answer_that_misses_an_eigenvalue(spot_analysis, monkeypatch):
    """Lanczos can miss an eigenvalue; the inertia count must see it, and the patch is then solved densely."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    edges, K, scale = _spot_patch(spot_analysis)
    solve = spla.eigsh

    def missing_one(A, k, **kwargs):  # the true lowest k + 1 pairs without the third one
        lam, E = solve(A, k=k + 1, **kwargs)
        order = np.argsort(lam)
        keep = np.delete(order, 2)
        return lam[keep], E[:, keep]

    n = len(K)
    X0, _ = transform.synthesise_patch("kirchhoff", edges, n, np.ones((20, 3)), {}, lowest_pairs=True)
    monkeypatch.setattr(spla, "eigsh", missing_one)
    assert eigenbasis.lowest_sparse_eigenpairs(sp.csr_matrix(K), 21, scale) is None
    X, _ = transform.synthesise_patch("kirchhoff", edges, n, np.ones((20, 3)), {}, lowest_pairs=True)
    assert np.abs(X - X0).max() < 1e-11


@pytest.fixture(scope="module")
def low_rate_file():
    """A 12,000-vertex grid at a coarse step: 90 % of its patches keep < 15 % (a SOLV section)."""
    V, F = meshgen.grid(120, 100, noise=0.05)
    return spectralc.encode(V, F, step=1e-2)


def test_low_rate_files_let_the_decoder_solve_only_the_kept_pairs(low_rate_file):
    version, sections, _ = bitstream.read_sections(low_rate_file)
    assert version == container.FORMAT_VERSION and sections[eigenbasis.SOLVER_TAG] == bytes([eigenbasis.LOWEST_PAIRS_MAX_256THS])
    params = bitstream.unpack_params(sections["PARM"], version)
    members, _ = transform.patch_layout(connectivity.decode(sections["CONN"])[0], params.n_vertices,
                                        params.patch_size)
    sizes = np.array([len(m) for m in members])
    counts = bitstream.unpack_keep(sections["KEEP"], sizes, params.keep)
    low = eigenbasis.lowest_pairs_patches(counts, sizes)
    assert low.mean() > 0.5
    by_lanczos = counts[low] + 1 <= eigenbasis.SHIFT_INVERT_MAX_PAIRS
    assert 0.5 < by_lanczos.mean() < 1  # both lowest-pairs routes decode some of its patches
    # The same file without the section (one-byte tag, one-byte length, one-byte payload): divide and conquer.
    plain = bitstream.assemble({t: p for t, p in sections.items() if t != eigenbasis.SOLVER_TAG})
    assert eigenbasis.SOLVER_TAG not in container.unpack(plain) and len(plain) == len(low_rate_file) - 3
    V, F = spectralc.decode(low_rate_file)
    V0, F0 = spectralc.decode(plain)
    assert np.array_equal(F, F0)
    assert np.abs(V - V0).max() <= eigenbasis.LOWEST_PAIRS_TOLERANCE * np.linalg.norm(np.ptp(V0, axis=0))


def test_a_prefix_of_a_low_rate_file_still_decodes(low_rate_file):
    V, F = spectralc.decode(low_rate_file[: len(low_rate_file) * 2 // 3], partial=True)
    assert len(F) == 2 * 119 * 99 and np.isfinite(V).all()


def test_files_above_the_threshold_have_no_solver_section():
    V, F = meshgen.grid(120, 100, noise=0.05)
    assert eigenbasis.SOLVER_TAG not in container.unpack(spectralc.encode(V, F, step=2e-4))


def test_a_malformed_solver_section_is_refused(low_rate_file):
    _, sections, _ = bitstream.read_sections(low_rate_file)
    sections[eigenbasis.SOLVER_TAG] = b"\x26\x00"
    with pytest.raises(ContainerError, match="SOLV"):
        spectralc.decode(bitstream.assemble(sections))


@pytest.mark.parametrize("kind", ["kirchhoff", "tutte"])
def test_a_patch_operator_built_dense_is_the_sparse_one(spot_analysis, kind):
    # patch_operator builds K in numpy (no scipy.sparse on a small mesh's path): the same bits as toarray().
    from spectralc import laplacian

    a = spot_analysis
    rng = np.random.default_rng(5)
    cases = [(e, len(idx)) for e, idx in zip(transform.patch_edges(a.faces, patch_ids(a), a.members), a.members)]
    cases += [(rng.integers(0, n, (int(rng.integers(0, 30)), 2)), n) for n in rng.integers(1, 12, 40)]
    cases.append((np.zeros((0, 2), dtype=np.int64), 3))
    for E, n in cases:
        K, mass = laplacian.graph_operator_pair(kind, E, n, dense=True)
        S, sparse_mass = laplacian.graph_operator_pair(kind, E, n)
        assert K.dtype == np.float64 and np.array_equal(K, S.toarray())
        assert np.array_equal(np.signbit(K), np.signbit(S.toarray()))  # no -0.0 where toarray has 0.0
        assert (mass is None) == (sparse_mass is None) and (mass is None or np.array_equal(mass, sparse_mass))


# --- the reduced solve: the basis in the tridiagonal coordinates, never formed ---------------------

def _one_patch(mesh):
    """The first patch of a mesh, as the encoder solves it: operator edges, centred coordinates, probes."""
    a = analysis.analyse(*mesh, keep_bases=False)
    edges = transform.patch_edges(a.faces, patch_ids(a), a.members)
    X = a.vertices - a.origin
    R = bitstream.checksum_probes(a.n_vertices)
    idx = a.members[0]
    return edges[0], X[idx], R[idx]


@pytest.mark.parametrize("name", ["spot", "torus"])
def test_the_reduced_solve_gives_the_formed_solves_coefficients_and_seeds(name, monkeypatch):
    """Coefficients, probe projections, clusters and seeds of the decoder's route, to round-off."""
    mesh = spectralc.read(SAMPLES / "spot.obj") if name == "spot" else None
    mesh = (mesh.vertices, mesh.faces) if mesh else meshgen.torus(24, 12)  # a torus: repeated eigenvalues
    monkeypatch.setattr(eigenbasis, "SAFE_MARGIN", 0.02)  # every cluster with a thin margin gets a seed
    e, X, R = _one_patch(mesh)
    formed = transform.analyse_patch("kirchhoff", e, X, R, np.float16)
    reduced = transform.analyse_patch("kirchhoff", e, X, R, np.float16, reduced=True)
    assert formed.seeds and reduced.seeds == formed.seeds
    assert np.array_equal(reduced.cluster_bounds, formed.cluster_bounds)
    assert np.abs(reduced.eigenvalues - formed.eigenvalues).max() <= 1e-12 * formed.eigenvalues.max()
    assert np.abs(reduced.coefficients - formed.coefficients).max() <= 1e-12 * np.abs(X).max()
    assert np.abs(reduced.probe_projection - formed.probe_projection).max() <= 1e-12 * np.abs(R).max()
    # The kept basis is the formed one, rounded: Q C against B, through the products rate control makes.
    assert isinstance(reduced.basis, transform.ReducedBasis) and reduced.basis.dtype == np.float16
    Y = np.random.default_rng(1).standard_normal((len(X), 3))
    exact = transform.analyse_patch("kirchhoff", e, X, R, True).basis @ Y
    assert np.abs(reduced.basis.product(Y) - exact).max() <= 2e-3 * np.abs(exact).max()
    as_float32 = transform.analyse_patch("kirchhoff", e, X, R, np.float32, reduced=True).basis
    assert np.abs(as_float32.product(Y) - exact).max() <= 1e-5 * np.abs(exact).max()


def test_a_reduced_basis_comes_back_from_its_file_as_it_went_in():
    e, X, R = _one_patch(meshgen.torus(24, 12))
    n = len(X)
    spill = transform.BasisFile([7, n], reduced=True)
    p = transform.analyse_patch("kirchhoff", e, X, R, spill.slot(1), reduced=True)
    assert isinstance(p.basis, transform.SpilledBasis)
    back, kept = p.basis.load(), transform.analyse_patch("kirchhoff", e, X, R, np.float16, reduced=True).basis
    assert isinstance(back, transform.ReducedBasis)
    assert np.array_equal(back.coordinates, kept.coordinates) and np.array_equal(back.reflectors, kept.reflectors)
    assert np.array_equal(back.tau, kept.tau)
    assert spill.offsets[-1] - spill.offsets[1] == 2 * n * n + 4 * (n * (n - 1) // 2 + n - 1)


def test_the_reduced_solve_is_refused_where_it_does_not_apply():
    e, X, R = _one_patch(meshgen.torus(24, 12))
    assert transform.reducible("kirchhoff") and not transform.reducible("tutte")
    for kind, keep in (("tutte", np.float16), ("kirchhoff", True), ("kirchhoff", np.float64)):
        with pytest.raises(InternalError):
            transform.analyse_patch(kind, e, X, R, keep, reduced=True)


def test_rounding_a_basis_to_float16_gives_numpys_bits():
    """The fast float16 rounding (tiny entries zeroed first) is ``astype``'s, sign of zero included."""
    e, X, R = _one_patch((lambda m: (m.vertices, m.faces))(spectralc.read(SAMPLES / "spot.obj")))
    K, _, _ = transform.patch_operator("kirchhoff", e, len(X))
    t = eigenbasis.Tridiagonalisation(K)
    _, Z = eigenbasis.tridiagonal_eigenpairs(t.d, t.e)
    assert np.mean(np.abs(Z) < 2.0 ** -24) > 0.05  # the case it is for: many entries below float16's range
    edges = np.array([0.0, 2.0 ** -25, -2.0 ** -25, 2.0 ** -24, np.nextafter(2.0 ** -25, 1), 6.1e-5, 65504.0])
    for A in (Z, np.asfortranarray(Z), Z.T, edges):
        ours = transform.rounded(A, np.float16)
        assert ours.dtype == np.float16 and np.array_equal(ours.view(np.uint16), A.astype(np.float16).view(np.uint16))
    assert transform.rounded(Z, np.float32).dtype == np.float32
