"""Python API of the HexMesh add-on (also what the operators use).

Typical use, from the Python console or a ``blender --background`` script::

    from bl_ext.user_default.hexmesh.hexmesh_addon import api
    cage, report = api.mesh_object(bpy.data.objects["Bunny"], target_hexes=20000)
    print(cage.name, report["n_hexes"], report["min_sj"])
    points, hexes, cell_data = api.read_cage(cage)      # exact VTK-order connectivity
    api.export_cage(cage, "/tmp/bunny_hex.vtu")

* :func:`mesh_object` meshes an object's evaluated mesh (modifiers applied) in world space and
  returns ``(cage_object, report)``. Keyword settings are those of ``core.settings.Settings``
  (``resolution``, ``cell_size`` in scene units, ``target_hexes``, ``stage``,
  ``quality_target``, ``time_budget`` in work seconds, ...). Errors are ``core.errors.HexMeshError``
  (bad input, cancelled) or ``ValueError`` (bad settings), each with a one-line message; on any
  error nothing is created and the scene is left as it was.
* The cage is named ``<source>_hex``, links back through ``cage.hexmesh.source``, and replaces
  the previous cage of the same source (same object, new mesh) unless ``replace=False``.
  Its representation is documented in :mod:`.cage`.

The source object is never modified.
"""

from __future__ import annotations

import json

import bpy
import numpy as np

from ..core.errors import HexMeshError, SurfaceError
from ..core.settings import Settings
from . import cage as cage_format
from . import transfer
from .materials import ensure_quality_material
from .nodes import add_inspect_modifier, ensure_inspect_group, inspect_modifier, set_input
from .worker import MeshingJob

CAGE_SUFFIX = "_hex"


# ---------------------------------------------------------------------------------------------
# input


def surface_arrays(obj, depsgraph=None):
    """World-space triangles ``(vertices float64 (n,3), triangles int64 (m,3))`` of ``obj``.

    Raises HexMeshError with a clear message for no object, a non-mesh object, a hex cage or
    a mesh without faces.
    """
    if obj is None:
        raise HexMeshError("no active object: select a closed mesh object to mesh")
    if obj.type != "MESH":
        raise HexMeshError(f"'{obj.name}' is not a mesh ({obj.type.lower()} object); HexMesh needs a mesh object")
    if cage_format.is_cage_mesh(obj.data):
        raise HexMeshError(f"'{obj.name}' is a hex cage; select its source object to mesh it again")
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    vertices, triangles = transfer.world_triangles(obj, depsgraph)
    if triangles.shape[0] == 0:
        raise SurfaceError(f"'{obj.name}' has no faces (after modifiers); HexMesh needs a closed surface")
    return vertices, triangles


def make_settings(**settings):
    """A validated ``core.settings.Settings``; ValueError naming an unknown or invalid setting."""
    known = set(Settings.field_names())
    unknown = sorted(set(settings) - known)
    if unknown:
        raise ValueError(f"unknown setting {unknown[0]!r}; known settings: {', '.join(sorted(known))}")
    return Settings(**settings).validated()


# ---------------------------------------------------------------------------------------------
# output


def find_cage(source):
    """The cage object made from ``source`` (the one named ``<source>_hex`` first), or None."""
    if source is None:
        return None
    found = [ob for ob in bpy.data.objects if ob.type == "MESH" and ob.hexmesh.source == source and ob.hexmesh.is_cage]
    preferred = [ob for ob in found if ob.name == source.name + CAGE_SUFFIX]
    return (preferred or found or [None])[0]


def cage_of(obj):
    """``obj`` itself if it is a cage, else its cage (or None)."""
    if obj is None:
        return None
    if obj.type == "MESH" and obj.hexmesh.is_cage:
        return obj
    return find_cage(obj)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def cage_report(result, arrays, source):
    """The report stored on a cage: the core's report plus histogram and source name."""
    report = dict(result.report)
    report.update(arrays.summary)
    report["source"] = source.name
    return report


def _target_collection(source):
    collections = list(source.users_collection)
    return collections[0] if collections else bpy.context.scene.collection


def _new_cage_mesh_with_material(name, arrays, created):
    """A cage mesh with the quality material, and the inspect node group; every new datablock
    is appended to ``created`` (so the caller can remove them again if a later step fails)."""
    material, new_material = ensure_quality_material()
    if new_material:
        created.append(material)
    group, new_group = ensure_inspect_group()
    if new_group:
        created.append(group)
    mesh = cage_format.new_cage_mesh(name, arrays)
    created.append(mesh)
    mesh.materials.append(material)
    return mesh, group


