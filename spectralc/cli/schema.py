"""The one JSON schema of every command's ``--json`` output (specified in ``docs/json.md``).

Each command builds its record with :func:`record` (or :func:`error_record`
for an input that failed), which adds the ``schema``/``command``/``status``
keys and checks that the record has exactly the documented keys, so that a
key can neither vanish in some mode nor appear unannounced: a value that
does not apply is ``null``. Names are the same everywhere: ``vertices``,
``faces``, ``patches``, ``diagonal``; relative and absolute figures say so
in their names (``rms_rel``, ``max_abs``); no key has a space in it.

Examples
--------
>>> r = record("decode", {"input": "a.spc", "output": "a.ply", "vertices": 4, "faces": 4,
...                       "patches": 1, "bytes": 120, "seconds": 0.1, "stages": {}, "progressive": None})
>>> r["schema"], r["command"], r["status"]
(1, 'decode', 'ok')
"""

from __future__ import annotations

import math

from ..errors import InternalError

#: Version of the schema below; bumped when a key is renamed or removed (adding a key keeps it).
SCHEMA_VERSION = 1

#: Keys every record starts with.
HEADER = ("schema", "command", "status")

#: The keys of the surface-error object (``encode --metrics``/rate control, ``compare``).
ERROR_KEYS = ("rms_rel", "mean_rel", "max_rel", "rms_abs", "mean_abs", "max_abs", "diagonal",
              "a_to_b", "b_to_a", "vertex_rms_rel", "samples", "max_samples", "far_apart", "far_fraction",
              "search_radius_rel")

#: The keys of one direction of the surface error (absolute, in the meshes' units).
DIRECTION_KEYS = ("rms_abs", "mean_abs", "max_abs")

#: The keys of a successful record, per command.
FIELDS = {
    "encode": ("input", "output", "vertices", "faces", "patches", "merged_vertices", "unreferenced_vertices",
               "dropped", "bytes",
               "bpv", "geometry_bpv", "connectivity_bpv", "attribute_bpv", "geometry_mode", "unreferenced_bytes",
               "keep", "step", "patch_size", "laplacian", "preserve_order", "connectivity", "error",
               "attribute_error", "rate_control", "seconds", "stages"),
    "decode": ("input", "output", "vertices", "faces", "patches", "bytes", "seconds", "stages", "progressive"),
    "info": ("input", "format_version", "vertices", "faces", "patches", "patch_size", "laplacian", "keep",
             "step", "diagonal", "origin", "metis", "preserve_order", "bytes", "bpv", "geometry_bpv",
             "connectivity_bpv", "attribute_bpv", "geometry_bytes", "connectivity_bytes", "attribute_bytes",
             "sections", "connectivity"),
    "compare": ("a", "b", "error", "attribute_error"),
}

#: The keys of the record of an input that failed (``status`` is ``"error"``).
ERROR_RECORD_FIELDS = ("input", "output", "message", "exit_code")


def record(command: str, fields: dict) -> dict:
    """The JSON record of one successful run of ``command``.

    Raises
    ------
    InternalError
        ``fields`` does not have exactly the keys of ``FIELDS[command]``.
    """
    _check(command, fields, FIELDS[command])
    return {"schema": SCHEMA_VERSION, "command": command, "status": "ok", **_plain(fields)}


def error_record(command: str, input: str, output: str | None, message: str, exit_code: int) -> dict:
    """The JSON record of an input that failed (printed instead of its result with ``--json``)."""
    return {"schema": SCHEMA_VERSION, "command": command, "status": "error", "input": input,
            "output": output, "message": message, "exit_code": exit_code}


def surface_error(err: dict | None) -> dict | None:
    """The schema's surface-error object from :func:`spectralc.metrics.surface_error`'s dict.

    Relative figures are fractions of the reference's bounding-box
    ``diagonal``; absolute ones are in the meshes' units. ``a_to_b`` and
    ``b_to_a`` are the two directions (reference to test and back). Figures
    the measurement did not produce are ``null``.
    """
    if err is None:
        return None
    diagonal = err.get("diag", err.get("diagonal"))

    def absolute(name):
        if f"{name}_abs" in err:
            return err[f"{name}_abs"]
        rel = err.get(name)
        return None if rel is None or diagonal is None else rel * diagonal

    def direction(d):
        return None if d is None else {f"{k}_abs": d.get(k) for k in ("rms", "mean", "max")}

    out = {f"{k}_rel": err.get(k) for k in ("rms", "mean", "max")}
    out.update({f"{k}_abs": absolute(k) for k in ("rms", "mean", "max")})
    out.update(diagonal=diagonal, a_to_b=direction(err.get("ref_to_test")),
               b_to_a=direction(err.get("test_to_ref")), vertex_rms_rel=err.get("vertex_rms"),
               samples=err.get("samples"), max_samples=err.get("max_samples", err.get("samples")),
               far_apart=err.get("far_apart"), far_fraction=err.get("far_fraction"),
               search_radius_rel=err.get("search_radius"))
    return out


def stages(timings: dict) -> dict:
    """Seconds per stage, with keys made of ``[a-z0-9_]`` (``"rate control"`` becomes ``rate_control``)."""
    return {_key(k): float(v) for k, v in timings.items()}


def _key(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in str(name).strip().lower())


def _check(command, fields, expected):
    missing = [k for k in expected if k not in fields]
    extra = [k for k in fields if k not in expected]
    if missing or extra:
        raise InternalError(f"{command} JSON record does not match docs/json.md "
                            f"(missing {missing or 'none'}, unexpected {extra or 'none'})")


def _plain(value):
    """numpy scalars and arrays as JSON numbers and lists; NaN and infinities as ``null``."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars, without importing numpy here
        return _plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
