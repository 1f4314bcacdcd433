"""Time and peak memory of encode and decode against vertex count, for a scaling model.

The meshes are shared meshes Loop-subdivided (``trimesh.remesh.subdivide_loop``)
to 12k..780k vertices. Each encode and decode runs as its own CLI process
(``python -m spectralc``, default two eigensolver processes) with a fixed step,
so the numbers hold the transform and the I/O, not the rate-control search;
peak memory is the largest sum of RSS over the process tree, sampled every
50 ms. Draco (DracoPy, 11 bits, level 7) encodes and decodes the same mesh in
the same run, as the peer.

Usage::

    python bench/bench_scale.py [--repeats 3] [--big-repeats 1]
    # writes bench/results/scale.{json,md}
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import trimesh

import spectralc

RESULTS_DIR = Path(__file__).resolve().parent / "results"
MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"
# (mesh, Loop subdivisions): 11.7k, 48k, 194k, 575k, 776k vertices.
CASES = (("spot.obj", 1), ("horse.ply", 0), ("horse.ply", 1), ("stanford-bunny.obj", 2), ("horse.ply", 2))
STEP = 1e-3
BIG = 300_000  # above this many vertices, --big-repeats runs


def loop_subdivided(name, times):
    mesh = spectralc.read(MESH_DIR / name)
    V, F = mesh.vertices, mesh.faces
    if times:
        V, F = trimesh.remesh.subdivide_loop(V, F, iterations=times)
    return np.asarray(V, dtype=float), np.asarray(F, dtype=np.int64)


def run_measured(args):
    """Wall seconds and peak tree RSS (bytes) of a command."""
    t = time.perf_counter()
    proc = psutil.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    peak = [0]

    def sample():
        while proc.poll() is None:
            try:
                procs = [proc] + proc.children(recursive=True)
                peak[0] = max(peak[0], sum(p.memory_info().rss for p in procs if p.is_running()))
            except psutil.Error:
                pass
            time.sleep(0.05)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    out, err = proc.communicate()
    seconds = time.perf_counter() - t
    sampler.join()
    if proc.returncode:
        raise RuntimeError(f"{args}: exit {proc.returncode}: {err.decode()[-500:]}")
    return seconds, peak[0], out.decode()


def draco_times(V, F):
    import DracoPy

    t = time.perf_counter()
    blob = DracoPy.encode(V.astype(np.float32), F.astype(np.uint32), quantization_bits=11, compression_level=7)
    t_enc = time.perf_counter() - t
    t = time.perf_counter()
    DracoPy.decode(blob)
    return t_enc, time.perf_counter() - t


def measure(name, times, repeats, work):
    V, F = loop_subdivided(name, times)
    src = work / f"{Path(name).stem}_loop{times}.ply"
    spectralc.write(src, V, F)
    spc, out = src.with_suffix(".spc"), src.with_name(src.stem + "_decoded.ply")
    py = [sys.executable, "-m", "spectralc"]
    rows = []
    for _ in range(repeats):
        te, me, js = run_measured(py + ["encode", str(src), "-o", str(spc), "--step", str(STEP), "--json", "-f"])
        td, md, _ = run_measured(py + ["decode", str(spc), "-o", str(out), "-f", "-q"])
        de, dd = draco_times(V, F)
        rows.append(dict(encode_s=te, encode_peak=me, decode_s=td, decode_peak=md, draco_encode_s=de,
                         draco_decode_s=dd, stages=json.loads(js)["stages"]))
    med = {k: statistics.median(r[k] for r in rows) for k in rows[0] if k != "stages"}
    stages = {k: statistics.median(r["stages"].get(k, 0.0) for r in rows) for k in rows[0]["stages"]}
    return dict(mesh=name, loop=times, vertices=len(V), faces=len(F), runs=repeats, bytes=spc.stat().st_size,
                **med, encode_stages=stages)


def fit(n, y):
    """Least squares ``y = a + b n``; returns (a, b)."""
    A = np.stack([np.ones_like(n), n], axis=1)
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(a), float(b)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--big-repeats", type=int, default=1)
    args = parser.parse_args()
    RESULTS_DIR.mkdir(exist_ok=True)
    results = []
    with tempfile.TemporaryDirectory() as work:
        for name, times in CASES:
            V = loop_subdivided(name, times)[0]
            repeats = args.big_repeats if len(V) > BIG else args.repeats
            row = measure(name, times, repeats, Path(work))
            print(json.dumps({k: v for k, v in row.items() if k != "encode_stages"}), flush=True)
            results.append(row)
    n = np.array([r["vertices"] for r in results], dtype=float)
    fits = {k: fit(n, np.array([r[k] for r in results], dtype=float))
            for k in ("encode_s", "decode_s", "encode_peak", "decode_peak")}
    machine = dict(cpus=os.cpu_count(), python=platform.python_version(), load=os.getloadavg())
    (RESULTS_DIR / "scale.json").write_text(json.dumps(dict(machine=machine, step=STEP, results=results,
                                                            fits=fits), indent=1))
    lines = [f"# Scale: encode and decode against vertex count (step {STEP:g}, CLI processes)", "",
             f"Command: `python bench/bench_scale.py --repeats {args.repeats} --big-repeats {args.big_repeats}`; "
             f"{machine['cpus']} CPUs, load average at the end {machine['load'][0]:.1f} (shared machine).", "",
             "| mesh | Loop | vertices | runs | encode s | peak MB | decode s | peak MB | Draco enc s | Draco dec s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['mesh']} | {r['loop']} | {r['vertices']} | {r['runs']} | {r['encode_s']:.1f} | "
                     f"{r['encode_peak'] / 1e6:.0f} | {r['decode_s']:.1f} | {r['decode_peak'] / 1e6:.0f} | "
                     f"{r['draco_encode_s']:.3f} | {r['draco_decode_s']:.3f} |")
    lines += ["", "Least-squares fits `a + b·n` (n vertices):", ""]
    for k, (a, b) in fits.items():
        unit = "s" if k.endswith("_s") else "B"
        lines.append(f"- {k}: a = {a:.3g} {unit}, b = {b:.3g} {unit}/vertex")
    lines += ["", "Encode stages (medians, seconds):", ""]
    for r in results:
        lines.append(f"- {r['vertices']} V: " + ", ".join(f"{k} {v:.2f}" for k, v in r["encode_stages"].items()))
    (RESULTS_DIR / "scale.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
