"""HexMesh Blender add-on: everything that touches bpy (the core in ``..core`` never does).

Modules, one job each:

* :mod:`.properties` - scene settings, cage links (``object.hexmesh``), job state
* :mod:`.operators` - ``hexmesh.generate`` (modal worker / synchronous), cancel, finish now, inspect, export
* :mod:`.fix_operators` - the fix step: update quality, optimise cage (modal / synchronous)
* :mod:`.io_operators` - File > Export (hex mesh, every core format) / Import (surface, hex mesh)
* :mod:`.ui` - the View3D sidebar panel "Hex Mesh"
* :mod:`.worker` - the meshing and cage optimisation jobs (numpy only, run in a thread)
* :mod:`.analysis` - per-hex data of the cage (boundary, depth, colours; numpy only)
* :mod:`.transfer` - fast numpy <-> mesh transfer
* :mod:`.cage` - the cage representation (documented there and in ``README_cage.md``)
* :mod:`.materials`, :mod:`.nodes` - quality material, "HexMesh Inspect" Geometry Nodes
* :mod:`.api` - the Python API (``api.mesh_object(obj, **settings)``)
* :mod:`.cli_command` - ``blender --command hexmesh INPUT -o OUTPUT``
"""

_MODULES = ("properties", "operators", "fix_operators", "io_operators", "ui", "cli_command")


def _modules():
    import importlib

    return [importlib.import_module(f".{name}", __name__) for name in _MODULES]


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()
