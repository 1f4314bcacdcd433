"""The default file (``spectralc encode`` with no options) against Draco's default file, on every shared mesh.

Issue 14 item 5: with no options, encode should reach surface RMS <= 7e-5 of the
bbox diagonal and be smaller than Draco's default file (quantization 11 bits,
compression level 7). For each mesh in ``../shared/meshes``: the whole
auto-mode encode (spectral with or without a detail layer, or predictive,
whichever rate control keeps), its decode, the project's metric
(:func:`spectralc.metrics.surface_error`, ``compare``'s samples), Draco's default
file, and Draco's sweep (levels 7 and 10, 8..16 bits, best of the two,
interpolated log-log at the RMS spectralc reached). Times are one run each
(wall seconds, whole library calls), next to Draco's in the same run.

Usage::

    python bench/bench_default.py                  # writes bench/results/default.md
    python bench/bench_default.py spot.obj fandisk.obj
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from draco_baseline import MESH_DIR, RESULTS_DIR, draco_round_trip, interpolate_loglog  # noqa: E402

from spectralc import codec, container, mesh_io, metrics  # noqa: E402

#: Draco's default file: draco_encoder's -qp 11 and -cl 7.
DRACO_DEFAULT = (11, 7)
SWEEP_BITS = tuple(range(8, 17))
SWEEP_LEVELS = (7, 10)
COMMAND = "python bench/bench_default.py"


def measure(path):
    """One mesh's row: spectralc's default file and Draco's, with their errors and times."""
    mesh = mesh_io.read(path)
    V, F = mesh.vertices, mesh.faces
    t = time.perf_counter()
    result = codec.encode(V, F, codec.Settings())
    t_enc = time.perf_counter() - t
    t = time.perf_counter()
    V2, F2 = codec.decode(result.blob)
    t_dec = time.perf_counter() - t
    err = metrics.surface_error(V, F, V2, F2)
    tags = list(container.unpack(result.blob))
    mode = "predictive" if "PRED" in tags else ("spectral + detail layer" if "DETL" in tags else "spectral")

    bits, level = DRACO_DEFAULT
    t = time.perf_counter()
    d_size, DV, DF = draco_round_trip(V, F, bits, level)
    t_draco = time.perf_counter() - t
    d_err = metrics.surface_error(V, F, DV, DF)
    sweep = {}
    for lv in SWEEP_LEVELS:
        pts = []
        for b in SWEEP_BITS:
            size, SV, SF = draco_round_trip(V, F, b, lv)
            pts.append((metrics.surface_error(V, F, SV, SF, with_max=False)["rms"], size))
        pts.sort()
        try:
            sweep[lv] = interpolate_loglog(err["rms"], [p[0] for p in pts], [p[1] for p in pts])
        except ValueError:  # spectralc's RMS is outside this level's sweep
            sweep[lv] = np.inf
    draco_equal = min(sweep.values())
    return {
        "mesh": Path(path).name, "vertices": len(V), "bytes": len(result.blob), "mode": mode,
        "rms": err["rms"], "max": err["max"], "draco_bytes": d_size, "draco_rms": d_err["rms"],
        "draco_equal_rms_bytes": draco_equal, "encode_s": t_enc, "decode_s": t_dec, "draco_s": t_draco,
    }


def markdown(rows, load):
    lines = [
        "# The default file against Draco's default file", "",
        f"Command: `{COMMAND}`; {platform.processor() or platform.machine()}, 2 cores, load average "
        f"{load[0]:.1f} at the start, {load[1]:.1f} at the end; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. "
        "Whole files; RMS and max relative to the bbox diagonal (project metric); Draco default = 11 bits, level 7; "
        "'Draco at equal RMS' = best of levels 7 and 10 on its 8-16-bit sweep, interpolated at spectralc's RMS. "
        "Times: one run each, library calls (spectralc's encode includes rate control's measurements; "
        "Draco's is encode + decode).", "",
        "| mesh | vertices | mode kept | bytes | RMS | max/RMS | Draco default bytes (RMS) | ratio to Draco default "
        "| ratio at equal RMS | encode s | decode s | Draco enc+dec s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['mesh']} | {r['vertices']:,} | {r['mode']} | {r['bytes']:,} | {r['rms']:.2e} | {r['max'] / r['rms']:.1f} "
            f"| {r['draco_bytes']:,} ({r['draco_rms']:.2e}) | {r['bytes'] / r['draco_bytes']:.2f} "
            f"| {r['bytes'] / r['draco_equal_rms_bytes']:.2f} | {r['encode_s']:.1f} | {r['decode_s']:.2f} | {r['draco_s']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    import os

    names = (argv if argv is not None else sys.argv[1:]) or sorted(p.name for p in MESH_DIR.glob("*") if p.suffix in (".obj", ".ply"))
    load0 = os.getloadavg()[0]
    rows = []
    for name in names:
        rows.append(measure(MESH_DIR / name))
        print(rows[-1], flush=True)
    text = markdown(rows, (load0, os.getloadavg()[0]))
    (RESULTS_DIR / "default.md").write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