def build_cage(source, result, arrays, name=None, replace=True):
    """Create the cage object of ``source`` from a core result and its cage arrays.

    Everything created here is removed again if a step fails, so the scene is unchanged.
    Returns the cage object.
    """
    name = name or source.name + CAGE_SUFFIX
    created = []
    obj = old_mesh = None
    try:
        mesh, group = _new_cage_mesh_with_material(name, arrays, created)
        report_json = json.dumps(cage_report(result, arrays, source), default=_json_default)
        obj = find_cage(source) if replace else None
        if obj is None:
            obj = bpy.data.objects.new(name, mesh)
            created.append(obj)
            _target_collection(source).objects.link(obj)
            obj.show_wire = True
        else:
            old_mesh = obj.data
            obj.data = mesh
            obj.matrix_world = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
        obj.hexmesh.source = source
        obj.hexmesh.report_json = report_json
        add_inspect_modifier(obj, group)
    except BaseException:
        if old_mesh is not None:
            obj.data = old_mesh
        for block in reversed(created):
            _remove_block(block)
        raise
    if old_mesh is not None and old_mesh.users == 0:
        bpy.data.meshes.remove(old_mesh)
        mesh.name = name
    return obj


def _remove_block(block):
    """Remove a datablock created by a failed :func:`build_cage`."""
    for block_type, collection in (
        (bpy.types.Object, bpy.data.objects),
        (bpy.types.Mesh, bpy.data.meshes),
        (bpy.types.Material, bpy.data.materials),
        (bpy.types.NodeTree, bpy.data.node_groups),
    ):
        if isinstance(block, block_type):
            collection.remove(block)
            return


def mesh_object(obj, *, depsgraph=None, name=None, replace=True, progress=None, cancel=None, finish=None,
                **settings):
    """Mesh ``obj`` and return ``(cage_object, report)``; see the module docstring.

    ``progress(stage, overall_fraction, message)``, ``cancel() -> bool`` and ``finish() ->
    bool`` are optional (``finish``: stop optimising and keep the best mesh so far, see
    :func:`core.pipeline.generate`; e.g. a wall-clock limit of your own).
    """
    config = make_settings(**settings)
    vertices, triangles = surface_arrays(obj, depsgraph)
    job = MeshingJob(vertices, triangles, config, name=obj.name, progress=progress, cancel=cancel,
                     finish=finish).run()
    cage = finish_job(obj, job, name=name, replace=replace)
    return cage, cage.hexmesh.report()


def finish_job(source, job, name=None, replace=True):
    """Turn a finished :class:`~.worker.MeshingJob` into a cage (main thread); raises its error."""
    from ..core.errors import CancelledError

    if job.cancelled:
        raise CancelledError("hex meshing cancelled; nothing was changed")
    if job.error is not None:
        raise HexMeshError(job.error)
    return build_cage(source, job.result, job.arrays, name=name, replace=replace)


def summary_line(report):
    """One line for the status bar / operator report."""
    min_sj = report.get("min_sj")
    min_text = f"{min_sj:.3f}" if isinstance(min_sj, (int, float)) else "n/a"
    return (
        f"{report.get('n_hexes', 0)} hexes, {report.get('n_vertices', 0)} vertices, "
        f"min SJ {min_text}, {report.get('seconds_total', 0.0):.1f} s"
    )


# ---------------------------------------------------------------------------------------------
# reading back, export and inspection


def read_cage(obj):
    """``(points float64 (V,3) world space, hexes int64 (H,8) VTK order, cell_data)`` of a cage.

    The cage's own transform is applied when it is not the identity (identity keeps the exact
    doubles). Raises HexMeshError when ``obj`` is not a cage or its topology was edited.
    """
    if obj is None or obj.type != "MESH" or not cage_format.is_cage_mesh(obj.data):
        raise HexMeshError(f"'{getattr(obj, 'name', None)}' is not a hex cage")
    if obj.mode == "EDIT":  # the mesh datablock lags behind Edit Mode until synced
        obj.update_from_editmode()
    try:
        points, hexes, cell_data = cage_format.read_cage(obj.data)
    except ValueError as exc:
        raise HexMeshError(f"'{obj.name}': {exc}") from None
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    if not np.array_equal(matrix, np.eye(4)):
        points = transfer.to_world(points, matrix)
        if np.linalg.det(matrix[:3, :3]) < 0:  # a mirroring transform turns every hex inside out
            hexes = hexes[:, MIRRORED_HEX_ORDER]
    cell_data.update(measured_quality(points, hexes))
    return points, hexes, cell_data


