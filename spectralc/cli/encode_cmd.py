"""``spectralc encode``: mesh file(s) to ``.spc`` container(s)."""

from __future__ import annotations

import dataclasses
import os
import time

import click

from .. import attributes, codec, transform
from ..errors import ParameterError
from ..attribute_metrics import attribute_error
from ..metrics import surface_error
from . import batch, common, curve_cmds, schema

HELP = f"""Compress triangle meshes (OBJ, PLY, OFF, STL) into .spc files.

\b
With no --step/--bits/--max-error/--target-*, the default is
--max-error {codec.DEFAULT_MAX_ERROR:g}: the smallest file whose measured surface RMS error is
at most {codec.DEFAULT_MAX_ERROR:g} of the bounding-box diagonal, Draco's default fidelity
(smaller than Draco's default 11-bit file on most test meshes, not on CAD parts
such as fandisk). --max-error 1e-3 is the quick low-rate file.

\b
Example:
  spectralc encode bunny.obj --metrics       # writes bunny.spc next to bunny.obj
  spectralc encode bunny.obj -o bunny.spc --metrics
  spectralc encode bunny.obj -o bunny.spc --keep 0.3 --bits 12
  cat m.ply | spectralc encode - --format ply -o - > m.spc
  spectralc encode a.obj b.ply -d out/ --jobs 2 # writes out/a.spc, out/b.spc
  spectralc encode bunny.obj -o bunny.spc --max-error 1e-3   # smallest file with RMS <= 1e-3
  spectralc encode bunny.obj -o bunny.spc --target-size 20000

\b
Without -o or -d, each output goes next to its input (bunny.obj -> bunny.spc);
an existing file is kept unless --force. Many files in one run (-d DIR or
no -o) pay the start-up once: that is the way to encode a whole folder.

\b
What decoding gives back: the input's triangles, each with its orientation,
but in the connectivity coder's traversal order, and a triangle may start
at another of its corners. The vertices come in the coder's order too,
unless --preserve-order keeps the input's vertex order (the vertex array
after merging vertices that share a position), for 4-13 bits per vertex.

Exit codes: 0 success, 1 some of several inputs failed, 2 usage or input
error, 3 internal error (a bug).
"""


def _parse_keep(text):
    """``--keep`` as a number for :class:`codec.Settings` ("all" is 1, everything)."""
    if text is None:
        return None
    if text.strip().lower() == "all":
        return 1.0
    try:
        return float(text)
    except ValueError:
        raise ParameterError(f"--keep must be a fraction in (0, 1], a count or 'all', got {text!r}") from None


@click.command("encode", help=HELP)
@click.argument("inputs", nargs=-1, required=True)
@click.option("-o", "--output", help="Output file (- for stdout); one input only [INPUT.spc next to the input].")
@click.option("-d", "--output-dir", type=click.Path(file_okay=False), help="Directory for outputs named INPUT.spc.")
@click.option("--keep", help="Coefficients kept per patch: a fraction in (0, 1] (1 or 'all' keeps everything) "
              "or a whole count above 1 [all; searched by --max-error/--target-*].")
@click.option("--bits", type=int, help="Quantization like an N-bit vertex grid over the longest bbox side.")
@click.option("--step", type=float, help="Quantization step relative to the bbox diagonal.")
@click.option("--speed", type=click.Choice(list(codec.SPEED_PATCH_SIZES)), default="default", show_default=True,
              help="Speed/size preset: fast (patches of 300), default (600), small (1000); see bench/RESULTS.md.")
@click.option("--patch-size", type=int, help="Target vertices per patch, 2 to 20000, overriding --speed "
              "(bigger: smaller files, slower; dense eigenproblems cost the cube of it).")
@click.option("--laplacian", type=click.Choice(codec.LAPLACIANS), default="kirchhoff", show_default=True)
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Processes for the eigendecompositions [all CPUs; this process alone for meshes of at most "
                   f"{transform.IN_PROCESS_VERTICES} vertices].")
@click.option("--max-error", type=float, help="Rate control: smallest file whose surface error is at most this "
              "(fraction of the bbox diagonal).")
@click.option("--max-error-kind", type=click.Choice(codec.ERROR_KINDS), default="rms", show_default=True,
              help="Which error --max-error bounds: surface RMS, surface max (hausdorff), or the RMS "
              "per-vertex displacement (vertex: vertices stay put, no detail layer).")
