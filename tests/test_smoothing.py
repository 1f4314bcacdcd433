"""Smoothing: the chapter's definitions, stability checks, and agreement with trimesh and pymeshlab."""

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

from spectralc import mesh_io
from spectralc.errors import ParameterError
from spectralc.laplacian import degrees
from spectralc.quiet import native_stdout_to_stderr
from spectralc.smoothing import (
    DEFAULT_ITERATIONS,
    METHODS,
    boundary_vertices,
    implicit_fairing,
    laplacian_smooth,
    mean_edge_length,
    smooth,
    taubin_smooth,
    umbrella_operator,
)

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
# The shared benchmark meshes, next to the checkout; tests that use them skip without them.
SHARED = Path(os.environ.get("SPECTRALC_SHARED_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))


def sphere(subdivisions):
    s = trimesh.creation.icosphere(subdivisions)
    return np.asarray(s.vertices), np.asarray(s.faces)


def torus(major, minor):
    t = trimesh.creation.torus(1.0, 0.35, major_sections=major, minor_sections=minor)
    return np.asarray(t.vertices), np.asarray(t.faces)


def grid(nx, ny, noise=0.0):
    """An open planar grid of nx × ny vertices at integer positions, z jittered by ``noise``."""
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="ij")
    z = noise * np.random.default_rng(0).standard_normal(x.size)
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    F = np.concatenate([np.stack([a, a + ny, a + ny + 1], 1), np.stack([a, a + ny + 1, a + 1], 1)])
    return np.stack([x.ravel(), y.ravel(), z], axis=1), F


def noisy(V, F, sigma, seed=2):
    return V + sigma * np.random.default_rng(seed).standard_normal(V.shape), F


def read_sample(name):
    mesh = mesh_io.read(SAMPLES / name)
    return mesh.vertices, mesh.faces


def diagonal(V):
    return float(np.linalg.norm(np.ptp(V, axis=0)))


def neighbour_centroids(V, F):
    """Centroid of each vertex's neighbours, straight from trimesh's adjacency lists (a loop, but independent)."""
    neighbours = trimesh.Trimesh(V, F, process=False).vertex_neighbors
    return np.array([V[list(nb)].mean(axis=0) for nb in neighbours])


@pytest.fixture(scope="module")
def closed():
    """A closed mesh with no boundary, where all peers agree on the uniform Laplacian."""
    return noisy(*sphere(3), sigma=0.02)


@pytest.fixture(scope="module")
def open_mesh():
    """A noisy sphere with a cap cut off: manifold, consistently wound, one boundary loop."""
    V, F = noisy(*sphere(3), sigma=0.02)
    F = F[V[F].mean(axis=1)[:, 2] < 0.6]
    used, F = np.unique(F, return_inverse=True)
    return V[used], F.reshape(-1, 3)


# --- definitions ----------------------------------------------------------------

def test_one_step_moves_each_vertex_by_lambda_times_delta():
    V, F = read_sample("suzanne.obj")  # open, and with a non-manifold edge
    delta = neighbour_centroids(V, F) - V  # eqs. 2 and 11
    for lam in (0.5, 0.3, 1.0):
        assert np.allclose(laplacian_smooth(V, F, iterations=1, lam=lam), V + lam * delta, atol=1e-12)


def test_cotangent_weights_step_is_the_weighted_centroid():
    V, F = noisy(*torus(12, 8), sigma=0.01)
    U = umbrella_operator(V, F, "cotangent")
    # The rows of U are the normalised weights: zero sum, unit diagonal.
    assert np.allclose(U @ np.ones(len(V)), 0, atol=1e-12)
    assert np.allclose(U.diagonal(), 1)
    one = laplacian_smooth(V, F, iterations=1, lam=0.5, weights="cotangent")
    assert np.allclose(one, V - 0.5 * (U @ V), atol=1e-14)
    assert not np.allclose(one, laplacian_smooth(V, F, iterations=1, lam=0.5), atol=1e-6)


def test_boundary_vertices_of_a_grid_are_its_border():
    V, F = grid(7, 5)
    x, y = V[:, 0], V[:, 1]
    expected = (x == 0) | (x == 6) | (y == 0) | (y == 4)
    assert np.array_equal(boundary_vertices(F, len(V)), expected)
    Vs, Fs = sphere(1)
    assert not boundary_vertices(Fs, len(Vs)).any()


@pytest.mark.parametrize("method", ["laplacian", "taubin", "implicit"])
def test_fix_boundary_keeps_the_border_and_moves_the_rest(method):
    V, F = grid(10, 10, noise=0.1)
    out = smooth(V, F, method=method, iterations=5, time=0.5, fix_boundary=True)
    border = boundary_vertices(F, len(V))
    assert np.array_equal(out[border], V[border])
    assert np.abs(out[~border] - V[~border]).max() > 1e-3


def test_zero_iterations_is_the_identity(open_mesh):
    V, F = open_mesh
    for method in ("laplacian", "taubin", "implicit"):
        assert np.array_equal(smooth(V, F, method=method, iterations=0), V)


def test_laplacian_smoothing_shrinks_and_taubin_does_not(closed):
    V, F = closed
    radius = lambda X: np.linalg.norm(X - X.mean(axis=0), axis=1).mean()
    r0 = radius(V)
    shrink = r0 - radius(laplacian_smooth(V, F, iterations=20))
    assert shrink > 0.03 * r0
    taubin = taubin_smooth(V, F, iterations=20)
    assert abs(radius(taubin) - r0) < 0.2 * shrink
    # ... while still removing the noise: the spread of radii drops.
    spread = lambda X: np.linalg.norm(X, axis=1).std()
    assert spread(taubin) < 0.5 * spread(V)


def test_implicit_fairing_solves_the_backward_euler_system(closed):
    from spectralc.laplacian import cotangent_laplacian, mass_matrix

    V, F = closed
    time = 0.5
    out = implicit_fairing(V, F, time=time, iterations=1)
    # The time is in mean squared edge lengths.
    A = mass_matrix(V, F) + time * mean_edge_length(V, F) ** 2 * cotangent_laplacian(V, F)
    assert np.abs(A @ out - mass_matrix(V, F) @ V).max() < 1e-12
    rebuilt = implicit_fairing(V, F, time=time, iterations=3, rebuild=True)
    fixed = implicit_fairing(V, F, time=time, iterations=3)
    assert 1e-9 < np.abs(rebuilt - fixed).max() < 1e-2 * diagonal(V)


def test_mean_edge_length_counts_each_edge_once():
    V, F = grid(4, 3)  # unit squares cut by diagonals: 17 unit edges and 6 diagonals
    assert np.isclose(mean_edge_length(V, F), (17 + 6 * np.sqrt(2)) / 23)


def test_implicit_fairing_is_scale_free(closed):
    # The time is in squared edge lengths, so scaling the mesh scales the result and nothing else.
    V, F = closed
    for scale in (1e-3, 250.0):
        assert np.abs(implicit_fairing(scale * V, F) - scale * implicit_fairing(V, F)).max() < 1e-9 * scale


# --- gentle defaults (issue 9: the old implicit default left 28 % of spot's volume) -----

def volume(V, F):
    """Enclosed volume of a closed mesh (divergence theorem)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def shrinkage(V, F, X, closed_mesh):
    """(Relative loss of the bbox diagonal, relative loss of volume or None for an open mesh)."""
    lost_volume = 1 - volume(X, F) / volume(V, F) if closed_mesh else None
    return 1 - diagonal(X) / diagonal(V), lost_volume


# What "gentle" means here: the defaults keep the diagonal within 3 % and a closed mesh's volume within 5 %.
MAX_DIAGONAL_LOSS, MAX_VOLUME_LOSS = 0.03, 0.05


@pytest.mark.parametrize("name", ["spot.obj", "fandisk.obj", "cheburashka.obj"])
@pytest.mark.parametrize("method", METHODS)
def test_every_method_default_is_gentle(name, method):
    V, F = read_sample(name)  # closed, 2,930 to 6,669 vertices
    lost_diagonal, lost_volume = shrinkage(V, F, smooth(V, F, method=method), closed_mesh=True)
    assert abs(lost_diagonal) < MAX_DIAGONAL_LOSS and abs(lost_volume) < MAX_VOLUME_LOSS


def test_default_method_is_gentle_on_a_small_open_mesh():
    # Suzanne has 505 vertices in 4 open pieces: explicit and implicit diffusion round its low-poly
    # ears off (3 Laplacian steps: 8.7 % of the diagonal), Taubin's pairs, the default, do not.
    V, F = read_sample("suzanne.obj")
    lost_diagonal, _ = shrinkage(V, F, smooth(V, F), closed_mesh=False)
    assert abs(lost_diagonal) < MAX_DIAGONAL_LOSS


def meshlab_default_smoothing(V, F):
    """MeshLab's default Laplacian smoothing: 3 steps, cotangent weights."""
    return meshlab(V, F, "apply_coord_laplacian_smoothing")


@pytest.mark.parametrize("name", ["spot.obj", "fandisk.obj", "cheburashka.obj"])
def test_defaults_lose_no_more_volume_than_meshlab_default_smoothing(name):
    V, F = read_sample(name)
    _, peer = shrinkage(V, F, meshlab_default_smoothing(V, F), closed_mesh=True)
    assert peer > 0.01  # the peer does shrink these meshes, so the comparison means something
    for method in METHODS:
        _, ours = shrinkage(V, F, smooth(V, F, method=method), closed_mesh=True)
        assert ours <= peer, method


@pytest.mark.parametrize("name, closed_mesh", [("horse.ply", True), ("stanford-bunny.obj", False)])
def test_defaults_are_gentle_on_the_shared_scans(name, closed_mesh):
    if not (SHARED / name).exists():
        pytest.skip(f"{SHARED / name} is not here (benchmark meshes)")
    mesh = mesh_io.read(SHARED / name)
    V, F = mesh.vertices, mesh.faces
    for method in METHODS:
        lost_diagonal, lost_volume = shrinkage(V, F, smooth(V, F, method=method), closed_mesh)
        assert abs(lost_diagonal) < MAX_DIAGONAL_LOSS, method
        assert lost_volume is None or abs(lost_volume) < MAX_VOLUME_LOSS, method


def test_per_method_default_iterations():
    V, F = read_sample("spot.obj")
    for method, m in DEFAULT_ITERATIONS.items():
        assert np.array_equal(smooth(V, F, method=method), smooth(V, F, method=method, iterations=m))
    assert np.array_equal(smooth(V, F), taubin_smooth(V, F, iterations=DEFAULT_ITERATIONS["taubin"]))


# --- bad parameters -----------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [
    {"iterations": -1}, {"iterations": 2.5}, {"lam": 0.0}, {"lam": 1.5}, {"lam": -0.5},
    {"lam": float("nan")}, {"weights": "fancy"}, {"method": "bilateral"},
    {"method": "taubin", "mu": 0.5}, {"method": "taubin", "lam": 1.0, "mu": -1.0},
    {"method": "implicit", "time": -1.0},
])
def test_bad_parameters_raise_parameter_error(closed, kwargs):
    with pytest.raises(ParameterError):
        smooth(*closed, **kwargs)


