"""Per-file cost of many small meshes: one batch process against one process per file, next to DracoPy.

Makes a folder of small meshes (:func:`small_meshes.perturbed_copies`: by
default perturbed copies of spot decimated to 1,002 vertices; ``--base mixed``
for icospheres, tori and suzannes of 500-1,000 vertices), then measures, at
default settings, ``--runs`` times (medians are reported):

- ``spectralc encode DIR/*.obj -d OUT/`` (one process) and ``spectralc decode OUT/*.spc -d DEC/``;
- one ``spectralc encode``/``decode`` process per file, on ``--single`` files;
- DracoPy (default settings) per file: in one process, and one process per file.

Wall seconds per file, and the CPU seconds (user + sys) of the spectralc
processes, which the shared machine's load moves less. Writes
``bench/results/batch.md``.

    python bench/bench_batch.py --files 200 --single 8 --runs 3
"""

from __future__ import annotations

import argparse
import glob
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from small_meshes import perturbed_copies  # bench/small_meshes.py, beside this script

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from spectralc import mesh_io  # noqa: E402
from spectralc.codec import DEFAULT_MAX_ERROR  # noqa: E402

# Bytecode as an installed package has it (a session may set PYTHONDONTWRITEBYTECODE).
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
ENV["PYTHONPATH"] = str(ROOT)
PY = sys.executable
CLI = [PY, "-m", "spectralc"]


FAILURES = []
#: CPU seconds (user + sys) of the last process :func:`timed` ran.
LAST_CPU = [0.0]