#: VTK hex node order of the same hex seen in a mirror (its two quads swapped): positive again
MIRRORED_HEX_ORDER = (4, 5, 6, 7, 0, 1, 2, 3)


def measured_quality(points, hexes):
    """``{"scaled_jacobian", "edge_ratio"}`` (H,) float64 of the hexes at ``points``: what a
    cage's stored attributes say until its nodes are moved; :func:`read_cage` measures them on
    the points it returns, so an exported file never carries a stale quality."""
    from ..core.quality import edge_ratio, scaled_jacobian

    return {"scaled_jacobian": scaled_jacobian(points, hexes), "edge_ratio": edge_ratio(points, hexes)}


def export_cage(obj, path, binary=True):
    """Write a cage as ``.vtk`` (legacy, ``binary`` or ASCII) or ``.vtu`` with its cell data."""
    import os

    from ..core.exchange import vtk, vtu

    ext = os.path.splitext(path)[1].lower()
    if ext not in (".vtk", ".vtu"):
        raise HexMeshError(f"unsupported hex mesh format {ext or '(none)'!r}; use .vtk or .vtu")
    points, hexes, cell_data = read_cage(obj)
    if ext == ".vtk":
        vtk.write_vtk(path, points, hexes, cell_data=cell_data, binary=binary)
    else:
        vtu.write_vtu(path, points, hexes, cell_data=cell_data, binary=binary)
    return path


def export_hex_mesh(obj, path, format=None, **options):
    """Write a cage (or the cage of ``obj``'s source) in any hex-mesh format of the core.

    ``format`` is a name (``"abaqus"``) or extension (``".inp"``); by default the extension of
    ``path`` decides. ``options`` are the format's options (``core.exchange.hex_format_options``).
    Raises HexMeshError (not a cage, unsupported format, missing package) or ValueError.
    """
    from ..core.exchange.hexmesh_formats import write_hex_mesh

    cage = cage_of(obj)
    if cage is None:
        raise HexMeshError(f"'{getattr(obj, 'name', None)}' is not a hex cage (or a meshed object); select a cage to export")
    points, hexes, cell_data = read_cage(cage)
    write_hex_mesh(path, points, hexes, cell_data=cell_data, format=format, **options)
    return path


def _link_new_object(obj, collection=None):
    (collection or bpy.context.collection or bpy.context.scene.collection).objects.link(obj)


def new_cage_object(name, points, hexes, cell_data=None, report=None, collection=None):
    """A cage object (no source) from a hex mesh, with the same attributes as generated cages.

    The quality attributes are computed by :func:`.analysis.cage_arrays`; ``scaled_jacobian`` and
    ``edge_ratio`` given in ``cell_data`` are recomputed. Nothing is left behind on errors.
    """
    from ..core.quality import quality_summary
    from .analysis import cage_arrays

    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    hexes = np.ascontiguousarray(hexes, dtype=np.int64).reshape(-1, 8)
    if hexes.shape[0] == 0:
        raise HexMeshError(f"'{name}' has no hexahedra")
    if hexes.min() < 0 or hexes.max() >= points.shape[0]:
        raise HexMeshError(f"'{name}': hex node ids out of range (0..{points.shape[0] - 1})")
    data = {k: v for k, v in (cell_data or {}).items() if k not in ("scaled_jacobian", "edge_ratio")}
    arrays = cage_arrays(points, hexes, data)
    full = dict(report or {})
    full.update(quality_summary(points, hexes))
    full.setdefault("n_vertices", int(points.shape[0]))
    full.setdefault("stage", "imported")
    full.update(arrays.summary)
    created = []
    try:
        mesh, group = _new_cage_mesh_with_material(name, arrays, created)
        obj = bpy.data.objects.new(name, mesh)
        created.append(obj)
        _link_new_object(obj, collection)
        obj.show_wire = True
        obj.hexmesh.report_json = json.dumps(full, default=_json_default)
        add_inspect_modifier(obj, group)
    except BaseException:
        for block in reversed(created):
            _remove_block(block)
        raise
    return obj


