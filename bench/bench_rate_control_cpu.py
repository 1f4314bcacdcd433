"""CPU seconds of the default encode's work after the analysis (rate control and the choice of mode), per checkout.

The analysis (connectivity, partition, eigendecompositions) is made once per
checkout and handed back to ``codec.encode``, which then runs rate control
and the mode choice alone, ``--runs`` times in the same child process (warm:
kernels loaded, imports done), with one BLAS thread as ``spectralc encode``
runs. Checkouts alternate in every round, so they share the machine's load;
CPU time (``time.process_time``) moves much less with that load than wall time.

Usage::

    python bench/bench_rate_control_cpu.py --code /tmp/old /work/main . --meshes horse --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"

CHILD = r"""
import json, sys, time
from threadpoolctl import threadpool_limits
import scipy.linalg  # scipy's BLAS loaded first, so that the limit covers it
import spectralc
from spectralc import codec
from spectralc import analysis as an
mesh = spectralc.read(sys.argv[1])
runs = int(sys.argv[2])
with threadpool_limits(1):
    settings = codec.Settings()
    a = an.analyse(mesh.vertices, mesh.faces, settings.patch_size, settings.laplacian, settings.workers,
                   keep_bases="auto")
    codec.analyse = lambda *args, **kwargs: a  # rate control and the mode choice only
    walls, cpus = [], []
    for _ in range(runs):
        t, c = time.perf_counter(), time.process_time()
        result = codec.encode(mesh.vertices, mesh.faces, settings)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
rc = result.rate_control
print(json.dumps({"wall": walls, "cpu": cpus, "bytes": len(result.blob), "measurements": len(rc.trials)}))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--code", nargs="+", default=["/work/main", "."])
    ap.add_argument("--meshes", nargs="*", default=["horse"])
    ap.add_argument("--rounds", type=int, default=3, help="child processes per checkout, alternated")
    ap.add_argument("--runs", type=int, default=3, help="encodes per child (the median is quoted)")
    args = ap.parse_args()
    rows = []
    for name in args.meshes:
        src = next(MESH_DIR.glob(name + ".*"))
        results = {code: [] for code in args.code}
        for _ in range(args.rounds):
            for code in args.code:
                env = dict(os.environ, PYTHONPATH=str(Path(code).resolve()))
                out = subprocess.run([sys.executable, "-c", CHILD, str(src), str(args.runs)], env=env, check=True,
                                     capture_output=True, text=True, cwd=tempfile.gettempdir()).stdout
                results[code].append(json.loads(out))
                print(name, code, results[code][-1], file=sys.stderr, flush=True)
        for code, runs in results.items():
            cpu = statistics.median(statistics.median(r["cpu"]) for r in runs)
            wall = statistics.median(statistics.median(r["wall"]) for r in runs)
            rows.append((name, code, runs[-1]["bytes"], runs[-1]["measurements"], cpu, wall))
    print(f"Command: `python bench/bench_rate_control_cpu.py {' '.join(sys.argv[1:])}`, load average "
          f"{os.getloadavg()[0]:.1f} at the end\n")
    print("| mesh | code | bytes | measurements | CPU s (median) | wall s (median) |\n|---|---|---|---|---|---|")
    for name, code, size, measured, cpu, wall in rows:
        print(f"| {name} | {code} | {size} | {measured} | {cpu:.2f} | {wall:.2f} |")


if __name__ == "__main__":
    main()
