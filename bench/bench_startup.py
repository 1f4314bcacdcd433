"""Start-up cost of the command line, in whole processes, next to bare Python and DracoPy.

Measures the median wall time of several fresh processes for each command
(the commands take turns, so that a change in the machine's load hits all of
them alike), among them the issue's floor: ``encode`` plus ``decode`` of a
~1,000-vertex mesh (:func:`small_meshes.decimated_spot`) at default settings,
next to a DracoPy process doing the same. Also the import time of the CLI
(``python -X importtime``) and the time a fresh process takes to load the
numba connectivity kernels from their on-disk cache. With ``--before TREE``
(a copy of another revision, e.g. ``git archive main | tar -x -C /tmp/before``)
the small mesh's encode and decode also run from that tree, in the same
rounds. Wall and CPU (user + sys) seconds. Writes ``bench/results/startup.md``.

    python bench/bench_startup.py --repeats 7 [--before /tmp/before]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from small_meshes import decimated_spot  # bench/small_meshes.py, beside this script

ROOT = Path(__file__).resolve().parent.parent
# Bytecode as an installed package has it (a session may set PYTHONDONTWRITEBYTECODE,
# which makes every process compile every module it imports).
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
ENV["PYTHONPATH"] = str(ROOT)
PY = sys.executable
#: Processes run in a directory without a ``spectralc`` folder: ``python -m`` puts the working directory
#: first on the path, where a source tree's package would shadow PYTHONPATH (``--before`` ran this tree).
NEUTRAL = Path(tempfile.gettempdir())


def walls(cases, repeats):
    """Wall and CPU times (s) of ``repeats`` rounds in which every command of ``cases`` runs once, in turn.

    A case is ``(label, args)`` or ``(label, args, env)``.
    """
    times = {case[0]: [] for case in cases}
    cpu = {case[0]: [] for case in cases}
    for _ in range(repeats):
        for label, args, *env in cases:
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t = time.perf_counter()
            proc = subprocess.run(args, env=env[0] if env else ENV, capture_output=True, cwd=NEUTRAL)
            times[label].append(time.perf_counter() - t)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu[label].append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            if proc.returncode not in (0, 2):  # 2: the argument-error case
                raise SystemExit(f"{label} failed:\n{proc.stderr.decode()}")
    return times, cpu


def import_time_of(args):
    """Cumulative import time (s) of the top-level modules, from ``-X importtime``."""
    proc = subprocess.run([PY, "-X", "importtime", *args], env=ENV, capture_output=True, text=True, cwd=NEUTRAL)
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
ready = connectivity.kernels_ready()  # imports numba and the kernel modules
t1 = time.perf_counter()
connectivity.compile_kernels()
print(ready, t1 - t, time.perf_counter() - t1)
"""

DRACO = """
import DracoPy, numpy as np
V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)
DracoPy.decode(DracoPy.encode(V, np.array([[0, 1, 2]], dtype=np.uint32)))
"""

# The peer's processes on the ~1,000-vertex mesh: read + encode + write, and read + decode.
DRACO_ENCODE = """
import sys, DracoPy
from spectralc import mesh_io
m = mesh_io.read(sys.argv[1])
open(sys.argv[2], "wb").write(DracoPy.encode(m.vertices, m.faces))
"""
DRACO_DECODE = """
import sys, DracoPy
DracoPy.decode(open(sys.argv[1], "rb").read())
"""

#: (encode, decode) labels whose medians are summed in the report.
PAIRS = [("spectralc encode small.obj (1,002 vertices, default settings)", "spectralc decode small.spc"),
         ("DracoPy encode small.obj (peer: read + encode + write)", "DracoPy decode small.drc (peer)")]