# --- peers: trimesh -------------------------------------------------------------------

def test_matches_trimesh_filter_laplacian_on_a_closed_mesh(closed):
    V, F = closed
    peer = trimesh.Trimesh(V.copy(), F, process=False)
    trimesh.smoothing.filter_laplacian(peer, lamb=0.5, iterations=10, volume_constraint=False)
    ours = laplacian_smooth(V, F, iterations=10, lam=0.5)
    assert np.abs(ours - peer.vertices).max() < 1e-6 * diagonal(V)


def test_matches_trimesh_filter_taubin_counting_single_steps(closed):
    # trimesh alternates lambda and mu step by step and takes nu = -mu > 0,
    # so its iterations=20 are our 10 lambda|mu pairs.
    V, F = closed
    peer = trimesh.Trimesh(V.copy(), F, process=False)
    trimesh.smoothing.filter_taubin(peer, lamb=0.5, nu=0.53, iterations=20)
    ours = taubin_smooth(V, F, iterations=10, lam=0.5, mu=-0.53)
    assert np.abs(ours - peer.vertices).max() < 1e-6 * diagonal(V)


def test_trimesh_differs_only_at_the_boundary_of_an_open_mesh(open_mesh):
    # trimesh builds its operator from directed half-edges, so a boundary vertex
    # misses the boundary neighbour whose half-edge points into it; interior
    # vertices see every neighbour both ways and agree with us exactly.
    V, F = open_mesh
    peer = trimesh.Trimesh(V.copy(), F, process=False)
    trimesh.smoothing.filter_laplacian(peer, lamb=0.5, iterations=1, volume_constraint=False)
    ours = laplacian_smooth(V, F, iterations=1)
    border = boundary_vertices(F, len(V))
    assert border.sum() > 10
    gap = np.linalg.norm(ours - peer.vertices, axis=1)
    assert gap[~border].max() < 1e-12 * diagonal(V)
    assert np.all(gap[border] > 1e-9 * diagonal(V))


