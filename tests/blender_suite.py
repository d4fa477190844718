"""Headless Blender checks of the HexMesh add-on, run in ONE process (bpy keeps global state).

    python tests/blender_suite.py [--write-docs] [--keep] [--only NAME ...]

Run by ``tests/test_blender.py``; needs the ``bpy`` package (bpy 5.0.1). Every check prints
``PASS name (seconds)`` or ``FAIL name: reason`` with a traceback; the exit code is the number
of failed checks (0 = all passed). The add-on is installed the way users do it: the extension
zip is built with Blender's bundled builder (``blender_ext.py build``, which also validates
``blender_manifest.toml``) and installed with ``bpy.ops.extensions.package_install_files`` into
a temporary user folder (``BLENDER_USER_RESOURCES`` is set before ``import bpy``, so the real
user configuration is never touched). ``--write-docs`` also renders ``docs/cage.png``.
"""

import argparse
import importlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import SURFACES  # noqa: E402  (paths only; conftest imports pytest, which is installed)

TMP = Path(tempfile.mkdtemp(prefix="hexmesh_blender_"))
os.environ["BLENDER_USER_RESOURCES"] = str(TMP / "user")

import bpy  # noqa: E402
import numpy as np  # noqa: E402

PACKAGE = "bl_ext.user_default.hexmesh"
CHECKS = []


def check(fn):
    CHECKS.append(fn)
    return fn


class CheckFailed(AssertionError):
    pass


def expect(condition, message):
    if not condition:
        raise CheckFailed(message)


def _short(value, limit=200):
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def expect_equal(a, b, what):
    if a != b:
        if isinstance(a, dict) and isinstance(b, dict):
            keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            raise CheckFailed(f"{what}: differs in {keys}: " + "; ".join(f"{k}: {_short(a.get(k))} != {_short(b.get(k))}" for k in keys))
        raise CheckFailed(f"{what}: {_short(a)} != {_short(b)}")


def expect_arrays(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or not np.array_equal(a, b):
        diff = "shapes differ" if a.shape != b.shape else f"{int(np.count_nonzero(a != b))} values differ"
        raise CheckFailed(f"{what}: {diff} ({a.shape} vs {b.shape})")


def expect_raises(fn, fragments, what):
    try:
        fn()
    except RuntimeError as exc:
        text = str(exc)
        for fragment in fragments:
            expect(fragment.lower() in text.lower(), f"{what}: error {text!r} lacks {fragment!r}")
        return text
    raise CheckFailed(f"{what}: no error raised")


# ---------------------------------------------------------------------------------------------
# setup


def bundled_script(*parts):
    """A file under Blender's bundled ``scripts`` folder (inside the bpy package)."""
    path = Path(bpy.utils.system_resource("SCRIPTS")) / Path(*parts)
    if not path.is_file():
        raise CheckFailed(f"{path} not found in the bpy package")
    return str(path)


def build_and_install():
    """Build the linux-x64 zip as ``make extension`` does and install + enable it as users do.

    ``tools/build_extension.py`` fetches the scipy wheels listed in the manifest (cached in
    ``wheels/``), runs Blender's builder with ``--split-platforms`` and its validator.
    """
    sys.path.insert(0, str(REPO / "tools"))
    import build_extension

    try:
        zip_path = build_extension.build(TMP / "dist", ["linux-x64"], log=lambda *_: None)["linux-x64"]
    except Exception as exc:  # noqa: BLE001
        raise CheckFailed(f"extension build failed: {exc}") from exc
    result = bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo="user_default", enable_on_install=True)
    expect(result == {"FINISHED"}, f"install returned {result}")
    import addon_utils

    expect(addon_utils.check(PACKAGE)[1], f"{PACKAGE} is not enabled after install")
    return zip_path


def mod(name):
    return importlib.import_module(f"{PACKAGE}.{name}")


def reset():
    bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)


def counts():
    d = bpy.data
    return {k: len(getattr(d, k)) for k in ("objects", "meshes", "materials", "node_groups", "collections")}


def mesh_snapshot(mesh):
    """Bit-exact arrays describing a mesh (positions, faces, attributes)."""
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    loops = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    starts = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    snap = {"co": co.tobytes(), "loops": loops.tobytes(), "starts": starts.tobytes(), "attrs": sorted(a.name for a in mesh.attributes)}
    snap["keys"] = sorted(mesh.keys())
    return snap


def object_snapshot(obj):
    snap = {"matrix": np.array(obj.matrix_world).tobytes(), "modifiers": [m.name for m in obj.modifiers], "keys": sorted(obj.keys())}
    if obj.type == "MESH":
        snap.update(mesh_snapshot(obj.data))
    return snap


def independent_world_triangles(obj):
    """World triangles computed here (not with the add-on's transfer code)."""
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    me.calc_loop_triangles()
    co = np.array([v.co[:] for v in me.vertices], dtype=np.float32).astype(np.float64)
    tris = np.array([t.vertices[:] for t in me.loop_triangles], dtype=np.int64).reshape(-1, 3)
    m = np.array(ev.matrix_world, dtype=np.float64)
    ev.to_mesh_clear()
    return co @ m[:3, :3].T + m[:3, 3], tris


def attribute(mesh, name):
    return mod("hexmesh_addon.transfer").get_attribute(mesh, name)


def core_result(vertices, triangles, **settings):
    core_pipeline = mod("core.pipeline")
    Surface = mod("core.surface").Surface
    Settings = mod("core.settings").Settings
    return core_pipeline.generate(Surface.from_arrays(vertices, triangles), Settings(**settings))


def compare_cage_with_core(cage, result):
    """The cage holds exactly the core's mesh: connectivity, exact points, per-hex data."""
    api = mod("hexmesh_addon.api")
    mesh = cage.data
    n_hex = result.hexes.shape[0]
    expect_equal(len(mesh.vertices), result.points.shape[0], "cage vertices vs core points")
    expect_equal(len(mesh.polygons), 6 * n_hex, "cage faces vs 6 x core hexes")
    points, hexes, cell_data = api.read_cage(cage)
    expect_arrays(hexes, result.hexes, "decoded hexes")
    expect_arrays(points, result.points, "decoded float64 points (bit-exact)")
    sj = attribute(mesh, "scaled_jacobian")
    expect_arrays(sj, np.repeat(result.cell_data["scaled_jacobian"].astype(np.float32), 6), "FACE scaled_jacobian")
    expect_arrays(cell_data["scaled_jacobian"], result.cell_data["scaled_jacobian"], "per-hex SJ (measured, float64)")
    er = mod("core.quality").edge_ratio(result.points, result.hexes).astype(np.float32)
    expect_arrays(attribute(mesh, "edge_ratio"), np.repeat(er, 6), "FACE edge_ratio")
    expect_arrays(attribute(mesh, "hex_index"), np.repeat(np.arange(n_hex), 6), "hex_index")
    if "kind" in result.cell_data:
        expect_arrays(cell_data["kind"], result.cell_data["kind"], "kind")
    if "solid" in result.cell_data:  # the input solid of every hex (final stage)
        expect_arrays(cell_data["solid"], result.cell_data["solid"], "solid")
    quads, _owner = mod("core.topology").boundary_quads(result.hexes)
    boundary = attribute(mesh, "boundary")
    expect_equal(int(boundary.sum()), quads.shape[0], "boundary faces vs core.topology.boundary_quads")
    report = cage.hexmesh.report()
    expect_equal(report["n_hexes"], n_hex, "report n_hexes")
    expect_equal(sum(report["sj_histogram"]), n_hex, "histogram total")
    expect(abs(report["min_sj"] - result.report["min_sj"]) < 1e-12, "report min_sj")


# ---------------------------------------------------------------------------------------------
# checks


@check
def registration():
    expect(hasattr(bpy.ops.hexmesh, "generate"), "hexmesh.generate is not registered")
    for op in ("generate", "cancel", "finish_now", "add_cut_plane", "select_hexes", "add_inspector", "show_quality",
               "export", "export_hex", "import_raw", "import_hex", "update_quality", "reoptimize"):
        expect(hasattr(bpy.types, "HEXMESH_OT_" + op), f"operator {op} missing")
    expect(hasattr(bpy.types, "VIEW3D_PT_hexmesh"), "panel missing")
    expect(hasattr(bpy.types.Scene, "hexmesh") and hasattr(bpy.types.Object, "hexmesh"), "properties missing")
    expect(mod("hexmesh_addon.cli_command").is_registered(), "CLI command not registered")
    expect_equal(bpy.types.HEXMESH_OT_generate.bl_options, {"REGISTER", "UNDO"}, "bl_options")
    props = bpy.ops.hexmesh.generate.get_rna_type().properties
    for name in mod("core.settings").Settings.field_names():
        if name in ("resolution", "cell_size", "target_hexes", "stage", "quality_target", "time_budget", "max_deviation",
                    "seed"):
            expect(name in props, f"operator lacks setting {name}")


