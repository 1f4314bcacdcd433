"""What the error metric costs: far-apart pairs, the exact engine, a small mesh's rate control.

Three tables, each timed in one run (medians of ``--repeats``):

1. ``compare`` on pairs that do not line up (shared meshes: cheburashka, a
   6,669-vertex figure, against horse; against itself scaled x10; against
   itself moved three diagonals away), with ``metrics.surface_error`` at the
   default 60,000 samples. The peer is the same call with pymeshlab searching
   every sample (the code before the search radius), on ``--peer-samples``
   samples only, since at 60,000 it runs for minutes.
2. The exact engine against pymeshlab on the same samples (a noisy copy of
   each mesh, noise 2e-4 of the diagonal): seconds and the largest relative
   difference of rms, mean and max.
3. Rate control on a ~1,000-vertex mesh (spot decimated by pymeshlab), in
   process: the search alone (analysis excluded), wall and CPU time, next
   to DracoPy's encode plus decode of the same mesh at its default 11 bits.
   Run it on the tree before a change too for the comparison (it uses only
   ``analysis.analyse`` and ``rate_control.encode_for_error``).

Usage::

    python bench/bench_metric_speed.py [--repeats 3] [--peer-samples 2000]
"""

from __future__ import annotations

from timing import median_time  # bench/timing.py, beside this script

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import spectralc
from spectralc import metrics, rate_control
from spectralc.analysis import analyse

HERE = Path(__file__).resolve().parent
MESH_DIR = HERE.parent.parent / "shared" / "meshes"
ENGINE_MESHES = ("spot.obj", "fandisk.obj", "cheburashka.obj", "stanford-bunny.obj", "horse.ply")
DEFAULT_RMS = 1.9e-4


def _unbounded_pymeshlab(V, F, W, G, samples):
    """The metric as it was: pymeshlab searching every sample up to the larger diagonal."""
    import pymeshlab

    maxdist = max(metrics.bbox_diagonal(V), metrics.bbox_diagonal(W))
    ms = pymeshlab.MeshSet(verbose=False)
    ms.add_mesh(pymeshlab.Mesh(W, G))
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=metrics.face_samples(V, F, samples)))
    return ms.get_hausdorff_distance(sampledmesh=1, targetmesh=0, samplevert=True, sampleedge=False,
                                     sampleface=False, samplenum=samples, maxdist=pymeshlab.PureValue(maxdist))


def far_apart(repeats, peer_samples):
    figure = spectralc.read(MESH_DIR / "cheburashka.obj")
    horse = spectralc.read(MESH_DIR / "horse.ply")
    V, F = figure.vertices, figure.faces
    diag = metrics.bbox_diagonal(V)
    pairs = {"figure vs horse": (horse.vertices, horse.faces), "figure vs figure x10": (10 * V, F),
             "figure vs figure moved 3 diagonals": (V + [3 * diag, 0, 0], F)}
    print("| pair | surface_error s (60k samples) | rms | far fraction | peer: unbounded pymeshlab, "
          f"{peer_samples} samples, one direction, s |")
    print("|---|---|---|---|---|")
    for label, (W, G) in pairs.items():
        seconds, err = median_time(lambda: metrics.surface_error(V, F, W, G), repeats)
        peer = max(median_time(lambda: _unbounded_pymeshlab(V, F, W, G, peer_samples), 1)[0],
                   median_time(lambda: _unbounded_pymeshlab(W, G, V, F, peer_samples), 1)[0])
        print(f"| {label} | {seconds:.2f} | {err['rms']:.4g} | {err['far_fraction']:.3f} | {peer:.2f} |",
              flush=True)


def engines(repeats):
    print("| mesh | vertices | pymeshlab s | exact s | largest relative difference (rms, mean, max) |")
    print("|---|---|---|---|---|")
    for name in ENGINE_MESHES:
        mesh = spectralc.read(MESH_DIR / name)
        V, F = mesh.vertices, mesh.faces
        W = V + np.random.default_rng(1).normal(size=V.shape) * 2e-4 * metrics.bbox_diagonal(V)
        t_ref, ref = median_time(lambda: metrics.surface_error(V, F, W, F), repeats)
        t_fast, fast = median_time(lambda: metrics.surface_error(V, F, W, F, engine="exact"), repeats)
        diff = max(abs(fast[k] - ref[k]) / ref[k] for k in ("rms", "mean", "max"))
        print(f"| {Path(name).stem} | {len(V)} | {t_ref:.2f} | {t_fast:.2f} | {diff:.1e} |", flush=True)


def small_mesh(repeats):
    import DracoPy
    from small_meshes import decimated_spot  # bench/small_meshes.py, beside this script

    V, F = decimated_spot()
    a = analyse(V, F, workers=1)
    seconds, r = median_time(lambda: rate_control.encode_for_error(a, DEFAULT_RMS, keep=1.0), repeats)
    # CPU time is steadier than wall time on a shared machine.
    cpu, _ = median_time(lambda: rate_control.encode_for_error(a, DEFAULT_RMS, keep=1.0), repeats,
                          time.process_time)

    def draco():
        blob = DracoPy.encode(V, F, quantization_bits=11, compression_level=7)
        return DracoPy.decode(blob)

    t_draco, _ = median_time(draco, repeats)
    print("| mesh | vertices | rate control s (in process) | CPU s | measurements | bytes | "
          "DracoPy encode + decode s |")
    print("|---|---|---|---|---|---|---|")
    print(f"| spot decimated | {len(V)} | {seconds:.3f} | {cpu:.3f} | {len(r.trials)} | {len(r.blob)} | "
          f"{t_draco:.4f} |", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--peer-samples", type=int, default=2000)
    parser.add_argument("--only", choices=["far", "engines", "small"], nargs="*")
    args = parser.parse_args(argv)
    only = set(args.only or ("far", "engines", "small"))
    if "far" in only:
        far_apart(args.repeats, args.peer_samples)
    if "engines" in only:
        engines(args.repeats)
    if "small" in only:
        small_mesh(args.repeats)
    print(f"(load average at the end: {', '.join(f'{x:.1f}' for x in __import__('os').getloadavg())})",
          file=sys.stderr)


if __name__ == "__main__":
    main()
