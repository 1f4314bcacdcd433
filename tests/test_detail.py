"""Detail layer (spectralc.detail): base + local-frame detail, its bounds, its boundaries, its flips."""

from pathlib import Path

import numpy as np
import pytest

import meshgen
import spectralc
from spectralc import bitstream, codec, container, detail, outliers, rate_control
from spectralc.analysis import analyse
from spectralc.encoder import encode_analysis
from spectralc.errors import ContainerError
from spectralc.metrics import flipped_fraction, surface_error, vertex_rms
from spectralc.smoothing import boundary_vertices

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
LAYER = detail.Layer(0.125, 4.0)


@pytest.fixture(scope="module")
def spot():
    m = spectralc.read(SAMPLES / "spot.obj")
    return analyse(m.vertices, m.faces, keep_bases=True)


def test_frames_are_orthonormal_even_where_normals_vanish():
    V, F = meshgen.sphere(2)
    V = np.vstack([V, [[5.0, 5.0, 5.0]]])  # a vertex no face uses: no normal at all
    N, T1, T2 = detail.vertex_frames(V, F)
    for A, B in ((N, T1), (N, T2), (T1, T2)):
        assert np.allclose(np.einsum("ij,ij->i", A, B), 0, atol=1e-12)
    for A in (N, T1, T2):
        assert np.allclose(np.linalg.norm(A, axis=1), 1)
    assert np.array_equal(N[-1], [0.0, 0.0, 1.0])
    # On a sphere the vertex normal is the radial direction.
    assert np.all(np.einsum("ij,ij->i", N[:-1], V[:-1] / np.linalg.norm(V[:-1], axis=1, keepdims=True)) > 0.99)


def test_a_layered_file_decodes_to_what_the_encoder_reconstructed(spot):
    step = 3e-4
    blob = detail.encode(spot, LAYER, step)
    assert container.version(blob) == container.FORMAT_VERSION and "DETL" in container.unpack(blob)
    V, F = spectralc.decode(blob)
    assert len(F) == len(spot.faces)
    assert np.abs(V - detail.reconstruct(spot, LAYER, step)).max() <= 1e-9 * spot.diagonal
    plain = encode_analysis(spot, 1.0, step)
    e_layer = surface_error(spot.vertices, spot.faces, V, F)["rms"]
    e_plain = surface_error(spot.vertices, spot.faces, *spectralc.decode(plain))["rms"]
    # The tangential slack is what the surface metric barely sees: a smaller
    # file, at a surface error within a factor 1.5 of the plain one's.
    assert len(blob) < len(plain)
    assert e_layer < 1.5 * e_plain


