"""The surface error metric (spectralc.metrics) and ``spectralc compare``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from spectralc import mesh_io, metrics
from spectralc.cli import main, schema
from spectralc.errors import ParameterError

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


@pytest.fixture(scope="module")
def sphere():
    ico = trimesh.creation.icosphere(subdivisions=5)  # 10,242 vertices, edge ~0.03
    return np.asarray(ico.vertices, dtype=np.float64), np.asarray(ico.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def spot():
    mesh = mesh_io.read(SAMPLES / "spot.obj")
    return mesh.vertices, mesh.faces


def noisy(V, scale, seed=1):
    return V + np.random.default_rng(seed).normal(size=V.shape) * scale


def test_identical_meshes_have_zero_error(spot):
    V, F = spot
    err = metrics.surface_error(V, F, V, F)
    # Closest-point queries on the very triangles the samples lie on: round-off only.
    assert err["rms"] < 1e-10
    assert err["mean"] < 1e-10
    assert err["max"] < 1e-7
    assert err["vertex_rms"] == 0.0
    assert err["samples"] == 60000


def test_concentric_spheres_distance_is_the_radius_offset(sphere):
    V, F = sphere
    eps = 1e-2
    err = metrics.surface_error(V, F, (1.0 + eps) * V, F)
    diag = metrics.bbox_diagonal(V)
    assert err["diag"] == pytest.approx(diag)
    # The flat triangles sit slightly inside the sphere (sagitta ~1e-4), so
    # plane-to-plane distances are eps times 1 - O(1e-4).
    assert err["rms"] == pytest.approx(eps / diag, rel=0.02)
    assert err["mean"] == pytest.approx(eps / diag, rel=0.02)
    assert err["max"] == pytest.approx(eps / diag, rel=0.02)
    assert err["vertex_rms"] == pytest.approx(eps / diag, rel=1e-9)


def test_absolute_error_is_symmetric_in_its_arguments(spot):
    V, F = spot
    W = noisy(V, 1e-3 * metrics.bbox_diagonal(V))
    ab = metrics.surface_error(V, F, W, F, samplenum=20000)
    ba = metrics.surface_error(W, F, V, F, samplenum=20000)
    # Same seed: the two runs measure the same sample sets, directions swapped.
    assert ab["rms_abs"] == pytest.approx(ba["rms_abs"], rel=1e-12)
    assert ab["max_abs"] == ba["max_abs"]
    assert ab["ref_to_test"] == ba["test_to_ref"]
    assert ab["rms"] * ab["diag"] == pytest.approx(ba["rms"] * ba["diag"], rel=1e-12)


def test_repeated_calls_give_identical_results(spot):
    V, F = spot
    W = noisy(V, 1e-3)
    assert metrics.surface_error(V, F, W, F, samplenum=5000) == \
        metrics.surface_error(V, F, W, F, samplenum=5000)


def test_matches_pymeshlab_own_face_sampling(spot):
    """Our seeded samples agree with pymeshlab's Monte Carlo sampler and its max."""
    import pymeshlab

    V, F = spot
    diag = metrics.bbox_diagonal(V)
    W = noisy(V, 5e-4 * diag)
    err = metrics.surface_error(V, F, W, F)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F))
    ms.add_mesh(pymeshlab.Mesh(W, F))
    common = dict(samplenum=60000, maxdist=pymeshlab.PureValue(diag))
    faces_only = dict(samplevert=False, sampleface=True)
    everything = dict(samplevert=True, sampleedge=True, sampleface=True)
    rms = [ms.get_hausdorff_distance(sampledmesh=a, targetmesh=b, **common, **faces_only)["RMS"]
           for a, b in ((0, 1), (1, 0))]
    peak = [ms.get_hausdorff_distance(sampledmesh=a, targetmesh=b, **common, **everything)["max"]
            for a, b in ((0, 1), (1, 0))]
    assert err["rms"] == pytest.approx(np.sqrt(np.mean(np.square(rms))) / diag, rel=0.03)
    # The max sits on a vertex or an edge, which both samplers cover alike.
    assert err["max"] == pytest.approx(max(peak) / diag, rel=0.05)


