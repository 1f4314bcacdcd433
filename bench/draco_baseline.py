"""Draco's rate-distortion curve on the shared meshes, the codec benchmark's baseline.

For each mesh and each Draco compression level, the positions are quantized
at 6..14 bits (Draco's own default, ``draco_encoder -qp 11 -cl 7``, is the
11-bit row at level 7), decoded, and measured with the project's metric
(:func:`spectralc.metrics.surface_error`). Draco reorders vertices and faces,
which the metric does not care about: it compares surfaces.

Geometry bits are the file minus Draco's connectivity cost, measured as the
size of the same mesh encoded with ``quantization_bits=1`` at the same level.

Usage::

    python bench/draco_baseline.py            # writes bench/results/draco.{json,md}

and, from another benchmark::

    from draco_baseline import draco_geometry_bpv_at
    draco_geometry_bpv_at("stanford-bunny", 1e-3)
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

RESULTS_DIR = Path(__file__).resolve().parent / "results"
RESULTS_JSON = RESULTS_DIR / "draco.json"
RESULTS_MD = RESULTS_DIR / "draco.md"
# ../shared/meshes beside the clone, as in CI.
MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"
MESHES = ("stanford-bunny.obj", "horse.ply", "fandisk.obj", "spot.obj", "cheburashka.obj")
BITS = tuple(range(6, 15))
# 7 is draco_encoder's default level, 10 its strongest (the fairest rival).
LEVELS = (7, 10)
DEFAULT_BITS, DEFAULT_LEVEL = 11, 7
TARGET_RMS = (1e-3, 3e-4, 1e-4)


def draco_round_trip(vertices, faces, bits, level):
    """Encode with Draco and decode again.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    bits : int
        Position quantization bits.
    level : int
        Draco compression level, 0..10.

    Returns
    -------
    size : int
        Encoded bytes.
    vertices, faces : arrays
        The decoded mesh (Draco's vertex and face order).

    Examples
    --------
    >>> size, V2, F2 = draco_round_trip(V, F, 11, 7)  # doctest: +SKIP
    """
    import DracoPy

    blob = DracoPy.encode(vertices, faces, quantization_bits=bits, compression_level=level)
    decoded = DracoPy.decode(blob)
    return len(blob), np.asarray(decoded.points, np.float64), np.asarray(decoded.faces, np.int64)


def sweep_mesh(vertices, faces, bits=BITS, levels=LEVELS):
    """Draco's rate and surface error over quantization bits, per compression level.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    bits : sequence of int
    levels : sequence of int

    Returns
    -------
    dict
        ``{str(level): {"connectivity_bpv": float, "points": [ {bits, bytes,
        total_bpv, geometry_bpv, rms, mean, max, vertex count}, ...]}}``,
        errors relative to the input's bounding-box diagonal.

    Examples
    --------
    >>> sweep_mesh(V, F, bits=(11,), levels=(7,))["7"]["points"][0]["rms"]  # doctest: +SKIP
    7.1e-05
    """
    from spectralc.metrics import surface_error

    n = len(vertices)
    per_level = {}
    for level in levels:
        connectivity_bpv = draco_round_trip(vertices, faces, 1, level)[0] * 8.0 / n
        points = []
        for b in bits:
            size, V2, F2 = draco_round_trip(vertices, faces, b, level)
            err = surface_error(vertices, faces, V2, F2)
            total_bpv = size * 8.0 / n
            points.append({
                "bits": b, "bytes": size, "total_bpv": total_bpv,
                "geometry_bpv": total_bpv - connectivity_bpv,
                "rms": err["rms"], "mean": err["mean"], "max": err["max"],
                "decoded_vertices": len(V2), "decoded_faces": len(F2),
            })
        per_level[str(level)] = {"connectivity_bpv": connectivity_bpv, "points": points}
    return per_level


def load_results(path=RESULTS_JSON):
    """The cached sweep written by :func:`main`, as a dict."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def interpolate_loglog(x, xs, ys):
    """Piecewise-linear interpolation of ``log y`` against ``log x``.

    Parameters
    ----------
    x : float
        Where to evaluate, inside ``[min(xs), max(xs)]``.
    xs, ys : sequences of positive floats
        Samples of the curve, in any order.

    Returns
    -------
    float

    Examples
    --------
    >>> round(interpolate_loglog(10.0, [1.0, 100.0], [1.0, 10000.0]), 6)
    100.0
    """
    xs, ys = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    order = np.argsort(xs)
    lx = np.log(x)
    if not xs[order[0]] <= lx <= xs[order[-1]]:
        raise ValueError(f"{x:g} is outside the swept range "
                         f"[{np.exp(xs[order[0]]):.3g}, {np.exp(xs[order[-1]]):.3g}]")
    return float(np.exp(np.interp(lx, xs[order], ys[order])))


def draco_geometry_bpv_at(mesh_name, rms, compression_level=None, results=None):
    """Draco's geometry bits per vertex at a relative surface RMS error.

    Log-log interpolation between the two quantization settings of the cached
    sweep that bracket ``rms`` (Draco's error halves per extra bit, so the
    curve is close to a straight line there).

    Parameters
    ----------
    mesh_name : str
        Mesh file stem, e.g. ``"stanford-bunny"`` or ``"horse"``.
    rms : float
        Relative surface RMS error (the project's metric).
    compression_level : int, optional
        A level of the sweep (7: draco_encoder's default, 10: its strongest).
        By default, the smallest figure over the swept levels: Draco at its
        best for this mesh and error (level 10 is not always smaller, e.g. on
        spot).
    results : dict, optional
        A sweep as returned by :func:`load_results`; read from
        ``bench/results/draco.json`` by default.

    Returns
    -------
    float

    Examples
    --------
    >>> draco_geometry_bpv_at("stanford-bunny", 1e-3)  # doctest: +SKIP
    3.6
    """
    results = load_results() if results is None else results
    levels = results["meshes"][mesh_name]["levels"]
    if compression_level is None:
        return min(draco_geometry_bpv_at(mesh_name, rms, level, results) for level in levels)
    points = levels[str(compression_level)]["points"]
    # Below ~7 bits quantization collapses vertices and the error stops
    # falling monotonically with the rate; keep the monotone part only.
    points = sorted(points, key=lambda p: p["bits"])
    kept = [points[-1]]
    for p in reversed(points[:-1]):
        if p["rms"] > kept[-1]["rms"]:
            kept.append(p)
    return interpolate_loglog(rms, [p["rms"] for p in kept], [p["geometry_bpv"] for p in kept])


def markdown_report(results):
    """The sweep as markdown tables (one per mesh, plus the interpolated summary)."""
    lines = ["# Draco baseline", "",
             f"Command: `{results['command']}`  ",
             f"DracoPy {results['dracopy_version']}, metric `spectralc.metrics.surface_error` "
             "(relative to the input's bbox diagonal). Draco's default is 11 bits at level 7 (**bold**). "
             f"Machine: {results['machine']}, shared with other jobs while this ran.  ",
             "Geometry bpv = total bpv - connectivity bpv, the latter being the size of the same mesh "
             "encoded with `quantization_bits=1` at the same level. \"best\" = the smaller of the levels.", "",
             "## Geometry bits per vertex at a given relative surface RMS (log-log interpolated)", "",
             "| mesh | level | " + " | ".join(f"rms {r:g}" for r in TARGET_RMS) + " |",
             "|---|---|" + "---|" * len(TARGET_RMS)]
    for name in results["meshes"]:
        for level in [*results["meshes"][name]["levels"], None]:
            cells = []
            for r in TARGET_RMS:
                try:
                    cells.append(f"{draco_geometry_bpv_at(name, r, level, results):.2f}")
                except ValueError:
                    cells.append("n/a")
            label = "best" if level is None else level
            lines.append(f"| {name} | {label} | " + " | ".join(cells) + " |")
    for name, mesh in results["meshes"].items():
        lines += ["", f"## {name} ({mesh['vertices']} vertices, {mesh['faces']} faces)", "",
                  f"Sweep wall time {mesh['seconds']:.0f} s, almost all of it in the metric.", "",
                  "| level | bits | bytes | total bpv | connectivity bpv | geometry bpv | rms | max | max/rms |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for level, sweep in mesh["levels"].items():
            for p in sweep["points"]:
                row = (f"| {level} | {p['bits']} | {p['bytes']} | {p['total_bpv']:.2f} | "
                       f"{sweep['connectivity_bpv']:.2f} | {p['geometry_bpv']:.2f} | "
                       f"{p['rms']:.3e} | {p['max']:.3e} | {p['max'] / p['rms']:.1f} |")
                if int(level) == DEFAULT_LEVEL and p["bits"] == DEFAULT_BITS:
                    row = "| " + " | ".join(f"**{c.strip()}**" for c in row.strip("|").split("|")) + " |"
                lines.append(row)
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh-dir", type=Path, default=MESH_DIR)
    parser.add_argument("--meshes", nargs="*", default=list(MESHES))
    parser.add_argument("--report-only", action="store_true",
                        help="Rewrite draco.md from the cached draco.json without re-running.")
    args = parser.parse_args(argv)
    if args.report_only:
        RESULTS_MD.write_text(markdown_report(load_results()), encoding="utf-8")
        return

    import DracoPy

    from spectralc import mesh_io

    results = {
        "command": "python bench/draco_baseline.py" + "".join(f" {a}" for a in (argv or sys.argv[1:])),
        "dracopy_version": getattr(DracoPy, "__version__", None) or _version("DracoPy"),
        "machine": f"{platform.machine()}, 2 cores",
        "default": {"bits": DEFAULT_BITS, "level": DEFAULT_LEVEL},
        "meshes": {},
    }
    for file_name in args.meshes:
        mesh = mesh_io.read(args.mesh_dir / file_name)
        t0 = time.perf_counter()
        levels = sweep_mesh(mesh.vertices, mesh.faces)
        results["meshes"][Path(file_name).stem] = {
            "vertices": len(mesh.vertices), "faces": len(mesh.faces), "levels": levels,
            "seconds": time.perf_counter() - t0,
        }
        print(f"{file_name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    RESULTS_DIR.mkdir(exist_ok=True)
    RESULTS_JSON.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    RESULTS_MD.write_text(markdown_report(results), encoding="utf-8")


def _version(package):
    from importlib.metadata import version

    return version(package)


if __name__ == "__main__":
    main()