# --- peers: pymeshlab ----------------------------------------------------------------

def meshlab(V, F, filter_name, **params):
    import pymeshlab

    with native_stdout_to_stderr():
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F))
        getattr(ms, filter_name)(**params)
        return ms.current_mesh().vertex_matrix()


def meshlab_step(F, n):
    """MeshLab's Laplacian moves v to (v + Σ neighbours counted once per incident face) / (count + 1).

    On a closed mesh every edge has two faces, so that is v + 2d/(2d+1)·δ(v):
    our step with a per-vertex λ = 2d/(2d+1).
    """
    d = degrees(F, n)
    return 2 * d / (2 * d + 1)


def test_matches_pymeshlab_laplacian_with_meshlab_step(closed):
    V, F = closed
    peer = meshlab(V, F, "apply_coord_laplacian_smoothing", stepsmoothnum=10, cotangentweight=False)
    ours = laplacian_smooth(V, F, iterations=10, lam=meshlab_step(F, len(V)))
    assert np.abs(ours - peer).max() < 1e-6 * diagonal(V)
    # And the step really is MeshLab's, not the chapter's 1/2.
    assert np.abs(laplacian_smooth(V, F, iterations=10) - peer).max() > 1e-3 * diagonal(V)


def test_matches_pymeshlab_taubin(closed):
    V, F = closed
    peer = meshlab(V, F, "apply_coord_taubin_smoothing", lambda_=0.5, mu=-0.53, stepsmoothnum=10)
    ours = taubin_smooth(V, F, iterations=10, lam=0.5, mu=-0.53)
    assert np.abs(ours - peer).max() < 1e-6 * diagonal(V)


