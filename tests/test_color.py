"""Per-vertex colours: reading and writing them, the colour coder, and the colour error of ``compare``."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

import meshgen
from spectralc import attributes, codec, container, mesh_io
from spectralc.attributes import color
from spectralc.cli import main
from spectralc.errors import MeshError, ParameterError
from spectralc.formats import obj, ply


def smooth_colors(V, dtype=np.uint8, detail=0.1, seed=0):
    """A smooth colour field over the mesh plus finer detail, in ``dtype``'s range (uint8: 0..255)."""
    P = (V - V.min(0)) / np.ptp(V, axis=0).max()
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, 3)
    rgb = 0.5 + 0.3 * np.sin(5 * P + phase) + detail * np.sin(37 * P[:, [1, 2, 0]] + phase)
    rgb = np.clip(rgb, 0, 1)
    if np.dtype(dtype).kind == "u":
        return np.rint(rgb * np.iinfo(dtype).max).astype(dtype)
    return rgb.astype(dtype)


def ascii_ply(V, F, C, types="uchar"):
    names = ["red", "green", "blue", "alpha"][: C.shape[1]]
    head = ["ply", "format ascii 1.0", f"element vertex {len(V)}", "property float x", "property float y",
            "property float z", *[f"property {types} {n}" for n in names], f"element face {len(F)}",
            "property list uchar int vertex_indices", "end_header"]
    rows = [" ".join([*(f"{x:.9g}" for x in v), *(f"{c:g}" for c in c_)]) for v, c_ in zip(V, C)]
    return ("\n".join(head + rows + [f"3 {a} {b} {c}" for a, b, c in F]) + "\n").encode()


# --- colour space ----------------------------------------------------------------------


def test_the_colour_rotation_is_orthonormal_and_its_first_axis_is_luma():
    assert np.allclose(color.ROTATION @ color.ROTATION.T, np.eye(3), atol=1e-15)
    grey = color.to_signal(np.array([[0.5, 0.5, 0.5]]))
    assert np.allclose(grey[0, 1:], 0) and grey[0, 0] == pytest.approx(0.5 * np.sqrt(3))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
def test_signal_round_trip_is_exact_in_the_input_type(dtype):
    V, _ = meshgen.sphere(2)
    C = np.hstack([smooth_colors(V, dtype), smooth_colors(V, dtype, seed=1)[:, :1]])  # RGBA
    back = color.from_signal(color.to_signal(C), dtype)
    assert back.dtype == np.dtype(dtype)
    if np.dtype(dtype).kind == "u":
        assert np.array_equal(back, C)
    else:
        assert np.allclose(back, C, atol=1e-6)


@pytest.mark.parametrize("bad, message", [
    (np.array([[0.5, np.nan, 0.1]]), "NaN"),
    (np.array([[0.5, 1.2, 0.1]]), "outside 0..1"),
    (np.array([[-0.1, 0.2, 0.1]]), "outside 0..1"),
    (np.array([[5, -3, 2]], np.int16), "colour -3, outside 0.."),
])
def test_bad_colours_are_one_line_errors(bad, message):
    with pytest.raises(MeshError, match=message) as info:
        color.check(bad, 1)
    assert "\n" not in str(info.value) and "vertex 0" in str(info.value)


# --- files -------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_ply_colours_keep_their_type_binary_and_ascii(tmp_path, dtype):
    V, F = meshgen.sphere(1)
    C = smooth_colors(V, dtype)
    binary = mesh_io.read(ply.write(V, F, colors=C), "ply")
    assert binary.colors.dtype == np.dtype(dtype) and np.array_equal(binary.colors, C)
    text = mesh_io.read(ascii_ply(V, F, C, "uchar" if dtype == np.uint8 else "float"), "ply")
    assert text.colors.dtype == np.dtype(dtype)
    assert np.allclose(text.colors, C, atol=1e-6)


def test_ply_without_colours_is_written_as_before():
    V, F = meshgen.sphere(1)
    assert ply.write(V, F) == ply.write(V, F, colors=None)
    assert b"red" not in ply.write(V, F)


