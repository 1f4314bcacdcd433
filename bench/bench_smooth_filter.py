"""Benchmark of `filter` (sparse lowpass on horse) and `smooth` (10 iterations on ~1M vertices vs pymeshlab).

Usage (on an otherwise idle machine: the eigensolver uses both cores through BLAS)::

    python bench/bench_smooth_filter.py [--repeats 3] [--horse ../shared/meshes/horse.ply]
                                        [--out bench/results/smooth_filter.md]

Each eigensolve runs in a fresh subprocess so that its peak resident memory
(``ru_maxrss``) is its own. Times are medians over ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from spectralc import mesh_io
from spectralc.filtering import apply_response, lowpass_response, spectral_basis
from spectralc.quiet import native_stdout_to_stderr
from spectralc.smoothing import laplacian_smooth, taubin_smooth, umbrella_operator

HORSE = str(Path(__file__).resolve().parents[2] / "shared" / "meshes" / "horse.ply")
LOWPASS_K = 300
ITERATIONS = 10


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports KiB


def child_eigensolve(path, k):
    """One lowpass-k cotangent filter; prints a JSON line with times and memory."""
    mesh = mesh_io.read(path)
    baseline = peak_rss_mb()
    start = time.perf_counter()
    basis = spectral_basis(mesh.vertices, mesh.faces, "cotangent", k=k, solver="sparse")
    solved = time.perf_counter()
    apply_response(basis, mesh.vertices, lowpass_response(k))
    done = time.perf_counter()
    print(json.dumps({
        "vertices": len(mesh.vertices), "eig_seconds": solved - start, "filter_seconds": done - solved,
        "baseline_mb": baseline, "peak_mb": peak_rss_mb(), "lambda_max": float(basis.eigenvalues[-1]),
    }))


def run_eigensolves(path, k, repeats):
    runs = []
    for _ in range(repeats):
        out = subprocess.run([sys.executable, __file__, "--child-eig", path, "--k", str(k)],
                             check=True, capture_output=True, text=True).stdout
        runs.append(json.loads(out.strip().splitlines()[-1]))
    return runs


def subdivided_horse(path, times=2):
    import trimesh

    mesh = mesh_io.read(path)
    V, F = mesh.vertices, mesh.faces
    for _ in range(times):
        V, F = trimesh.remesh.subdivide(V, F)
    return np.asarray(V), np.asarray(F)


def torus(major, minor, R=1.0, r=0.35, noise=1e-3):
    """A noisy major × minor torus grid (exactly major·minor vertices)."""
    u, v = np.meshgrid(np.arange(major), np.arange(minor), indexing="ij")
    a, b = 2 * np.pi * u.ravel() / major, 2 * np.pi * v.ravel() / minor
    V = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], axis=1)
    V += noise * np.random.default_rng(0).standard_normal(V.shape)
    i, j = u.ravel(), v.ravel()
    idx = lambda p, q: (p % major) * minor + (q % minor)
    F = np.concatenate([np.stack([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], 1),
                        np.stack([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)], 1)])
    return V, F


def timed(function, repeats):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times, result


def pymeshlab_timed(V, F, filter_name, repeats, **params):
    """Median time of the filter call alone (mesh already loaded into a fresh MeshSet each run)."""
    import pymeshlab

    times, result = [], None
    for _ in range(repeats):
        with native_stdout_to_stderr():
            ms = pymeshlab.MeshSet()
            ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F))
            start = time.perf_counter()
            getattr(ms, filter_name)(**params)
            times.append(time.perf_counter() - start)
            result = ms.current_mesh().vertex_matrix()
    return statistics.median(times), times, result


def smoothing_rows(name, V, F, repeats):
    diagonal = float(np.linalg.norm(np.ptp(V, axis=0)))
    build, _, _ = timed(lambda: umbrella_operator(V, F), repeats)
    ours_lap, _, _ = timed(lambda: laplacian_smooth(V, F, iterations=ITERATIONS), repeats)
    ours_tau, _, tau = timed(lambda: taubin_smooth(V, F, iterations=ITERATIONS), repeats)
    pml_lap, _, _ = pymeshlab_timed(V, F, "apply_coord_laplacian_smoothing", repeats,
                                    stepsmoothnum=ITERATIONS, cotangentweight=False)
    pml_tau, _, pml_tau_v = pymeshlab_timed(V, F, "apply_coord_taubin_smoothing", repeats,
                                            lambda_=0.5, mu=-0.53, stepsmoothnum=ITERATIONS)
    agreement = float(np.abs(tau - pml_tau_v).max() / diagonal)
    return {
        "mesh": name, "vertices": len(V), "faces": len(F), "operator_build": build,
        "ours_laplacian": ours_lap, "pymeshlab_laplacian": pml_lap,
        "ours_taubin": ours_tau, "pymeshlab_taubin": pml_tau, "taubin_max_diff_over_diag": agreement,
    }


def markdown(command, eig_runs, smooth_rows, load_before, load_after, repeats):
    med = lambda key: statistics.median(r[key] for r in eig_runs)
    lines = [
        "# smooth / filter benchmark",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}. "
        f"The machine was shared with other jobs: load average {load_before:.1f} before, {load_after:.1f} after.",
        f"Medians of {repeats} runs.",
        "",
        f"## Lowpass with the {LOWPASS_K} lowest cotangent eigenvectors (manifold harmonics), horse",
        "",
        "Shift-invert Lanczos (`eigenbasis.sparse_lowest_eigenpairs`, `L e = λ M e`), each run in a fresh process.",
        "",
        "| vertices | eigensolver (s) | projection + reconstruction (s) | peak RSS (MB) | RSS before solve (MB) |",
        "|---:|---:|---:|---:|---:|",
        f"| {eig_runs[0]['vertices']:,} | {med('eig_seconds'):.1f} | {med('filter_seconds'):.2f} | "
        f"{med('peak_mb'):.0f} | {med('baseline_mb'):.0f} |",
        "",
        "Eigensolver runs (s): " + ", ".join(f"{r['eig_seconds']:.1f}" for r in eig_runs),
        "",
        f"## Smoothing, {ITERATIONS} iterations, uniform weights",
        "",
        "Ours: the whole `laplacian_smooth` / `taubin_smooth` call (validation, operator build, iterations). "
        "pymeshlab: the filter call alone, on a mesh already in a `MeshSet` (MeshLab's Laplacian takes "
        "the step 2d/(2d+1), see tests/test_smoothing.py; its Taubin is ours).",
        "",
        "| mesh | vertices | operator build (s) | ours Laplacian (s) | pymeshlab Laplacian (s) | ours Taubin (s) "
        "| pymeshlab Taubin (s) | Taubin max diff / bbox diag |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in smooth_rows:
        lines.append(
            f"| {r['mesh']} | {r['vertices']:,} | {r['operator_build']:.2f} | {r['ours_laplacian']:.2f} | "
            f"{r['pymeshlab_laplacian']:.2f} | {r['ours_taubin']:.2f} | {r['pymeshlab_taubin']:.2f} | "
            f"{r['taubin_max_diff_over_diag']:.1e} |"
        )
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horse", default=HORSE)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--k", type=int, default=LOWPASS_K)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "smooth_filter.md"))
    parser.add_argument("--child-eig", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child_eig:
        child_eigensolve(args.child_eig, args.k)
        return

    threads = os.environ.get("OPENBLAS_NUM_THREADS")
    command = (f"OPENBLAS_NUM_THREADS={threads} " if threads else "") + "python " + " ".join(
        [os.path.relpath(__file__)] + sys.argv[1:])
    load_before = os.getloadavg()[0]
    eig_runs = run_eigensolves(args.horse, args.k, args.repeats)
    print(f"eigensolver: {[round(r['eig_seconds'], 1) for r in eig_runs]} s", file=sys.stderr)
    rows = [smoothing_rows("horse, subdivided twice", *subdivided_horse(args.horse), args.repeats),
            smoothing_rows("torus 1000 x 1000", *torus(1000, 1000), args.repeats)]
    text = markdown(command, eig_runs, rows, load_before, os.getloadavg()[0], args.repeats)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        fh.write(text)
    print(text)


if __name__ == "__main__":
    main()
