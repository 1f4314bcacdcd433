"""Start-up cost of the command line, in whole processes, next to bare Python and DracoPy.

Measures the median wall time of several fresh processes for each command,
the import time of the CLI (``python -X importtime``) and the time a fresh
process takes to load the numba connectivity kernels from their on-disk
cache. Writes ``bench/results/startup.md``.

    python bench/bench_startup.py --repeats 7
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
PY = sys.executable


def wall(args, repeats, input_bytes=None):
    """Median and all wall times (s) of ``repeats`` runs of ``args``."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(args, env=ENV, input=input_bytes, capture_output=True, cwd=ROOT)
        times.append(time.perf_counter() - t)
    return statistics.median(times), times


def import_time_of(args):
    """Cumulative import time (s) of the top-level modules, from ``-X importtime``."""
    proc = subprocess.run([PY, "-X", "importtime", *args], env=ENV, capture_output=True, text=True, cwd=ROOT)
    total = 0
    for line in proc.stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            _, cumulative, name = line.split("|")
            if cumulative.strip().isdigit() and not name.startswith("  "):  # depth 0: one leading space
                total += int(cumulative)
    return total / 1e6


KERNEL_LOAD = """
import time
t = time.perf_counter()
from spectralc import connectivity
ready = connectivity.kernels_ready()
t1 = time.perf_counter()
connectivity.compile_kernels()
print(ready, t1 - t, time.perf_counter() - t1)
"""

DRACO = """
import DracoPy, numpy as np
V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)
DracoPy.decode(DracoPy.encode(V, np.array([[0, 1, 2]], dtype=np.uint32)))
"""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    n = args.repeats
    with tempfile.TemporaryDirectory() as tmp:
        tri = Path(tmp) / "tri.obj"
        tri.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
        spc = Path(tmp) / "spot.spc"
        subprocess.run([PY, "-m", "spectralc", "encode", str(ROOT / "sample_meshes" / "spot.obj"), "-o", str(spc),
                        "--step", "1e-3", "-q"], env=ENV, check=True, cwd=ROOT)
        cases = [
            ("python -c pass (bare interpreter)", [PY, "-c", "pass"]),
            ("python -c 'import DracoPy' + a 1-triangle round trip (peer)", [PY, "-c", DRACO]),
            ("spectralc --help", [PY, "-m", "spectralc", "--help"]),
            ("spectralc encode --help", [PY, "-m", "spectralc", "encode", "--help"]),
            ("spectralc encode (argument error)", [PY, "-m", "spectralc", "encode"]),
            ("spectralc info spot.spc", [PY, "-m", "spectralc", "info", str(spc)]),
            ("spectralc encode tri.obj --step 1e-3", [PY, "-m", "spectralc", "encode", str(tri), "-o",
                                                       str(Path(tmp) / "t.spc"), "--step", "1e-3", "-q", "-f"]),
            ("spectralc decode spot.spc", [PY, "-m", "spectralc", "decode", str(spc), "-o",
                                           str(Path(tmp) / "d.ply"), "-q", "-f"]),
        ]
        rows = [(label, *wall(cmd, n)) for label, cmd in cases]
        kernel = []
        for _ in range(n):
            out = subprocess.run([PY, "-c", KERNEL_LOAD], env=ENV, capture_output=True, text=True, check=True,
                                 cwd=ROOT).stdout.split()
            kernel.append((out[0] == "True", float(out[1]), float(out[2])))
        imports = {label: import_time_of(cmd[1:]) for label, cmd in cases[2:6]}

    lines = ["# Start-up", "",
             f"`python bench/bench_startup.py --repeats {n}`; {os.cpu_count()} cores, Python "
             f"{sys.version.split()[0]}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. "
             "Whole processes started with the interpreter itself (not a pyenv shim); "
             f"median of {n} runs, the machine shared with other jobs.", "",
             "| command | median wall s | min | max | imports (s, -X importtime) |", "|---|---|---|---|---|"]
    for label, median, times in rows:
        imp = imports.get(label)
        lines.append(f"| {label} | {median:.3f} | {min(times):.3f} | {max(times):.3f} | "
                     f"{'' if imp is None else f'{imp:.3f}'} |")
    ready = all(k[0] for k in kernel)
    lines += ["", "Numba connectivity kernels in a fresh process, from the on-disk cache "
              f"(cache current in every run: {ready}):", "",
              f"- import numba + the kernel modules and check the cache stamp: median "
              f"{statistics.median(k[1] for k in kernel):.3f} s",
              f"- load every kernel from the cache (code and decode a tetrahedron and an open fan): median "
              f"{statistics.median(k[2] for k in kernel):.3f} s"]
    text = "\n".join(lines) + "\n"
    (ROOT / "bench" / "results" / "startup.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
