"""UVs with seams (issue 11): spectralc's default file with its UVs against Draco's, and the UV coders.

For each textured mesh:

* spectralc's default file (``attributes.encode_mesh`` with ``codec.Settings()``:
  rate control at the default surface RMS, no detail layer with UVs, the UV
  predictor the encoder keeps at the default ``--uv-error`` 1/4096), its
  size split into geometry, connectivity, UV seams (``UVSM``) and values
  (``UVCO``); the seams as the walk symbols of before (the layout without
  flags bit 1, what the normals still use) next to the edge bits written now;
  ``UVCO`` with each predictor of :data:`spectralc.attributes.uv.PREDICTORS`
  on the same geometry; the largest UV error per corner (exact
  correspondence: a ``preserve_order`` encode with the same step and kept
  fraction, for the measurement only) and at matched surface samples
  (:mod:`spectralc.attribute_metrics`);
* Draco (DracoPy, ``compression_level`` 7 and 10) on the same mesh split at
  its seams (one point per distinct position/UV pair, as glTF stores it), at
  the smallest position bits whose surface RMS is no more than spectralc's
  (and, since one bit halves the RMS, its bytes interpolated log-log at
  spectralc's RMS between those bits and one fewer: the equal-RMS figure),
  and texture-coordinate bits 11 (max UV error 1/4094 of the range, 1.0005x
  spectralc's bound) and 12 (1/8190).

Meshes: ``spot.obj`` (its own UV atlas with seams), xatlas atlases
(``pip install xatlas``, default options: many charts) of ``cow.obj``,
``fandisk.obj``, ``cheburashka.obj``, ``suzanne.obj`` and ``stanford-bunny.obj`` from
``../shared/meshes`` (none has UVs of its own), and a synthetic torus with
its (angle, angle) chart.

Usage::

    python bench/bench_uv.py                  # prints the markdown table of bench/RESULTS.md
    python bench/bench_uv.py spot cow         # only the meshes whose names start so
    python bench/bench_uv.py --times spot cow # the attribute stage's encode and decode times, and Draco's

With ``--times`` the spectralc that ``PYTHONPATH`` names is timed (this
tree's when it names none), so that two trees can be timed in one session:
medians of :data:`TIME_RUNS` runs, wall and CPU seconds, of the attribute
stage of the encode (``attributes.attach`` on the file's geometry, which
decodes that geometry once for the decoded positions) and of
``decode_mesh`` minus ``codec.decode`` of the same file, next to DracoPy's
encode and decode of the split mesh (12 position and 11 UV bits, level 10).
"""

from __future__ import annotations

import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(ROOT))  # after PYTHONPATH: --times may time another tree
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

import DracoPy  # noqa: E402
from draco_baseline import interpolate_loglog  # noqa: E402

from spectralc import attributes, bitstream, codec, container, mesh_io, varint  # noqa: E402
from spectralc.attribute_metrics import uv_error  # noqa: E402
from spectralc.attributes import seams, uv as uv_coder  # noqa: E402
from spectralc.formats.base import Mesh  # noqa: E402
from spectralc.metrics import surface_error  # noqa: E402

MESH_DIR = ROOT.parent / "shared" / "meshes"
UV_ERROR = codec.Settings().uv_error
TIME_RUNS = 3
#: Shared meshes given an xatlas atlas.
XATLAS = ("cow.obj", "fandisk.obj", "cheburashka.obj", "suzanne.obj", "stanford-bunny.obj")


def textured_meshes():
    yield "spot", mesh_io.read(MESH_DIR / "spot.obj")
    try:
        import xatlas
    except ImportError:
        print("xatlas is not installed: its atlases are skipped", file=sys.stderr)
        xatlas = None
    for name in XATLAS if xatlas else ():
        mesh = mesh_io.read(MESH_DIR / name)
        vmapping, indices, uvs = xatlas.parametrize(mesh.vertices, mesh.faces)
        # xatlas keeps each triangle, renumbered: its corners are vmapping[indices].
        assert np.array_equal(vmapping[indices], mesh.faces)
        yield f"{Path(name).stem} (xatlas)", Mesh(mesh.vertices, mesh.faces, uv=np.asarray(uvs, np.float64),
                                                 uv_indices=np.asarray(indices, np.int64))
    from test_attributes import textured_torus

    torus = textured_torus(64, 24)
    yield "torus 64x24", Mesh(torus.vertices, torus.faces, uv=torus.uv, uv_indices=torus.uv_indices)


