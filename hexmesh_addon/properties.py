"""Property groups: meshing settings (scene and operator), cage links, job state.

* ``scene.hexmesh`` (:class:`HEXMESH_PG_settings`): the panel's meshing settings, saved with the
  file. The same properties are declared on the Generate operator (:func:`settings_properties`)
  so F9 / redo and Python calls (``bpy.ops.hexmesh.generate(resolution=20)``) work; operator
  properties left unset are taken from the scene.
* ``object.hexmesh`` (:class:`HEXMESH_PG_object`): on a cage, ``source`` points to the meshed
  object and ``report_json`` keeps the quality report.
* ``window_manager.hexmesh_job`` (:class:`HEXMESH_PG_job`): progress of the running job (not
  saved, no undo steps), drawn as the panel's inline progress bar.

Units: ``cell_size`` is in scene length units (Blender units, world space); ``time_budget`` in
seconds; ``curvature_angle`` in radians per cell.
"""

import json

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

#: preset -> (density_mode, resolution); TARGET keeps the user's target hex count
PRESETS = {
    "COARSE": ("RESOLUTION", 20.0),
    "DEFAULT": ("RESOLUTION", 40.0),
    "FINE": ("RESOLUTION", 80.0),
    "TARGET": ("TARGET_HEXES", None),
}
PRESET_ITEMS = (
    ("CUSTOM", "Custom", "Settings edited by hand"),
    ("COARSE", "Coarse", "20 surface cells across the longest side"),
    ("DEFAULT", "Default", "40 surface cells across the longest side"),
    ("FINE", "Fine", "80 surface cells across the longest side"),
    ("TARGET", "Match N Hexes", "Search the cell size that gives about the target hex count"),
)
DENSITY_ITEMS = (
    ("RESOLUTION", "Resolution", "Surface cells across the longest side of the bounding box"),
    ("CELL_SIZE", "Cell Size", "Surface cell side in scene units"),
    ("TARGET_HEXES", "Target Hexes", "Aim for this many hexes (the cell size is searched)"),
)
STAGE_ITEMS = (
    ("octree", "Octree", "Stop after the balanced octree (its leaves as hexes)"),
    ("dual", "Dual", "Stop after the all-hex dual mesh (fast, not fitted to the surface)"),
    ("final", "Final", "Clearing, buffer layer and optimisation (the finished mesh)"),
)
CLEARING_ITEMS = (
    ("vertex", "Vertex", "Clear hexes by vertex clearance (paper)"),
    ("sdf", "Signed Distance", "Clear hexes by signed distance (authors' code)"),
    ("both", "Both", "Apply both rules"),
)

#: names of the properties mirrored between scene settings and the operator
SETTING_NAMES = (
    "preset",
    "density_mode",
    "resolution",
    "cell_size",
    "target_hexes",
    "stage",
    "quality_target",
    "time_budget",
    "max_deviation",
    "max_refinement",
    "curvature_angle",
    "thickness_cells",
    "margin_cells",
    "clearing",
    "clearance",
    "seed",
)


def _apply_preset(self, _context):
    preset = PRESETS.get(self.preset)
    if preset is None:
        return
    mode, resolution = preset
    self["density_mode"] = [item[0] for item in DENSITY_ITEMS].index(mode)
    if resolution is not None:
        self["resolution"] = resolution


def _mark_custom(self, _context):
    mode = self.density_mode
    matching = "CUSTOM"
    for name, (preset_mode, resolution) in PRESETS.items():
        if mode == preset_mode and (resolution is None or abs(self.resolution - resolution) < 1e-9):
            matching = name
            break
    if matching != self.preset:
        self["preset"] = [item[0] for item in PRESET_ITEMS].index(matching)


def settings_properties(skip_save=False):
    """Fresh property definitions of the meshing settings (one set per class)."""
    opts = {"SKIP_SAVE"} if skip_save else set()
    return {
        "preset": EnumProperty(name="Preset", items=PRESET_ITEMS, default="DEFAULT", update=_apply_preset, options=opts),
        "density_mode": EnumProperty(name="Density", items=DENSITY_ITEMS, default="RESOLUTION", update=_mark_custom, options=opts),
        "resolution": FloatProperty(
            name="Resolution", description="Surface cells across the longest side of the bounding box",
            default=40.0, min=2.0, soft_max=200.0, update=_mark_custom, options=opts,
        ),
        "cell_size": FloatProperty(
            name="Cell Size", description="Surface cell side in scene units (world space)",
            default=0.05, min=1e-6, subtype="DISTANCE", unit="LENGTH", options=opts,
        ),
        "target_hexes": IntProperty(
            name="Target Hexes", description="Aim for this many hexes (the final count lands within about 15%)",
            default=20000, min=8, soft_max=2_000_000, options=opts,
        ),
        "stage": EnumProperty(name="Stage", items=STAGE_ITEMS, default="final", options=opts),
        "quality_target": FloatProperty(
            name="Quality Target",
            description="Minimum scaled Jacobian at which the run ends; a lower target ends the same run "
                        "sooner (the optimiser aims at 0.65 at least)",
            default=0.65, min=0.01, max=0.99, options=opts,
        ),
        "time_budget": FloatProperty(
            name="Time Budget",
            description="Optimisation budget in work seconds: counted work, not wall time (a work second took "
                        "0.15-0.5 s on the 2-core machines it was measured on), so the result does not "
                        "depend on the machine's load (best mesh so far is kept)",
            default=120.0, min=0.1, soft_max=3600.0, subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE", options=opts,
        ),
        "max_deviation": FloatProperty(
            name="Max Deviation",
            description="Largest distance of the mesh boundary from the surface, as a share of the bounding-box "
                        "diagonal (0.005 = 0.5%): the octree is refined where the mesh deviates more (0: off)",
            default=0.005, min=0.0, max=0.5, soft_max=0.05, precision=4, step=0.05, options=opts,
        ),
        "max_refinement": IntProperty(
            name="Max Refinement", description="Levels of curvature/thickness refinement below the surface level",
            default=3, min=0, max=6, options=opts,
        ),
        "curvature_angle": FloatProperty(
            name="Curvature Angle", description="Refine while cell side times curvature exceeds this angle",
            default=0.6, min=0.01, max=3.0, subtype="ANGLE", options=opts,
        ),
        "thickness_cells": FloatProperty(
            name="Thickness Cells", description="Refine while the local thickness or gap is below this many cells",
            default=2.56, min=0.1, soft_max=10.0, options=opts,
        ),
        "margin_cells": FloatProperty(
            name="Margin Cells", description="Empty margin around the bounding box, in surface cells",
            default=3.0, min=2.0, soft_max=10.0, options=opts,
        ),
        "clearing": EnumProperty(name="Clearing", items=CLEARING_ITEMS, default="sdf", options=opts),
        "clearance": FloatProperty(
            name="Clearance", description="Vertex clearing: minimum clearance to the surface in local edge lengths",
            default=0.5, min=0.01, max=1.99, options=opts,
        ),
        "seed": IntProperty(name="Seed", description="Seed of every random choice", default=0, min=0, options=opts),
    }


