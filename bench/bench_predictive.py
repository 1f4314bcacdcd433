"""The predictive geometry mode against Draco: on the same grid, and whole files at equal surface RMS.

Part 1 (every shared mesh): spectralc's predictive mode
(``codec.Settings(bits=q, mode="predictive")``) and Draco (DracoPy) on the
same ``q``-bit grid: PRED's bits per vertex and the PRED mode the encoder
kept, PRED in the Edgebreaker order alone (modes 0, 1, the coder before the
prediction-degree order), spectralc's geometry (file minus CONN), Draco's
geometry (file minus the same mesh at 1 bit, as ``draco_baseline.py``
measures it), and both whole files, levels 7 and 10.

Part 2 (fandisk, spot and synthetic low-poly meshes): whole files at
``--max-error`` 1e-3, 3e-4, 1e-4 and 5e-5 (the default mode "auto" chooses spectral
or predictive) against Draco's whole file at the RMS spectralc reached (the
best of levels 7 and 10, log-log interpolated over its 5..16-bit sweep).

Usage::

    PYTHONPATH=$PWD python bench/bench_predictive.py     # prints markdown tables
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from draco_baseline import MESH_DIR, draco_round_trip, interpolate_loglog  # noqa: E402

import spectralc  # noqa: E402
from spectralc import analysis, codec, container, metrics, predictive  # noqa: E402

SHARED = ("fandisk.obj", "spot.obj", "suzanne.obj", "cheburashka.obj", "cow.obj", "stanford-bunny.obj", "horse.ply")
GRID_BITS = (8, 11, 14)
ERRORS = (1e-3, 3e-4, 1e-4, 5e-5)
DRACO_BITS = tuple(range(5, 17))
LEVELS = (7, 10)


def low_poly():
    """Synthetic low-poly and CAD-like meshes: name -> (V, F)."""
    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5)).subdivide().subdivide()
    meshes = {
        "icosphere(2)": trimesh.creation.icosphere(2),
        "cylinder(48)": trimesh.creation.cylinder(radius=0.5, height=2.0, sections=48),
        "box, subdivided twice": box,
        "capsule": trimesh.creation.capsule(height=1.0, radius=0.4, count=[24, 24]),
        "torus(32, 12)": trimesh.creation.torus(1.0, 0.3, major_sections=32, minor_sections=12),
    }
    return {k: (np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)) for k, m in meshes.items()}


def same_grid(name, V, F):
    rows = []
    n = len(V)
    conn = {lv: draco_round_trip(V, F, 1, lv)[0] for lv in LEVELS}
    for q in GRID_BITS:
        r = codec.encode(V, F, codec.Settings(bits=q, mode="predictive"))
        info = codec.describe(r.blob)
        pred = info["sections"]["PRED"]
        mode = predictive.payload_mode(container.unpack(r.blob)["PRED"])
        mesh = analysis.decoder_order(V, F)
        levels = predictive.grid_levels(mesh.vertices, predictive.grid_quantizer(mesh, bits=q), mesh.origin)
        index_order = (len(predictive.pack(levels, predictive.prediction_plan(mesh.faces, n, "index")))
                       + container.SECTION_HEADER_SIZE)  # as the PRED column, which is the section
        draco = {lv: draco_round_trip(V, F, q, lv)[0] for lv in LEVELS}
        rows.append(f"| {name} | {n} | {q} | {8 * pred / n:.2f} | {mode} | {8 * index_order / n:.2f} | "
                    f"{info['geometry_bpv']:.2f} | "
                    + " | ".join(f"{8 * (draco[lv] - conn[lv]) / n:.2f}" for lv in LEVELS) + " | "
                    + f"{info['bpv']:.2f} | " + " | ".join(f"{8 * draco[lv] / n:.2f}" for lv in LEVELS) + " |")
    return rows


def draco_curve(V, F):
    """Per level: (rms, bytes) over :data:`DRACO_BITS`."""
    curves = {}
    for lv in LEVELS:
        pts = []
        for q in DRACO_BITS:
            size, V2, F2 = draco_round_trip(V, F, q, lv)
            pts.append((metrics.surface_error(V, F, V2, F2)["rms"], size))
        curves[lv] = pts
    return curves


def equal_rms(name, V, F):
    rows = []
    n = len(V)
    curves = draco_curve(V, F)
    for e in ERRORS:
        r = codec.encode(V, F, codec.Settings(max_error=e))
        W, G = codec.decode(r.blob)
        rms = metrics.surface_error(r.vertices, r.faces, W, G)["rms"]
        draco = min(interpolate_loglog(rms, [p[0] for p in curves[lv]], [p[1] for p in curves[lv]])
                    for lv in LEVELS)
        rows.append(f"| {name} | {n} | {e:g} | {r.mode} | {rms:.3g} | {8 * len(r.blob) / n:.2f} | "
                    f"{8 * draco / n:.2f} | {len(r.blob) / draco:.2f} |")
    return rows


def main():
    print("Same grid (q bits over the longest side), bits per vertex:\n")
    print("| mesh | V | q | PRED | mode | PRED modes 0, 1 | spectralc geometry | Draco geometry cl7 | cl10 "
          "| spectralc file | Draco file cl7 | cl10 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    meshes = {}
    for name in SHARED:
        m = spectralc.read(str(MESH_DIR / name))
        meshes[name] = (m.vertices, m.faces)
        for row in same_grid(name, m.vertices, m.faces):
            print(row, flush=True)
    synthetic = low_poly()
    for name, (V, F) in synthetic.items():
        for row in same_grid(name, V, F):
            print(row, flush=True)
    print("\nWhole files at equal surface RMS (spectralc's default mode \"auto\"), bits per vertex:\n")
    print("| mesh | V | --max-error | mode chosen | rms reached | spectralc | Draco (best of cl 7, 10) | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for name in ("fandisk.obj", "spot.obj"):
        for row in equal_rms(name, *meshes[name]):
            print(row, flush=True)
    for name, (V, F) in synthetic.items():
        for row in equal_rms(name, V, F):
            print(row, flush=True)


if __name__ == "__main__":
    main()
