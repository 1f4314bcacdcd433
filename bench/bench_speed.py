"""Encode/decode speed and peak memory of spectralc against Draco, measured in the same run.

Each spectralc figure is the CLI end to end (``python -m spectralc encode|decode``,
reading and writing files, default settings) in a child process; peak memory
is sampled every 50 ms as the summed RSS of that process and its pool workers
(forked workers share pages with their parent, so the sum is an upper bound).
The in-process API times (``spectralc.encode(V, F)`` / ``decode(blob)`` on
arrays, like DracoPy's) and the stage times come from a second child that runs
the API directly. Draco (DracoPy, default settings) runs on the same arrays in
the same run, so the ratios travel even when the machine is loaded.

The big mesh is made here and never committed: horse Loop-subdivided twice,
the bunny once and cheburashka twice, side by side (1.02M vertices, since no
shared mesh subdivides to exactly 1M).

Usage::

    python bench/bench_speed.py --meshes horse --runs 3
    python bench/bench_speed.py --meshes big --runs 1 --cli-only --encode-args="--step 1e-3"
    python bench/bench_speed.py --meshes horse --runs 3 --patch-sizes 300 600 1000
    python bench/bench_speed.py --meshes horse --runs 3 --code ../main .   # two checkouts, same run
    python bench/bench_speed.py --sizes --patch-sizes 300 600 1000   # default-file bytes per patch size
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
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

HERE = Path(__file__).resolve().parent
MESH_DIR = HERE.parent.parent / "shared" / "meshes"
CACHE = Path(tempfile.gettempdir()) / "spectralc_bench"
# (file, Loop subdivisions) making up the ~1M-vertex mesh.
BIG_PARTS = (("horse.ply", 2), ("stanford-bunny.obj", 1), ("cheburashka.obj", 2))
SAMPLE_EVERY = 0.05
#: CPU seconds of each command :func:`run_measured` ran, in order.
CPU_SECONDS = []


def big_mesh_path():
    """Write (once) and return the ~1M-vertex benchmark mesh."""
    import trimesh

    import spectralc

    path = CACHE / "big.ply"
    if path.exists():
        return path
    CACHE.mkdir(parents=True, exist_ok=True)
    Vs, Fs, offset, x = [], [], 0, 0.0
    for name, times in BIG_PARTS:
        m = spectralc.read(MESH_DIR / name)
        V, F = m.vertices / np.linalg.norm(np.ptp(m.vertices, axis=0)), m.faces
        for _ in range(times):
            V, F = trimesh.remesh.subdivide_loop(V, F)
        V = V - V.min(axis=0) + [x, 0.0, 0.0]
        x = V[:, 0].max() + 0.1
        Vs.append(V)
        Fs.append(F + offset)
        offset += len(V)
    spectralc.write(path, np.vstack(Vs), np.vstack(Fs))
    return path


def mesh_path(name):
    if name == "big":
        return big_mesh_path()
    return next(MESH_DIR.glob(name + ".*"))


def run_measured(cmd, env):
    """Wall time, peak summed RSS (bytes) and output of a command and its descendants.

    The CPU seconds of the command's process tree (itself and the pool
    workers it reaped) are appended to ``CPU_SECONDS``: on a shared machine
    they move much less with the load than the wall time.
    """
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    # A neutral working directory: ``python -m``/``-c`` put it first on sys.path, ahead of
    # PYTHONPATH, so run from a checkout it would import that checkout whatever --code says.
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tempfile.gettempdir())
    ps, peak = psutil.Process(proc.pid), 0
    while proc.poll() is None:
        try:
            rss = ps.memory_info().rss + sum(c.memory_info().rss for c in ps.children(recursive=True))
            peak = max(peak, rss)
        except psutil.Error:
            pass
        time.sleep(SAMPLE_EVERY)
    wall = time.perf_counter() - t
    out, err = proc.communicate()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU_SECONDS.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    if proc.returncode:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed: {err.decode()}")
    return wall, peak, out


API_CHILD = r"""
import json, sys, time
import spectralc
from spectralc import codec
path, patch_size = sys.argv[1], int(sys.argv[2])
mesh = spectralc.read(path)
t = time.perf_counter(); blob = codec.encode(mesh.vertices, mesh.faces, codec.Settings(patch_size=patch_size)).blob; enc = time.perf_counter() - t
stages = {}
t = time.perf_counter(); codec.decode(blob, timings=stages); dec = time.perf_counter() - t
print(json.dumps({"encode_s": enc, "decode_s": dec, "bytes": len(blob), "decode_stages": stages}))
"""

DRACO_CHILD = r"""
import json, statistics, sys, time
import DracoPy, spectralc
mesh = spectralc.read(sys.argv[1])
enc, dec = [], []
cpu_enc, cpu_dec = [], []
for _ in range(int(sys.argv[2])):
    t, c = time.perf_counter(), time.process_time(); blob = DracoPy.encode(mesh.vertices, mesh.faces)
    enc.append(time.perf_counter() - t); cpu_enc.append(time.process_time() - c)
    t, c = time.perf_counter(), time.process_time(); DracoPy.decode(blob)
    dec.append(time.perf_counter() - t); cpu_dec.append(time.process_time() - c)
