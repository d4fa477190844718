"""Gmsh ``.msh`` files of hexahedra: format 4.1 (ASCII or binary) and 2.2 (ASCII).

(Named ``msh`` so that it does not shadow the ``gmsh`` Python package.)

Content: nodes with tags ``1..V`` (``index + 1``), the hexes as elements of type 5 (8-node
hexahedron, tags ``1..H``) and the boundary quads as elements of type 3 (4-node quadrangle,
tags ``H+1..H+B``, nodes ordered so that the right-hand-rule normal points out of the mesh).
Gmsh's type 5 node order is VTK_HEXAHEDRON's, so connectivity is written as given.
Physical groups (``$PhysicalNames``): ``"volume"`` (dimension 3, tag 1) holds the hexes,
``"boundary"`` (dimension 2, tag 2) the boundary quads. Version 4.1 writes a consistent
``$Entities`` section: one discrete surface (tag 1, physical 2) bounding one volume (tag 1,
physical 1), with their bounding boxes; every node is classified on the volume. Where the
boundary has several closed surfaces (several solids, a cavity), 4.1 files have one volume
entity per volume (solid of ``cell_data["solid"]``, else face-connected component) and one
surface entity per closed surface, each also in a physical group of its own (tags 3, 4, ...:
``SOLID_k``, then ``SOLID_k_OUTER`` / ``SOLID_k_CAVITY_j``,
:func:`.hexmesh_formats.boundary_surfaces`), bounded by its surfaces; a node is classified on
the first volume that uses it; elements come per entity, with the same tags. In 2.2 the
elementary tags are the same (volume 1, surface 1) and only the two groups are written. Cell data become ``$ElementData`` views (one
per array, time 0, one component, integers and booleans as doubles) on every element: each
boundary quad carries the value of its hex (readers such as meshio need a value per element).

Coordinates: ASCII files use the shortest decimal that reads back to the same double (``%r``),
binary files the doubles themselves (little-endian, ``size_t`` = 8 bytes), in the units given.
"""

from dataclasses import dataclass, field

import numpy as np

from ._util import atomic_open
from .hexmesh_formats import (boundary_faces, boundary_surfaces, check_choice, format_rows, hex_volumes,
                              indices_by_label, prepare_hex_mesh, solid_numbers_of)

EXTENSIONS = (".msh",)
VERSIONS = ("4.1", "2.2")
GMSH_HEXAHEDRON = 5
GMSH_QUADRANGLE = 3
VOLUME_TAG = 1  #: physical tag of the "volume" group (dimension 3)
BOUNDARY_TAG = 2  #: physical tag of the "boundary" group (dimension 2)


@dataclass
class _Entity:
    """One 4.1 entity: its tag, bounding box, physical tags, the elements it holds (hex or
    boundary-face indices), and for a volume the tags of its bounding surfaces and its nodes."""

    tag: int
    bbox: np.ndarray
    physicals: list
    elements: np.ndarray
    bounded_by: list = field(default_factory=list)
    nodes: np.ndarray | None = None


@dataclass
class _Layout:
    """Physical groups ``names`` ``[(dim, tag, name)]`` and the entities of a 4.1 file."""

    names: list
    volumes: list
    surfaces: list


def _layout(p, h, bf, solid):
    """One volume and one surface entity (physicals "volume" and "boundary") when the boundary
    is one closed surface; else one volume entity per volume and one surface entity per closed
    surface (:func:`.hexmesh_formats.boundary_surfaces`), each also in a physical group of its
    own name (``SOLID_k``; ``SOLID_k_OUTER`` / ``SOLID_k_CAVITY_j``)."""
    names = [(2, BOUNDARY_TAG, "boundary"), (3, VOLUME_TAG, "volume")]
    surfaces = boundary_surfaces(p, h, bf, solid)
    if len(surfaces) == 1:
        return _Layout(names, [_Entity(1, _bbox(p), [VOLUME_TAG], np.arange(len(h)), [1], np.arange(len(p)))],
                       [_Entity(1, _bbox(p[bf.nodes]), [BOUNDARY_TAG], np.arange(len(bf.quads)))])
    volume = hex_volumes(h, solid)
    numbers = np.unique(volume)
    # every node in one volume entity: the lowest volume it is used by (unused nodes: the first)
    node_volume = np.full(len(p), numbers.size, dtype=np.int64)
    np.minimum.at(node_volume, h.ravel(), np.repeat(np.searchsorted(numbers, volume), 8))
    node_volume[node_volume == numbers.size] = 0
    tag = BOUNDARY_TAG + 1
    volumes = []
    hexes_of = indices_by_label(np.searchsorted(numbers, volume), numbers.size)
    nodes_of = indices_by_label(node_volume, numbers.size)
    for j, v in enumerate(numbers.tolist()):
        names.append((3, tag, f"SOLID_{v + 1}"))
        volumes.append(_Entity(j + 1, _bbox(p[np.unique(h[hexes_of[j]])]), [VOLUME_TAG, tag], hexes_of[j], [],
                               nodes_of[j]))
        tag += 1
    out = []
    for i, surface in enumerate(surfaces):
        names.append((2, tag, surface.name))
        out.append(_Entity(i + 1, _bbox(p[np.unique(bf.quads[surface.faces])]), [BOUNDARY_TAG, tag], surface.faces))
        volumes[int(np.searchsorted(numbers, surface.volume))].bounded_by.append(i + 1)
        tag += 1
    return _Layout(sorted(names), volumes, out)


