"""The compact framing of format version 4: bytes saved per file, and whole files against Draco at equal RMS.

For every mesh and ``--max-error`` bound, the rate-controlled file
(``codec.Settings(max_error=e)``, mode "auto") is written by the code on
``PYTHONPATH``, decoded and measured with the project's metric. Its bytes in
version 4 are set beside the same payloads in version 3's framing
(``bitstream.reframe(blob, 2)``, available only when the code is version 4's),
and against Draco's whole file at the RMS reached (the better of levels 7 and
10, log-log interpolated over its 5..16-bit sweep, as in
``bench_predictive.py``).

Run it once on the tree before the change and once after, in one session,
to compare what rate control then chooses (the mode and step follow the file sizes)::

    PYTHONPATH=/work/main python bench/bench_compact.py --label before > before.md
    PYTHONPATH=$PWD      python bench/bench_compact.py --label after  > after.md

``--large`` adds bunny and horse (rate control there takes minutes a mesh).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_predictive import DRACO_BITS, LEVELS, low_poly  # noqa: E402
from draco_baseline import MESH_DIR, draco_round_trip, interpolate_loglog  # noqa: E402

import spectralc  # noqa: E402
from spectralc import bitstream, codec, container, metrics  # noqa: E402

SMALL_SHARED = ("suzanne.obj", "spot.obj", "fandisk.obj", "cow.obj", "cheburashka.obj")
LARGE_SHARED = ("stanford-bunny.obj", "horse.ply")
ERRORS = (1e-3, 3e-4, 1e-4, 5e-5)


def draco_curves(V, F):
    """Per level: (rms list, bytes list) over :data:`DRACO_BITS`."""
    curves = {}
    for lv in LEVELS:
        rms, size = [], []
        for q in DRACO_BITS:
            n_bytes, V2, F2 = draco_round_trip(V, F, q, lv)
            rms.append(metrics.surface_error(V, F, V2, F2, with_max=False)["rms"])
            size.append(n_bytes)
        curves[lv] = (rms, size)
    return curves


def rows_for(name, V, F, errors):
    n = len(V)
    curves = draco_curves(V, F)
    for e in errors:
        r = codec.encode(V, F, codec.Settings(max_error=e))
        W, G = codec.decode(r.blob)
        rms = metrics.surface_error(r.vertices, r.faces, W, G, with_max=False)["rms"]
        draco = min(interpolate_loglog(rms, *curves[lv]) for lv in LEVELS)
        version = container.version(r.blob)
        old = len(bitstream.reframe(r.blob, 2)) if version == 4 else len(r.blob)
        info = codec.describe(r.blob)
        fixed = info.get("container_bytes", 20) + info["sections"]["PARM"]
        yield (f"| {name} | {n} | {e:g} | {r.mode} | {rms:.3g} | v{version} | {len(r.blob)} | {old} | "
               f"{old - len(r.blob)} | {8 * (old - len(r.blob)) / n:.2f} | {fixed} | {8 * len(r.blob) / n:.2f} | "
               f"{8 * draco / n:.2f} | {len(r.blob) / draco:.2f} | {old / draco:.2f} |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--label", default="")
    parser.add_argument("--large", action="store_true")
    parser.add_argument("--only", nargs="*", help="mesh names to run (default: all)")
    args = parser.parse_args(argv)
    meshes = dict(low_poly())
    for name in SMALL_SHARED + (LARGE_SHARED if args.large else ()):
        m = spectralc.read(str(MESH_DIR / name))
        meshes[name] = (m.vertices, m.faces)
    print(f"{args.label}: whole files at equal surface RMS (mode auto), bytes and bits per vertex\n")
    print("| mesh | V | --max-error | mode | rms | version | bytes | same payloads, v3 framing | saved | "
          "saved bpv | header + PARM | bpv | Draco bpv (best of cl 7, 10) | ratio | ratio in v3 framing |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, (V, F) in meshes.items():
        if args.only and name not in args.only:
            continue
        for row in rows_for(name, np.asarray(V, float), np.asarray(F, np.int64), ERRORS):
            print(row, flush=True)


if __name__ == "__main__":
    main()