def per_corner_uv_error(mesh, blob):
    """Largest per-corner UV error over the UV range (the blob must preserve the vertex order)."""
    decoded = attributes.decode_mesh(blob)
    cm = attributes.corner_map(mesh.faces, decoded.faces)
    a = mesh.uv[mesh.uv_indices.ravel()[cm]]
    b = decoded.uv[decoded.uv_indices]
    extent = np.ptp(mesh.uv[np.unique(mesh.uv_indices)], axis=0).max()
    return float(np.abs(a - b).max() / extent)


def framed(payload):
    """Bytes of a section in the default container (version 4): its code byte, varint length and payload."""
    return 1 + len(varint.pack([len(payload)])) + len(payload)


def uv_variants(mesh, result, settings):
    """``UVCO`` bytes per predictor and ``UVSM`` bytes per seam layout, on the file's own geometry."""
    sections = bitstream.read_sections(result.blob)[1]
    geometry = bitstream.assemble({t: p for t, p in sections.items() if attributes.section_owner(t) is None})
    context = attributes.encoder_context(geometry, result.ordered, settings, lambda: codec.decode(geometry)[0])
    values = {}
    for name in uv_coder.PREDICTORS:
        context.settings = replace(settings, uv_predictor=name)
        values[name] = framed(uv_coder.encode(mesh, context)["UVCO"])
    ids = np.asarray(mesh.uv_indices, dtype=np.int64).ravel()[context.corners]
    has = np.all(ids >= 0, axis=1)
    walk = framed(seams.pack(context.faces, ids, has)[0])
    edges = framed(seams.pack(context.faces, ids, has, positions=context.positions)[0])
    return values, {"walk symbols": walk, "edge bits": edges}


