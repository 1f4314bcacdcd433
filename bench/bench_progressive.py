"""Progressive decoding: error against prefix size, and what the band-ordered layout costs.

For each shared mesh, the default file (rate control to ``codec.DEFAULT_MAX_ERROR``,
format version 2) is cut at a series of prefix sizes and decoded with
``partial=True``; every decode is measured with the project metric
(``spectralc.metrics.surface_error``, surface RMS relative to the bbox
diagonal) beside the per-vertex RMS and the decoder's Parseval prediction.
The same levels written as a version-1 file (one geometry payload) give the
layout's size overhead.

Usage::

    python bench/bench_progressive.py                          # writes bench/results/progressive.{json,md}
    python bench/bench_progressive.py --meshes spot.obj --fractions 0.4 0.7 1
    python bench/bench_progressive.py --meshes stanford-bunny.obj --picture docs/progressive.png
    python bench/bench_progressive.py --picture-mesh spot.obj --picture-from tests/reference_files/v2/spot_default.spc \
        --picture docs/progressive.png
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

import spectralc
from spectralc import codec, rate_control
from spectralc.analysis import analyse
from spectralc.encoder import encode_analysis
from spectralc.errors import ContainerError
from spectralc.metrics import surface_error

HERE = Path(__file__).resolve().parent
MESH_DIR = HERE.parent.parent / "shared" / "meshes"
MESHES = ("stanford-bunny.obj", "horse.ply", "fandisk.obj", "spot.obj", "cheburashka.obj")
FRACTIONS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
PICTURE_FRACTIONS = (0.4, 0.7, 1.0)  # the floors


def default_files(V, F):
    """The default (version-2) file, the same levels as a version-1 file, and the chosen step and keep."""
    analysis = analyse(V, F)
    searched = rate_control.encode_for_error(analysis, codec.DEFAULT_MAX_ERROR, "rms", codec.DEFAULT_KEEP)
    v1 = encode_analysis(analysis, searched.keep, searched.step, progressive_layout=False)
    return searched.blob, v1, searched.step, searched.keep, analysis


def measure_prefix(blob, n_bytes, V_ref, F_ref):
    """Decode the first ``n_bytes`` of ``blob`` and measure it against the original (decoder order)."""
    report = {}
    try:
        V, F = spectralc.decode(blob[:n_bytes], partial=True, report=report)
    except ContainerError as exc:  # a prefix that ends before the band table
        return {"bytes": n_bytes, "fraction": n_bytes / len(blob), "faces": 0, "surface_rms": None,
                "vertex_rms": None, "predicted_rms": None, "chunks": 0, "chunks_in_file": None,
                "geometry_bytes": 0, "geometry_bytes_in_file": None, "complete": False, "error": str(exc)}, None
    # No chunk yet: every vertex at the origin, which has no surface to measure.
    surface = surface_error(V_ref, F_ref, V, F, with_max=False)["rms"] if report["chunks"] else None
    diag = np.linalg.norm(np.ptp(V_ref, axis=0))
    vertex = np.sqrt(np.mean(np.sum((V - V_ref) ** 2, axis=1))) / diag if V.shape == V_ref.shape else None
    return {"bytes": n_bytes, "fraction": n_bytes / len(blob), "faces": len(F), "surface_rms": surface,
            "vertex_rms": vertex, "predicted_rms": report["predicted_rms"], "chunks": report["chunks"],
            "chunks_in_file": report["chunks_in_file"], "geometry_bytes": report["geometry_bytes"],
            "geometry_bytes_in_file": report["geometry_bytes_in_file"], "complete": report["complete"]}, V


def run_mesh(name, fractions, picture_path=None):
    """Sizes and prefix errors of one mesh's default file (and its picture, when asked)."""
    mesh = spectralc.read(MESH_DIR / name)
    t = time.perf_counter()
    blob, v1, step, keep, analysis = default_files(mesh.vertices, mesh.faces)
    rows, decoded = [], {}
    for f in sorted(set(fractions) | (set(PICTURE_FRACTIONS) if picture_path else set())):
        row, V = measure_prefix(blob, int(round(f * len(blob))), analysis.vertices, analysis.faces)
        decoded[f] = (row, V)
        if f in fractions:
            rows.append(row)
    if picture_path:
        picture([decoded[f] for f in PICTURE_FRACTIONS], analysis, picture_path)
    return {"mesh": name, "vertices": len(mesh.vertices), "step": step, "keep": keep, "bytes": len(blob),
            "bytes_v1": len(v1), "overhead": len(blob) / len(v1) - 1, "prefixes": rows,
            "seconds": time.perf_counter() - t}


def table_of_file(name, path, fractions):
    """:func:`run_mesh`'s record for an existing default file of mesh ``name``."""
    mesh = spectralc.read(MESH_DIR / name)
    t = time.perf_counter()
    blob = path.read_bytes()
    params = codec.read_params(blob)
    result = codec.encode(mesh.vertices, mesh.faces, codec.Settings(step=params["step"], keep=params["keep"]))
    v1 = encode_analysis(analyse(mesh.vertices, mesh.faces), params["keep"], params["step"], progressive_layout=False)
    rows = [measure_prefix(blob, int(round(f * len(blob))), result.vertices, result.faces)[0] for f in fractions]
    return {"mesh": name, "vertices": len(mesh.vertices), "step": params["step"], "keep": params["keep"],
            "bytes": len(blob), "same_bytes_at_fixed_step": result.blob == blob, "bytes_v1": len(v1),
            "overhead": len(blob) / len(v1) - 1, "prefixes": rows, "seconds": time.perf_counter() - t}


