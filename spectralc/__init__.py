"""spectralc: spectral compression, filtering and smoothing of triangle meshes.

Plain ``(V, F)`` numpy arrays in and out::

    import spectralc
    mesh = spectralc.read("bunny.obj")
    blob = spectralc.encode(mesh.vertices, mesh.faces)
    V, F = spectralc.decode(blob)
"""

__version__ = "0.1.0"

from .codec import decode, encode  # noqa: E402
from .mesh_io import read, write  # noqa: E402

__all__ = ["read", "write", "encode", "decode", "__version__"]
