"""LS-DYNA keyword files (``.k`` / ``.key``) of hexahedra, standard fixed-width format.

Keywords and card formats (``$#`` comment lines name the columns)::

    *KEYWORD
    *TITLE                       title (A80)
    *NODE                        NID I8, X Y Z E16           (NID = index + 1, TC/RC left blank)
    *PART                        heading (A70); PID SECID MID I10 (all = part_id; one part
                                 per input solid, part_id + solid, with cell_data["solid"])
    *ELEMENT_SOLID               EID PID N1..N8, 10 x I8     (EID = index + 1)
    *SET_NODE_LIST_TITLE         BOUNDARY_NODES; SID I10; 8 node ids x I10 per card
    *SET_SOLID_TITLE             BOUNDARY_HEXES; SID I10; 8 element ids x I10 per card
    *SET_SEGMENT_TITLE           OUTER; SID I10; N1..N4 x I10 per segment
    *SET_SEGMENT_TITLE           SOLID_k_OUTER / SOLID_k_CAVITY_j, SID 2, 3, ...: each closed
                                 surface of the boundary, when there are several
    *END

Node order: ``*ELEMENT_SOLID`` 8-node hexes use the VTK_HEXAHEDRON order (N1-N4 one face,
N5-N8 the opposite one), written as given, in the one-card layout (EID PID N1..N8) that every
LS-DYNA version and LS-PrePost read. Segments (boundary quads) are ordered counter-clockwise seen
from outside (right-hand-rule normal out of the mesh), as contact and pressure loads expect.
Precision: coordinates as ``%16.8E`` (9 significant digits: relative error <= 5e-9 of each
coordinate, e.g. 0.5 nm on a 100 mm part), always with a blank column before negative numbers
too, in the units given. Ids up to 99,999,999 (I8). ``*SECTION_SOLID`` and ``*MAT`` with id
``part_id`` are referenced but not written (add them in LS-PrePost or an include file). Of the
cell data only the input solid of each hex (``cell_data["solid"]``, 0-based) is carried, as its
part; the rest is ignored.
"""

import numpy as np

from ._util import atomic_open
from .hexmesh_formats import (
    boundary_faces,
    boundary_surfaces,
    check_positive_id,
    clean_title,
    format_id_lines,
    format_rows,
    prepare_hex_mesh,
    solid_numbers_of,
)

EXTENSIONS = (".k", ".key")
MAX_ID = 99_999_999
SET_ID = 1


def _set_header(fh, keyword, title, sid, columns):
    fh.write(f"*{keyword}_TITLE\n$# title\n{title}\n")
    if keyword == "SET_SOLID":
        fh.write("$#     sid    solver\n")
    else:
        fh.write("$#     sid       da1       da2       da3       da4    solver\n")
    fh.write(f"{sid:10d}\n")
    fh.write("$#" + "".join(f"{c:>10s}" for c in columns)[2:] + "\n")


def write_lsdyna(path, points, hexes, cell_data=None, part_id=1, title=None):
    """Write an LS-DYNA keyword file of hexahedra with boundary sets, atomically.

    All solid elements belong to ``*PART`` ``part_id`` (its section and material ids are
    ``part_id`` too, not defined here); with ``cell_data["solid"]`` (0-based input solid per
    hex) those of solid k to part ``part_id + k`` (section and material ``part_id + k``, one
    ``*PART`` per solid that has hexes). Sets (id 1 each): ``*SET_NODE_LIST`` BOUNDARY_NODES,
    ``*SET_SOLID`` BOUNDARY_HEXES and ``*SET_SEGMENT`` OUTER (the boundary quads, outward); a
    boundary of several closed surfaces gets one more ``*SET_SEGMENT`` each (ids 2, 3, ...,
    titles from :func:`.hexmesh_formats.boundary_surfaces`: ``SOLID_k_OUTER``,
    ``SOLID_k_CAVITY_j``). Other cell data is accepted but not written. Raises ValueError for
    bad arguments.
    """
    part_id = check_positive_id("part_id", part_id, MAX_ID)
    p, h, cells = prepare_hex_mesh(points, hexes, cell_data, max_id=MAX_ID)
    solid = solid_numbers_of(cells, MAX_ID - part_id + 1)
    pid = np.full(len(h), part_id, dtype=np.int64) if solid is None else part_id + solid
    title = clean_title(title, limit=70)
    bf = boundary_faces(h)
    ids = np.arange(1, len(p) + 1, dtype=np.int64)
    eids = np.arange(1, len(h) + 1, dtype=np.int64)
    with atomic_open(path, "w") as fh:
        fh.write(
            "*KEYWORD\n"
            f"$ HexMesh: {len(p)} nodes, {len(h)} hexahedra, {len(bf.quads)} boundary segments\n"
            "$ coordinates in the input units\n"
            f"*TITLE\n{title}\n"
        )
        fh.write("*NODE\n$#   nid               x               y               z      tc      rc\n")
        for text in format_rows("%8d%16.8E%16.8E%16.8E\n", [ids, p[:, 0], p[:, 1], p[:, 2]]):
            fh.write(text)
        for part in np.unique(pid).tolist():
            heading = title if solid is None else clean_title(f"solid {part - part_id}: {title}", limit=70)
            fh.write(
                "*PART\n$# heading\n"
                f"{heading}\n"
                "$#     pid     secid       mid     eosid      hgid      grav    adpopt      tmid\n"
                f"{part:10d}{part:10d}{part:10d}\n"
            )
        fh.write("*ELEMENT_SOLID\n$#   eid     pid      n1      n2      n3      n4      n5      n6      n7      n8\n")
        for text in format_rows("%8d%8d" + "%8d" * 8 + "\n", [eids, pid, *(h + 1).T]):
            fh.write(text)
        _set_header(fh, "SET_NODE_LIST", "BOUNDARY_NODES", SET_ID, [f"nid{i}" for i in range(1, 9)])
        for text in format_id_lines(bf.nodes + 1, 8, item_fmt="%10d", sep=""):
            fh.write(text)
        _set_header(fh, "SET_SOLID", "BOUNDARY_HEXES", SET_ID, [f"k{i}" for i in range(1, 9)])
        for text in format_id_lines(bf.hexes + 1, 8, item_fmt="%10d", sep=""):
            fh.write(text)
        _set_header(fh, "SET_SEGMENT", "OUTER", SET_ID, ["n1", "n2", "n3", "n4"])
        for text in format_rows("%10d%10d%10d%10d\n", list((bf.quads + 1).T)):
            fh.write(text)
        surfaces = boundary_surfaces(p, h, bf, solid)
        if len(surfaces) > 1:  # the closed surfaces one by one (a cavity, each solid's outside)
            for sid, surface in enumerate(surfaces, start=SET_ID + 1):
                _set_header(fh, "SET_SEGMENT", surface.name, sid, ["n1", "n2", "n3", "n4"])
                for text in format_rows("%10d%10d%10d%10d\n", list((bf.quads[surface.faces] + 1).T)):
                    fh.write(text)
        fh.write("*END\n")
