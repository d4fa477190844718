"""Sidebar panel View3D > N > "Hex Mesh": settings, Generate, progress, result and inspection."""

import bpy
from bpy.app.handlers import persistent

from . import api
from . import cage as cage_format
from .analysis import HISTOGRAM_LABELS
from .nodes import inspect_modifier, input_identifier
from .operators import active_job

_DENSITY_FIELD = {"RESOLUTION": "resolution", "CELL_SIZE": "cell_size", "TARGET_HEXES": "target_hexes"}


class _HexMeshPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Hex Mesh"


class VIEW3D_PT_hexmesh(_HexMeshPanel, bpy.types.Panel):
    bl_label = "Hex Mesh"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.hexmesh
        layout.use_property_split = True
        layout.use_property_decorate = False
        col = layout.column()
        col.prop(settings, "preset")
        col.prop(settings, "density_mode")
        col.prop(settings, _DENSITY_FIELD[settings.density_mode])
        col.prop(settings, "stage")
        col.prop(settings, "quality_target")
        col.prop(settings, "time_budget")
        col.prop(settings, "max_deviation")

        header, body = layout.panel("hexmesh_advanced", default_closed=True)
        header.label(text="Advanced")
        if body is not None:
            for name in ("max_refinement", "curvature_angle", "thickness_cells", "margin_cells", "clearing", "clearance", "seed"):
                body.prop(settings, name)

        job = context.window_manager.hexmesh_job
        if active_job() is not None or job.running:
            row = layout.row(align=True)
            row.progress(factor=job.progress, text=f"{job.stage} {100 * job.progress:.0f}%")
            row.operator("hexmesh.finish_now", text="", icon="CHECKMARK")
            row.operator("hexmesh.cancel", text="", icon="CANCEL")
            if job.message:
                layout.label(text=job.message)
        else:
            layout.operator("hexmesh.generate", icon="MESH_GRID")


def _cage(context):
    return api.cage_of(context.active_object)


class VIEW3D_PT_hexmesh_result(_HexMeshPanel, bpy.types.Panel):
    bl_label = "Quality"
    bl_parent_id = "VIEW3D_PT_hexmesh"

    @classmethod
    def poll(cls, context):
        return _cage(context) is not None

    def draw(self, context):
        layout = self.layout
        cage = _cage(context)
        report = cage.hexmesh.report()
        n_hexes = int(report.get("n_hexes") or 0)
        col = layout.column(align=True)
        col.label(text=cage.name, icon="MESH_GRID")
        col.label(text=f"Hexes: {n_hexes:,}   Vertices: {int(report.get('n_vertices') or 0):,}")
        col.label(text=f"Scaled Jacobian: min {_fmt(report.get('min_sj'))}, mean {_fmt(report.get('mean_sj'))}")
        if n_hexes:
            below3 = 100.0 * (report.get("n_sj_below_0_3") or 0) / n_hexes
            below5 = 100.0 * (report.get("n_sj_below_0_5") or 0) / n_hexes
            col.label(text=f"Below 0.3: {below3:.2f} %   below 0.5: {below5:.2f} %")
        per_solid = (report.get("final") or {}).get("hexes_per_solid") or []
        if len(per_solid) > 1:  # each input solid's hexes: the face attribute "solid" (0-based)
            shown = " + ".join(f"{int(n):,}" for n in per_solid[:4]) + (" + ..." if len(per_solid) > 4 else "")
            col.label(text=f"Solids: {len(per_solid)} ({shown} hexes; attribute 'solid')")
        deviation = (report.get("final") or {}).get("deviation")
        if deviation:
            col.label(text=f"Deviation from the surface: max {100 * float(deviation['max_rel']):.2f} % of the "
                           f"diagonal (bound {100 * float(deviation['bound_rel']):.2f} %)")
        col.label(text=f"Run time: {float(report.get('seconds_total') or 0.0):.1f} s   stage: {report.get('stage', '?')}")
        if (report.get("final") or {}).get("finished_early"):
            col.label(text="Finished early on request: the best mesh at that point", icon="INFO")
        again = report.get("reoptimize")
        if again:
            col.label(text=f"Optimised again: min SJ {_fmt(again.get('min_sj_before'))} -> {_fmt(report.get('min_sj'))}, "
                           f"{int(again.get('n_moved') or 0):,} nodes moved", icon="INFO")
        if report.get("edited"):
            col.label(text="Measured again after editing by hand", icon="INFO")
        if cage.mode == "EDIT":
            col.label(text="Editing: Update Quality measures the moved nodes", icon="INFO")
        else:
            moved = moved_nodes(cage)
            if moved:
                col.label(text=f"{moved:,} nodes moved since measured: press Update Quality", icon="ERROR")
        counts = report.get("sj_histogram") or []
        if counts:
            header, body = layout.panel("hexmesh_histogram", default_closed=False)
            header.label(text="Scaled Jacobian Histogram")
            if body is not None:
                top = max(max(counts), 1)
                grid = body.column(align=True)
                for label, count in zip(HISTOGRAM_LABELS, counts):
                    row = grid.row(align=True)
                    split = row.split(factor=0.25, align=True)
                    split.label(text=label)
                    split.progress(factor=count / top, text=f"{count:,}")
        row = layout.row(align=True)
        row.operator("hexmesh.update_quality", icon="FILE_REFRESH")
        row = layout.row(align=True)
        row.label(text="Optimise:")
        row.operator("hexmesh.reoptimize", icon="MOD_SMOOTH", text="All").scope = "ALL"
        row.operator("hexmesh.reoptimize", icon="RESTRICT_SELECT_OFF", text="Selected").scope = "SELECTED"
        row.operator("hexmesh.reoptimize", icon="ARROW_LEFTRIGHT", text="Moved").scope = "MOVED"
        row = layout.row(align=True)
        row.operator("hexmesh.show_quality", icon="COLOR")
        row.operator("hexmesh.export", icon="EXPORT", text="Export")
        row.operator("hexmesh.export_hex", icon="EXPORT", text="Export As...")