def import_hex_mesh(path, name=None, collection=None):
    """Read a ``.vtk``/``.vtu``/``.mesh`` hex mesh into a new cage object (named after the file)."""
    import os

    from ..core.exchange.hexmesh_formats import read_hex_mesh

    points, hexes, cell_data = read_hex_mesh(path)
    name = name or os.path.splitext(os.path.basename(path))[0]
    report = {"source": os.path.basename(path), "seconds_total": 0.0}
    return new_cage_object(name, points, hexes, cell_data, report=report, collection=collection)


def import_surface(path, name=None, collection=None):
    """Read a surface file (``.raw``/``.stl``/``.obj``/``.off``/``.ply``) into a new mesh object."""
    import os

    from ..core.exchange import read_surface_arrays

    vertices, triangles = read_surface_arrays(path)
    vertices = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    triangles = np.ascontiguousarray(triangles, dtype=np.int32).reshape(-1, 3)
    if triangles.size and (triangles.min() < 0 or triangles.max() >= vertices.shape[0]):
        raise HexMeshError(f"{os.path.basename(path)}: triangle vertex ids out of range")
    name = name or os.path.splitext(os.path.basename(path))[0]
    mesh = bpy.data.meshes.new(name)
    obj = None
    try:
        mesh.vertices.add(vertices.shape[0])
        mesh.loops.add(triangles.size)
        mesh.polygons.add(triangles.shape[0])
        mesh.vertices.foreach_set("co", vertices.ravel())
        mesh.loops.foreach_set("vertex_index", triangles.ravel())
        mesh.polygons.foreach_set("loop_start", np.arange(0, triangles.size, 3, dtype=np.int32))
        mesh.update(calc_edges=True)
        obj = bpy.data.objects.new(name, mesh)
        _link_new_object(obj, collection)
    except BaseException:
        if obj is not None:
            bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
        raise
    return obj


def select_hexes_below(obj, threshold):
    """Select (in the mesh data) every face of the hexes whose scaled Jacobian < ``threshold``.

    Their vertices and the edges between selected vertices are selected too; everything else is
    deselected. Returns the number of selected hexes.
    """
    mesh = obj.data
    sj = transfer.get_attribute(mesh, "scaled_jacobian")
    faces = sj < float(threshold)
    corner_verts, _, _ = transfer.polygon_corner_verts(mesh)
    verts = np.zeros(len(mesh.vertices), dtype=bool)
    verts[corner_verts.reshape(-1, 4)[faces].ravel()] = True
    edge_verts = transfer.get_attribute(mesh, ".edge_verts") if ".edge_verts" in mesh.attributes else None
    transfer.drop_broken_edge_selection(mesh)
    mesh.polygons.foreach_set("select", faces)
    mesh.vertices.foreach_set("select", verts)
    if edge_verts is not None:
        mesh.edges.foreach_set("select", verts[edge_verts[:, 0]] & verts[edge_verts[:, 1]])
    mesh.update()
    return int(np.count_nonzero(faces)) // 6


def add_cut_plane(cage):
    """Add an Empty (arrow = plane normal, +Z) at the cage's centre and cut the cage with it."""
    mod = inspect_modifier(cage)
    if mod is None:
        group, _ = ensure_inspect_group()
        mod = add_inspect_modifier(cage, group)
    corners = np.array([cage.matrix_world @ _vec(c) for c in cage.bound_box])
    centre = corners.mean(axis=0)
    size = float(np.linalg.norm(corners.max(axis=0) - corners.min(axis=0))) * 0.3 or 1.0
    empty = bpy.data.objects.new(cage.name + "_cut", None)
    empty.empty_display_type = "SINGLE_ARROW"
    empty.empty_display_size = size
    empty.location = centre
    _target_collection(cage).objects.link(empty)
    set_input(mod, "Cut Object", empty)
    set_input(mod, "Cut", True)
    return empty


def _vec(values):
    from mathutils import Vector

    return Vector(values)


# ---------------------------------------------------------------------------------------------
# after editing a cage by hand: measure it again, optimise it again


def _require_object_mode(obj, what):
    if obj.mode == "EDIT":
        raise HexMeshError(f"'{obj.name}' is in Edit Mode; switch to Object Mode to {what}")