def test_face_samples_are_area_uniform():
    # Two triangles, areas 1/2 and 3: a seventh of the samples on the first.
    V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 0], [0, 3, 0]])
    F = np.array([[0, 1, 2], [1, 3, 4]])
    P = metrics.face_samples(V, F, 40000)
    on_first = np.count_nonzero(P[:, 0] + P[:, 1] <= 1 + 1e-12)
    assert on_first / len(P) == pytest.approx(1 / 7, abs=0.01)
    assert np.allclose(P[:, 2], 0.0)


def test_edge_samples_lie_on_edges_evenly():
    V = np.array([[0., 0, 0], [2, 0, 0], [0, 1, 0]])
    P = metrics.edge_samples(V, np.array([[0, 1, 2]]), 100)
    assert len(P) == 100
    # Every sample lies on one of the three edges (x = 0, y = 0 or x/2 + y = 1).
    on_an_edge = np.isclose(P[:, 0], 0) | np.isclose(P[:, 1], 0) | np.isclose(P[:, 0] / 2 + P[:, 1], 1)
    assert on_an_edge.all()
    on_x = P[np.isclose(P[:, 1], 0.0)]
    # The edge of length 2 gets twice the samples of the edge of length 1.
    on_y = P[np.isclose(P[:, 0], 0.0)]
    assert len(on_x) == pytest.approx(2 * len(on_y), abs=2)


def test_vertex_rms_needs_the_same_correspondence(spot):
    V, F = spot
    err = metrics.surface_error(V, F, V, F[:, ::-1].copy(), samplenum=2000)
    assert err["vertex_rms"] is None


def test_nothing_reaches_stdout(spot, capfd):
    V, F = spot
    metrics.surface_error(V, F, noisy(V, 1e-3), F, samplenum=2000)
    out, _ = capfd.readouterr()
    assert out == ""


def test_bad_sample_count_is_a_parameter_error(spot):
    V, F = spot
    with pytest.raises(ParameterError):
        metrics.surface_error(V, F, V, F, samplenum=0)


def test_compare_json_matches_the_api(spot, tmp_path):
    V, F = spot
    W = noisy(V, 1e-3)
    path = tmp_path / "noisy.ply"
    mesh_io.write(path, W, F)
    result = CliRunner().invoke(main, ["compare", str(SAMPLES / "spot.obj"), str(path),
                                       "--json", "--samples", "5000"])
    assert result.exit_code == 0, result.output
    reported = json.loads(result.stdout)
    again = mesh_io.read(path)
    expected = metrics.surface_error(V, F, again.vertices, again.faces, samplenum=5000)
    # Same meshes, same seed: the same numbers, exactly (JSON round-trips floats).
    assert reported["error"] == json.loads(json.dumps(schema.surface_error(expected)))


def test_compare_table_lists_all_figures(spot):
    result = CliRunner().invoke(main, ["compare", str(SAMPLES / "spot.obj"),
                                       str(SAMPLES / "spot.obj"), "--samples", "2000"])
    assert result.exit_code == 0
    first_words = [line.split()[0] for line in result.stdout.splitlines()[1:]]
    assert {"rms", "mean", "max", "bbox", "samples"} <= set(first_words)
    assert result.stderr == ""


def test_compare_missing_file_is_one_line_exit_2(tmp_path):
    result = CliRunner().invoke(main, ["compare", str(SAMPLES / "spot.obj"),
                                       str(tmp_path / "missing.obj")])
    assert result.exit_code == 2
    assert result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1
    assert "missing.obj" in result.stderr


# --- meshes that do not line up (issue 9, item 3) ------------------------------------------------

def _nearest_point_rms(P, V, F):
    """Independent reference: RMS distance from P to a dense point sampling of (V, F)."""
    from scipy.spatial import cKDTree

    dense = np.concatenate([V, metrics.face_samples(V, F, 400000, seed=7)])
    return float(np.sqrt(np.mean(cKDTree(dense).query(P)[0] ** 2)))


