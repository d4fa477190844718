"""Abaqus input files (``.inp``) of hexahedra: mesh, sets and the outer surface, nothing else.

Layout (a flat input file without parts, so it can be ``*INCLUDE``-d or imported in CAE)::

    *HEADING
    *NODE                                   id, x, y, z         (id = index + 1)
    *ELEMENT, TYPE=C3D8, ELSET=ALL_HEXES    id, n1, ..., n8     (id = index + 1)
    *NSET, NSET=BOUNDARY_NODES              16 ids per line
    *ELSET, ELSET=BOUNDARY_HEXES            16 ids per line
    *ELSET, ELSET=SOLID_k                   hexes of input solid k - 1 (cell_data["solid"])
    *ELSET, ELSET=_OUTER_Sk, INTERNAL       boundary hexes whose face Sk is on the boundary
    *SURFACE, TYPE=ELEMENT, NAME=OUTER      _OUTER_Sk, Sk       (k = 1..6, non-empty ones)
    *SURFACE, TYPE=ELEMENT, NAME=SOLID_k_OUTER / SOLID_k_CAVITY_j   each closed surface of the
                                            boundary, when there are several (same layout)

Node order: Abaqus C3D8 / C3D8R / C3D8I use the VTK_HEXAHEDRON order, so connectivity is written
as given. Face labels (1-based Abaqus nodes): S1 = 1-2-3-4, S2 = 5-8-7-6, S3 = 1-5-6-2,
S4 = 2-6-7-3, S5 = 3-7-8-4, S6 = 4-8-5-1; these are exactly ``HEX_FACES[k - 1]`` of
:mod:`core.topology` (face index 0..5 -> S1..S6); Abaqus orients element-face surfaces out of
their element, so ``OUTER`` faces out of the mesh.
Coordinates are written with 13 significant digits in scientific notation, trailing zeros
dropped (``-1.234567890123e-05``, ``2.5e+00``; at most 20 characters, the Abaqus limit; relative
error <= 5e-14), in the units given. No section, material or step is written
(add them in CAE or an including file). Of the cell data only the input solid of each hex
(``cell_data["solid"]``, 0-based) is carried, as the element sets ``SOLID_1``, ``SOLID_2``, ...
(one per solid that has hexes: assign each its section); the rest is ignored.
"""

import numpy as np

from ._util import atomic_open
from .hexmesh_formats import (
    boundary_faces,
    boundary_surfaces,
    check_choice,
    clean_title,
    format_id_lines,
    format_rows,
    indices_by_label,
    prepare_hex_mesh,
    solid_numbers_of,
)

EXTENSIONS = (".inp",)
ELEMENT_TYPES = ("C3D8", "C3D8R", "C3D8I")
#: Abaqus face label of each ``HEX_FACES`` index (0..5)
FACE_LABELS = ("S1", "S2", "S3", "S4", "S5", "S6")
_PER_LINE = 16  # Abaqus data lines hold at most 16 entries


def _write_surface(fh, name, owner, local):
    """An element-based ``*SURFACE`` ``name`` of the faces ``(owner hex, local face)`` (sorted by
    hex, then face), through one internal element set ``_<name>_Sk`` per face label."""
    used = []
    for k, label in enumerate(FACE_LABELS):
        owners = owner[local == k]
        if len(owners) == 0:
            continue
        used.append(label)
        fh.write(f"*ELSET, ELSET=_{name}_{label}, INTERNAL\n")
        for text in format_id_lines(owners + 1, _PER_LINE):
            fh.write(text)
    fh.write(f"*SURFACE, TYPE=ELEMENT, NAME={name}\n")
    for label in used:
        fh.write(f"_{name}_{label}, {label}\n")


def write_abaqus(path, points, hexes, cell_data=None, element_type="C3D8", heading=None):
    """Write an Abaqus ``.inp`` file of hexahedra with boundary sets and surface, atomically.

    ``element_type`` is ``"C3D8"`` (default), ``"C3D8R"`` or ``"C3D8I"``. Sets:
    ``NSET=BOUNDARY_NODES`` (nodes on the boundary), ``ELSET=ALL_HEXES``,
    ``ELSET=BOUNDARY_HEXES`` (hexes with at least one boundary face) and the element-based
    surface ``OUTER`` (every boundary face once, by face label); with ``cell_data["solid"]``
    (0-based input solid per hex) also ``ELSET=SOLID_k`` (k = solid + 1) per solid. A boundary
    of several closed surfaces (several solids, a cavity) gets one more surface each, named by
    :func:`.hexmesh_formats.boundary_surfaces` (``SOLID_k_OUTER``, ``SOLID_k_CAVITY_j``: load
    a cavity or one part alone). Other cell data is accepted for a uniform writer signature but
    not written. Raises ValueError for bad arguments.
    """
    element_type = check_choice("element_type", element_type, ELEMENT_TYPES)
    p, h, cells = prepare_hex_mesh(points, hexes, cell_data)
    solid = solid_numbers_of(cells, np.iinfo(np.int32).max)  # names only: any int32 number
    heading = clean_title(heading)
    bf = boundary_faces(h)
    ids = np.arange(1, len(p) + 1, dtype=np.int64)
    eids = np.arange(1, len(h) + 1, dtype=np.int64)
    with atomic_open(path, "w") as fh:
        fh.write(f"*HEADING\n{heading}\n")
        fh.write(
            f"** HexMesh: {len(p)} nodes, {len(h)} {element_type} hexahedra, {len(bf.quads)} boundary faces\n"
            "** node order: Abaqus C3D8 (= VTK_HEXAHEDRON); coordinates in the input units\n"
        )
        fh.write("*NODE\n")
        for text in format_rows("%d, %.13r, %.13r, %.13r\n", [ids, p[:, 0], p[:, 1], p[:, 2]]):
            fh.write(text)
        fh.write(f"*ELEMENT, TYPE={element_type}, ELSET=ALL_HEXES\n")
        h1 = h + 1
        for text in format_rows("%d" + ", %d" * 8 + "\n", [eids, *h1.T]):
            fh.write(text)
        fh.write("*NSET, NSET=BOUNDARY_NODES\n")
        for text in format_id_lines(bf.nodes + 1, _PER_LINE):
            fh.write(text)
        fh.write("*ELSET, ELSET=BOUNDARY_HEXES\n")
        for text in format_id_lines(bf.hexes + 1, _PER_LINE):
            fh.write(text)
        if solid is not None:
            numbers, label = np.unique(solid, return_inverse=True)
            for k, part in zip(numbers.tolist(), indices_by_label(label, numbers.size)):
                fh.write(f"*ELSET, ELSET=SOLID_{k + 1}\n")
                for text in format_id_lines(part + 1, _PER_LINE):
                    fh.write(text)
        _write_surface(fh, "OUTER", bf.owner, bf.local)
        surfaces = boundary_surfaces(p, h, bf, solid)
        if len(surfaces) > 1:  # the closed surfaces one by one (a cavity, each solid's outside)
            for surface in surfaces:
                _write_surface(fh, surface.name, bf.owner[surface.faces], bf.local[surface.faces])
