"""Exception types of the core.

Every error a user can cause derives from :class:`HexMeshError`, so the CLI and the Blender
add-on can turn it into a one-line message without a traceback.
"""


class HexMeshError(Exception):
    """Base class of every expected, user-facing failure of the core."""


class InputFormatError(HexMeshError):
    """A surface file could not be parsed (malformed header, counts, indices, numbers)."""


class SurfaceError(HexMeshError):
    """The surface is unusable for meshing (empty, open, non-manifold, badly oriented...)."""


class StageNotAvailableError(HexMeshError):
    """A pipeline stage was requested that this installation cannot run (its modules failed to
    import); the message names the import error."""


class CancelledError(HexMeshError):
    """The run was cancelled through the ``cancel`` callback; no partial result exists."""


class MeshError(HexMeshError):
    """A hex mesh handed to the core (to optimise it again) is unusable: bad shapes or node
    indices, repeated nodes, faces of more than two hexes or of two with the same orientation,
    an open boundary."""


class ResourceLimitError(HexMeshError):
    """The requested mesh would exceed a size or memory limit."""