def test_a_prefix_of_a_layered_file_decodes_its_base(spot):
    blob = detail.encode(spot, LAYER, 3e-4)
    sections = container.unpack(blob)
    cut = blob[: len(blob) - len(sections["DETL"]) // 2]
    report = {}
    V, F = spectralc.decode(cut, partial=True, report=report)
    assert not report["complete"] and len(F) == len(spot.faces)
    base = surface_error(spot.vertices, spot.faces, V, F)["rms"]
    whole = surface_error(spot.vertices, spot.faces, *spectralc.decode(blob))["rms"]
    assert whole < base < 20 * whole


def test_a_corrupted_detail_section_is_refused(spot):
    blob = detail.encode(spot, LAYER, 3e-4)
    sections = container.unpack(blob)
    bad = dict(sections, DETL=sections["DETL"][:10])
    with pytest.raises(ContainerError):
        spectralc.decode(container.pack(bad, container.version(blob)))


def test_rate_control_with_layers_meets_the_rms_bound_and_keeps_the_maximum_near_it(spot):
    bound = 1e-4
    r = rate_control.encode_for_error(spot, bound)
    assert r.layer is not None  # on spot at 1e-4 the layer is the smaller file
    V, F = spectralc.decode(r.blob)
    err = surface_error(spot.vertices, spot.faces, V, F)
    assert err["rms"] <= bound
    assert err["max"] <= rate_control.MAX_TO_RMS * err["rms"]
    assert flipped_fraction(spot.vertices, V, F) < rate_control.MAX_FLIPPED
    plain = rate_control.encode_for_error(spot, bound, layers=False)
    assert len(r.blob) <= len(plain.blob)


def test_a_layer_corrects_the_vertices_that_leave_the_surface_not_those_that_drift_along_it(spot):
    # Every vertex drifts 4 steps along the surface, as a layer's tangential
    # slack lets it; five are also lifted 3 steps off it. The displacement
    # rule (plain files') sees five slightly longer residuals among equals;
    # the layer's rule must correct the five, which is where the metric's max is.
    step = 3e-4
    quantizer = spot.quantizer(step)
    original = spot.vertices - spot.origin
    N, T1, _ = detail.vertex_frames(original, spot.faces)
    lifted = np.array([40, 300, 555, 700, 901])
    positions = original + 4 * quantizer.absolute_step * T1
    positions[lifted] += 3 * quantizer.absolute_step * N[lifted]
    coded = detail.CodedLayer(None, None, None, None, None, positions)
    chosen, levels = detail.outlier_corrections(spot, coded, quantizer, outliers.DEFAULT_FACTOR)
    assert set(lifted) <= set(chosen.tolist())
    assert not set(lifted) <= set(outliers.corrections(original, positions, quantizer)[0].tolist())
    fixed = outliers.apply(positions.copy(), chosen, levels, quantizer)
    before = surface_error(spot.vertices, spot.faces, positions + spot.origin, spot.faces)
    after = surface_error(spot.vertices, spot.faces, fixed + spot.origin, spot.faces)
    assert after["max"] < 0.8 * before["max"]
    off = np.abs(np.einsum("ij,ij->i", fixed - original, N))
    assert off[lifted].max() <= quantizer.absolute_step


def test_the_vertex_bound_keeps_vertices_put(spot):
    bound = 2e-4
    r = rate_control.encode_for_error(spot, bound, kind="vertex")
    V, F = spectralc.decode(r.blob)
    assert r.layer is None and "DETL" not in container.unpack(r.blob)
    assert vertex_rms(spot.vertices, V) <= bound
    assert vertex_rms(spot.vertices, V) >= 0.85 * bound
    # The surface bound of the same value lets vertices drift much further.
    drift = vertex_rms(spot.vertices, spectralc.decode(rate_control.encode_for_error(spot, bound).blob)[0])
    assert drift > bound


def test_the_cli_takes_the_vertex_kind(tmp_path):
    from click.testing import CliRunner

    from spectralc.cli import main

    out = tmp_path / "spot.spc"
    result = CliRunner().invoke(main, ["encode", str(SAMPLES / "spot.obj"), "-o", str(out), "--max-error", "3e-4",
                                       "--max-error-kind", "vertex", "-q"])
    assert result.exit_code == 0, result.output
    m = spectralc.read(SAMPLES / "spot.obj")
    V, F = spectralc.decode(out.read_bytes())
    a = analyse(m.vertices, m.faces)
    assert vertex_rms(a.vertices, V) <= 3e-4


def test_flipped_fraction_counts_turned_faces():
    V, F = meshgen.grid(6, 6)
    assert flipped_fraction(V, V, F) == 0.0
    W = V.copy()
    W[[7, 8], 0] += 3.0  # drag two inner vertices across their neighbours
    assert 0 < flipped_fraction(V, W, F) < 1
    assert flipped_fraction(V, V * [1, -1, 1], F) == 1.0


def test_no_decoded_face_flips_on_a_real_mesh_at_a_coarse_layer():
    m = spectralc.read(SAMPLES / "fandisk.obj")
    a = analyse(m.vertices, m.faces, keep_bases=True)
    r = rate_control.encode_for_error(a, 1e-3)
    V, F = spectralc.decode(r.blob)
    assert flipped_fraction(a.vertices, V, F) < rate_control.MAX_FLIPPED


def test_boundary_vertices_of_a_flat_open_grid_keep_their_in_plane_accuracy():
    V, F = meshgen.grid(40, 40, noise=0.3, seed=4)
    a = analyse(V, F, patch_size=400, keep_bases=True)
    step = 2e-3
    X, _ = spectralc.decode(detail.encode(a, detail.Layer(0.125, 8.0), step))
    on_boundary = boundary_vertices(a.faces, a.n_vertices)
    in_plane = np.linalg.norm((X - a.vertices)[:, :2], axis=1)
    # Quantized at the step with the dead zone: at most 0.75 step per tangent,
    # plus the frame's tilt; inside, the tangents take 8 steps.
    limit = 0.75 * np.sqrt(2) * step * a.diagonal * 1.05
    assert in_plane[on_boundary].max() <= limit
    assert in_plane[~on_boundary].max() > limit


def test_default_encode_reaches_draco_s_fidelity():
    m = spectralc.read(SAMPLES / "spot.obj")
    result = codec.encode(m.vertices, m.faces)
    V, F = spectralc.decode(result.blob)
    err = surface_error(result.vertices, result.faces, V, F)
    assert err["rms"] <= 7e-5 == codec.DEFAULT_MAX_ERROR
    assert err["max"] <= rate_control.MAX_TO_RMS * err["rms"]


def test_files_without_a_layer_have_no_detail_section(spot):
    blob = encode_analysis(spot, 1.0, 3e-4)
    assert container.version(blob) == container.FORMAT_VERSION and "DETL" not in container.unpack(blob)
    assert "DETL" in bitstream.OPTIONAL_TAGS


COARSE_BASE = detail.Layer(0.125, 8.0, 4.0)


def test_a_coarse_base_file_holds_its_step_ratio_and_decodes_to_the_encoders_positions(spot):
    step = 3e-4
    coding = detail.code(spot, COARSE_BASE, step)
    blob = detail.container(spot, coding)
    sections = container.unpack(blob)
    assert detail.DSTP_FORMAT.unpack(sections["DSTP"]) == (0.25,)
    assert bitstream.params_of(blob).quantizer.step == COARSE_BASE.steps(step)[0] == 4 * step  # the base's
    V, F = spectralc.decode(blob)
    assert np.abs(V - coding.positions).max() <= 1e-9 * spot.diagonal
    # Smaller than the same layer with its base at the detail's step, at about its error.
    fine = detail.container(spot, detail.code(spot, detail.Layer(0.125, 8.0), step))
    assert "DSTP" not in container.unpack(fine)
    e_coarse = surface_error(spot.vertices, spot.faces, V, F)["rms"]
    e_fine = surface_error(spot.vertices, spot.faces, *spectralc.decode(fine))["rms"]
    assert len(blob) < 0.97 * len(fine) and e_coarse < 1.1 * e_fine


def test_a_prefix_of_a_coarse_base_file_decodes_its_base_at_the_base_step(spot):
    blob = detail.encode(spot, COARSE_BASE, 3e-4)
    sections = container.unpack(blob)
    cut = blob[: len(blob) - len(sections["DETL"]) // 2 - len(sections["DSTP"])]
    V, F = spectralc.decode(cut, partial=True)
    base = surface_error(spot.vertices, spot.faces, V, F)["rms"]
    whole = surface_error(spot.vertices, spot.faces, *spectralc.decode(blob))["rms"]
    assert whole < base < 20 * whole


@pytest.mark.parametrize("payload", [b"\x00" * 4, detail.DSTP_FORMAT.pack(1.0), detail.DSTP_FORMAT.pack(1e-3),
                                     detail.DSTP_FORMAT.pack(float("nan"))])
def test_a_corrupted_detail_step_section_is_refused(spot, payload):
    blob = detail.encode(spot, COARSE_BASE, 3e-4)
    bad = dict(container.unpack(blob), DSTP=payload)
    with pytest.raises(ContainerError, match="detail step"):
        spectralc.decode(container.pack(bad, container.version(blob)))


def test_a_detail_step_section_without_a_detail_layer_is_refused(spot):
    sections = container.unpack(detail.encode(spot, COARSE_BASE, 3e-4))
    del sections["DETL"]
    with pytest.raises(ContainerError, match="DSTP"):
        spectralc.decode(container.pack(sections, container.FORMAT_VERSION))


def test_a_layer_coded_on_two_threads_is_the_same_doubles(spot, monkeypatch):
    serial = detail.code_layer(spot, COARSE_BASE, 3e-4)
    monkeypatch.setattr(detail, "THREADED_VERTICES", 0)  # spot has 2,930 vertices: force the threads
    threaded = detail.code_layer(spot, COARSE_BASE, 3e-4)
    assert np.array_equal(serial.positions, threaded.positions)
    assert all(np.array_equal(a, b) for a, b in zip(serial.detail_levels, threaded.detail_levels))