@check
def uv_sphere_final_world_space():
    """A transformed UV sphere with a modifier: evaluated, world space, same as the core."""
    reset()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=24, ring_count=12, location=(1.0, -2.0, 0.5))
    src = bpy.context.active_object
    src.name = "Ball"
    src.rotation_euler = (0.3, 0.2, 0.1)
    src.scale = (1.5, 1.0, 0.8)
    sub = src.modifiers.new("Subdivision", "SUBSURF")
    sub.levels = 1
    bpy.context.view_layer.update()
    before = object_snapshot(src)
    n_base_tris = sum(len(p.vertices) - 2 for p in src.data.polygons)

    vertices, triangles = independent_world_triangles(src)
    expect(triangles.shape[0] > n_base_tris, "evaluated mesh should have more triangles than the base mesh")
    ours = mod("hexmesh_addon.transfer").world_triangles(src, bpy.context.evaluated_depsgraph_get())
    expect_arrays(ours[1], triangles, "add-on triangles")
    expect(np.allclose(ours[0], vertices, rtol=0, atol=1e-12), "add-on world vertices")

    result = bpy.ops.hexmesh.generate(stage="final", resolution=10, time_budget=5.0)
    expect_equal(result, {"FINISHED"}, "operator result")
    cage = bpy.data.objects.get("Ball_hex")
    expect(cage is not None, "no Ball_hex object")
    expect(cage.hexmesh.source == src, "cage does not link to its source")
    expect_equal(object_snapshot(src), before, "source object changed")
    core = core_result(ours[0], ours[1], stage="final", resolution=10, time_budget=5.0)
    compare_cage_with_core(cage, core)
    mesh = cage.data
    expect_equal(mesh.color_attributes.active_color_name, "quality_color", "active colour attribute")
    color = mesh.attributes["quality_color"]
    expect_equal((color.domain, color.data_type), ("CORNER", "BYTE_COLOR"), "quality_color domain/type")
    expect_equal(mesh.attributes["scaled_jacobian"].domain, "FACE", "SJ domain")
    expect_equal(mesh.attributes["scaled_jacobian_min"].domain, "POINT", "point SJ domain")
    expect(mesh.materials[0].name == "HexMesh Quality", "quality material not assigned")
    expect(cage.modifiers.get("HexMesh Inspect") is not None, "inspector modifier missing")
    expect_equal(cage.hexmesh.report()["stage"], "final", "stage")
    check_edges_like_blender(mesh)


def check_edges_like_blender(mesh):
    """The edges the add-on precomputes equal Blender's own ``calc_edges`` and fit the corners."""
    transfer = mod("hexmesh_addon.transfer")
    corner_verts, _, _ = transfer.polygon_corner_verts(mesh)
    edge_verts = attribute(mesh, ".edge_verts")
    corner_edges = attribute(mesh, ".corner_edge")
    following = np.roll(corner_verts.reshape(-1, 4), -1, axis=1).ravel()
    expect_arrays(np.sort(edge_verts[corner_edges], axis=1), np.sort(np.stack([corner_verts, following], 1), axis=1), "corner edges")
    reference = bpy.data.meshes.new("reference")
    try:
        transfer.write_polygons(reference, transfer.positions(mesh), corner_verts, 4)
        ours = np.unique(np.sort(edge_verts, axis=1), axis=0)
        theirs = np.unique(np.sort(attribute(reference, ".edge_verts"), axis=1), axis=0)
        expect_arrays(ours, theirs, "edges vs Blender calc_edges")
        expect_equal(len(mesh.edges), len(reference.edges), "edge count")
    finally:
        bpy.data.meshes.remove(reference)