BEFORE = ("before: spectralc encode small.obj", "before: spectralc decode small.spc")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--before", type=Path, default=None,
                        help="another source tree whose small-mesh encode and decode run in the same rounds")
    args = parser.parse_args()
    n = args.repeats
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        tri = tmp / "tri.obj"
        tri.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
        small = tmp / "small.obj"
        sys.path.insert(0, str(ROOT))
        from spectralc import mesh_io

        mesh_io.write(small, *decimated_spot())
        spc = tmp / "spot.spc"
        subprocess.run([PY, "-m", "spectralc", "encode", str(ROOT / "sample_meshes" / "spot.obj"), "-o", str(spc),
                        "--step", "1e-3", "-q"], env=ENV, check=True, cwd=NEUTRAL)
        small_spc, drc = tmp / "small.spc", tmp / "small.drc"
        subprocess.run([PY, "-c", DRACO_ENCODE, str(small), str(drc)], env=ENV, check=True, cwd=NEUTRAL)
        cases = [
            ("python -c pass (bare interpreter)", [PY, "-c", "pass"]),
            ("python -c 'import DracoPy' + a 1-triangle round trip (peer)", [PY, "-c", DRACO]),
            ("spectralc --help", [PY, "-m", "spectralc", "--help"]),
            ("spectralc encode --help", [PY, "-m", "spectralc", "encode", "--help"]),
            ("spectralc encode (argument error)", [PY, "-m", "spectralc", "encode"]),
            ("spectralc info spot.spc", [PY, "-m", "spectralc", "info", str(spc)]),
            ("spectralc encode tri.obj --step 1e-3", [PY, "-m", "spectralc", "encode", str(tri), "-o",
                                                       str(tmp / "t.spc"), "--step", "1e-3", "-q", "-f"]),
            ("spectralc decode spot.spc", [PY, "-m", "spectralc", "decode", str(spc), "-o",
                                           str(tmp / "d.ply"), "-q", "-f"]),
            (PAIRS[0][0], [PY, "-m", "spectralc", "encode", str(small), "-o", str(small_spc), "-q", "-f"]),
            (PAIRS[0][1], [PY, "-m", "spectralc", "decode", str(small_spc), "-o", str(tmp / "small.ply"),
                           "-q", "-f"]),
            (PAIRS[1][0], [PY, "-c", DRACO_ENCODE, str(small), str(drc)]),
            (PAIRS[1][1], [PY, "-c", DRACO_DECODE, str(drc)]),
        ]
        pairs = list(PAIRS)
        if args.before is not None:
            old = dict(ENV, PYTHONPATH=str(args.before.resolve()))
            old_spc = tmp / "before.spc"
            subprocess.run([PY, "-m", "spectralc", "encode", str(small), "-o", str(old_spc), "-q"], env=old,
                           check=True, cwd=NEUTRAL)
            cases += [(BEFORE[0], [PY, "-m", "spectralc", "encode", str(small), "-o", str(old_spc), "-q", "-f"], old),
                      (BEFORE[1], [PY, "-m", "spectralc", "decode", str(old_spc), "-o", str(tmp / "before.ply"),
                                   "-q", "-f"], old)]
            pairs.append(BEFORE)
        load = os.getloadavg()[0]
        times, cpu = walls(cases, n)
        load = f"{load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
        kernel = []
        for _ in range(n):
            out = subprocess.run([PY, "-c", KERNEL_LOAD], env=ENV, capture_output=True, text=True, check=True,
                                 cwd=NEUTRAL).stdout.split()
            kernel.append((out[0] == "True", float(out[1]), float(out[2])))
        imports = {case[0]: import_time_of(case[1][1:]) for case in cases[2:6] + cases[8:10]}

    lines = ["# Start-up", "",
             f"`python bench/bench_startup.py --repeats {n}"
             f"{'' if args.before is None else f' --before {args.before}'}`; {os.cpu_count()} cores, Python "
             f"{sys.version.split()[0]}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
             f"{load}. Whole processes started with the interpreter itself (not a pyenv shim); median of {n} "
             "rounds in which every command runs once, in turn; CPU is user + sys of the process.", "",
             "| command | median wall s | min | max | median CPU s | imports (s, -X importtime) |",
             "|---|---|---|---|---|---|"]
    for label, *_ in cases:
        imp = imports.get(label)
        t = times[label]
        lines.append(f"| {label} | {statistics.median(t):.3f} | {min(t):.3f} | {max(t):.3f} | "
                     f"{statistics.median(cpu[label]):.3f} | {'' if imp is None else f'{imp:.3f}'} |")
    lines += [""]
    for encode, decode in pairs:
        total = [a + b for a, b in zip(times[encode], times[decode])]
        total_cpu = [a + b for a, b in zip(cpu[encode], cpu[decode])]
        lines.append(f"- {encode.split(' small')[0]} + decode, two processes: median {statistics.median(total):.3f} s "
                     f"wall, {statistics.median(total_cpu):.3f} s CPU")
    ready = all(k[0] for k in kernel)
    lines += ["", "Numba connectivity kernels in a fresh process, from the on-disk cache "
              f"(cache current in every run: {ready}; a small mesh's encode and decode no longer load them):", "",
              f"- import numba + the kernel modules and check the cache stamp: median "
              f"{statistics.median(k[1] for k in kernel):.3f} s",
              f"- load every kernel from the cache (code and decode a tetrahedron and an open fan): median "
              f"{statistics.median(k[2] for k in kernel):.3f} s"]
    text = "\n".join(lines) + "\n"
    (ROOT / "bench" / "results" / "startup.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
