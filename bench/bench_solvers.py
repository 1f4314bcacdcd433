"""What one patch's eigendecomposition costs with each LAPACK route (one BLAS thread, medians).

The patch is horse's median-sized METIS patch at P = 600 (Kirchhoff operator).
The decoder's route is ``dsytrd`` + ``dstedc`` + the reflectors applied to a
few vectors (``eigenbasis.Tridiagonalisation``); the encoder's is
``eigh(driver="evd")``, which is the same plus forming all eigenvectors.

Usage::

    python bench/bench_solvers.py [--repeats 7]
    python bench/bench_solvers.py --file big.spc --patches 40   # a file's own patches and kept counts

With ``--file``, every sampled patch of that file is rebuilt by both decoder
routes (divide and conquer for all pairs; MRRR for the kept ones; the
``SOLV`` route as decoded, shift-invert Lanczos for the patches wanting few
pairs), alternately, and the table sums their CPU seconds
(``time.process_time``, which a loaded machine inflates far less than wall time).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

import spectralc
from spectralc import eigenbasis, transform

MESH = Path(__file__).resolve().parent.parent.parent / "shared" / "meshes" / "horse.ply"


def median_ms(f, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def file_routes(path, n_patches, repeats):
    """CPU seconds of both decoder routes over ``n_patches`` evenly spaced patches of a file, with its kept counts."""
    from spectralc import bitstream, connectivity

    _, sections, _ = bitstream.read_sections(Path(path).read_bytes())
    params = bitstream.unpack_params(sections["PARM"])
    faces, n = connectivity.decode(sections["CONN"])
    members, local_edges = transform.patch_layout(faces, n, params.patch_size)
    sizes = np.array([len(m) for m in members], dtype=np.int64)
    counts = bitstream.unpack_keep(sections["KEEP"], sizes, params.keep)
    chosen = np.linspace(0, len(members) - 1, n_patches).astype(int)
    lowest = eigenbasis.lowest_pairs_patches(counts, sizes, eigenbasis.unpack_solver_section(sections.get("SOLV")))
    # (name, lowest_pairs, SHIFT_INVERT_MAX_PAIRS): the default route, MRRR alone, the SOLV route as decoded.
    routes = (("divide and conquer, all pairs (no SOLV)", False, 0), ("MRRR, kept pairs (SOLV before shift-invert)",
              True, 0), ("SOLV route: shift-invert Lanczos up to "
                         f"{eigenbasis.SHIFT_INVERT_MAX_PAIRS} pairs, else MRRR", True, None))
    cpu = [0.0] * len(routes)
    limit = eigenbasis.SHIFT_INVERT_MAX_PAIRS
    unverified = eligible = 0
    with threadpool_limits(1):
        for _ in range(repeats):
            for p in chosen:
                for i, (_, low, pairs) in enumerate(routes):
                    eigenbasis.SHIFT_INVERT_MAX_PAIRS = limit if pairs is None else pairs
                    t = time.process_time()
                    transform.synthesise_patch(params.laplacian, local_edges[p], int(sizes[p]),
                                               np.ones((int(counts[p]), 3)), {}, lowest_pairs=low and lowest[p])
                    cpu[i] += time.process_time() - t
                eigenbasis.SHIFT_INVERT_MAX_PAIRS = limit
        for p in chosen:
            k = int(counts[p])
            if lowest[p] and k + 1 <= limit and k + 1 < sizes[p] - 1:
                K, _, scale = transform.patch_operator(params.laplacian, local_edges[p], int(sizes[p]))
                eligible += 1
                unverified += eigenbasis.lowest_sparse_eigenpairs(sp.csr_matrix(K), k + 1, scale) is None
    print(f"Command: `python bench/bench_solvers.py --file {path} --patches {n_patches} --repeats {repeats}` "
          f"(one BLAS thread, load average {os.getloadavg()[0]:.1f}; {len(members)} patches, "
          f"kept {counts.sum() / sizes.sum():.1%} of the coefficients, the sampled ones "
          f"{counts[chosen].sum() / sizes[chosen].sum():.1%}; {lowest[chosen].mean():.0%} of the sampled patches "
          f"in SOLV, {eligible} of them shift-invert's, {unverified} of those failed its inertia check)\n")
    print("| route | CPU ms per patch | ratio |\n|---|---|---|")
    per = [1e3 * v / (repeats * len(chosen)) for v in cpu]
    for (name, _, _), ms in zip(routes, per):
        print(f"| {name} | {ms:.1f} | {ms / per[0]:.2f}× |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--file", help="time both decoder routes on this file's own patches")
    ap.add_argument("--patches", type=int, default=40)
    args = ap.parse_args()
    if args.file:
        file_routes(args.file, args.patches, args.repeats)
        return
    mesh = spectralc.read(MESH)
    members, local_edges = transform.patch_layout(mesh.faces, len(mesh.vertices), 600)
    p = int(np.argsort([len(m) for m in members])[len(members) // 2])
    K, _, _ = transform.patch_operator("kirchhoff", local_edges[p], len(members[p]))
    n, r = len(K), args.repeats
    t = eigenbasis.Tridiagonalisation(K)
    lam, Z = eigenbasis.tridiagonal_eigenpairs(t.d, t.e)
    few = Z[:, :3]
    rows = [
        ("eigh, driver evd (the encoder)", lambda: sla.eigh(K, driver="evd", check_finite=False)),
        ("eigh, driver evr", lambda: sla.eigh(K, driver="evr", check_finite=False)),
        ("eigh evr, lowest n/8 pairs", lambda: sla.eigh(K, subset_by_index=[0, n // 8], driver="evr",
                                                         check_finite=False)),
        ("eigh evx, lowest n/8 pairs", lambda: sla.eigh(K, subset_by_index=[0, n // 8], driver="evx",
                                                         check_finite=False)),
        ("eigh evd, float32", lambda: sla.eigh(K.astype(np.float32), driver="evd", check_finite=False)),
        ("dsytrd (Tridiagonalisation)", lambda: eigenbasis.Tridiagonalisation(K)),
        ("dstedc, all vectors (tridiagonal_eigenpairs)", lambda: eigenbasis.tridiagonal_eigenpairs(t.d, t.e)),
        ("dstemr, all vectors", lambda: sla.eigh_tridiagonal(t.d, t.e, lapack_driver="stemr")),
        ("dstemr, lowest n/8", lambda: sla.eigh_tridiagonal(t.d, t.e, select="i", select_range=(0, n // 8),
                                                             lapack_driver="stemr")),
        ("reflectors applied to all n vectors (dormqr)", lambda: t.apply(Z)),
        ("reflectors applied to 3 vectors", lambda: t.apply(few)),
        ("decoder patch solve (synthesise_patch, all kept)",
         lambda: transform.synthesise_patch("kirchhoff", local_edges[p], n, np.ones((n, 3)), {})),
    ]
    bounds = eigenbasis.eigenvalue_clusters(lam, 2.0 * K.diagonal().max())
    for fraction in (0.05, 0.10, 0.15):
        k = eigenbasis.cluster_aligned_count(bounds, int(np.ceil(fraction * n)))
        for lowest in (False, True):
            rows.append((f"decoder patch solve, {k} of {n} kept, " + ("lowest pairs (SOLV)" if lowest else "default"),
                         lambda k=k, lowest=lowest: transform.synthesise_patch(
                             "kirchhoff", local_edges[p], n, np.ones((k, 3)), {}, lowest_pairs=lowest)))
    print(f"Command: `python bench/bench_solvers.py --repeats {r}` (n = {n}, one BLAS thread, "
          f"load average {os.getloadavg()[0]:.1f})\n")
    print("| route | ms |\n|---|---|")
    with threadpool_limits(1):
        for name, f in rows:
            print(f"| {name} | {median_ms(f, r):.1f} |", flush=True)


if __name__ == "__main__":
    main()