@check
def bone_surface_matches_core():
    """A shared surface imported as a mesh: the cage equals the core's dual mesh of it."""
    reset()
    surface = mod("core.exchange").read_surface(str(SURFACES / "bone_tri.raw"))
    mesh = bpy.data.meshes.new("Bone")
    tris = surface.triangles.astype(np.int32)
    mesh.vertices.add(surface.vertices.shape[0])
    mesh.loops.add(tris.size)
    mesh.polygons.add(tris.shape[0])
    mesh.vertices.foreach_set("co", surface.vertices.astype(np.float32).ravel())
    mesh.loops.foreach_set("vertex_index", tris.ravel())
    mesh.polygons.foreach_set("loop_start", np.arange(0, tris.size, 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    obj = bpy.data.objects.new("Bone", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    before = object_snapshot(obj)
    expect_equal(bpy.ops.hexmesh.generate(stage="dual", resolution=10), {"FINISHED"}, "operator result")
    cage = bpy.data.objects["Bone_hex"]
    vertices, triangles = independent_world_triangles(obj)
    compare_cage_with_core(cage, core_result(vertices, triangles, stage="dual", resolution=10))
    expect_equal(object_snapshot(obj), before, "source changed")
    # depth: 0 exactly on hexes with a node on a boundary face, layers grow by one
    depth = attribute(cage.data, "depth")[::6]
    expect(depth.min() == 0 and depth.max() >= 1, f"depth range {depth.min()}..{depth.max()}")
    expect_arrays(np.unique(depth), np.arange(depth.max() + 1), "depth layers are contiguous")


@check
def save_reload_identical():
    reset()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.7)
    bpy.context.active_object.name = "Orb"
    bpy.ops.hexmesh.generate(stage="dual", resolution=8)
    cage = bpy.data.objects["Orb_hex"]
    api = mod("hexmesh_addon.api")
    points, hexes, cell_data = api.read_cage(cage)
    attrs = {a.name: (a.domain, a.data_type, attribute(cage.data, a.name).copy()) for a in cage.data.attributes if not a.name.startswith(".")}
    report_json = cage.hexmesh.report_json
    path = TMP / "cage.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    reset()
    expect("Orb_hex" not in bpy.data.objects, "reset did not clear the scene")
    bpy.ops.wm.open_mainfile(filepath=str(path))
    cage = bpy.data.objects["Orb_hex"]
    p2, h2, c2 = api.read_cage(cage)
    expect_arrays(h2, hexes, "hexes after reload")
    expect_arrays(p2.view(np.int64), points.view(np.int64), "points after reload (bits)")
    expect_equal(sorted(c2), sorted(cell_data), "cell data names")
    for name in cell_data:
        expect_arrays(c2[name], cell_data[name], f"cell data {name}")
    for name, (domain, data_type, values) in attrs.items():
        a = cage.data.attributes.get(name)
        expect(a is not None, f"attribute {name} lost")
        expect_equal((a.domain, a.data_type), (domain, data_type), f"attribute {name} type")
        expect_arrays(attribute(cage.data, name), values, f"attribute {name} values")
    expect_equal(cage.hexmesh.report_json, report_json, "report")
    expect(cage.hexmesh.source == bpy.data.objects["Orb"], "source link lost")
    expect_equal(cage.data.color_attributes.active_color_name, "quality_color", "active colour after reload")


@check
def error_paths_create_nothing():
    reset()

    def no_change(fn, fragments, what, source=None):
        before = counts()
        snap = object_snapshot(source) if source is not None else None
        message = expect_raises(fn, fragments, what)
        expect_equal(counts(), before, f"{what}: datablock counts")
        if source is not None:
            expect_equal(object_snapshot(source), snap, f"{what}: source changed")
        return message

    no_change(lambda: bpy.ops.hexmesh.generate(stage="dual"), ["no active object"], "no active object")

    bpy.ops.object.empty_add()
    empty = bpy.context.active_object
    no_change(lambda: bpy.ops.hexmesh.generate(stage="dual"), ["'Empty'", "needs a mesh"], "empty object", empty)
    bpy.ops.object.camera_add()
    no_change(lambda: bpy.ops.hexmesh.generate(stage="dual"), ["camera", "needs a mesh"], "camera", bpy.context.active_object)

    bpy.ops.mesh.primitive_grid_add()
    grid = bpy.context.active_object
    no_change(lambda: bpy.ops.hexmesh.generate(stage="dual", resolution=8), ["open"], "open mesh", grid)

    bpy.ops.mesh.primitive_uv_sphere_add()
    holed = bpy.context.active_object
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    bpy.ops.object.mode_set(mode="OBJECT")
    holed.data.polygons[5].select = True
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.delete(type="FACE")
    bpy.ops.object.mode_set(mode="OBJECT")
    no_change(lambda: bpy.ops.hexmesh.generate(stage="dual", resolution=8), ["open"], "sphere with a hole", holed)

    empty_mesh = bpy.data.objects.new("Nothing", bpy.data.meshes.new("Nothing"))
    bpy.context.scene.collection.objects.link(empty_mesh)
    bpy.context.view_layer.objects.active = empty_mesh
    no_change(lambda: bpy.ops.hexmesh.generate(stage="dual"), ["no faces"], "empty mesh", empty_mesh)

    api = mod("hexmesh_addon.api")
    try:
        api.make_settings(resolution=10, bogus=3)
    except ValueError as exc:
        expect("bogus" in str(exc), f"unknown setting message {exc}")
    else:
        raise CheckFailed("unknown setting accepted")
    # Generate on a cage re-meshes its source; a cage without source is no valid input
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    bpy.ops.hexmesh.generate(stage="dual", resolution=6)
    cage = bpy.context.active_object
    expect(cage.hexmesh.is_cage and cage.name == cube.name + "_hex", "active object after generate should be the cage")
    before = counts()
    bpy.ops.hexmesh.generate(stage="dual", resolution=7)
    expect_equal(counts(), before, "re-meshing from the cage adds nothing")
    expect_equal(cage.hexmesh.report()["settings"]["resolution"], 7.0, "re-meshed from the cage")
    bpy.data.objects.remove(cube)
    bpy.context.view_layer.objects.active = cage
    no_change(lambda: bpy.ops.hexmesh.generate(stage="dual"), ["hex cage"], "cage without source", cage)


@check
def cancellation_and_worker():
    reset()
    worker = mod("hexmesh_addon.worker")
    Settings = mod("core.settings").Settings
    samples = mod("core.samples")
    v, t = samples.icosphere(1.0, 3)
    settings = Settings(stage="dual", resolution=30)

    job = worker.MeshingJob(v, t, settings, name="ico")
    job.cancel()
    job.start()
    expect(job.wait(60), "cancelled job did not stop")
    expect(job.cancelled and job.result is None and job.error is None, "job not cancelled cleanly")

    seen = []

    def cancel_after_octree():
        return "octree" in seen

    job = worker.MeshingJob(v, t, settings, progress=lambda s, f, m: seen.append(s), cancel=cancel_after_octree).run()
    expect(job.cancelled and job.result is None, "job not cancelled after the octree stage")
    expect("dual" not in seen, f"job kept going after cancel: {seen}")
    fractions = []
    job = worker.MeshingJob(v, t, Settings(stage="dual", resolution=8), progress=lambda s, f, m: fractions.append(f)).start()
    expect(job.wait(60) and job.result is not None and job.arrays is not None, f"threaded job failed: {job.error}")
    expect(fractions == sorted(fractions) and fractions[-1] == 1.0, "progress is not monotone up to 1")
    expect(not worker.running_jobs(), "finished job still registered")
    events = []  # a final run with a fit refinement: the bar moves on through the attempts
    job = worker.MeshingJob(v, t, Settings(resolution=8, time_budget=5.0, max_deviation=0.001),
                            progress=lambda s, f, m: events.append((s, f))).run()
    expect(job.result is not None, f"final job failed: {job.error}")
    fit = [f for s, f in events if s == "fit"]
    expect(fit and max(fit) > max(f for s, f in events if s == "optimise"), f"the bar stands still during the fit: {fit}")
    expect([f for _, f in events] == sorted(f for _, f in events), "final progress is not monotone")

    job = worker.MeshingJob(v, t[:-1], settings).run()
    expect(job.error is not None and "open" in job.error.lower(), f"open surface error: {job.error}")

    before = counts()
    bpy.ops.mesh.primitive_uv_sphere_add()
    src = bpy.context.active_object
    before = counts()
    api = mod("hexmesh_addon.api")
    CancelledError = mod("core.errors").CancelledError
    try:
        api.mesh_object(src, stage="dual", resolution=8, cancel=lambda: True)
    except CancelledError:
        pass
    else:
        raise CheckFailed("api.mesh_object ignored cancel")
    expect_equal(counts(), before, "cancelled run created data")


@check
def finish_now_keeps_the_best_mesh():
    """Finish Now on a running job: the operator is offered only while the job optimises; the
    job then ends with the best mesh so far, which becomes a cage like any other."""
    reset()
    worker = mod("hexmesh_addon.worker")
    operators = mod("hexmesh_addon.operators")
    api = mod("hexmesh_addon.api")
    Settings = mod("core.settings").Settings
    v, t = mod("core.samples").blob()
    mesh = bpy.data.meshes.new("blob")
    mesh.from_pydata(v.tolist(), [], t.tolist())
    src = bpy.data.objects.new("blob", mesh)
    bpy.context.collection.objects.link(src)
    expect(not bpy.ops.hexmesh.finish_now.poll(), "Finish Now offered without a job")
    job = worker.MeshingJob(v, t, Settings(resolution=20, quality_target=0.99), name="blob").start()
    operators._active["job"] = job
    try:
        stages = []
        deadline = time.time() + 120
        while not job.can_finish and not job.done and time.time() < deadline:
            stages.append(job.snapshot()[0])
            if stages[-1] in ("check", "sizing", "octree", "dual"):
                expect(not bpy.ops.hexmesh.finish_now.poll(), f"Finish Now offered during {stages[-1]}")
            time.sleep(0.05)
        expect(job.can_finish, f"the job never reached its optimisation: {job.error} {stages[-5:]}")
        expect(bpy.ops.hexmesh.finish_now.poll(), "Finish Now not offered while optimising")
        expect_equal(bpy.ops.hexmesh.finish_now(), {"FINISHED"}, "finish_now")
        expect(job.finish_requested and not job.can_finish, "finish not requested")
        expect(job.wait(120), "the finished job did not end")
    finally:
        operators._active["job"] = None
        job.cancel()
    expect(job.result is not None and not job.cancelled, f"finish gave no result: {job.error}")
    report = job.result.report
    expect(report["final"]["finished_early"] is True, "report does not say finished early")
    expect(report["min_sj"] > 0 and report["final"]["work_seconds"] < 120, f"min SJ {report['min_sj']}")
    cage = api.finish_job(src, job)
    expect(cage.hexmesh.report()["final"]["finished_early"] is True, "cage report lost finished_early")
    expect(len(cage.data.polygons) > 0, "finished cage is empty")
    bpy.context.view_layer.objects.active = cage
    labels = panel_labels(drawn(bpy.types.VIEW3D_PT_hexmesh_result))
    expect(any(t.startswith("Finished early on request") for t in labels), f"no finished-early line: {labels}")
    cage, report = api.mesh_object(src, resolution=20, quality_target=0.99, finish=lambda: True)
    expect(report["final"]["finished_early"] and report["final"]["optimisation"]["stop_reason"] == "finished on request",
           f"api.mesh_object ignored finish: {report['final']['optimisation']['stop_reason']}")
    expect(report["min_sj"] > 0, f"finished at once, yet inverted: {report['min_sj']}")


def _selected_primitives(*kinds):
    """A new scene with one primitive per kind (``bpy.ops.mesh.primitive_<kind>_add``) 3 units
    apart, all selected, the first active; returns the objects."""
    reset()
    objects = []
    for k, kind in enumerate(kinds):
        getattr(bpy.ops.mesh, f"primitive_{kind}_add")(location=(3 * k, 0, 0))
        objects.append(bpy.context.active_object)
    for obj in objects:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]
    return objects


@check
def generate_meshes_every_selected_object():
    """Generate with several objects selected meshes each (the active one first); one that fails
    is a warning and changes nothing, the others still get their cages; a cage stands for its
    source; nothing meshable at all is an error naming each."""
    first, second, grid = _selected_primitives("uv_sphere", "uv_sphere", "grid")
    grid_snapshot = object_snapshot(grid)
    expect_equal(bpy.ops.hexmesh.generate(stage="dual", resolution=6), {"FINISHED"}, "batch generate")
    cages = sorted(o.name for o in bpy.data.objects if o.hexmesh.is_cage)
    expect_equal(cages, ["Sphere.001_hex", "Sphere_hex"], "a cage per meshable object")
    expect_equal(object_snapshot(grid), grid_snapshot, "the open grid is unchanged")
    expect(bpy.context.active_object.name == "Sphere_hex", "the active object's cage is active")
    expect(all(bpy.data.objects[n].select_get() for n in cages), "every cage made is selected")
    before = counts()
    for obj in bpy.data.objects:
        obj.select_set(obj.name in ("Sphere_hex", "Sphere"))  # a cage and its own source: once
    bpy.context.view_layer.objects.active = bpy.data.objects["Sphere_hex"]
    expect_equal(bpy.ops.hexmesh.generate(stage="dual", resolution=7), {"FINISHED"}, "cage + source")
    expect_equal(counts(), before, "re-meshed once, in place")
    expect_equal(bpy.data.objects["Sphere_hex"].hexmesh.report()["settings"]["resolution"], 7.0, "re-meshed")
    bpy.ops.mesh.primitive_grid_add(location=(9, 0, 0))
    other_grid = bpy.context.active_object
    grid.select_set(True)
    before = counts()
    text = expect_raises(lambda: bpy.ops.hexmesh.generate(stage="dual", resolution=6), ["open"], "two open grids")
    expect(grid.name in text and other_grid.name in text, f"each failure named: {text}")
    expect_equal(counts(), before, "nothing meshable: nothing made")


class _FakeOperator:
    """Stands in for an operator instance (Blender makes those only inside an operator call):
    the operator class's methods bound to this object, ``report`` recorded. Lets the modal
    path's steps run headless, where there is no window for the timer."""

    def __init__(self, cls):
        self._cls = cls
        self.reports = []

    def report(self, level, text):
        self.reports.append((sorted(level)[0], text))

    def __getattr__(self, name):
        import inspect

        raw = inspect.getattr_static(self._cls, name)
        if isinstance(raw, staticmethod):
            return raw.__func__
        if isinstance(raw, classmethod):
            return raw.__func__.__get__(self._cls)
        value = getattr(self._cls, name)
        return value.__get__(self) if inspect.isfunction(value) else value


@check
def generate_batch_modal_steps():
    """The modal Generate's steps on several objects, as its timer would run them: each job's
    outcome starts the next object's job; a failing object is a warning; the cages are made."""
    operators = mod("hexmesh_addon.operators")
    first, grid, last = _selected_primitives("uv_sphere", "grid", "uv_sphere")
    op = _FakeOperator(operators.HEXMESH_OT_generate)
    op._start_batch(op._sources(bpy.context))
    expect_equal(op._queue, [first.name, grid.name, last.name], "batch order: the active object first")
    op._settings_checked = mod("core.settings").Settings(stage="dual", resolution=6)
    job = op._prepare_next(bpy.context).start()
    outcomes, names = [], [op._source_name]
    while True:
        expect(job.wait(120), "a batch job did not end")
        outcome = op._outcome(bpy.context, job)
        outcomes.append(outcome)
        if outcome != {"RUNNING_MODAL"}:
            break
        expect(op._job is not job and operators.active_job() is op._job, "the next job is the active one")
        job = op._job
        names.append(op._source_name)
    operators._active["job"] = None
    expect_equal(names, [first.name, grid.name, last.name], "a job per object (the open grid's fails in its thread)")
    expect_equal(outcomes, [{"RUNNING_MODAL"}, {"RUNNING_MODAL"}, {"FINISHED"}], "outcomes")
    expect(bpy.data.objects.get(first.name + "_hex") and bpy.data.objects.get(last.name + "_hex"), "both cages")
    warnings = [text for level, text in op.reports if level == "WARNING"]
    expect(any(grid.name in w and "open" in w for w in warnings), f"the grid's failure is a warning: {op.reports}")
    expect(bpy.context.active_object.name == first.name + "_hex", "the first cage is active")


@check
def settings_presets_and_replace():
    reset()
    bpy.ops.mesh.primitive_uv_sphere_add()
    src = bpy.context.active_object
    scene_settings = bpy.context.scene.hexmesh
    scene_settings.stage = "dual"
    scene_settings.resolution = 7
    expect_equal(scene_settings.preset, "CUSTOM", "preset after editing resolution")
    bpy.ops.hexmesh.generate()
    cage = bpy.data.objects[src.name + "_hex"]
    expect_equal(cage.hexmesh.report()["settings"]["resolution"], 7.0, "scene settings used")
    before = counts()
    bpy.context.view_layer.objects.active = src
    bpy.ops.hexmesh.generate(preset="COARSE")
    expect_equal(cage.hexmesh.report()["settings"]["resolution"], 20.0, "COARSE preset")
    expect_equal(counts(), before, "regenerating must replace the cage, not add one")
    bpy.context.view_layer.objects.active = src
    bpy.ops.hexmesh.generate(preset="FINE", resolution=9)
    expect_equal(cage.hexmesh.report()["settings"]["resolution"], 9.0, "explicit resolution beats preset")
    scene_settings.preset = "FINE"
    expect_equal((scene_settings.density_mode, scene_settings.resolution), ("RESOLUTION", 80.0), "FINE preset on the scene")
    scene_settings.preset = "TARGET"
    expect_equal(scene_settings.density_mode, "TARGET_HEXES", "match-N preset")
    cage2, report = mod("hexmesh_addon.api").mesh_object(src, stage="dual", resolution=6, replace=False)
    expect(cage2 != cage and cage2.name.startswith(src.name + "_hex."), f"replace=False made {cage2.name}")
    expect_equal(report["n_hexes"], len(cage2.data.polygons) // 6, "api report")


@check
def inspector_nodes():
    """Peel, quality filter, cut plane and shrink on the evaluated cage."""
    reset()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0)
    bpy.ops.hexmesh.generate(stage="dual", resolution=10)
    cage = bpy.context.active_object
    nodes = mod("hexmesh_addon.nodes")
    modifier = nodes.inspect_modifier(cage)
    mesh = cage.data
    depth = attribute(mesh, "depth")[::6]
    sj = attribute(mesh, "scaled_jacobian")[::6]
    centers = attribute(mesh, "hex_center")[::6].astype(np.float64)

    def evaluated():
        dg = bpy.context.evaluated_depsgraph_get()
        ev = cage.evaluated_get(dg)
        me = ev.to_mesh()
        n_faces, n_verts = len(me.polygons), len(me.vertices)
        has_color = me.color_attributes.get("quality_color") is not None
        ev.to_mesh_clear()
        return n_faces, n_verts, has_color

    expect_equal(evaluated()[0], len(mesh.polygons), "neutral inspector keeps every face")
    nodes.set_input(modifier, "Peel Layers", 2)
    expect_equal(evaluated()[0], 6 * int(np.count_nonzero(depth >= 2)), "peel 2 layers")
    nodes.set_input(modifier, "Peel Layers", 0)
    nodes.set_input(modifier, "Quality Filter", True)
    nodes.set_input(modifier, "Threshold", 0.8)
    expect_equal(evaluated()[0], 6 * int(np.count_nonzero(sj < np.float32(0.8))), "quality filter")
    nodes.set_input(modifier, "Quality Filter", False)

    empty = mod("hexmesh_addon.api").add_cut_plane(cage)
    empty.location = (0.1, 0.0, 0.2)
    empty.rotation_euler = (0.4, 0.0, 0.0)
    bpy.context.view_layer.update()
    normal = np.array(empty.matrix_world.to_3x3() @ __import__("mathutils").Vector((0, 0, 1)))
    side = (centers - np.array(empty.location)) @ normal
    n_faces, _, has_color = evaluated()
    kept = 6 * int(np.count_nonzero(side <= 0))
    expect(abs(n_faces - kept) <= 6 * int(np.count_nonzero(np.abs(side) < 1e-5)), f"cut plane kept {n_faces}, expected {kept}")
    expect(has_color, "quality colours lost through the inspector")
    nodes.set_input(modifier, "Cut", False)
    nodes.set_input(modifier, "Shrink", 0.5)
    n_faces, n_verts, _ = evaluated()
    expect_equal((n_faces, n_verts), (len(mesh.polygons), 4 * len(mesh.polygons)), "shrink splits every face")
    nodes.set_input(modifier, "Shrink", 0.0)

    api = mod("hexmesh_addon.api")
    count = api.select_hexes_below(cage, 0.5)
    expect_equal(count, int(np.count_nonzero(sj < np.float32(0.5))), "selected hexes")
    selected = np.empty(len(mesh.polygons), bool)
    mesh.polygons.foreach_get("select", selected)
    expect_arrays(selected, np.repeat(sj < np.float32(0.5), 6), "face selection")
    expect_equal(bpy.ops.hexmesh.select_hexes(threshold=0.6, edit_mode=True), {"FINISHED"}, "select operator")
    expect_equal(bpy.context.mode, "EDIT_MESH", "select operator enters edit mode")
    bpy.ops.object.mode_set(mode="OBJECT")
    expect_equal(len(mesh.polygons), 6 * len(sj), "edit mode kept the duplicate faces")
    api.read_cage(cage)


@check
def export_exact():
    reset()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=2.0, location=(0.5, 0.0, 0.0))
    src = bpy.context.active_object
    bpy.ops.hexmesh.generate(stage="dual", resolution=8)
    cage = bpy.context.active_object
    vertices, triangles = independent_world_triangles(src)
    core = core_result(vertices, triangles, stage="dual", resolution=8)
    vtk = mod("core.exchange.vtk")
    vtu = mod("core.exchange.vtu")
    for name, reader in (("cage.vtk", vtk.read_vtk), ("cage.vtu", vtu.read_vtu)):
        path = str(TMP / name)
        expect_equal(bpy.ops.hexmesh.export(filepath=path), {"FINISHED"}, f"export {name}")
        data = reader(path)
        points, hexes = (data[0], data[1]) if isinstance(data, tuple) else (data.points, data.hexes)
        expect_arrays(hexes, core.hexes, f"{name} hexes")
        expect_arrays(points, core.points, f"{name} points")


