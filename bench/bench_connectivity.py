"""Benchmark the connectivity coder against Draco; print a markdown report.

For each mesh (read with :func:`spectralc.mesh_io.read`, which merges
duplicate positions as the codec does) it reports the connectivity bits per
vertex of spectralc, with and without ``preserve_order``, and of Draco
(``DracoPy.encode(points, faces, quantization_bits=1)``, whose geometry
then costs next to nothing; the smaller of compression levels 1 and 10 is
kept). It then times encode and decode on a ~1M-triangle mesh (the horse
subdivided twice), median of several runs.

Usage::

    python bench/bench_connectivity.py [--meshes DIR] [--repeats N] > bench/results/connectivity.md
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import DracoPy
import numpy as np
import trimesh

from spectralc import connectivity, mesh_io

MESHES = ("stanford-bunny.obj", "horse.ply", "fandisk.obj", "spot.obj", "cheburashka.obj", "cow.obj", "suzanne.obj")


def draco_bpv(V, F):
    """Smallest Draco size in bits per vertex with 1-bit positions (levels 1 and 10)."""
    sizes = [
        len(DracoPy.encode(V, F, quantization_bits=1, compression_level=level))
        for level in (1, 10)
    ]
    return 8 * min(sizes) / len(V)


def spectralc_bpv(F, n, preserve_order=False):
    payload, _ = connectivity.encode(F, n, preserve_order=preserve_order)
    return 8 * len(payload) / n, connectivity.describe(payload)


def timed(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", default=str(Path(__file__).resolve().parents[2] / "shared" / "meshes"))
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    # Warm the numba cache so compile time is not timed.
    connectivity.decode(connectivity.encode(np.array([[0, 1, 2], [0, 2, 1]]), 3)[0])

    print("# Connectivity coder vs Draco\n")
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"Machine: {platform.machine()}, {os.cpu_count()} cores, shared with other jobs "
          f"(load average {load} at the start; timings are medians of {args.repeats} runs).\n")
    print("| mesh | vertices | faces | spectralc bpv | Draco bpv | ratio | preserve-order bpv | coded as |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for name in MESHES:
        path = os.path.join(args.meshes, name)
        if not os.path.exists(path):
            continue
        mesh = mesh_io.read(path)
        V, F = mesh.vertices, mesh.faces
        ours, info = spectralc_bpv(F, len(V))
        ours_po, _ = spectralc_bpv(F, len(V), preserve_order=True)
        draco = draco_bpv(V, F)
        how = (f"{info['edgebreaker_components']} EB comp., {info['holes']} holes, "
               f"{info['handles']} handles, {info['fallback_faces']} fallback faces")
        print(f"| {name} | {len(V)} | {len(F)} | {ours:.3f} | {draco:.3f} | {ours / draco:.2f} "
              f"| {ours_po:.2f} | {how} |")

    horse = mesh_io.read(os.path.join(args.meshes, "horse.ply"))
    V, F = trimesh.remesh.subdivide(horse.vertices, horse.faces)
    V, F = trimesh.remesh.subdivide(V, F)
    n = len(V)
    t_enc, (payload, _) = timed(lambda: connectivity.encode(F, n), args.repeats)
    t_dec, (G, _) = timed(lambda: connectivity.decode(payload), args.repeats)
    if G.shape != F.shape:
        raise SystemExit("large mesh did not round-trip")
    t_draco, _ = timed(lambda: DracoPy.encode(V, F, quantization_bits=1), 1)
    print(f"\nLarge mesh: horse subdivided twice, {n} vertices, {len(F)} faces, "
          f"{8 * len(payload) / n:.3f} bpv.\n")
    print("| step | median seconds |")
    print("|---|---:|")
    print(f"| spectralc encode | {t_enc:.2f} |")
    print(f"| spectralc decode | {t_dec:.2f} |")
    print(f"| Draco encode (1 run, for scale) | {t_draco:.2f} |")
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\nLoad average at the end: {load}.\n")
    print("Notes:\n")
    print("- bpv = 8 x payload bytes / vertices; the spectralc payload is self-describing "
          "(header, handle/hole/split lists, range-coded CLERS symbols, fallback section).")
    print("- Draco is `DracoPy.encode(V, F, quantization_bits=1, compression_level=L)`, the "
          "smaller of L = 1 and 10, so its figure includes a few bytes of header and 1-bit "
          "positions.")
    print("- spectralc codes the CLERS symbols last to first, with the valences at the gate "
          "(exact at the tip of a C when decoding backwards) as contexts: "
          "`spectralc/_connectivity_symbols.py`.")
    print("- preserve-order adds the input permutation (delta + lzma).")
    print(f"\nCommand: `python bench/bench_connectivity.py --repeats {args.repeats} "
          "> bench/results/connectivity.md`")


if __name__ == "__main__":
    main()
