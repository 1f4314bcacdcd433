"""Entropy coders for quantized spectral coefficients, measured on real meshes.

Coefficients come from the shared meshes the way the codec makes them: METIS
patches of about P vertices, Kirchhoff Laplacian of each patch's induced
faces, dense eigenvectors, x/y/z projected on the lowest 30 %, rounded with
a step of 1e-4, 4e-4 or 1.6e-3 of the bounding-box diagonal.

Compared (bits per mesh vertex):

* ``spectralc``: the real payload of :func:`spectralc.entropy.encode_integers`
  with :func:`spectralc.entropy.band_contexts` (discrete Gaussian or Laplace
  chosen per band, range coder).
* *ideal* model code lengths (``-Σ log2 p``, plus 2 bytes per context for the
  parameters; a range coder gets within 0.1 % of them): Laplace only,
  Gaussian only, Cauchy, a two-parameter generalised Gaussian per band,
  y and z conditioned on ``|x|`` of the same eigenvector, bands of ``log λ``
  instead of the index, an adaptive (KT) categorical model, and an oracle
  with one free scale per patch and band.
* zstd -19 and lzma -9e of the zigzag varints (real sizes).

Usage::

    python bench/bench_entropy.py            # writes bench/results/entropy.md
    python bench/bench_entropy.py --quick    # bunny and spot only
"""

from __future__ import annotations

import argparse
import lzma
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pymetis
import scipy.linalg as sla
import scipy.special
import scipy.stats
import zstandard
from scipy.special import gammaln

from spectralc import mesh_io
from spectralc.entropy import band_contexts, decode_integers, encode_integers
from spectralc.laplacian import adjacency_matrix, kirchhoff_laplacian

HERE = Path(__file__).resolve().parent
MESH_DIR = HERE.parent.parent / "shared" / "meshes"
RESULTS = HERE / "results"
MESHES = ("stanford-bunny.obj", "horse.ply", "fandisk.obj", "spot.obj")
STEPS = (1e-4, 4e-4, 1.6e-3)
KEEP = 0.3
PARAM_BITS = 16  # per context, as spectralc stores them


def spectral_coefficients(vertices, faces, patch_size, keep=KEEP):
    """Unquantized coefficients ``(K, 3)``, patch sizes and kept counts, patch by patch."""
    n = len(vertices)
    W = adjacency_matrix(faces, n).tocsr()
    n_parts = max(1, round(n / patch_size))
    _, parts = pymetis.part_graph(n_parts, adjacency=pymetis.CSRAdjacency(W.indptr, W.indices))
    parts = np.asarray(parts)
    coefs, sizes, kept, lams = [], [], [], []
    for p in range(n_parts):
        members = np.flatnonzero(parts == p)
        local = np.full(n, -1)
        local[members] = np.arange(members.size)
        inside = np.all(local[faces] >= 0, axis=1)
        lam, E = sla.eigh(kirchhoff_laplacian(local[faces[inside]], members.size).toarray())
        k = max(1, round(keep * members.size))
        coefs.append(E[:, :k].T @ vertices[members])
        sizes.append(members.size)
        kept.append(k)
        lams.append(lam[:k])
    return np.concatenate(coefs), np.array(sizes), np.array(kept), np.concatenate(lams)


# ----------------------------------------------------------------- ideal code lengths


def laplace_bits(v):
    """Discrete Laplace ``p ∝ r^|k|``, ML fit (closed form)."""
    mu = np.abs(v).mean()
    if mu == 0:
        return 0.0
    r = (np.sqrt(1 + mu * mu) - 1) / mu
    return -(v.size * np.log2((1 - r) / (1 + r)) + np.abs(v).sum() * np.log2(r))


def _grid_bits(v, dist, scale0, factors):
    values, counts = np.unique(v, return_counts=True)
    best = np.inf
    for f in factors:
        p = dist.cdf(values + 0.5, scale=scale0 * f) - dist.cdf(values - 0.5, scale=scale0 * f)
        best = min(best, -(counts * np.log2(np.maximum(p, 2.0**-24))).sum())
    return best


def gaussian_bits(v):
    return _grid_bits(v, scipy.stats.norm, max(np.sqrt(np.mean(v.astype(float) ** 2)), 0.2), np.exp(np.linspace(-1, 1, 41)))


def cauchy_bits(v):
    return _grid_bits(v, scipy.stats.cauchy, max(np.median(np.abs(v)), 0.1), np.exp(np.linspace(-3, 2, 51)))