def _shaken_cage(resolution=10):
    """A final-stage cage of the blob sample (source object 'Blob') and the cage object."""
    reset()
    v, t = mod("core.samples").blob()
    mesh = bpy.data.meshes.new("Blob")
    mesh.from_pydata(v.tolist(), [], t.tolist())
    src = bpy.data.objects.new("Blob", mesh)
    bpy.context.collection.objects.link(src)
    bpy.context.view_layer.objects.active = src
    expect_equal(bpy.ops.hexmesh.generate(resolution=resolution, time_budget=4.0), {"FINISHED"}, "generate")
    return src, bpy.data.objects["Blob_hex"]


def _move_nodes(cage, seed=3, scale=0.015, nodes=None):
    """Move cage nodes as a user would (float32 positions only); returns the new positions."""
    transfer = mod("hexmesh_addon.transfer")
    co = transfer.positions(cage.data).astype(np.float64)
    rng = np.random.default_rng(seed)
    step = rng.normal(scale=scale * np.linalg.norm(co.max(0) - co.min(0)), size=co.shape)
    if nodes is not None:
        step[~nodes] = 0.0
    moved = (co + step).astype(np.float32)
    cage.data.attributes["position"].data.foreach_set("vector", moved.ravel())
    cage.data.update()
    return moved.astype(np.float64)


