"""``spectralc info``: header, parameters and section sizes of ``.spc`` files."""

from __future__ import annotations

import click

from ..errors import SpectralcError
from . import common, curve_cmds, schema


@click.command("info", short_help="Show a .spc file's header, parameters and section sizes.")
@click.argument("inputs", nargs=-1, required=True, metavar="INPUT...")
@common.json_option
@common.quiet_option
@common.guarded
def command(inputs, as_json, quiet):
    """Show .spc files' header, parameters and section sizes.

    The table (or one JSON object per file with --json) is this command's
    data, so it goes to stdout; -q prints nothing and only sets the exit
    code (0 when every file is a valid container).

    \b
    Example:
      spectralc info bunny.spc
      spectralc info bunny.spc --json | jq .geometry_bpv
      spectralc info -q bunny.spc || echo "not a valid .spc file"
    """
    failed = 0
    for path in inputs:
        try:
            record = describe_file(path)
        except SpectralcError as exc:
            message = common.naming(path, exc)
            if len(inputs) == 1:
                if as_json:
                    common.emit_json(schema.error_record("info", path, None, message, common.EXIT_ERROR))
                raise SpectralcError(message) from exc
            failed += 1
            if as_json:
                common.emit_json(schema.error_record("info", path, None, message, common.EXIT_SOME_FAILED))
            if not quiet:
                click.echo(f"spectralc: error: {message}", err=True)
            continue
        if as_json:
            common.emit_json(record)
        elif not quiet:
            if len(inputs) > 1:
                click.echo(f"{path}:")
            click.echo(format_table(record))
    if failed:
        raise SystemExit(common.EXIT_SOME_FAILED)


def describe_file(path: str) -> dict:
    """The ``info`` JSON record of one container file (:mod:`.schema`)."""
    from .. import codec

    data = common.read_bytes(path)
    if curve_cmds.is_curve_blob(data):
        return curve_cmds.describe(path, data)
    info = codec.describe(data)
    conn = info.get("connectivity") or {}
    return schema.record("info", {
        "input": path, "format_version": info["format_version"], "vertices": info["n_vertices"],
        "faces": info["n_faces"], "patches": info["n_patches"], "patch_size": info["patch_size"],
        "laplacian": info["laplacian"], "keep": info["keep"], "step": info["step"],
        "diagonal": info["diagonal"], "origin": info["origin"], "metis": info["metis"],
        "preserve_order": conn.get("preserve_order"), "bytes": info["bytes"], "bpv": info["bpv"],
        "geometry_bpv": info["geometry_bpv"], "connectivity_bpv": info["connectivity_bpv"],
        "attribute_bpv": info["attribute_bpv"],
        "geometry_bytes": info["geometry_bytes"], "connectivity_bytes": info["connectivity_bytes"],
        "attribute_bytes": info["attribute_bytes"],
        "sections": info["sections"], "connectivity": info["connectivity"]})


def format_table(r: dict) -> str:
    """Render an ``info`` record as aligned ``name  value`` lines."""
    if r.get("kind") == "curves":
        return curve_cmds.format_info(r)
    rows = [("format version", r["format_version"]), ("vertices", r["vertices"]), ("faces", r["faces"]),
            ("patches", r["patches"]), ("patch size", r["patch_size"]), ("laplacian", r["laplacian"]),
            ("keep", r["keep"]), ("step (of diagonal)", f"{r['step']:.6g}"),
            ("bbox diagonal", f"{r['diagonal']:.6g}"),
            ("pymetis", r["metis"] or "not recorded (the decoder runs no METIS)"),
            ("vertex order", "the input's (--preserve-order)" if r["preserve_order"]
             else "the connectivity coder's"),
            ("bytes", r["bytes"]),
            ("bits per vertex", f"{r['bpv']:.3f} (geometry {r['geometry_bpv']:.3f}, "
                                f"connectivity {r['connectivity_bpv']:.3f}"
                                + "".join(f", {k} {v:.3f}" for k, v in r["attribute_bpv"].items()) + ")")]
    conn = r["connectivity"] or {}
    if conn:
        rows.append(("connectivity coder", f"{conn['edgebreaker_components']} Edgebreaker component(s), "
                                           f"{conn['fallback_components']} in the simple fallback, "
                                           f"{conn['holes']} hole(s), {conn['handles']} handle(s)"))
    for tag, size in r["sections"].items():
        rows.append((f"section {tag}", f"{size} bytes"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)
