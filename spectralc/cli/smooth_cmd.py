"""``spectralc smooth``: Laplacian, Taubin or implicit smoothing of a mesh."""

from __future__ import annotations

import time

import click

from .. import mesh_io
from ..errors import SpectralcError
from ..smoothing import DEFAULT_FAIRING_TIME, DEFAULT_ITERATIONS, DEFAULT_METHOD, METHODS, WEIGHTS, smooth
from . import common, curve_cmds

EXAMPLE = """\b
Examples:
  spectralc smooth scan.ply -o clean.ply                     # Taubin, 10 lambda|mu pairs: no shrinking
  spectralc smooth bunny.obj -o smooth.obj --method laplacian -n 3 --lambda 0.5
  spectralc smooth horse.ply -o faired.ply --method implicit --time 1
  cat in.off | spectralc smooth - --format off -o - --output-format obj > out.obj
"""


@click.command("smooth", epilog=EXAMPLE)
@click.argument("input_path", metavar="IN")
@click.option("-o", "--output", "output_path", required=True, metavar="OUT", help="Output mesh ('-' for stdout).")
@click.option("--method", type=click.Choice(METHODS), default=DEFAULT_METHOD, show_default=True,
              help="laplacian: v += lambda*delta(v) (shrinks); taubin: lambda|mu pairs (no shrinking); "
                   "implicit: (M + t L) V' = M V with cotangent weights.")
@click.option("--iterations", "-n", type=int, default=None,
              help="Steps (lambda|mu pairs for taubin, linear solves for implicit) [default: "
                   + ", ".join(f"{k} {v}" for k, v in DEFAULT_ITERATIONS.items()) + "].")
@click.option("-m", "iterations_m", type=int, default=None, hidden=True)
@click.option("--lambda", "lam", type=float, default=0.5, show_default=True,
              help="Explicit step size, in (0, 1]; 0.5 is the chapter's step.")
@click.option("--mu", type=float, default=-0.53, show_default=True, help="Taubin's negative (inflating) step.")
@click.option("--weights", type=click.Choice(WEIGHTS), default="uniform", show_default=True,
              help="Neighbour weights of the explicit methods (cotangent: 1/2(cot a + cot b), normalised).")
@click.option("--time", "time_step", type=float, default=None,
              help=f"Implicit time step, in mean squared edge lengths (scale-free) "
                   f"[default: {DEFAULT_FAIRING_TIME:g}].")
@click.option("--fix-boundary", is_flag=True, help="Keep boundary vertices in place.")
@curve_cmds.open_option
@common.format_option
@common.output_format_option
@common.force_option
@common.json_option
@common.quiet_option
@common.verbose_option
@common.guarded
def command(input_path, output_path, method, iterations, iterations_m, lam, mu, weights, time_step, fix_boundary,
            open_curve, input_format, output_format, force, as_json, quiet, verbose):
    """Smooth the mesh IN and write it to OUT (positions change, triangles do not)."""
    if iterations_m is not None:
        if iterations is not None:
            raise SpectralcError("give the iterations once: -n/--iterations (-m is its deprecated old name)")
        if not quiet:
            common.warn("-m is deprecated and will be removed; use -n or --iterations")
        iterations = iterations_m
    if iterations is None:
        iterations = DEFAULT_ITERATIONS[method]
    if as_json and output_path == "-":
        raise SpectralcError("--json and -o - would both write to stdout; write the mesh to a file")
    if curve_cmds.is_curve_input(input_path):
        return curve_cmds.smooth_curves(input_path, output_path, method, iterations, lam, mu, fix_boundary,
                                        open_curve, output_format, force, as_json, quiet)
    fmt = common.output_format(output_path, output_format)
    common.check_writable(output_path, force)
    t0 = time.perf_counter()
    mesh = common.read_mesh(input_path, input_format)
    if not quiet:
        common.report_dropped(mesh, input_path)
    if not quiet and method == "implicit" and weights != "uniform":
        common.warn("--weights is for the explicit methods; implicit fairing always uses cotangent weights")
    if not quiet and method != "implicit" and time_step is not None:
        common.warn("--time is for --method implicit; ignored")
    if time_step is None:
        time_step = DEFAULT_FAIRING_TIME
    start = time.perf_counter()
    V = smooth(mesh.vertices, mesh.faces, method=method, iterations=iterations, lam=lam, mu=mu,
               weights=weights, time=time_step, fix_boundary=fix_boundary)
    smoothed = time.perf_counter()
    seconds = smoothed - start
    common.write_atomic(output_path, mesh_io.to_bytes(V, mesh.faces, fmt), force)
    stages = {"read": start - t0, "smooth": seconds, "write": time.perf_counter() - smoothed}

    # The same keys in every mode (null where a parameter does not apply), as docs/json.md asks of every command.
    implicit, taubin = method == "implicit", method == "taubin"
    report = {
        "input": input_path, "output": output_path, "method": method, "iterations": iterations,
        "vertices": len(V), "faces": len(mesh.faces), "fix_boundary": fix_boundary,
        "lambda": None if implicit else lam, "mu": mu if taubin else None,
        "weights": "cotangent" if implicit else weights, "time": time_step if implicit else None,
        "seconds": round(seconds, 4), "stages": {k: round(v, 4) for k, v in stages.items()},
    }
    if implicit:
        detail = f"t={time_step:g} mean squared edge lengths, cotangent weights"
    else:
        detail = f"lambda={lam:g}" + (f", mu={mu:g}" if taubin else "") + f", {weights} weights"
    if as_json:
        common.emit_json(report)
    if not quiet:
        click.echo(
            f"smooth: {input_path} -> {output_path}: {method}, {iterations} iterations ({detail})"
            f"{', boundary fixed' if fix_boundary else ''}, {len(V):,} vertices, {seconds:.3f} s",
            err=True,
        )
        if verbose:
            click.echo("  stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in stages.items()), err=True)
