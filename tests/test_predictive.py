"""The predictive geometry mode (PRED): grid round trips, the error bound, the mode choice, corrupted files."""

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import trimesh

import spectralc
from spectralc import analysis, bitstream, codec, container, metrics, predictive, rate_control, varint
from spectralc.errors import ContainerError
from spectralc.quantization import Quantizer

from meshgen import grid, sphere, torus

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
#: PRED files in modes 0 and 1, written by main at ff6537b (before modes 2, 3), with their decoded arrays.
OLD_MODES = sorted((Path(__file__).resolve().parent / "predictive_mode01").glob("*.spc"))


def low_poly_box():
    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5)).subdivide()
    return np.asarray(box.vertices, float), np.asarray(box.faces, np.int64)


def cylinder():
    c = trimesh.creation.cylinder(radius=0.5, height=2.0, sections=24)
    return np.asarray(c.vertices, float), np.asarray(c.faces, np.int64)


@pytest.fixture(scope="module")
def fandisk():
    m = spectralc.read(str(SAMPLES / "fandisk.obj"))
    return m.vertices, m.faces


def _sections(blob):
    return container.unpack(blob)


@pytest.mark.parametrize("make", [low_poly_box, cylinder, lambda: torus(16, 8), lambda: grid(7, 5)],
                         ids=["box", "cylinder", "torus", "open grid"])
def test_a_grid_round_trip_is_within_half_a_step_on_every_coordinate(make):
    V, F = make()
    r = codec.encode(V, F, codec.Settings(step=1e-3, mode="predictive"))
    W, G = codec.decode(r.blob)
    q = Quantizer(1e-3, metrics.bbox_diagonal(V))
    assert np.abs(W - r.vertices).max() <= 0.5 * q.absolute_step * (1 + 1e-9)
    assert np.array_equal(np.sort(np.sort(G, axis=1), axis=0), np.sort(np.sort(r.faces, axis=1), axis=0))
    assert "PRED" in _sections(r.blob) and container.version(r.blob) == container.FORMAT_VERSION


def test_bits_mean_draco_s_grid_and_the_levels_are_exact(fandisk):
    V, F = fandisk
    r = codec.encode(V, F, codec.Settings(bits=11, mode="predictive"))
    W, _ = codec.decode(r.blob)
    q = Quantizer.from_bits(11, V)
    assert r.step == pytest.approx(q.step)
    levels = (W - bitstream.unpack_params(_sections(r.blob)["PARM"]).origin) / q.absolute_step
    assert np.abs(levels - np.round(levels)).max() < 1e-6


def test_the_predictive_mode_keeps_the_rms_bound_on_fandisk(fandisk):
    V, F = fandisk
    r = codec.encode(V, F, codec.Settings(max_error=3e-4, mode="predictive"))
    W, G = codec.decode(r.blob)
    err = metrics.surface_error(V, F, W, G)
    assert err["rms"] <= 3e-4
    assert err["rms"] >= 0.5 * 3e-4  # the search found a step near the bound, not just a fine one
    assert r.mode == "predictive" and r.keep is None


def test_the_predictive_mode_keeps_a_max_bound():
    V, F = cylinder()
    r = codec.encode(V, F, codec.Settings(max_error=1e-3, error_kind="hausdorff", mode="predictive"))
    W, G = codec.decode(r.blob)
    assert metrics.surface_error(V, F, W, G)["max"] <= 1e-3


def test_auto_picks_the_smaller_file_and_records_it(fandisk):
    V, F = fandisk
    chosen = codec.encode(V, F, codec.Settings(max_error=1e-4))
    # On fandisk at 1e-4 parallelograms beat the spectrum (bench/RESULTS.md).
    assert chosen.mode == "predictive" and set(chosen.mode_sizes) == {"spectral", "predictive"}
    assert len(chosen.blob) == chosen.mode_sizes["predictive"] < chosen.mode_sizes["spectral"]
    assert "PRED" in _sections(chosen.blob) and codec.describe(chosen.blob)["geometry_mode"] == "predictive"
    W, G = codec.decode(chosen.blob)
    err = metrics.surface_error(V, F, W, G)
    assert 0.5e-4 <= err["rms"] <= 1e-4


def test_a_smooth_mesh_at_a_coarse_bound_stays_spectral_and_byte_identical():
    V, F = sphere(2)
    spectral = codec.encode(V, F, codec.Settings(max_error=1e-3, mode="spectral"))
    chosen = codec.encode(V, F, codec.Settings(max_error=1e-3))
    assert chosen.mode == "spectral" and chosen.blob == spectral.blob
    assert container.version(chosen.blob) == container.FORMAT_VERSION and codec.describe(chosen.blob)["geometry_mode"] == "spectral"


