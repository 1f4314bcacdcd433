"""``spectralc filter``: filter a mesh's geometry in a Laplacian eigenbasis."""

from __future__ import annotations

import io
import time

import click
import numpy as np

from .. import filtering, mesh_io
from ..errors import ParameterError, SpectralcError
from . import common, curve_cmds

EXAMPLE = """\b
Examples:
  spectralc filter horse.ply -o low.ply --lowpass 300 --laplacian cotangent
  spectralc filter horse.ply -o heat.ply --heat 5                # any size: a polynomial of the operator
  spectralc filter spot.obj -o s.obj --smooth-steps 10    # = smooth --method laplacian -n 10
  spectralc filter spot.obj -o big.obj --enhance 2 --band 10:200 --plot spectrum.png
  spectralc filter spot.obj -o h.obj --response "exp(-50*lam) * (i <= 500)"
Response expressions use lam (eigenvalue), i (1-based index), n (vertex count),
numbers, pi, e, + - * / ** %, comparisons, and/or, 'a if c else b',
exp log sqrt abs sin cos tanh min max where clip.
"""

# Above the dense limit a polynomial filter computes no eigenpairs; its plot shows this many of the lowest.
PLOT_EIGENPAIRS = 300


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
              help="f = (1 - lam/2)^M; with --laplacian tutte it equals `smooth --method laplacian -n M`.")
@click.option("--enhance", type=float, default=None, metavar="G", help="Multiply the --band coefficients by G.")
@click.option("--band", default=None, metavar="A:B", help="Indices A..B (1-based, inclusive) for --enhance.")
@click.option("--response", "expression", default=None, metavar="EXPR", help="A filter f(lam, i, n); see below.")
@click.option("--laplacian", type=click.Choice(filtering.LAPLACIANS), default="tutte", show_default=True,
              help="Operator; cotangent solves L e = lam M e with the mass matrix.")
@click.option("--eigenpairs", type=int, default=None, metavar="K",
              help="Use only the K lowest eigenpairs; the rest of the spectrum is dropped (kept as is for --enhance).")
@click.option("--plot", "plot_path", default=None, metavar="PNG",
              help=f"Plot coefficients and response to PNG (above {filtering.DENSE_LIMIT} vertices: "
                   f"the eigenpairs computed, or the lowest {PLOT_EIGENPAIRS}).")
@curve_cmds.open_option
@common.format_option
@common.output_format_option
@common.force_option
@common.json_option
@common.quiet_option
@common.verbose_option
@common.guarded
def command(input_path, output_path, lowpass, heat, smooth_steps, enhance, band, expression, laplacian, eigenpairs,
            plot_path, open_curve, input_format, output_format, force, as_json, quiet, verbose):
    """Filter the geometry of IN in a Laplacian eigenbasis, X' = E diag(f) E^T M X, and write OUT.

    Heat, smooth-steps and expressions of lam alone are functions of the
    operator: they are applied as a Chebyshev polynomial of it (gain error
    below 1e-10), at any size. Filters that need eigenpairs use a dense solver
    up to 4000 vertices, and the lowest eigenpairs (sparse shift-invert) above.
    """
    if as_json and output_path == "-":
        raise SpectralcError("--json and -o - would both write to stdout; write the mesh to a file")
    response = build_response(lowpass, heat, smooth_steps, enhance, band, expression)
    if curve_cmds.is_curve_input(input_path):
        return curve_cmds.filter_curves(input_path, output_path, response, plot_path, open_curve, output_format,
                                        force, as_json, quiet, spectrum_png)
    fmt = common.output_format(output_path, output_format)
    common.check_writable(output_path, force)
    if plot_path:
        common.check_writable(plot_path, force)
    t0 = time.perf_counter()
    mesh = common.read_mesh(input_path, input_format)
    if not quiet:
        common.report_dropped(mesh, input_path)
    V, F = mesh.vertices, mesh.faces

    start = time.perf_counter()
    result = filtering.filter_mesh(V, F, response, laplacian, eigenpairs)
    filtered = time.perf_counter()
    common.write_atomic(output_path, mesh_io.to_bytes(result.vertices, F, fmt), force)
    written = time.perf_counter()
    stages = {"read": start - t0, "filter": filtered - start, "write": written - filtered, "plot": None}
    if plot_path:
        title = f"{input_path}: {response.description} ({laplacian})"
        spectrum = filtering.filter_spectrum(V, F, response, laplacian, basis=plot_basis(V, F, laplacian, result))
        common.write_atomic(plot_path, spectrum_png(*spectrum, title), force)
        stages["plot"] = time.perf_counter() - written
    seconds = time.perf_counter() - start

    fit = result.fit
    if as_json:
        common.emit_json({
            "input": input_path, "output": output_path, "filter": response.description, "laplacian": laplacian,
            "solver": result.solver, "eigenpairs": result.eigenpairs, "vertices": len(V), "faces": len(F),
            "polynomial_degree": fit.degree if fit else None, "gain_error": fit.error if fit else None,
            "seconds": round(seconds, 4), "plot": plot_path,
            "stages": {k: None if v is None else round(v, 4) for k, v in stages.items()},
        })
    if not quiet:
        if fit:
            how = f"Chebyshev polynomial of degree {fit.degree} (gain error <= {fit.error:.1e})"
        else:
            name = "dense LAPACK" if result.solver == "dense" else "sparse shift-invert Lanczos"
            how = f"{name} ({result.eigenpairs:,} of {len(V):,} eigenpairs)"
        click.echo(
            f"filter: {input_path} -> {output_path}: {response.description}, {laplacian} Laplacian, "
            f"{how}, {len(V):,} vertices, {stages['filter']:.2f} s, total {seconds:.2f} s",
            err=True,
        )
        if verbose:
            click.echo("  stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in stages.items() if v is not None), err=True)


def plot_basis(V, F, laplacian, result):
    """The eigenpairs the plot shows: the whole spectrum of a small mesh, else those computed or the lowest few."""
    n = len(V)
    if result.basis is not None and (n > filtering.DENSE_LIMIT or result.eigenpairs == n):
        return result.basis
    if n <= filtering.DENSE_LIMIT:
        return filtering.spectral_basis(V, F, laplacian, n, "dense")
    return filtering.spectral_basis(V, F, laplacian, min(PLOT_EIGENPAIRS, n), "sparse")
