"""``spectralc decode``: ``.spc`` container(s) to mesh file(s)."""

from __future__ import annotations

import os
import time

import click

from ..errors import ParameterError
from . import batch, common, curve_cmds, schema

#: Output format of a derived name when no --output-format is given (``bunny.spc`` -> ``bunny.ply``).
DEFAULT_OUTPUT_FORMAT = "ply"

HELP = f"""Decompress .spc files into meshes (OBJ, PLY, OFF or STL, from the extension).

\b
Without -o or -d, each output goes next to its input: bunny.spc -> bunny.{DEFAULT_OUTPUT_FORMAT}
(--output-format obj: bunny.obj). An existing file is kept unless --force.

\b
Example:
  spectralc decode bunny.spc                      # writes bunny.{DEFAULT_OUTPUT_FORMAT}
  spectralc decode bunny.spc -o bunny.obj
  spectralc decode a.spc b.spc -d out/ --jobs 2   # writes out/a.{DEFAULT_OUTPUT_FORMAT}, out/b.{DEFAULT_OUTPUT_FORMAT}
  spectralc decode - -o - --output-format obj < bunny.spc > bunny.obj

The decoded triangles are the input's, each with its orientation, in the
connectivity coder's order; the vertices are in that order too unless the
file was encoded with --preserve-order (see encode --help).
Corrupted, truncated or foreign files exit with code 2 (1 if other inputs
of the same run succeeded).

\b
Progressive decoding (files of format version 2 or later, the default):
  spectralc decode cut.spc -o cut.ply --partial             # a truncated file: the geometry that arrived
  spectralc decode bunny.spc -o lod.ply --max-bytes 20000   # only the file's first 20000 bytes
  spectralc decode bunny.spc -o lod.ply --bands 8           # only the 8 lowest frequency bands
Each says how much of the geometry it used and the RMS error Parseval
predicts (per vertex, relative to the bbox diagonal).
"""


@click.command("decode", help=HELP, short_help="Decompress .spc files into meshes.")
@click.argument("inputs", nargs=-1, required=True, metavar="INPUT...")
@click.option("-o", "--output", help="Output mesh (- for stdout); one input only.")
@click.option("-d", "--output-dir", type=click.Path(file_okay=False),
              help=f"Directory for outputs named INPUT.{DEFAULT_OUTPUT_FORMAT} (or the --output-format).")
@common.output_format_option
@click.option("--precision", default="auto", show_default=True,
              help="Output coordinates: auto (rounding adds under 1% of the file's quantization step), "
              "a number of significant digits (OBJ/OFF), float32 or float64.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Processes for the eigendecompositions [all CPUs; this process alone for a small mesh].")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True,
              help="Files decoded at once (several inputs).")
@common.scheduler_option
@click.option("--partial", is_flag=True, help="Decode a truncated file from the geometry that arrived.")
@click.option("--max-bytes", type=click.IntRange(min=0), default=None,
              help="Decode only the first N bytes of each file (implies --partial).")
@click.option("--bands", type=click.IntRange(min=1), default=None,
              help="Decode only the K lowest frequency bands (level of detail).")
@common.force_option
@common.json_option
@common.quiet_option
@common.verbose_option
@common.guarded
def command(inputs, output, output_dir, output_format, precision, workers, jobs, scheduler, partial, max_bytes, bands,
            force, as_json, quiet, verbose):
    if as_json and output == "-":
        raise ParameterError("--json and -o - would both write to stdout; write the mesh to a file")
    extension = "." + (output_format or DEFAULT_OUTPUT_FORMAT)
    targets = batch.output_paths(inputs, output, output_dir, extension)
    formats = [curve_cmds.output_format_of(t, output_format) for t in targets]
    batch.prepare_output_dir(output_dir)
    from .. import mesh_io

    settings = dict(workers=workers, force=force, progress=not quiet and common.stderr_is_terminal(),
                    precision=mesh_io.parse_precision(precision),
                    prefix=dict(partial=partial or max_bytes is not None, max_bytes=max_bytes, bands=bands))
    items = [(path, (target, fmt)) for path, target, fmt in zip(inputs, targets, formats)]
    batch.run("decode", _decode_one, items, settings, jobs, as_json,
              report=lambda r: None if quiet else _report(r, verbose), quiet=quiet, scheduler=scheduler)