class VIEW3D_PT_hexmesh_inspect(_HexMeshPanel, bpy.types.Panel):
    bl_label = "Inspect"
    bl_parent_id = "VIEW3D_PT_hexmesh"

    @classmethod
    def poll(cls, context):
        return _cage(context) is not None

    def draw(self, context):
        layout = self.layout
        cage = _cage(context)
        mod = inspect_modifier(cage)
        if mod is None or mod.node_group is None:
            layout.operator("hexmesh.add_inspector", icon="GEOMETRY_NODES")
            return
        layout.use_property_split = True
        layout.use_property_decorate = False
        col = layout.column()

        def prop(parent, name, **kw):
            parent.prop(mod, f'["{input_identifier(mod, name)}"]', text=kw.pop("text", name), **kw)

        prop(col, "Shrink", slider=True)
        prop(col, "Peel Layers")
        max_depth = cage.hexmesh.report().get("max_depth")
        if max_depth is not None:
            col.label(text=f"Layers: 0-{max_depth}")
        row = col.row(heading="Cut Plane")
        prop(row, "Cut", text="")
        prop(row, "Cut Object", text="")
        col.operator("hexmesh.add_cut_plane", icon="EMPTY_SINGLE_ARROW")
        row = col.row(heading="Only Below")
        prop(row, "Quality Filter", text="")
        prop(row, "Threshold", text="")
        op = col.operator("hexmesh.select_hexes", icon="RESTRICT_SELECT_OFF")
        op.threshold = float(mod[input_identifier(mod, "Threshold")])


#: bumped by :func:`_note_geometry_updates` on every depsgraph update that changed a cage's
#: geometry; the moved-node counts below are recomputed only after such an update
_geometry_generation = [0]
_moved_cache = {}


@persistent
def _note_geometry_updates(scene, depsgraph):
    for update in depsgraph.updates:
        if not update.is_updated_geometry:
            continue
        block = getattr(update.id, "original", update.id)
        mesh = block.data if isinstance(block, bpy.types.Object) and block.type == "MESH" else block
        if isinstance(mesh, bpy.types.Mesh) and cage_format.is_cage_mesh(mesh):  # other objects: no recount
            _geometry_generation[0] += 1
            return


def moved_nodes(cage):
    """:func:`.cage.moved_node_count` of ``cage``, cached until geometry changes somewhere."""
    key = cage.data.name_full
    hit = _moved_cache.get(key)
    if hit is None or hit[0] != _geometry_generation[0]:
        if len(_moved_cache) > 16:
            _moved_cache.clear()
        hit = (_geometry_generation[0], cage_format.moved_node_count(cage.data))
        _moved_cache[key] = hit
    return hit[1]


def _fmt(value):
    return f"{value:.3f}" if isinstance(value, (int, float)) else "n/a"


classes = (VIEW3D_PT_hexmesh, VIEW3D_PT_hexmesh_result, VIEW3D_PT_hexmesh_inspect)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.app.handlers.depsgraph_update_post.append(_note_geometry_updates)


def unregister():
    if _note_geometry_updates in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(_note_geometry_updates)
    _moved_cache.clear()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