@check
def edited_cage_is_measured_again():
    """Nodes moved by hand: read_cage / export carry the quality of the moved nodes (never the
    stored, stale one), Update Quality rewrites the attributes and the report (also from Edit
    Mode), a mirroring transform exports positively oriented hexes."""
    src, cage = _shaken_cage()
    api = mod("hexmesh_addon.api")
    quality = mod("core.quality")
    old_report = cage.hexmesh.report()
    moved = _move_nodes(cage)
    _, hexes, cell_data = api.read_cage(cage)
    sj = quality.scaled_jacobian(moved, hexes)
    expect(sj.min() < 0 < old_report["min_sj"], f"the shake should invert hexes: {sj.min()}")
    expect_arrays(cell_data["scaled_jacobian"], sj, "read_cage SJ of the moved nodes")
    expect_arrays(cell_data["edge_ratio"], quality.edge_ratio(moved, hexes), "read_cage edge ratio")
    stale = attribute(cage.data, "scaled_jacobian")
    expect(stale.min() > 0, "the stored attribute is stale until Update Quality")
    path = str(TMP / "edited.vtu")
    expect_equal(bpy.ops.hexmesh.export(filepath=path), {"FINISHED"}, "export of the edited cage")
    p2, h2, cd2 = mod("core.exchange.hexmesh_formats").read_hex_mesh(path)
    expect_arrays(p2, moved, "exported moved nodes")
    expect(np.allclose(cd2["scaled_jacobian"], sj), "the exported SJ is the moved mesh's")

    bpy.context.view_layer.objects.active = cage
    cage_format = mod("hexmesh_addon.cage")
    expect_equal(cage_format.moved_node_count(cage.data), len(moved), "every node moved")

    def quality_labels():
        bpy.context.view_layer.update()  # runs the depsgraph handlers, as a redraw would follow
        return panel_labels(drawn(bpy.types.VIEW3D_PT_hexmesh_result))

    expect(f"{len(moved):,} nodes moved since measured: press Update Quality" in quality_labels(),
           "the panel says the quality is stale")
    expect_equal(bpy.ops.hexmesh.update_quality(), {"FINISHED"}, "update_quality")
    expect_equal(cage_format.moved_node_count(cage.data), 0, "measured positions stored")
    labels = quality_labels()
    expect(not any("moved since measured" in t for t in labels) and "Measured again after editing by hand" in labels,
           f"panel after Update Quality: {labels}")
    expect_arrays(api.read_cage(cage)[0], moved, "Update Quality kept the moved positions")
    face_hex = attribute(cage.data, "hex_index")
    expect_arrays(attribute(cage.data, "scaled_jacobian"), sj.astype(np.float32)[face_hex], "FACE SJ updated")
    expect_arrays(attribute(cage.data, "edge_ratio"),
                  quality.edge_ratio(moved, hexes).astype(np.float32)[face_hex], "FACE edge ratio updated")
    analysis = mod("hexmesh_addon.analysis")
    expect_arrays(attribute(cage.data, "scaled_jacobian_min"), analysis.point_min(hexes, sj, len(moved)),
                  "POINT SJ min updated")
    expect_arrays(attribute(cage.data, "hex_center"),
                  analysis.hex_centers(moved, hexes).astype(np.float32)[face_hex], "hex centres updated")
    colors = attribute(cage.data, "quality_color")
    expect_equal(colors.shape[0], 24 * len(hexes), "a colour per corner")
    report = cage.hexmesh.report()
    expect(report["edited"] is True and report["min_sj"] == float(sj.min()), f"report min SJ {report['min_sj']}")
    expect_equal(report["n_sj_below_0"], int(np.count_nonzero(sj < 0)), "report inverted count")
    expect_equal(sum(report["sj_histogram"]), len(hexes), "histogram total")
    expect(report["final"]["deviation"]["max"] > old_report["final"]["deviation"]["max"],
           "the deviation is measured again")
    expect_equal(report["settings"], old_report["settings"], "the rest of the report kept")

    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.transform.translate(value=(0.0, 0.0, 0.25))
    expect_equal(bpy.ops.hexmesh.update_quality(), {"FINISHED"}, "update_quality in Edit Mode")
    expect_equal(bpy.context.mode, "EDIT_MESH", "back in Edit Mode")
    bpy.ops.object.mode_set(mode="OBJECT")
    centres = attribute(cage.data, "hex_center")
    expect(abs(float(centres[:, 2].mean()) - float(analysis.hex_centers(moved, hexes)[:, 2].mean()) - 0.25) < 1e-4,
           "Update Quality in Edit Mode saw the Edit Mode move")

    cage.scale = (-1.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    points, hexes_m, cell_data = api.read_cage(cage)
    expect(np.count_nonzero(cell_data["scaled_jacobian"] > 0) == np.count_nonzero(sj > 0),
           "a mirrored cage reads positively oriented hexes")
    expect_arrays(hexes_m, hexes[:, [4, 5, 6, 7, 0, 1, 2, 3]], "mirrored node order")


@check
def optimise_cage_after_editing():
    """Optimise Cage: the moved cage becomes valid again with its boundary on the source's
    surface and its connectivity unchanged; Selected Only moves only the selected hexes' nodes
    and one ring; errors and cancelling leave the cage as it was; the threaded job works."""
    src, cage = _shaken_cage()
    api = mod("hexmesh_addon.api")
    quality = mod("core.quality")
    topology = mod("core.topology")
    _, hexes0, _ = api.read_cage(cage)
    moved = _move_nodes(cage)
    bpy.context.view_layer.objects.active = cage
    expect_equal(bpy.ops.hexmesh.reoptimize(), {"FINISHED"}, "reoptimize")
    points, hexes, cell_data = api.read_cage(cage)
    expect_arrays(hexes, hexes0, "connectivity unchanged")
    sj = quality.scaled_jacobian(points, hexes)
    expect(sj.min() > 0.3, f"optimised cage min SJ {sj.min()}")
    face_hex = attribute(cage.data, "hex_index")
    expect_arrays(attribute(cage.data, "scaled_jacobian"), sj.astype(np.float32)[face_hex], "attributes rewritten")
    report = cage.hexmesh.report()
    expect(report["reoptimize"]["min_sj_before"] < 0 and report["min_sj"] == float(sj.min()), "report")
    expect(report["edited"] is False and report["reoptimize"]["n_moved"] > 0, "report flags")
    vertices, triangles = independent_world_triangles(src)
    distance = mod("core.distance").TriangleSurfaceDistance(vertices, triangles)
    boundary = np.unique(topology.boundary_quads(hexes)[0])
    expect(distance.closest_points(points[boundary])[0].max() < 1e-6, "boundary nodes back on the surface")
    expect(not np.array_equal(points, moved), "nodes moved")
    log = drawn(bpy.types.VIEW3D_PT_hexmesh_result)
    labels = panel_labels(log)
    expect(any(t.startswith("Optimised again: min SJ -") for t in labels), f"no optimised-again line: {labels}")
    ops = [c[1][0] for c in log if c[0] == "operator"]
    expect("hexmesh.update_quality" in ops and ops.count("hexmesh.reoptimize") == 3, f"panel buttons {ops}")

    # Selected Only: the nodes of the selected hexes and one ring move, nothing else
    for polygon in cage.data.polygons:
        polygon.select = False
    picked = np.flatnonzero(face_hex < 5)
    for k in picked:
        cage.data.polygons[int(k)].select = True
    nodes = api.selected_nodes(cage)
    expect_arrays(nodes, topology.grown_by_hex_rings(np.isin(np.arange(len(points)), hexes[:5].ravel()), hexes, 1),
                  "selected nodes")
    _move_nodes(cage, seed=9, scale=0.005, nodes=nodes)
    before, _, _ = api.read_cage(cage)  # the exact doubles where not moved
    expect_equal(bpy.ops.hexmesh.reoptimize(scope="SELECTED"), {"FINISHED"}, "reoptimize selected")
    after, _, _ = api.read_cage(cage)
    expect_arrays(after[~nodes], before[~nodes], "unselected nodes stay")

    def unchanged(fn, fragments, what):
        snap = object_snapshot(cage)
        text = expect_raises(fn, fragments, what)
        expect_equal(object_snapshot(cage), snap, f"{what}: cage changed")
        return text

    # Moved: the nodes moved by hand and two rings move, nothing else
    cage_format = mod("hexmesh_addon.cage")
    unchanged(lambda: bpy.ops.hexmesh.reoptimize(scope="MOVED"), ["no node", "was moved"], "nothing moved")
    picked_nodes = np.zeros(len(points), bool)
    picked_nodes[hexes[7]] = True
    _move_nodes(cage, seed=10, scale=0.01, nodes=picked_nodes)
    expect_arrays(cage_format.moved_nodes(cage.data), picked_nodes, "moved nodes found")
    region = topology.grown_by_hex_rings(picked_nodes, hexes, 2)
    expect_arrays(api.moved_nodes(cage), region, "moved nodes and two rings")
    before, _, _ = api.read_cage(cage)
    expect_equal(bpy.ops.hexmesh.reoptimize(scope="MOVED"), {"FINISHED"}, "reoptimize moved")
    after, _, _ = api.read_cage(cage)
    expect_arrays(after[~region], before[~region], "nodes away from the moved ones stay")
    expect(quality.scaled_jacobian(after, hexes).min() > 0, "the moved region is valid")

    for polygon in cage.data.polygons:
        polygon.select = False
    unchanged(lambda: bpy.ops.hexmesh.reoptimize(scope="SELECTED"), ["no face", "is selected"], "nothing selected")
    CancelledError = mod("core.errors").CancelledError
    snap = object_snapshot(cage)
    try:
        api.reoptimize_cage(cage, cancel=lambda: True)
    except CancelledError:
        pass
    else:
        raise CheckFailed("cancel ignored")
    expect_equal(object_snapshot(cage), snap, "cancelled: cage changed")

    _move_nodes(cage, seed=11, scale=0.01)
    job = api.reoptimize_job(cage, time_budget=2.0).start()  # the modal operator's thread and outcome
    expect(job.wait(120) and job.result is not None, f"threaded job: {job.error}")
    op = _FakeOperator(mod("hexmesh_addon.fix_operators").HEXMESH_OT_reoptimize)
    op._cage_name = cage.name
    expect_equal(op._outcome(bpy.context, job), {"FINISHED"}, "modal outcome")
    expect(any(level == "INFO" and "nodes moved" in text for level, text in op.reports), f"reports {op.reports}")
    expect(cage.hexmesh.report()["reoptimize"]["optimisation"]["seconds"] <= 2.5, "budget of the threaded job")
    expect(quality.scaled_jacobian(api.read_cage(cage)[0], hexes).min() > 0, "the modal result is written")

    src_mesh = src.data
    src_mesh.polygons[0].select = True
    bpy.context.view_layer.objects.active = src
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    bpy.ops.object.mode_set(mode="OBJECT")
    src_mesh.polygons[0].select = True
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.delete(type="FACE")
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.objects.active = cage
    unchanged(lambda: bpy.ops.hexmesh.reoptimize(), ["open"], "open source surface")
    bpy.data.objects.remove(src)  # no source (as an imported cage): its own boundary is the surface
    bpy.context.view_layer.objects.active = cage
    before, _, _ = api.read_cage(cage)
    _move_nodes(cage, seed=4, scale=0.01, nodes=~np.isin(np.arange(len(before)), boundary))
    expect_equal(bpy.ops.hexmesh.reoptimize(), {"FINISHED"}, "reoptimize without a source")
    after, _, _ = api.read_cage(cage)
    report = cage.hexmesh.report()
    expect_equal(report["reoptimize"]["surface"], "own boundary", "surface used")
    expect(quality.scaled_jacobian(after, hexes).min() > 0.3, "no-source cage optimised")
    own = mod("core.existing_mesh").boundary_surface(before, hexes)
    own_distance = mod("core.distance").TriangleSurfaceDistance(own.vertices, own.triangles)
    expect(own_distance.closest_points(after[boundary])[0].max() < 1e-6, "boundary kept on its own shape")


def _lsdyna_counts(path):
    """(nodes, solids) of an LS-DYNA keyword file (meshio has no reader for it)."""
    counts_by_section, section = {"*NODE": 0, "*ELEMENT_SOLID": 0}, None
    for line in Path(path).read_text().splitlines():
        if line.startswith("*"):
            section = line.strip().upper()
        elif section in counts_by_section and line.strip() and not line.startswith("$"):
            counts_by_section[section] += 1
    return counts_by_section["*NODE"], counts_by_section["*ELEMENT_SOLID"]


def _gmsh22_counts(path):
    """(nodes, hexes) of an ASCII MSH 2.2 file (meshio 5.3 rejects its mixed hex/quad cell data)."""
    lines = Path(path).read_text().splitlines()
    nodes = int(lines[lines.index("$Nodes") + 1])
    start = lines.index("$Elements") + 2
    n_elements = int(lines[start - 1])
    n_hex = sum(1 for line in lines[start:start + n_elements] if line.split()[1] == "5")
    return nodes, n_hex


def _meshio_counts(path, file_format=None):
    import meshio

    mesh = meshio.read(path, file_format=file_format)
    n_hex = sum(len(block.data) for block in mesh.cells if block.type == "hexahedron")
    return len(mesh.points), n_hex


def _generated_cage(name="Ball", resolution=8):
    reset()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.5, location=(0.25, -0.5, 0.0))
    src = bpy.context.active_object
    src.name = name
    expect_equal(bpy.ops.hexmesh.generate(stage="dual", resolution=resolution), {"FINISHED"}, "generate")
    return src, bpy.data.objects[name + "_hex"]