def _decode_one(item, settings):
    path, (target, fmt) = item
    common.check_writable(target, settings["force"])
    return decode_file(path, target, fmt, settings["workers"], settings["force"], settings["progress"],
                       settings["precision"], **settings["prefix"])


def decode_file(path, target, fmt, workers=None, force=False, progress=False, precision="auto", partial=False,
                max_bytes=None, bands=None):
    """Decode one container file (or its first ``max_bytes``) to ``target``; return its JSON record (:mod:`.schema`)."""
    from .. import attributes as attribute_stage
    from .. import codec, mesh_io
    from ..errors import ContainerError

    t0 = time.perf_counter()
    data = common.read_bytes(path)
    if max_bytes is not None:
        data = data[:max_bytes]
    if curve_cmds.is_curve_blob(data):
        return curve_cmds.decode_file(path, target, fmt, data, force)
    stages, prefix = {}, {}
    name = "stdin" if path == "-" else os.path.basename(path)
    try:
        collector = attribute_stage.Decoding()
        with common.progress_bar(progress, f"{name}: eigenbases") as bar:
            V, F = codec.decode(data, workers=workers, timings=stages, progress=bar, partial=partial, bands=bands,
                                report=prefix, attributes=collector)
        attributes = collector.fields
        params = codec.read_params(data, partial=partial)
        patches = params["n_patches"]
    except ContainerError as exc:
        raise ContainerError(common.naming(path, exc)) from exc
    lost = unwritten_attributes(attributes, fmt)
    if lost:
        common.warn(f"{target}: {fmt.upper()} cannot hold the file's {', '.join(lost)}; "
                    "not written (decode to .obj to keep them)")
    mesh_bytes = mesh_io.to_bytes(V, F, fmt, precision=precision, step=params["step"] * params["diagonal"],
                                  attributes=attributes)
    common.write_atomic(target, mesh_bytes, force=force)
    return schema.record("decode", {
        "input": path, "output": target, "vertices": len(V), "faces": len(F), "patches": patches,
        "bytes": len(data), "seconds": time.perf_counter() - t0, "stages": schema.stages(stages),
        "progressive": prefix if partial or bands is not None else None})


def unwritten_attributes(attributes, fmt):
    """Names of the decoded attributes (``uv``, ``normals``, ``materials``...) that format ``fmt`` cannot write."""
    from .. import mesh_io

    writable = mesh_io.writable_attributes(fmt)
    names = {"uv": "uv", "normals": "normals", "colors": "colors", "face_materials": "materials", "mtllib": "materials"}
    return sorted({names.get(k, k) for k, v in attributes.items()
                   if v is not None and (not hasattr(v, "__len__") or len(v)) and k in names and k not in writable})


def _report(r, verbose):
    click.echo(f"{r['input']}: {r['bytes']} bytes -> {r['output']} {r['vertices']} V {r['faces']} F, "
               f"{r['seconds']:.2f} s", err=True)
    if r.get("progressive"):  # curve records have no such key
        click.echo(progressive_line(r["progressive"]), err=True)
    if verbose:
        click.echo("  stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in r["stages"].items()), err=True)


def progressive_line(report):
    """One line on what a partial or band-limited decode used (``report`` of :func:`codec.decode`)."""
    if "chunks" not in report:
        return "  complete: a version-1 file decodes whole"
    used = "all" if report["complete"] else f"{report['chunks']} of {report['chunks_in_file']}"
    return (f"  geometry: {used} chunks, {report['geometry_bytes']} of {report['geometry_bytes_in_file']} bytes, "
            f"{report['bands']} of {report['bands_in_file']} bands, {report['coefficients']} of "
            f"{report['coefficients_in_file']} coefficients; predicted RMS error {report['predicted_rms']:.2e} "
            "of the bbox diagonal")
