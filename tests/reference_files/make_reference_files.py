"""Write the reference containers that ``tests/test_reference_files.py`` decodes.

Run once per format version, from the repository root, with the codec whose
bytes are to be frozen:

    python tests/reference_files/make_reference_files.py --version 1   # December 2026, in this folder
    python tests/reference_files/make_reference_files.py --version 4   # compact framing, in v4/

Each ``NAME.spc`` comes with ``NAME.npz``: the decoded vertices and faces at
the time of writing. A later codec must decode the same ``.spc`` to the same
arrays, or bump the format version and say why. Version 1 is written with
``progressive=False``, version 4 (the default) with the same settings otherwise.
``v2/`` holds the same cases written by the codec of December 2026 before
version 4 existed (the progressive layout in the 12-byte-per-section framing);
the codec no longer writes version 2 by default, and those files are kept as
they were, as decode tests (``bitstream.reframe`` turns one into version 4).
"""

import sys
from pathlib import Path

import numpy as np

import spectralc

HERE = Path(__file__).resolve().parent
SAMPLES = HERE.parent.parent / "sample_meshes"

CASES = {
    # name: (mesh, encode keyword arguments)
    "suzanne_step1e-3": ("suzanne.obj", dict(step=1e-3)),
    "suzanne_keep0.3": ("suzanne.obj", dict(step=2e-4, keep=0.3)),
    "spot_default": ("spot.obj", dict()),
    "fandisk_tutte": ("fandisk.obj", dict(step=5e-4, laplacian="tutte", patch_size=300)),
    "suzanne_preserve_order": ("suzanne.obj", dict(step=1e-3, preserve_order=True)),
}


#: Where each format version's files live, and the layout option that writes it.
FOLDERS = {1: (HERE, dict(progressive=False)), 4: (HERE / "v4", dict(progressive=True))}


def main(version):
    folder, layout = FOLDERS[version]
    folder.mkdir(exist_ok=True)
    for name, (mesh_name, kwargs) in CASES.items():
        mesh = spectralc.read(SAMPLES / mesh_name)
        blob = spectralc.encode(mesh.vertices, mesh.faces, **kwargs, **layout)
        V, F = spectralc.decode(blob)
        (folder / f"{name}.spc").write_bytes(blob)
        np.savez_compressed(folder / f"{name}.npz", vertices=V, faces=F)
        print(f"{name}: {len(blob)} bytes")


if __name__ == "__main__":
    main(int(sys.argv[sys.argv.index("--version") + 1]) if "--version" in sys.argv else 4)