def _quality_report(report, points, hexes, sj):
    """``report`` with the quality summary and histogram of ``points`` / ``hexes`` (a copy)."""
    from ..core.quality import quality_summary
    from .analysis import sj_histogram

    out = dict(report)
    out.update(quality_summary(points, hexes))
    out["sj_histogram"] = sj_histogram(sj)
    return out


def _with_deviation(report, deviation):
    final = dict(report.get("final") or {})
    final["deviation"] = deviation
    report["final"] = final
    return report


def _deviation_from_source(cage, points, hexes, bound_rel):
    """The two-sided deviation of the cage's boundary from its source's surface (world space),
    as the final stage reports it; None when the cage has no source."""
    from ..core.hausdorff import deviation_summary, two_sided_distances

    source = cage.hexmesh.source
    if source is None:
        return None
    vertices, triangles = surface_arrays(source)
    _, distances, _ = two_sided_distances(points, hexes, vertices, triangles)
    return deviation_summary(distances, float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))), bound_rel)


def update_cage_quality(obj):
    """Measure a cage again from its current node positions (after moving nodes by hand) and
    rewrite its quality attributes (``scaled_jacobian``, ``edge_ratio``, ``hex_center``,
    ``scaled_jacobian_min``, the quality colours), its stored doubles (the moved float32
    positions become the exact ones, so :func:`.cage.moved_node_count` is 0 again) and its
    report (quality summary, histogram, deviation from the source's surface where the report
    had one; ``edited`` true). Returns the new report. HexMeshError: not a cage, topology
    edited, in Edit Mode (switch to Object Mode first; the operator does that)."""
    cage = cage_of(obj)
    if cage is None:
        raise HexMeshError(f"'{getattr(obj, 'name', None)}' is not a hex cage (or a meshed object)")
    _require_object_mode(cage, "measure it")
    points, hexes, cell_data = read_cage(cage)
    local = cage_format.cage_points(cage.data)
    sj, er = cell_data["scaled_jacobian"], cell_data["edge_ratio"]
    from .analysis import hex_centers

    report = _quality_report(cage.hexmesh.report(), points, hexes, sj)
    old_deviation = (report.get("final") or {}).get("deviation")
    if old_deviation:
        deviation = _deviation_from_source(cage, points, hexes, old_deviation.get("bound_rel", 0.005))
        if deviation is not None:
            report = _with_deviation(report, deviation)
    report["edited"] = True
    report_json = json.dumps(report, default=_json_default)
    cage_format.write_node_positions(cage.data, local)  # the doubles now are the measured positions
    cage_format.write_quality(cage.data, hexes, sj, er, hex_centers(local, hexes))
    cage.hexmesh.report_json = report_json
    return report


def selected_nodes(cage, rings=1):
    """(V,) bool: the nodes of the hexes with a selected face (Edit Mode's face selection, e.g.
    after *Select Bad Hexes*), grown by ``rings`` hex rings so the hexes around them can give
    way. HexMeshError when no face is selected."""
    from ..core.topology import grown_by_hex_rings

    if cage.mode == "EDIT":
        cage.update_from_editmode()
    mesh = cage.data
    selected = np.zeros(len(mesh.polygons), dtype=bool)
    mesh.polygons.foreach_get("select", selected)
    if not selected.any():
        raise HexMeshError(f"no face of '{cage.name}' is selected: select the hexes to optimise (Select Bad Hexes) "
                           "or optimise the whole cage")
    hexes = cage_format.cage_hexes(mesh)
    face_hex = transfer.get_attribute(mesh, "hex_index")
    nodes = np.zeros(len(mesh.vertices), dtype=bool)
    nodes[hexes[np.unique(face_hex[selected])].ravel()] = True
    return grown_by_hex_rings(nodes, hexes, rings)


def moved_nodes(cage, rings=2):
    """(V,) bool: the nodes moved since the cage was measured (:func:`.cage.moved_node_count`),
    grown by ``rings`` hex rings so the hexes around them can give way. HexMeshError when none
    moved."""
    from ..core.topology import grown_by_hex_rings

    if cage.mode == "EDIT":
        cage.update_from_editmode()
    mesh = cage.data
    moved = cage_format.moved_nodes(mesh)
    if not moved.any():
        raise HexMeshError(f"no node of '{cage.name}' was moved since it was measured: move nodes first, or optimise "
                           "the whole cage or its selected hexes")
    return grown_by_hex_rings(moved, cage_format.cage_hexes(mesh), rings)