def gen_gaussian_bits(v, betas=(1.0, 1.2, 1.4, 1.6, 1.8, 2.0, 2.4)):
    """Two parameters: ``p ∝ exp(-(|k|/a)^β)``, grid fit of ``a`` and ``β``.

    Normalised over the integers when the spread is small, with the
    continuous density (exact enough) when it is large.
    """
    a0 = max(np.abs(v).mean(), 0.05)
    values, counts = np.unique(np.abs(v), return_counts=True)
    k = np.arange(-int(60 * a0) - 50, int(60 * a0) + 51) if a0 < 20 else None
    best = np.inf
    for beta in betas:
        for a in a0 * np.exp(np.linspace(-2.5, 2.5, 51)):
            if k is None:
                log_z = np.log(2 * a * scipy.special.gamma(1 + 1 / beta))
            else:
                lp = -((np.abs(k) / a) ** beta)
                log_z = np.log(np.exp(lp - lp.max()).sum()) + lp.max()
            best = min(best, (counts * ((values / a) ** beta + log_z)).sum() / np.log(2))
    return best + 8  # one more byte of parameters


def adaptive_bits(v, alpha=0.5, alphabet=32):
    """Adaptive categorical (KT estimator) over ``|k| <= 32`` plus Elias-gamma escapes; exact closed form."""
    u = np.clip(v, -alphabet - 1, alphabet + 1)
    n_symbols = 2 * alphabet + 3
    _, counts = np.unique(u, return_counts=True)
    nats = (
        -(gammaln(counts + alpha).sum() - counts.size * gammaln(alpha))
        + gammaln(u.size + n_symbols * alpha)
        - gammaln(n_symbols * alpha)
    )
    escaped = np.abs(v) > alphabet
    return nats / np.log(2) + (2 * np.floor(np.log2(np.abs(v[escaped]) - alphabet)) + 1).sum() - PARAM_BITS


def per_context(values, contexts, bits_of):
    """Sum of ``bits_of`` over contexts, plus the parameter bytes of each non-empty context."""
    order = np.argsort(contexts, kind="stable")
    v, c = values[order], contexts[order]
    cuts = np.flatnonzero(np.diff(c)) + 1
    return sum(bits_of(chunk) + PARAM_BITS for chunk in np.split(v, cuts))


def zigzag_varints(values):
    z = ((values << 1) ^ (values >> 63)).astype(np.uint64)
    out = bytearray()
    for x in z.tolist():
        while x >= 0x80:
            out.append((x & 0x7F) | 0x80)
            x >>= 7
        out.append(x)
    return bytes(out)


def lambda_contexts(lam, kept, n_axes=3, bands_per_octave=2, lam_min=1e-4):
    """Bands of log λ (what the index bands replace); λ = 0 (mean) is band 0."""
    first = np.cumsum(kept) - kept
    is_mean = np.zeros(lam.size, bool)
    is_mean[first] = True
    band = 1 + np.floor(bands_per_octave * np.log2(np.maximum(lam, lam_min) / lam_min)).astype(np.int64)
    band[is_mean] = 0
    n_bands = band.max() + 1
    return band[:, None] + n_bands * np.arange(n_axes)[None, :]


def methods(q, sizes, kept, lam):
    """Bits of every method for the quantized coefficients ``q`` (K, 3)."""
    ctx, n_ctx = band_contexts(sizes, kept)
    flat, fctx = q.ravel(), ctx.ravel()
    payload = encode_integers(flat, fctx, n_ctx)
    assert np.array_equal(decode_integers(payload, fctx, n_ctx), flat)
    band = ctx[:, 0]
    bucket = lambda a: np.minimum(np.floor(2 * np.log2(a + 1)).astype(np.int64), 31)  # noqa: E731
    patch = np.repeat(np.arange(sizes.size), kept)
    res = {
        "spectralc (real bytes)": 8 * len(payload),
        "Gaussian per band": per_context(flat, fctx, gaussian_bits),
        "Laplace per band": per_context(flat, fctx, laplace_bits),
        "Cauchy per band": per_context(flat, fctx, cauchy_bits),
        "gen. Gaussian per band (2 params)": per_context(flat, fctx, gen_gaussian_bits),
        "Laplace, y|x and z|x,y buckets": per_context(q[:, 0], band, laplace_bits)
        + per_context(q[:, 1], band * 64 + bucket(np.abs(q[:, 0])), laplace_bits)
        + per_context(q[:, 2], band * 64 + bucket(np.abs(q[:, 0]) + np.abs(q[:, 1])), laplace_bits),
        "Laplace per band, 1 band/octave": per_context(flat, band_contexts(sizes, kept, bands_per_octave=1)[0].ravel(), laplace_bits),
        "Laplace per band, 4 bands/octave": per_context(flat, band_contexts(sizes, kept, bands_per_octave=4)[0].ravel(), laplace_bits),
        "Laplace per log-λ band (2/octave)": per_context(flat, lambda_contexts(lam, kept).ravel(), laplace_bits),
        "Laplace, oracle scale per patch+band (free params)": per_context(flat, (ctx + 1000 * patch[:, None]).ravel(), laplace_bits)
        - PARAM_BITS * np.unique(ctx + 1000 * patch[:, None]).size,
        "adaptive categorical (KT) per band": per_context(flat, fctx, adaptive_bits),
        "zstd -19 of varints (real bytes)": 8 * len(zstandard.ZstdCompressor(level=19).compress(zigzag_varints(flat))),
        "lzma -9e of varints (real bytes)": 8 * len(lzma.compress(zigzag_varints(flat), preset=9 | lzma.PRESET_EXTREME)),
    }
    return res


