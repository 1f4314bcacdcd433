"""What rate control costs and chooses: default file sizes, measurements, search time.

For each shared mesh: one analysis, then ``rate_control.encode_for_error`` for
the default bound (RMS <= codec.DEFAULT_MAX_ERROR, keep = 1, as the CLI's
default), and for a Hausdorff bound. The file is decoded and measured again
with the full project metric (``metrics.surface_error``, both directions,
vertex + edge + face samples) as ``spectralc compare`` would. Search times
exclude the analysis; medians of ``--repeats`` runs. The pymeshlab peer is
one full ``surface_error`` call on the same pair, timed in the same run.

Usage::

    python bench/bench_rate_control_cost.py [--repeats 3] [--json out.json]
"""

from __future__ import annotations

from timing import median_time  # bench/timing.py, beside this script

import argparse
import json
import sys
import time
from pathlib import Path

import spectralc
from spectralc import codec, metrics, rate_control

HERE = Path(__file__).resolve().parent
MESH_DIR = HERE.parent.parent / "shared" / "meshes"
MESHES = ("stanford-bunny.obj", "horse.ply", "fandisk.obj", "spot.obj", "cheburashka.obj")
HAUSDORFF_BOUND = 3e-3


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--meshes", nargs="*", default=list(MESHES))
    parser.add_argument("--json", help="also write the rows as JSON here")
    args = parser.parse_args(argv)
    rows = []
    for name in args.meshes:
        mesh = spectralc.read(MESH_DIR / name)
        analysis = codec.analyse(mesh.vertices, mesh.faces)
        for kind, bound, keep in (("rms", codec.DEFAULT_MAX_ERROR, 1.0), ("hausdorff", HAUSDORFF_BOUND, 1.0)):
            seconds, r = median_time(lambda: rate_control.encode_for_error(analysis, bound, kind=kind, keep=keep),
                                args.repeats)
            V, F = codec.decode(r.blob)
            peer_s, err = median_time(lambda: metrics.surface_error(analysis.vertices, analysis.faces, V, F), 1)
            row = {"mesh": Path(name).stem, "vertices": len(mesh.vertices), "kind": kind, "bound": bound,
                   "bytes": len(r.blob), "measurements": len(r.trials), "search_s": seconds,
                   "reported_rms": r.error["rms"], "reported_max": r.error["max"],
                   "compare_rms": err["rms"], "compare_max": err["max"], "pymeshlab_metric_s": peer_s}
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    print("| mesh | bound | bytes | measurements | search s (median) | reported rms / max | compare rms / max "
          "| one pymeshlab metric s |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['mesh']} | {r['kind']} <= {r['bound']:g} | {r['bytes']} | {r['measurements']} | "
              f"{r['search_s']:.2f} | {r['reported_rms']:.3e} / {r['reported_max']:.3e} | "
              f"{r['compare_rms']:.3e} / {r['compare_max']:.3e} | {r['pymeshlab_metric_s']:.2f} |")


if __name__ == "__main__":
    main()