#: which nodes Optimise Cage moves: every node, those of the selected hexes, those moved by hand
REOPTIMIZE_SCOPES = ("ALL", "SELECTED", "MOVED")


def reoptimize_job(obj, *, scope="ALL", depsgraph=None, progress=None, cancel=None, finish=None,
                   **settings):
    """A :class:`~.worker.ReoptimizeJob` (not started) for the cage of ``obj``: its nodes in world
    space, its source's surface, ``settings`` (``quality_target``, ``time_budget``, ``seed``,
    ``max_deviation``) and ``scope`` (:data:`REOPTIMIZE_SCOPES`): every node movable, only
    those of :func:`selected_nodes` (the selected hexes and one ring) or of :func:`moved_nodes`
    (the nodes moved by hand and two rings). A cage without a source (an imported hex mesh) keeps its boundary nodes on its own
    boundary (:func:`core.existing_mesh.boundary_surface`). HexMeshError: not a cage, a source
    that is not a closed mesh, nothing selected, topology edited; ValueError: bad settings."""
    from .worker import ReoptimizeJob

    cage = cage_of(obj)
    if cage is None:
        raise HexMeshError(f"'{getattr(obj, 'name', None)}' is not a hex cage (or a meshed object)")
    source = cage.hexmesh.source
    config = make_settings(**settings)
    points, hexes, _ = read_cage(cage)
    if scope not in REOPTIMIZE_SCOPES:
        raise ValueError(f"scope must be one of {', '.join(REOPTIMIZE_SCOPES)}, not {scope!r}")
    movable = {"ALL": lambda: None, "SELECTED": lambda: selected_nodes(cage), "MOVED": lambda: moved_nodes(cage)}[scope]()
    if source is None:  # imported: the boundary nodes slide on the cage's own boundary
        vertices = triangles = None
    else:
        vertices, triangles = surface_arrays(source, depsgraph)
    matrix = np.array(cage.matrix_world, dtype=np.float64)
    to_local = None if np.array_equal(matrix, np.eye(4)) else np.linalg.inv(matrix)
    return ReoptimizeJob(points, hexes, vertices, triangles, config, movable=movable, to_local=to_local,
                         name=cage.name if source is None else source.name, progress=progress, cancel=cancel,
                         finish=finish)


def finish_reoptimize(cage, job):
    """Write a finished :class:`~.worker.ReoptimizeJob` into ``cage`` (main thread, Object Mode):
    node positions, quality attributes and report (its ``reoptimize`` section, warnings and
    deviation from the core). Raises its error (then the cage is unchanged)."""
    from ..core.errors import CancelledError

    if job.cancelled:
        raise CancelledError("optimisation of the cage cancelled; nothing was changed")
    if job.error is not None:
        raise HexMeshError(job.error)
    _require_object_mode(cage, "write the optimised nodes into it")
    result, arrays = job.result, job.arrays
    if len(cage.data.vertices) != result.points.shape[0]:
        raise HexMeshError(f"'{cage.name}' changed while it was optimised; nothing was written")
    sj = result.cell_data["scaled_jacobian"]
    report = _quality_report(cage.hexmesh.report(), result.points, result.hexes, sj)
    if result.report["reoptimize"]["surface"] == "given":  # else it is the distance to the old boundary
        report = _with_deviation(report, result.report["reoptimize"]["deviation"])
    report["reoptimize"] = result.report["reoptimize"]
    report["warnings"] = list(result.report.get("warnings", []))
    report["edited"] = False
    report_json = json.dumps(report, default=_json_default)
    cage_format.write_node_positions(cage.data, arrays["local_points"])
    cage_format.write_quality(cage.data, result.hexes, sj, arrays["edge_ratio"], arrays["hex_centers"])
    cage.hexmesh.report_json = report_json
    return report


def reoptimize_cage(obj, **options):
    """Optimise the nodes of ``obj``'s cage again in the calling thread and write them in;
    returns ``(cage, report)``. ``options`` as for :func:`reoptimize_job`. On any error the
    cage is unchanged."""
    job = reoptimize_job(obj, **options).run()
    cage = cage_of(obj)
    return cage, finish_reoptimize(cage, job)
