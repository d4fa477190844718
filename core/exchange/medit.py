"""medit / Gamma Mesh Format ASCII files (``.mesh``) of hexahedra, as read by HexaLab, MMG,
Gmsh and meshio.

Writer::

    MeshVersionFormatted 2          (double precision)
    Dimension 3
    Vertices        V, then "x y z ref" (ref 0)
    Hexahedra       H, then "n1 ... n8 ref" (1-based, ref = hex_ref, + the input solid's
                    0-based number with cell_data["solid"])
    Quadrilaterals  B, then "q1 q2 q3 q4 ref" (the boundary quads, ref 1; where the boundary
                    has several closed surfaces, ref i for the i-th of
                    hexmesh_formats.boundary_surfaces: SOLID_1_OUTER first)
    End

Node order: medit ``Hexahedra`` use the VTK_HEXAHEDRON order (n1-n4 one face, n5-n8 the
opposite face, n1-n5 an edge; a hex with positive Jacobian has n1-n2-n3-n4 counter-clockwise
seen from n5-n8). meshio maps medit hexahedra to its (VTK) hexahedra without permutation,
Gmsh reads them as its type 5 (same order) and HexaLab applies the same permutation to
``.mesh`` and ``.vtk`` hexes, so all read the written order as positive. Boundary quads are
ordered counter-clockwise seen from outside (normal out of the mesh). Coordinates are the
shortest decimals that read back to the same doubles (``%r``), in the units given.

Reader: :func:`read_medit` reads ASCII ``.mesh`` files of hexahedra (ours or made elsewhere):
keywords and numbers are whitespace separated tokens, ``#`` starts a comment. Vertices and
Hexahedra are returned; surface elements, edges, corners, ridges, required entities, normals
and tangents are skipped; tetrahedra, prisms or pyramids are refused (not a hex mesh). If every
hexahedron of a file is inverted (negative Jacobian at its centre: a file written in the mirrored
convention) the reader reorders them to VTK order (positive volumes); mixed orientations are left
as they are.
"""

import warnings

import numpy as np

from ..errors import InputFormatError
from ._util import atomic_open, display_name, read_bytes
from .hexmesh_formats import (boundary_faces, boundary_surfaces, check_positive_id, format_rows, hex_centre_jacobian,
                              prepare_hex_mesh, solid_numbers_of)

EXTENSIONS = (".mesh",)
MAX_REF = np.iinfo(np.int32).max

# sections the reader skips: keyword -> integers/reals per entry
_SKIP = {
    "edges": 3, "triangles": 4, "quadrilaterals": 5, "corners": 1, "ridges": 1,
    "requiredvertices": 1, "requirededges": 1, "requiredtriangles": 1, "requiredquadrilaterals": 1,
    "normals": 3, "normalatvertices": 2, "normalattrianglevertices": 3, "normalatquadrilateralvertices": 3,
    "tangents": 3, "tangentatvertices": 2, "tangentatedges": 3,
}
_REFUSED = ("tetrahedra", "prisms", "pyramids")
_FLIP = np.array([0, 3, 2, 1, 4, 7, 6, 5])  # same hexahedron, mirrored orientation