def as_typed_float(value) -> float:
    """The decimal a user typed, from Blender's float32 property storage.

    ``FloatProperty`` keeps 32-bit floats (0.65 is stored as 0.64999998); rounding to 7
    significant digits recovers the typed value, so a Python call with ``quality_target=0.65``
    and the same value in the panel give bit-identical meshes.
    """
    return float(f"{float(value):.7g}")


def settings_kwargs(props):
    """Core ``Settings`` keyword arguments from an object carrying the settings properties."""
    kwargs = {
        "stage": props.stage,
        "quality_target": as_typed_float(props.quality_target),
        "time_budget": as_typed_float(props.time_budget),
        "max_deviation": as_typed_float(props.max_deviation),
        "max_refinement": int(props.max_refinement),
        "curvature_angle": as_typed_float(props.curvature_angle),
        "thickness_cells": as_typed_float(props.thickness_cells),
        "margin_cells": as_typed_float(props.margin_cells),
        "clearing": props.clearing,
        "clearance": as_typed_float(props.clearance),
        "seed": int(props.seed),
    }
    if props.density_mode == "TARGET_HEXES":
        kwargs["target_hexes"] = int(props.target_hexes)
    elif props.density_mode == "CELL_SIZE":
        kwargs["cell_size"] = as_typed_float(props.cell_size)
    else:
        kwargs["resolution"] = as_typed_float(props.resolution)
    return kwargs


def _raw_value(owner, name):
    value = getattr(owner, name)
    prop = owner.bl_rna.properties[name]
    return prop.enum_items[value].value if prop.type == "ENUM" else value


def copy_settings(source, target, only_unset=False):
    """Copy the settings properties from ``source`` to ``target`` (e.g. scene -> operator).

    Values are written as raw ID properties, so no update callback (preset) fires: a preset
    copied along never overwrites an explicitly given resolution. ``only_unset`` skips the
    properties already set on ``target`` (an operator's explicit arguments).
    """
    for name in SETTING_NAMES:
        if only_unset and target.is_property_set(name):
            continue
        target[name] = _raw_value(source, name)


class HEXMESH_PG_settings(bpy.types.PropertyGroup):
    __annotations__ = settings_properties()


class HEXMESH_PG_object(bpy.types.PropertyGroup):
    source: PointerProperty(name="Source", type=bpy.types.Object, description="Object this hex cage was made from")
    report_json: StringProperty(name="Report", description="Quality report of the hex mesh (JSON)", default="")

    @property
    def is_cage(self):
        return bool(self.report_json)

    def report(self):
        """The stored report as a dict (empty if none or unreadable)."""
        return _parse_report(self.report_json)


_report_cache = {}


def _parse_report(text):
    if not text:
        return {}
    cached = _report_cache.get(text)
    if cached is None:
        try:
            cached = json.loads(text)
        except ValueError:
            cached = {}
        _report_cache.clear()  # keep one entry: the panel redraws the same cage
        _report_cache[text] = cached
    return cached


class HEXMESH_PG_job(bpy.types.PropertyGroup):
    running: BoolProperty(default=False)
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype="FACTOR")
    stage: StringProperty(default="")
    message: StringProperty(default="")
    source_name: StringProperty(default="")


classes = (HEXMESH_PG_settings, HEXMESH_PG_object, HEXMESH_PG_job)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.hexmesh = PointerProperty(type=HEXMESH_PG_settings)
    bpy.types.Object.hexmesh = PointerProperty(type=HEXMESH_PG_object)
    bpy.types.WindowManager.hexmesh_job = PointerProperty(type=HEXMESH_PG_job)


def unregister():
    del bpy.types.WindowManager.hexmesh_job
    del bpy.types.Object.hexmesh
    del bpy.types.Scene.hexmesh
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
