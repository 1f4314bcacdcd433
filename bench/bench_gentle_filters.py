"""Gentle smoothing defaults against MeshLab's, and polynomial (Chebyshev) filters against exact ones.

Usage::

    OPENBLAS_NUM_THREADS=1 python bench/bench_gentle_filters.py [--repeats 3] [--meshes DIR]
                                                                [--out bench/results/gentle_filters.md]

Part 1: bounding-box diagonal and volume kept by each smoothing method's default, next to the
old implicit default (t = 1e-3 · diagonal², 10 solves, what `smooth --method implicit` did) and
pymeshlab's default Laplacian smoothing (3 steps, cotangent weights), with times.

Part 2: heat and smooth-steps filters applied as a Chebyshev polynomial of the operator. On a mesh
below the dense limit the reference is the dense spectral filter (and its time); on horse it is
scipy's ``expm_multiply`` (Al-Mohy & Higham), the dense solve being out of reach (8n² bytes = 19 GB).
Times are medians over ``--repeats`` runs.
"""

from __future__ import annotations

from timing import median_time  # bench/timing.py, beside this script

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import expm_multiply

from spectralc import mesh_io
from spectralc.filtering import (
    apply_response,
    filter_mesh,
    heat_response,
    smooth_steps_response,
    spectral_basis,
)
from spectralc.laplacian import operator_pair
from spectralc.quiet import native_stdout_to_stderr
from spectralc.smoothing import METHODS, implicit_fairing, mean_edge_length, smooth

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
MESHES = ["sample_meshes/spot.obj", "sample_meshes/fandisk.obj", "sample_meshes/cheburashka.obj",
          "sample_meshes/suzanne.obj", "SHARED/horse.ply", "SHARED/stanford-bunny.obj", "SHARED/cow.obj"]
CLOSED = {"spot", "fandisk", "cheburashka", "horse", "cow"}


def volume(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def diagonal(V):
    return float(np.linalg.norm(np.ptp(V, axis=0)))


def old_implicit_default(V, F):
    """What `smooth --method implicit` did before: t = 1e-3·diag² absolute, 10 solves."""
    t = 1e-3 * diagonal(V) ** 2
    return implicit_fairing(V, F, time=t / mean_edge_length(V, F) ** 2, iterations=10)


def meshlab_default(V, F):
    import pymeshlab

    with native_stdout_to_stderr():
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F))
        start = time.perf_counter()
        ms.apply_coord_laplacian_smoothing()
        seconds = time.perf_counter() - start
        return ms.current_mesh().vertex_matrix(), seconds


def shrink_row(name, V, F, repeats):
    closed = name in CLOSED
    cells = []

    def kept(X):
        d = diagonal(X) / diagonal(V)
        v = volume(X, F) / volume(V, F) if closed else float("nan")
        return f"{100 * d:.1f} / {'—' if not closed else f'{100 * v:.1f}'}"

    for method in METHODS:
        seconds, X = median_time(lambda: smooth(V, F, method=method), repeats)
        cells.append(f"{kept(X)} ({seconds:.2f} s)")
    seconds, X = median_time(lambda: old_implicit_default(V, F), 1)
    cells.append(f"{kept(X)}")
    runs = [meshlab_default(V, F) for _ in range(repeats)]
    cells.append(f"{kept(runs[-1][0])} ({statistics.median(r[1] for r in runs):.2f} s)")
    return f"| {name} | {len(V):,} | " + " | ".join(cells) + " |"


def relative(A, B):
    return float(np.abs(A - B).max() / np.abs(B).max())