def write_medit(path, points, hexes, cell_data=None, hex_ref=1):
    """Write an ASCII medit ``.mesh`` file (version 2, 3D) of hexahedra, atomically.

    Every hexahedron gets the reference ``hex_ref`` (an int >= 1), or with ``cell_data["solid"]``
    (0-based input solid per hex) ``hex_ref + solid``; the boundary quads are written as
    ``Quadrilaterals`` with reference 1, or, where the boundary has several closed surfaces,
    with the 1-based position of their surface in
    :func:`.hexmesh_formats.boundary_surfaces` (``SOLID_1_OUTER`` first, then its cavities,
    then the next solid's). Other cell data is accepted but not written.
    Raises ValueError for bad arguments.
    """
    hex_ref = check_positive_id("hex_ref", hex_ref, MAX_REF)
    p, h, cells = prepare_hex_mesh(points, hexes, cell_data)
    solid = solid_numbers_of(cells, MAX_REF - hex_ref + 1)
    ref = np.full(len(h), hex_ref, dtype=np.int64) if solid is None else hex_ref + solid
    bf = boundary_faces(h)
    with atomic_open(path, "w") as fh:
        fh.write(f"MeshVersionFormatted 2\n\nDimension 3\n\nVertices\n{len(p)}\n")
        for text in format_rows("%r %r %r 0\n", [p[:, 0], p[:, 1], p[:, 2]]):
            fh.write(text)
        fh.write(f"\nHexahedra\n{len(h)}\n")
        for text in format_rows("%d %d %d %d %d %d %d %d %d\n", [*(h + 1).T, ref]):
            fh.write(text)
        quad_ref = np.ones(len(bf.quads), dtype=np.int64)
        surfaces = boundary_surfaces(p, h, bf, solid)
        if len(surfaces) > 1:
            for i, surface in enumerate(surfaces, start=1):
                quad_ref[surface.faces] = i
        fh.write(f"\nQuadrilaterals\n{len(bf.quads)}\n")
        for text in format_rows("%d %d %d %d %d\n", [*(bf.quads + 1).T, quad_ref]):
            fh.write(text)
        fh.write("\nEnd\n")


class _Tokens:
    """Whitespace-separated tokens of a byte string, located once with numpy."""

    def __init__(self, data, name):
        self.data, self.name = data, name
        b = np.frombuffer(data, dtype=np.uint8)
        space = (b == 32) | (b == 9) | (b == 10) | (b == 13) | (b == 11) | (b == 12)
        start = ~space
        start[1:] &= space[:-1]
        end = ~space
        end[:-1] &= space[1:]
        self.starts = np.flatnonzero(start)
        self.ends = np.flatnonzero(end) + 1
        self.i = 0

    def line(self, k):
        pos = int(self.starts[k]) if k < len(self.starts) else len(self.data)
        return self.data.count(b"\n", 0, pos) + 1

    def error(self, message, k=None):
        return InputFormatError(f"{self.name} line {self.line(self.i if k is None else k)}: {message}")

    def word(self):
        if self.i >= len(self.starts):
            return None
        w = self.data[self.starts[self.i] : self.ends[self.i]]
        self.i += 1
        return w.decode("ascii", errors="replace")

    def count(self, what):
        w = self.word()
        if w is None or not w.isdigit():
            raise self.error(f"expected the number of {what}, got {w!r}", self.i - 1)
        return int(w)

    def numbers(self, n, what):
        """The next ``n`` tokens as float64."""
        if n == 0:
            return np.zeros(0)
        if self.i + n > len(self.starts):
            raise self.error(f"file ends inside the {what} ({n} numbers expected, {len(self.starts) - self.i} left)")
        chunk = self.data[self.starts[self.i] : self.ends[self.i + n - 1]]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                a = np.fromstring(chunk, sep=" ")
        except (ValueError, DeprecationWarning):
            raise self.error(f"cannot parse the {what} as numbers") from None
        if a.size != n:
            raise self.error(f"cannot parse the {what} as numbers")
        self.i += n
        return a


def _ints(a, what, tok, k):
    if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
        raise tok.error(f"the {what} are not all integers", k)
    return a.astype(np.int64)


