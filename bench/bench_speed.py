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
    python bench/bench_speed.py --meshes big --runs 1
    python bench/bench_speed.py --meshes horse --runs 3 --speed fast default small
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
    """Wall time and peak summed RSS (bytes) of a command and its descendants."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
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
    if proc.returncode:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed: {err.decode()}")
    return wall, peak, out


API_CHILD = r"""
import json, sys, time
import spectralc
from spectralc import codec
path, speed = sys.argv[1], sys.argv[2]
mesh = spectralc.read(path)
kwargs = {} if speed == "none" else {"speed": speed}
t = time.perf_counter(); blob = spectralc.encode(mesh.vertices, mesh.faces, **kwargs); enc = time.perf_counter() - t
stages = {}
t = time.perf_counter(); codec.decode(blob, timings=stages); dec = time.perf_counter() - t
print(json.dumps({"encode_s": enc, "decode_s": dec, "bytes": len(blob), "decode_stages": stages}))
"""

DRACO_CHILD = r"""
import json, statistics, sys, time
import DracoPy, spectralc
mesh = spectralc.read(sys.argv[1])
enc, dec = [], []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter(); blob = DracoPy.encode(mesh.vertices, mesh.faces); enc.append(time.perf_counter() - t)
    t = time.perf_counter(); DracoPy.decode(blob); dec.append(time.perf_counter() - t)
print(json.dumps({"encode_s": statistics.median(enc), "decode_s": statistics.median(dec), "bytes": len(blob)}))
"""


def measure(name, runs, speed):
    """Medians over ``runs`` of CLI and API times, peak memory, and Draco's times from the same run."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(HERE.parent) + os.pathsep + env.get("PYTHONPATH", "")
    src = mesh_path(name)
    work = Path(tempfile.mkdtemp(prefix="spectralc_speed_"))
    spc, out = work / "m.spc", work / "m.ply"
    preset = [] if speed == "none" else ["--speed", speed]
    rows = {"cli_encode": [], "cli_decode": [], "api_encode": [], "api_decode": [], "draco_encode": [],
            "draco_decode": [], "encode_rss": [], "decode_rss": []}
    api = None
    for _ in range(runs):
        wall, rss, _ = run_measured([sys.executable, "-m", "spectralc", "encode", str(src), "-o", str(spc),
                                     "--force", "-q", *preset], env)
        rows["cli_encode"].append(wall)
        rows["encode_rss"].append(rss)
        wall, rss, _ = run_measured([sys.executable, "-m", "spectralc", "decode", str(spc), "-o", str(out),
                                     "--force", "-q"], env)
        rows["cli_decode"].append(wall)
        rows["decode_rss"].append(rss)
        _, _, res = run_measured([sys.executable, "-c", API_CHILD, str(src), speed], env)
        api = json.loads(res)
        rows["api_encode"].append(api["encode_s"])
        rows["api_decode"].append(api["decode_s"])
        _, _, res = run_measured([sys.executable, "-c", DRACO_CHILD, str(src), "5"], env)
        draco = json.loads(res)
        rows["draco_encode"].append(draco["encode_s"])
        rows["draco_decode"].append(draco["decode_s"])
    med = {k: statistics.median(v) for k, v in rows.items()}
    med.update(bytes=spc.stat().st_size, draco_bytes=draco["bytes"], decode_stages=api["decode_stages"],
               runs=rows, speed=speed, load=os.getloadavg())
    return med


def table(results):
    lines = ["| mesh | preset | bytes | CLI encode s (×Draco) | CLI decode s (×Draco) | API encode s (×Draco) "
             "| API decode s (×Draco) | Draco enc / dec s | peak RSS enc / dec GB | load avg |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for (name, speed), r in results.items():
        de, dd = r["draco_encode"], r["draco_decode"]
        lines.append(
            f"| {name} | {speed} | {r['bytes']} | {r['cli_encode']:.2f} ({r['cli_encode'] / de:.0f}×) "
            f"| {r['cli_decode']:.2f} ({r['cli_decode'] / dd:.0f}×) | {r['api_encode']:.2f} ({r['api_encode'] / de:.0f}×) "
            f"| {r['api_decode']:.2f} ({r['api_decode'] / dd:.0f}×) | {de:.4f} / {dd:.4f} "
            f"| {r['encode_rss'] / 1e9:.2f} / {r['decode_rss'] / 1e9:.2f} | {r['load'][0]:.1f} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="*", default=["horse"], help="stems in ../shared/meshes, or 'big'")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--speed", nargs="*", default=["none"],
                    help="--speed presets to run ('none' runs without the option)")
    ap.add_argument("--json", help="Also write the raw numbers here.")
    args = ap.parse_args()
    results = {}
    for name in args.meshes:
        for speed in args.speed:
            print(f"{name} {speed} ...", file=sys.stderr, flush=True)
            results[(name, speed)] = measure(name, args.runs, speed)
    print(f"Command: `python bench/bench_speed.py {' '.join(sys.argv[1:])}` ({platform.machine()}, "
          f"{psutil.cpu_count()} cores, medians of {args.runs})\n")
    print(table(results))
    if args.json:
        Path(args.json).write_text(json.dumps({f"{k[0]}/{k[1]}": v for k, v in results.items()}, indent=1))


if __name__ == "__main__":
    main()
