"""Benchmark mesh reading against trimesh and pymeshlab, and the size of decoded output; print markdown.

Reading: in one warm process, the median of several reads of each file,
for :func:`spectralc.mesh_io.read` (which also validates, drops unreferenced
vertices and merges shared positions), ``trimesh.load(process=False)`` and
``pymeshlab.MeshSet.load_new_mesh``, all measured in the same run. A
~1M-triangle mesh (horse subdivided twice) is written as binary PLY and as
OBJ to show how the readers scale.

Output: a default encode of horse, decoded and written as OBJ and PLY with
``precision="float64"`` (the old output) and ``"auto"``; sizes and the
largest rounding error relative to the quantization step.

Usage::

    python bench/bench_io.py [--meshes DIR] [--repeats N] > bench/results/io.md
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import pymeshlab
import trimesh

import spectralc
from spectralc import codec, mesh_io

MESHES = ("stanford-bunny.obj", "horse.ply", "fandisk.obj", "spot.obj", "cheburashka.obj", "cow.obj", "suzanne.obj")


def median_seconds(func, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def pymeshlab_load(path):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(path))
    return ms


def read_table(paths, repeats):
    rows = ["| file | vertices | faces | spectralc | trimesh | pymeshlab | spectralc / trimesh | spectralc / pymeshlab |",
            "|---|---|---|---|---|---|---|---|"]
    for path in paths:
        m = mesh_io.read(path)
        ours = median_seconds(lambda: mesh_io.read(path), repeats)
        tm = median_seconds(lambda: trimesh.load(path, process=False, force="mesh"), repeats)
        ml = median_seconds(lambda: pymeshlab_load(path), repeats)
        rows.append(f"| {path.name} | {len(m.vertices):,} | {len(m.faces):,} | {ours * 1e3:.1f} ms | {tm * 1e3:.1f} ms "
                    f"| {ml * 1e3:.1f} ms | {ours / tm:.2f} | {ours / ml:.2f} |")
    return rows


def output_table(horse):
    m = mesh_io.read(horse)
    blob = spectralc.encode(m.vertices, m.faces)
    info = codec.read_params(blob)
    step = info["step"] * info["diagonal"]
    V, F = spectralc.decode(blob)
    rows = [f"Default encode of {horse.name}: relative step {info['step']:.3g}, absolute step {step:.3g}.", "",
            "| format | float64 bytes | auto bytes | ratio | auto's max rounding / step |", "|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in ("obj", "ply"):
            full = mesh_io.to_bytes(V, F, fmt, precision="float64")
            auto = mesh_io.to_bytes(V, F, fmt, precision="auto", step=step)
            path = Path(tmp) / f"auto.{fmt}"
            path.write_bytes(auto)
            error = np.abs(mesh_io.read(path, merge=False, keep_unreferenced=True).vertices - V).max()
            rows.append(f"| {fmt.upper()} | {len(full):,} | {len(auto):,} | {len(auto) / len(full):.2f} "
                        f"| {error / step:.2g} |")
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", type=Path, default=Path(__file__).resolve().parents[1].parent / "shared" / "meshes")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    paths = [args.meshes / name for name in MESHES if (args.meshes / name).exists()]
    with tempfile.TemporaryDirectory() as tmp:
        horse = mesh_io.read(args.meshes / "horse.ply")
        V, F = trimesh.remesh.subdivide(horse.vertices, horse.faces)
        V, F = trimesh.remesh.subdivide(V, F)
        big = [Path(tmp) / "horse-x16.ply", Path(tmp) / "horse-x16.obj"]
        for path in big:
            mesh_io.write(path, V, F)
        lines = ["# Mesh reading and output size", "",
                 f"Command: `python bench/bench_io.py --repeats {args.repeats}`. Machine: {platform.machine()}, "
                 f"{os.cpu_count()} cores, shared with other jobs (ratios travel, absolute times do not). "
                 f"Median of {args.repeats} warm in-process reads; every reader measured in the same run.", "",
                 "## Reading", ""]
        lines += read_table(paths + big, args.repeats)
    lines += ["", "`horse-x16` is horse subdivided twice (1.55M triangles), written by spectralc.", "",
              "## Decoded output: digits the error needs", ""]
    lines += output_table(args.meshes / "horse.ply")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
