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
    apply_response,
    enhance_response,
    expression_response,
    filter_spectrum,
    heat_response,
    lowpass_response,
    plan_eigenpairs,
    smooth_steps_response,
    spectral_basis,
    spectral_filter,
)
from spectralc.laplacian import tutte_laplacian
from spectralc.smoothing import implicit_fairing, laplacian_smooth, taubin_smooth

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
    t, m = 0.01, 3
    response = expression_response(f"(1 + {t}*lam)**-{m}")
    assert relative(apply_response(basis, V, response), implicit_fairing(V, F, time=t, iterations=m)) < 1e-9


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
    (48485, smooth_steps_response(10), None, "whole spectrum.*dense limit of 4000.*smooth"),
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
    assert run("smooth", path, "-o", tmp_path / "s.ply", "--iterations", 10, "-q").exit_code == 0
    result = run("filter", path, "-o", tmp_path / "f.ply", "--smooth-steps", 10, "--laplacian", "tutte")
    assert result.exit_code == 0, result.output
    assert "dense LAPACK" in result.stderr and f"{len(V)} of {len(V)} eigenpairs" in result.stderr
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