@pytest.mark.parametrize("placement", ["scaled x10", "disjoint"])
def test_far_apart_meshes_are_measured_from_nearest_points(spot, placement):
    V, F = spot
    diag = metrics.bbox_diagonal(V)
    W = 10.0 * V if placement == "scaled x10" else V + [3.0 * diag, 0.0, 0.0]
    err = metrics.surface_error(V, F, W, F, samplenum=20000)
    assert err["far_apart"] and err["far_fraction"] == pytest.approx(1.0)
    forward = _nearest_point_rms(metrics.face_samples(V, F, 5000, seed=3), W, F)
    backward = _nearest_point_rms(metrics.face_samples(W, F, 5000, seed=3), V, F)
    # Far distances are nearest-point distances (FAR_TOLERANCE) on a subset of the samples.
    assert err["ref_to_test"]["rms"] == pytest.approx(forward, rel=0.04)
    assert err["test_to_ref"]["rms"] == pytest.approx(backward, rel=0.04)
    if placement == "disjoint":
        # Every distance lies between the gap and the gap plus a diagonal or so.
        assert 2.0 <= err["rms"] <= 4.0


def test_misaligned_real_meshes(spot):
    """Two different shapes that partly overlap: near samples exact, the rest estimated."""
    V, F = spot
    other = mesh_io.read(SAMPLES / "fandisk.obj")
    W = other.vertices - other.vertices.mean(axis=0) + V.mean(axis=0)
    W *= metrics.bbox_diagonal(V) / metrics.bbox_diagonal(W)
    err = metrics.surface_error(V, F, W, other.faces, samplenum=20000)
    assert 0.0 < err["far_fraction"] < 1.0 and err["far_apart"]
    forward = _nearest_point_rms(metrics.face_samples(V, F, 5000, seed=3), W, other.faces)
    assert err["ref_to_test"]["rms"] == pytest.approx(forward, rel=0.05)


def test_meshes_that_line_up_are_not_far_apart(spot):
    V, F = spot
    err = metrics.surface_error(V, F, noisy(V, 1e-3 * metrics.bbox_diagonal(V)), F, samplenum=5000)
    assert not err["far_apart"] and err["far_fraction"] == 0.0
    assert err["search_radius"] <= 1.01 * metrics.SEARCH_RADIUS  # the larger diagonal sets it


def _write(path, V, F):
    mesh_io.write(path, V, F)
    return str(path)


