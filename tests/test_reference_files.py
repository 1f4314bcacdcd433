"""Files written by an earlier codec must keep decoding to the same mesh.

``tests/reference_files/*.spc`` were written by the format-version-1 codec of
December 2026 (``make_reference_files.py``), with the decoded arrays beside
them; ``tests/reference_files/v2/`` holds the same cases in format version 2
(the band-ordered, progressive layout, in the 12-byte-per-section framing the
codec wrote until version 4), and ``v4/`` the same cases in the compact
framing of version 4, which the codec writes since. A change that alters
what they decode to must bump the container version and keep a reader for the
old one. Version 1 is still written with ``progressive=False``, byte for byte;
version 2's files are no longer written, but their payloads are: reframed as
version 4 they are the version-4 files byte for byte.
"""

from pathlib import Path

import numpy as np
import pytest

import spectralc
from container_files import assert_same_file
from spectralc import bitstream, container

HERE = Path(__file__).resolve().parent / "reference_files"
SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
FOLDERS = {1: HERE, 2: HERE / "v2", 4: HERE / "v4"}
#: The folders of the versions the codec writes today, and the layout option that writes each.
WRITTEN = {1: dict(progressive=False), 4: dict(progressive=True)}
NAMES = sorted(p.stem for p in HERE.glob("*.spc"))
FILES = [(version, name) for version in FOLDERS for name in NAMES]


def test_the_reference_files_are_there():
    assert len(NAMES) >= 5
    for version, folder in FOLDERS.items():
        assert sorted(p.stem for p in folder.glob("*.spc")) == NAMES
        assert all(container.version((folder / f"{name}.spc").read_bytes()) == version for name in NAMES)


@pytest.mark.parametrize("version, name", FILES, ids=[f"v{v}-{n}" for v, n in FILES])
def test_reference_file_decodes_to_the_recorded_mesh(version, name):
    blob = (FOLDERS[version] / f"{name}.spc").read_bytes()
    expected = np.load(FOLDERS[version] / f"{name}.npz")
    V, F = spectralc.decode(blob)
    assert np.array_equal(F, expected["faces"])
    diag = np.linalg.norm(np.ptp(expected["vertices"], axis=0))
    # The decoder is deterministic; the tolerance only absorbs a BLAS that
    # rounds differently, far below any quantization step.
    assert np.max(np.abs(V - expected["vertices"])) <= 1e-12 * diag


FIXED_STEP_CASES = {
    "suzanne_step1e-3": ("suzanne.obj", dict(step=1e-3)),
    "suzanne_keep0.3": ("suzanne.obj", dict(step=2e-4, keep=0.3)),
    "fandisk_tutte": ("fandisk.obj", dict(step=5e-4, laplacian="tutte", patch_size=300)),
    "suzanne_preserve_order": ("suzanne.obj", dict(step=1e-3, preserve_order=True)),
}


BYTE_CASES = [(version, name) for version in WRITTEN for name in sorted(FIXED_STEP_CASES)]


def _encode(name, version):
    mesh_name, kwargs = FIXED_STEP_CASES[name]
    mesh = spectralc.read(SAMPLES / mesh_name)
    return spectralc.encode(mesh.vertices, mesh.faces, **kwargs, **WRITTEN[version])


@pytest.mark.parametrize("version, name", BYTE_CASES, ids=[f"v{v}-{n}" for v, n in BYTE_CASES])
def test_fixed_step_encode_still_writes_the_reference_bytes(version, name):
    assert_same_file(_encode(name, version), (FOLDERS[version] / f"{name}.spc").read_bytes())


def test_the_file_comparison_sees_a_changed_level():
    """:func:`assert_same_file` forgives round-off in the checksum floats, nothing else."""
    old = (FOLDERS[4] / "suzanne_step1e-3.spc").read_bytes()
    sections = bitstream.read_sections(old)[1]  # the implied sections too: assemble omits them again
    # A level; the band energy's exponent (a float32 after the chunk count).
    for tag, at in (("GEOM", len(sections["GEOM"]) // 2), ("BAND", 4)):
        payload = bytearray(sections[tag])
        payload[at] ^= 0x10
        changed = bitstream.assemble({**sections, tag: bytes(payload)}, 4)
        with pytest.raises(AssertionError):
            assert_same_file(changed, old)


@pytest.mark.parametrize("name", sorted(FIXED_STEP_CASES))
def test_version_4_holds_version_2_s_payloads(name):
    """Only the framing and PARM's form changed: the version-2 file reframed is today's file, byte for byte."""
    v2 = (FOLDERS[2] / f"{name}.spc").read_bytes()
    v4 = _encode(name, 4)
    assert_same_file(v4, bitstream.reframe(v2, 4))
    assert len(v4) < len(v2)
    sections_2, sections_4 = container.unpack(v2), container.unpack(v4)
    assert {tag: p for tag, p in sections_4.items() if tag not in ("PARM", "BAND")} == {
        tag: p for tag, p in sections_2.items() if tag in sections_4 and tag not in ("PARM", "BAND")}
    before, after = bitstream.unpack_params(sections_2["PARM"], 2).as_dict(), bitstream.params_of(v4).as_dict()
    # The partitioner's version is stored only when the decoder runs METIS (more than one part).
    if not bitstream.runs_metis(after["n_vertices"], after["patch_size"]):
        assert after.pop("metis") == "" and before.pop("metis")
    assert after == before


@pytest.mark.parametrize("version", [2, 4])
@pytest.mark.parametrize("name", sorted(FIXED_STEP_CASES))
def test_every_layout_holds_the_same_mesh(name, version):
    """Versions 2 and 4 reorder the same levels: they decode to version 1's positions (up to round-off)."""
    V1, F1 = spectralc.decode((FOLDERS[1] / f"{name}.spc").read_bytes())
    V2, F2 = spectralc.decode((FOLDERS[version] / f"{name}.spc").read_bytes())
    assert np.array_equal(F1, F2)
    assert np.max(np.abs(V1 - V2)) <= 1e-12 * np.linalg.norm(np.ptp(V1, axis=0))
