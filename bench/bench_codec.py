"""spectralc's rate-distortion curve against Draco's, and encode/decode speed.

For each shared mesh, one analysis (partition + eigenbases) per patch size,
then a sweep of quantization steps (and kept fractions); every point is
decoded and measured with the project metric (``spectralc.metrics``). The
Draco curve comes from ``bench/results/draco.json`` (``bench/draco_baseline.py``,
same metric); geometry bits are compared as the issue defines them (spectralc:
file minus connectivity section; Draco: file minus the same mesh at 1 bit).

Usage::

    python bench/bench_codec.py                 # RD sweep + speed, writes bench/results/codec.{json,md}
    python bench/bench_codec.py --speed-only
    python bench/bench_codec.py --meshes stanford-bunny.obj --patch-sizes 300 600 1000 --keeps 1 --name patch_sizes
    python bench/bench_codec.py --meshes stanford-bunny.obj horse.ply --keeps 1 --laplacian tutte --name laplacian_tutte
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import spectralc
from spectralc import codec, container
from spectralc.analysis import DEFAULT_PATCH_SIZE, analyse
from spectralc.encoder import encode_analysis
from spectralc.metrics import surface_error

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from draco_baseline import draco_geometry_bpv_at, load_results  # noqa: E402

MESH_DIR = HERE.parent.parent / "shared" / "meshes"
RESULTS = HERE / "results"
MESHES = ("stanford-bunny.obj", "horse.ply", "fandisk.obj", "spot.obj", "cheburashka.obj")
STEPS = (2.4e-2, 1.2e-2, 6e-3, 3e-3, 1.5e-3, 7.5e-4, 3.75e-4, 1.9e-4)
KEEPS = (1.0, 0.5)
TARGETS = (1e-3, 3e-4, 1e-4)


def interpolate_bpv(points, rms):
    """Log-log interpolation of geometry bpv at a relative RMS over a sweep's lower envelope."""
    pts = sorted((p["rms"], p["geometry_bpv"]) for p in points)
    for (r0, b0), (r1, b1) in zip(pts, pts[1:]):
        if r0 <= rms <= r1:
            t = (np.log(rms) - np.log(r0)) / (np.log(r1) - np.log(r0))
            return float(np.exp(np.log(b0) + t * (np.log(b1) - np.log(b0))))
    return None


def pareto(points):
    """Points not beaten on both geometry bpv and rms."""
    return [p for p in points
            if not any(q["geometry_bpv"] <= p["geometry_bpv"] and q["rms"] < p["rms"] for q in points)]


def sweep(mesh, patch_size, keeps=KEEPS, laplacian="kirchhoff"):
    t = time.perf_counter()
    analysis = analyse(mesh.vertices, mesh.faces, patch_size, laplacian)
    t_analyse = time.perf_counter() - t
    points = []
    for keep in keeps:
        for step in STEPS:
            blob = encode_analysis(analysis, keep, step)
            V, F = codec.decode(blob)
            err = surface_error(analysis.vertices, analysis.faces, V, F)
            info = codec.describe(blob)
            points.append({"keep": keep, "step": step, "bytes": len(blob), "bpv": info["bpv"],
                           "geometry_bpv": info["geometry_bpv"], "connectivity_bpv": info["connectivity_bpv"],
                           "rms": err["rms"], "max": err["max"]})
            print(f"  P={patch_size} keep={keep} step={step:g}: {info['geometry_bpv']:.3f} geometry bpv, "
                  f"rms {err['rms']:.3g}, max {err['max']:.3g}", file=sys.stderr, flush=True)
    return {"patch_size": patch_size, "analyse_seconds": t_analyse, "points": points}


def default_point(mesh, draco):
    blob = spectralc.encode(mesh.vertices, mesh.faces)
    V, F = codec.decode(blob)
    err = surface_error(mesh.vertices, mesh.faces, V, F)
    return {"bytes": len(blob), "bpv": 8 * len(blob) / len(mesh.vertices), "rms": err["rms"], "max": err["max"],
            "draco_default_bytes": draco["bytes"], "draco_default_rms": draco["rms"]}


