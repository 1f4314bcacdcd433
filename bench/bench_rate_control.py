"""How well rate control predicts the error, and what it costs.

For each shared mesh and bound, ``rate_control.encode_for_error`` runs on one
analysis; the table shows every measured trial: the predicted error (Parseval
error × the ratio learnt so far) against the measured one, the number of
measurements and the wall time of the search (analysis excluded).

Usage::

    python bench/bench_rate_control.py      # writes bench/results/rate_control.md
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import spectralc
from spectralc import rate_control
from spectralc.analysis import analyse

HERE = Path(__file__).resolve().parent
MESH_DIR = HERE.parent.parent / "shared" / "meshes"
MESHES = ("stanford-bunny.obj", "horse.ply", "fandisk.obj", "spot.obj", "cheburashka.obj")
BOUNDS = (("rms", 1e-3), ("rms", 3e-4), ("rms", 1e-4), ("hausdorff", 3e-3))


def main():
    lines = ["# Rate control: predicted against measured error", "",
             "Command: `python bench/bench_rate_control.py`. Each trial's prediction is made before it is "
             "measured (the first with the fixed guess 0.4 × Parseval error for RMS, 2.5× for the maximum; "
             "later ones with the ratio learnt from the trials before, or between two measured steps). Each kept "
             "fraction 1, 0.6, 0.4 is searched in turn, starting from the ratio learnt on the one before; the "
             "smallest file wins. Search time excludes the analysis.", "",
             "| mesh | bound | trials (kept fraction: predicted → measured) | measurements | chosen | search s |",
             "|---|---|---|---|---|---|"]
    for name in MESHES:
        mesh = spectralc.read(MESH_DIR / name)
        analysis = analyse(mesh.vertices, mesh.faces)
        for kind, bound in BOUNDS:
            t = time.perf_counter()
            r = rate_control.encode_for_error(analysis, bound, kind=kind)
            seconds = time.perf_counter() - t
            trials = "; ".join(f"k{x['keep']:g}: {x['predicted']:.3g} → {x['measured']:.3g}" for x in r.trials)
            lines.append(f"| {Path(name).stem} | {kind} ≤ {bound:g} | {trials} | {len(r.trials)} | "
                         f"keep {r.keep:g}, {len(r.blob)} | {seconds:.1f} |")
            print(lines[-1], file=sys.stderr, flush=True)
    out = HERE / "results" / "rate_control.md"
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