def speed(n_values, repeats=3, n_contexts=60, seed=0):
    """Median encode and decode seconds for synthetic Laplace data."""
    rng = np.random.default_rng(seed)
    scales = np.exp(rng.uniform(-3, 8, n_contexts))
    ctx = rng.integers(0, n_contexts, n_values)
    values = np.rint(rng.laplace(0, scales[ctx])).astype(np.int64)
    enc, dec = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        payload = encode_integers(values, ctx, n_contexts)
        enc.append(time.perf_counter() - t)
        t = time.perf_counter()
        decode_integers(payload, ctx, n_contexts)
        dec.append(time.perf_counter() - t)
    return statistics.median(enc), statistics.median(dec)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="bunny and spot, P=1000 only")
    parser.add_argument("--out", type=Path, default=RESULTS / "entropy.md")
    args = parser.parse_args(argv)
    meshes = ("stanford-bunny.obj", "spot.obj") if args.quick else MESHES
    cases = [(m, 1000) for m in meshes] + ([] if args.quick else [("stanford-bunny.obj", 300), ("stanford-bunny.obj", 2000)])
    tables = []
    for name, patch_size in cases:
        mesh = mesh_io.read(MESH_DIR / name)
        coefs, sizes, kept, lam = spectral_coefficients(mesh.vertices, mesh.faces, patch_size)
        diag = float(np.linalg.norm(mesh.vertices.max(0) - mesh.vertices.min(0)))
        cols = []
        for step in STEPS:
            q = np.rint(coefs / (step * diag)).astype(np.int64)
            cols.append(methods(q, sizes, kept, lam))
        tables.append((name, patch_size, len(mesh.vertices), cols))
        print(f"{name} P={patch_size} done", file=sys.stderr)
    speeds = {n: speed(n) for n in (10**6, 10**7)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(render(tables, speeds, " ".join(["python", "bench/bench_entropy.py", *(argv or sys.argv[1:])])))
    print(f"wrote {args.out}", file=sys.stderr)


def render(tables, speeds, command):
    lines = [
        "# Entropy coding of spectral coefficients",
        "",
        f"Made by `{command}` (machine shared with 4 other jobs; medians of 3 runs for speed).",
        f"Coefficients: METIS patches of P vertices, Kirchhoff eigenvectors, lowest {KEEP:.0%} kept,",
        "step = 1e-4 / 4e-4 / 1.6e-3 × bbox diagonal. Bits per mesh vertex (geometry coefficients only);",
        "'ideal' rows are model code lengths -Σlog2 p plus 16 bits per context for parameters;",
        "percentages are relative to spectralc's real payload.",
        "",
    ]
    for name, patch_size, n_vertices, cols in tables:
        lines += [f"## {name}, P = {patch_size} ({n_vertices} vertices)", ""]
        lines += ["| method | " + " | ".join(f"step {s:g}" for s in STEPS) + " |", "|---|" + "---:|" * len(STEPS)]
        ref = [c["spectralc (real bytes)"] for c in cols]
        for method in cols[0]:
            cells = [f"{c[method] / n_vertices:.3f} ({100 * (c[method] / r - 1):+.1f} %)" for c, r in zip(cols, ref)]
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Speed (synthetic Laplace data, 60 contexts)", "", "| values | encode s | decode s |", "|---:|---:|---:|"]
    lines += [f"| {n:,} | {e:.2f} | {d:.2f} |" for n, (e, d) in speeds.items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
