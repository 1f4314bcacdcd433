"""``spectralc filter``: filter a mesh's geometry in a Laplacian eigenbasis."""

from __future__ import annotations

import io
import time

import click
import numpy as np

from .. import filtering, mesh_io
from ..errors import ParameterError, SpectralcError
from . import common

EXAMPLE = """\b
Examples:
  spectralc filter horse.ply -o low.ply --lowpass 300 --laplacian cotangent
  spectralc filter spot.obj -o s.obj --smooth-steps 10        # = smooth -m 10
  spectralc filter spot.obj -o big.obj --enhance 2 --band 10:200 --plot spectrum.png
  spectralc filter spot.obj -o h.obj --response "exp(-50*lam) * (i <= 500)"
Response expressions use lam (eigenvalue), i (1-based index), n (vertex count),
numbers, pi, e, + - * / ** %, comparisons, and/or, 'a if c else b',
exp log sqrt abs sin cos tanh min max where clip.
"""

SOLVER_NAMES = {"dense": "dense LAPACK", "sparse": "sparse shift-invert Lanczos"}


def parse_count(text):
    """``"300"`` -> 300 (a count); ``"0.1"`` or ``"10%"`` -> 0.1 (a fraction)."""
    text = text.strip()
    try:
        if text.endswith("%"):
            return float(text[:-1]) / 100.0
        return int(text) if text.lstrip("+-").isdigit() else float(text)
    except ValueError:
        raise ParameterError(f"--lowpass wants a count (300) or a fraction (0.1 or 10%), got {text!r}") from None


def parse_band(text):
    """``"a:b"`` -> ``(a, b)``."""
    try:
        a, b = text.split(":")
        return int(a), int(b)
    except ValueError:
        raise ParameterError(f"--band wants a:b with 1-based integer indices, got {text!r}") from None


def build_response(lowpass, heat, smooth_steps, enhance, band, expression):
    """The one filter response the options ask for."""
    chosen = [name for name, value in (("--lowpass", lowpass), ("--heat", heat), ("--smooth-steps", smooth_steps),
                                       ("--enhance", enhance), ("--response", expression)) if value is not None]
    if len(chosen) != 1:
        raise ParameterError("choose exactly one filter: --lowpass, --heat, --smooth-steps, --enhance or --response"
                             + (f" (got {', '.join(chosen)})" if chosen else ""))
    if (enhance is None) != (band is None):
        raise ParameterError("--enhance and --band go together")
    if lowpass is not None:
        return filtering.lowpass_response(parse_count(lowpass))
    if heat is not None:
        return filtering.heat_response(heat)
    if smooth_steps is not None:
        return filtering.smooth_steps_response(smooth_steps)
    if enhance is not None:
        return filtering.enhance_response(enhance, parse_band(band))
    return filtering.expression_response(expression)


def spectrum_png(eigenvalues, coefficients, gains, title):
    """PNG bytes of the coefficient magnitudes per index (chapter's Figure 8) under the filter response."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    index = np.arange(1, len(eigenvalues) + 1)
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), height_ratios=(1, 2))
    top.plot(index, gains, color="black")
    top.set_ylabel("filter f(λ)")
    top.set_title(title)
    top.grid(alpha=0.3)
    for column, name in enumerate("xyz"):
        bottom.plot(index, np.abs(coefficients[:, column]), label=name, linewidth=0.7)
    bottom.set_yscale("log")
    bottom.set_xlabel("eigenvalue index i")
    bottom.set_ylabel("|coefficient|")
    bottom.legend()
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    return buffer.getvalue()


@click.command("filter", epilog=EXAMPLE)
@click.argument("input_path", metavar="IN")
@click.option("-o", "--output", "output_path", required=True, metavar="OUT", help="Output mesh ('-' for stdout).")
@click.option("--lowpass", metavar="K", default=None,
              help="Keep the K lowest coefficients: a count (300) or a fraction (0.1, 10%).")
@click.option("--heat", type=float, default=None, metavar="T", help="Heat kernel f = exp(-T lam).")
@click.option("--smooth-steps", type=int, default=None, metavar="M",
              help="f = (1 - lam/2)^M; with --laplacian tutte it equals `smooth --iterations M`.")
@click.option("--enhance", type=float, default=None, metavar="G", help="Multiply the --band coefficients by G.")
@click.option("--band", default=None, metavar="A:B", help="Indices A..B (1-based, inclusive) for --enhance.")
@click.option("--response", "expression", default=None, metavar="EXPR", help="A filter f(lam, i, n); see below.")
@click.option("--laplacian", type=click.Choice(filtering.LAPLACIANS), default="tutte", show_default=True,
              help="Operator; cotangent solves L e = lam M e with the mass matrix.")
@click.option("--eigenpairs", type=int, default=None, metavar="K",
              help="Use only the K lowest eigenpairs; the rest of the spectrum is dropped (kept as is for --enhance).")
@click.option("--plot", "plot_path", default=None, metavar="PNG", help="Plot coefficients and response to PNG.")
@common.format_option
@common.output_format_option
@common.force_option
@common.json_option
@common.quiet_option
@common.guarded
def command(input_path, output_path, lowpass, heat, smooth_steps, enhance, band, expression, laplacian, eigenpairs,
            plot_path, input_format, output_format, force, as_json, quiet):
    """Filter the geometry of IN in a Laplacian eigenbasis, X' = E diag(f) E^T M X, and write OUT.

    Meshes up to 4000 vertices use a dense solver; larger ones compute only the
    lowest eigenpairs a lowpass or enhance filter needs (sparse shift-invert).
    """
    if as_json and output_path == "-":
        raise SpectralcError("--json and -o - would both write to stdout; write the mesh to a file")
    response = build_response(lowpass, heat, smooth_steps, enhance, band, expression)
    fmt = common.output_format(output_path, output_format)
    common.check_writable(output_path, force)
    if plot_path:
        common.check_writable(plot_path, force)
    mesh = common.read_mesh(input_path, input_format)
    if not quiet:
        common.report_dropped(mesh, input_path)
    V, F = mesh.vertices, mesh.faces
    k, solver = filtering.plan_eigenpairs(len(V), response, eigenpairs)
    if plot_path and solver == "dense" and eigenpairs is None:
        # The plot shows the whole spectrum; the filtered mesh is the same either way.
        k = len(V)

    start = time.perf_counter()
    basis = filtering.spectral_basis(V, F, laplacian, k, solver)
    solve_seconds = time.perf_counter() - start
    filtered = filtering.apply_response(basis, V, response)
    seconds = time.perf_counter() - start

    common.write_atomic(output_path, mesh_io.to_bytes(filtered, F, fmt), force)
    if plot_path:
        gains = response.gains(basis.eigenvalues, np.arange(1, k + 1), len(V))
        title = f"{input_path}: {response.description} ({laplacian})"
        common.write_atomic(plot_path, spectrum_png(basis.eigenvalues, basis.coefficients(V), gains, title), force)

    if as_json:
        common.emit_json({
            "input": input_path, "output": output_path, "filter": response.description, "laplacian": laplacian,
            "solver": solver, "eigenpairs": k, "vertices": len(V), "faces": len(F),
            "eigensolver_seconds": round(solve_seconds, 4), "seconds": round(seconds, 4), "plot": plot_path,
        })
    if not quiet:
        click.echo(
            f"filter: {input_path} -> {output_path}: {response.description}, {laplacian} Laplacian, "
            f"{SOLVER_NAMES[solver]} ({k:,} of {len(V):,} eigenpairs, {solve_seconds:.2f} s), total {seconds:.2f} s",
            err=True,
        )
