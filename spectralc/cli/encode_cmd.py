"""``spectralc encode``: mesh file(s) to ``.spc`` container(s)."""

from __future__ import annotations

import dataclasses
import os
import time

import click

from .. import codec
from ..errors import ParameterError, SpectralcError
from ..metrics import surface_error
from . import common

HELP = f"""Compress triangle meshes (OBJ, PLY, OFF, STL) into .spc files.

\b
With no --step/--bits/--max-error/--target-*, the default is
--max-error {codec.DEFAULT_MAX_ERROR:g}: the smallest file whose measured surface RMS error is
at most {codec.DEFAULT_MAX_ERROR:g} of the bounding-box diagonal (below 2e-4), which on the
test meshes is smaller than Draco's default 11-bit file.

\b
Example:
  spectralc encode bunny.obj -o bunny.spc --metrics
  spectralc encode bunny.obj -o bunny.spc --keep 0.3 --bits 12
  cat m.ply | spectralc encode - --format ply -o - > m.spc
  spectralc encode a.obj b.ply -d out/ --jobs 2 # writes out/a.spc, out/b.spc
  spectralc encode bunny.obj -o bunny.spc --max-error 1e-3   # smallest file with RMS <= 1e-3
  spectralc encode bunny.obj -o bunny.spc --target-size 20000

Exit codes: 0 success, 1 some of several inputs failed, 2 usage or input error.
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
@click.option("-o", "--output", help="Output file (- for stdout); one input only.")
@click.option("-d", "--output-dir", type=click.Path(file_okay=False), help="Directory for outputs named INPUT.spc.")
@click.option("--keep", help="Coefficients kept per patch: a fraction in (0, 1] (1 or 'all' keeps everything) "
              "or a whole count above 1 [all; searched by --max-error/--target-*].")
@click.option("--bits", type=int, help="Quantization like an N-bit vertex grid over the longest bbox side.")
@click.option("--step", type=float, help="Quantization step relative to the bbox diagonal.")
@click.option("--patch-size", type=int, default=codec.DEFAULT_PATCH_SIZE, show_default=True,
              help="Target vertices per patch (bigger: smaller files, slower).")
@click.option("--laplacian", type=click.Choice(codec.LAPLACIANS), default="kirchhoff", show_default=True)
@click.option("--workers", type=int, default=None, help="Processes for the eigendecompositions [all CPUs].")
@click.option("--max-error", type=float, help="Rate control: smallest file whose surface error is at most this "
              "(fraction of the bbox diagonal).")
@click.option("--max-error-kind", type=click.Choice(codec.ERROR_KINDS), default="rms", show_default=True,
              help="Which error --max-error bounds.")
@click.option("--target-bpv", type=float, help="Rate control: least error in at most this many bits per vertex.")
@click.option("--target-size", type=int, help="Rate control: least error in at most this many bytes.")
@click.option("--preserve-order", is_flag=True, help="Decode with the input's vertex order (costs bits).")
@click.option("--jobs", "-j", type=int, default=1, show_default=True, help="Files encoded at once (several inputs).")
@click.option("--metrics", is_flag=True, help="Also measure the error against the input (surface distance).")
@common.format_option
@common.force_option
@common.json_option
@common.quiet_option
@click.option("-v", "--verbose", is_flag=True, help="Print the time spent in each stage.")
@common.guarded
def command(inputs, output, output_dir, keep, bits, step, patch_size, laplacian, workers, max_error,
            max_error_kind, target_bpv, target_size, preserve_order, jobs, metrics, input_format, force, as_json,
            quiet, verbose):
    if len(inputs) > 1 and output:
        raise ParameterError("several inputs need -d/--output-dir, not -o")
    if not output and not output_dir:
        raise ParameterError("name the output with -o FILE (or -d DIR)")
    if jobs < 1:
        raise ParameterError("--jobs must be at least 1")
    settings = codec.Settings(keep=_parse_keep(keep), step=step, bits=bits, max_error=max_error,
                              error_kind=max_error_kind, target_bpv=target_bpv, target_size=target_size,
                              patch_size=patch_size, laplacian=laplacian, workers=workers,
                              preserve_order=preserve_order)
    options = dict(settings=settings, workers=workers, metrics=metrics, input_format=input_format, force=force,
                   quiet=quiet, progress=not quiet and common.stderr_is_terminal())
    if output_dir:
        os.makedirs(output_dir, exist_ok=True)
    targets = [output or os.path.join(output_dir, _output_name(path)) for path in inputs]
    failures = 0
    for path, result in common.map_inputs(_encode_one, list(zip(inputs, targets)), options, jobs):
        if isinstance(result, SpectralcError):
            if len(inputs) == 1:
                raise SpectralcError(common.naming(path, result))
            failures += 1
            click.echo(f"spectralc: error: {common.naming(path, result)}", err=True)
            continue
        if as_json:
            common.emit_json(result)
        elif not quiet:
            click.echo(_report_line(result), err=True)
            if verbose:
                click.echo("  stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in result["stages"].items()), err=True)
    if failures:
        raise SystemExit(common.EXIT_SOME_FAILED)


def _encode_one(item, options):
    path, target = item
    common.check_writable(target, options["force"])
    # map_inputs gives each of several parallel files one eigensolver worker.
    settings = dataclasses.replace(options["settings"], workers=options["workers"])
    return encode_file(path, target, settings, options["metrics"], options["input_format"], options["force"],
                       options["quiet"], options["progress"])


def _output_name(path):
    base = "stdin" if path == "-" else os.path.splitext(os.path.basename(path))[0]
    return base + ".spc"


def encode_file(path, target, settings, metrics=False, input_format=None, force=False, quiet=False,
                progress=False):
    """Encode one file with :class:`codec.Settings`; return the report dict (also what ``--json`` prints)."""
    t0 = time.perf_counter()
    mesh = common.read_mesh(path, input_format)
    if not quiet:
        common.report_dropped(mesh, path)
    t_read = time.perf_counter() - t0
    n_patches = -(-len(mesh.vertices) // settings.patch_size)
    with common.progress_bar(progress, n_patches, f"{os.path.basename(path)}: eigenbases") as bar:
        status = (lambda text: bar.set_postfix_str(text)) if bar else None
        result = codec.encode(mesh.vertices, mesh.faces, settings, progress=bar, status=status)
    stages = {"read": t_read, **result.timings}
    common.write_atomic(target, result.blob, force=force)
    info = codec.describe(result.blob)
    report = {}
    if result.rate_control is not None:
        kind, bound = settings.rate
        rc = result.rate_control
        report["rate_control"] = {"target": kind, "bound": bound, "kind": settings.error_kind,
                                  "predicted": rc.predicted, "trials": rc.trials}
        report["error"] = {k: rc.error[k] for k in ("rms", "max", "mean")}
    report.update({
        "input": path, "output": target, "vertices": len(mesh.vertices), "faces": len(mesh.faces),
        "merged_vertices": mesh.merged, "dropped": mesh.dropped, "bytes": info["bytes"],
        "bpv": info["bpv"], "geometry_bpv": info["geometry_bpv"], "connectivity_bpv": info["connectivity_bpv"],
        "keep": result.keep, "step": result.step, "patch_size": settings.patch_size, "patches": info["n_patches"],
        "laplacian": settings.laplacian, "connectivity": info.get("connectivity"),
        "seconds": time.perf_counter() - t0, "stages": stages,
    })
    if metrics and "error" not in report:
        t = time.perf_counter()
        V, F = codec.decode(result.blob, workers=settings.workers)
        err = surface_error(result.vertices, result.faces, V, F)
        report["error"] = {k: err[k] for k in ("rms", "max", "mean")}
        stages["metrics"] = time.perf_counter() - t
    return report


def _connectivity_note(c):
    if not c or not c.get("fallback_components"):
        return ""
    return (f"; {c['fallback_components']} of {c['fallback_components'] + c['edgebreaker_components']} "
            "components in the simple fallback coding")


def _report_line(r):
    line = (f"{r['input']}: {r['vertices']} V {r['faces']} F -> {r['output']} {r['bytes']} bytes, "
            f"{r['bpv']:.2f} bpv (geometry {r['geometry_bpv']:.2f}, connectivity {r['connectivity_bpv']:.2f}"
            f"{_connectivity_note(r.get('connectivity'))}), {r['seconds']:.2f} s")
    if "error" in r:
        e = r["error"]
        line += f"; surface error rms {e['rms']:.3g} max {e['max']:.3g} (of bbox diagonal)"
    if "rate_control" in r:
        rc = r["rate_control"]
        line += (f"; rate control chose keep {r['keep']:g}, step {r['step']:.3g} after "
                 f"{len(rc['trials'])} measurement(s)")
    return line