@click.option("--target-bpv", type=float, help="Rate control: least error in at most this many bits per vertex.")
@click.option("--target-size", type=int, help="Rate control: least error in at most this many bytes.")
@click.option("--preserve-order", is_flag=True, help="Keep the input's vertex order (4-13 bpv more); see below for "
              "the triangles.")
@click.option("--progressive/--no-progressive", default=True, show_default=True,
              help="Band-ordered layout (format version 4): every prefix of the file decodes "
                   "(decode --partial); --no-progressive writes version 1.")
@click.option("--mode", "mode", type=click.Choice(codec.MODES), default="auto", show_default=True,
              help="Geometry coder: auto keeps the smaller of spectral and predictive (parallelograms on a "
                   "grid) under --max-error; predictive also takes --step/--bits as its grid.")
@click.option("--uv-error", type=float, default=codec.DEFAULT_UV_ERROR, show_default=True,
              help="Texture coordinates: every decoded UV within this fraction of the UV range of the input's.")
@click.option("--normals", "normals_mode", type=click.Choice(codec.NORMALS_MODES), default="recompute",
              show_default=True, help="Input normals: recomputed from the decoded geometry (nothing stored), or "
              "kept (coded within --normal-error).")
@click.option("--normal-error", type=float, default=codec.DEFAULT_NORMAL_ERROR, show_default=True,
              help="Angle bound of kept normals, in degrees.")
@click.option("--color-error", type=float, default=codec.DEFAULT_COLOR_ERROR, show_default="1/255",
              help="Per-vertex colours: RMS error of the decoded colours at most this fraction of the colour range.")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True,
              help="Files encoded at once (several inputs).")
@curve_cmds.open_option
@click.option("--metrics", is_flag=True, help="Also measure the error against the input (surface distance).")
@click.option("--keep-unreferenced", is_flag=True, help="Keep vertices that no face uses (dropped by default), coded as a point cloud and left out of the bpv.")
@common.format_option
@common.scheduler_option
@common.force_option
@common.json_option
@common.quiet_option
@common.verbose_option
@common.guarded
def command(inputs, output, output_dir, keep, bits, step, speed, patch_size, laplacian, workers, max_error,
            max_error_kind, target_bpv, target_size, preserve_order, progressive, mode, uv_error, normals_mode,
            normal_error, color_error, jobs, open_curve, metrics,
            keep_unreferenced, scheduler, input_format, force, as_json, quiet, verbose):
    if as_json and output == "-":
        raise ParameterError("--json and -o - would both write to stdout; write the .spc to a file")
    targets = batch.output_paths(inputs, output, output_dir, ".spc")
    settings = codec.Settings(keep=_parse_keep(keep), step=step, bits=bits, max_error=max_error,
                              error_kind=max_error_kind, target_bpv=target_bpv, target_size=target_size,
                              speed=speed, patch_size=patch_size, laplacian=laplacian, workers=workers,
                              preserve_order=preserve_order, progressive=progressive, mode=mode, uv_error=uv_error,
                              normals=normals_mode, normal_error=normal_error, color_error=color_error)
    options = dict(settings=settings, workers=workers, metrics=metrics, input_format=input_format, force=force,
                   quiet=quiet, progress=not quiet and common.stderr_is_terminal(), open_curve=open_curve,
                   keep_unreferenced=keep_unreferenced)
    batch.prepare_output_dir(output_dir)
    batch.run("encode", _encode_one, list(zip(inputs, targets)), options, jobs, as_json,
              report=lambda r: None if quiet else _report(r, verbose), quiet=quiet, scheduler=scheduler)