def test_ascii_uchar_colour_past_255_is_a_one_line_error(tmp_path):
    V, F = meshgen.sphere(1)
    C = smooth_colors(V).astype(np.int64)
    C[3, 1] = 300
    path = tmp_path / "bad.ply"
    path.write_bytes(ascii_ply(V, F, C))
    with pytest.raises(MeshError) as info:
        mesh_io.read(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "vertex 3" in message and "green 300" in message
    assert "\n" not in message


def test_obj_vertex_colours_round_trip():
    V, F = meshgen.sphere(1)
    C = smooth_colors(V)
    text = obj.write(V, F, colors=C)
    assert text.splitlines()[1].count(b" ") == 6  # v x y z r g b
    back = mesh_io.read(text, "obj")
    assert np.allclose(back.colors * 255, C, atol=1e-6)


# --- the codec ----------------------------------------------------------------------------


def _colored_spot(dtype=np.uint8, channels=3):
    mesh = mesh_io.read("sample_meshes/spot.obj")
    C = smooth_colors(mesh.vertices, dtype)
    if channels == 4:
        C = np.hstack([C, smooth_colors(mesh.vertices, dtype, seed=5)[:, :1]])
    mesh.colors = C
    return mesh


def _decoded_colors(mesh, blob):
    """The decoded mesh and its colours; files are written with ``preserve_order``, so vertex k is input vertex k."""
    out = attributes.decode_mesh(blob)
    assert len(out.vertices) == len(mesh.vertices)
    return out, out.colors


@pytest.mark.parametrize("bound", [codec.DEFAULT_COLOR_ERROR, 0.3 / 255])
def test_colours_round_trip_within_the_bound(bound):
    mesh = _colored_spot()
    blob = attributes.encode_mesh(mesh, codec.Settings(step=1e-3, color_error=bound, preserve_order=True)).blob
    out, C = _decoded_colors(mesh, blob)
    assert out.colors.dtype == np.uint8 and out.colors.shape == mesh.colors.shape
    assert color.rms_error(mesh.colors, C) <= bound


def test_rgba_float_colours_round_trip_as_floats():
    mesh = _colored_spot(np.float32, channels=4)
    blob = attributes.encode_mesh(mesh, codec.Settings(step=1e-3, color_error=2e-3, preserve_order=True)).blob
    out, C = _decoded_colors(mesh, blob)
    assert out.colors.dtype == np.float32 and out.colors.shape[1] == 4
    assert color.rms_error(mesh.colors, C) <= 2e-3


def test_colour_coefficients_past_a_coarse_geometrys_count_are_kept():
    """A coarse geometry keeps few coefficients; detailed colours then keep whole patches."""
    mesh = _colored_spot()
    result = attributes.encode_mesh(mesh, codec.Settings(step=2e-2, preserve_order=True))
    out, C = _decoded_colors(mesh, result.blob)
    assert color.rms_error(mesh.colors, C) <= codec.DEFAULT_COLOR_ERROR
    assert codec.describe(result.blob)["sections"]["COLR"] > 0


def test_files_without_colours_have_no_colour_section():
    mesh = mesh_io.read("sample_meshes/fandisk.obj")
    with_mesh = attributes.encode_mesh(mesh, codec.Settings(step=1e-3)).blob
    plain = codec.encode(mesh.vertices, mesh.faces, codec.Settings(step=1e-3)).blob
    assert with_mesh == plain and "COLR" not in codec.describe(plain)["sections"]


def test_cli_round_trip_keeps_uchar_and_bad_colours_are_one_line_errors(tmp_path):
    mesh = _colored_spot()
    src, spc, out = tmp_path / "c.ply", tmp_path / "c.spc", tmp_path / "d.ply"
    src.write_bytes(ply.write(mesh.vertices, mesh.faces, colors=mesh.colors))
    runner = CliRunner()
    result = runner.invoke(main, ["encode", str(src), "-o", str(spc), "--step", "1e-3", "--json"])
    assert result.exit_code == 0, result.output
    assert "colors" not in json.loads(result.stdout)["dropped"]
    assert runner.invoke(main, ["decode", str(spc), "-o", str(out)]).exit_code == 0
    header = out.read_bytes().split(b"end_header")[0]
    assert b"property uchar red" in header and b"property uchar blue" in header
    obj_out = tmp_path / "d.obj"
    assert runner.invoke(main, ["decode", str(spc), "-o", str(obj_out)]).exit_code == 0
    assert mesh_io.read(obj_out).colors.shape == mesh.colors.shape

    bad = tmp_path / "bad.ply"
    C = mesh.colors.astype(np.float32) / 255
    C[7, 2] = np.nan
    bad.write_bytes(ply.write(mesh.vertices, mesh.faces, colors=C))
    result = runner.invoke(main, ["encode", str(bad), "-o", str(tmp_path / "bad.spc")])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert result.stderr.strip().count("\n") == 0 and str(bad) in result.stderr and "NaN" in result.stderr
    assert not (tmp_path / "bad.spc").exists()


# --- the colour error ----------------------------------------------------------------------


def test_compare_reports_the_colour_error_at_matched_samples(tmp_path):
    V, F = meshgen.sphere(3)
    C = smooth_colors(V)
    shifted = np.minimum(C.astype(int) + 3, 255).astype(np.uint8)
    a, b, plain = tmp_path / "a.ply", tmp_path / "b.ply", tmp_path / "c.ply"
    a.write_bytes(ply.write(V, F, colors=C))
    b.write_bytes(ply.write(V, F, colors=shifted))
    plain.write_bytes(ply.write(V, F))
    runner = CliRunner()
    result = runner.invoke(main, ["compare", str(a), str(b), "--json"])
    assert result.exit_code == 0, result.output
    err = json.loads(result.stdout)["attribute_error"]["colors"]
    # Both meshes are one surface, so every sample matches itself: the error is the colour change, interpolated.
    assert err["range"] == 255 and err["max_rel"] == pytest.approx(3 / 255)
    assert 0.9 * 3 / 255 < err["rms_rel"] <= 3 / 255
    assert "color rms" in runner.invoke(main, ["compare", str(a), str(b)]).stdout
    same = json.loads(runner.invoke(main, ["compare", str(a), str(a), "--json"]).stdout)["attribute_error"]["colors"]
    assert same["rms_rel"] < 1e-12
    none = json.loads(runner.invoke(main, ["compare", str(a), str(plain), "--json"]).stdout)["attribute_error"]
    assert none is None or none["colors"] is None


def test_a_coloured_mesh_stays_spectral_where_its_geometry_alone_goes_predictive():
    # Textured spot at 1e-4 picks the predictive mode, which has no patch
    # bases to code colours on: encoding its coloured copy used to fail with an internal error.
    mesh = _colored_spot()
    blob = attributes.encode_mesh(mesh, codec.Settings(max_error=1e-4, preserve_order=True)).blob
    assert "COLR" in container.unpack(blob) and "PRED" not in container.unpack(blob)
    assert color.rms_error(mesh.colors, _decoded_colors(mesh, blob)[1]) <= codec.DEFAULT_COLOR_ERROR
    with pytest.raises(ParameterError, match="predictive mode cannot carry them"):
        attributes.encode_mesh(mesh, codec.Settings(max_error=1e-4, mode="predictive"))
