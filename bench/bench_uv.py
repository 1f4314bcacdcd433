"""UVs with seams (issue 11): the value coders measured against each other and against Draco.

For each textured mesh:

* spectralc's default encode (rate control, surface RMS <= 1.9e-4), its
  size split into geometry, connectivity and the UV sections, with each of
  the UV value predictors of :mod:`spectralc.attributes.uv` (``parallelogram``
  in UV space, ``projection``: Draco's, from decoded positions) at the
  default ``--uv-error`` 1/4096, and the UV error measured per corner
  (exact correspondence, ``preserve_order`` for the measurement only) and
  at matched surface samples (:mod:`spectralc.attribute_metrics`);
* the other value coder the issue names, the patch basis with the seams cut:
  the UVs as a signal on the cut mesh (one vertex per UV), coded by
  spectralc's own geometry coder (``z = 0``) at the coarsest step whose
  largest per-UV error is within the bound (bisection), counting what the
  decoder would need beyond the seams: every section but the cut mesh's
  connectivity (which the seams and the mesh's connectivity give);
* Draco (DracoPy, ``compression_level`` 7 and 10) on the same mesh split at
  its seams (one point per distinct position/UV pair, as glTF stores it), at
  the smallest position bits whose surface RMS is no more than spectralc's,
  and texture-coordinate bits 11 (max UV error 1/4094 of the range, 1.0005x
  spectralc's bound) and 12 (1/8190).

Meshes: ``spot.obj`` (its own UV atlas with seams), ``cow.obj`` with an
xatlas atlas (``pip install xatlas``; cow has no UVs of its own), and a
torus with its (angle, angle) chart.

Usage::

    python bench/bench_uv.py       # prints the markdown table of bench/RESULTS.md
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import DracoPy  # noqa: E402

from spectralc import attributes, codec, container, mesh_io  # noqa: E402
from spectralc.analysis import analyse, reconstruct  # noqa: E402
from spectralc.attribute_metrics import uv_error  # noqa: E402
from spectralc.encoder import encode_analysis  # noqa: E402
from spectralc.formats.base import Mesh  # noqa: E402
from spectralc.metrics import surface_error  # noqa: E402

MESH_DIR = ROOT.parent / "shared" / "meshes"
UV_ERROR = codec.Settings().uv_error


def textured_meshes():
    yield "spot", mesh_io.read(MESH_DIR / "spot.obj")
    try:
        import xatlas

        cow = mesh_io.read(MESH_DIR / "cow.obj")
        vmapping, indices, uvs = xatlas.parametrize(cow.vertices, cow.faces)
        # xatlas keeps each triangle, renumbered: its corners are vmapping[indices].
        assert np.array_equal(vmapping[indices], cow.faces)
        yield "cow (xatlas)", Mesh(cow.vertices, cow.faces, uv=np.asarray(uvs, np.float64),
                                   uv_indices=np.asarray(indices, np.int64))
    except ImportError:
        print("xatlas is not installed: cow skipped", file=sys.stderr)
    from test_attributes import textured_torus

    torus = textured_torus(64, 24)
    yield "torus 64x24", Mesh(torus.vertices, torus.faces, uv=torus.uv, uv_indices=torus.uv_indices)


def per_corner_uv_error(mesh, blob):
    """Largest per-corner UV error over the UV range (the blob must preserve the vertex order)."""
    decoded = attributes.decode_mesh(blob)
    cm = attributes.corner_map(mesh.faces, decoded.faces)
    a = mesh.uv[mesh.uv_indices.ravel()[cm]]
    b = decoded.uv[decoded.uv_indices]
    extent = np.ptp(mesh.uv[np.unique(mesh.uv_indices)], axis=0).max()
    return float(np.abs(a - b).max() / extent), decoded


def spectral_cut_bytes(mesh, bound):
    """Bytes of the UVs coded on the patch bases of the mesh cut at its seams, within ``bound`` per UV."""
    used = np.unique(mesh.uv_indices)
    remap = np.full(len(mesh.uv), -1)
    remap[used] = np.arange(len(used))
    uv = mesh.uv[used]
    extent = float(np.ptp(uv, axis=0).max())
    U = np.column_stack([uv, np.zeros(len(uv))])
    analysis = analyse(U, remap[mesh.uv_indices])
    diagonal = analysis.diagonal
    lo, hi = 1e-6, 1e-1
    best = None
    for _ in range(18):
        step = np.sqrt(lo * hi)
        X = reconstruct(analysis, 1.0, step)
        err = np.abs(X[:, :2] - analysis.vertices[:, :2]).max() / extent
        if err <= bound:
            best, lo = step, step
        else:
            hi = step
    blob = encode_analysis(analysis, 1.0, best)
    sections = container.unpack(blob)
    size = sum(len(p) + container.SECTION_HEADER_SIZE for tag, p in sections.items() if tag != "CONN")
    return size, best * diagonal / extent


def split_at_seams(mesh):
    """One point per distinct (vertex, UV) pair, as Draco and glTF take per-vertex UVs."""
    pairs = np.stack([mesh.faces.ravel(), mesh.uv_indices.ravel()], 1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    return mesh.vertices[unique[:, 0]], mesh.uv[unique[:, 1]], inverse.reshape(-1, 3)


def draco(mesh, target_rms, uv_bits, level):
    V, T, F = split_at_seams(mesh)
    for bits in range(8, 20):
        blob = DracoPy.encode(V.astype(np.float32), F.astype(np.uint32), quantization_bits=bits,
                              compression_level=level, tex_coord=T.astype(np.float64),
                              tex_coord_quantization_bits=uv_bits)
        d = DracoPy.decode(blob)
        DV, DF = np.asarray(d.points, np.float64), np.asarray(d.faces, np.int64)
        rms = surface_error(mesh.vertices, mesh.faces, DV, DF)["rms"]
        if rms <= target_rms:
            DT = np.asarray(d.tex_coord, np.float64)
            uv = uv_error(mesh, Mesh(DV, DF, uv=DT, uv_indices=DF))
            return len(blob), bits, rms, uv
    raise RuntimeError("Draco did not reach the RMS")


def main():
    print(f"machine: {platform.machine()}, {platform.python_version()}, DracoPy {getattr(DracoPy, '__version__', '?')}")
    rows = []
    for name, mesh in textured_meshes():
        t = time.perf_counter()
        base = codec.encode(mesh.vertices, mesh.faces)  # rate control for the default surface RMS
        settings = dict(step=base.step, keep=base.keep)
        results = {}
        for predictor in ("parallelogram", "projection"):
            result = attributes.encode_mesh(mesh, codec.Settings(uv_predictor=predictor, **settings))
            info = codec.describe(result.blob)
            ordered = attributes.encode_mesh(mesh, codec.Settings(uv_predictor=predictor, preserve_order=True,
                                                                  **settings)).blob
            corner_err, _ = per_corner_uv_error(mesh, ordered)
            results[predictor] = (info, corner_err, result)
        result = attributes.encode_mesh(mesh, codec.Settings(**settings))  # keeps the smaller
        info = codec.describe(result.blob)
        corner_err = max(r[1] for r in results.values())
        decoded = attributes.decode_mesh(result.blob)
        rms = surface_error(mesh.vertices, mesh.faces, decoded.vertices, decoded.faces)["rms"]
        sampled = uv_error(mesh, decoded)
        cut_bytes, cut_step = spectral_cut_bytes(mesh, UV_ERROR)
        draco_rows = {(level, bits): draco(mesh, rms, bits, level) for level in (7, 10) for bits in (11, 12)}
        rows.append((name, mesh, info, results, corner_err, rms, sampled, cut_bytes, draco_rows))
        print(f"{name}: {time.perf_counter() - t:.1f} s", file=sys.stderr)

    print("\n| mesh | V / UVs | spectralc bytes, default (geometry + connectivity + UV) | UV seams (UVSM) | UV values: "
          "parallelogram / projection / patch basis, seams cut | surface RMS | UV error per corner / sampled "
          "RMS / sampled max | Draco -cl 7, 11 / 12 UV bits | Draco -cl 10, 11 / 12 | ratio to Draco -cl 10, 11 bits |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, mesh, info, results, corner_err, rms, sampled, cut_bytes, draco_rows in rows:
        s = info["sections"]
        n_uv = len(np.unique(mesh.uv_indices))
        para = results["parallelogram"][0]["sections"]["UVCO"]
        proj = results["projection"][0]["sections"]["UVCO"]
        d7 = "/".join(f"{draco_rows[(7, b)][0]}" for b in (11, 12))
        d10 = "/".join(f"{draco_rows[(10, b)][0]}" for b in (11, 12))
        dq = draco_rows[(10, 11)]
        print(f"| {name} | {len(mesh.vertices)} / {n_uv} | {info['bytes']} ({info['geometry_bytes']} + "
              f"{info['connectivity_bytes']} + {info['attribute_bytes']['uv']}) | {s['UVSM']} | "
              f"{para} / {proj} / {cut_bytes} | {rms:.3g} (Draco {dq[2]:.3g} at {dq[1]} bits) | "
              f"{corner_err:.4g} / {sampled['rms_rel']:.3g} / {sampled['max_rel']:.3g} "
              f"(Draco 11 bits: {dq[3]['rms_rel']:.3g} / {dq[3]['max_rel']:.3g}) | {d7} | {d10} | "
              f"{info['bytes'] / dq[0]:.2f} |")


if __name__ == "__main__":
    main()
