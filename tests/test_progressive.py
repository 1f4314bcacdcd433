"""Progressive decoding (format versions 2 to 4): any prefix of a file decodes, and says what it had.

Real files: the version-2 reference file ``spot_default`` (written by the
default settings, rate control included) and fresh fixed-step encodes of the
sample meshes; errors measured with the project metric and against the
encoder's own vertices.
"""

import json
from pathlib import Path

import numpy as np
import pytest

import spectralc
from spectralc import bitstream, codec, container, progressive
from spectralc.errors import ContainerError
from spectralc.metrics import surface_error

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "sample_meshes"
DEFAULT_FILE = ROOT / "tests" / "reference_files" / "v2" / "spot_default.spc"


def vertex_rms(V, ref):
    return np.sqrt(np.mean(np.sum((V - ref) ** 2, axis=1))) / np.linalg.norm(np.ptp(ref, axis=0))


@pytest.fixture(scope="module")
def fandisk():
    """A fixed-step file of fandisk (several chunks), the input in decoder order, and the version-1 file."""
    mesh = spectralc.read(SAMPLES / "fandisk.obj")
    # Patches of 300 vertices: a quarter of the default's eigensolver cost per vertex, for the many decodes here.
    result = codec.encode(mesh.vertices, mesh.faces, codec.Settings(step=2e-4, patch_size=300))
    v1 = codec.encode(mesh.vertices, mesh.faces, codec.Settings(step=2e-4, patch_size=300, progressive=False)).blob
    return result, v1


def decode_prefix(blob, fraction, **kwargs):
    report = {}
    V, F = spectralc.decode(blob[: int(round(fraction * len(blob)))], partial=True, report=report, **kwargs)
    return V, F, report


def test_floors_on_the_default_file():
    """Cut at 40, 70 and 100 %: every triangle, surface RMS falling, 70 % within 3x of the whole file."""
    blob = DEFAULT_FILE.read_bytes()
    mesh = spectralc.read(SAMPLES / "spot.obj")
    rms = []
    for fraction in (0.4, 0.7, 1.0):
        V, F, report = decode_prefix(blob, fraction)
        assert len(F) == len(mesh.faces) and len(V) == len(mesh.vertices)
        rms.append(surface_error(mesh.vertices, mesh.faces, V, F, with_max=False)["rms"])
    assert report["complete"]
    assert rms[0] > rms[1] > rms[2]
    assert rms[1] <= 3 * rms[2]


def test_prefixes_decode_what_their_chunks_describe(fandisk):
    """More bytes, more chunks, smaller error; Parseval's prediction is the measured vertex RMS."""
    result, _ = fandisk
    previous_error, previous_chunks = np.inf, -1
    for fraction in (0.3, 0.45, 0.6, 0.75, 0.9):
        V, F, report = decode_prefix(result.blob, fraction)
        assert len(F) == len(result.faces) and len(V) == len(result.vertices)
        assert not report["complete"]
        error = vertex_rms(V, result.vertices)
        assert report["chunks"] >= previous_chunks
        if report["chunks"] > previous_chunks:
            assert error < previous_error
        # Kirchhoff basis, orthonormal: the missing energy is the squared error, no outliers applied yet.
        assert report["predicted_rms"] == pytest.approx(error, rel=1e-6)
        previous_error, previous_chunks = error, report["chunks"]
    assert report["chunks_in_file"] >= 4
    assert 0 < previous_chunks < report["chunks_in_file"]


def test_a_whole_file_is_the_same_decode_with_or_without_partial(fandisk):
    result, _ = fandisk
    V, F = spectralc.decode(result.blob)
    report = {}
    V2, F2 = spectralc.decode(result.blob, partial=True, report=report)
    assert np.array_equal(V, V2) and np.array_equal(F, F2)
    assert report["complete"] and report["chunks"] == report["chunks_in_file"]
    assert report["geometry_bytes"] == report["geometry_bytes_in_file"]


def test_the_same_levels_in_either_layout(fandisk):
    """Version 2 only reorders version 1's levels: the same mesh, at most 2 % more bytes."""
    result, v1 = fandisk
    assert container.version(result.blob) == 4 and container.version(v1) == 1
    V1, _ = spectralc.decode(v1)
    V2, _ = spectralc.decode(result.blob)
    assert np.max(np.abs(V1 - V2)) <= 1e-12 * np.linalg.norm(np.ptp(V1, axis=0))
    assert len(result.blob) <= 1.02 * len(v1)


