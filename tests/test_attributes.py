"""Issue 11: UVs with seams, normals and materials survive encode -> decode (the attribute stage)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from meshgen import torus
from spectralc import attributes, bitstream, codec, container, mesh_io
from spectralc.attribute_metrics import attribute_error
from spectralc.attributes import normals as normal_coder
from spectralc.cli import main
from spectralc.errors import ContainerError
from spectralc.formats.base import Mesh

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
SPOT = SAMPLES / "spot.obj"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def textured_torus(major=24, minor=12):
    """A torus with the (angle, angle) UV chart: one seam around each way, and per-corner normals."""
    V, F = torus(major, minor)
    i, j = np.divmod(np.arange(len(V)), minor)  # vertex (i, j) of the grid, as meshgen numbers it
    # UV grid of (major + 1) x (minor + 1): the last row and column are the seam copies.
    uv = np.stack(np.meshgrid(np.arange(major + 1) / major, np.arange(minor + 1) / minor, indexing="ij"), -1)
    uv = uv.reshape(-1, 2)
    ci, cj = i[F], j[F]
    # A triangle that wraps around uses the seam copy (index major or minor) for its low corners.
    wrap_i = (ci.max(axis=1, keepdims=True) == major - 1) & (ci == 0)
    wrap_j = (cj.max(axis=1, keepdims=True) == minor - 1) & (cj == 0)
    uv_indices = np.where(wrap_i, major, ci) * (minor + 1) + np.where(wrap_j, minor, cj)
    N = normal_coder.vertex_normals(V, F)
    return Mesh(V, F, uv=uv, uv_indices=uv_indices, normals=N, normal_indices=F.copy())


def per_corner(mesh, decoded, name):
    """The input's and the decoded per-corner values of ``name`` ("uv"/"normals"), matched corner by corner.

    Needs a file encoded with ``preserve_order`` (same vertex numbering).
    """
    cm = attributes.corner_map(mesh.faces, decoded.faces)
    index = {"uv": "uv_indices", "normals": "normal_indices"}[name]
    a = getattr(mesh, index).ravel()[cm]
    b = getattr(decoded, index)
    width = getattr(mesh, name).shape[1]
    return getattr(mesh, name)[a].reshape(-1, width), getattr(decoded, name)[b].reshape(-1, width), a, b


def same_partition(vertices, a, b):
    """Corners share a value in ``a`` exactly when they share one in ``b`` (per vertex): the seams match."""
    key_a = np.unique(np.stack([vertices.ravel(), a.ravel()], 1), axis=0, return_inverse=True)[1].ravel()
    key_b = np.unique(np.stack([vertices.ravel(), b.ravel()], 1), axis=0, return_inverse=True)[1].ravel()
    return len(np.unique(np.stack([key_a, key_b], 1), axis=0)) == key_a.max() + 1 == key_b.max() + 1


@pytest.fixture(scope="module")
def spot():
    return mesh_io.read(SPOT)


@pytest.fixture(scope="module")
def spot_blobs(spot):
    """spot encoded at two UV bounds (vertex order kept, so that corners can be matched)."""
    return {e: attributes.encode_mesh(spot, codec.Settings(step=1e-3, preserve_order=True, uv_error=e)).blob
            for e in (1 / 4096, 1 / 256)}


@pytest.mark.parametrize("uv_error", [1 / 4096, 1 / 256])
def test_spot_uvs_come_back_within_the_bound_with_their_seams(spot, spot_blobs, uv_error):
    blob = spot_blobs[uv_error]
    assert container.version(blob) == container.FORMAT_VERSION
    decoded = attributes.decode_mesh(blob)
    a, b, ia, ib = per_corner(spot, decoded, "uv")
    extent = np.ptp(spot.uv[np.unique(spot.uv_indices)], axis=0).max()
    err = np.abs(a - b).max() / extent
    assert err <= uv_error * (1 + 1e-9)
    assert err > uv_error / 4  # the bound is used, not beaten by storing more than asked
    assert same_partition(decoded.faces, ia, ib)
    assert len(decoded.uv) == len(np.unique(spot.uv_indices))  # spot has 3225 vt for 2930 vertices


def test_a_coarser_uv_bound_gives_a_smaller_file(spot_blobs):
    sizes = [codec.describe(spot_blobs[e])["attribute_bytes"]["uv"] for e in (1 / 4096, 1 / 256)]
    assert sizes[1] < 0.8 * sizes[0]


@pytest.mark.parametrize("predictor", ["projection", "parallelogram"])
def test_both_uv_predictors_round_trip_a_torus_with_two_seams(predictor):
    mesh = textured_torus()
    blob = attributes.encode_mesh(mesh, codec.Settings(step=1e-3, preserve_order=True, uv_predictor=predictor)).blob
    decoded = attributes.decode_mesh(blob)
    a, b, ia, ib = per_corner(mesh, decoded, "uv")
    assert np.abs(a - b).max() <= codec.Settings().uv_error * (1 + 1e-9)
    assert same_partition(decoded.faces, ia, ib)
    # The seams of a torus chart: (major + 1) (minor + 1) UVs for major * minor vertices.
    assert len(decoded.uv) == 25 * 13


def test_corner_map_matches_reordered_and_rotated_triangles():
    F = np.array([[0, 1, 2], [2, 1, 3], [3, 1, 4]])
    G = np.array([[1, 4, 3], [3, 2, 1], [2, 0, 1]])  # same triangles: reordered, rotated
    cm = attributes.corner_map(F, G)
    assert np.array_equal(F.ravel()[cm], G)


def test_cli_round_trip_of_a_textured_obj_keeps_vt_and_mtllib(tmp_path):
    source = tmp_path / "spot.obj"
    source.write_bytes(b"mtllib spot.mtl\nusemtl spot_texture\n" + SPOT.read_bytes())
    (tmp_path / "spot.mtl").write_text("newmtl spot_texture\nmap_Kd spot_texture.png\n")
    result = run("encode", source, "-o", tmp_path / "s.spc", "--step", "1e-3")
    assert result.exit_code == 0, result.output
    assert "dropped" not in result.stderr
    result = run("decode", tmp_path / "s.spc", "-o", tmp_path / "out.obj")
    assert result.exit_code == 0, result.output
    text = (tmp_path / "out.obj").read_text().splitlines()
    assert "mtllib spot.mtl" in text and "usemtl spot_texture" in text
    assert text.index("mtllib spot.mtl") < text.index("usemtl spot_texture")
    assert sum(line.startswith("vt ") for line in text) == 3225
    faces = [line for line in text if line.startswith("f ")]
    assert len(faces) == 5856 and all(len(c.split("/")) == 2 for f in faces for c in f.split()[1:])
    again = mesh_io.read(tmp_path / "out.obj")  # and spectralc reads its own output back
    assert again.material_names == ["spot_texture"] and again.uv.shape == (3225, 2)
    info = json.loads(run("info", tmp_path / "s.spc", "--json").stdout)
    assert set(info["attribute_bytes"]) == {"uv", "materials"}
    assert info["geometry_bytes"] + info["connectivity_bytes"] + sum(info["attribute_bytes"].values()) \
        == info["bytes"]


def test_materials_groups_follow_their_faces(tmp_path):
    V, F = torus(16, 8)
    lines = ["mtllib two.mtl"] + [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in V]
    half = len(F) // 2
    lines += ["usemtl red"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F[:half]]
    lines += ["usemtl blue"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F[half:]]
    (tmp_path / "two.obj").write_text("\n".join(lines) + "\n")
    mesh = mesh_io.read(tmp_path / "two.obj")
    assert mesh.material_names == ["red", "blue"]
    blob = attributes.encode_mesh(mesh, codec.Settings(step=1e-3, preserve_order=True)).blob
    decoded = attributes.decode_mesh(blob)
    cm = attributes.corner_map(mesh.faces, decoded.faces)
    assert decoded.mtllib == ["two.mtl"] and decoded.material_names == ["red", "blue"]
    assert np.array_equal(decoded.face_materials, mesh.face_materials[cm[:, 0] // 3])


def test_normals_are_recomputed_by_default_and_said_so(tmp_path):
    mesh = textured_torus()
    result = attributes.encode_mesh(mesh, codec.Settings(step=1e-3))
    assert any("recomputes" in note for note in result.notes)
    # A one-byte payload (mode 0), framed by a one-byte tag and a one-byte length.
    assert container.unpack(result.blob)["NRML"] == b"\x00"
    assert codec.describe(result.blob)["attribute_bytes"]["normals"] == 3 == container.layout(result.blob)["NRML"][2]
    decoded = attributes.decode_mesh(result.blob)
    assert np.allclose(decoded.normals, normal_coder.vertex_normals(decoded.vertices, decoded.faces))
    assert np.array_equal(decoded.normal_indices, decoded.faces)


@pytest.mark.parametrize("bound", [1.0, 5.0])
def test_kept_normals_are_within_the_angle_bound(bound):
    mesh = textured_torus()
    rng = np.random.default_rng(0)
    mesh.normals = mesh.normals + 0.2 * rng.normal(size=mesh.normals.shape)  # not the recomputed ones
    settings = codec.Settings(step=1e-3, preserve_order=True, normals="keep", normal_error=bound)
    result = attributes.encode_mesh(mesh, settings)
    decoded = attributes.decode_mesh(result.blob)
    a, b, _, _ = per_corner(mesh, decoded, "normals")
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    angle = normal_coder.angle_degrees(a, b)
    assert angle.max() <= bound and angle.max() > bound / 8


def test_tangential_bound_scales_with_the_uv_bound_and_the_mesh():
    from spectralc.attributes.uv import tangential_bound

    mesh = textured_torus()
    bound = tangential_bound(mesh, 1 / 4096)
    assert tangential_bound(mesh, 1 / 2048) == pytest.approx(2 * bound)
    bigger = Mesh(3 * mesh.vertices, mesh.faces, uv=mesh.uv, uv_indices=mesh.uv_indices)
    assert tangential_bound(bigger, 1 / 4096) == pytest.approx(3 * bound)
    assert tangential_bound(Mesh(mesh.vertices, mesh.faces), 1 / 4096) is None


def test_octahedral_map_round_trips_unit_vectors():
    rng = np.random.default_rng(1)
    N = rng.normal(size=(1000, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    P = normal_coder.octahedral(N)
    assert np.abs(P).max() <= 1 and np.allclose(normal_coder.from_octahedral(P), N)


def test_files_without_attributes_are_the_bytes_of_before(tmp_path):
    mesh = mesh_io.read(SAMPLES / "fandisk.obj")
    assert not attributes.carried(mesh, codec.Settings())
    with_mesh = attributes.encode_mesh(mesh, codec.Settings(step=1e-3)).blob
    without = codec.encode(mesh.vertices, mesh.faces, codec.Settings(step=1e-3)).blob
    assert with_mesh == without and container.version(with_mesh) == container.FORMAT_VERSION
    result = run("encode", SAMPLES / "fandisk.obj", "-o", tmp_path / "s.spc", "--step", "1e-3")
    assert result.exit_code == 0 and (tmp_path / "s.spc").read_bytes() == without


def test_version_1_files_keep_positions_only_and_say_what_they_dropped(tmp_path):
    result = run("encode", SPOT, "-o", tmp_path / "s.spc", "--step", "1e-3", "--no-progressive")
    assert result.exit_code == 0, result.output
    assert "dropped uv" in result.stderr
    assert container.version((tmp_path / "s.spc").read_bytes()) == 1


def test_nan_texture_coordinates_are_a_one_line_error(tmp_path):
    bad = tmp_path / "nan.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt nan 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    result = run("encode", bad, "-o", tmp_path / "x.spc")
    assert result.exit_code == 2
    lines = [l for l in result.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "nan.obj" in lines[0] and "line 5" in lines[0] and "Traceback" not in result.output
    assert not (tmp_path / "x.spc").exists()


def test_a_vt_index_past_the_end_is_a_warning_and_the_face_loses_its_uvs(tmp_path):
    V, F = torus(12, 6)
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in V] + ["vt 0 0", "vt 1 0", "vt 0 1"]
    lines += [f"f {a + 1}/1 {b + 1}/2 {c + 1}/3" for a, b, c in F[:-1]]
    lines += [f"f {F[-1, 0] + 1}/1 {F[-1, 1] + 1}/9 {F[-1, 2] + 1}/3"]
    (tmp_path / "past.obj").write_text("\n".join(lines) + "\n")
    result = run("encode", tmp_path / "past.obj", "-o", tmp_path / "p.spc", "--step", "1e-3")
    assert result.exit_code == 0, result.output
    warning = [l for l in result.stderr.splitlines() if "texture coordinate 9" in l]
    assert len(warning) == 1 and f"line {len(V) + 3 + len(F)}" in warning[0]
    decoded = attributes.decode_mesh((tmp_path / "p.spc").read_bytes())
    assert np.count_nonzero(np.all(decoded.uv_indices < 0, axis=1)) == 1


def test_corrupted_attribute_sections_are_container_errors(spot, spot_blobs):
    sections = bitstream.read_sections(spot_blobs[1 / 4096])[1]
    for tag in ("UVSM", "UVCO"):
        for cut in (0, 5, len(sections[tag]) // 2):
            broken = bitstream.assemble({**sections, tag: sections[tag][:cut]})
            with pytest.raises(ContainerError):
                attributes.decode_mesh(broken)
    # Positions alone still decode (the attributes are only read when asked for).
    V, F = codec.decode(bitstream.assemble({**sections, "UVCO": b""}))
    assert len(F) == len(spot.faces)


def test_compare_reports_uv_and_normal_errors(tmp_path):
    mesh = textured_torus()
    path = tmp_path / "t.obj"
    path.write_bytes(mesh_io.to_bytes(mesh.vertices, mesh.faces, "obj", attributes=vars(mesh)))
    assert run("encode", path, "-o", tmp_path / "t.spc", "--normals", "keep", "--step", "1e-3").exit_code == 0
    assert run("decode", tmp_path / "t.spc", "-o", tmp_path / "d.obj").exit_code == 0
    result = run("compare", path, tmp_path / "d.obj", "--json")
    assert result.exit_code == 0, result.output
    error = json.loads(result.stdout)["attribute_error"]
    assert 0 < error["uv"]["rms_rel"] < 4 * codec.Settings().uv_error
    assert error["normals"]["a_normals"] == "file" and error["normals"]["b_normals"] == "file"
    assert error["normals"]["rms_deg"] < 2.0 and error["colors"] is None
    table = run("compare", path, tmp_path / "d.obj").stdout
    assert "uv rms" in table and "normal max" in table


def test_attribute_error_is_zero_for_identical_meshes_and_sees_a_uv_shift():
    mesh = textured_torus()
    same = attribute_error(mesh, mesh, samplenum=2000)
    assert same["uv"]["max_rel"] < 1e-9 and same["normals"]["max_deg"] < 1e-5
    shifted = Mesh(mesh.vertices, mesh.faces, uv=mesh.uv + [0.01, 0], uv_indices=mesh.uv_indices)
    assert abs(attribute_error(mesh, shifted, samplenum=2000)["uv"]["rms_rel"] - 0.01) < 1e-6


def test_matching_is_exact_on_meshes_with_large_triangles():
    # suzanne mixes large and small triangles: matching a sample to the nearest
    # centroids only once gave 159 degrees between a mesh and itself.
    mesh = mesh_io.read(SAMPLES / "suzanne.obj")
    assert attribute_error(mesh, mesh, samplenum=5000)["normals"]["max_deg"] < 1e-4


def test_encode_metrics_and_decode_to_ply_say_what_happened_to_the_attributes(tmp_path):
    result = run("encode", SPOT, "-o", tmp_path / "s.spc", "--step", "1e-3", "--metrics", "--json")
    record = json.loads(result.stdout)
    assert set(record["attribute_bpv"]) == {"uv"} and record["attribute_error"]["uv"]["rms_rel"] < 1e-3
    result = run("decode", tmp_path / "s.spc", "-o", tmp_path / "s.ply")
    assert result.exit_code == 0 and "PLY cannot hold the file's uv" in result.stderr


def test_ply_properties_that_are_not_carried_are_named(tmp_path):
    V, F = torus(12, 6)
    header = ["ply", "format ascii 1.0", f"element vertex {len(V)}", "property float x", "property float y",
              "property float z", "property float quality", f"element face {len(F)}",
              "property list uchar int vertex_indices", "end_header"]
    body = [f"{x} {y} {z} 0.5" for x, y, z in V] + [f"3 {a} {b} {c}" for a, b, c in F]
    (tmp_path / "q.ply").write_text("\n".join(header + body) + "\n")
    result = run("encode", tmp_path / "q.ply", "-o", tmp_path / "q.spc", "--step", "1e-3")
    assert result.exit_code == 0
    assert any("dropped vertex.quality" in line for line in result.stderr.splitlines())


def test_a_textured_mesh_gets_no_detail_layer_though_its_geometry_alone_would(spot):
    # Issue 11 item 4: a detail layer slides vertices along the surface by a
    # multiple of the normal step, and the texture with them.
    plain = codec.encode(spot.vertices, spot.faces, codec.Settings(max_error=3e-4)).blob
    textured = attributes.encode_mesh(spot, codec.Settings(max_error=3e-4)).blob
    assert "DETL" in container.unpack(plain)
    assert "DETL" not in container.unpack(textured) and "UVCO" in container.unpack(textured)
