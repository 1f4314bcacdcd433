"""spectralc: spectral compression, filtering and smoothing of triangle meshes.

Plain ``(V, F)`` numpy arrays in and out::

    import spectralc
    mesh = spectralc.read("bunny.obj")
    blob = spectralc.encode(mesh.vertices, mesh.faces)
    V, F = spectralc.decode(blob)
    V_smooth = spectralc.smooth(mesh.vertices, mesh.faces, iterations=10)
"""

__version__ = "0.1.0"

from .codec import decode, encode_bytes as encode  # noqa: E402  (bytes; codec.encode gives the full result)
from .filtering import spectral_filter as filter  # noqa: E402,A001  (the API the CLI mirrors)
from .mesh_io import read, write  # noqa: E402
from .smoothing import smooth  # noqa: E402

__all__ = ["read", "write", "encode", "decode", "smooth", "filter", "__version__"]
