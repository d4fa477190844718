"""HexMesh core: closed triangle surface -> all-hexahedral mesh (HybridOctree_Hex method).

Pure numpy/scipy. Never imports bpy or mathutils, and uses only relative imports so that it can
be bundled inside the Blender extension. Hex node order everywhere is VTK_HEXAHEDRON (type 12):
nodes 0-3 the bottom quad counter-clockwise seen from +z, nodes 4-7 the same at the top.
"""

from .errors import (  # noqa: F401
    CancelledError,
    HexMeshError,
    InputFormatError,
    MeshError,
    ResourceLimitError,
    StageNotAvailableError,
    SurfaceError,
)

__version__ = "0.1.0"


def __getattr__(name):
    # lazy public API, so that ``import core`` stays cheap: core.generate, core.Settings, ...
    if name == "reoptimize":
        from .existing_mesh import reoptimize

        return reoptimize
    if name in ("generate", "HexMeshResult"):
        from . import pipeline

        return getattr(pipeline, name)
    if name == "Settings":
        from .settings import Settings

        return Settings
    if name == "Surface":
        from .surface import Surface

        return Surface
    if name in ("read_surface", "write_surface"):
        from . import exchange

        return getattr(exchange, name)
    raise AttributeError(f"module 'core' has no attribute {name!r}")
