"""``spectralc decode``: ``.spc`` container to a mesh file."""

from __future__ import annotations

import time

import click

from .. import codec, mesh_io
from . import common

HELP = """Decompress a .spc file into a mesh (OBJ, PLY, OFF or STL, from the extension).

\b
Example:
  spectralc decode bunny.spc -o bunny.ply
  spectralc decode - -o - --output-format obj < bunny.spc > bunny.obj

The decoded vertices are in the connectivity coder's order; the triangles
are the input's. Corrupted, truncated or foreign files exit with code 2.
"""


@click.command("decode", help=HELP)
@click.argument("input")
@click.option("-o", "--output", required=True, help="Output mesh (- for stdout).")
@common.output_format_option
@click.option("--workers", type=int, default=None, help="Processes for the eigendecompositions [all CPUs].")
@common.force_option
@common.json_option
@common.quiet_option
@click.option("-v", "--verbose", is_flag=True, help="Print the time spent in each stage.")
@common.guarded
def command(input, output, output_format, workers, force, as_json, quiet, verbose):
    fmt = common.output_format(output, output_format)
    common.check_writable(output, force)
    t0 = time.perf_counter()
    data = common.read_bytes(input)
    stages = {}
    V, F = codec.decode(data, workers=workers, timings=stages)
    common.write_atomic(output, mesh_io.to_bytes(V, F, fmt), force=force)
    report = {"input": input, "output": output, "vertices": len(V), "faces": len(F), "bytes": len(data),
              "seconds": time.perf_counter() - t0, "stages": stages}
    if as_json:
        common.emit_json(report)
    elif not quiet:
        click.echo(f"{input}: {len(data)} bytes -> {output} {len(V)} V {len(F)} F, {report['seconds']:.2f} s", err=True)
        if verbose:
            click.echo("  stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in stages.items()), err=True)