def _physical_names(layout):
    rows = "".join(f'{dim} {tag} "{name}"\n' for dim, tag, name in layout.names)
    return f"$PhysicalNames\n{len(layout.names)}\n{rows}$EndPhysicalNames\n"


def _bbox(p):
    return np.concatenate([p.min(axis=0), p.max(axis=0)])


def _element_data_header(name, n):
    return f'$ElementData\n1\n"{name}"\n1\n0\n3\n0\n1\n{n}\n'


def _with_quads(values, bf):
    """Values of the hexes followed by those of the boundary quads (= their owner hex's)."""
    v = values.astype(np.float64)
    return np.concatenate([v, v[bf.owner]])


def _write_ascii(fh, version, p, h, bf, cell_data, solid):
    H, B = len(h), len(bf.quads)
    ids = np.arange(1, len(p) + 1, dtype=np.int64)
    eids = np.arange(1, H + 1, dtype=np.int64)
    qids = np.arange(H + 1, H + B + 1, dtype=np.int64)
    fh.write(f"$MeshFormat\n{version} 0 8\n$EndMeshFormat\n")
    if version == "4.1":
        layout = _layout(p, h, bf, solid)
        fh.write(_physical_names(layout))
        fh.write(f"$Entities\n0 0 {len(layout.surfaces)} {len(layout.volumes)}\n")
        for e in layout.surfaces:
            fh.write((f"{e.tag}" + " %r" * 6) % tuple(e.bbox.tolist())
                     + f" {len(e.physicals)} {' '.join(map(str, e.physicals))} 0\n")
        for e in layout.volumes:
            fh.write((f"{e.tag}" + " %r" * 6) % tuple(e.bbox.tolist())
                     + f" {len(e.physicals)} {' '.join(map(str, e.physicals))}"
                     + f" {len(e.bounded_by)} {' '.join(map(str, e.bounded_by))}\n")
        fh.write("$EndEntities\n")
        fh.write(f"$Nodes\n{len(layout.volumes)} {len(p)} 1 {len(p)}\n")
        for e in layout.volumes:
            fh.write(f"3 {e.tag} 0 {len(e.nodes)}\n")
            for text in format_rows("%d\n", [ids[e.nodes]]):
                fh.write(text)
            q = p[e.nodes]
            for text in format_rows("%r %r %r\n", [q[:, 0], q[:, 1], q[:, 2]]):
                fh.write(text)
        fh.write("$EndNodes\n")
        fh.write(f"$Elements\n{len(layout.volumes) + len(layout.surfaces)} {H + B} 1 {H + B}\n")
        for e in layout.volumes:
            fh.write(f"3 {e.tag} {GMSH_HEXAHEDRON} {len(e.elements)}\n")
            for text in format_rows("%d" + " %d" * 8 + "\n", [eids[e.elements], *(h[e.elements] + 1).T]):
                fh.write(text)
        for e in layout.surfaces:
            fh.write(f"2 {e.tag} {GMSH_QUADRANGLE} {len(e.elements)}\n")
            for text in format_rows("%d" + " %d" * 4 + "\n", [qids[e.elements], *(bf.quads[e.elements] + 1).T]):
                fh.write(text)
        fh.write("$EndElements\n")
    else:
        fh.write(_physical_names(_Layout([(2, BOUNDARY_TAG, "boundary"), (3, VOLUME_TAG, "volume")], [], [])))
        fh.write(f"$Nodes\n{len(p)}\n")
        for text in format_rows("%d %r %r %r\n", [ids, p[:, 0], p[:, 1], p[:, 2]]):
            fh.write(text)
        fh.write(f"$EndNodes\n$Elements\n{H + B}\n")
        for text in format_rows(f"%d {GMSH_HEXAHEDRON} 2 {VOLUME_TAG} 1" + " %d" * 8 + "\n", [eids, *(h + 1).T]):
            fh.write(text)
        quad_fmt = f"%d {GMSH_QUADRANGLE} 2 {BOUNDARY_TAG} 1" + " %d" * 4 + "\n"
        for text in format_rows(quad_fmt, [qids, *(bf.quads + 1).T]):
            fh.write(text)
        fh.write("$EndElements\n")
    tags = np.arange(1, H + B + 1, dtype=np.int64)
    for name, values in cell_data.items():
        fh.write(_element_data_header(name, H + B))
        for text in format_rows("%d %r\n", [tags, _with_quads(values, bf)]):
            fh.write(text)
        fh.write("$EndElementData\n")