def _expect_file_matches(path, name, points, hexes):
    """A written hex mesh holds ``points`` / ``hexes``: read back exactly, or counted with meshio."""
    formats = mod("core.exchange.hexmesh_formats")
    spec = formats.hex_format_options(name)
    if spec["readable"]:
        p2, h2, _cd = formats.read_hex_mesh(path)
        expect_arrays(h2, hexes, f"{name}: hexes read back")
        expect(p2.shape == points.shape and np.allclose(p2, points, rtol=1e-12, atol=1e-12), f"{name}: points read back")
        return
    if name == "lsdyna":
        got = _lsdyna_counts(path)
    elif name == "gmsh" and Path(path).read_bytes()[:40].split()[1:2] == [b"2.2"]:
        got = _gmsh22_counts(path)
    else:
        got = _meshio_counts(path, {"nastran": "nastran", "exodus": "exodus", "gmsh": "gmsh", "abaqus": "abaqus"}.get(name))
    expect_equal(got, (points.shape[0], hexes.shape[0]), f"{name}: (nodes, hexes) parsed from {Path(path).name}")


@check
def export_hex_every_format():
    """File > Export > Hex Mesh: every available format (and the main options) reads back."""
    formats = mod("core.exchange.hexmesh_formats")
    src, cage = _generated_cage()
    api = mod("hexmesh_addon.api")
    points, hexes, _cell_data = api.read_cage(cage)
    items = {item.identifier for item in bpy.ops.hexmesh.export_hex.get_rna_type().properties["file_format"].enum_items}
    options = formats.hex_format_options()
    expect_equal(items, {n.upper() for n, spec in options.items() if spec["available"]}, "format enum = available formats")
    for name in sorted(n for n, spec in options.items() if spec["available"]):
        path = str(TMP / f"every{options[name]['extensions'][0]}")
        expect_equal(bpy.ops.hexmesh.export_hex(filepath=path, file_format=name.upper()), {"FINISHED"}, f"export {name}")
        _expect_file_matches(path, name, points, hexes)
    # options: Abaqus element type, Gmsh 2.2 / binary 4.1, ASCII VTK; the format follows the extension
    path = str(TMP / "reduced.inp")
    expect_equal(bpy.ops.hexmesh.export_hex(filepath=path, element_type="C3D8R"), {"FINISHED"}, "export .inp by extension")
    expect("TYPE=C3D8R" in Path(path).read_text().upper().replace(" ", ""), "Abaqus element type C3D8R not written")
    _expect_file_matches(path, "abaqus", points, hexes)
    for version, binary in (("2.2", False), ("4.1", True), ("4.1", False)):
        path = str(TMP / f"gmsh_{version}_{binary}.msh")
        result = bpy.ops.hexmesh.export_hex(filepath=path, file_format="GMSH", gmsh_version=version, binary=binary)
        expect_equal(result, {"FINISHED"}, f"export gmsh {version} binary={binary}")
        head = Path(path).read_bytes()[:200].decode("latin-1")
        expect(f"{version} {1 if binary else 0}" in head, f"gmsh header {head[:60]!r} lacks version {version} / binary {binary}")
        _expect_file_matches(path, "gmsh", points, hexes)
    path = str(TMP / "ascii.vtk")
    expect_equal(bpy.ops.hexmesh.export_hex(filepath=path, binary=False), {"FINISHED"}, "ascii vtk")
    expect(b"ASCII" in Path(path).read_bytes()[:300], "VTK not ASCII with binary=False")
    _expect_file_matches(path, "vtk", points, hexes)
    # the active source exports its cage
    bpy.context.view_layer.objects.active = src
    path = str(TMP / "from_source.vtu")
    expect_equal(bpy.ops.hexmesh.export_hex(filepath=path), {"FINISHED"}, "export with the source active")
    _expect_file_matches(path, "vtu", points, hexes)


@check
def export_hex_after_reload():
    _src, cage = _generated_cage("Pebble")
    api = mod("hexmesh_addon.api")
    points, hexes, cell_data = api.read_cage(cage)
    blend = TMP / "export_reload.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    reset()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    cage = bpy.data.objects["Pebble_hex"]
    bpy.context.view_layer.objects.active = cage
    for name, ext in (("vtu", ".vtu"), ("medit", ".mesh"), ("abaqus", ".inp")):
        path = str(TMP / f"reloaded{ext}")
        expect_equal(bpy.ops.hexmesh.export_hex(filepath=path, file_format=name.upper()), {"FINISHED"}, f"export {name} after reload")
        _expect_file_matches(path, name, points, hexes)
    _p, _h, cd = mod("core.exchange.hexmesh_formats").read_hex_mesh(str(TMP / "reloaded.vtu"))
    expect_arrays(cd["scaled_jacobian"], cell_data["scaled_jacobian"], "cell data after reload")


@check
def export_hex_not_a_cage():
    reset()
    path = TMP / "nothing.vtu"
    expect_raises(lambda: bpy.ops.hexmesh.export_hex(filepath=str(path)), ["no active object"], "export without an object")
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.active_object.name = "Box"
    expect_raises(lambda: bpy.ops.hexmesh.export_hex(filepath=str(path)), ["'Box'", "not a hex cage"], "export of a plain mesh")
    expect(not path.exists(), "a file was written for a non-cage")
    expect_raises(lambda: bpy.ops.hexmesh.export_hex("INVOKE_DEFAULT"), ["'Box'", "not a hex cage"], "invoke on a plain mesh")


@check
def import_raw_surface():
    reset()
    raw = SURFACES / "bone_tri.raw"
    vertices, triangles = mod("core.exchange").read_surface_arrays(str(raw))
    before = counts()
    expect_equal(bpy.ops.hexmesh.import_raw(filepath=str(raw)), {"FINISHED"}, "import .raw")
    expect_equal(counts()["objects"], before["objects"] + 1, "one new object")
    obj = bpy.context.active_object
    expect(obj is not None and obj.name == "bone_tri", f"imported object is {obj and obj.name!r}, not 'bone_tri'")
    mesh = obj.data
    expect_equal((len(mesh.vertices), len(mesh.polygons)), (vertices.shape[0], triangles.shape[0]), "vertex / triangle counts")
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    expect_arrays(co.reshape(-1, 3), vertices.astype(np.float32), "vertex coordinates")
    loops = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    expect_arrays(loops.reshape(-1, 3), triangles.astype(np.int32), "triangles")
    # and it can be meshed like any mesh
    expect_equal(bpy.ops.hexmesh.generate(stage="dual", resolution=8), {"FINISHED"}, "generate on the import")
    expect(bpy.data.objects.get("bone_tri_hex") is not None, "no cage of the imported surface")
    # other surface formats work too; a missing file is a clear error
    stl = TMP / "ico.stl"
    samples = mod("core.samples")
    mod("core.exchange").write_surface(str(stl), *samples.icosphere(1.0, 1))
    expect_equal(bpy.ops.hexmesh.import_raw(filepath=str(stl)), {"FINISHED"}, "import .stl")
    expect_equal(bpy.context.active_object.name, "ico", "stl object name")
    before = counts()
    expect_raises(lambda: bpy.ops.hexmesh.import_raw(filepath=str(TMP / "missing.raw")), ["not found"], "missing file")
    expect_equal(counts(), before, "a failed import creates nothing")


