"""The curve path of the subcommands: what ``encode``, ``decode``, ``filter``, ``smooth`` and
``compare`` do when they are given polylines (OBJ ``l`` elements or ``x y [z]`` text).

Each command checks :func:`is_curve_input` (or, for ``decode``,
:func:`is_curve_blob`) and hands over here; this module only reads, calls the
curve API (:mod:`spectralc.curve_codec`, :mod:`spectralc.curve_filtering`,
:mod:`spectralc.curve_metrics`) and reports.
"""

from __future__ import annotations

import os
import time

import click
import numpy as np

from .. import container, curve_io
from ..errors import ContainerError, SpectralcError
from . import common

# The curve codec and filters are imported where a command takes the curve path: every mesh encode
# and decode comes through here (is_curve_input, is_curve_blob) and needs neither.

open_option = click.option("--open", "open_curve", is_flag=True,
                           help="Text curve input (.xy/.xyz/.txt): the polylines are open [closed].")


def is_curve_input(path) -> bool:
    """True when ``path`` names a curve file rather than a mesh (see :func:`curve_io.is_curve_file`)."""
    return curve_io.is_curve_file(path)


def is_curve_blob(data) -> bool:
    """True when container bytes hold polylines; False for meshes and for bytes that are no container."""
    from .. import curve_codec

    try:
        return curve_codec.is_curve_container(container.unpack(data))
    except ContainerError:
        return False


def read(path, open_curve=False):
    """The polylines of a curve file, errors naming the file."""
    if not os.path.exists(path):
        raise SpectralcError(f"{path}: no such file")
    return curve_io.read_curves(path, closed=not open_curve)


def output_format_of(path, explicit=None):
    """A decode target's format: ``xy`` for a text curve name, else the mesh formats' (``common.output_format``)."""
    if curve_io.format_from_name(path) == "xy":
        return "xy"
    return common.output_format(path, explicit)


def _record(command, fields):
    # The curve records are not in the mesh schema (docs/json.md) yet: same envelope, own fields.
    from .schema import SCHEMA_VERSION

    return {"schema": SCHEMA_VERSION, "command": command, "status": "ok", **fields}


def describe(path, data):
    """The ``info`` record of a curve container (:func:`curve_codec.describe` plus the input's name)."""
    from .. import curve_codec

    return _record("info", {"input": path, **curve_codec.describe(data)})


def format_info(r):
    """Render a curve ``info`` record as aligned ``name  value`` lines, like the mesh table."""
    closed = sum(r["closed"])
    rows = [("format version", r["format_version"]), ("kind", "polylines"),
            ("polylines", f"{r['curves']} ({closed} closed, {r['curves'] - closed} open)"),
            ("points", r["points"]), ("step (of diagonal)", f"{r['step']:.6g}"),
            ("bbox diagonal", f"{r['diagonal']:.6g}"), ("bytes", r["bytes"]),
            ("bits per point", f"{r['bpp']:.3f}")]
    rows += [(f"section {tag}", f"{size} bytes") for tag, size in r["sections"].items()]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)


def output_format(path, explicit=None):
    """``obj`` or ``xy`` for a curve output, from its name (or ``--output-format obj`` for ``-``)."""
    fmt = curve_io.format_from_name(path) or (explicit if explicit == "obj" else None)
    if fmt is None:
        raise SpectralcError(f"{path}: curves are written as OBJ or text; use .obj, .xy, .xyz or .txt")
    return fmt


def _summary(curves):
    closed = sum(c.closed for c in curves)
    return {"curves": len(curves), "points": sum(len(c) for c in curves), "closed": closed,
            "open": len(curves) - closed}


def encode_file(path, target, settings, open_curve=False, metrics=False, force=False):
    """``encode`` of a curve file with :class:`spectralc.codec.Settings`; returns the report."""
    from .. import curve_codec
    from ..quantization import Quantizer

    t0 = time.perf_counter()
    curves = read(path, open_curve)
    analysis = curve_codec.analyse(curves)
    keep, step, rate = settings.keep, settings.step, settings.rate
    if settings.bits is not None:
        step = Quantizer.from_bits(settings.bits, np.concatenate([c.points for c in curves])).step
    report = {}
    if rate is None:
        blob = curve_codec.encode_analysis(analysis, keep, step)
    else:
        kind, value = rate
        if kind != "error":
            raise SpectralcError(f"{path}: curves take --max-error or --step/--bits, not --target-{kind}")
        from .. import curve_rate_control

        result = curve_rate_control.encode_for_error(analysis, value, settings.error_kind, keep)
        blob, step, keep = result.blob, result.step, result.keep
        report["rate_control"] = {"target": kind, "bound": value, "kind": settings.error_kind,
                                  "predicted": result.predicted, "trials": result.trials}
        report["error"] = {k: result.error[k] for k in ("rms", "max", "mean")}
    common.write_atomic(target, blob, force=force)
    if metrics and "error" not in report:
        from ..curve_metrics import polyline_error

        err = polyline_error(curves, curve_codec.decode(blob))
        report["error"] = {k: err[k] for k in ("rms", "max", "mean")}
    n = max(analysis.n_points, 1)
    report.update({"input": path, "output": target, **_summary(curves), "vertices": analysis.n_points,
                   "faces": 0, "bytes": len(blob), "bpv": 8 * len(blob) / n, "geometry_bpv": 8 * len(blob) / n,
                   "connectivity_bpv": 0.0, "keep": keep, "step": step,
                   "seconds": time.perf_counter() - t0, "stages": {}})
    return _record("encode", report)