def timed(args, batch=False):
    """Wall seconds of one process; in a batch, inputs that fail (exit 1) are counted, not fatal."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(args, env=ENV, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    LAST_CPU[0] = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    if proc.returncode not in ((0, 1) if batch else (0,)):
        raise SystemExit(f"{' '.join(map(str, args[:6]))} ... failed:\n{proc.stderr}")
    FAILURES.extend(line for line in proc.stderr.splitlines() if "error:" in line)
    return wall


def timed_cpu(args, batch=False):
    """``(wall, CPU)`` seconds of one process (see :func:`timed`)."""
    wall = timed(args, batch)
    return wall, LAST_CPU[0]


DRACO_ONE = """
import sys, DracoPy, trimesh, numpy as np
m = trimesh.load(sys.argv[1], process=False)
blob = DracoPy.encode(np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32))
open(sys.argv[2], "wb").write(blob)
"""


DRACO_DECODE_ONE = """
import sys, DracoPy
DracoPy.decode(open(sys.argv[1], "rb").read())
"""


def one_run(paths, tmp, n_single):
    """Seconds per file of every row, for one run (fresh output folders)."""
    import DracoPy

    out, dec, one, draco = (tmp / d for d in ("out", "dec", "one", "draco"))
    for d in (out, dec, one, draco):
        d.mkdir()
    n = len(paths)
    wall, cpu = timed_cpu(CLI + ["encode", *map(str, paths), "-d", str(out), "-q"], batch=True)
    row = {"batch encode": wall / n, "batch encode cpu": cpu / n}
    spcs = sorted(glob.glob(str(out / "*.spc")))
    wall, cpu = timed_cpu(CLI + ["decode", *spcs, "-d", str(dec), "-q"], batch=True)
    row["batch decode"], row["batch decode cpu"] = wall / len(spcs), cpu / len(spcs)
    subset = [p for p in paths if (out / (p.stem + ".spc")).exists()][:n_single]
    runs = [timed_cpu(CLI + ["encode", str(p), "-o", str(one / (p.stem + ".spc")), "-q"]) for p in subset]
    row["single encode"] = statistics.median(w for w, _ in runs)
    row["single encode cpu"] = statistics.median(c for _, c in runs)
    runs = [timed_cpu(CLI + ["decode", str(one / (p.stem + ".spc")), "-o", str(one / (p.stem + ".ply")), "-q"])
            for p in subset]
    row["single decode"] = statistics.median(w for w, _ in runs)
    row["single decode cpu"] = statistics.median(c for _, c in runs)
    # DracoPy in one process: read + encode + write per file, like the batch.
    t = time.perf_counter()
    for p in paths:
        m = mesh_io.read(p)
        (draco / (p.stem + ".drc")).write_bytes(DracoPy.encode(m.vertices.astype(np.float32),
                                                               m.faces.astype(np.uint32)))
    row["draco batch encode"] = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for p in paths:
        DracoPy.decode((draco / (p.stem + ".drc")).read_bytes())
    row["draco batch decode"] = (time.perf_counter() - t) / n
    row["draco single encode"] = statistics.median(
        timed([PY, "-c", DRACO_ONE, str(p), str(one / (p.stem + ".drc"))]) for p in subset)
    row["draco single decode"] = statistics.median(
        timed([PY, "-c", DRACO_DECODE_ONE, str(one / (p.stem + ".drc"))]) for p in subset)
    sizes = {"spc": statistics.median(os.path.getsize(s) for s in spcs),
             "drc": statistics.median(os.path.getsize(draco / (p.stem + ".drc")) for p in paths)}
    return row, sizes, len(subset)


ROWS = [
    ("batch encode", "spectralc encode, one batch process (`encode DIR/*.obj -d OUT/`)"),
    ("single encode", "spectralc encode, one process per file"),
    ("batch decode", "spectralc decode, one batch process (`decode OUT/*.spc -d DEC/`)"),
    ("single decode", "spectralc decode, one process per file"),
    ("draco batch encode", "DracoPy encode (defaults), one process (read + encode + write)"),
    ("draco batch decode", "DracoPy decode, one process"),
    ("draco single encode", "DracoPy encode, one `python` process per file (import + read + encode + write)"),
    ("draco single decode", "DracoPy decode, one `python` process per file (import + read + decode)"),
]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=200)
    parser.add_argument("--single", type=int, default=8, help="files run one process each, per run")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--base", choices=["spot", "mixed"], default="spot")
    args = parser.parse_args()

    runs, sizes = [], None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "src").mkdir()
        paths, vertices = perturbed_copies(tmp / "src", args.files, base=args.base)
        # Kernels compiled and stamped before anything is timed (a fresh install compiles once).
        timed(CLI + ["encode", str(paths[0]), "-o", str(tmp / "warm.spc"), "-q"])
        started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        load = os.getloadavg()[0]
        for k in range(args.runs):
            (tmp / f"run{k}").mkdir()
            row, sizes, n_single = one_run(paths, tmp / f"run{k}", args.single)
            runs.append(row)
            print(f"run {k + 1}: " + ", ".join(f"{key} {value:.4f}" for key, value in row.items()), flush=True)
        load = f"{load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"

    kind = ("perturbed copies of spot decimated to 1,002 vertices" if args.base == "spot"
            else "perturbed icospheres, tori and suzannes")
    lines = [
        "# Many small files: one batch process against one process per file",
        "",
        f"`python bench/bench_batch.py --files {args.files} --single {args.single} --runs {args.runs}"
        f"{'' if args.base == 'spot' else ' --base mixed'}`, run {started} on {os.cpu_count()} cores shared "
        f"with other jobs (load average {load}). {len(paths)} meshes of {min(vertices)}-{max(vertices)} "
        f"vertices: {kind}. Default settings (rate control to RMS <= {DEFAULT_MAX_ERROR:g}). Seconds per file: "
        f"the median of {args.runs} runs (their range in the third column); a one-process-per-file figure is, in "
        f"each run, the median over {n_single} files. CPU: user + sys of the spectralc processes.",
        "",
        "| | wall seconds per file | runs | CPU seconds per file |",
        "|---|---|---|---|",
    ]
    for key, label in ROWS:
        values = [r[key] for r in runs]
        cpu = [r[key + " cpu"] for r in runs if key + " cpu" in r]
        lines.append(f"| {label} | {statistics.median(values):.4f} | {min(values):.4f}-{max(values):.4f} | "
                     f"{f'{statistics.median(cpu):.4f}' if cpu else ''} |")
    lines += [
        "",
        f"Median file: spectralc {int(sizes['spc'])} bytes, Draco (DracoPy defaults: 14-bit positions, level 1) "
        f"{int(sizes['drc'])} bytes.",
        "",
        f"Inputs that failed ({len(FAILURES)}, counted in the batch times, skipped by the per-file runs):",
        "",
        *[f"- `{line}`" for line in FAILURES],
    ]
    text = "\n".join(lines) + "\n"
    (ROOT / "bench" / "results" / "batch.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
