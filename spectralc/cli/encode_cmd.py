"""``spectralc encode``: mesh file(s) to ``.spc`` container(s)."""

from __future__ import annotations

import os
import time

import click

from .. import codec, quantization
from ..errors import ParameterError, SpectralcError
from . import common

HELP = f"""Compress triangle meshes (OBJ, PLY, OFF, STL) into .spc files.

\b
Defaults (--keep {codec.DEFAULT_KEEP} --step {codec.DEFAULT_STEP:g} --patch-size {codec.DEFAULT_PATCH_SIZE}) aim
for a relative surface RMS error below 2e-4 of the bounding-box diagonal
in a file smaller than Draco's default (11-bit) one.

\b
Example:
  spectralc encode bunny.obj -o bunny.spc --metrics
  spectralc encode bunny.obj -o bunny.spc --keep 0.3 --bits 12
  cat m.ply | spectralc encode - --format ply -o - > m.spc
  spectralc encode a.obj b.ply -d out/          # writes out/a.spc, out/b.spc

Exit codes: 0 success, 1 some of several inputs failed, 2 usage or input error.
"""


def _parse_keep(value):
    if value is None:
        return codec.DEFAULT_KEEP
    if value.lower() == "all":
        return 1.0
    return codec._parse_keep(value)


@click.command("encode", help=HELP)
@click.argument("inputs", nargs=-1, required=True)
@click.option("-o", "--output", help="Output file (- for stdout); one input only.")
@click.option("-d", "--output-dir", type=click.Path(file_okay=False), help="Directory for outputs named INPUT.spc.")
@click.option("--keep", help="Coefficients kept per patch: a fraction in (0, 1], a count, or 'all'.")
@click.option("--bits", type=int, help="Quantization like an N-bit vertex grid over the longest bbox side.")
@click.option("--step", type=float, help="Quantization step relative to the bbox diagonal.")
@click.option("--patch-size", type=int, default=codec.DEFAULT_PATCH_SIZE, show_default=True,
              help="Target vertices per patch (bigger: smaller files, slower).")
@click.option("--laplacian", type=click.Choice(["kirchhoff", "tutte"]), default="kirchhoff", show_default=True)
@click.option("--workers", type=int, default=None, help="Processes for the eigendecompositions [all CPUs].")
@click.option("--metrics", is_flag=True, help="Also measure the error against the input (surface distance).")
@common.format_option
@common.force_option
@common.json_option
@common.quiet_option
@click.option("-v", "--verbose", is_flag=True, help="Print the time spent in each stage.")
@common.guarded
def command(inputs, output, output_dir, keep, bits, step, patch_size, laplacian, workers, metrics,
            input_format, force, as_json, quiet, verbose):
    if bits is not None and step is not None:
        raise ParameterError("give --bits or --step, not both")
    if len(inputs) > 1 and output:
        raise ParameterError("several inputs need -d/--output-dir, not -o")
    if not output and not output_dir:
        raise ParameterError("name the output with -o FILE (or -d DIR)")
    keep = _parse_keep(keep)
    settings = dict(keep=keep, bits=bits, step=step, patch_size=patch_size, laplacian=laplacian,
                    workers=workers, metrics=metrics, input_format=input_format)
    failures = 0
    for path in inputs:
        target = output or os.path.join(output_dir, _output_name(path))
        try:
            common.check_writable(target, force)
            report = encode_file(path, target, force=force, quiet=quiet, **settings)
        except SpectralcError as exc:
            if len(inputs) == 1:
                raise
            failures += 1
            click.echo(f"spectralc: error: {path}: {common.one_line(exc)}", err=True)
            continue
        if as_json:
            common.emit_json(report)
        elif not quiet:
            click.echo(_report_line(report), err=True)
            if verbose:
                click.echo("  stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in report["stages"].items()), err=True)
    if failures:
        raise SystemExit(common.EXIT_SOME_FAILED)


def _output_name(path):
    base = "stdin" if path == "-" else os.path.splitext(os.path.basename(path))[0]
    return base + ".spc"


def encode_file(path, target, keep, bits, step, patch_size, laplacian, workers, metrics, input_format,
                force=False, quiet=False):
    """Encode one file; return the report dict (also what ``--json`` prints)."""
    t0 = time.perf_counter()
    mesh = common.read_mesh(path, input_format)
    if not quiet:
        common.report_dropped(mesh, path)
    t_read = time.perf_counter() - t0
    rel_step = codec.DEFAULT_STEP if step is None else step
    if bits is not None:
        rel_step = quantization.step_from_bits(bits, mesh.vertices) / codec.bounding_box_diagonal(mesh.vertices)
    analysis = codec.analyse(mesh.vertices, mesh.faces, patch_size, laplacian, workers)
    t = time.perf_counter()
    blob = codec.encode_analysis(analysis, keep, rel_step)
    stages = {"read": t_read, **analysis.timings, "quantize+entropy": time.perf_counter() - t}
    common.write_atomic(target, blob, force=force)
    info = codec.describe(blob)
    report = {
        "input": path, "output": target, "vertices": len(mesh.vertices), "faces": len(mesh.faces),
        "merged_vertices": mesh.merged, "dropped": mesh.dropped, "bytes": info["bytes"],
        "bpv": info["bpv"], "geometry_bpv": info["geometry_bpv"], "connectivity_bpv": info["connectivity_bpv"],
        "keep": keep, "step": rel_step, "patch_size": patch_size, "patches": info["n_patches"],
        "laplacian": laplacian, "seconds": time.perf_counter() - t0, "stages": stages,
    }
    if metrics:
        from .. import metrics as metrics_mod

        t = time.perf_counter()
        V, F = codec.decode(blob, workers=workers)
        err = metrics_mod.surface_error(analysis.vertices, analysis.faces, V, F)
        report["error"] = {k: err[k] for k in ("rms", "max", "mean") if k in err}
        stages["metrics"] = time.perf_counter() - t
    return report


def _report_line(r):
    line = (f"{r['input']}: {r['vertices']} V {r['faces']} F -> {r['output']} {r['bytes']} bytes, "
            f"{r['bpv']:.2f} bpv (geometry {r['geometry_bpv']:.2f}, connectivity {r['connectivity_bpv']:.2f}), "
            f"{r['seconds']:.2f} s")
    if "error" in r:
        e = r["error"]
        line += f"; surface error rms {e['rms']:.3g} max {e['max']:.3g} (of bbox diagonal)"
    return line