def markdown(results, command):
    lines = ["# Progressive decoding", "", f"`{command}` on {platform.machine()}, {platform.python_version()}.",
             "Surface RMS: `spectralc.metrics.surface_error` (both directions, relative to the bbox diagonal); "
             "vertex RMS: per-vertex displacement; predicted: the decoder's Parseval prediction of the vertex RMS "
             "from the band table (before outlier corrections, which only a complete file gets).", "",
             "## Size of the band-ordered layout (default files)", "",
             "| mesh | vertices | version 2 (progressive) bytes | version 1 bytes | overhead | chunks |",
             "|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['mesh']} | {r['vertices']} | {r['bytes']} | {r['bytes_v1']} | {100 * r['overhead']:+.2f} % "
                     f"| {r['prefixes'][-1]['chunks_in_file']} |")
    for r in results:
        lines += ["", f"## {r['mesh']}: error against prefix size", "",
                  "| prefix | bytes | chunks | surface RMS | vertex RMS | predicted vertex RMS |", "|---|---|---|---|---|---|"]
        for p in r["prefixes"]:
            if "error" in p:
                lines.append(f"| {100 * p['fraction']:.0f} % | {p['bytes']} | — | not decodable: {p['error']} | | |")
                continue
            surface = "— (no chunk yet)" if p["surface_rms"] is None else f"{p['surface_rms']:.2e}"
            lines.append(f"| {100 * p['fraction']:.0f} % | {p['bytes']} | {p['chunks']}/{p['chunks_in_file']} | "
                         f"{surface} | {p['vertex_rms']:.2e} | {p['predicted_rms']:.2e} |")
    return "\n".join(lines) + "\n"


def picture(decodes, analysis, path):
    """A mesh decoded from several prefixes, side by side (matplotlib, PNG); ``decodes`` are ``(row, V)``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(9, 3.4), dpi=90)
    light = np.array([0.3, 0.4, 0.85]) / np.linalg.norm([0.3, 0.4, 0.85])
    for i, (row, V) in enumerate(decodes):
        tri = V[analysis.faces][:, :, [0, 2, 1]] * [1, -1, 1]  # y up, looking down -z
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
        shade = 0.25 + 0.75 * np.abs(normal @ light)
        ax = fig.add_subplot(1, len(decodes), i + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(tri, facecolors=plt.cm.Greys(0.15 + 0.7 * shade), linewidths=0))
        lo, hi = analysis.vertices.min(0), analysis.vertices.max(0)
        centre, half = (lo + hi)[[0, 2, 1]] / 2 * [1, -1, 1], 0.36 * (hi - lo).max()  # 3D axes leave a margin
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            setter(c - half, c + half)
        ax.view_init(elev=15, azim=-35)
        ax.set_axis_off()
        ax.set_title(f"{100 * row['fraction']:.0f} % of the file ({row['bytes']} B)\n"
                     f"surface RMS {row['surface_rms']:.1e}", fontsize=9)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.88, wspace=0)
    fig.savefig(path)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=list(MESHES))
    parser.add_argument("--fractions", nargs="+", type=float, default=list(FRACTIONS))
    parser.add_argument("--name", default="progressive")
    parser.add_argument("--picture", help="Also draw --picture-mesh decoded from three prefixes into this PNG.")
    parser.add_argument("--picture-mesh", default="stanford-bunny.obj")
    parser.add_argument("--picture-from", help="Draw the picture from the prefixes of this default .spc of "
                        "--picture-mesh (no encode), and measure nothing else.")
    parser.add_argument("--table-from", help="Measure the prefixes of this default .spc of the first of --meshes "
                        "(no rate control: the version-1 file is written at the file's own step and keep).")
    args = parser.parse_args(argv)
    if args.table_from:
        result = table_of_file(args.meshes[0], Path(args.table_from), args.fractions)
        command = "python bench/" + Path(__file__).name + " " + " ".join(sys.argv[1:] if argv is None else argv)
        (HERE / "results" / f"{args.name}.json").write_text(json.dumps([result], indent=1))
        (HERE / "results" / f"{args.name}.md").write_text(markdown([result], command))
        return
    if args.picture_from:
        mesh = spectralc.read(MESH_DIR / args.picture_mesh)
        blob = Path(args.picture_from).read_bytes()
        V0, F0 = spectralc.decode(blob)  # the decoder's vertex order, to measure against
        reference = (mesh.vertices, mesh.faces)
        decodes = [measure_prefix(blob, int(round(f * len(blob))), *reference) for f in PICTURE_FRACTIONS]
        picture(decodes, SimpleNamespace(vertices=V0, faces=F0), args.picture)
        for row, _ in decodes:
            print(f"{100 * row['fraction']:.0f} %: {row['bytes']} B, surface RMS {row['surface_rms']:.2e}")
        return
    command = "python bench/" + Path(__file__).name + ("" if argv is None and len(sys.argv) == 1 else
                                                       " " + " ".join(sys.argv[1:] if argv is None else argv))
    out = HERE / "results"
    results = []
    for name in args.meshes:
        results.append(run_mesh(name, args.fractions, args.picture if name == args.picture_mesh else None))
        print(f"{name}: {results[-1]['bytes']} B, overhead {100 * results[-1]['overhead']:+.2f} %, "
              f"{results[-1]['seconds']:.0f} s", file=sys.stderr)
        # Written after every mesh: a long run that is stopped keeps what it measured.
        (out / f"{args.name}.json").write_text(json.dumps(results, indent=1))
        (out / f"{args.name}.md").write_text(markdown(results, command))


if __name__ == "__main__":
    main()
