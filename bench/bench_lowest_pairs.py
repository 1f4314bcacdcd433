"""Decode time of low-rate files with and without their SOLV section (the kept pairs only, by MRRR).

For each mesh and step, one file is encoded; its twin without the ``SOLV``
section (a version-2 file, decoded by divide and conquer for every pair) is
made from the same sections. The two decode alternately in this process,
``--runs`` times each, so they share the machine's load; the table has the
medians, their ratio, the largest position difference between the two
decodes (relative to the bbox diagonal) and what the section costs in bytes.

Usage::

    python bench/bench_lowest_pairs.py --meshes horse stanford-bunny --steps 4e-3 1e-2 --runs 3
    python bench/bench_lowest_pairs.py --file big.spc --runs 1   # a file written before SOLV existed

With ``--file``, a version-2 file gets the section the encoder would add today
(``eigenbasis.solver_section`` of its kept counts) and both decode.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import spectralc
from spectralc import bitstream, connectivity, eigenbasis, transform

MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def twin_without_section(blob):
    """The same file without its SOLV section, or None when it has none."""
    _, sections, _ = bitstream.read_sections(blob)
    if eigenbasis.SOLVER_TAG not in sections:
        return None
    plain = {tag: payload for tag, payload in sections.items() if tag != eigenbasis.SOLVER_TAG}
    return bitstream.assemble(plain, version=2)


def twin_with_section(plain):
    """A section-less version-2 file with the SOLV section the encoder would write today (None: none)."""
    _, sections, _ = bitstream.read_sections(plain)
    params = bitstream.unpack_params(sections["PARM"])
    faces, n = connectivity.decode(sections["CONN"])
    members, _ = transform.patch_layout(faces, n, params.patch_size)
    sizes = np.array([len(m) for m in members], dtype=np.int64)
    counts = bitstream.unpack_keep(sections["KEEP"], sizes, params.keep)
    payload = eigenbasis.solver_section(params.laplacian, counts, sizes)
    if payload is None:
        return None
    return bitstream.assemble({**sections, eigenbasis.SOLVER_TAG: payload}, version=2)


def measure(name, step, runs, path=None):
    if path is None:
        mesh = spectralc.read(next(MESH_DIR.glob(name + ".*")))
        blob = spectralc.encode(mesh.vertices, mesh.faces, step=step)
        plain = twin_without_section(blob)
    else:
        plain = Path(path).read_bytes()
        blob = twin_with_section(plain)
        step = bitstream.unpack_params(bitstream.read_sections(plain)[1]["PARM"]).quantizer.step
        if blob is None:
            blob, plain = plain, None
    row = {"mesh": name, "step": step, "bytes": len(blob), "section": plain is not None}
    if plain is None:
        return row
    times = {"solv": [], "plain": []}
    for _ in range(runs):
        for key, data in (("solv", blob), ("plain", plain)):
            t = time.perf_counter()
            V = spectralc.decode(data)[0]
            times[key].append(time.perf_counter() - t)
            row[key + "_V"] = V
    diag = np.linalg.norm(np.ptp(row["plain_V"], axis=0))
    row.update({k + "_s": statistics.median(v) for k, v in times.items()},
               diff=float(np.abs(row.pop("solv_V") - row.pop("plain_V")).max() / diag),
               section_bytes=len(blob) - len(plain))
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="*", default=["horse", "stanford-bunny"])
    ap.add_argument("--steps", nargs="*", type=float, default=[4e-3, 1e-2])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--file", help="an existing version-2 .spc instead of --meshes/--steps")
    args = ap.parse_args()
    cases = [(Path(args.file).name, None)] if args.file else [(n, s) for n in args.meshes for s in args.steps]
    print(f"Command: `python bench/bench_lowest_pairs.py {' '.join(sys.argv[1:])}` (medians; load average "
          f"at the start {os.getloadavg()[0]:.1f})\n")
    print("| mesh | step | bytes | SOLV | decode s, with / without | ratio | max position difference | section bytes |")
    print("|---|---|---|---|---|---|---|---|")
    for name, step in cases:
        r = measure(name, step, args.runs, args.file)
        if not r["section"]:
            print(f"| {name} | {r['step']:.3g} | {r['bytes']} | no (too few low-rate patches) | – | – | – | – |",
                  flush=True)
            continue
        print(f"| {name} | {r['step']:.3g} | {r['bytes']} | yes | {r['solv_s']:.2f} / {r['plain_s']:.2f} "
              f"| {r['solv_s'] / r['plain_s']:.2f}× | {r['diff']:.1e} | {r['section_bytes']} |", flush=True)


if __name__ == "__main__":
    main()
