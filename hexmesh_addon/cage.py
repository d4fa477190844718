"""The hex cage: how a hex mesh lives inside a Blender mesh datablock (format version 1).

Representation
--------------
* **Vertices** are the V hex nodes, in the core's order. ``position`` (float32) holds the
  coordinates in the cage object's local space; the cage object is created with an identity
  transform, so local = world = the source's world space (Blender units). The exact float64
  coordinates are kept bit for bit as three POINT ``INT32_2D`` attributes ``hexmesh_co64_x``,
  ``hexmesh_co64_y``, ``hexmesh_co64_z`` (the two 32-bit halves of each double).
* **Faces**: 6 quads per hex, face ``6 h + k`` is slot ``k`` of hex ``h`` with nodes
  ``hexes[h, HEX_FACES[k]]`` (``core.topology.HEX_FACES``, outward normals). A face shared by
  two hexes therefore appears twice, once per hex, with opposite winding. Blender keeps such
  duplicate faces through drawing, edit mode, saving and loading; only ``Mesh.validate()``
  would merge them, so it is never called. Hex ``h`` is recovered exactly from its faces of
  slot 0 (nodes 0, 3, 2, 1) and slot 1 (nodes 4, 5, 6, 7), located through the FACE attributes
  ``hex_index`` (int) and ``hex_face`` (int8 slot), so reordered faces still decode.
* **Per-hex data** on the FACE domain (each value repeated on the hex's 6 faces):
  ``scaled_jacobian`` and ``edge_ratio`` (float), ``hex_index``, ``hex_face``, ``depth`` (int:
  breadth-first layers from the boundary, 0 = touches it), ``boundary`` (bool: this face is on
  the mesh boundary), ``hex_center`` (float vector, the mean of the 8 nodes) and every per-hex
  array of the core's ``cell_data`` (e.g. ``kind``). POINT: ``scaled_jacobian_min`` (worst
  hex around the node). CORNER: ``quality_color`` (BYTE_COLOR, the active colour attribute)
  so Solid mode shows quality as vertex colour.
* ``mesh["hexmesh_format"] = 1`` marks a cage mesh; the cage *object* links to its source through
  ``object.hexmesh.source`` and keeps the report as JSON in ``object.hexmesh.report_json``.

:func:`read_cage` returns ``(points float64 (V,3), hexes int64 (H,8), cell_data)`` ready for the
core's VTK/VTU writers. Where a vertex was moved in Blender (its float32 position no longer
matches its stored double), the moved position is used.
"""

from __future__ import annotations

import numpy as np

from . import transfer
from .analysis import hexes_from_faces

CAGE_FORMAT = 1
FORMAT_KEY = "hexmesh_format"
COLOR_ATTRIBUTE = "quality_color"
CO64_NAMES = ("hexmesh_co64_x", "hexmesh_co64_y", "hexmesh_co64_z")

#: attribute data type per numpy dtype kind / width for per-face cell data
_FACE_TYPES = {"hex_face": "INT8", "boundary": "BOOLEAN", "hex_center": "FLOAT_VECTOR"}


def _data_type(name, values):
    if name in _FACE_TYPES:
        return _FACE_TYPES[name]
    kind = np.asarray(values).dtype.kind
    if kind == "b":
        return "BOOLEAN"
    if kind in "iu":
        return "INT"
    return "FLOAT"


def is_cage_mesh(mesh):
    return mesh is not None and int(mesh.get(FORMAT_KEY, 0)) >= 1


def write_cage_mesh(mesh, arrays):
    """Fill the empty ``mesh`` from :class:`~.analysis.CageArrays` (see the module docstring)."""
    transfer.write_polygons(mesh, arrays.points, arrays.corner_verts, 4, arrays.edge_verts, arrays.corner_edges)
    bits = arrays.points.view(np.int32).reshape(-1, 3, 2)
    for axis, name in enumerate(CO64_NAMES):
        transfer.set_attribute(mesh, name, "INT32_2D", "POINT", bits[:, axis])
    for name, values in arrays.face_attributes.items():
        transfer.set_attribute(mesh, name, _data_type(name, values), "FACE", values)
    for name, values in arrays.point_attributes.items():
        transfer.set_attribute(mesh, name, _data_type(name, values), "POINT", values)
    if arrays.hex_colors is not None:
        colors = np.repeat(arrays.hex_colors, 24, axis=0)
        transfer.set_attribute(mesh, COLOR_ATTRIBUTE, "BYTE_COLOR", "CORNER", colors)
        mesh.color_attributes.active_color_name = COLOR_ATTRIBUTE
        mesh.color_attributes.render_color_index = mesh.color_attributes.active_color_index
    mesh[FORMAT_KEY] = CAGE_FORMAT
    return mesh


def new_cage_mesh(name, arrays):
    """A new mesh datablock holding ``arrays``; removed again if filling it fails."""
    import bpy

    mesh = bpy.data.meshes.new(name)
    try:
        write_cage_mesh(mesh, arrays)
    except BaseException:
        bpy.data.meshes.remove(mesh)
        raise
    return mesh


def _positions_and_doubles(mesh):
    """``(position (V, 3) float32, stored doubles (V, 3) float64 or None when missing)``."""
    pos = transfer.positions(mesh)
    try:
        bits = np.stack([transfer.get_attribute(mesh, name) for name in CO64_NAMES], axis=1)
    except KeyError:
        return pos, None
    return pos, np.ascontiguousarray(bits, dtype=np.int32).view(np.float64).reshape(-1, 3)


