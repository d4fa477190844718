"""Nastran bulk data (``.bdf`` / ``.nas``) of hexahedra: GRID*, CHEXA, PSOLID, SET1.

The file holds ``BEGIN BULK`` ... ``ENDDATA`` (no executive or case control: include it in a
deck of your own, or remove ``BEGIN BULK`` to ``INCLUDE`` it inside one). Entries:

* ``GRID*`` large-field (8 + 4 x 16 + 8 columns, continuation ``*`` line with X3): grid id
  ``index + 1``, blank CP/CD, coordinates as ``%16.9E`` (10 significant digits, relative error
  <= 5e-11), in the units given. Magnitudes below 1e-99 are written as 0.0 (the 16 columns
  have no room for a 3-digit exponent); magnitudes of 1e99 and more are refused (ValueError).
* ``CHEXA`` small-field with one ``+`` continuation: element id ``index + 1``, property
  ``property_id`` (with ``cell_data["solid"]``, the 0-based input solid of each hex:
  ``property_id + solid``, one property per solid), grids G1..G8. Nastran's CHEXA corner
  order is VTK_HEXAHEDRON's (G1-G4 one face, G5-G8 the opposite face, G1-G5 an edge),
  written as given; ids up to 99,999,999.
* ``PSOLID`` ``property_id`` (one per solid that has hexes) referencing ``material_id``: the
  material itself (e.g. ``MAT1``) is not written, define it in your deck.
* Sets: bulk data has no solver-neutral set of element faces, so only id lists are written:
  ``SET1 1`` = the boundary grids, ``SET1 2`` = the boundary elements (hexes with a face on the
  boundary), each with a ``$`` comment naming it. The outer surface as element faces is not
  representable here: use the Abaqus, LS-DYNA, Gmsh or Exodus writers for that (or ``PLOAD4``
  with the SET1 2 elements). Other cell data cannot be carried and is ignored.
"""

import numpy as np

from ._util import atomic_open
from .hexmesh_formats import (
    boundary_faces,
    check_positive_id,
    clean_title,
    format_id_lines,
    format_rows,
    prepare_hex_mesh,
    solid_numbers_of,
)

EXTENSIONS = (".bdf", ".nas")
MAX_ID = 99_999_999  # 8-column integer fields
BOUNDARY_GRIDS_SET = 1
BOUNDARY_ELEMENTS_SET = 2


def _set1(fh, sid, ids):
    """A SET1 entry: SID and up to 7 ids on the first line, 8 per ``+`` continuation line."""
    ids = np.asarray(ids, dtype=np.int64)
    first, rest = ids[:7], ids[7:]
    fh.write(("SET1    %8d" + "%8d" * len(first) + "\n") % (sid, *first.tolist()))
    for text in format_id_lines(rest, 8, item_fmt="%8d", sep="", prefix="+       "):
        fh.write(text)


def write_nastran(path, points, hexes, cell_data=None, property_id=1, material_id=1, title=None):
    """Write Nastran bulk data (GRID*, CHEXA, PSOLID, SET1) of hexahedra, atomically.

    ``property_id`` (PSOLID id of every CHEXA; with ``cell_data["solid"]``, 0-based input
    solid per hex, ``property_id + solid``) and ``material_id`` (the MID every PSOLID
    references; not defined here) are ids in 1..99,999,999. ``SET1 1`` lists the boundary grids,
    ``SET1 2`` the boundary elements. Other cell data is accepted but not written.
    Raises ValueError for bad arguments.
    """
    property_id = check_positive_id("property_id", property_id, MAX_ID)
    material_id = check_positive_id("material_id", material_id, MAX_ID)
    p, h, cells = prepare_hex_mesh(points, hexes, cell_data, max_id=MAX_ID)
    solid = solid_numbers_of(cells, MAX_ID - property_id + 1)
    pid = np.full(len(h), property_id, dtype=np.int64) if solid is None else property_id + solid
    title = clean_title(title, limit=70)
    big = np.abs(p) >= 1e99
    if big.any():
        bad = int(big.any(axis=1).sum())
        raise ValueError(f"{bad} points have coordinates of magnitude >= 1e99 (no room in 16 columns)")
    p = np.where(np.abs(p) < 1e-99, 0.0, p)
    bf = boundary_faces(h)
    ids = np.arange(1, len(p) + 1, dtype=np.int64)
    eids = np.arange(1, len(h) + 1, dtype=np.int64)
    with atomic_open(path, "w") as fh:
        fh.write(
            f"$ {title}\n"
            f"$ HexMesh: {len(p)} grids, {len(h)} CHEXA, {len(bf.quads)} boundary faces\n"
            "$ coordinates in the input units\n"
            "BEGIN BULK\n"
        )
        if solid is None:
            fh.write(f"$ property {property_id}: every CHEXA; material {material_id} is not defined here (add a MAT1)\n")
        else:
            fh.write(f"$ property {property_id} + k: the CHEXA of input solid k (0-based); material {material_id} is not "
                     "defined here (add a MAT1)\n")
        for prop in np.unique(pid).tolist():
            fh.write(f"PSOLID  {prop:8d}{material_id:8d}\n")
        grid_fmt = "GRID*   %16d                %16.9E%16.9E\n*       %16.9E\n"
        for text in format_rows(grid_fmt, [ids, p[:, 0], p[:, 1], p[:, 2]]):
            fh.write(text)
        h1 = h + 1
        for text in format_rows("CHEXA   %8d%8d" + "%8d" * 6 + "\n+       %8d%8d\n", [eids, pid, *h1.T]):
            fh.write(text)
        fh.write(f"$ SET1 {BOUNDARY_GRIDS_SET}: BOUNDARY_NODES, {len(bf.nodes)} grids on the boundary\n")
        _set1(fh, BOUNDARY_GRIDS_SET, bf.nodes + 1)
        fh.write(f"$ SET1 {BOUNDARY_ELEMENTS_SET}: BOUNDARY_HEXES, {len(bf.hexes)} elements with a boundary face\n")
        _set1(fh, BOUNDARY_ELEMENTS_SET, bf.hexes + 1)
        fh.write("ENDDATA\n")