def test_compare_far_apart_says_so_and_answers(tmp_path, spot):
    import subprocess
    import sys

    V, F = spot
    a = _write(tmp_path / "a.ply", V, F)
    b = _write(tmp_path / "b.ply", 10.0 * V, F)
    # Before the fix this took minutes (pymeshlab's grid search far from its mesh);
    # the timeout only guards against that hang.
    run = subprocess.run([sys.executable, "-m", "spectralc", "compare", a, b, "--json"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    rep = json.loads(run.stdout)
    assert rep["error"]["far_apart"] is True and rep["error"]["far_fraction"] == pytest.approx(1.0)
    assert len(run.stderr.strip().splitlines()) == 1 and "far apart" in run.stderr


def test_ctrl_c_interrupts_the_native_measurement_at_once():
    """Ctrl-C during pymeshlab's call is acted on at once (it took 10 s and more)."""
    import _thread
    import threading
    import time

    import meshgen

    V, F = meshgen.sphere(5)
    # Shifted by 4 % of the diagonal: inside the exact search, where each of
    # pymeshlab's queries scans many grid cells, so each call runs for seconds.
    W = V + 0.04 * metrics.bbox_diagonal(V) / np.sqrt(3)
    sent = []
    # A metric thread an earlier test abandoned (it runs on in the background)
    # is not this measurement: press Ctrl-C only once this one has started.
    before = {t.ident for t in threading.enumerate()}

    def press_ctrl_c_once_measuring():
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            if any(t.name == "spectralc-metric" and t.ident not in before for t in threading.enumerate()):
                time.sleep(0.3)  # well inside the native call
                sent.append(time.monotonic())
                _thread.interrupt_main()
                return
            time.sleep(0.01)

    threading.Thread(target=press_ctrl_c_once_measuring, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        metrics.surface_error(V, F, W, F, samplenum=300000)
    assert sent and time.monotonic() - sent[0] < 1.0


# --- the exact engine and the closed-form estimate ------------------------------------------------

@pytest.mark.parametrize("name", ["spot.obj", "fandisk.obj"])
def test_exact_engine_is_pymeshlabs_metric(name):
    """Same samples, exact closest points: the same figures as pymeshlab (float32 inside) to 1e-5."""
    mesh = mesh_io.read(SAMPLES / name)
    V, F = mesh.vertices, mesh.faces
    W = noisy(V, 3e-4 * metrics.bbox_diagonal(V), seed=5)
    ref = metrics.surface_error(V, F, W, F, samplenum=20000)
    fast = metrics.surface_error(V, F, W, F, samplenum=20000, engine="exact")
    for key in ("rms", "mean", "max"):
        assert fast[key] == pytest.approx(ref[key], rel=1e-5)
    # Against pymeshlab's own Monte Carlo sampler: within the metric's sampling noise.
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F))
    ms.add_mesh(pymeshlab.Mesh(W, F))
    rms = [ms.get_hausdorff_distance(sampledmesh=s, targetmesh=t, samplevert=False, sampleface=True,
                                     samplenum=20000, maxdist=pymeshlab.PureValue(ref["diag"]))["RMS"]
           for s, t in ((0, 1), (1, 0))]
    own = np.sqrt(np.mean(np.square(rms))) / ref["diag"]
    noise = metrics.rms_relative_se(metrics.displacement_error(V, W, F), 20000)
    assert abs(fast["rms"] - own) <= 4 * np.sqrt(2) * noise * own


def test_exact_distances_of_a_single_triangle():
    from spectralc._distance import Grid

    V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    P = np.array([[0.25, 0.25, 2.0],   # above the inside: the height
                  [-1.0, -1.0, 0.0],   # beyond vertex 0
                  [0.5, -2.0, 1.0],    # beyond edge 0-1
                  [1.0, 1.0, 0.0]])    # beyond the hypotenuse
    expected = [2.0, np.sqrt(2), np.sqrt(5), np.sqrt(0.5)]
    assert Grid(V, np.array([[0, 1, 2]])).distances(P) == pytest.approx(expected, rel=1e-12)


def test_displacement_error_moments_are_exact():
    """The closed-form mean square and fourth moment against Monte Carlo on its own linear model."""
    rng = np.random.default_rng(4)
    V = rng.normal(size=(3, 3))
    delta = rng.normal(size=(3, 3)) * 1e-3
    est = metrics.displacement_error(V, V + delta, np.array([[0, 1, 2]]))
    b = rng.dirichlet(np.ones(3), size=400000)
    for V_face, k in ((V, 0), (V + delta, 1)):
        n = np.cross(V_face[1] - V_face[0], V_face[2] - V_face[0])
        d = b @ (delta @ (n / np.linalg.norm(n)))
        assert est["mean_sq"][k] == pytest.approx(np.mean(d ** 2), rel=0.01)
        assert est["cv2"][k] == pytest.approx(np.std(d ** 2) / np.mean(d ** 2), rel=0.02)


def test_displacement_error_predicts_the_metric_of_a_decoded_mesh():
    from spectralc.analysis import analyse, reconstruct

    mesh = mesh_io.read(SAMPLES / "spot.obj")
    a = analyse(mesh.vertices, mesh.faces)
    for keep, step in ((1.0, 1e-3), (0.6, 3e-4)):
        X = reconstruct(a, keep, step)
        est = metrics.displacement_error(a.vertices, X, a.faces)
        err = metrics.surface_error(a.vertices, a.faces, X, a.faces, engine="exact")
        assert est["rms"] == pytest.approx(err["rms"], rel=0.015)
        assert est["max"] == pytest.approx(err["max"], rel=0.25)


def test_rms_standard_error_matches_the_spread_over_seeds(spot):
    V, F = spot
    W = noisy(V, 5e-4 * metrics.bbox_diagonal(V), seed=6)
    n = 3000
    draws = [metrics.surface_error(V, F, W, F, samplenum=n, with_max=False, seed=s, engine="exact")["rms"]
             for s in range(24)]
    predicted = metrics.rms_relative_se(metrics.displacement_error(V, W, F), n)
    spread = np.std(draws, ddof=1) / np.mean(draws)
    # 24 draws pin a standard deviation to about ±30 %.
    assert 0.6 * predicted <= spread <= 1.5 * predicted


def test_vertex_max_is_the_exact_max_over_every_vertex_and_bounds_the_metrics_max(spot):
    """The branch and bound on displacement measures a few vertices, and finds the max over all of them."""
    from spectralc._distance import Grid
    from spectralc.analysis import analyse
    from spectralc import detail

    V, F = spot
    a = analyse(V, F, keep_bases=True)
    # A layer (large tangential moves, few of them off the surface) and a plain file.
    for X in (detail.reconstruct(a, detail.Layer(0.125, 4.0), 3e-4),
              noisy(a.vertices, 3e-4 * metrics.bbox_diagonal(a.vertices), seed=3)):
        reference = metrics.FaceGeometry(a.vertices, a.faces)
        found = metrics.vertex_max(a.vertices, X, a.faces, reference)
        every = max(Grid(X, a.faces).distances(a.vertices).max(),
                    Grid(a.vertices, a.faces).distances(X).max()) / metrics.bbox_diagonal(a.vertices)
        assert found == every
        assert found <= metrics.surface_error(a.vertices, a.faces, X, a.faces, engine="exact")["max"]


def test_a_shared_reference_gives_the_same_estimates(spot):
    V, F = spot
    W = noisy(V, 5e-4 * metrics.bbox_diagonal(V), seed=7)
    reference = metrics.FaceGeometry(V, F)
    assert metrics.displacement_error(V, W, F, reference=reference) == metrics.displacement_error(V, W, F)
    assert metrics.flipped_fraction(V, W, F, reference=reference) == metrics.flipped_fraction(V, W, F)


def test_the_max_on_compares_count_beside_an_rms_on_fewer_is_the_full_measurements(spot):
    """Rate control's verification: RMS on few samples, max on compare's, searched farthest-displaced first.

    The maximum must be the full measurement's to the last bit (same samples,
    exact distances; on the layer its max sits on an edge sample, the face
    samples' own max 0.5 % under it), and the RMS that of the small draw.
    """
    from spectralc import detail
    from spectralc.analysis import analyse

    V, F = spot
    a = analyse(V, F, keep_bases=True)
    for X in (detail.reconstruct(a, detail.Layer(0.125, 4.0), 3e-4),
              noisy(a.vertices, 3e-4 * metrics.bbox_diagonal(a.vertices), seed=3)):
        full = metrics.surface_error(a.vertices, a.faces, X, a.faces, samplenum=60000, engine="exact")
        few = metrics.surface_error(a.vertices, a.faces, X, a.faces, samplenum=4000, engine="exact")
        split = metrics.surface_error(a.vertices, a.faces, X, a.faces, samplenum=4000, max_samplenum=60000,
                                      engine="exact")
        assert split["max"] == full["max"] and split["rms"] == few["rms"] and split["mean"] == few["mean"]
        assert (split["samples"], split["max_samples"]) == (4000, 60000)
        for direction in ("ref_to_test", "test_to_ref"):
            assert split[direction]["max"] == full[direction]["max"]


def test_a_max_on_more_samples_needs_shared_faces_and_the_exact_engine(spot):
    V, F = spot
    W = noisy(V, 1e-3)
    for kwargs in ({"engine": "pymeshlab"}, {"engine": "exact", "with_max": False}):
        with pytest.raises(ParameterError, match="max_samplenum"):
            metrics.surface_error(V, F, W, F, samplenum=1000, max_samplenum=5000, **kwargs)
    with pytest.raises(ParameterError, match="max_samplenum"):
        metrics.surface_error(V, F, W[::-1], F[:, ::-1], samplenum=1000, max_samplenum=5000, engine="exact")
    with pytest.raises(ParameterError, match="max_samplenum"):
        metrics.surface_error(V, F, W, F, samplenum=5000, max_samplenum=1000, engine="exact")


def test_a_reference_geometry_gives_the_same_figures_and_must_be_the_references(spot):
    V, F = spot
    W = noisy(V, 3e-4 * metrics.bbox_diagonal(V), seed=7)
    reference = metrics.FaceGeometry(V, F)
    plain = metrics.surface_error(V, F, W, F, samplenum=5000, max_samplenum=20000, engine="exact")
    for _ in range(2):  # the second time with its grid and median edge already made
        shared = metrics.surface_error(V, F, W, F, samplenum=5000, max_samplenum=20000, engine="exact",
                                       reference=reference)
        assert {k: shared[k] for k in ("rms", "mean", "max", "search_radius")} == \
            {k: plain[k] for k in ("rms", "mean", "max", "search_radius")}
    assert reference._grid is not None and "median_edge" in vars(reference)
    with pytest.raises(ParameterError, match="reference"):
        metrics.surface_error(V, F, W, F, engine="exact", reference=metrics.FaceGeometry(V, F[:-1]))
