"""Operators: generate (modal with a worker thread, or synchronous), cancel, finish now, inspect
and export; the modal job machinery (:class:`_ModalJob`) that :mod:`.fix_operators` shares.

``hexmesh.generate``: ``invoke`` (the panel button, F3) runs the core in a worker thread with a
progress bar, status-bar text and Esc to cancel; ``execute`` (Python calls, ``--background``,
F9 redo) runs synchronously through :func:`.api.mesh_object`. Both leave the scene untouched
on errors and cancellation and report why (``self.report``: an ERROR raises RuntimeError in
Python calls). Settings not given explicitly come from ``scene.hexmesh``.
"""

import bpy
from bpy.app.handlers import persistent
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..core.errors import CancelledError, HexMeshError
from . import api
from .nodes import add_inspect_modifier, ensure_inspect_group
from .properties import copy_settings, settings_kwargs, settings_properties
from .worker import MeshingJob, cancel_all

_TIMER_SECONDS = 0.1
_active = {"job": None}


def active_job():
    """The job of the running modal Generate, or None."""
    return _active["job"]


def _redraw_views(context):
    screen = getattr(context, "screen", None)
    for area in screen.areas if screen else ():
        if area.type == "VIEW_3D":
            area.tag_redraw()


class _ModalJob:
    """The modal half of Generate and Optimise Cage: a worker job (:mod:`.worker`) polled on a
    timer, its stage and progress in the panel and the status bar, Esc to cancel, Finish Now
    while it optimises; the subclass's ``_complete(context, job)`` turns a result into scene
    data (main thread) and ``_fail`` reports."""

    def _start_modal(self, context, job, name):
        self._job = job.start()
        _active["job"] = self._job
        wm = context.window_manager
        self._timer = wm.event_timer_add(_TIMER_SECONDS, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        state = wm.hexmesh_job
        state.running, state.progress, state.stage, state.message = True, 0.0, "starting", ""
        state.source_name = name
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            self._show(context, "cancelling", job.snapshot()[1], "cancelling...")
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        stage, fraction, message = job.snapshot()
        if not job.done:
            shown = "cancelling" if job.cancel_requested else "finishing" if job.finish_requested else stage
            self._show(context, shown, fraction, message)
            return {"PASS_THROUGH"}
        outcome = self._outcome(context, job)
        if outcome == {"RUNNING_MODAL"}:  # the next job of a batch runs
            return outcome
        self._cleanup(context)
        return outcome

    def _outcome(self, context, job):
        """What a finished job gives: a warning (cancelled), an error, or ``_complete``."""
        if job.cancelled:
            return self._fail("cancelled; nothing was changed", "WARNING")
        if job.error is not None:
            if job.traceback:
                print(job.traceback)
            return self._fail(job.error)
        return self._complete(context, job)

    def _next_job(self, context, job, name):
        """Hand the running modal over to ``job`` (started here), the next of a batch."""
        self._job = job.start()
        _active["job"] = self._job
        context.window_manager.hexmesh_job.source_name = name

    def _show(self, context, stage, fraction, message):
        wm = context.window_manager
        wm.progress_update(int(100 * fraction))
        state = wm.hexmesh_job
        state.progress, state.stage, state.message = fraction, stage, message
        if context.workspace is not None:
            finish = "; Finish Now in the panel keeps the best mesh so far" if self._job.can_finish else ""
            context.workspace.status_text_set(
                f"HexMesh: {stage} {100 * fraction:.0f}%  {message}   (Esc to cancel{finish})")
        _redraw_views(context)

    def _cleanup(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        wm.hexmesh_job.running = False
        wm.hexmesh_job.progress = 0.0
        _active["job"] = None
        _redraw_views(context)

    def _fail(self, message, level="ERROR"):
        self.report({level}, f"HexMesh: {message}")
        return {"CANCELLED"}

    def _report_warnings(self, report):
        """Show the core's warnings (thin walls or gaps, solids without a core) in the UI."""
        for warning in (report or {}).get("warnings", []):
            self.report({"WARNING"}, f"HexMesh: {warning}")


class HEXMESH_OT_generate(_ModalJob, bpy.types.Operator):
    """Mesh the active object (and every other selected mesh object) with hexahedra into hex cage objects (<name>_hex)"""

    bl_idname = "hexmesh.generate"
    bl_label = "Generate Hex Mesh"
    bl_options = {"REGISTER", "UNDO"}

    __annotations__ = settings_properties(skip_save=True)

    @classmethod
    def poll(cls, context):
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode first")
            return False
        if active_job() is not None:
            cls.poll_message_set("A hex mesh is already being generated")
            return False
        return True

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "preset")
        layout.prop(self, "density_mode")
        field = {"RESOLUTION": "resolution", "CELL_SIZE": "cell_size", "TARGET_HEXES": "target_hexes"}[self.density_mode]
        layout.prop(self, field)
        for name in ("stage", "quality_target", "time_budget", "max_deviation", "max_refinement", "curvature_angle",
                     "thickness_cells", "margin_cells", "clearing", "clearance", "seed"):
            layout.prop(self, name)

    # -- shared ---------------------------------------------------------------------------------
    def _settings(self, context):
        scene_settings = getattr(context.scene, "hexmesh", None)
        if scene_settings is not None:
            copy_settings(scene_settings, self.properties, only_unset=True)
        return settings_kwargs(self)

    @staticmethod
    def _sources(context):
        """What to mesh: the active object, then every other selected mesh object, each once; a
        cage stands for its source (Generate on a cage re-meshes it) and a cage without one is
        left out unless it is the active object (which then gets the error)."""

        def source_of(obj):
            if obj is not None and obj.type == "MESH" and obj.hexmesh.is_cage and obj.hexmesh.source is not None:
                return obj.hexmesh.source
            return obj

        first = source_of(context.active_object)
        out = [first]
        for obj in getattr(context, "selected_objects", None) or ():
            other = source_of(obj)
            if other.type == "MESH" and not other.hexmesh.is_cage and all(other is not o for o in out):
                out.append(other)
        return [o for o in out if o is not None] if len(out) > 1 else out

    def _start_batch(self, sources):
        # names, not objects: an object deleted while a job runs must not leave a dead reference
        self._queue = [None if o is None else o.name for o in sources]
        self._batch = len(sources) > 1
        self._made, self._failures = [], []

    def _failed(self, name, message):
        self._failures.append((name, message))

    def _finish_batch(self, context, cancelled=False):
        """Select the cages made, report them and the failures; one object's failure is an error
        as before, in a batch a warning each (an error only when nothing was meshed)."""
        # by name: a cage deleted while the next object was meshed is simply gone
        made = [c for c in (bpy.data.objects.get(n) for n in self._made) if c is not None]
        for k, cage in enumerate(made):  # the first (the active object's) becomes active
            self._select_cage(context, cage, keep=k > 0)
        for cage in made:
            report = cage.hexmesh.report()
            self.report({"INFO"}, f"HexMesh: {cage.name}: {api.summary_line(report)}")
            self._report_warnings(report)
        level = "WARNING" if self._batch and self._made else "ERROR"
        for name, message in self._failures:
            named = not self._batch or name is None or name in message
            self.report({level}, f"HexMesh: {message}" if named else f"HexMesh: '{name}': {message}")
        if cancelled:
            self.report({"WARNING"}, "HexMesh: cancelled; " + (
                f"{len(self._made)} cages were made before" if self._made else "nothing was changed"))
        if self._batch and (self._failures or cancelled):
            self.report({"INFO"}, f"HexMesh: meshed {len(self._made)} of {len(self._made) + len(self._failures)}"
                                  f"{' before cancelling' if cancelled else ''}")
        return {"FINISHED"} if self._made else {"CANCELLED"}

    # -- synchronous ----------------------------------------------------------------------------
    def execute(self, context):
        self._start_batch(self._sources(context))
        wm = context.window_manager
        try:
            kwargs = self._settings(context)
            api.make_settings(**kwargs)
        except ValueError as exc:
            return self._fail(str(exc))
        cancelled = False
        wm.progress_begin(0, 100)
        try:
            for name in self._queue:
                source = None if name is None else bpy.data.objects.get(name)
                try:
                    cage, _ = api.mesh_object(
                        source,
                        depsgraph=context.evaluated_depsgraph_get(),
                        progress=lambda _stage, fraction, _msg: wm.progress_update(int(100 * fraction)),
                        **kwargs,
                    )
                except CancelledError:
                    cancelled = True
                    break
                except (HexMeshError, ValueError) as exc:
                    self._failed(name, str(exc))
                else:
                    self._made.append(cage.name)
        finally:
            wm.progress_end()
        return self._finish_batch(context, cancelled)

    @staticmethod
    def _select_cage(context, cage, keep=False):
        try:
            if not keep:
                for ob in context.selected_objects:
                    ob.select_set(False)
            cage.select_set(True)
            if not keep:
                context.view_layer.objects.active = cage
        except (RuntimeError, ValueError):
            pass  # the cage's collection is not in this view layer

    # -- modal ----------------------------------------------------------------------------------
    def invoke(self, context, event):
        self._start_batch(self._sources(context))
        try:
            self._settings_checked = api.make_settings(**self._settings(context))
        except ValueError as exc:
            return self._fail(str(exc))
        job = self._prepare_next(context)
        if job is None:
            return self._finish_batch(context)
        return self._start_modal(context, job, self._source_name)

    def _prepare_next(self, context):
        """The next object's job (not started), or None when none is left; an object whose
        surface cannot be read is a failure of the batch."""
        while self._queue:
            name = self._queue.pop(0)
            source = None if name is None else bpy.data.objects.get(name)
            try:
                vertices, triangles = api.surface_arrays(source, context.evaluated_depsgraph_get())
            except HexMeshError as exc:
                self._failed(name, str(exc))
                continue
            self._source_name = name
            return MeshingJob(vertices, triangles, self._settings_checked, name=name)
        return None

    def _outcome(self, context, job):
        if job.cancelled:
            return self._finish_batch(context, cancelled=True)
        if job.error is not None:
            if job.traceback:
                print(job.traceback)
            self._failed(self._source_name, job.error)
        else:
            source = bpy.data.objects.get(self._source_name)
            if source is None:
                self._failed(self._source_name, f"the source object '{self._source_name}' was deleted while meshing")
            else:
                try:
                    self._made.append(api.finish_job(source, job).name)
                except (HexMeshError, ValueError) as exc:
                    self._failed(self._source_name, str(exc))
        following = self._prepare_next(context)
        if following is not None:
            self._next_job(context, following, self._source_name)
            return {"RUNNING_MODAL"}
        return self._finish_batch(context)


class HEXMESH_OT_cancel(bpy.types.Operator):
    """Cancel the running hex meshing job"""

    bl_idname = "hexmesh.cancel"
    bl_label = "Cancel Hex Meshing"

    @classmethod
    def poll(cls, context):
        return active_job() is not None

    def execute(self, context):
        cancel_all()
        return {"FINISHED"}


class HEXMESH_OT_finish_now(bpy.types.Operator):
    """Stop optimising and keep the best hex mesh so far (it becomes the cage as usual)"""

    bl_idname = "hexmesh.finish_now"
    bl_label = "Finish Now"

    @classmethod
    def poll(cls, context):
        job = active_job()
        if job is None or not job.can_finish:
            cls.poll_message_set("Available while a hex meshing job optimises")
            return False
        return True

    def execute(self, context):
        active_job().finish()
        return {"FINISHED"}


def _active_cage(context):
    return api.cage_of(context.active_object)


class _CageOperator:
    @classmethod
    def poll(cls, context):
        if _active_cage(context) is None:
            cls.poll_message_set("The active object is not a hex cage or a meshed object")
            return False
        return True


class HEXMESH_OT_add_inspector(_CageOperator, bpy.types.Operator):
    """Add the HexMesh Inspect Geometry Nodes modifier (shrink, cut, peel, filter) to the cage"""

    bl_idname = "hexmesh.add_inspector"
    bl_label = "Add Inspector"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        group, _ = ensure_inspect_group()
        add_inspect_modifier(_active_cage(context), group)
        return {"FINISHED"}


class HEXMESH_OT_add_cut_plane(_CageOperator, bpy.types.Operator):
    """Add an Empty whose +Z arrow is the cut plane's normal and cut the cage with it"""

    bl_idname = "hexmesh.add_cut_plane"
    bl_label = "Add Cut Plane"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        empty = api.add_cut_plane(_active_cage(context))
        self.report({"INFO"}, f"HexMesh: drag or rotate '{empty.name}' to move the cut plane")
        return {"FINISHED"}


class HEXMESH_OT_select_hexes(_CageOperator, bpy.types.Operator):
    """Select the faces of every hex whose scaled Jacobian is below the threshold"""

    bl_idname = "hexmesh.select_hexes"
    bl_label = "Select Bad Hexes"
    bl_options = {"REGISTER", "UNDO"}

    threshold: FloatProperty(name="Threshold", description="Select hexes with a scaled Jacobian below this", default=0.3, min=-1.0, max=1.0)
    edit_mode: BoolProperty(name="Edit Mode", description="Enter Edit Mode (face select) to see the selection", default=True)

    def execute(self, context):
        cage = _active_cage(context)
        if context.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        count = api.select_hexes_below(cage, self.threshold)
        if self.edit_mode:
            self._edit(context, cage)
        self.report({"INFO"}, f"HexMesh: {count} hexes with scaled Jacobian below {self.threshold:g}")
        return {"FINISHED"}

    @staticmethod
    def _edit(context, cage):
        try:
            context.view_layer.objects.active = cage
            cage.select_set(True)
        except (RuntimeError, ValueError):
            return
        if bpy.ops.object.mode_set.poll():
            bpy.ops.object.mode_set(mode="EDIT")
            context.tool_settings.mesh_select_mode = (False, False, True)


class HEXMESH_OT_show_quality(bpy.types.Operator):
    """Colour the viewport by hex quality (Solid mode, colour type Attribute)"""

    bl_idname = "hexmesh.show_quality"
    bl_label = "Show Quality Colours"

    @classmethod
    def poll(cls, context):
        return context.space_data is not None and context.space_data.type == "VIEW_3D"

    def execute(self, context):
        shading = context.space_data.shading
        shading.type = "SOLID"
        shading.color_type = "VERTEX"
        return {"FINISHED"}


class HEXMESH_OT_export(_CageOperator, bpy.types.Operator, ExportHelper):
    """Export the active hex cage as a VTK or VTU hex mesh (exact connectivity, VTK node order)"""

    bl_idname = "hexmesh.export"
    bl_label = "Export Hex Mesh"

    filename_ext = ".vtu"
    filter_glob: StringProperty(default="*.vtk;*.vtu", options={"HIDDEN"})
    file_format: EnumProperty(
        name="Format",
        items=(("VTU", "VTU (XML)", "VTK XML unstructured grid"), ("VTK", "VTK (legacy)", "Legacy VTK file")),
        default="VTU",
    )
    binary: BoolProperty(name="Binary", description="Binary data (smaller, faster)", default=True)

    def check(self, context):
        self.filename_ext = ".vtu" if self.file_format == "VTU" else ".vtk"
        return super().check(context)

    def execute(self, context):
        try:
            api.export_cage(_active_cage(context), self.filepath, binary=self.binary)
        except (HexMeshError, ValueError, OSError) as exc:
            self.report({"ERROR"}, f"HexMesh: {exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"HexMesh: wrote {self.filepath}")
        return {"FINISHED"}


@persistent
def _cancel_on_load(*_args):
    """A new file drops modal handlers: stop the worker and forget the job."""
    cancel_all()
    _active["job"] = None


@persistent
def _reset_job_state(*_args):
    wm = getattr(bpy.context, "window_manager", None)
    state = getattr(wm, "hexmesh_job", None)
    if state is not None and state.running:
        state.running = False
        state.progress = 0.0


classes = (
    HEXMESH_OT_generate,
    HEXMESH_OT_cancel,
    HEXMESH_OT_finish_now,
    HEXMESH_OT_add_inspector,
    HEXMESH_OT_add_cut_plane,
    HEXMESH_OT_select_hexes,
    HEXMESH_OT_show_quality,
    HEXMESH_OT_export,
)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.app.handlers.load_pre.append(_cancel_on_load)
    bpy.app.handlers.load_post.append(_reset_job_state)


def unregister():
    cancel_all()
    _active["job"] = None
    if _cancel_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_cancel_on_load)
    if _reset_job_state in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_reset_job_state)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
