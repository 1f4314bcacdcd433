"""Per-call cost of the exact distance queries: ``surface.VertexDeviation`` and ``surface_error(engine="exact")``.

The inputs are the real ones: a default CLI encode of each mesh runs once
with ``VertexDeviation.__call__`` and ``metrics.surface_error`` wrapped, and
the first few arguments of each are saved (``--record``, into the cache
folder; later runs reuse them). Each code tree given by ``--code`` then
times, in a child process of its own per mesh (``PYTHONPATH`` = the tree,
so a small mesh runs the numpy search as in its encode, no numba loaded),

* ``VertexDeviation(reference, faces)`` once, then each recorded test mesh
  ``--repeats`` times (median per call, wall and CPU: ``time.process_time``,
  every thread of the process counted);
* ``surface_error(..., engine="exact")`` on each recorded pair, ``--repeats``
  times;

and checks that every tree returns the same doubles (``np.array_equal``
against the first tree). Trees alternate mesh by mesh, in the same run.

``--encode``: instead, the default CLI encode of each mesh end to end, one
process per run, each tree in turn per round and, for the last tree, also
with its distance search held to one thread (``_distance.THREADS = 1``):
wall and CPU (user + sys of the child) medians, and whether each variant's
files are byte-identical to the last tree's. ``--env NAME=VALUE`` sets a variable for the children
(``OPENBLAS_NUM_THREADS=1``).

Usage::

    python bench/bench_distance.py --code /work/main /work/wt-distance --repeats 5
    python bench/bench_distance.py --meshes spot1k --code . --repeats 7
    python bench/bench_distance.py --encode --meshes horse --code /tmp/old /work/main . --runs 3
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MESHES = {
    "horse": Path("/work/shared/meshes/horse.ply"),
    "bunny": Path("/work/shared/meshes/stanford-bunny.obj"),
    "spot1k": None,  # sample_meshes/spot.obj decimated to 1,002 vertices (small_meshes.decimated_spot), issue 13's
}
CACHE = Path(tempfile.gettempdir()) / "spectralc_bench" / "distance"
#: Recorded calls kept per mesh and function (the first ones of the encode).
RECORDED = 3

_RECORDER = """
import sys, numpy as np
from spectralc import surface, metrics
from spectralc.cli import main
out, keep = sys.argv[1], int(sys.argv[2])
saved = {"dev": [], "err": []}
call, err = surface.VertexDeviation.__call__, metrics.surface_error
def record_dev(self, test):
    if len(saved["dev"]) < keep:
        saved["ref"], saved["faces"] = self.reference, self.faces
        saved["dev"].append(np.array(test, dtype=np.float64))
    return call(self, test)
def record_err(V_ref, F_ref, V_test, F_test, *args, **kwargs):
    if len(saved["err"]) < keep and kwargs.get("engine") == "exact":
        saved["err"].append((np.array(V_ref), np.array(F_ref), np.array(V_test), np.array(F_test),
                             kwargs.get("samplenum")))
    return err(V_ref, F_ref, V_test, F_test, *args, **kwargs)
surface.VertexDeviation.__call__ = record_dev
metrics.surface_error = record_err
try:
    main(["encode", sys.argv[3], "-o", sys.argv[4], "--force"], standalone_mode=False)
finally:
    arrays = {"ref": saved.get("ref", np.zeros((0, 3))), "faces": saved.get("faces", np.zeros((0, 3), int))}
    for i, t in enumerate(saved["dev"]):
        arrays[f"dev{i}"] = t
    for i, (a, b, c, d, n) in enumerate(saved["err"]):
        arrays.update({f"err{i}_vref": a, f"err{i}_fref": b, f"err{i}_vtest": c, f"err{i}_ftest": d,
                       f"err{i}_n": np.array(-1 if n is None else n)})
    np.savez(out, **arrays)
