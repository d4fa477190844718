"""Exodus II (``.exo`` / ``.e``) files of hexahedra, written with the optional ``netCDF4`` package.

Blender does not ship ``netCDF4``; without it :func:`write_exodus` raises a one-line
:class:`~core.errors.HexMeshError` naming the package. The file is a netCDF-3 64-bit-offset
dataset following the Exodus II data model (as read by ParaView/VTK, Cubit, MOOSE, SEACAS):

* coordinates ``coordx/coordy/coordz`` (double, units as given), ``coor_names`` x, y, z;
* one element block (id 1, name ``ALL_HEXES``, ``elem_type`` ``HEX8``): ``connect1`` 1-based.
  Exodus HEX8 node order is VTK_HEXAHEDRON's, written as given;
* node set 1 ``BOUNDARY_NODES`` (``node_ns1``): the boundary nodes, 1-based;
* side set 1 ``OUTER`` (``elem_ss1``/``side_ss1``): every boundary face as (element, side);
  where the boundary has several closed surfaces (several solids, a cavity) also side sets
  2, 3, ... named ``SOLID_k_OUTER`` / ``SOLID_k_CAVITY_j``, one per surface
  (:func:`.hexmesh_formats.boundary_surfaces`, with ``cell_data["solid"]`` when given).
  Exodus HEX8 sides (1-based nodes): 1 = 1-2-6-5, 2 = 2-3-7-6, 3 = 3-4-8-7, 4 = 1-5-8-4,
  5 = 1-4-3-2, 6 = 5-6-7-8, i.e. ``HEX_FACES`` index 0..5 -> side 5, 6, 1, 2, 3, 4;
* cell data as element variables (``name_elem_var``, ``vals_elem_var<i>eb1``, double) at one
  time step (time 0.0); names at most 32 characters.
"""


import numpy as np

from ..errors import HexMeshError
from ._util import atomic_path
from .hexmesh_formats import boundary_faces, boundary_surfaces, clean_title, prepare_hex_mesh, solid_numbers_of

EXTENSIONS = (".exo", ".e")
#: Exodus HEX8 side number of each ``HEX_FACES`` index (0..5)
SIDE_OF_FACE = np.array([5, 6, 1, 2, 3, 4], dtype=np.int32)
LEN_NAME = 33  # 32 characters + NUL
MISSING_MESSAGE = "Exodus II export needs the Python package netCDF4, which is not installed (pip install netCDF4)"


def _netcdf4():
    try:
        import netCDF4
    except ImportError:
        raise HexMeshError(MISSING_MESSAGE) from None
    return netCDF4


def exodus_available():
    """True if the optional ``netCDF4`` package can be imported (Exodus export possible)."""
    try:
        _netcdf4()
    except HexMeshError:
        return False
    return True


def _names(names, length):
    a = np.zeros((len(names), length), dtype="S1")
    for i, name in enumerate(names):
        raw = name.encode("ascii")
        a[i, : len(raw)] = np.frombuffer(raw, dtype="S1")
    return a


def write_exodus(path, points, hexes, cell_data=None, title=None):
    """Write an Exodus II file of hexahedra (HEX8 block, node set, side sets, element variables).

    ``cell_data`` arrays become element variables (names of at most 32 ASCII characters);
    ``cell_data["solid"]`` also names the side sets of the closed boundary surfaces.
    Raises ValueError for bad arguments, HexMeshError if ``netCDF4`` is not installed.
    The file is written to a temporary name next to ``path`` and then renamed (atomic).
    """
    p, h, cell_data = prepare_hex_mesh(points, hexes, cell_data)
    for name in cell_data:
        if len(name) > LEN_NAME - 1 or not name.isascii():
            raise ValueError(f"cell data name {name!r} must be at most {LEN_NAME - 1} ASCII characters for Exodus")
    title = clean_title(title)
    solid = solid_numbers_of(cell_data, np.iinfo(np.int32).max)  # side set names only
    netCDF4 = _netcdf4()
    bf = boundary_faces(h)
    surfaces = boundary_surfaces(p, h, bf, solid)
    side_sets = [("OUTER", np.arange(len(bf.quads)))]
    if len(surfaces) > 1:
        side_sets += [(surface.name, surface.faces) for surface in surfaces]
    with atomic_path(path) as tmp:
        nc = netCDF4.Dataset(tmp, "w", clobber=True, format="NETCDF3_64BIT_OFFSET")
        try:
            _fill(nc, title, p, h, bf, cell_data, side_sets)
        finally:
            nc.close()


