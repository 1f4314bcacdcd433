"""UV seams as edge bits and the UV value predictors (issue 11's size floor on atlases with many charts)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from meshgen import torus
from spectralc import attributes, bitstream, codec, container, mesh_io
from spectralc.attributes import seams, uv as uv_coder
from spectralc.errors import ContainerError
from spectralc.formats.base import Mesh
from test_attributes import per_corner, same_partition, textured_torus

HERE = Path(__file__).resolve().parent
OLD_FILES = HERE / "uv_files_before_edge_bits"  # not in reference_files: the doc reader there reads versions 1 and 2
SPOT = HERE.parent / "sample_meshes" / "spot.obj"


def chart_atlas(major=24, minor=12, block=4):
    """A torus cut into charts of ``block`` x ``block`` quads, each flattened on its own plane, as xatlas does.

    Every chart has its own UV per vertex (seams along every chart border,
    vertices where up to four charts meet), its own rotation and place in the
    atlas, and every other chart is mirrored (its UV triangles turn the other way).
    """
    V, F = torus(major, minor)
    quad = np.arange(len(F)) % (major * minor)
    n_j = -(-minor // block)
    chart = (quad // minor // block) * n_j + (quad % minor) // block
    pairs = np.stack([F.ravel(), np.repeat(chart, 3)], 1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    uv = np.empty((len(unique), 2))
    for c in np.unique(chart):
        rows = unique[:, 1] == c
        X = V[unique[rows, 0]]
        normal = np.linalg.svd(X - X.mean(axis=0))[2][2]
        e1 = np.cross(normal, [0.3, 0.5, 0.8])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(normal, e1)
        angle = 0.7 * c
        local = (X - X.mean(axis=0)) @ np.stack([e1, e2], 1) @ np.array(
            [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        if c % 2:
            local[:, 0] *= -1
        uv[rows] = local + 1.5 * np.array([c % 6, c // 6])
    return Mesh(V, F, uv=uv, uv_indices=inverse.reshape(-1, 3))


@pytest.fixture(scope="module")
def atlas():
    return chart_atlas()


@pytest.fixture(scope="module")
def spot():
    return mesh_io.read(SPOT)


def uv_context(mesh, settings):
    """The encoder's attribute context of ``mesh`` and its UV ids per decoded corner."""
    result = attributes.encode_mesh(mesh, settings)
    sections = bitstream.read_sections(result.blob)[1]
    geometry = bitstream.assemble({t: p for t, p in sections.items() if attributes.section_owner(t) is None})
    context = attributes.encoder_context(geometry, result.ordered, settings, lambda: codec.decode(geometry)[0])
    ids = np.asarray(mesh.uv_indices, dtype=np.int64).ravel()[context.corners]
    return result, context, ids


@pytest.mark.parametrize("name", ["spot", "atlas"])
def test_seams_are_coded_as_edge_bits_in_under_half_the_walk_symbols(name, spot, atlas):
    mesh = {"spot": spot, "atlas": atlas}[name]
    result, context, ids = uv_context(mesh, codec.Settings(step=1e-3))
    has = np.all(ids >= 0, axis=1)
    written = container.unpack(result.blob)["UVSM"]
    assert written[0] & seams.FLAG_EDGES
    walk = seams.pack(context.faces, ids, has)[0]
    assert walk[0] & seams.FLAG_EDGES == 0
    # spot: 131 against 498 bytes; the atlas: 67 against 186.
    assert len(written) < len(walk) / 2
    # Both layouts give the same corners the same values.
    decoded, _ = seams.unpack(written, context.faces, positions=context.positions)
    assert np.array_equal(decoded, seams.unpack(walk, context.faces)[0])


