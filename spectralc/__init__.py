"""spectralc: spectral compression, filtering and smoothing of triangle meshes.

Plain ``(V, F)`` numpy arrays in and out::

    import spectralc
    mesh = spectralc.read("bunny.obj")
    blob = spectralc.encode(mesh.vertices, mesh.faces)
    V, F = spectralc.decode(blob)
"""

__version__ = "0.1.0"


def encode(*args, **kwargs):  # temporary shim until the entropy stage lands
    from .codec import encode as _encode

    return _encode(*args, **kwargs)


def decode(*args, **kwargs):  # temporary shim until the entropy stage lands
    from .codec import decode as _decode

    return _decode(*args, **kwargs)

from .mesh_io import read, write  # noqa: E402

__all__ = ["read", "write", "encode", "decode", "__version__"]