def read_medit_data(path):
    """Read an ASCII medit ``.mesh`` hex mesh; returns a dict with ``points`` (V, 3) float64,
    ``hexes`` (H, 8) int64 (0-based, VTK_HEXAHEDRON order), ``cell_data`` ``{"ref": (H,) int32}``,
    ``point_data`` ``{"ref": (V,) int32}``, ``quads`` (Q, 4) int64 and ``quad_ref`` (Q,) int32
    (the file's Quadrilaterals, e.g. our boundary) and ``flipped`` (True if every hexahedron was
    reordered from the mirrored convention)."""
    name = display_name(path)
    data = read_bytes(path)
    if data[:4] in (b"\x01\x00\x00\x00", b"\x00\x00\x00\x01"):
        raise InputFormatError(f"{name}: binary medit files (.meshb) are not supported; convert to ASCII .mesh")
    if b"#" in data:  # comments run to the end of the line
        lines = data.split(b"\n")
        data = b"\n".join(line.split(b"#", 1)[0] for line in lines)
    tok = _Tokens(data, name)
    dim = 3
    points = hexes = None
    point_ref = hex_ref = None
    quads, quad_ref = np.zeros((0, 4), np.int64), np.zeros(0, np.int32)
    seen_version = False
    while True:
        k = tok.i
        word = tok.word()
        if word is None:
            break
        key = word.lower()
        if key == "end":
            break
        if key == "meshversionformatted":
            version = tok.count("the version")
            if version not in (1, 2, 3, 4):
                raise tok.error(f"unsupported MeshVersionFormatted {version}", k)
            seen_version = True
        elif key == "dimension":
            dim = tok.count("dimensions")
            if dim != 3:
                raise tok.error(f"only 3-D meshes can be read (Dimension {dim})", k)
        elif key == "vertices":
            n = tok.count("vertices")
            a = tok.numbers(n * (dim + 1), "vertices").reshape(n, dim + 1)
            points = a[:, :3].copy()
            point_ref = _ints(a[:, 3], "vertex references", tok, k).astype(np.int32)
        elif key in ("hexahedra", "hexaedra"):
            n = tok.count("hexahedra")
            a = _ints(tok.numbers(n * 9, "hexahedra"), "hexahedron entries", tok, k).reshape(n, 9)
            hexes = a[:, :8] - 1
            hex_ref = a[:, 8].astype(np.int32)
        elif key == "quadrilaterals":
            n = tok.count("quadrilaterals")
            a = _ints(tok.numbers(n * 5, "quadrilaterals"), "quadrilateral entries", tok, k).reshape(n, 5)
            quads, quad_ref = a[:, :4] - 1, a[:, 4].astype(np.int32)
        elif key in _REFUSED:
            n = tok.count(key)
            if n:
                raise tok.error(f"the mesh has {n} {key}: only hexahedral meshes can be read", k)
        elif key in _SKIP:
            n = tok.count(key)
            tok.numbers(n * _SKIP[key], key)
        else:
            raise tok.error(f"unsupported medit section {word!r}", k)
    if not seen_version:
        raise InputFormatError(f"{name}: not a medit file (no MeshVersionFormatted)")
    if points is None:
        raise InputFormatError(f"{name}: no Vertices section")
    if hexes is None or len(hexes) == 0:
        raise InputFormatError(f"{name}: no hexahedra (not a hexahedral mesh)")
    for what, conn in (("hexahedra", hexes), ("quadrilaterals", quads)):
        if conn.size and (conn.min() < 0 or conn.max() >= len(points)):
            bad = int(np.count_nonzero(np.any((conn < 0) | (conn >= len(points)), axis=1)))
            raise InputFormatError(f"{name}: {bad} {what} reference vertices outside 1..{len(points)}")
    flipped = False
    if np.all(hex_centre_jacobian(points, hexes) < 0):
        hexes = hexes[:, _FLIP]
        flipped = True
    return {
        "points": points,
        "hexes": hexes,
        "cell_data": {"ref": hex_ref},
        "point_data": {"ref": point_ref},
        "quads": quads,
        "quad_ref": quad_ref,
        "flipped": flipped,
    }


def read_medit(path):
    """Read an ASCII medit ``.mesh`` hex mesh: ``(points (V, 3) float64, hexes (H, 8) int64,
    cell_data {"ref": (H,) int32})``; see :func:`read_medit_data`."""
    d = read_medit_data(path)
    return d["points"], d["hexes"], d["cell_data"]