def test_pymeshlab_differs_only_at_the_boundary_of_an_open_mesh(open_mesh):
    # MeshLab averages a boundary vertex with its boundary neighbours only;
    # interior vertices (all of whose edges have two faces) match our step.
    V, F = open_mesh
    peer = meshlab(V, F, "apply_coord_laplacian_smoothing", stepsmoothnum=1, cotangentweight=False)
    ours = laplacian_smooth(V, F, iterations=1, lam=meshlab_step(F, len(V)))
    border = boundary_vertices(F, len(V))
    gap = np.linalg.norm(ours - peer, axis=1)
    assert gap[~border].max() < 1e-12 * diagonal(V)
    assert np.median(gap[border]) > 1e-6 * diagonal(V)


# --- command line -------------------------------------------------------------------

@pytest.fixture()
def run():
    from click.testing import CliRunner

    from spectralc.cli import main

    def invoke(*args, stdin=None):
        return CliRunner().invoke(main, [str(a) for a in args], input=stdin)

    return invoke


@pytest.fixture()
def off_file(tmp_path, closed):
    path = tmp_path / "in.off"
    mesh_io.write(path, *closed)
    return path


def test_cli_smooth_writes_what_the_api_returns(run, off_file, tmp_path, closed):
    out = tmp_path / "out.ply"
    result = run("smooth", off_file, "-o", out, "--method", "taubin", "-n", 7, "--json")
    assert result.exit_code == 0, result.output
    assert '"method": "taubin"' in result.stdout
    assert "taubin, 7 iterations" in result.stderr
    written = mesh_io.read(out, merge=False)
    assert np.array_equal(written.vertices, taubin_smooth(*closed, iterations=7))
    assert np.array_equal(written.faces, closed[1])