def _fill(nc, title, p, h, bf, cell_data, side_sets):
    """The Exodus dataset; ``side_sets`` ``[(name, face indices into bf)]``, ids 1, 2, ..."""
    nc.title = title
    nc.api_version = np.float32(8.11)
    nc.version = np.float32(8.11)
    nc.floating_point_word_size = np.int32(8)
    nc.file_size = np.int32(1)
    nc.maximum_name_length = np.int32(LEN_NAME - 1)
    nc.int64_status = np.int32(0)
    for name, size in [
        ("len_string", 33), ("len_line", 81), ("four", 4), ("len_name", LEN_NAME), ("time_step", None),
        ("num_dim", 3), ("num_nodes", len(p)), ("num_elem", len(h)), ("num_el_blk", 1),
        ("num_node_sets", 1), ("num_side_sets", len(side_sets)), ("num_el_in_blk1", len(h)),
        ("num_nod_per_el1", 8), ("num_nod_ns1", len(bf.nodes)),
        *((f"num_side_ss{k}", len(faces)) for k, (_, faces) in enumerate(side_sets, start=1)),
    ]:
        nc.createDimension(name, size)

    def var(varname, dtype, dims, values, **attrs):
        v = nc.createVariable(varname, dtype, dims)
        for key, value in attrs.items():
            v.setncattr(key, value)
        v[:] = values
        return v

    var("time_whole", "f8", ("time_step",), np.zeros(1))
    var("coor_names", "S1", ("num_dim", "len_name"), _names(["x", "y", "z"], LEN_NAME))
    for k, axis in enumerate("xyz"):
        var(f"coord{axis}", "f8", ("num_nodes",), p[:, k])
    for prefix, dim, labels in [("eb", "num_el_blk", ["ALL_HEXES"]), ("ns", "num_node_sets", ["BOUNDARY_NODES"]),
                                ("ss", "num_side_sets", [name for name, _ in side_sets])]:
        var(f"{prefix}_status", "i4", (dim,), np.ones(len(labels), np.int32))
        var(f"{prefix}_prop1", "i4", (dim,), np.arange(1, len(labels) + 1, dtype=np.int32), name="ID")
        var(f"{prefix}_names", "S1", (dim, "len_name"), _names(labels, LEN_NAME))
    var("connect1", "i4", ("num_el_in_blk1", "num_nod_per_el1"), (h + 1).astype(np.int32), elem_type="HEX8")
    var("node_ns1", "i4", ("num_nod_ns1",), (bf.nodes + 1).astype(np.int32))
    for k, (_, faces) in enumerate(side_sets, start=1):
        var(f"elem_ss{k}", "i4", (f"num_side_ss{k}",), (bf.owner[faces] + 1).astype(np.int32))
        var(f"side_ss{k}", "i4", (f"num_side_ss{k}",), SIDE_OF_FACE[bf.local[faces]])
    if cell_data:
        names = list(cell_data)
        nc.createDimension("num_elem_var", len(names))
        var("name_elem_var", "S1", ("num_elem_var", "len_name"), _names(names, LEN_NAME))
        var("elem_var_tab", "i4", ("num_el_blk", "num_elem_var"), np.ones((1, len(names)), np.int32))
        for i, name in enumerate(names, start=1):
            var(f"vals_elem_var{i}eb1", "f8", ("time_step", "num_el_in_blk1"),
                cell_data[name].astype(np.float64).reshape(1, -1))
