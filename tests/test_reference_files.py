"""Files written by an earlier codec must keep decoding to the same mesh.

``tests/reference_files/*.spc`` were written by the format-version-1 codec of
December 2026 (``make_reference_files.py``), with the decoded arrays beside
them. A change that alters what they decode to must bump the container
version and keep a reader for the old one.
"""

from pathlib import Path

import numpy as np
import pytest

import spectralc

HERE = Path(__file__).resolve().parent / "reference_files"
SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
NAMES = sorted(p.stem for p in HERE.glob("*.spc"))


def test_the_reference_files_are_there():
    assert len(NAMES) >= 5


@pytest.mark.parametrize("name", NAMES)
def test_reference_file_decodes_to_the_recorded_mesh(name):
    blob = (HERE / f"{name}.spc").read_bytes()
    expected = np.load(HERE / f"{name}.npz")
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


@pytest.mark.parametrize("name", sorted(FIXED_STEP_CASES))
def test_fixed_step_encode_still_writes_the_reference_bytes(name):
    mesh_name, kwargs = FIXED_STEP_CASES[name]
    mesh = spectralc.read(SAMPLES / mesh_name)
    assert spectralc.encode(mesh.vertices, mesh.faces, **kwargs) == (HERE / f"{name}.spc").read_bytes()
