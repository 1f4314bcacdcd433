"""Exception types.

The CLI turns a :class:`SpectralcError` (bad input, bad parameters) into a
one-line message and exit code 2. :class:`InternalError` is a failed
internal invariant, that is a bug in spectralc: the CLI says so and exits
with code 3.
"""


class SpectralcError(Exception):
    """Base class for all errors spectralc reports to the user."""


class MeshError(SpectralcError):
    """The input mesh is unreadable or unusable (no faces, NaN coordinates, bad indices...)."""


class PointCloudError(MeshError):
    """The file holds vertices but no faces or lines.

    Attributes
    ----------
    vertices : (n, 3) float64 array
        The points, for callers that can use them.
    """

    def __init__(self, message, vertices=None):
        super().__init__(message)
        self.vertices = vertices


class LinesOnlyError(MeshError):
    """The file holds line elements (OBJ ``l``) but no faces: curves, not a surface.

    Attributes
    ----------
    vertices : (n, 3) float64 array
    lines : list of int arrays
        Each polyline as 0-based vertex indices, in file order.
    """

    def __init__(self, message, vertices=None, lines=None):
        super().__init__(message)
        self.vertices = vertices
        self.lines = lines


class ContainerError(SpectralcError):
    """A .spc container is truncated, corrupted, of an unknown version or otherwise invalid."""


class ParameterError(SpectralcError, ValueError):
    """A parameter is out of its valid range."""


class InternalError(RuntimeError):
    """An internal invariant failed: a bug in spectralc, not a problem of the input.

    Not a :class:`SpectralcError` on purpose, so that no handler of user
    errors can mistake it for one.
    """
