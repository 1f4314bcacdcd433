"""Small test meshes for the start-up and batch benchmarks (imported as ``small_meshes``, beside the scripts).

- :func:`decimated_spot`: ``sample_meshes/spot.obj`` decimated by pymeshlab
  to about 1,000 vertices, the issue's "small mesh";
- :func:`perturbed_copies`: ``count`` OBJ files for a folder of small assets:
  perturbed copies of the decimated spot (1,002 vertices), or a mix of
  perturbed icospheres, tori and suzannes (500-1,000 vertices).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def decimated_spot(target_faces=2000):
    """``(V, F)`` of spot decimated to ``target_faces`` triangles (quadric edge collapse, topology kept).

    Examples
    --------
    >>> V, F = decimated_spot()  # doctest: +SKIP
    >>> len(V), len(F)           # doctest: +SKIP
    (1002, 2000)
    """
    import pymeshlab

    ms = pymeshlab.MeshSet(verbose=False)
    ms.load_new_mesh(str(ROOT / "sample_meshes" / "spot.obj"))
    ms.meshing_merge_close_vertices()
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=target_faces, preservetopology=True)
    return ms.current_mesh().vertex_matrix(), ms.current_mesh().face_matrix()


def torus(major, minor, R, r):
    """``(V, F)`` of a ``major`` × ``minor`` quad torus, each quad cut into two triangles."""
    u, v = np.meshgrid(np.arange(major), np.arange(minor), indexing="ij")
    a, b = 2 * np.pi * u.ravel() / major, 2 * np.pi * v.ravel() / minor
    V = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], axis=1)
    i, j = u.ravel(), v.ravel()

    def idx(p, q):
        return (p % major) * minor + (q % minor)

    F = np.concatenate([np.stack([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], 1),
                        np.stack([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)], 1)])
    return V, F


def perturbed_copies(folder: Path, count: int, seed: int = 0, base="spot"):
    """``count`` small OBJ meshes written to ``folder``; returns their paths and vertex counts.

    ``base="spot"``: copies of :func:`decimated_spot`; ``"mixed"``: icospheres,
    tori and suzannes in turn. Each copy is scaled per axis by 0.5-2 and
    every vertex moved by noise of 0.002 (the meshes are about unit size).
    """
    import trimesh

    from spectralc import mesh_io

    rng = np.random.default_rng(seed)
    suzanne = mesh_io.read(ROOT / "sample_meshes" / "suzanne.obj")
    sphere = trimesh.creation.icosphere(subdivisions=3)
    spot = decimated_spot() if base == "spot" else None
    paths, sizes = [], []
    for k in range(count):
        kind = -1 if base == "spot" else k % 3
        if kind == -1:
            V, F = spot
        elif kind == 0:
            V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
            V = V * (1 + 0.15 * np.sin(rng.uniform(1, 4) * V[:, :1] + rng.uniform(0, 6)))
        elif kind == 1:
            V, F = torus(40, 25, 1.0, rng.uniform(0.2, 0.45))
        else:
            V, F = suzanne.vertices, suzanne.faces
        V = V * rng.uniform(0.5, 2, 3) + 0.002 * rng.standard_normal(V.shape)
        path = Path(folder) / f"m{k:03d}.obj"
        mesh_io.write(path, V, F)
        paths.append(path)
        sizes.append(len(V))
    return paths, sizes