def report_line(r):
    """The one-line stderr report of a curve encode."""
    line = (f"{r['input']}: {r['curves']} polyline(s) ({r['closed']} closed), {r['points']} points -> "
            f"{r['output']} {r['bytes']} bytes, {r['bpv']:.2f} bits per point, {r['seconds']:.2f} s")
    if "error" in r:
        e = r["error"]
        line += f"; polyline distance rms {e['rms']:.3g} max {e['max']:.3g} (of bbox diagonal)"
    if "rate_control" in r:
        line += f"; rate control chose keep {r['keep']:g}, step {r['step']:.3g}"
    return line


def decode_file(path, target, fmt, data, force=False):
    """``decode`` of one curve container to ``target`` (OBJ polylines or text); returns its record."""
    from .. import curve_codec

    t0 = time.perf_counter()
    curves = curve_codec.decode(data)
    common.write_atomic(target, curve_io.to_bytes(curves, output_format(target, fmt)), force=force)
    return _record("decode", {"input": path, "output": target, **_summary(curves),
                              "vertices": sum(len(c) for c in curves), "faces": 0, "patches": 0,
                              "bytes": len(data), "seconds": time.perf_counter() - t0, "stages": {}})


def filter_curves(input_path, output_path, response, plot_path, open_curve, output_format_name, force, as_json, quiet,
           spectrum_png=None):
    """``filter`` of a curve file: eq. 8 in the DFT/DCT basis.

    ``--plot`` draws the first polyline's spectrum with ``spectrum_png``
    (``filter_cmd``'s, the mesh plot's, handed in by the command).
    """
    from .. import curve_filtering

    fmt = output_format(output_path, output_format_name)
    common.check_writable(output_path, force)
    if plot_path:
        common.check_writable(plot_path, force)
    curves = read(input_path, open_curve)
    start = time.perf_counter()
    filtered = curve_filtering.spectral_filter(curves, response)
    seconds = time.perf_counter() - start
    common.write_atomic(output_path, curve_io.to_bytes(filtered, fmt), force)
    if plot_path:
        first = curves[0]
        lam, coefficients = curve_filtering.spectrum(first)
        gains = curve_filtering.response_gains(response, len(first), first.closed)
        basis = "real DFT" if first.closed else "DCT-II"
        title = f"{input_path}: {response.description} ({basis}, {len(first)} points)"
        common.write_atomic(plot_path, spectrum_png(lam, coefficients, gains, title), force)
    info = {"input": input_path, "output": output_path, "filter": response.description,
            "basis": "dft/dct", **_summary(curves), "seconds": round(seconds, 4), "plot": plot_path}
    if as_json:
        common.emit_json(info)
    if not quiet:
        click.echo(f"filter: {input_path} -> {output_path}: {response.description}, {info['curves']} polyline(s), "
                   f"{info['points']:,} points, DFT/DCT basis, {seconds:.3f} s", err=True)


def smooth_curves(input_path, output_path, method, iterations, lam, mu, fix_boundary, open_curve, output_format_name,
           force, as_json, quiet):
    """``smooth`` of a curve file: the chapter's Laplacian smoothing (or Taubin's) along each polyline."""
    from .. import curve_filtering

    fmt = output_format(output_path, output_format_name)
    common.check_writable(output_path, force)
    curves = read(input_path, open_curve)
    start = time.perf_counter()
    smoothed = curve_filtering.smooth(curves, method, iterations, lam, mu, fix_boundary)
    seconds = time.perf_counter() - start
    common.write_atomic(output_path, curve_io.to_bytes(smoothed, fmt), force)
    report = {"input": input_path, "output": output_path, "method": method, "iterations": iterations,
              "lambda": lam, **_summary(curves), "fix_boundary": fix_boundary, "seconds": round(seconds, 4)}
    if method == "taubin":
        report["mu"] = mu
    if as_json:
        common.emit_json(report)
    if not quiet:
        click.echo(f"smooth: {input_path} -> {output_path}: {method}, {iterations} iterations (lambda={lam:g}), "
                   f"{report['curves']} polyline(s), {report['points']:,} points, {seconds:.3f} s", err=True)


def compare_curves(path_a, path_b, samples, open_curve):
    """The polyline distance between two curve files (same keys as the surface metric)."""
    from ..curve_metrics import polyline_error

    return polyline_error(read(path_a, open_curve), read(path_b, open_curve), samples=samples)