@pytest.mark.parametrize("predictor", list(uv_coder.PREDICTORS))
@pytest.mark.parametrize("name", ["atlas", "torus"])
def test_every_predictor_keeps_the_bound_and_the_seams(name, predictor, atlas):
    mesh = atlas if name == "atlas" else textured_torus()
    bound = codec.Settings().uv_error
    blob = attributes.encode_mesh(mesh, codec.Settings(step=1e-3, preserve_order=True, uv_predictor=predictor)).blob
    assert container.unpack(blob)["UVCO"][4] == uv_coder.PREDICTORS[predictor]
    decoded = attributes.decode_mesh(blob)
    a, b, ia, ib = per_corner(mesh, decoded, "uv")
    extent = np.ptp(mesh.uv[np.unique(mesh.uv_indices)], axis=0).max()
    assert np.abs(a - b).max() <= bound * extent * (1 + 1e-9)
    assert same_partition(decoded.faces, ia, ib)
    assert len(decoded.uv) == len(np.unique(mesh.uv_indices))


def test_the_encoder_keeps_the_smallest_predictor_and_the_surface_ones_win_on_charts(atlas):
    settings = codec.Settings(step=1e-3)
    sizes = {p: len(container.unpack(attributes.encode_mesh(atlas, replace(settings, uv_predictor=p)).blob)["UVCO"])
             for p in uv_coder.PREDICTORS}
    kept = container.unpack(attributes.encode_mesh(atlas, settings).blob)["UVCO"]
    assert len(kept) == min(sizes[p] for p in uv_coder.TRIED)
    # Mirrored charts: the chart's own orientation, not the last triangle's, gives the projection's side
    # (affine 586 bytes, projection 726).
    assert min(sizes["multiprojection"], sizes["affine"]) < 0.85 * sizes["projection"]


@pytest.mark.parametrize("predictor", ["projection", "parallelogram"])
def test_files_written_with_walk_symbols_decode_as_before(predictor):
    # Written by the codec before edge bits (commit ff6537b): torus 24 x 12, step 1e-3.
    blob = (OLD_FILES / f"torus_{predictor}.spc").read_bytes()
    expected = np.load(OLD_FILES / f"torus_{predictor}.npz")
    sections = container.unpack(blob)
    assert sections["UVSM"][0] & seams.FLAG_EDGES == 0 and sections["UVCO"][4] == uv_coder.PREDICTORS[predictor]
    decoded = attributes.decode_mesh(blob)
    assert np.array_equal(decoded.faces, expected["faces"])
    assert np.array_equal(decoded.uv_indices, expected["uv_indices"])
    assert np.abs(decoded.uv - expected["uv"]).max() <= 1e-12


def test_unknown_seam_flags_and_cut_or_flipped_edge_bits_are_container_errors(atlas):
    blob = attributes.encode_mesh(atlas, codec.Settings(step=1e-3)).blob
    sections = bitstream.read_sections(blob)[1]
    payload = sections["UVSM"]
    middle = len(payload) // 2
    flipped = payload[:middle] + bytes([payload[middle] ^ 0x5A]) + payload[middle + 1 :]  # CRC or overrun
    for broken in (bytes([payload[0] | 4]) + payload[1:], payload[:middle], flipped):
        with pytest.raises(ContainerError):
            attributes.decode_mesh(bitstream.assemble({**sections, "UVSM": broken}))


def test_a_face_mask_and_edge_bits_together(tmp_path):
    # A corner without a UV takes its face's UVs away: the mask, then edge bits over the faces that keep theirs.
    mesh = textured_torus(12, 6)
    mesh.uv_indices = mesh.uv_indices.copy()
    mesh.uv_indices[[3, 40]] = -1
    blob = attributes.encode_mesh(mesh, codec.Settings(step=1e-3, preserve_order=True)).blob
    flags = container.unpack(blob)["UVSM"][0]
    assert flags & seams.FLAG_EDGES and flags & 1
    decoded = attributes.decode_mesh(blob)
    assert np.count_nonzero(np.all(decoded.uv_indices < 0, axis=1)) == 2
    keep = np.all(mesh.uv_indices >= 0, axis=1)
    cm = attributes.corner_map(mesh.faces, decoded.faces)
    a = mesh.uv_indices.ravel()[cm]
    b = decoded.uv_indices
    rows = np.all(a >= 0, axis=1)
    assert np.count_nonzero(rows) == np.count_nonzero(keep)
    assert np.abs(mesh.uv[a[rows]] - decoded.uv[b[rows]]).max() <= codec.Settings().uv_error * (1 + 1e-9)
