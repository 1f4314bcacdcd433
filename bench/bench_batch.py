"""Per-file cost of many small meshes: one batch process against one process per file, next to DracoPy.

Makes a folder of small meshes (perturbed subdivided icospheres and tori,
about 600-1,000 vertices, and perturbed copies of ``sample_meshes/suzanne.obj``),
then measures, at default settings:

- ``spectralc encode DIR/*.obj -d OUT/`` (one process) and ``spectralc decode OUT/*.spc -d DEC/``;
- one ``spectralc encode``/``decode`` process per file, on a subset;
- DracoPy (default settings) per file: in one process, and one process per file.

Writes ``bench/results/batch.md``.

    python bench/bench_batch.py --files 200 --single 12
"""

from __future__ import annotations

import argparse
import glob
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from spectralc import mesh_io  # noqa: E402

ENV = dict(os.environ, PYTHONPATH=str(ROOT))
PY = sys.executable
CLI = [PY, "-m", "spectralc"]


def torus(major, minor, R, r):
    u, v = np.meshgrid(np.arange(major), np.arange(minor), indexing="ij")
    a, b = 2 * np.pi * u.ravel() / major, 2 * np.pi * v.ravel() / minor
    V = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], axis=1)
    idx = lambda i, j: (i % major) * minor + (j % minor)  # noqa: E731
    i, j = u.ravel(), v.ravel()
    F = np.concatenate([np.stack([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], 1),
                        np.stack([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)], 1)])
    return V, F


def make_meshes(folder: Path, count: int, seed: int = 0):
    """``count`` small OBJ meshes in ``folder``; returns their paths and vertex counts."""
    rng = np.random.default_rng(seed)
    suzanne = mesh_io.read(ROOT / "sample_meshes" / "suzanne.obj")
    sphere = trimesh.creation.icosphere(subdivisions=3)
    paths, sizes = [], []
    for k in range(count):
        kind = k % 3
        if kind == 0:
            V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
            V = V * (1 + 0.15 * np.sin(rng.uniform(1, 4) * V[:, :1] + rng.uniform(0, 6)))
        elif kind == 1:
            V, F = torus(40, 25, 1.0, rng.uniform(0.2, 0.45))
        else:
            V, F = suzanne.vertices, suzanne.faces
        V = V * rng.uniform(0.5, 2, 3) + 0.002 * rng.standard_normal(V.shape)
        path = folder / f"m{k:03d}.obj"
        mesh_io.write(path, V, F)
        paths.append(path)
        sizes.append(len(V))
    return paths, sizes


FAILURES = []


def timed(args, batch=False):
    """Wall seconds of one process; in a batch, inputs that fail (exit 1) are counted, not fatal."""
    t = time.perf_counter()
    proc = subprocess.run(args, env=ENV, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode not in ((0, 1) if batch else (0,)):
        raise SystemExit(f"{' '.join(map(str, args[:6]))} ... failed:\n{proc.stderr}")
    FAILURES.extend(line for line in proc.stderr.splitlines() if "error:" in line)
    return time.perf_counter() - t


DRACO_ONE = """
import sys, DracoPy, trimesh, numpy as np
m = trimesh.load(sys.argv[1], process=False)
blob = DracoPy.encode(np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32))
open(sys.argv[2], "wb").write(blob)
"""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=200)
    parser.add_argument("--single", type=int, default=12, help="files run one process each")
    args = parser.parse_args()
    import DracoPy

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src, out, dec, one, draco = (tmp / d for d in ("src", "out", "dec", "one", "draco"))
        for d in (src, out, dec, one, draco):
            d.mkdir()
        paths, sizes = make_meshes(src, args.files)
        subset = paths[: args.single]
        # Kernels compiled and stamped before anything is timed (a fresh install compiles once).
        timed(CLI + ["encode", str(paths[0]), "-o", str(tmp / "warm.spc"), "-q"])

        started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        t_batch_enc = timed(CLI + ["encode", *map(str, paths), "-d", str(out), "-q"], batch=True)
        spcs = sorted(glob.glob(str(out / "*.spc")))
        t_batch_dec = timed(CLI + ["decode", *spcs, "-d", str(dec), "-q"], batch=True)
        subset = [p for p in paths if (out / (p.stem + ".spc")).exists()][: args.single]
        single_enc = [timed(CLI + ["encode", str(p), "-o", str(one / (p.stem + ".spc")), "-q"]) for p in subset]
        single_dec = [timed(CLI + ["decode", str(one / (p.stem + ".spc")), "-o", str(one / (p.stem + ".ply")),
                                   "-q"]) for p in subset]
        # DracoPy in one process: read + encode + write per file, like the batch.
        t = time.perf_counter()
        for p in paths:
            m = mesh_io.read(p)
            blob = DracoPy.encode(m.vertices.astype(np.float32), m.faces.astype(np.uint32))
            (draco / (p.stem + ".drc")).write_bytes(blob)
        t_draco_batch = time.perf_counter() - t
        t = time.perf_counter()
        for p in paths:
            DracoPy.decode((draco / (p.stem + ".drc")).read_bytes())
        t_draco_batch_dec = time.perf_counter() - t
        draco_single = [timed([PY, "-c", DRACO_ONE, str(p), str(one / (p.stem + ".drc"))]) for p in subset]
        spc_bytes = [os.path.getsize(s) for s in spcs]
        drc_bytes = [os.path.getsize(draco / (p.stem + ".drc")) for p in paths]

    n = len(paths)
    lines = [
        "# Many small files: one batch process against one process per file",
        "",
        f"`python bench/bench_batch.py --files {args.files} --single {args.single}`, run {started} on "
        f"{os.cpu_count()} cores shared with other jobs. {n} meshes of {min(sizes)}-{max(sizes)} vertices "
        f"(median {int(statistics.median(sizes))}): perturbed icospheres, tori and suzannes. Default settings "
        "(rate control to RMS <= 1.9e-4). The one-process-per-file columns are medians over the first "
        f"{len(subset)} files.",
        "",
        "| | seconds per file | total |",
        "|---|---|---|",
        f"| spectralc encode, one batch process (`encode DIR/*.obj -d OUT/`) | {t_batch_enc / n:.3f} | "
        f"{t_batch_enc:.1f} s |",
        f"| spectralc encode, one process per file | {statistics.median(single_enc):.3f} | |",
        f"| spectralc decode, one batch process (`decode OUT/*.spc -d DEC/`) | {t_batch_dec / n:.3f} | "
        f"{t_batch_dec:.1f} s |",
        f"| spectralc decode, one process per file | {statistics.median(single_dec):.3f} | |",
        f"| DracoPy encode (defaults), one process (read + encode + write) | {t_draco_batch / n:.4f} | "
        f"{t_draco_batch:.2f} s |",
        f"| DracoPy decode, one process | {t_draco_batch_dec / n:.4f} | {t_draco_batch_dec:.2f} s |",
        f"| DracoPy encode, one `python` process per file (import + read + encode + write) | "
        f"{statistics.median(draco_single):.3f} | |",
        "",
        f"Median file: spectralc {int(statistics.median(spc_bytes))} bytes, Draco (DracoPy defaults: 14-bit "
        f"positions, level 1) {int(statistics.median(drc_bytes))} bytes.",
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