"""

_TIMER = """
import json, os, sys, time, statistics
import numpy as np
from spectralc import surface, metrics, _kernels
data = np.load(sys.argv[1])
repeats, results_path = int(sys.argv[2]), sys.argv[3]
def clocks():
    return time.perf_counter(), time.process_time()  # CPU of every thread of the process
def timed(function):
    walls, cpus, value = [], [], None
    for _ in range(repeats):
        w, c = clocks()
        value = function()
        w2, c2 = clocks()
        walls.append(w2 - w); cpus.append(c2 - c)
    return statistics.median(walls), statistics.median(cpus), value
report, values = {}, {}
ref, faces = data["ref"], data["faces"]
tests = [data[k] for k in sorted(k for k in data.files if k.startswith("dev"))]
if len(tests):
    w, c = clocks()
    deviation = surface.VertexDeviation(ref, faces)
    w2, c2 = clocks()
    report["deviation_setup"] = (w2 - w, c2 - c)
    runs = [timed(lambda t=t: deviation(t)) for t in tests]
    report["deviation"] = (statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs))
    values.update({f"dev{i}": r[2] for i, r in enumerate(runs)})
pairs = sorted({k.split("_")[0] for k in data.files if k.startswith("err")})
runs = []
for p in pairs:
    n = int(data[p + "_n"])
    args = [data[p + s] for s in ("_vref", "_fref", "_vtest", "_ftest")]
    r = timed(lambda: metrics.surface_error(*args, samplenum=None if n < 0 else n, with_max=True, engine="exact"))
    runs.append(r)
    values[p] = np.array([r[2][k] for k in ("rms_abs", "mean_abs", "max_abs")])
if runs:
    report["surface_error"] = (statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs))
report["numba_loaded"] = _kernels.compiled()
report["module"] = surface.__file__
np.savez(results_path + ".npz", **values)
with open(results_path, "w") as fh:
    json.dump(report, fh)
"""


def mesh_path(name):
    """The mesh file of ``name`` (the decimated spot is written once into the cache folder)."""
    if MESHES[name] is not None:
        return MESHES[name]
    path = CACHE / "spot1k.obj"
    if not path.exists():
        sys.path.insert(0, str(HERE))
        sys.path.insert(0, str(HERE.parent))
        from small_meshes import decimated_spot

        from spectralc import mesh_io

        CACHE.mkdir(parents=True, exist_ok=True)
        mesh_io.write(path, *decimated_spot())
    return path


def record(name):
    """The recorded calls of ``name``'s default encode (made once, cached)."""
    path = CACHE / f"{name}.npz"
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([sys.executable, "-c", _RECORDER, str(path), str(RECORDED), str(mesh_path(name)),
                            os.path.join(tmp, "out.spc")], check=True, cwd=tmp,
                           env={**os.environ, "PYTHONPATH": str(HERE.parent)})
    return path


def run_tree(code, recorded, repeats):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "report.json")
        # (run in the temporary folder: ``python -c`` puts the working directory first on sys.path)
        subprocess.run([sys.executable, "-c", _TIMER, str(recorded), str(repeats), out], check=True, cwd=tmp,
                       env={**os.environ, "PYTHONPATH": str(Path(code).resolve())})
        with open(out) as fh:
            report = json.load(fh)
        values = dict(np.load(out + ".npz"))
    assert report["module"].startswith(str(Path(code).resolve()) + os.sep), (report["module"], code)
    return report, values


_ONE_THREAD = ("import spectralc._distance as D; D.THREADS = 1; from spectralc.cli import main; "
               "main(prog_name='spectralc')")


