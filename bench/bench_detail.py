"""Whole files against Draco's whole files with the detail layer: equal RMS, equal max, the default.

For every shared mesh (``../shared/meshes``): Draco's sweep (levels 7 and 10,
quantization 6..16 bits, DracoPy, whole files), then spectralc's whole encoder
(:func:`spectralc.codec.encode`, every mode rate control may choose) at each
RMS bound (as ``encode --max-error B``), the default (``encode`` with no
options) and ``--max-error 1e-3 --max-error-kind hausdorff``. Every file is decoded and measured with the
project's metric (:func:`spectralc.metrics.surface_error`, ``compare``'s
samples). Draco's bytes are interpolated (log-log, best of the two levels)
at the RMS, and at the max, that spectralc's file reached.

Usage::

    python bench/bench_detail.py                          # writes bench/results/detail.{json,md}
    python bench/bench_detail.py horse.ply --part a.json  # some meshes, into a part file
    python bench/bench_detail.py --merge a.json b.json    # parts into bench/results/detail.{json,md}
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from draco_baseline import MESH_DIR, RESULTS_DIR, draco_round_trip, interpolate_loglog  # noqa: E402

import spectralc  # noqa: E402
from spectralc import codec, metrics  # noqa: E402

TARGETS = (1e-3, 3e-4, 1e-4, 5e-5)
BITS = tuple(range(6, 17))
LEVELS = (7, 10)
COMMAND = "python bench/bench_detail.py"


def draco_sweep(V, F):
    """Draco's whole-file bytes, RMS and max per (level, bits)."""
    points = []
    for level in LEVELS:
        for bits in BITS:
            size, V2, F2 = draco_round_trip(V, F, bits, level)
            err = metrics.surface_error(V, F, V2, F2)
            points.append({"level": level, "bits": bits, "bytes": size, "rms": err["rms"], "max": err["max"]})
    return points


def draco_bytes_at(points, key, value):
    """Draco's bytes at ``key`` (rms or max) = ``value``: best level, monotone part of its curve, log-log."""
    best = np.inf
    for level in LEVELS:
        curve = sorted((p for p in points if p["level"] == level), key=lambda p: p["bits"])
        kept = [curve[-1]]
        for p in reversed(curve[:-1]):
            if p[key] > kept[-1][key]:
                kept.append(p)
        try:
            best = min(best, interpolate_loglog(value, [p[key] for p in kept], [p["bytes"] for p in kept]))
        except ValueError:
            pass
    return best


def measure(result):
    """Bytes, errors and flips of an encode's file against its input in the decoder's order."""
    V, F = spectralc.decode(result.blob)
    err = metrics.surface_error(result.vertices, result.faces, V, F)
    return {"bytes": len(result.blob), "rms": err["rms"], "max": err["max"],
            "vertex_rms": metrics.vertex_rms(result.vertices, V),
            "flipped": metrics.flipped_fraction(result.vertices, V, F)}


def run_mesh(path):
    m = spectralc.read(path)
    t = time.perf_counter()
    draco = draco_sweep(m.vertices, m.faces)
    default_draco = next(p for p in draco if p["level"] == 7 and p["bits"] == 11)
    rows = []
    runs = [("rms", codec.Settings(max_error=b)) for b in TARGETS] + [
        ("default", codec.Settings()), ("hausdorff", codec.Settings(max_error=1e-3, error_kind="hausdorff"))]
    for kind, settings in runs:
        r = codec.encode(m.vertices, m.faces, settings)
        layer = getattr(r.rate_control, "layer", None)
        row = {"kind": kind, "bound": settings.max_error or codec.DEFAULT_MAX_ERROR, "mode": r.mode,
               "layer": None if layer is None else vars(layer), "step": r.step, **measure(r)}
        row["draco_at_rms"] = draco_bytes_at(draco, "rms", row["rms"])
        row["draco_at_max"] = draco_bytes_at(draco, "max", row["max"])
        rows.append(row)
        print(path.name, kind, row["bound"], r.mode, {k: row[k] for k in ("bytes", "rms", "max", "draco_at_rms", "draco_at_max")},
              flush=True)
    return {"vertices": len(m.vertices), "draco": draco, "draco_default": default_draco, "rows": rows,
            "seconds": time.perf_counter() - t}


def _ratio(a, b):
    return f"{a / b:.2f}" if np.isfinite(b) else "–"


def markdown(results):
    lines = ["| mesh | run | bytes | rms | max | max/rms | flipped | mode | × Draco at equal rms | × Draco at equal max |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, res in results.items():
        for r in res["rows"]:
            what = {"rms": f"--max-error {r['bound']:g}", "default": "default",
                    "hausdorff": f"--max-error {r['bound']:g} --max-error-kind hausdorff"}[r["kind"]]
            layer = r.get("mode", "spectral") if r["layer"] is None else f"layer, α {r['layer']['alpha']:g}"
            lines.append(f"| {name} | {what} | {r['bytes']} | {r['rms']:.3g} | {r['max']:.3g} | "
                         f"{r['max'] / r['rms']:.1f} | {r['flipped']:.1e} | {layer} | "
                         f"{_ratio(r['bytes'], r['draco_at_rms'])} | {_ratio(r['bytes'], r['draco_at_max'])} |")
    lines += ["", "| mesh | Draco default (11 bits, level 7) bytes | its rms | spectralc default bytes | its rms | ratio |",
              "|---|---|---|---|---|---|"]
    for name, res in results.items():
        d = res["draco_default"]
        s = next(r for r in res["rows"] if r["kind"] == "default")
        lines.append(f"| {name} | {d['bytes']} | {d['rms']:.3g} | {s['bytes']} | {s['rms']:.3g} | "
                     f"{s['bytes'] / d['bytes']:.3f} |")
    return "\n".join(lines) + "\n"


def write(results):
    RESULTS_DIR.mkdir(exist_ok=True)
    results = dict(sorted(results.items()))
    meta = {"command": COMMAND, "machine": f"{platform.machine()}, {platform.python_version()}", "meshes": results}
    (RESULTS_DIR / "detail.json").write_text(json.dumps(meta, indent=1, default=float))
    (RESULTS_DIR / "detail.md").write_text(f"# Detail layer against Draco\n\n`{COMMAND}`\n\n{markdown(results)}")


def main(argv=None):
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--merge"]:
        results = {}
        for part in args[1:]:
            results.update(json.loads(Path(part).read_text()))
        write(results)
        return
    part = None
    if "--part" in args:
        i = args.index("--part")
        part, args = Path(args[i + 1]), args[:i] + args[i + 2 :]
    paths = [MESH_DIR / n for n in args] if args else sorted(p for p in MESH_DIR.iterdir()
                                                             if p.suffix in (".obj", ".ply"))
    results = {}
    for p in paths:
        results[p.name] = run_mesh(p)
        if part is not None:  # after each mesh: a killed run keeps what it measured
            part.write_text(json.dumps(results, default=float))
    print(markdown(results))
    if not args:
        write(results)


if __name__ == "__main__":
    main()