print(json.dumps({"encode_s": statistics.median(enc), "decode_s": statistics.median(dec), "bytes": len(blob),
                  "encode_cpu": statistics.median(cpu_enc), "decode_cpu": statistics.median(cpu_dec)}))
"""


def measure(name, runs, patch_size, codes, encode_args=(), cli_only=False):
    """Per checkout: medians over ``runs`` of CLI and API times, peak memory, and Draco's times.

    Checkouts and Draco alternate inside every run, so they share the load.
    """
    src = mesh_path(name)
    keys = ("cli_encode", "cli_decode", "api_encode", "api_decode", "draco_encode", "draco_decode",
            "encode_rss", "decode_rss", "cli_encode_cpu", "cli_decode_cpu", "draco_encode_cpu", "draco_decode_cpu")
    rows = {code: {k: [] for k in keys} for code in codes}
    api, sizes, draco = {}, {}, None
    for _ in range(runs):
        for code in codes:
            env = dict(os.environ)
            env["PYTHONPATH"] = str(Path(code).resolve()) + os.pathsep + env.get("PYTHONPATH", "")
            work = Path(tempfile.mkdtemp(prefix="spectralc_speed_"))
            spc, out = work / "m.spc", work / "m.ply"
            r = rows[code]
            wall, rss, _ = run_measured([sys.executable, "-m", "spectralc", "encode", str(src), "-o", str(spc),
                                         "--force", "-q", "--patch-size", str(patch_size), *encode_args], env)
            r["cli_encode"].append(wall)
            r["cli_encode_cpu"].append(CPU_SECONDS[-1])
            r["encode_rss"].append(rss)
            sizes[code] = spc.stat().st_size
            wall, rss, _ = run_measured([sys.executable, "-m", "spectralc", "decode", str(spc), "-o", str(out),
                                         "--force", "-q"], env)
            r["cli_decode"].append(wall)
            r["cli_decode_cpu"].append(CPU_SECONDS[-1])
            r["decode_rss"].append(rss)
            if cli_only:
                api[code] = {"encode_s": float("nan"), "decode_s": float("nan"), "decode_stages": {}}
            else:
                _, _, res = run_measured([sys.executable, "-c", API_CHILD, str(src), str(patch_size)], env)
                api[code] = json.loads(res)
            r["api_encode"].append(api[code]["encode_s"])
            r["api_decode"].append(api[code]["decode_s"])
            _, _, res = run_measured([sys.executable, "-c", DRACO_CHILD, str(src), "5"], env)
            draco = json.loads(res)
            r["draco_encode"].append(draco["encode_s"])
            r["draco_decode"].append(draco["decode_s"])
            r["draco_encode_cpu"].append(draco["encode_cpu"])
            r["draco_decode_cpu"].append(draco["decode_cpu"])
    results = {}
    for code in codes:
        med = {k: statistics.median(v) for k, v in rows[code].items()}
        med.update(bytes=sizes[code], draco_bytes=draco["bytes"], decode_stages=api[code]["decode_stages"],
                   runs=rows[code], load=os.getloadavg())
        results[code] = med
    return results


def default_sizes(names, patch_sizes):
    """Bytes, measured RMS and encode seconds of the default file (rate control) per mesh and patch size."""
    import spectralc
    from spectralc import codec

    rows = []
    for name in names:
        mesh = spectralc.read(mesh_path(name))
        for patch_size in patch_sizes:
            t = time.perf_counter()
            result = codec.encode(mesh.vertices, mesh.faces, codec.Settings(patch_size=patch_size))
            rows.append((name, patch_size, len(result.blob), result.rate_control.error["rms"],
                         time.perf_counter() - t))
            print(rows[-1], file=sys.stderr, flush=True)
    lines = ["| mesh | P | bytes | vs P = 600 | rms | encode s |", "|---|---|---|---|---|---|"]
    base = {r[0]: r[2] for r in rows if r[1] == 600}
    for name, patch_size, size, rms, secs in rows:
        rel = f"{size / base[name] - 1:+.1%}" if name in base else "–"
        lines.append(f"| {name} | {patch_size} | {size} | {rel} | {rms:.3g} | {secs:.1f} |")
    return "\n".join(lines)


def table(results):
    lines = ["| mesh | code | P | bytes | CLI encode s (×Draco) | CLI decode s (×Draco) | API encode s (×Draco) "
             "| API decode s (×Draco) | Draco enc / dec s | peak RSS enc / dec GB | load avg "
             "| CLI CPU s enc / dec (×Draco CPU) | Draco CPU s enc / dec |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (name, code, patch_size), r in results.items():
        de, dd = r["draco_encode"], r["draco_decode"]
        lines.append(
            f"| {name} | {code} | {patch_size} | {r['bytes']} | {r['cli_encode']:.2f} ({r['cli_encode'] / de:.0f}×) "
            f"| {r['cli_decode']:.2f} ({r['cli_decode'] / dd:.0f}×) | {r['api_encode']:.2f} ({r['api_encode'] / de:.0f}×) "
            f"| {r['api_decode']:.2f} ({r['api_decode'] / dd:.0f}×) | {de:.4f} / {dd:.4f} "
            f"| {r['encode_rss'] / 1e9:.2f} / {r['decode_rss'] / 1e9:.2f} | {r['load'][0]:.1f} "
            f"| {r['cli_encode_cpu']:.2f} ({r['cli_encode_cpu'] / r['draco_encode_cpu']:.0f}×) / "
            f"{r['cli_decode_cpu']:.2f} ({r['cli_decode_cpu'] / r['draco_decode_cpu']:.0f}×) "
            f"| {r['draco_encode_cpu']:.4f} / {r['draco_decode_cpu']:.4f} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="*", default=["horse"], help="stems in ../shared/meshes, or 'big'")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--patch-sizes", nargs="*", type=int, default=[600])
    ap.add_argument("--code", nargs="*", default=[str(HERE.parent)],
                    help="checkouts of spectralc to time (each goes first on PYTHONPATH)")
    ap.add_argument("--json", help="Also write the raw numbers here.")
    ap.add_argument("--sizes", action="store_true", help="only the default file's bytes per patch size")
    ap.add_argument("--encode-args", default="", help="extra CLI encode options, e.g. '--step 1e-3'")
    ap.add_argument("--cli-only", action="store_true", help="skip the in-process API timing")
    args = ap.parse_args()
    if args.sizes:
        names = args.meshes if args.meshes != ["horse"] else [p.stem for p in sorted(MESH_DIR.glob("*.*"))
                                                               if p.suffix != ".md"]
        print(f"Command: `python bench/bench_speed.py {' '.join(sys.argv[1:])}`\n")
        print(default_sizes(names, args.patch_sizes))
        return
    results = {}
    for name in args.meshes:
        for patch_size in args.patch_sizes:
            print(f"{name} P={patch_size} ...", file=sys.stderr, flush=True)
            for code, r in measure(name, args.runs, patch_size, args.code, args.encode_args.split(),
                                   args.cli_only).items():
                results[(name, code, patch_size)] = r
    print(f"Command: `python bench/bench_speed.py {' '.join(sys.argv[1:])}` ({platform.machine()}, "
          f"{psutil.cpu_count()} cores, medians of {args.runs})\n")
    print(table(results))
    if args.json:
        Path(args.json).write_text(json.dumps({"/".join(map(str, k)): v for k, v in results.items()}, indent=1))


if __name__ == "__main__":
    main()