def _report(r, verbose):
    click.echo(_report_line(r), err=True)
    if verbose:
        click.echo("  stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in r["stages"].items()), err=True)


def _encode_one(item, options):
    path, target = item
    common.check_writable(target, options["force"])
    # batch.map_inputs gives each of several parallel files one eigensolver worker.
    settings = dataclasses.replace(options["settings"], workers=options["workers"])
    if curve_cmds.is_curve_input(path):
        return curve_cmds.encode_file(path, target, settings, options["open_curve"], options["metrics"],
                                      options["force"])
    return encode_file(path, target, settings, options["metrics"], options["input_format"], options["force"],
                       options["quiet"], options["progress"], options["keep_unreferenced"])


def encode_file(path, target, settings, metrics=False, input_format=None, force=False, quiet=False,
                progress=False, keep_unreferenced=False):
    """Encode one file with :class:`codec.Settings`; return the report dict (also what ``--json`` prints)."""
    t0 = time.perf_counter()
    mesh = common.read_mesh(path, input_format, keep_unreferenced=keep_unreferenced)
    dropped = attributes.dropped(mesh, settings)
    if not quiet:
        common.report_dropped(mesh, path, dropped)
    t_read = time.perf_counter() - t0
    with common.progress_bar(progress, f"{os.path.basename(path)}: eigenbases") as bar:
        status = (lambda text: bar.set_postfix_str(text)) if bar else None
        with transform.one_blas_thread():  # the decoder limits itself; see transform.with_one_blas_thread
            result = attributes.encode_mesh(mesh, settings, progress=bar, status=status)
    if not quiet:
        for line in result.notes:
            common.note(f"{path}: {line}")
    stages = {"read": t_read, **result.timings}
    common.write_atomic(target, result.blob, force=force)
    info = codec.describe(result.blob)
    report = {"error": None, "rate_control": None}
    if result.rate_control is not None:
        kind, bound = settings.rate
        rc = result.rate_control
        report["rate_control"] = {"target": kind, "bound": bound, "kind": settings.error_kind,
                                  "predicted": rc.predicted, "trials": rc.trials}
        report["error"] = schema.surface_error(rc.error)
    report.update({
        "input": path, "output": target, "vertices": len(mesh.vertices), "faces": len(mesh.faces),
        "merged_vertices": mesh.merged, "unreferenced_vertices": mesh.unreferenced, "dropped": dropped, "bytes": info["bytes"],
        "bpv": info["bpv"], "geometry_bpv": info["geometry_bpv"], "connectivity_bpv": info["connectivity_bpv"],
        "attribute_bpv": info["attribute_bpv"], "attribute_error": None,
        "geometry_mode": result.mode, "unreferenced_bytes": info["unreferenced_bytes"], "keep": result.keep, "step": result.step, "patch_size": settings.patch_size, "patches": info["n_patches"],
        "laplacian": settings.laplacian, "preserve_order": settings.preserve_order,
        "connectivity": info.get("connectivity"),
        "seconds": time.perf_counter() - t0, "stages": stages,
    })
    carried = info["attribute_bytes"]
    if metrics and (report["error"] is None or carried):
        t = time.perf_counter()
        decoded = attributes.decode_mesh(result.blob, workers=settings.workers)
        if report["error"] is None:
            err = surface_error(result.vertices, result.faces, decoded.vertices, decoded.faces)
            report["error"] = schema.surface_error(err)
        if carried:
            report["attribute_error"] = attribute_error(mesh, decoded)
        stages["metrics"] = time.perf_counter() - t
    report["stages"] = schema.stages(stages)
    return schema.record("encode", report)


def _connectivity_note(c):
    if not c or not c.get("fallback_components"):
        return ""
    return (f"; {c['fallback_components']} of {c['fallback_components'] + c['edgebreaker_components']} "
            "components in the simple fallback coding")


def _report_line(r):
    if "curves" in r:
        return curve_cmds.report_line(r)
    line = (f"{r['input']}: {r['vertices']} V {r['faces']} F -> {r['output']} {r['bytes']} bytes, "
            f"{r['bpv']:.2f} bpv (geometry {r['geometry_bpv']:.2f}, connectivity {r['connectivity_bpv']:.2f}"
            f"{_connectivity_note(r.get('connectivity'))}"
            + "".join(f", {k} {v:.2f}" for k, v in (r.get("attribute_bpv") or {}).items())
            + f"), {r['seconds']:.2f} s")
    if r["error"]:
        e = r["error"]
        line += f"; surface error rms {e['rms_rel']:.3g} max {e['max_rel']:.3g} (of bbox diagonal)"
    a = r.get("attribute_error") or {}
    if a.get("uv"):
        line += f"; uv error rms {a['uv']['rms_rel']:.3g} max {a['uv']['max_rel']:.3g} (of the UV range)"
    if a.get("normals"):
        line += f"; normal error rms {a['normals']['rms_deg']:.3g} max {a['normals']['max_deg']:.3g} degrees"
    if r["rate_control"]:
        rc = r["rate_control"]
        chose = (f"keep {r['keep']:g}, step" if r["geometry_mode"] == "spectral"
                 else "the predictive mode, grid step")
        line += f"; rate control chose {chose} {r['step']:.3g} after {len(rc['trials'])} measurement(s)"
    return line
