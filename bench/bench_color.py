"""Per-vertex colours: spectralc's COLR section against Draco's 8-bit colour attribute, at equal colour error.

No mesh of ``../shared/meshes`` is coloured, so the benchmark colours one
(:func:`scan_colors`): the Stanford bunny (a range scan) gets what a scanned
object's vertex colours are made of,

* an albedo: a two-tone coat (brown and cream) whose patches follow a smooth
  3D value-noise field (two octaves, 6 and 13 cells across the bbox
  diagonal), with soft borders;
* fur-scale detail: value noise at 90 cells across the diagonal (about two
  edge lengths), ±12.5 % of the albedo;
* baked lighting, as scans have: Lambert shading of the vertex normals under
  one light, 35 % ambient;
* optionally sensor noise: Gaussian per vertex and channel (``--noise``, in
  8-bit levels), rounded to uint8 like everything else.

Draco (DracoPy, level 10) codes uint8 colours losslessly (8 bits); for a
lower error it must be given colours quantized to fewer bits beforehand,
which is what we do (b = 7..4 bits, each value moved to the middle of its
bin). Its colour cost is the file with colours minus the same file without.
spectralc's is the ``COLR`` section (with its 12-byte section header).
Both colour errors are measured the same way, with ``compare``'s metric
(:func:`spectralc.attribute_metrics.attribute_error`: samples on the input
matched by closest point on the decoded mesh), and Draco's colour bytes are interpolated (linearly in
error, between its two nearest bit depths) at spectralc's colour error.
Whole files are compared at equal geometry RMS: Draco's mesh without
colours interpolated (log size against log RMS) at spectralc's surface RMS,
plus its colour bytes.

Usage::

    python bench/bench_color.py                      # bunny, noise 0 and 2 levels
    python bench/bench_color.py --write bunny_colored.ply --noise 2   # only write the coloured mesh (float positions)
    python bench/bench_color.py --mesh spot.obj --noise 0 --write sample_meshes/spot_colors.ply
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"
RESULTS_MD = Path(__file__).resolve().parent / "results" / "color.md"
COLOR_ERRORS = (0.5, 1.0, 2.0, 3.0)  # in 8-bit levels; 1 is the default bound
DRACO_COLOR_BITS = (8, 7, 6, 5, 4)
DRACO_POSITION_BITS = tuple(range(9, 15))
DRACO_LEVEL = 10
LATTICE = 64


def value_noise(P, cells, seed):
    """Smooth 3D value noise in [0, 1]: random lattice values, trilinear with smoothstep weights."""
    G = np.random.default_rng(seed).random((LATTICE,) * 3)
    X = P * cells
    i = np.floor(X).astype(np.int64)
    f = X - i
    f = f * f * (3 - 2 * f)
    out = np.zeros(len(P))
    for corner in np.ndindex(2, 2, 2):
        w = np.prod([f[:, a] if c else 1 - f[:, a] for a, c in enumerate(corner)], axis=0)
        out += w * G[tuple((i[:, a] + c) % LATTICE for a, c in enumerate(corner))]
    return out


def vertex_normals(V, F):
    T = V[F]
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    N = np.zeros_like(V)
    for j in range(3):
        np.add.at(N, F[:, j], n)
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)


def scan_colors(V, F, noise=0.0, seed=0):
    """Realistic scan colours for ``(V, F)`` as uint8 RGB (the module docstring says what they are made of)."""
    P = (V - V.min(0)) / np.linalg.norm(np.ptp(V, axis=0))
    coat = 0.6 * value_noise(P, 6, seed) + 0.4 * value_noise(P, 13, seed + 1)
    t = 1 / (1 + np.exp(-(coat - 0.5) * 14))
    albedo = (1 - t)[:, None] * np.array([0.45, 0.30, 0.18]) + t[:, None] * np.array([0.93, 0.88, 0.80])
    albedo *= 1 + 0.25 * (value_noise(P, 90, seed + 2) - 0.5)[:, None]
    light = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])
    rgb = albedo * (0.35 + 0.65 * np.clip(vertex_normals(V, F) @ light, 0, 1))[:, None]
    rgb += np.random.default_rng(seed + 3).normal(scale=noise / 255, size=rgb.shape)
    return np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)


def draco(V, F, bits, colors=None):
    import DracoPy

    blob = DracoPy.encode(V, F, quantization_bits=bits, compression_level=DRACO_LEVEL, colors=colors)
    mesh = DracoPy.decode(blob)
    Cd = None if colors is None else np.asarray(mesh.colors, np.uint8)
    return len(blob), np.asarray(mesh.points, np.float64), np.asarray(mesh.faces, np.int64), Cd


def fewer_bits(C, bits):
    """uint8 colours on a ``bits``-bit grid, each value at the middle of its bin."""
    shift = 8 - bits
    if shift == 0:
        return C
    return np.clip(((C.astype(np.int64) >> shift) << shift) + (1 << (shift - 1)), 0, 255).astype(np.uint8)


def interpolate(errors, sizes, at):
    """``sizes`` at error ``at``, linear between the two nearest measured errors (errors ascending)."""
    order = np.argsort(errors)
    return float(np.interp(at, np.asarray(errors)[order], np.asarray(sizes)[order]))


def run(mesh_name, noise, samples):
    from spectralc import attributes, codec, mesh_io
    from spectralc.attribute_metrics import attribute_error
    from spectralc.formats.base import Mesh
    from spectralc.metrics import surface_error

    def color_rms(Vd, Fd, Cd):
        return attribute_error(m, Mesh(Vd, Fd, colors=Cd), samplenum=samples)["colors"]["rms_rel"]

    m = mesh_io.read(MESH_DIR / mesh_name)
    V, F = m.vertices, m.faces
    m.colors = scan_colors(V, F, noise)
    rows = []
    plain = codec.encode(V, F, codec.Settings())
    Vp, Fp = codec.decode(plain.blob)
    geo_rms = surface_error(V, F, Vp, Fp)["rms"]
    # Draco: the fewest position bits at or under spectralc's geometry RMS for
    # its colours; its geometry bytes at that RMS, interpolated (log-log)
    # between the bit depths around it, for the whole-file comparison.
    sweep = []
    for bits in DRACO_POSITION_BITS:
        size, Vd, Fd, _ = draco(V, F, bits)
        sweep.append((bits, size, surface_error(V, F, Vd, Fd)["rms"]))
        if sweep[-1][2] <= geo_rms:
            break
    draco_bits, draco_size, draco_rms = sweep[-1]
    draco_plain = float(np.exp(np.interp(np.log(geo_rms), np.log([r for _, _, r in sweep[::-1]]),
                                         np.log([s for _, s, _ in sweep[::-1]]))))
    draco_rows = []
    for b in DRACO_COLOR_BITS:
        Cb = fewer_bits(m.colors, b)
        size, Vd, Fd, Cd = draco(V, F, draco_bits, Cb)
        err = color_rms(Vd, Fd, Cd)
        draco_rows.append((b, size, size - draco_size, err))
    for e in COLOR_ERRORS:
        t = time.perf_counter()
        result = attributes.encode_mesh(m, codec.Settings(color_error=e / 255))
        seconds = time.perf_counter() - t
        out = attributes.decode_mesh(result.blob)
        err = color_rms(out.vertices, out.faces, out.colors)
        colr = codec.describe(result.blob)["sections"]["COLR"]
        d_color = interpolate([r[3] for r in draco_rows], [r[2] for r in draco_rows], err)
        d_whole = draco_plain + d_color
        rows.append((e, colr, err, d_color, len(result.blob), d_whole, seconds))
    return {"mesh": mesh_name, "noise": noise, "n": len(V), "geo_rms": geo_rms, "plain_bytes": len(plain.blob),
            "plain_seconds": sum(plain.timings.values()), "sweep": sweep, "draco_plain": draco_plain,
            "draco_rows": draco_rows, "rows": rows}


def markdown(results, command):
    lines = ["# Colours against Draco", "", f"`{command}` on {platform.node()} ({platform.machine()}, "
             f"{platform.python_version()}), DracoPy level {DRACO_LEVEL}.", ""]
    for r in results:
        n = r["n"]
        lines += [f"## {r['mesh']} coloured by `scan_colors` (sensor noise {r['noise']:g} levels), {n} vertices", "",
                  f"Geometry: spectralc default {r['plain_bytes']} bytes (surface RMS {r['geo_rms']:.3g}); Draco "
                  + ", ".join(f"{b} bits {s} bytes (RMS {e:.3g})" for b, s, e in r["sweep"])
                  + f", so {r['draco_plain']:.0f} bytes at spectralc's RMS (log-log interpolation). Draco's colours "
                  f"below are coded with {r['sweep'][-1][0]}-bit positions.", "",
                  "Draco colours (pre-quantized to b bits): " + ", ".join(
                      f"{b} bits {c} B ({8 * c / n:.2f} bpv) at RMS {e * 255:.3f}/255" for b, _, c, e in r["draco_rows"]),
                  "", "| `--color-error` | COLR bytes (bpv) | colour RMS (levels) | Draco colour bytes at that RMS "
                  "| colour ratio | whole file: spectralc / Draco | encode s |", "|---|---|---|---|---|---|---|"]
        for e, colr, err, d_color, whole, d_whole, seconds in r["rows"]:
            lines.append(f"| {e:g}/255 | {colr} ({8 * colr / n:.2f}) | {err * 255:.3f} | {d_color:.0f} "
                         f"({8 * d_color / n:.2f}) | {colr / d_color:.2f}x | {whole} / {d_whole:.0f} "
                         f"({whole / d_whole:.2f}x) | {seconds:.1f} |")
        lines += ["", f"(encode without colours: {r['plain_seconds']:.1f} s)", ""]
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", default="stanford-bunny.obj")
    parser.add_argument("--noise", type=float, nargs="*", default=[0.0, 2.0])
    parser.add_argument("--samples", type=int, default=None)
    parser.add_argument("--write", help="Write the coloured mesh (first --noise) to this PLY and stop.")
    args = parser.parse_args()
    if args.write:
        from spectralc import mesh_io
        from spectralc.formats import ply

        m = mesh_io.read(MESH_DIR / args.mesh)
        colors = scan_colors(m.vertices, m.faces, args.noise[0])
        Path(args.write).write_bytes(ply.write(m.vertices, m.faces, dtype="f4", colors=colors))
        return
    results = [run(args.mesh, noise, args.samples) for noise in args.noise]
    text = markdown(results, "python bench/bench_color.py " + " ".join(
        [f"--mesh {args.mesh}", "--noise", *map(str, args.noise)]))
    RESULTS_MD.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