def test_the_plan_depends_on_the_triangles_not_their_order_or_first_corner(fandisk):
    V, F = fandisk
    mesh = analysis.decoder_order(V, F)
    rng = np.random.default_rng(0)
    shuffled = np.roll(mesh.faces[rng.permutation(len(mesh.faces))], 1, axis=1)
    a, b = predictive.prediction_plan(mesh.faces, mesh.n_vertices), predictive.prediction_plan(shuffled, mesh.n_vertices)
    for field in ("term_ptr", "term_abc", "nb_ptr", "nb_idx", "kinds", "order"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert np.array_equal(np.sort(a.order), np.arange(mesh.n_vertices))
    # Most vertices of a closed mesh in Edgebreaker order have a parallelogram.
    assert np.mean(a.kinds >= 2) > 0.95


@pytest.mark.parametrize("path", OLD_MODES, ids=[p.stem for p in OLD_MODES])
def test_files_of_modes_0_and_1_written_before_the_degree_order_still_decode(path):
    blob = path.read_bytes()
    expected = np.load(path.with_suffix(".npz"))
    assert predictive.payload_mode(_sections(blob)["PRED"]) in (predictive.AVERAGED, predictive.CHOSEN)
    V, F = codec.decode(blob)
    assert np.array_equal(V, expected["vertices"]) and np.array_equal(F, expected["faces"])


def test_old_files_cover_both_old_modes():
    assert {predictive.payload_mode(_sections(p.read_bytes())["PRED"]) for p in OLD_MODES} == {0, 1}


@pytest.mark.parametrize("name, bits, smaller", [("fandisk.obj", 11, 0.85), ("spot.obj", 11, 0.95)])
def test_the_prediction_degree_order_codes_real_meshes_smaller_and_exactly(name, bits, smaller):
    m = spectralc.read(str(SAMPLES / name))
    mesh = analysis.decoder_order(m.vertices, m.faces)
    levels = predictive.grid_levels(mesh.vertices, predictive.grid_quantizer(mesh, bits=bits), mesh.origin)
    index_order = predictive.pack(levels, predictive.prediction_plan(mesh.faces, mesh.n_vertices, "index"))
    payload = predictive.pack(levels, predictive.coding_plans(mesh.faces, mesh.n_vertices))
    # Measured 8.92 against 10.75 bpv on fandisk, 14.18 against 15.20 on spot (bench/RESULTS.md).
    assert predictive.payload_mode(payload) in predictive.DEGREE_MODES
    assert len(payload) <= smaller * len(index_order)
    # The decoder's plan comes from its own faces: another order and first corners.
    rng = np.random.default_rng(1)
    decoded_faces = np.roll(mesh.faces[rng.permutation(len(mesh.faces))], 2, axis=1)
    assert np.array_equal(predictive.unpack(payload, predictive.prediction_plan(decoded_faces, mesh.n_vertices)),
                          levels)


def test_both_degree_modes_round_trip():
    V, F = torus(24, 10)
    mesh = analysis.decoder_order(V, F)
    plan = predictive.prediction_plan(mesh.faces, mesh.n_vertices)
    levels = predictive.grid_levels(mesh.vertices, predictive.grid_quantizer(mesh, bits=12), mesh.origin)
    q = np.ascontiguousarray(levels[plan.order])
    choice = predictive.choose(q, plan)
    assert np.any(choice > 0)
    for mode, c in ((predictive.DEGREE_AVERAGED, None), (predictive.DEGREE_CHOSEN, choice)):
        payload = predictive._pack_classed(q, plan, mode, c)
        assert predictive.payload_mode(payload) == mode
        assert np.array_equal(predictive.unpack(payload, plan), levels)


def test_the_predictive_try_gives_up_within_a_bit_per_vertex_of_the_file_to_beat(fandisk):
    V, F = fandisk
    mesh = analysis.decoder_order(V, F)
    bound = 3e-4
    step = (rate_control.SAFETY - rate_control.ESTIMATE_SLACK) * bound / predictive.RMS_PER_STEP
    bound_bytes = predictive.size_lower_bound(mesh, 2 * step)
    coarsest = len(predictive.encode(mesh, step=2 * step))
    assert 0.85 * coarsest <= bound_bytes <= coarsest  # measured 0.89-0.97 (fandisk, spot, horse)
    # Its search would end on a finer grid, larger than this: the try stops before measuring anything.
    beat = bound_bytes + int(0.5 * mesh.n_vertices / 8)
    assert rate_control.encode_predictive_for_error(mesh, bound, beat=beat) is None


def _with_section(blob, tag, payload):
    sections = container.unpack(blob)
    sections[tag] = payload
    return container.pack(sections, container.version(blob))


def test_a_corrupted_pred_is_refused(fandisk):
    V, F = fandisk
    blob = codec.encode(V, F, codec.Settings(bits=10, mode="predictive")).blob
    pred = bytearray(_sections(blob)["PRED"])
    assert predictive.payload_mode(bytes(pred)) in predictive.DEGREE_MODES
    for at in (len(pred) // 2, 0, 1, 4, len(pred) - 5):  # 4: a class count
        bad = bytearray(pred)
        bad[at] ^= 0x5A
        with pytest.raises(ContainerError):  # section CRC recomputed: only the payload's own checks stand
            spectralc.decode(_with_section(blob, "PRED", bytes(bad)))
    with pytest.raises(ContainerError):
        spectralc.decode(_with_section(blob, "PRED", bytes(pred[: len(pred) // 2])))
    # Class counts that sum to n only modulo 2^64 (each below 2^63): refused, not a MemoryError.
    length = predictive.COUNTS_LENGTH.unpack_from(pred, 2)[0]
    n = bitstream.unpack_params(_sections(blob)["PARM"], container.version(blob)).n_vertices
    huge = [2**62, 2**62, 2**62, 2**62 + n] + [0] * (predictive.N_CLASSES - 4)
    counts = varint.pack(huge)
    forged = bytes(pred[:2]) + predictive.COUNTS_LENGTH.pack(len(counts)) + counts + bytes(pred[4 + length :])
    with pytest.raises(ContainerError, match="class counts"):
        spectralc.decode(_with_section(blob, "PRED", forged))
    with pytest.raises(ContainerError, match="spectral geometry too"):
        spectralc.decode(_with_section(blob, "GEOM", b"\x01"))
    # Flipping one byte of the file without fixing the CRC: the container refuses it.
    raw = bytearray(blob)
    raw[-3] ^= 1
    with pytest.raises(ContainerError, match="CRC"):
        spectralc.decode(bytes(raw))


def test_a_predictive_file_has_no_prefix_and_no_bands():
    V, F = cylinder()
    blob = codec.encode(V, F, codec.Settings(step=1e-3, mode="predictive")).blob
    with pytest.raises(ContainerError, match="predictive"):
        spectralc.decode(blob[:-4], partial=True)
    with pytest.raises(ContainerError, match="band"):
        spectralc.decode(blob, bands=1)


def test_the_predictive_mode_refuses_what_it_cannot_do():
    from spectralc.errors import ParameterError

    with pytest.raises(ParameterError, match="size target"):
        codec.Settings(target_bpv=3, mode="predictive")
    with pytest.raises(ParameterError, match="version 3"):
        codec.Settings(step=1e-3, mode="predictive", progressive=False)
    with pytest.raises(ParameterError, match="mode"):
        codec.Settings(mode="draco")


def test_exact_distance_of_a_triangle_with_two_coincident_corners():
    # A grid can collapse a triangle's edge; the exact engine divided 0 by 0 there.
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    F = np.array([[0, 1, 2], [1, 3, 2], [0, 0, 2]])
    exact = metrics.surface_error(V, F, V + [0, 0, 0.01], F, engine="exact")
    assert exact["rms_abs"] == pytest.approx(0.01)


# --- vertices no face uses: a point cloud (PNTS) ---------------------------------


def _spot_with_points(count=120):
    m = spectralc.read(str(SAMPLES / "spot.obj"))
    rng = np.random.default_rng(3)
    P = rng.uniform(m.vertices.min(0), m.vertices.max(0), (count, 3))
    return np.concatenate([m.vertices, P]), m.faces, len(m.vertices)


@pytest.mark.parametrize("preserve_order", [False, True])
def test_unreferenced_vertices_round_trip_as_a_point_cloud(preserve_order):
    V, F, n_surface = _spot_with_points()
    r = codec.encode(V, F, codec.Settings(step=1e-3, preserve_order=preserve_order))
    W, G = codec.decode(r.blob)
    assert W.shape == V.shape and np.array_equal(W, codec.decode(r.blob)[0])
    assert np.abs(W - r.vertices).max() < 0.01 * metrics.bbox_diagonal(V)
    # The points sit on the file's grid: within half a step of where they were.
    step = bitstream.unpack_params(_sections(r.blob)["PARM"]).quantizer.absolute_step
    points = np.setdiff1d(np.arange(len(W)), G)
    assert len(points) == len(V) - n_surface
    assert np.abs(W[points] - r.vertices[points]).max() <= 0.5 * step * (1 + 1e-9)
    if preserve_order:
        assert np.array_equal(r.vertices, V)  # the input's order, points included
        assert np.abs(W - V).max() < 0.01 * metrics.bbox_diagonal(V)
    sections = _sections(r.blob)
    assert "PNTS" in sections and container.version(r.blob) == container.FORMAT_VERSION
    # One KEEP entry per surface patch, not one per point.
    assert bitstream.unpack_params(sections["PARM"]).n_vertices == n_surface


def test_unreferenced_vertices_cost_less_than_one_vertex_patches_and_stay_out_of_bpv():
    V, F, n_surface = _spot_with_points(200)
    points = codec.encode(V, F, codec.Settings(step=1e-3))
    patches = codec.encode(V, F, codec.Settings(step=1e-3, progressive=False))  # version 1: the old one-vertex patches
    info = codec.describe(points.blob)
    assert len(points.blob) < len(patches.blob)
    assert info["unreferenced_bytes"] == container.layout(points.blob)["PNTS"][2]  # payload and framing
    assert info["bpv"] == pytest.approx(8 * (len(points.blob) - info["unreferenced_bytes"]) / n_surface)
    surface_only = codec.encode(V[:n_surface], F, codec.Settings(step=1e-3))
    # The surface is coded as if the points were not there.
    assert len(points.blob) - info["unreferenced_bytes"] == len(surface_only.blob)


def test_a_corrupted_pnts_is_refused():
    V, F, _ = _spot_with_points(30)
    blob = codec.encode(V, F, codec.Settings(step=1e-3, preserve_order=True)).blob
    pnts = _sections(blob)["PNTS"]
    for bad in (pnts[:3], bytes([9]) + pnts[1:], pnts[:-2]):
        with pytest.raises(ContainerError):
            spectralc.decode(_with_section(blob, "PNTS", bad))


def test_coding_plans_are_remembered_by_the_faces_bytes():
    # Auto mode's two predictive searches ask for the same small mesh's plans; another mesh of the same
    # shape (here the faces renumbered) must get its own.
    V, F = torus(12, 8)
    renumbered = np.random.default_rng(0).permutation(len(V))[F]

    def fields(plans):
        return [[getattr(p, f) for f in ("term_ptr", "term_abc", "nb_ptr", "nb_idx", "kinds", "order")] for p in plans]

    for faces in (F, renumbered, F):
        plans = predictive.coding_plans(faces, len(V))
        fresh = [predictive.prediction_plan(faces, len(V), t) for t in ("degree", "index")]
        for got, expected in zip(fields(plans), fields(fresh)):
            assert all(np.array_equal(a, b) for a, b in zip(got, expected))
    assert predictive.coding_plans(F, len(V))[0] is predictive.coding_plans(F.copy(), len(V))[0]


def test_predictive_search_is_skipped_when_its_size_floor_is_clearly_larger():
    """A smooth 10,242-vertex sphere: spectral wins by a third; the predictive first file is not searched."""
    V, F = sphere(5)
    auto = codec.encode(V, F, codec.Settings())
    spectral = codec.encode(V, F, codec.Settings(mode="spectral"))
    assert auto.mode == "spectral" and auto.blob == spectral.blob
    assert "predictive" not in auto.mode_sizes  # before: the first file was found, then not measured
    rival = rate_control.PredictiveRival(auto.ordered, codec.DEFAULT_MAX_ERROR)
    assert rival.clearly_larger(len(auto.blob)) and rival.found is None
    # The floor stands for the first file: at most FLOOR_TOLERANCE above it.
    first = rival.first()
    assert rival.floor <= (1 + rate_control.FLOOR_TOLERANCE) * len(first.blob)
    assert len(first.blob) > (1 + rate_control.SEPARATION) * len(auto.blob)


def test_no_size_floor_where_the_grid_error_is_not_proportional_to_the_step():
    mesh = spectralc.read(Path(__file__).resolve().parent.parent / "sample_meshes" / "fandisk.obj")
    ordered = analysis.decoder_order(mesh.vertices, mesh.faces)
    assert rate_control.predictive_size_floor(ordered, 7e-5) is None  # axis-aligned faces land on some grids