def test_a_truncated_file_is_still_an_error_without_partial(fandisk):
    result, v1 = fandisk
    with pytest.raises(ContainerError, match="truncated"):
        spectralc.decode(result.blob[: len(result.blob) * 2 // 3])
    with pytest.raises(ContainerError, match="version-1 file cannot be decoded from a prefix"):
        spectralc.decode(v1[: len(v1) * 2 // 3], partial=True)


def test_a_prefix_too_short_for_the_band_table_is_an_error(fandisk):
    result, _ = fandisk
    band_at, band_length, _ = container.layout(result.blob)["BAND"]
    with pytest.raises(ContainerError, match="before the end of its BAND section"):
        spectralc.decode(result.blob[: band_at + band_length], partial=True)


def test_a_corrupted_chunk_in_a_prefix_fails_loudly(fandisk):
    """The cut GEOM section has no section CRC to check; each chunk's own CRC catches the damage."""
    result, _ = fandisk
    prefix = bytearray(result.blob[: len(result.blob) * 3 // 4])
    first_chunk = container.layout(result.blob)["GEOM"][0] + 20
    prefix[first_chunk] ^= 0x40
    with pytest.raises(ContainerError, match="corrupted"):
        spectralc.decode(bytes(prefix), partial=True)


def test_the_band_checksum_catches_a_different_basis_in_a_partial_decode(fandisk):
    """A wrong cumulative sum for the chunks received is a failed basis check, not silent geometry."""
    result, _ = fandisk
    sections = bitstream.read_sections(result.blob)[1]
    n_bands = 50
    table = progressive.unpack_table(sections["BAND"], n_bands - 1)
    sums = table.probe_sums.copy()
    sums[0] += 1e-6 * np.linalg.norm(np.ptp(result.vertices, axis=0))
    sections["BAND"] = progressive.pack_table(progressive.ChunkTable(
        table.last_ranks, table.lengths, table.energy, table.remaining, sums))
    blob = bitstream.assemble(sections)
    geometry_at = container.layout(blob)["GEOM"][0]
    cut = geometry_at + int(table.lengths[0]) + 1
    with pytest.raises(ContainerError, match="checksum"):
        spectralc.decode(blob[:cut], partial=True)
    # The untouched file's same prefix passes it.
    spectralc.decode(result.blob[:cut], partial=True)


def test_bands_decode_the_lowest_frequencies_of_a_whole_file(fandisk):
    result, _ = fandisk
    full, _ = spectralc.decode(result.blob)
    errors, counts = [], []
    for bands in (1, 3, 6, 10):
        report = {}
        V, F = spectralc.decode(result.blob, bands=bands, report=report)
        assert report["bands"] == bands and not report["complete"]
        errors.append(vertex_rms(V, result.vertices))
        counts.append(report["coefficients"])
        # Dropped coefficients were decoded, so the prediction (c_hat for c) is close to the truth.
        assert report["predicted_rms"] == pytest.approx(errors[-1], rel=0.05)
    assert errors == sorted(errors, reverse=True) and counts == sorted(counts)
    report = {}
    V, _ = spectralc.decode(result.blob, bands=1000, report=report)
    assert report["complete"] and np.array_equal(V, full)


def test_bands_and_a_version_1_file(fandisk):
    _, v1 = fandisk
    with pytest.raises(ContainerError, match="version-1"):
        spectralc.decode(v1, bands=3)
    report = {}
    spectralc.decode(v1, partial=True, report=report)
    assert report == {"complete": True}


def test_band_ranks_order_means_then_low_to_high_frequency():
    from spectralc import entropy

    contexts, n_contexts = entropy.band_contexts([600], [600])
    ranks = progressive.band_ranks(contexts, n_contexts)
    assert ranks[0] == 0
    # Eigenvalue order is frequency order: ranks never decrease after the mean.
    assert np.all(np.diff(ranks[1:]) >= 0)


def test_the_decode_command_on_a_cut_file(fandisk, tmp_path):
    """decode refuses a truncated file unless --partial, which says what it had; --max-bytes is the same cut."""
    from click.testing import CliRunner

    from spectralc.cli import main

    result, _ = fandisk
    cut = tmp_path / "cut.spc"
    cut.write_bytes(result.blob[: len(result.blob) * 7 // 10])
    whole = tmp_path / "whole.spc"
    whole.write_bytes(result.blob)

    def run(*args):
        return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)

    refused = run("decode", cut, "-o", tmp_path / "no.ply")
    assert refused.exit_code == 2 and "truncated" in refused.output and "Traceback" not in refused.output
    assert not (tmp_path / "no.ply").exists()
    done = run("decode", cut, "-o", tmp_path / "cut.ply", "--partial")
    assert done.exit_code == 0, done.output
    assert "geometry:" in done.output and "predicted RMS error" in done.output
    same = run("decode", whole, "-o", tmp_path / "lod.ply", "--max-bytes", len(result.blob) * 7 // 10, "--json")
    assert same.exit_code == 0, same.output
    record = json.loads(same.stdout)
    assert record["progressive"]["complete"] is False
    assert (tmp_path / "lod.ply").read_bytes() == (tmp_path / "cut.ply").read_bytes()
    V_cut, _ = spectralc.decode(cut.read_bytes(), partial=True)
    assert record["vertices"] == len(V_cut) and record["faces"] == len(result.faces)
