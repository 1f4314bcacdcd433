"""``spectralc compare``: the surface error between two meshes."""

from __future__ import annotations

import time

import click

from . import curve_cmds, schema
from .common import (emit_json, format_option, guarded, json_option, quiet_option, read_mesh, verbose_option,
                     warn)

HELP = """Print the surface distance between mesh A (the reference) and mesh B.

\b
The metric is the one every spectralc figure uses: pymeshlab's Hausdorff
distance in both directions, RMS and mean over area-uniform face samples,
max over vertex, edge and face samples, relative figures divided by A's
bounding-box diagonal. Distances are searched exactly up to 5 % of the
larger diagonal (or 16 median edges); farther samples, which only meshes
that do not line up have, get their distance to the other mesh's nearest
sample point, and a warning says how many there were.

\b
The table (or the JSON object with --json) is this command's data, so it
goes to stdout, like diff's output; messages go to stderr.

\b
Example:
  spectralc decode bunny.spc -o bunny-decoded.ply
  spectralc compare bunny.obj bunny-decoded.ply
  spectralc compare bunny.obj bunny-decoded.ply --json | jq .error.rms_rel
"""


def format_table(error: dict) -> str:
    """Render :func:`spectralc.metrics.surface_error`'s result as a small text table.

    Parameters
    ----------
    error : dict
        As returned by :func:`spectralc.metrics.surface_error`.

    Returns
    -------
    str
        Lines without a trailing newline.

    Examples
    --------
    >>> print(format_table(err))  # doctest: +SKIP
                  relative      absolute
    rms         1.2345e-04    1.2345e-05
    ...
    """
    diag = error["diag"]
    rows = [("rms", error["rms_abs"]), ("mean", error["mean_abs"]), ("max", error["max_abs"])]
    for direction, label in (("ref_to_test", "A->B"), ("test_to_ref", "B->A")):
        rows += [(f"{name} {label}", error[direction][name]) for name in ("rms", "mean", "max")]
    lines = [f"{'':<12}{'relative':>12}{'absolute':>14}"]
    lines += [f"{name:<12}{value / diag:>12.4e}{value:>14.4e}" for name, value in rows]
    lines.append(f"{'bbox diag':<12}{'':>12}{diag:>14.6g}")
    if error["vertex_rms"] is not None:
        lines.append(f"{'vertex rms':<12}{error['vertex_rms']:>12.4e}"
                     f"{error['vertex_rms'] * diag:>14.4e}  (per-vertex displacement)")
    lines.append(f"{'samples':<12}{error['samples']:>12d}  (face samples per direction)")
    return "\n".join(lines)


@click.command("compare", help=HELP, short_help="Surface error between two meshes.")
@click.argument("mesh_a", metavar="A")
@click.argument("mesh_b", metavar="B")
@click.option("--samples", type=click.IntRange(min=1), default=None,
              help="Face samples per direction [default: max(60000, vertex count)].")
@format_option
@curve_cmds.open_option
@json_option
@quiet_option
@verbose_option
@guarded
def command(mesh_a, mesh_b, samples, input_format, open_curve, as_json, quiet, verbose):
    from .. import metrics

    t0 = t1 = time.perf_counter()
    attribute_error = None
    if curve_cmds.is_curve_input(mesh_a) and curve_cmds.is_curve_input(mesh_b):
        error = curve_cmds.compare_curves(mesh_a, mesh_b, samples, open_curve)
    else:
        from ..attribute_metrics import attribute_error as measure_attributes

        reference = read_mesh(mesh_a, input_format)
        test = read_mesh(mesh_b, input_format)
        t1 = time.perf_counter()
        error = metrics.surface_error(reference.vertices, reference.faces,
                                      test.vertices, test.faces, samplenum=samples)
        if error["far_fraction"] > 0 and not quiet:
            warn(far_apart_message(error))
        if has_attributes(reference) or has_attributes(test):
            attribute_error = measure_attributes(reference, test)
    if as_json:
        emit_json(schema.record("compare", {"a": mesh_a, "b": mesh_b, "error": schema.surface_error(error),
                                             "attribute_error": attribute_error}))
    else:
        click.echo(format_table(error))
        if attribute_error:
            click.echo(format_attribute_table(attribute_error))
    if verbose and not quiet:
        click.echo(f"  stages: read {t1 - t0:.2f} s, metric {time.perf_counter() - t1:.2f} s", err=True)


def has_attributes(mesh) -> bool:
    """Whether ``mesh`` has UVs, normals or colours (what :func:`attribute_metrics.attribute_error` measures)."""
    return mesh.uv is not None or mesh.normals is not None or mesh.colors is not None


def format_attribute_table(error: dict) -> str:
    """Render :func:`spectralc.attribute_metrics.attribute_error`'s result as lines under the surface table.

    Examples
    --------
    >>> print(format_attribute_table({"uv": {"rms_rel": 1e-4, "max_rel": 2e-4, "range": 1.0, "samples": 10},
    ...                               "normals": None, "colors": None}))
    uv rms        1.0000e-04  (of A's UV range)
    uv max        2.0000e-04
    """
    lines = []
    if error.get("uv"):
        uv = error["uv"]
        lines += [f"{'uv rms':<12}{uv['rms_rel']:>12.4e}  (of A's UV range)", f"{'uv max':<12}{uv['max_rel']:>12.4e}"]
    if error.get("normals"):
        n = error["normals"]
        lines += [f"{'normal rms':<12}{n['rms_deg']:>12.4g}  degrees (A: {n['a_normals']}, B: {n['b_normals']})",
                  f"{'normal max':<12}{n['max_deg']:>12.4g}  degrees"]
    if error.get("colors"):
        c = error["colors"]
        lines += [f"{'color rms':<12}{c['rms_rel']:>12.4e}  (of A's colour range; {c['rms_rel'] * c['range']:.3g} "
                  f"of {c['range']:g})", f"{'color max':<12}{c['max_rel']:>12.4e}"]
    return "\n".join(lines)


def far_apart_message(error: dict) -> str:
    """One line saying that (part of) the meshes are far apart, for a result with ``far_fraction > 0``.

    Examples
    --------
    >>> far_apart_message({"far_fraction": 1.0, "search_radius": 0.05})
    'the meshes are far apart: 100 % of the samples lie farther than 0.05 of the diagonal from the other mesh (same units and placement?); their distances are nearest-point estimates'
    """
    return (f"the meshes are far apart: {100 * error['far_fraction']:.3g} % of the samples lie farther than "
            f"{error['search_radius']:.3g} of the diagonal from the other mesh (same units and placement?); "
            "their distances are nearest-point estimates")
