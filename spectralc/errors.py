"""Exception types. The CLI turns every one of them into a one-line message and exit code 2."""


class SpectralcError(Exception):
    """Base class for all errors spectralc reports to the user."""


class MeshError(SpectralcError):
    """The input mesh is unreadable or unusable (no faces, NaN coordinates, bad indices...)."""


class ContainerError(SpectralcError):
    """A .spc container is truncated, corrupted, of an unknown version or otherwise invalid."""


class ParameterError(SpectralcError, ValueError):
    """A parameter is out of its valid range."""
