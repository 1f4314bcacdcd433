"""``spectralc info``: header, parameters and section sizes of a ``.spc`` file."""

from __future__ import annotations

import click

from .. import codec
from . import common


@click.command("info")
@click.argument("input")
@common.json_option
@common.guarded
def command(input, as_json):
    """Show a .spc file's header, parameters and section sizes.

    \b
    Example:
      spectralc info bunny.spc
      spectralc info bunny.spc --json | jq .geometry_bpv
    """
    info = codec.describe(common.read_bytes(input))
    if as_json:
        common.emit_json(info)
        return
    # The table is this command's data, so it goes to stdout.
    rows = [("format version", info["format_version"]), ("vertices", info["n_vertices"]),
            ("faces", info["n_faces"]), ("patches", info["n_patches"]), ("patch size", info["patch_size"]),
            ("laplacian", info["laplacian"]), ("keep", info["keep"]), ("step (of diagonal)", f"{info['step']:.6g}"),
            ("pymetis", info["metis"]), ("bytes", info["bytes"]),
            ("bits per vertex", f"{info['bpv']:.3f} (geometry {info['geometry_bpv']:.3f}, "
                                f"connectivity {info['connectivity_bpv']:.3f})")]
    conn = info.get("connectivity") or {}
    if conn:
        rows.append(("connectivity coder", f"{conn['edgebreaker_components']} Edgebreaker component(s), "
                                           f"{conn['fallback_components']} in the simple fallback, "
                                           f"{conn['holes']} hole(s), {conn['handles']} handle(s)"))
    for tag, size in info["sections"].items():
        rows.append((f"section {tag}", f"{size} bytes"))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        click.echo(f"{k.ljust(width)}  {v}")