@check
def import_hex_vtu():
    reset()
    samples = mod("core.samples")
    v, t = samples.icosphere(1.0, 2)
    core = core_result(v, t, stage="dual", resolution=8)
    formats = mod("core.exchange.hexmesh_formats")
    path = TMP / "core_mesh.vtu"
    formats.write_hex_mesh(str(path), core.points, core.hexes, cell_data=core.cell_data)
    points, hexes, _cell_data = formats.read_hex_mesh(str(path))
    expect_equal(bpy.ops.hexmesh.import_hex(filepath=str(path)), {"FINISHED"}, "import .vtu")
    cage = bpy.context.active_object
    expect(cage is not None and cage.name == "core_mesh", f"imported cage is {cage and cage.name!r}")
    expect(cage.hexmesh.is_cage, "imported object is not a cage")
    api = mod("hexmesh_addon.api")
    p2, h2, cd2 = api.read_cage(cage)
    expect_arrays(h2, hexes, "decoded hexes = file hexes")
    expect_arrays(p2, points, "decoded points = file points")
    sj = mod("core.quality").scaled_jacobian(points, hexes).astype(np.float32)
    expect_arrays(attribute(cage.data, "scaled_jacobian"), np.repeat(sj, 6), "FACE scaled_jacobian")
    for name in ("edge_ratio", "depth", "boundary", "hex_center", "quality_color", "scaled_jacobian_min"):
        expect(name in cage.data.attributes, f"attribute {name} missing")
    if "kind" in core.cell_data:
        expect_arrays(cd2["kind"], core.cell_data["kind"], "kind from the file")
    report = cage.hexmesh.report()
    expect_equal(report["n_hexes"], hexes.shape[0], "report n_hexes")
    expect(abs(report["min_sj"] - core.report["min_sj"]) < 1e-12, "report min_sj")
    expect(bpy.types.VIEW3D_PT_hexmesh_result.poll(bpy.context), "quality panel hidden for the imported cage")
    expect(cage.modifiers.get("HexMesh Inspect") is not None, "inspector modifier missing")
    # a medit file too, and the imported cage exports again
    mesh_path = TMP / "core_mesh.mesh"
    formats.write_hex_mesh(str(mesh_path), core.points, core.hexes)
    expect_equal(bpy.ops.hexmesh.import_hex(filepath=str(mesh_path)), {"FINISHED"}, "import .mesh")
    expect_arrays(api.read_cage(bpy.context.active_object)[1], formats.read_hex_mesh(str(mesh_path))[1], "medit hexes")
    out = TMP / "reexport.vtu"
    expect_equal(bpy.ops.hexmesh.export_hex(filepath=str(out)), {"FINISHED"}, "export the imported cage")
    expect_arrays(formats.read_hex_mesh(str(out))[1], hexes, "re-exported hexes")
    before = counts()
    expect_raises(lambda: bpy.ops.hexmesh.import_hex(filepath=str(TMP / "every.inp")), ["cannot read"], "unreadable format")
    expect_equal(counts(), before, "a failed import creates nothing")


@check
def cli_command():
    reset()
    cli = mod("hexmesh_addon.cli_command")
    samples = mod("core.samples")
    v, t = samples.icosphere(1.0, 2)
    src = str(TMP / "ico.stl")
    mod("core.exchange").write_surface(src, v, t)
    out = str(TMP / "ico_hex.vtk")
    before = counts()
    code = cli.run([src, "-o", out, "--stage", "dual", "--resolution", "8", "--binary", "-q"])
    expect_equal(code, 0, "exit code")
    expect_equal(counts(), before, "the command must not touch the scene")
    points, hexes = mod("core.exchange.vtk").read_vtk(out)[:2]
    core = core_result(*mod("core.exchange").read_surface_arrays(src), stage="dual", resolution=8)
    expect_arrays(hexes, core.hexes, "CLI hexes")
    expect_equal(cli.run([src, "-o", out, "--stage", "dual", "-q"]), 1, "existing output without --force")
    expect_equal(cli.run([str(TMP / "missing.stl"), "-o", str(TMP / "x.vtk"), "-q"]), 1, "missing input")
    expect_equal(cli.run([src]), 2, "missing -o is a usage error")
    expect_equal(cli.run([src, "-o", str(TMP / "x.obj"), "-q"]), 1, "bad output format")
    # every format of `python -m core mesh` (shared options and writer): Abaqus, parsed back here
    inp, report_path = TMP / "ico_hex.inp", TMP / "ico_hex.json"
    code = cli.run([src, "-o", str(inp), "--stage", "dual", "--resolution", "8", "--element-type", "C3D8R",
                    "--report", str(report_path), "-q"])
    expect_equal(code, 0, "exit code (.inp)")
    expect_equal(counts(), before, "the command must not touch the scene (.inp)")
    nodes, elements = _abaqus_nodes_and_elements(inp.read_text())
    expect_equal(elements[0], "C3D8R", "Abaqus element type")
    expect_arrays(elements[1], core.hexes, "CLI .inp hexes")
    expect(np.allclose(nodes, core.points, rtol=1e-11, atol=1e-12), "CLI .inp node coordinates")
    report = __import__("json").loads(report_path.read_text())
    expect_equal((report["n_hexes"], report["n_vertices"]), core.hexes.shape[:1] + core.points.shape[:1], "report counts")
    expect_equal(report["output"], os.path.abspath(inp), "report output path")
    # medit, read back with the core reader; Gmsh 2.2 (header only)
    medit = str(TMP / "ico_hex.mesh")
    expect_equal(cli.run([src, "-o", medit, "--stage", "dual", "--resolution", "8", "-q"]), 0, "exit code (.mesh)")
    expect_arrays(mod("core.exchange").read_hex_mesh(medit)[1], core.hexes, "CLI .mesh hexes")
    msh = TMP / "ico_hex.msh"
    expect_equal(cli.run([src, "-o", str(msh), "--stage", "dual", "--resolution", "8", "--msh-version", "2.2", "-q"]), 0, "exit code (.msh)")
    expect(msh.read_text().startswith("$MeshFormat\n2.2 0 8\n"), "Gmsh 2.2 header")
    expect_equal(counts(), before, "the command must not touch the scene (all formats)")
    expect_equal(cli.run([src, "-o", str(TMP / "y.vtk"), "--report", str(report_path), "-q"]), 1, "existing report without --force")
    expect_equal(cli.run([src, "-o", str(TMP / "y.vtk"), "--msh-version", "3"]), 2, "bad --msh-version is a usage error")
    expect(not (TMP / "y.vtk").exists(), "nothing written after an error")
    # optimize: an existing hex mesh's nodes again (a final mesh of the sphere, its nodes shaken)
    final = core_result(*mod("core.exchange").read_surface_arrays(src), resolution=8, time_budget=2.0)
    shaken = str(TMP / "ico_shaken.vtu")
    rng = np.random.default_rng(0)
    mod("core.exchange").write_hex_mesh(shaken, final.points + rng.normal(scale=0.02, size=final.points.shape),
                                        final.hexes)
    fixed = str(TMP / "ico_fixed.vtu")
    code = cli.run(["optimize", shaken, "--surface", src, "-o", fixed, "--time-budget", "3", "-q"])
    expect_equal(code, 0, "optimize exit code")
    p2, h2, _ = mod("core.exchange").read_hex_mesh(fixed)
    expect_arrays(h2, final.hexes, "optimize keeps the connectivity")
    sj_shaken = mod("core.quality").scaled_jacobian(mod("core.exchange").read_hex_mesh(shaken)[0], final.hexes)
    expect(mod("core.quality").scaled_jacobian(p2, h2).min() > max(0.0, sj_shaken.min()), "optimize improves it")
    expect_equal(counts(), before, "optimize must not touch the scene")
    expect_equal(cli.run(["optimize", shaken, "-o", fixed, "-q"]), 1, "optimize: existing output without --force")
    expect_equal(cli.run(["optimize", shaken]), 2, "optimize: missing -o is a usage error")


def _abaqus_nodes_and_elements(text):
    """``(nodes (V, 3), (element type, hexes (H, 8) 0-based))`` from an Abaqus .inp written by the core."""
    import re

    node_block = re.search(r"^\*NODE\n((?:[^*].*\n)*)", text, re.M).group(1)
    element = re.search(r"^\*ELEMENT, TYPE=(\w+), ELSET=ALL_HEXES\n((?:[^*].*\n)*)", text, re.M)
    nodes = np.array([[float(x) for x in line.split(",")] for line in node_block.splitlines()])
    hexes = np.array([[int(x) for x in line.split(",")] for line in element.group(2).splitlines()])
    expect_arrays(nodes[:, 0], np.arange(1, len(nodes) + 1), "node ids")
    expect_arrays(hexes[:, 0], np.arange(1, len(hexes) + 1), "element ids")
    return nodes[:, 1:], (element.group(1), hexes[:, 1:] - 1)


@check
def analysis_depth_on_grid():
    analysis = mod("hexmesh_addon.analysis")
    n = 6
    idx = np.arange((n + 1) ** 3).reshape(n + 1, n + 1, n + 1)
    c = idx[:-1, :-1, :-1].ravel()
    s1, s2 = (n + 1) ** 2, n + 1
    hexes = np.stack([c, c + s1, c + s1 + s2, c + s2, c + 1, c + s1 + 1, c + s1 + s2 + 1, c + s2 + 1], 1)
    i, j, k = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    expected = np.minimum.reduce([i, j, k, n - 1 - i, n - 1 - j, n - 1 - k]).ravel()
    expect_arrays(analysis.boundary_depth(hexes), expected, "grid depth")
    matching = analysis.match_faces(hexes)
    expect_equal(int(matching.boundary.sum()), 6 * n * n, "grid boundary faces")
    expect_equal(matching.pairs.shape[0], 3 * n * n * (n - 1), "grid interior faces")


def drawn(panel):
    """The calls a panel's ``draw`` makes on the stand-in layout (:class:`RecordingLayout`)."""
    log = []
    holder = type("PanelSelf", (), {})()
    holder.layout = RecordingLayout(log)
    panel.draw(holder, bpy.context)
    return log


def panel_labels(log):
    return [c[2].get("text", "") for c in log if c[0] == "label"]


_ICONS = set(bpy.types.UILayout.bl_rna.functions["operator"].parameters["icon"].enum_items.keys())


