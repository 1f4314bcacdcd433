"""spectralc: spectral compression, filtering and smoothing of triangle meshes.

Plain ``(V, F)`` numpy arrays in and out::

    import spectralc
    mesh = spectralc.read("bunny.obj")
    blob = spectralc.encode(mesh.vertices, mesh.faces)
    V, F = spectralc.decode(blob)
    V_smooth = spectralc.smooth(mesh.vertices, mesh.faces, iterations=10)

The names below are imported on first use (PEP 562), so ``import spectralc``
and the command line's ``--help`` do not pay for numba, scipy or pymeshlab.
"""

from __future__ import annotations

import importlib
import importlib.util

__version__ = "0.1.0"

#: Public name -> (module, attribute): what ``spectralc.NAME`` resolves to.
_LAZY = {
    "read": ("mesh_io", "read"),
    "write": ("mesh_io", "write"),
    "encode": ("codec", "encode_bytes"),  # bytes; codec.encode gives the full result
    "decode": ("codec", "decode"),
    "smooth": ("smoothing", "smooth"),
    "filter": ("filtering", "spectral_filter"),  # the API the CLI mirrors
}

__all__ = ["read", "write", "encode", "decode", "smooth", "filter", "__version__"]


def __getattr__(name):
    if name in _LAZY:
        module, attribute = _LAZY[name]
        value = getattr(importlib.import_module(f"{__name__}.{module}"), attribute)
        globals()[name] = value  # later look-ups skip this function
        return value
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        # ``spectralc.filtering.heat_response`` after a bare ``import spectralc``, as before.
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