def split_at_seams(mesh):
    """One point per distinct (vertex, UV) pair, as Draco and glTF take per-vertex UVs."""
    pairs = np.stack([mesh.faces.ravel(), mesh.uv_indices.ravel()], 1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    return mesh.vertices[unique[:, 0]], mesh.uv[unique[:, 1]], inverse.reshape(-1, 3)


def draco(mesh, target_rms, uv_bits, level):
    """Draco at the smallest position bits whose surface RMS is at most ``target_rms``.

    Returns ``(bytes, bits, rms, uv error, bytes interpolated log-log at target_rms)``: the
    interpolation is between those bits and one fewer (whose RMS is above the target).
    """
    V, T, F = split_at_seams(mesh)
    previous = None
    for bits in range(8, 20):
        blob = DracoPy.encode(V.astype(np.float32), F.astype(np.uint32), quantization_bits=bits,
                              compression_level=level, tex_coord=T.astype(np.float64),
                              tex_coord_quantization_bits=uv_bits)
        d = DracoPy.decode(blob)
        DV, DF = np.asarray(d.points, np.float64), np.asarray(d.faces, np.int64)
        rms = surface_error(mesh.vertices, mesh.faces, DV, DF)["rms"]
        if rms <= target_rms:
            DT = np.asarray(d.tex_coord, np.float64)
            uv = uv_error(mesh, Mesh(DV, DF, uv=DT, uv_indices=DF))
            at = len(blob) if previous is None else interpolate_loglog(target_rms, [previous[1], rms],
                                                                       [previous[0], len(blob)])
            return len(blob), bits, rms, uv, at
        previous = (len(blob), rms)
    raise RuntimeError("Draco did not reach the RMS")


def measure(name, mesh):
    settings = codec.Settings()
    result = attributes.encode_mesh(mesh, settings)
    info = codec.describe(result.blob)
    values, seam_layouts = uv_variants(mesh, result, replace(settings, detail_layers=False))
    ordered = attributes.encode_mesh(mesh, replace(settings, step=result.step, keep=result.keep,
                                                   preserve_order=True)).blob
    corner_err = per_corner_uv_error(mesh, ordered)
    decoded = attributes.decode_mesh(result.blob)
    rms = surface_error(mesh.vertices, mesh.faces, decoded.vertices, decoded.faces)["rms"]
    sampled = uv_error(mesh, decoded)
    draco_rows = {(level, bits): draco(mesh, rms, bits, level) for level in (7, 10) for bits in (11, 12)}
    kept = {code: n for n, code in uv_coder.PREDICTORS.items()}[container.unpack(result.blob)["UVCO"][4]]
    return dict(name=name, mesh=mesh, info=info, values=values, seams=seam_layouts, kept=kept,
                corner_err=corner_err, rms=rms, sampled=sampled, draco=draco_rows)


def _clock(call):
    wall, cpu = time.perf_counter(), time.process_time()
    out = call()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def times(name, mesh):
    """Medians of the attribute stage's encode and decode (wall, CPU) and DracoPy's, in one run."""
    import spectralc

    rows = {"encode": [], "decode": [], "draco encode": [], "draco decode": []}
    V, T, F = split_at_seams(mesh)
    for _ in range(TIME_RUNS):
        result = attributes.encode_mesh(mesh, codec.Settings())
        sections = bitstream.read_sections(result.blob)[1]
        geometry = bitstream.assemble({t: p for t, p in sections.items() if attributes.section_owner(t) is None})
        settings = replace(codec.Settings(), detail_layers=False)
        (blob, _), w, c = _clock(lambda: attributes.attach(geometry, result.ordered, mesh, settings,
                                                           lambda: codec.decode(geometry)[0]))
        assert blob == result.blob
        rows["encode"].append((w, c))
        _, w_all, c_all = _clock(lambda: attributes.decode_mesh(result.blob))
        _, w_geo, c_geo = _clock(lambda: codec.decode(result.blob))
        rows["decode"].append((w_all - w_geo, c_all - c_geo))
        blob, w, c = _clock(lambda: DracoPy.encode(V.astype(np.float32), F.astype(np.uint32), quantization_bits=12,
                                                   compression_level=10, tex_coord=T, tex_coord_quantization_bits=11))
        rows["draco encode"].append((w, c))
        _, w, c = _clock(lambda: DracoPy.decode(blob))
        rows["draco decode"].append((w, c))
    medians = {k: np.median(np.array(v), axis=0) for k, v in rows.items()}
    print(f"| {name} | {Path(spectralc.__file__).parents[1]} | " + " | ".join(
        f"{medians[k][0]:.3f} / {medians[k][1]:.3f}" for k in rows) + " |", flush=True)


def main(prefixes):
    if prefixes[:1] == ["--times"]:
        print("| mesh | tree | UV stage encode, wall / CPU s | UV stage decode | DracoPy encode (whole file) | "
              "DracoPy decode |\n|---|---|---|---|---|---|")
        for name, mesh in textured_meshes():
            if len(prefixes) == 1 or any(name.startswith(p) for p in prefixes[1:]):
                times(name, mesh)
        return
    print(f"machine: {platform.machine()}, {platform.python_version()}, DracoPy {getattr(DracoPy, '__version__', '?')}")
    rows = []
    for name, mesh in textured_meshes():
        if prefixes and not any(name.startswith(p) for p in prefixes):
            continue
        t = time.perf_counter()
        rows.append(measure(name, mesh))
        print(f"{name}: {time.perf_counter() - t:.1f} s", file=sys.stderr, flush=True)

    names = list(uv_coder.PREDICTORS)
    print("\n| mesh | V / UVs | spectralc bytes, default (geometry + connectivity + UVSM + UVCO) | UVSM: walk symbols "
          f"/ edge bits | UVCO: {' / '.join(names)} (kept) | surface RMS | UV error per corner / sampled RMS / "
          "sampled max | Draco -cl 7, 11 / 12 UV bits | Draco -cl 10, 11 / 12 | Draco interpolated at spectralc's "
          "RMS, smaller level, 11 / 12 | ratio to Draco -cl 10, 11 / 12 | ratio to Draco interpolated, 11 / 12 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        info, s, mesh, d = row["info"], row["info"]["sections"], row["mesh"], row["draco"]
        n_uv = len(np.unique(mesh.uv_indices))
        d7 = " / ".join(f"{d[(7, b)][0]}" for b in (11, 12))
        d10 = " / ".join(f"{d[(10, b)][0]}" for b in (11, 12))
        at = {b: min(d[(7, b)][4], d[(10, b)][4]) for b in (11, 12)}
        dq, sampled = d[(10, 11)], row["sampled"]
        print(f"| {row['name']} | {len(mesh.vertices)} / {n_uv} | {info['bytes']} ({info['geometry_bytes']} + "
              f"{info['connectivity_bytes']} + {s['UVSM']} + {s['UVCO']}) | {row['seams']['walk symbols']} / "
              f"{row['seams']['edge bits']} | {' / '.join(str(row['values'][n]) for n in names)} ({row['kept']}) | "
              f"{row['rms']:.3g} (Draco {dq[2]:.3g} at {dq[1]} bits) | {row['corner_err']:.4g} / "
              f"{sampled['rms_rel']:.3g} / {sampled['max_rel']:.3g} (Draco 11 bits: {dq[3]['rms_rel']:.3g} / "
              f"{dq[3]['max_rel']:.3g}) | {d7} | {d10} | {at[11]:.0f} / {at[12]:.0f} | "
              f"{info['bytes'] / dq[0]:.2f} / {info['bytes'] / d[(10, 12)][0]:.2f} | "
              f"{info['bytes'] / at[11]:.2f} / {info['bytes'] / at[12]:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
