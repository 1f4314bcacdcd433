"""Spectral filtering: the chapter's 1D identities, smoothing = filtering on meshes, responses, solvers."""

import builtins
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from threadpoolctl import threadpool_limits

from spectralc import mesh_io
from spectralc.errors import ParameterError
from spectralc.filtering import (
    CHEBYSHEV_TOLERANCE,
    apply_response,
    chebyshev_fit,
    enhance_response,
    expression_response,
    filter_mesh,
    filter_spectrum,
    heat_response,
    lowpass_response,
    plan_eigenpairs,
    smooth_steps_response,
    spectral_basis,
    spectral_filter,
)
from spectralc.laplacian import operator_pair, tutte_laplacian
from spectralc.smoothing import implicit_fairing, laplacian_smooth, mean_edge_length, taubin_smooth

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


def relative(A, B):
    return float(np.abs(A - B).max() / np.abs(B).max())


def polygon(n, seed=0):
    """A noisy closed polygon in the plane, its edges written as degenerate triangles (i, i+1, i+1)."""
    t = 2 * np.pi * np.arange(n) / n
    r = 1 + 0.1 * np.random.default_rng(seed).standard_normal(n)
    V = np.stack([r * np.cos(t), r * np.sin(t), np.zeros(n)], axis=1)
    i = np.arange(n)
    return V, np.stack([i, (i + 1) % n, (i + 1) % n], axis=1)


def noisy_sphere(subdivisions=3, sigma=0.02):
    s = trimesh.creation.icosphere(subdivisions)
    return s.vertices + sigma * np.random.default_rng(1).standard_normal(s.vertices.shape), np.asarray(s.faces)


@pytest.fixture(scope="module", autouse=True)
def one_blas_thread():
    # Threaded LAPACK on a shared 2-core machine oversubscribes badly: dense solves run several times faster on one.
    with threadpool_limits(1):
        yield


@pytest.fixture(scope="module")
def spot():
    mesh = mesh_io.read(SAMPLES / "spot.obj")
    return mesh.vertices, mesh.faces


@pytest.fixture(scope="module")
def spot_tutte(spot):
    return spectral_basis(*spot, "tutte")


@pytest.fixture(scope="module")
def sphere_tutte():
    V, F = noisy_sphere()
    return V, F, spectral_basis(V, F, "tutte")


# --- the chapter's 1D case ------------------------------------------------------------

N_POLYGON = 15


def test_polygon_operator_is_the_chapters_1d_laplacian():
    V, F = polygon(N_POLYGON)
    shift = sp.eye(N_POLYGON, k=1) + sp.eye(N_POLYGON, k=1 - N_POLYGON)
    L = sp.eye(N_POLYGON) - 0.5 * (shift + shift.T)  # eq. 3
    assert np.array_equal(tutte_laplacian(F, N_POLYGON).toarray(), L.toarray())