def speed(mesh, runs=3):
    enc, dec = [], []
    for _ in range(runs):
        t = time.perf_counter()
        blob = spectralc.encode(mesh.vertices, mesh.faces)
        enc.append(time.perf_counter() - t)
        stages = {}
        t = time.perf_counter()
        codec.decode(blob, timings=stages)
        dec.append(time.perf_counter() - t)
    a = analyse(mesh.vertices, mesh.faces)
    return {"encode_s": statistics.median(enc), "decode_s": statistics.median(dec), "encode_runs": enc,
            "decode_runs": dec, "encode_stages": a.timings, "decode_stages": stages,
            "vertices": len(mesh.vertices)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="*", default=list(MESHES))
    ap.add_argument("--patch-sizes", nargs="*", type=int, default=[DEFAULT_PATCH_SIZE])
    ap.add_argument("--speed-only", action="store_true")
    ap.add_argument("--name", default="codec", help="Results go to bench/results/NAME.{json,md}.")
    ap.add_argument("--keeps", nargs="*", type=float, default=list(KEEPS))
    ap.add_argument("--laplacian", default="kirchhoff", choices=["kirchhoff", "tutte"])
    args = ap.parse_args()
    draco = load_results()
    out = {"command": "python bench/bench_codec.py " + " ".join(sys.argv[1:]), "machine": platform.machine(),
           "defaults": {"keep": codec.DEFAULT_KEEP, "max_error": codec.DEFAULT_MAX_ERROR,
                        "patch_size": DEFAULT_PATCH_SIZE}, "meshes": {}}
    for name in args.meshes:
        stem = Path(name).stem
        mesh = spectralc.read(MESH_DIR / name)
        print(f"{stem}: {len(mesh.vertices)} vertices", file=sys.stderr, flush=True)
        entry = out["meshes"].setdefault(stem, {"vertices": len(mesh.vertices)})
        if stem == "horse":
            entry["speed"] = speed(mesh)
        if args.speed_only:
            continue
        d = draco["meshes"][stem]
        dd = next(p for p in d["levels"][str(draco["default"]["level"])]["points"]
                  if p["bits"] == draco["default"]["bits"])
        entry["default"] = default_point(mesh, dd)
        entry["sweeps"] = [sweep(mesh, P, args.keeps, args.laplacian) for P in args.patch_sizes]
        entry["at"] = {}
        for target in TARGETS:
            ours = {str(s["patch_size"]): interpolate_bpv(pareto(s["points"]), target) for s in entry["sweeps"]}
            try:
                theirs = draco_geometry_bpv_at(stem, target, results=draco)
            except ValueError:
                theirs = None
            entry["at"][f"{target:g}"] = {"spectralc": ours, "draco": theirs}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(out, indent=1))
    (RESULTS / f"{args.name}.md").write_text(render(out))
    print(render(out))


def render(out):
    lines = ["# spectralc codec: rate-distortion against Draco, and speed", "",
             f"Command: `{out['command'].strip()}` (machine {out['machine']}, 2 cores). "
             "Metric: `spectralc.metrics.surface_error` (relative to the bbox diagonal). "
             "Draco: `bench/results/draco.json`, best of levels 7 and 10.", ""]
    rows = [(stem, e) for stem, e in out["meshes"].items() if "at" in e]
    if rows:
        lines += ["## Geometry bits per vertex at equal relative surface RMS", "",
                  "| mesh | P | rms | spectralc | Draco | ratio |", "|---|---|---|---|---|---|"]
        for stem, e in rows:
            for target, v in e["at"].items():
                for P, ours in v["spectralc"].items():
                    ratio = f"{ours / v['draco']:.2f}" if ours and v["draco"] else "—"
                    fmt = lambda x: f"{x:.2f}" if x else "out of sweep"
                    lines.append(f"| {stem} | {P} | {target} | {fmt(ours)} | {fmt(v['draco'])} | {ratio} |")
        lines += ["", "## Default settings against Draco's default file (11 bits, level 7)", "",
                  "| mesh | spectralc bytes | bpv | rms | max | Draco bytes | Draco rms |", "|---|---|---|---|---|---|---|"]
        for stem, e in rows:
            d = e["default"]
            lines.append(f"| {stem} | {d['bytes']} | {d['bpv']:.2f} | {d['rms']:.3g} | {d['max']:.3g} | "
                         f"{d['draco_default_bytes']} | {d['draco_default_rms']:.3g} |")
        lines += ["", "## Sweeps", ""]
        for stem, e in rows:
            for s in e["sweeps"]:
                lines += [f"### {stem}, P = {s['patch_size']} (analysis {s['analyse_seconds']:.1f} s)", "",
                          "| keep | step | bytes | total bpv | geometry bpv | connectivity bpv | rms | max | max/rms |",
                          "|---|---|---|---|---|---|---|---|---|"]
                for p in s["points"]:
                    lines.append(f"| {p['keep']} | {p['step']:g} | {p['bytes']} | {p['bpv']:.3f} | "
                                 f"{p['geometry_bpv']:.3f} | {p['connectivity_bpv']:.3f} | {p['rms']:.3g} | "
                                 f"{p['max']:.3g} | {p['max'] / p['rms']:.1f} |")
                lines.append("")
    for stem, e in out["meshes"].items():
        if "speed" in e:
            s = e["speed"]
            lines += [f"## Speed on {stem} ({s['vertices']} vertices, default settings, median of "
                      f"{len(s['encode_runs'])} runs)", "",
                      f"- encode {s['encode_s']:.2f} s ({s['vertices'] / s['encode_s']:.0f} vertices/s); stages: "
                      + ", ".join(f"{k} {v:.2f} s" for k, v in s["encode_stages"].items()),
                      f"- decode {s['decode_s']:.2f} s ({s['vertices'] / s['decode_s']:.0f} vertices/s); stages: "
                      + ", ".join(f"{k} {v:.2f} s" for k, v in s["decode_stages"].items()), ""]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
