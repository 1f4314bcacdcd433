"""Write the reference containers that ``tests/test_reference_files.py`` decodes.

Run once, from the repository root, with the codec whose bytes are to be
frozen (format version 1, December 2026):

    python tests/reference_files/make_reference_files.py

Each ``NAME.spc`` comes with ``NAME.npz``: the decoded vertices and faces at
the time of writing. A later codec must decode the same ``.spc`` to the same
arrays, or bump the format version and say why.
"""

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


def main():
    for name, (mesh_name, kwargs) in CASES.items():
        mesh = spectralc.read(SAMPLES / mesh_name)
        blob = spectralc.encode(mesh.vertices, mesh.faces, **kwargs)
        V, F = spectralc.decode(blob)
        (HERE / f"{name}.spc").write_bytes(blob)
        np.savez_compressed(HERE / f"{name}.npz", vertices=V, faces=F)
        print(f"{name}: {len(blob)} bytes")


if __name__ == "__main__":
    main()