def test_polygon_eigenvalues_are_eq_9():
    V, F = polygon(N_POLYGON)
    basis = spectral_basis(V, F, "tutte")
    k = np.arange(1, N_POLYGON + 1)
    expected = 2 * np.sin(np.pi * (k // 2) / N_POLYGON) ** 2
    assert np.allclose(basis.eigenvalues, expected, atol=1e-12)


def test_polygon_eigenvectors_span_the_dft_basis():
    V, F = polygon(N_POLYGON)
    basis = spectral_basis(V, F, "tutte")
    E, D = basis.vectors, basis.mass
    j = np.arange(N_POLYGON)
    for k in range(N_POLYGON // 2 + 1):
        g = np.exp(2j * np.pi * j * k / N_POLYGON)  # a DFT column and its conjugate share λ
        cluster = np.abs(basis.eigenvalues - 2 * np.sin(np.pi * k / N_POLYGON) ** 2) < 1e-9
        assert cluster.sum() == (1 if k == 0 else 2)
        Ec = E[:, cluster]
        for part in (g.real, g.imag):
            assert np.allclose(Ec @ (Ec.T @ (D * part)), part, atol=1e-12)


def test_polygon_smoothing_is_the_filter_and_tends_to_the_centroid():
    V, F = polygon(N_POLYGON)
    basis = spectral_basis(V, F, "tutte")
    for m in (1, 5, 10, 50):
        smoothed = laplacian_smooth(V, F, iterations=m, lam=0.5)
        assert relative(smoothed, apply_response(basis, V, smooth_steps_response(m))) < 1e-12
    limit = laplacian_smooth(V, F, iterations=3000)
    assert np.abs(limit - V.mean(axis=0)).max() < 1e-12


# --- smoothing equals filtering on meshes ---------------------------------------------------

@pytest.mark.parametrize("m", [1, 10, 100])
def test_spot_smoothing_equals_smooth_steps_filter(spot, spot_tutte, m):
    V, F = spot
    filtered = apply_response(spot_tutte, V, smooth_steps_response(m))
    assert relative(filtered, laplacian_smooth(V, F, iterations=m)) < 1e-9


def test_sphere_smoothing_equals_smooth_steps_filter(sphere_tutte):
    V, F, basis = sphere_tutte
    for m in (3, 30):
        assert relative(apply_response(basis, V, smooth_steps_response(m)), laplacian_smooth(V, F, iterations=m)) < 1e-9


def test_taubin_is_the_product_filter(sphere_tutte):
    V, F, basis = sphere_tutte
    response = expression_response("((1 - 0.5*lam) * (1 + 0.53*lam))**7")
    assert relative(apply_response(basis, V, response), taubin_smooth(V, F, iterations=7)) < 1e-9


def test_implicit_fairing_is_the_manifold_harmonics_filter():
    V, F = noisy_sphere(2)
    basis = spectral_basis(V, F, "cotangent")
    time, m = 0.5, 3
    t = time * mean_edge_length(V, F) ** 2  # fairing time is in mean squared edge lengths
    response = expression_response(f"(1 + {t!r}*lam)**-{m}")
    assert relative(apply_response(basis, V, response), implicit_fairing(V, F, time=time, iterations=m)) < 1e-9


# --- bases and responses ---------------------------------------------------------------

@pytest.mark.parametrize("laplacian", ["kirchhoff", "tutte", "cotangent"])
def test_full_lowpass_and_tiny_heat_return_the_input(laplacian):
    V, F = noisy_sphere(2)
    basis = spectral_basis(V, F, laplacian)
    n = len(V)
    assert np.allclose(basis.vectors.T @ (basis.mass[:, None] * basis.vectors), np.eye(n), atol=1e-9)
    assert relative(apply_response(basis, V, lowpass_response(n)), V) < 1e-12
    assert relative(apply_response(basis, V, lowpass_response(1.0)), V) < 1e-12
    assert relative(apply_response(basis, V, heat_response(1e-12)), V) < 1e-9
    assert relative(apply_response(basis, V, heat_response(1e-2)), V) > 1e-6


def test_lowpass_is_a_projection_onto_the_lowest_eigenvectors(sphere_tutte):
    V, F, basis = sphere_tutte
    low = apply_response(basis, V, lowpass_response(40))
    assert relative(apply_response(basis, low, lowpass_response(40)), low) < 1e-12
    coefficients = basis.coefficients(low)
    assert np.abs(coefficients[40:]).max() < 1e-12 * np.abs(coefficients).max()


def test_enhance_multiplies_only_its_band(sphere_tutte):
    V, F, basis = sphere_tutte
    out = apply_response(basis, V, enhance_response(3.0, (10, 50)))
    before, after = basis.coefficients(V), basis.coefficients(out)
    band = slice(9, 50)
    assert np.allclose(after[band], 3 * before[band], atol=1e-12)
    assert np.allclose(np.delete(after, np.s_[9:50], 0), np.delete(before, np.s_[9:50], 0), atol=1e-12)


def test_truncated_enhance_equals_full_basis_enhance(sphere_tutte):
    # Only the lowest b eigenpairs are needed: the rest keeps gain 1 through the tail.
    V, F, basis = sphere_tutte
    response = enhance_response(2.0, (5, 49))  # 49 = 7², the end of a cluster on a sphere
    truncated = spectral_basis(V, F, "tutte", k=49)
    assert relative(apply_response(truncated, V, response), apply_response(basis, V, response)) < 1e-9


def test_sparse_lowpass_matches_dense(spot):
    V, F = spot
    k = 60
    dense = spectral_filter(V, F, lowpass_response(k), laplacian="cotangent")
    sparse = spectral_filter(V, F, lowpass_response(k), laplacian="cotangent", dense_limit=100)
    assert relative(sparse, dense) < 1e-8


def test_expression_matches_builtin_responses(sphere_tutte):
    V, F, basis = sphere_tutte
    pairs = [("exp(-0.5*lam)", heat_response(0.5)), ("i <= 25", lowpass_response(25)),
             ("(1 - lam/2)**4", smooth_steps_response(4)),
             ("2 if 3 <= i <= 9 else 1", enhance_response(2.0, (3, 9)))]
    for text, builtin in pairs:
        assert relative(apply_response(basis, V, expression_response(text)), apply_response(basis, V, builtin)) < 1e-12


def test_expressions_do_not_use_eval(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("eval/exec called")

    monkeypatch.setattr(builtins, "eval", forbidden)
    monkeypatch.setattr(builtins, "exec", forbidden)
    r = expression_response("clip(1/(1 + (lam/0.1)**4) + 0*n, 0, 1)")
    assert np.allclose(r.gains(np.array([0.0, 0.1]), np.array([1, 2]), 2), [1.0, 0.5])


@pytest.mark.parametrize("text", [
    "", "exp(-lam", "__import__('os').system('true')", "lam.__class__", "open('x')", "[1, 2]",
    "lambda: 1", "x + 1", "exp(lam, base=2)", "'a' * 3", "max(lam)", "1e999999 * lam", "-" * 600,
    "(" * 240 + "lam" + ")" * 240,
])
def test_bad_expressions_raise_parameter_error(text):
    with pytest.raises(ParameterError):
        expression_response(text)


def test_non_finite_response_is_refused(sphere_tutte):
    V, F, basis = sphere_tutte
    with pytest.raises(ParameterError, match="not finite"):
        apply_response(basis, V, expression_response("sqrt(lam - 1)"))


@pytest.mark.parametrize("build", [
    lambda: lowpass_response(0), lambda: lowpass_response(1.5), lambda: lowpass_response("10"),
    lambda: heat_response(-1), lambda: smooth_steps_response(-2), lambda: smooth_steps_response(3, step=2),
    lambda: enhance_response(2, (5, 2)), lambda: enhance_response(2, (0, 2)),
])
def test_bad_responses_raise_parameter_error(build):
    with pytest.raises(ParameterError):
        build()


# --- solver planning ------------------------------------------------------------------

def test_plan_uses_dense_for_small_and_sparse_for_lowpass_on_large():
    assert plan_eigenpairs(3000, heat_response(1.0)) == (3000, "dense")
    assert plan_eigenpairs(3000, lowpass_response(0.1)) == (300, "dense")
    # The codec's rule (eigenbasis.resolve_count): ceil(0.07 * 100) in float64 is 8.
    assert plan_eigenpairs(100, lowpass_response(0.07)) == (8, "dense")
    assert plan_eigenpairs(48485, lowpass_response(300)) == (300, "sparse")
    assert plan_eigenpairs(48485, enhance_response(2, (10, 200))) == (200, "sparse")
    assert plan_eigenpairs(48485, heat_response(1.0), k=100) == (100, "sparse")


@pytest.mark.parametrize("n, response, k, match", [
    (48485, smooth_steps_response(10), None, "whole spectrum.*dense limit of 4000.*--eigenpairs"),
    (48485, expression_response("exp(-i)"), None, "whole spectrum.*eigenpairs.*in lam alone"),
    (48485, lowpass_response(0.5), None, "limited to 1500"),
    (500, lowpass_response(501), None, "501 coefficients but the mesh has 500"),
    (500, heat_response(1.0), 600, "1..500"),
])
def test_plan_refuses_clearly(n, response, k, match):
    with pytest.raises(ParameterError, match=match):
        plan_eigenpairs(n, response, k)


def test_filter_spectrum_returns_the_basis_coefficients(sphere_tutte):
    # 25 = 1 + 3 + 5 + 7 + 9 ends a cluster of the sphere's spectrum, so the
    # coefficients' energy does not depend on the solver's choice inside clusters.
    V, F, basis = sphere_tutte
    lam, coefficients, gains = filter_spectrum(V, F, lowpass_response(25))
    assert np.allclose(lam, basis.eigenvalues[:25], atol=1e-12)
    assert np.array_equal(gains, np.ones(25))
    assert np.isclose((coefficients ** 2).sum(), (basis.coefficients(V)[:25] ** 2).sum(), rtol=1e-10)


# --- filters of the operator, without eigenpairs (Chebyshev) ----------------------------

# What the polynomial path promises in positions: gains within CHEBYSHEV_TOLERANCE·max|f|, hence positions
# within that much of |X - c| in the M-norm; 1e-9 of the largest coordinate leaves room for the max-norm.
POLYNOMIAL_AGREEMENT = 1e-9


@pytest.mark.parametrize("response", [
    heat_response(5.0), smooth_steps_response(10), expression_response("1/(1 + 5*lam)"),
    expression_response("exp(-lam) * cos(3*lam) + 0.1"),
], ids=["heat", "smooth-steps", "implicit", "expression"])
def test_polynomial_filter_matches_the_dense_spectral_filter(spot, spot_tutte, response):
    V, F = spot
    result = filter_mesh(V, F, response, "tutte")
    assert result.solver == "chebyshev" and result.eigenpairs == 0
    assert result.fit.error <= CHEBYSHEV_TOLERANCE
    assert relative(result.vertices, apply_response(spot_tutte, V, response)) < POLYNOMIAL_AGREEMENT


@pytest.mark.parametrize("laplacian, t", [("cotangent", 2e-3), ("kirchhoff", 0.5)])
def test_polynomial_filter_handles_the_mass_matrix(laplacian, t):
    V, F = noisy_sphere(2)
    exact = apply_response(spectral_basis(V, F, laplacian), V, heat_response(t))
    assert relative(spectral_filter(V, F, heat_response(t), laplacian), exact) < POLYNOMIAL_AGREEMENT


def test_heat_on_a_mesh_above_the_dense_limit_is_scipys_expm_multiply():
    # The README's Python example on cheburashka (6,669 vertices, above the dense limit of 4,000):
    # exp(-t M^-1 L) X, computed by scipy's Al-Mohy-Higham Taylor method, is the peer.
    from scipy.sparse.linalg import expm_multiply

    import spectralc

    mesh = mesh_io.read(SAMPLES / "cheburashka.obj")
    V, F = mesh.vertices, mesh.faces
    for laplacian, t in (("tutte", 5.0), ("cotangent", 0.05 * mean_edge_length(V, F) ** 2)):
        L, mass = operator_pair(laplacian, V, F)
        peer = expm_multiply(-t * (sp.diags(1 / mass) @ L).tocsr(), V)
        ours = spectralc.filter(V, F, heat_response(t), laplacian=laplacian)
        assert relative(ours, peer) < POLYNOMIAL_AGREEMENT, laplacian


def test_smooth_steps_above_the_dense_limit_are_the_steps_themselves(spot):
    V, F = spot
    result = filter_mesh(V, F, smooth_steps_response(25), "tutte", dense_limit=100)
    assert result.solver == "chebyshev"
    assert relative(result.vertices, laplacian_smooth(V, F, iterations=25, lam=0.5)) < POLYNOMIAL_AGREEMENT


def test_polynomial_implicit_step_matches_trimesh_implicit_integration():
    # trimesh's implicit Laplacian solves (I + lamb (I - D^-1 W)) X' = X: the response 1/(1 + lamb lam)
    # of the Tutte operator. On a closed mesh both build the same operator.
    V, F = noisy_sphere(3)
    peer = trimesh.Trimesh(V.copy(), F, process=False)
    trimesh.smoothing.filter_laplacian(peer, lamb=5.0, iterations=1, implicit_time_integration=True,
                                       volume_constraint=False)
    ours = filter_mesh(V, F, expression_response("1/(1 + 5*lam)"), "tutte", dense_limit=100)
    assert ours.solver == "chebyshev"
    assert relative(ours.vertices, peer.vertices) < POLYNOMIAL_AGREEMENT


def test_chebyshev_fit_bound_holds_off_the_check_grid():
    f = lambda lam: np.exp(-3 * lam) / (1 + lam)
    fit = chebyshev_fit(f, 7.0)
    lam = np.random.default_rng(0).uniform(0, 7.0, 200_000)
    error = np.abs(np.polynomial.chebyshev.chebval(lam * 2 / 7.0 - 1, fit.coefficients) - f(lam)).max()
    assert error <= 1.01 * fit.error <= 1.01 * CHEBYSHEV_TOLERANCE
    assert chebyshev_fit(lambda lam: (lam < 1).astype(float), 2.0) is None  # a step is not a polynomial
    with np.errstate(divide="ignore"):
        assert chebyshev_fit(lambda lam: 1 / (lam - 1), 2.0) is None  # nor is a pole


def test_polynomial_filter_keeps_its_accuracy_far_from_the_origin(spot, spot_tutte):
    V, F = spot
    far = V + 1e4
    ours = filter_mesh(far, F, heat_response(5.0), "tutte").vertices - 1e4
    assert relative(ours, apply_response(spot_tutte, V, heat_response(5.0))) < POLYNOMIAL_AGREEMENT


@pytest.mark.parametrize("response, match", [
    (expression_response("lam < 0.1"), "not within 1e-10 of a polynomial.*--eigenpairs"),
    (expression_response("(i <= 10) * 1.0"), "whole spectrum.*in lam alone"),
])
def test_large_mesh_filters_that_need_the_spectrum_are_refused_clearly(spot, response, match):
    with pytest.raises(ParameterError, match=match):
        filter_mesh(*spot, response, "tutte", dense_limit=100)


def test_non_polynomial_response_falls_back_to_the_dense_basis_on_small_meshes(sphere_tutte):
    V, F, basis = sphere_tutte
    response = expression_response("lam < 0.1")
    result = filter_mesh(V, F, response, "tutte")
    assert result.solver == "dense"
    assert np.array_equal(result.vertices, apply_response(basis, V, response))


# --- command line -------------------------------------------------------------------

@pytest.fixture()
def run():
    from click.testing import CliRunner

    from spectralc.cli import main

    def invoke(*args):
        return CliRunner().invoke(main, [str(a) for a in args])

    return invoke


@pytest.fixture()
def sphere_file(tmp_path):
    V, F = noisy_sphere(2)
    path = tmp_path / "sphere.off"
    mesh_io.write(path, V, F)
    return path, V, F


def test_cli_filter_smooth_steps_equals_cli_smooth(run, sphere_file, tmp_path):
    path, V, F = sphere_file
    assert run("smooth", path, "-o", tmp_path / "s.ply", "--method", "laplacian", "-n", 10, "-q").exit_code == 0
    result = run("filter", path, "-o", tmp_path / "f.ply", "--smooth-steps", 10, "--laplacian", "tutte", "-v")
    assert result.exit_code == 0, result.output
    assert "Chebyshev polynomial of degree 10" in result.stderr and "stages: read" in result.stderr
    smoothed = mesh_io.read(tmp_path / "s.ply", merge=False).vertices
    assert relative(mesh_io.read(tmp_path / "f.ply", merge=False).vertices, smoothed) < 1e-9


def test_cli_filter_plot_and_json(run, sphere_file, tmp_path):
    path, V, F = sphere_file
    png = tmp_path / "spectrum.png"
    result = run("filter", path, "-o", tmp_path / "f.obj", "--enhance", 2, "--band", "10:40", "--plot", png, "--json")
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert '"solver": "dense"' in result.stdout
    out = mesh_io.read(tmp_path / "f.obj", merge=False).vertices
    assert relative(out, spectral_filter(V, F, enhance_response(2, (10, 40)))) < 1e-9


def test_cli_filter_plot_of_a_polynomial_filter_is_the_filter_spectrum(run, sphere_file, tmp_path):
    import json

    path, V, F = sphere_file
    png = tmp_path / "heat.png"
    result = run("filter", path, "-o", tmp_path / "h.obj", "--heat", 5, "--plot", png, "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["solver"] == "chebyshev" and report["gain_error"] <= CHEBYSHEV_TOLERANCE
    assert report["eigenpairs"] == 0 and report["stages"]["plot"] > 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # An eigenpair filter reports the same keys, the polynomial's as null.
    result = run("filter", path, "-o", tmp_path / "l.obj", "--lowpass", 20, "--json")
    lowpass = json.loads(result.stdout)
    assert sorted(lowpass) == sorted(report) and lowpass["polynomial_degree"] is None
    assert lowpass["solver"] == "dense" and lowpass["eigenpairs"] == 20 and lowpass["stages"]["plot"] is None


def test_cli_filter_heat_on_a_mesh_above_the_dense_limit(run, tmp_path):
    # The README's `filter ... --heat 5` refused every mesh above 4,000 vertices (issue 9).
    out = tmp_path / "heat.ply"
    result = run("filter", SAMPLES / "cheburashka.obj", "-o", out, "--heat", 5)
    assert result.exit_code == 0, result.output
    mesh = mesh_io.read(SAMPLES / "cheburashka.obj")
    expected = spectral_filter(mesh.vertices, mesh.faces, heat_response(5.0))
    assert relative(mesh_io.read(out, merge=False).vertices, expected) < 1e-6  # PLY floats


@pytest.mark.parametrize("args, message", [
    (["--lowpass", "5000"], "5000 coefficients but the mesh has 162"),
    (["--lowpass", "abc"], "count"),
    (["--response", "exp(-lam"], "cannot parse"),
    (["--response", "os.system('true')"], "cannot use"),
    (["--enhance", "2"], "go together"),
    (["--heat", "1", "--lowpass", "10"], "exactly one"),
    ([], "exactly one"),
    (["--smooth-steps", "-1"], "non-negative"),
])
def test_cli_filter_bad_parameters_are_one_line_errors(run, sphere_file, tmp_path, args, message):
    result = run("filter", sphere_file[0], "-o", tmp_path / "o.obj", *args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("spectralc: error:") and message in lines[0]
    assert not (tmp_path / "o.obj").exists()
