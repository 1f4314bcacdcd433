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