def polynomial_rows(name, V, F, repeats, dense):
    rows = []
    h2 = mean_edge_length(V, F) ** 2
    cases = [("tutte", 5.0, heat_response(5.0)), ("tutte", None, smooth_steps_response(10)),
             ("cotangent", 0.5 * h2, heat_response(0.5 * h2))]
    bases = {}
    for laplacian, t, response in cases:
        seconds, result = median_time(lambda: filter_mesh(V, F, response, laplacian), repeats)
        if dense:
            if laplacian not in bases:
                start = time.perf_counter()
                bases[laplacian] = (spectral_basis(V, F, laplacian), time.perf_counter() - start)
            basis, dense_seconds = bases[laplacian]
            reference = apply_response(basis, V, response)
            peer = f"dense eigh {dense_seconds:.1f} s (solve once)"
        else:
            L, mass = operator_pair(laplacian, V, F)
            A = (sp.diags(1.0 / mass) @ L).tocsr()
            if t is not None:
                peer_seconds, reference = median_time(lambda: expm_multiply(-t * A, V), repeats)
                peer = f"expm_multiply {peer_seconds:.2f} s"
            else:
                start = time.perf_counter()
                reference = V.copy()
                for _ in range(10):
                    reference = reference - 0.5 * (A @ reference)
                peer = f"10 explicit steps {time.perf_counter() - start:.3f} s"
        rows.append(f"| {name} ({len(V):,}) | {laplacian} | {response.description} | {result.fit.degree} | "
                    f"{result.fit.error:.1e} | {seconds:.3f} | {peer} | {relative(result.vertices, reference):.1e} |")
    return rows


def resolve(entry, shared):
    return Path(str(entry).replace("SHARED", str(shared))) if "SHARED" in entry else ROOT / entry


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--meshes", default=str(SHARED))
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "gentle_filters.md"))
    args = parser.parse_args()
    threads = os.environ.get("OPENBLAS_NUM_THREADS")
    command = (f"OPENBLAS_NUM_THREADS={threads} " if threads else "") + "python " + " ".join(
        [os.path.relpath(__file__, ROOT)] + sys.argv[1:])
    load_before = os.getloadavg()[0]

    lines = ["# Gentle smoothing defaults and polynomial filters", "",
             f"Command: `{command}`", "",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; shared with "
             f"other jobs (load average {load_before:.1f} at the start). Times are medians of {args.repeats} runs.", "",
             "## Smoothing defaults: bbox diagonal / volume kept (%), and time", "",
             "Volume only for closed meshes. `old implicit` is the previous `smooth --method implicit` default "
             "(t = 1e-3·diagonal², 10 solves). pymeshlab: `apply_coord_laplacian_smoothing()` with its defaults "
             "(3 steps, cotangent weights), time of the filter call alone.", "",
             "| mesh | vertices | laplacian (3 steps) | taubin (10 pairs) | implicit (t = ½ h̄², 1 solve) "
             "| old implicit | pymeshlab default |",
             "|---|---:|---|---|---|---|---|"]
    meshes = []
    for entry in MESHES:
        path = resolve(entry, args.meshes)
        if not path.exists():
            print(f"skipping {path} (not found)", file=sys.stderr)
            continue
        mesh = mesh_io.read(path)
        meshes.append((path.stem, mesh.vertices, mesh.faces))
    for name, V, F in meshes:
        lines.append(shrink_row(name, V, F, args.repeats))
        print(lines[-1], file=sys.stderr)

    lines += ["", "## Heat and smooth-steps filters as a Chebyshev polynomial of M⁻¹L", "",
              "`degree` and `gain error` are the fitted polynomial's (the bound on |f − p| / max |f| over "
              "[0, Gershgorin λ_max]); `max diff` is max |ours − reference| / max |reference| over the vertices. "
              "On spot the reference is the dense spectral filter; on horse, scipy's expm_multiply (heat) or the "
              "explicit steps themselves (smooth-steps).", "",
              "| mesh | operator | response | degree | gain error | ours (s) | reference | max diff |",
              "|---|---|---|---:|---:|---:|---|---:|"]
    for name, V, F in meshes:
        if name == "spot":
            lines += polynomial_rows(name, V, F, args.repeats, dense=True)
        elif name == "horse":
            lines += polynomial_rows(name, V, F, args.repeats, dense=False)
    lines.append("")
    lines.append(f"Load average at the end: {os.getloadavg()[0]:.1f}.")
    text = "\n".join(lines) + "\n"
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