def encode_runs(names, codes, runs, env):
    """Median wall and CPU seconds of the default CLI encode per (mesh, variant), and whether the files match."""
    variants = [(code, False) for code in codes] + [(codes[-1], True)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            times = {v: [] for v in variants}
            blobs = {}
            for _ in range(runs):
                for code, one_thread in variants:
                    out = os.path.join(tmp, f"{len(blobs)}.spc")
                    head = ["-c", _ONE_THREAD] if one_thread else ["-m", "spectralc"]
                    before = resource.getrusage(resource.RUSAGE_CHILDREN)
                    start = time.perf_counter()
                    subprocess.run([sys.executable, *head, "encode", str(mesh_path(name)), "-o", out, "--force", "-q"],
                                   check=True, cwd=tmp, env={**os.environ, **env, "PYTHONPATH": str(Path(code).resolve())})
                    wall = time.perf_counter() - start
                    after = resource.getrusage(resource.RUSAGE_CHILDREN)
                    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
                    times[(code, one_thread)].append((wall, cpu))
                    with open(out, "rb") as fh:
                        blobs[(code, one_thread, len(times[(code, one_thread)]))] = fh.read()
            for (code, one_thread), measured in times.items():
                rows.append((name, code + (" (1 thread)" if one_thread else ""),
                             statistics.median(w for w, _ in measured), statistics.median(c for _, c in measured),
                             [round(w, 2) for w, _ in measured]))
            last = blobs[(codes[-1], False, 1)]
            for code, one_thread in variants:
                same = all(blob == last for (c, t, _), blob in blobs.items() if (c, t) == (code, one_thread))
                rows.append((name, f"  files of {code}{' (1 thread)' if one_thread else ''} = {codes[-1]}'s: {same}",
                             None, None, None))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--meshes", nargs="+", default=list(MESHES), choices=list(MESHES))
    parser.add_argument("--code", nargs="+", default=[str(HERE.parent)])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=1, help="times each tree runs, alternating")
    parser.add_argument("--encode", action="store_true", help="time the default CLI encode end to end instead")
    parser.add_argument("--runs", type=int, default=3, help="encodes per tree and mesh (--encode)")
    parser.add_argument("--env", nargs="*", default=[], help="NAME=VALUE for the encodes (--encode)")
    args = parser.parse_args()
    print(f"load at start: {os.getloadavg()}")
    if args.encode:
        env = dict(kv.split("=", 1) for kv in args.env)
        print(f"default CLI encode, medians of {args.runs} runs{' with ' + ' '.join(args.env) if env else ''}:")
        for name, label, wall, cpu, walls in encode_runs(args.meshes, args.code, args.runs, env):
            print(f"{name:6} {label:40} " + (f"wall {wall:6.2f} s  CPU {cpu:6.2f} s  (walls {walls})"
                                               if wall is not None else ""))
        print(f"load at end: {os.getloadavg()}")
        return
    rows = []
    for name in args.meshes:
        recorded = record(name)
        per_tree = {code: [] for code in args.code}
        reference = None
        for _ in range(args.rounds):
            for code in args.code:
                report, values = run_tree(code, recorded, args.repeats)
                per_tree[code].append(report)
                if reference is None:
                    reference = values
                same = all(np.array_equal(values[k], reference[k]) for k in reference)
                report["same_doubles"] = same and set(values) == set(reference)
        for code, reports in per_tree.items():
            row = {"mesh": name, "code": code, "numba": reports[0]["numba_loaded"],
                   "same": all(r["same_doubles"] for r in reports)}
            for key in ("deviation_setup", "deviation", "surface_error"):
                if key in reports[0]:
                    row[key] = tuple(statistics.median(r[key][i] for r in reports) for i in range(2))
            rows.append(row)
    print(f"{'mesh':6} {'code':28} {'numba':5} {'VD setup wall/cpu':>18} {'VD call wall/cpu':>18} "
          f"{'exact err wall/cpu':>19} same")
    for row in rows:
        cells = [f"{row[k][0] * 1e3:7.1f} /{row[k][1] * 1e3:7.1f}" if k in row else f"{'-':>16}"
                 for k in ("deviation_setup", "deviation", "surface_error")]
        print(f"{row['mesh']:6} {row['code'][-28:]:28} {str(row['numba']):5} {cells[0]:>18} {cells[1]:>18} "
              f"{cells[2]:>19} {row['same']}")
    print("(ms; medians of --repeats calls per recorded input, median over inputs and rounds)")
    print(f"load at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