def test_cli_smooth_stdin_to_stdout(run, off_file, closed):
    result = run("smooth", "-", "--format", "off", "-o", "-", "--output-format", "obj", "-q",
                 stdin=off_file.read_bytes())
    assert result.exit_code == 0 and result.stderr == ""
    mesh = mesh_io.read(result.stdout_bytes, file_type="obj", merge=False)
    assert np.abs(mesh.vertices - taubin_smooth(*closed)).max() < 1e-15  # the default method


def test_cli_smooth_old_short_flag_still_works_with_a_warning(run, off_file, tmp_path, closed):
    result = run("smooth", off_file, "-o", tmp_path / "m.ply", "--method", "laplacian", "-m", 4)
    assert result.exit_code == 0, result.output
    assert "-m is deprecated" in result.stderr and "4 iterations" in result.stderr
    written = mesh_io.read(tmp_path / "m.ply", merge=False).vertices
    assert np.array_equal(written, laplacian_smooth(*closed, iterations=4))
    assert run("smooth", off_file, "-o", tmp_path / "x.ply", "-m", 4, "-n", 4).exit_code == 2


def test_cli_smooth_verbose_prints_stages_and_implicit_reports_its_time(run, off_file, tmp_path):
    result = run("smooth", off_file, "-o", tmp_path / "i.ply", "--method", "implicit", "-v")
    assert result.exit_code == 0, result.output
    assert "implicit, 1 iterations (t=0.5 mean squared edge lengths" in result.stderr
    assert "stages: read" in result.stderr and "smooth" in result.stderr.splitlines()[-1]


def test_cli_smooth_json_has_the_same_keys_for_every_method(run, off_file, tmp_path):
    import json

    reports = {}
    for method in METHODS:
        result = run("smooth", off_file, "-o", tmp_path / f"{method}.ply", "--method", method, "--json", "-q")
        assert result.exit_code == 0, result.output
        reports[method] = json.loads(result.stdout)
    assert len({tuple(sorted(r)) for r in reports.values()}) == 1
    assert reports["implicit"]["time"] == 0.5 and reports["implicit"]["lambda"] is None
    assert reports["taubin"]["time"] is None and reports["taubin"]["mu"] == -0.53
    assert reports["laplacian"]["mu"] is None and reports["laplacian"]["iterations"] == DEFAULT_ITERATIONS["laplacian"]
    assert set(reports["taubin"]["stages"]) == {"read", "smooth", "write"}


def test_cli_smooth_refuses_to_overwrite_without_force(run, off_file, tmp_path):
    out = tmp_path / "out.obj"
    out.write_text("keep me")
    assert run("smooth", off_file, "-o", out).exit_code == 2
    assert out.read_text() == "keep me"
    assert run("smooth", off_file, "-o", out, "--force").exit_code == 0


@pytest.mark.parametrize("args, message", [
    (["--iterations", "-3"], "non-negative"),
    (["--lambda", "1.5"], "stable"),
    (["--method", "taubin", "--mu", "0.3"], "lambda > 0 > mu"),
    (["--method", "implicit", "--time", "-1"], "time"),
])
def test_cli_smooth_bad_parameters_are_one_line_errors(run, off_file, tmp_path, args, message):
    result = run("smooth", off_file, "-o", tmp_path / "o.obj", *args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("spectralc: error:") and message in lines[0]
    assert not (tmp_path / "o.obj").exists()
