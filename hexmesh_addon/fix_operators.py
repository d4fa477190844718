"""Operators of the fix step, for a cage edited by hand: ``hexmesh.update_quality`` (measure the
moved nodes again) and ``hexmesh.reoptimize`` (Optimise Cage: every node, the selected hexes'
or the moved ones; modal in a worker thread from the panel, synchronous from Python, like
``hexmesh.generate``). Both work from Object or Edit Mode (a cage being edited is written in
Object Mode and put back into Edit Mode) and leave the cage unchanged on an error or cancel.
"""

import contextlib

import bpy
from bpy.props import EnumProperty

from ..core.errors import CancelledError, HexMeshError
from . import api
from .operators import _active_cage, _CageOperator, _ModalJob, active_job
from .properties import settings_kwargs


@contextlib.contextmanager
def _object_mode(context, cage):
    """Object Mode for the block when ``cage`` is being edited (its mesh is only written there),
    Edit Mode again afterwards."""
    editing = cage.mode == "EDIT" and context.object is cage and bpy.ops.object.mode_set.poll()
    if editing:
        bpy.ops.object.mode_set(mode="OBJECT")
    try:
        yield
    finally:
        if editing and bpy.ops.object.mode_set.poll():
            bpy.ops.object.mode_set(mode="EDIT")


#: the scene settings the cage optimisation uses (the density ones do not apply)
_REOPTIMIZE_SETTINGS = ("quality_target", "time_budget", "max_deviation", "seed")


class HEXMESH_OT_update_quality(_CageOperator, bpy.types.Operator):
    """Measure the hex cage again after moving its nodes by hand: quality attributes, colours and report"""

    bl_idname = "hexmesh.update_quality"
    bl_label = "Update Quality"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        cage = _active_cage(context)
        try:
            with _object_mode(context, cage):
                report = api.update_cage_quality(cage)
        except (HexMeshError, ValueError) as exc:
            self.report({"ERROR"}, f"HexMesh: {exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"HexMesh: {cage.name}: min SJ {report['min_sj']:.3f}, "
                              f"{report['n_sj_below_0']} inverted of {report['n_hexes']} hexes")
        return {"FINISHED"}


class HEXMESH_OT_reoptimize(_ModalJob, _CageOperator, bpy.types.Operator):
    """Optimise the nodes of the hex cage again (after editing it by hand): boundary nodes back on the source's surface, connectivity unchanged"""

    bl_idname = "hexmesh.reoptimize"
    bl_label = "Optimise Cage"
    bl_options = {"REGISTER", "UNDO"}

    scope: EnumProperty(
        name="Nodes",
        items=(
            ("ALL", "All", "Every node of the cage"),
            ("SELECTED", "Selected", "The nodes of the hexes with a selected face, and one ring of hexes around them"),
            ("MOVED", "Moved", "The nodes moved by hand since the cage was measured, and two rings of hexes around them"),
        ),
        default="ALL",
    )

    @classmethod
    def poll(cls, context):
        if active_job() is not None:
            cls.poll_message_set("A hex mesh job is already running")
            return False
        return super().poll(context)

    def _options(self, context):
        scene_settings = settings_kwargs(context.scene.hexmesh)
        return dict({name: scene_settings[name] for name in _REOPTIMIZE_SETTINGS}, scope=self.scope)

    def execute(self, context):
        cage = _active_cage(context)
        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            with _object_mode(context, cage):
                cage, report = api.reoptimize_cage(
                    cage, depsgraph=context.evaluated_depsgraph_get(),
                    progress=lambda _stage, fraction, _msg: wm.progress_update(int(100 * fraction)),
                    **self._options(context))
        except CancelledError as exc:
            return self._fail(str(exc), "WARNING")
        except (HexMeshError, ValueError) as exc:
            return self._fail(str(exc))
        finally:
            wm.progress_end()
        self._done(cage, report)
        return {"FINISHED"}

    def invoke(self, context, event):
        cage = _active_cage(context)
        try:
            job = api.reoptimize_job(cage, depsgraph=context.evaluated_depsgraph_get(), **self._options(context))
        except (HexMeshError, ValueError) as exc:
            return self._fail(str(exc))
        self._cage_name = cage.name
        return self._start_modal(context, job, cage.name)

    def _complete(self, context, job):
        cage = bpy.data.objects.get(self._cage_name)
        if cage is None:
            return self._fail(f"the cage '{self._cage_name}' was deleted while it was optimised")
        try:
            with _object_mode(context, cage):
                report = api.finish_reoptimize(cage, job)
        except (HexMeshError, ValueError) as exc:
            return self._fail(str(exc))
        self._done(cage, report)
        return {"FINISHED"}

    def _done(self, cage, report):
        before = report["reoptimize"]["min_sj_before"]
        self.report({"INFO"}, f"HexMesh: {cage.name}: min SJ {before:.3f} -> {report['min_sj']:.3f}, "
                              f"{report['reoptimize']['n_moved']} nodes moved")
        self._report_warnings(report)


classes = (HEXMESH_OT_update_quality, HEXMESH_OT_reoptimize)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