class RecordingLayout:
    """Stands in for ``UILayout`` when calling panel ``draw`` headless; checks every property."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        if name in ("use_property_split", "use_property_decorate", "enabled", "active", "alert", "scale_y"):
            return True

        def method(*args, **kwargs):
            self.log.append((name, args, kwargs))
            if "icon" in kwargs:  # a wrong icon name raises in a real draw
                expect(kwargs["icon"] in _ICONS, f"panel uses unknown icon {kwargs['icon']!r}")
            if name == "prop":
                data, key = args[0], args[1]
                if key.startswith('["'):
                    expect(key[2:-2] in data.keys(), f"panel draws missing ID property {key}")
                else:
                    expect(key in data.bl_rna.properties, f"panel draws missing property {key}")
            if name == "operator":
                category, op = args[0].split(".")
                expect(hasattr(getattr(bpy.ops, category), op), f"panel uses unknown operator {args[0]}")
                return _OperatorProps()
            if name == "panel":
                return RecordingLayout(self.log), RecordingLayout(self.log)
            return RecordingLayout(self.log)

        return method


class _OperatorProps:
    pass


@check
def panel_draw_headless():
    reset()
    log = []
    holder = type("PanelSelf", (), {})()
    holder.layout = RecordingLayout(log)
    bpy.types.VIEW3D_PT_hexmesh.draw(holder, bpy.context)
    expect(any(c[0] == "operator" and c[1][0] == "hexmesh.generate" for c in log), "no Generate button")
    bpy.ops.mesh.primitive_uv_sphere_add()
    bpy.ops.hexmesh.generate(stage="dual", resolution=8)
    for panel in (bpy.types.VIEW3D_PT_hexmesh_result, bpy.types.VIEW3D_PT_hexmesh_inspect):
        expect(panel.poll(bpy.context), f"{panel.__name__} hidden for the active cage")
        panel.draw(holder, bpy.context)
    bars = [c for c in log if c[0] == "progress"]
    expect(len(bars) == 11, f"histogram should have 11 rows, got {len(bars)}")
    labels = [c[2].get("text", "") for c in log if c[0] == "label"]
    expect(not any("Deviation" in t for t in labels), "a dual-stage cage shows no deviation")
    bpy.ops.hexmesh.generate(stage="final", resolution=8, time_budget=2.0)
    log.clear()
    bpy.types.VIEW3D_PT_hexmesh_result.draw(holder, bpy.context)
    labels = [c[2].get("text", "") for c in log if c[0] == "label"]
    expect(any(t.startswith("Deviation from the surface: max ") and "(bound 0.50 %)" in t for t in labels),
           f"no deviation line for a final cage: {labels}")
    expect(not any(t.startswith("Solids:") for t in labels), f"one solid needs no solids line: {labels}")
    cage = bpy.context.active_object
    report = json.loads(cage.hexmesh.report_json)
    report["final"]["hexes_per_solid"] = [1200, 34]
    cage.hexmesh.report_json = json.dumps(report)
    log.clear()
    bpy.types.VIEW3D_PT_hexmesh_result.draw(holder, bpy.context)
    labels = [c[2].get("text", "") for c in log if c[0] == "label"]
    expect("Solids: 2 (1,200 + 34 hexes; attribute 'solid')" in labels, f"no solids line: {labels}")
    bpy.context.window_manager.hexmesh_job.running = True
    log.clear()
    bpy.types.VIEW3D_PT_hexmesh.draw(holder, bpy.context)
    bpy.context.window_manager.hexmesh_job.running = False
    expect(any(c[0] == "progress" for c in log), "no inline progress bar while running")
    for op in ("hexmesh.finish_now", "hexmesh.cancel"):
        expect(any(c[0] == "operator" and c[1][0] == op for c in log), f"no {op} button while running")


@check
def render_quality_colors(write_docs=False):
    reset()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0)
    source = bpy.context.active_object
    bpy.ops.hexmesh.generate(stage="final", resolution=10, time_budget=3.0)
    source.hide_render = True  # the test hides it; the add-on never touches the source
    cage = bpy.context.active_object
    nodes = mod("hexmesh_addon.nodes")
    modifier = nodes.inspect_modifier(cage)
    cut = mod("hexmesh_addon.api").add_cut_plane(cage)
    cut.location = (0.0, 0.0, 0.0)
    cut.rotation_euler = (1.2, 0.0, 0.6)
    nodes.set_input(modifier, "Shrink", 0.15)
    scene = bpy.context.scene
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = (3.2, -3.2, 2.4)
    cam.data.lens = 62
    direction = -__import__("mathutils").Vector(cam.location)
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "VERTEX"
    scene.display.shading.show_object_outline = False
    scene.display.shading.show_cavity = False
    world = bpy.data.worlds.new("World")
    world.color = (0.18, 0.18, 0.2)
    scene.world = world
    scene.render.film_transparent = False
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.compression = 90
    scene.render.resolution_percentage = 100

    def render(path, width, height):
        scene.render.resolution_x, scene.render.resolution_y = width, height
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        image = bpy.data.images.load(str(path))
        pixels = np.array(image.pixels[:], dtype=np.float32).reshape(height, width, image.channels)[:, :, :3]
        bpy.data.images.remove(image)
        return pixels

    def expect_quality_colours(pixels, what):
        background = np.median(pixels.reshape(-1, 3), axis=0)
        flat = pixels.reshape(-1, 3)
        fg = flat[np.abs(flat - background).sum(axis=1) > 0.05]
        expect(fg.shape[0] > 0.05 * flat.shape[0], f"{what}: only {fg.shape[0]} foreground pixels")
        quantised = np.unique((fg * 8).astype(np.int32), axis=0)
        expect(quantised.shape[0] >= 6, f"{what}: only {quantised.shape[0]} distinct colours")
        warm_minus_cool = fg[:, 0] - fg[:, 2]
        expect(warm_minus_cool.max() - warm_minus_cool.min() > 0.3, f"{what}: no spread between warm and cool colours")

    # Solid mode look: Workbench with the CORNER vertex colours
    expect_quality_colours(render(TMP / "cage.png", 160, 120), "Workbench")
    # Render look: Cycles with the quality material (Attribute -> ColorRamp)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 4
    scene.cycles.use_denoising = False
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 4.0
    sun.rotation_euler = (0.6, 0.3, 0.4)
    scene.collection.objects.link(sun)
    world.color = (0.4, 0.4, 0.4)
    expect_quality_colours(render(TMP / "cage_cycles.png", 80, 60), "Cycles material")
    scene.render.engine = "BLENDER_WORKBENCH"
    world.color = (0.18, 0.18, 0.2)
    if write_docs:
        docs = REPO / "docs"
        docs.mkdir(exist_ok=True)
        render(docs / "cage.png", 360, 270)
        size = (docs / "cage.png").stat().st_size
        expect(size < 100_000, f"docs/cage.png is {size} bytes")
        print(f"wrote {docs / 'cage.png'} ({size} bytes)")


# ---------------------------------------------------------------------------------------------


@check
def optimise_a_moved_cage_object():
    """A cage object moved and rotated after meshing: Optimise Cage works in world space (the
    boundary on the source's surface there) and writes local positions back; the object's
    transform is kept."""
    src, cage = _shaken_cage(resolution=8)
    api = mod("hexmesh_addon.api")
    cage.location = (0.5, -0.25, 0.0)
    cage.rotation_euler = (0.0, 0.0, 0.3)
    bpy.context.view_layer.update()
    matrix = np.array(cage.matrix_world)
    _move_nodes(cage, seed=5, scale=0.01)
    bpy.context.view_layer.objects.active = cage
    expect_equal(bpy.ops.hexmesh.reoptimize(), {"FINISHED"}, "reoptimize a moved cage")
    expect_arrays(np.array(cage.matrix_world), matrix, "transform kept")
    points, hexes, cell_data = api.read_cage(cage)  # world space
    expect(cell_data["scaled_jacobian"].min() > 0, "valid")
    vertices, triangles = independent_world_triangles(src)
    distance = mod("core.distance").TriangleSurfaceDistance(vertices, triangles)
    boundary = np.unique(mod("core.topology").boundary_quads(hexes)[0])
    expect(distance.closest_points(points[boundary])[0].max() < 1e-5, "world boundary on the source's surface")


@check
def disable_and_enable_again():
    """Disabling the add-on removes every operator, panel and handler it added (the fix step's
    included); enabling it again brings them back."""
    import addon_utils

    ui = mod("hexmesh_addon.ui")
    handler = ui._note_geometry_updates
    expect(handler in bpy.app.handlers.depsgraph_update_post, "geometry handler not installed")
    addon_utils.disable(PACKAGE)
    try:
        for name in ("HEXMESH_OT_generate", "HEXMESH_OT_update_quality", "HEXMESH_OT_reoptimize", "VIEW3D_PT_hexmesh"):
            expect(not hasattr(bpy.types, name), f"{name} still registered after disabling")
        expect(handler not in bpy.app.handlers.depsgraph_update_post, "geometry handler left behind")
    finally:
        addon_utils.enable(PACKAGE)
    expect(hasattr(bpy.types, "HEXMESH_OT_reoptimize"), "not registered again after enabling")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--write-docs", action="store_true", help="also render docs/cage.png")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    parser.add_argument("--only", nargs="*", help="run only these checks")
    args = parser.parse_args(argv)
    t_all = time.perf_counter()
    failures = 0
    try:
        t0 = time.perf_counter()
        zip_path = build_and_install()
        print(f"PASS build_and_install {zip_path.name} ({time.perf_counter() - t0:.1f} s)", flush=True)
    except Exception as exc:  # noqa: BLE001
        print(f"FAIL build_and_install: {exc}\n{traceback.format_exc()}", flush=True)
        return 1
    for fn in CHECKS:
        if args.only and fn.__name__ not in args.only:
            continue
        t0 = time.perf_counter()
        try:
            if fn is render_quality_colors:
                fn(write_docs=args.write_docs)
            else:
                fn()
        except Exception as exc:  # noqa: BLE001
            failures += 1
            print(f"FAIL {fn.__name__}: {exc}\n{traceback.format_exc()}", flush=True)
        else:
            print(f"PASS {fn.__name__} ({time.perf_counter() - t0:.1f} s)", flush=True)
    print(f"{'OK' if not failures else 'FAILED'}: {failures} failed, {time.perf_counter() - t_all:.1f} s total", flush=True)
    if not args.keep:
        shutil.rmtree(TMP, ignore_errors=True)
    return failures


if __name__ == "__main__":
    sys.exit(min(main(), 100))