def cage_points(mesh):
    """Node coordinates (V, 3) float64: the stored doubles, or the float32 position where moved."""
    pos, exact = _positions_and_doubles(mesh)
    pos = pos.astype(np.float64)
    if exact is None:
        return pos
    unchanged = np.all(exact.astype(np.float32).astype(np.float64) == pos, axis=1)
    return np.where(unchanged[:, None], exact, pos)


def cage_hexes(mesh):
    """Hex connectivity (H, 8) int64 decoded from the faces; ValueError if the topology was edited."""
    corner_verts, _, loop_total = transfer.polygon_corner_verts(mesh)
    if loop_total.size and np.any(loop_total != 4):
        raise ValueError("the cage has non-quad faces; its topology was edited")
    try:
        hex_index = transfer.get_attribute(mesh, "hex_index")
        hex_face = transfer.get_attribute(mesh, "hex_face")
    except KeyError:
        if len(mesh.polygons) % 6:
            raise ValueError("the cage lost its hex_index/hex_face attributes and has no 6 faces per hex") from None
        hex_index = np.repeat(np.arange(len(mesh.polygons) // 6), 6)
        hex_face = np.tile(np.arange(6), len(mesh.polygons) // 6)
    return hexes_from_faces(corner_verts, hex_index, hex_face)


def cage_cell_data(mesh, hexes_count):
    """Per-hex arrays from the FACE attributes (value of each hex's slot-0 face)."""
    hex_index = transfer.get_attribute(mesh, "hex_index")
    hex_face = transfer.get_attribute(mesh, "hex_face")
    rows = np.flatnonzero(hex_face == 0)
    owners = hex_index[rows]
    out = {}
    skip = {"hex_index", "hex_face", "boundary", "hex_center"}
    for attribute in mesh.attributes:
        if attribute.domain != "FACE" or attribute.name in skip or attribute.name.startswith("."):
            continue
        if attribute.data_type not in ("FLOAT", "INT", "INT8", "BOOLEAN"):
            continue
        values = transfer.get_attribute(mesh, attribute.name)
        per_hex = np.empty(hexes_count, dtype=values.dtype)
        per_hex[owners] = values[rows]
        out[attribute.name] = per_hex
    return out


def read_cage(mesh):
    """``(points float64 (V,3), hexes int64 (H,8), cell_data {name: (H,)})`` of a cage mesh."""
    if not is_cage_mesh(mesh):
        raise ValueError(f"mesh {mesh.name!r} is not a HexMesh cage")
    hexes = cage_hexes(mesh)
    return cage_points(mesh), hexes, cage_cell_data(mesh, hexes.shape[0])


def write_node_positions(mesh, points):
    """Move the cage's nodes to ``points`` (V, 3) float64, local coordinates: ``position`` and the
    exact doubles (the connectivity and every other attribute stay as they are)."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if points.shape[0] != len(mesh.vertices):
        raise ValueError(f"{points.shape[0]} points for a cage of {len(mesh.vertices)} vertices")
    mesh.attributes["position"].data.foreach_set("vector", points.astype(np.float32).ravel())
    bits = points.view(np.int32).reshape(-1, 3, 2)
    for axis, name in enumerate(CO64_NAMES):
        transfer.set_attribute(mesh, name, "INT32_2D", "POINT", bits[:, axis])
    mesh.update()


def write_quality(mesh, hexes, sj, edge_ratio, hex_centers):
    """Rewrite the cage's per-hex quality attributes in place from the cage's ``hexes`` (H, 8)
    (decoded, any node order per hex) and per-hex arrays (H,):
    ``scaled_jacobian``, ``edge_ratio``, ``hex_center`` ((H, 3), local coordinates) on the faces
    (found through ``hex_index``, so reordered faces get their own hex's value),
    ``scaled_jacobian_min`` on the points and the ``quality_color`` corners."""
    from .analysis import point_min, quality_colors

    face_hex = transfer.get_attribute(mesh, "hex_index")
    _, _, loop_total = transfer.polygon_corner_verts(mesh)
    sj = np.asarray(sj, dtype=np.float64)
    transfer.set_attribute(mesh, "scaled_jacobian", "FLOAT", "FACE", sj.astype(np.float32)[face_hex])
    transfer.set_attribute(mesh, "edge_ratio", "FLOAT", "FACE", np.asarray(edge_ratio, dtype=np.float32)[face_hex])
    transfer.set_attribute(mesh, "hex_center", "FLOAT_VECTOR", "FACE",
                           np.asarray(hex_centers, dtype=np.float32)[face_hex])
    transfer.set_attribute(mesh, "scaled_jacobian_min", "FLOAT", "POINT", point_min(hexes, sj, len(mesh.vertices)))
    colors = np.repeat(quality_colors(sj, srgb=True)[face_hex], loop_total, axis=0)
    transfer.set_attribute(mesh, COLOR_ATTRIBUTE, "BYTE_COLOR", "CORNER", colors)
    mesh.color_attributes.active_color_name = COLOR_ATTRIBUTE
    mesh.color_attributes.render_color_index = mesh.color_attributes.active_color_index
    mesh.update()


def moved_nodes(mesh):
    """(V,) bool: the nodes moved since the cage's quality was measured, whose float32
    ``position`` differs from their stored double (rounded to float32). Generate, Update
    Quality and Optimise Cage store the doubles of the positions they measure."""
    pos, exact = _positions_and_doubles(mesh)
    if exact is None:
        return np.zeros(pos.shape[0], dtype=bool)
    return np.any(exact.astype(np.float32) != pos, axis=1)


def moved_node_count(mesh):
    """How many nodes :func:`moved_nodes` finds."""
    return int(np.count_nonzero(moved_nodes(mesh)))