def _write_binary(fh, p, h, bf, cell_data, solid):
    H, B, V = len(h), len(bf.quads), len(p)
    size_t, i4, f8 = np.dtype("<u8"), np.dtype("<i4"), np.dtype("<f8")

    def sizes(*values):
        return np.array(values, dtype=size_t).tobytes()

    def ints(*values):
        return np.array(values, dtype=i4).tobytes()

    layout = _layout(p, h, bf, solid)
    fh.write(b"$MeshFormat\n4.1 1 8\n" + ints(1) + b"\n$EndMeshFormat\n")
    fh.write(_physical_names(layout).encode("ascii"))
    fh.write(b"$Entities\n" + sizes(0, 0, len(layout.surfaces), len(layout.volumes)))
    for e in layout.surfaces:
        fh.write(ints(e.tag) + e.bbox.astype(f8).tobytes() + sizes(len(e.physicals)) + ints(*e.physicals) + sizes(0))
    for e in layout.volumes:
        fh.write(ints(e.tag) + e.bbox.astype(f8).tobytes() + sizes(len(e.physicals)) + ints(*e.physicals)
                 + sizes(len(e.bounded_by)) + ints(*e.bounded_by))
    fh.write(b"\n$EndEntities\n")
    fh.write(b"$Nodes\n" + sizes(len(layout.volumes), V, 1, V))
    for e in layout.volumes:
        fh.write(ints(3, e.tag, 0) + sizes(len(e.nodes)))
        fh.write((e.nodes + 1).astype(size_t).tobytes())
        fh.write(np.ascontiguousarray(p[e.nodes], dtype=f8).tobytes())
    fh.write(b"\n$EndNodes\n")
    fh.write(b"$Elements\n" + sizes(len(layout.volumes) + len(layout.surfaces), H + B, 1, H + B))
    for e in layout.volumes:
        conn = np.empty((len(e.elements), 9), dtype=size_t)
        conn[:, 0] = e.elements + 1
        conn[:, 1:] = h[e.elements] + 1
        fh.write(ints(3, e.tag, GMSH_HEXAHEDRON) + sizes(len(e.elements)) + conn.tobytes())
    for e in layout.surfaces:
        quads = np.empty((len(e.elements), 5), dtype=size_t)
        quads[:, 0] = H + 1 + e.elements
        quads[:, 1:] = bf.quads[e.elements] + 1
        fh.write(ints(2, e.tag, GMSH_QUADRANGLE) + sizes(len(e.elements)) + quads.tobytes())
    fh.write(b"\n$EndElements\n")
    record = np.dtype([("tag", i4), ("value", f8)])  # packed: 12 bytes per element
    for name, values in cell_data.items():
        fh.write(_element_data_header(name, H + B).encode("ascii"))
        rows = np.empty(H + B, dtype=record)
        rows["tag"] = np.arange(1, H + B + 1)
        rows["value"] = _with_quads(values, bf)
        fh.write(rows.tobytes() + b"\n$EndElementData\n")


def write_msh(path, points, hexes, cell_data=None, version="4.1", binary=False):
    """Write a Gmsh ``.msh`` file of hexahedra plus the boundary quads, atomically.

    ``version`` ``"4.1"`` (default) or ``"2.2"``; ``binary=True`` writes a binary 4.1 file
    (ValueError with 2.2). Physical groups ``"volume"`` (hexes) and ``"boundary"`` (boundary
    quads), in 4.1 also one per volume and per closed surface when the boundary has several; ``cell_data`` arrays become ``$ElementData`` (quads get their hex's value; names must not contain
    double quotes). Raises ValueError for bad arguments.
    """
    version = check_choice("version", str(version), VERSIONS)
    if not isinstance(binary, (bool, np.bool_)):
        raise ValueError(f"binary must be True or False, got {binary!r}")
    if binary and version != "4.1":
        raise ValueError("binary .msh files are written in version 4.1 only")
    p, h, cell_data = prepare_hex_mesh(points, hexes, cell_data)
    for name in cell_data:
        if '"' in name:
            raise ValueError(f"cell data name {name!r} must not contain double quotes")
    solid = solid_numbers_of(cell_data, np.iinfo(np.int32).max)  # group names only: any int32 number
    bf = boundary_faces(h)
    if binary:
        with atomic_open(path, "wb") as fh:
            _write_binary(fh, p, h, bf, cell_data, solid)
    else:
        with atomic_open(path, "w") as fh:
            _write_ascii(fh, version, p, h, bf, cell_data, solid)
