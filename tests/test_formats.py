"""Hex-mesh exports (core.exchange.hexmesh_formats and its writers) read back with independent
readers: meshio (.inp .msh .bdf .nas .mesh .vtk .vtu .exo), the gmsh package (.msh .mesh),
VTK's readers (.vtk .vtu .exo) and a small fixed-width parser written here (LS-DYNA).

Checked: coordinates (to the written precision), connectivity (corner Jacobians recomputed
from what the reader returns are positive), set / group names and sizes, boundary faces and
cell data where the format carries them.
"""

import os
import re

import numpy as np
import pytest
from conftest import SURFACES

from core.errors import HexMeshError, InputFormatError
from core.exchange import hexmesh_formats as hf
from core.exchange.hexmesh_formats import (
    HEX_FORMATS,
    boundary_faces,
    hex_format_options,
    read_hex_mesh,
    write_hex_mesh,
)
from core.topology import HEX_FACES, boundary_quads

# corner i of a VTK hexahedron and its three edge neighbours, right-handed
CORNERS = np.array([[0, 1, 3, 4], [1, 2, 0, 5], [2, 3, 1, 6], [3, 0, 2, 7],
                    [4, 7, 5, 0], [5, 4, 6, 1], [6, 5, 7, 2], [7, 6, 4, 3]])
# face definitions from the solvers' manuals (1-based corner numbers)
ABAQUS_FACES = {"S1": (1, 2, 3, 4), "S2": (5, 8, 7, 6), "S3": (1, 5, 6, 2),
                "S4": (2, 6, 7, 3), "S5": (3, 7, 8, 4), "S6": (4, 8, 5, 1)}
EXODUS_SIDES = {1: (1, 2, 6, 5), 2: (2, 3, 7, 6), 3: (3, 4, 8, 7), 4: (1, 5, 8, 4), 5: (1, 4, 3, 2), 6: (5, 6, 7, 8)}


def min_corner_jacobian(points, hexes):
    """Smallest corner Jacobian determinant over all hexes (> 0: right-handed VTK order)."""
    p = np.asarray(points, dtype=float)[np.asarray(hexes)]
    c, a, b, d = (p[:, CORNERS[:, k]] for k in range(4))
    return float(np.linalg.det(np.stack([a - c, b - c, d - c], axis=-1)).min())


def small_mesh():
    """3 x 2 x 2 hexes with anisotropic spacing, an offset and one node moved."""
    nx, ny, nz = 3, 2, 2
    idx = np.arange((nx + 1) * (ny + 1) * (nz + 1)).reshape(nx + 1, ny + 1, nz + 1)
    g = np.stack(np.meshgrid(np.arange(nx + 1.0), np.arange(ny + 1.0), np.arange(nz + 1.0), indexing="ij"), -1)
    points = g.reshape(-1, 3) * [0.37, 0.291, 0.4133] + [-12.3, 4.56, -0.0071]
    points[idx[1, 1, 1]] += [0.031, -0.022, 0.017]  # the interior node moves
    points[idx[3, 2, 2]] += [0.05, 0.04, -0.03]  # and so does a corner
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    hexes = np.stack([idx[i, j, k], idx[i + 1, j, k], idx[i + 1, j + 1, k], idx[i, j + 1, k],
                      idx[i, j, k + 1], idx[i + 1, j, k + 1], idx[i + 1, j + 1, k + 1], idx[i, j + 1, k + 1]], 1)
    cell_data = {"scaled_jacobian": np.linspace(0.25, 1.0, len(hexes)), "kind": (np.arange(len(hexes)) % 3).astype(np.int32)}
    return points, hexes.astype(np.int64), cell_data


class Mesh:
    def __init__(self, points, hexes, cell_data):
        self.points, self.hexes, self.cell_data = points, hexes, cell_data
        self.quads, self.owner = boundary_quads(hexes)
        self.nodes = np.unique(self.quads)
        self.bhexes = np.unique(self.owner)
        # local face of each boundary quad, found by vertex sets (independent of the writers)
        faces = hexes[self.owner][:, HEX_FACES]  # (B, 6, 4)
        match = np.all(np.sort(faces, axis=2) == np.sort(self.quads, axis=1)[:, None, :], axis=2)
        assert np.all(match.sum(axis=1) == 1)
        self.local = match.argmax(axis=1)

    def face_keys(self):
        return {tuple(q) for q in np.sort(self.quads, axis=1).tolist()}


SMALL = Mesh(*small_mesh())


@pytest.fixture(scope="module")
def real():
    if not SURFACES.is_dir():
        pytest.fail(f"shared benchmark surfaces not found at {SURFACES}")
    from core.exchange import read_surface
    from core.pipeline import generate
    from core.settings import Settings

    r = generate(read_surface(SURFACES / "bone_tri.raw"), Settings(stage="dual"))
    return Mesh(r.points, r.hexes, r.cell_data)


@pytest.fixture(params=["small", "real"])
def mesh(request):
    return SMALL if request.param == "small" else request.getfixturevalue("real")


def keys(quads):
    return {tuple(q) for q in np.sort(np.asarray(quads), axis=1).tolist()}


def assert_outward(points, quads, owner, hexes):
    """Every quad's right-hand-rule normal points away from its hex's centre."""
    p = np.asarray(points)
    q = p[np.asarray(quads)]
    n = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])
    away = q.mean(axis=1) - p[hexes[owner]].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", n, away) > 0)


def meshio_cells(m, kind):
    blocks = [c.data for c in m.cells if c.type == kind]
    return np.concatenate(blocks) if blocks else np.zeros((0, 0), int)


# ---------------------------------------------------------------------------------------------
# registry and shared helpers


def test_registry_extensions_and_options():
    assert set(HEX_FORMATS) == {".vtk", ".vtu", ".inp", ".msh", ".bdf", ".nas", ".k", ".key", ".mesh", ".exo", ".e"}
    opts = hex_format_options()
    assert set(opts) == {"vtk", "vtu", "abaqus", "gmsh", "nastran", "lsdyna", "medit", "exodus"}
    assert opts["abaqus"]["options"]["element_type"]["choices"] == ("C3D8", "C3D8R", "C3D8I")
    assert opts["gmsh"]["options"]["version"]["choices"] == ("4.1", "2.2")
    assert hex_format_options(".k") == opts["lsdyna"]
    assert opts["exodus"]["available"] == _has("netCDF4") and opts["abaqus"]["available"]
    assert [e for n, o in opts.items() if o["readable"] for e in o["extensions"]] == [".vtk", ".vtu", ".mesh"]
    hex_format_options("abaqus")["options"].clear()  # a copy
    assert hex_format_options("abaqus")["options"]


def test_boundary_faces_match_topology(real):
    for m in (SMALL, real):
        bf = boundary_faces(m.hexes)
        np.testing.assert_array_equal(bf.quads, m.quads)
        np.testing.assert_array_equal(bf.owner, m.owner)
        np.testing.assert_array_equal(bf.local, m.local)
        np.testing.assert_array_equal(bf.nodes, m.nodes)
        np.testing.assert_array_equal(bf.hexes, m.bhexes)
    assert len(SMALL.quads) == 32 and len(SMALL.nodes) == 34 and len(SMALL.bhexes) == 12


def _awkward_floats(n=3000):
    rng = np.random.default_rng(7)
    return np.concatenate([
        rng.random(n), rng.normal(size=n) * 10.0 ** rng.integers(-99, 99, n),
        np.frombuffer(rng.bytes(8 * n), dtype=np.float64), np.round(rng.normal(size=n) * 1e3, 3),
        [0.0, -0.0, 1.0, 0.1, 0.5, 1e-99, 9.999999999999999e98, 1e99, -1e-100, 5e-324, 1.7976931348623157e308,
         0.30000000000000004, 123456789.5, 1234567.125, 9.99999999995, 9.9999999995e-5, 2.0**-30, 1e16, 2.0**60],
    ])


def test_format_rows_matches_printf():
    x = _awkward_floats()
    x = x[np.isfinite(x)]
    text = "".join(hf.format_rows("%r|%.13r\n", [x, x])).splitlines()
    short, p13 = zip(*(line.split("|") for line in text))
    back = np.array([float(s) for s in short])
    np.testing.assert_array_equal(back.view(np.int64), x.view(np.int64))  # exact round trip, -0.0 included
    assert max(map(len, short)) <= 24
    assert [float(s) for s in p13] == [float("%.12e" % v) for v in x.tolist()] and max(map(len, p13)) <= 20
    for fmt in ("%16.8E", "%16.9E", "%22.14E"):
        sub = x[(np.abs(x) >= 1e-99) & (np.abs(x) < 1e99) | (x == 0)] if fmt == "%16.9E" else x
        got = "".join(hf.format_rows(fmt + "\n", [sub])).splitlines()
        assert got == [fmt % v for v in sub.tolist()]
    ints = np.array([0, 7, 10, 99, 12345678, 2**31, -42, 10**18])
    got = "".join(hf.format_rows("%d;%20d;%%\n", [ints, ints])).splitlines()
    assert got == ["%d;%20d;%%" % (v, v) for v in ints.tolist()]
    assert "".join(hf.format_rows("%r %r\n", [np.array([0.0, 1.5]), np.array([-2.5e-7, 1e300])])) == "0.0 -2.5e-07\n1.5e+00 1e+300\n"
    with pytest.raises(ValueError, match="does not fit in 5 columns"):
        list(hf.format_rows("%5d\n", [np.array([123456])]))
    with pytest.raises(ValueError, match="unsupported conversion"):
        list(hf.format_rows("%s\n", [np.array([1])]))


def _default_options(name):
    return {k: o["default"] for k, o in hex_format_options(name)["options"].items()}


@pytest.mark.parametrize("ext", sorted(HEX_FORMATS))
def test_every_writer_accepts_its_documented_defaults(tmp_path, ext):
    name = hf.hex_format_for_path("x" + ext)
    path = tmp_path / f"m{ext}"
    if name == "exodus" and not _has("netCDF4"):
        with pytest.raises(HexMeshError, match="netCDF4"):
            write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data, **_default_options(name))
        return
    write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data, **_default_options(name))
    assert path.stat().st_size > 0
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left


BAD_INPUTS = {
    "nan": (lambda p, h: (np.where(np.arange(p.size).reshape(p.shape) == 4, np.nan, p), h), "non-finite"),
    "range": (lambda p, h: (p, np.where(h == h.max(), len(p), h)), "outside"),
    "empty": (lambda p, h: (p, h[:0]), "empty"),
    "shape": (lambda p, h: (p, h[:, :4]), r"\(H, 8\)"),
    "float": (lambda p, h: (p, h.astype(float)), "integer"),
}


@pytest.mark.parametrize("ext", [".inp", ".msh", ".bdf", ".k", ".mesh", ".exo", ".vtk", ".vtu"])
@pytest.mark.parametrize("bad", sorted(BAD_INPUTS))
def test_bad_inputs_raise_value_error_and_write_nothing(tmp_path, ext, bad):
    make, message = BAD_INPUTS[bad]
    p, h = make(SMALL.points.copy(), SMALL.hexes.copy())
    with pytest.raises(ValueError, match=message):
        write_hex_mesh(tmp_path / f"m{ext}", p, h)
    assert list(tmp_path.iterdir()) == []


def test_bad_cell_data_and_options(tmp_path):
    path = tmp_path / "m.inp"
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        write_hex_mesh(path, SMALL.points, SMALL.hexes, {"q": np.zeros(5)})
    with pytest.raises(ValueError, match="whitespace"):
        write_hex_mesh(path, SMALL.points, SMALL.hexes, {"a b": np.zeros(12)})
    with pytest.raises(ValueError, match="unknown option.*element"):
        write_hex_mesh(path, SMALL.points, SMALL.hexes, element="C3D8")
    with pytest.raises(ValueError, match="element_type must be one of"):
        write_hex_mesh(path, SMALL.points, SMALL.hexes, element_type="C3D20")
    with pytest.raises(ValueError, match="version 4.1 only"):
        write_hex_mesh(tmp_path / "m.msh", SMALL.points, SMALL.hexes, version="2.2", binary=True)
    with pytest.raises(ValueError, match="part_id"):
        write_hex_mesh(tmp_path / "m.k", SMALL.points, SMALL.hexes, part_id=0)
    with pytest.raises(ValueError, match="unknown hex mesh format"):
        write_hex_mesh(path, SMALL.points, SMALL.hexes, format="step")
    with pytest.raises(InputFormatError, match=r"unsupported hex mesh format \(\.stl\)"):
        write_hex_mesh(tmp_path / "m.stl", SMALL.points, SMALL.hexes)
    with pytest.raises(InputFormatError, match="cannot read hex meshes from .inp"):
        read_hex_mesh(tmp_path / "m.inp")
    assert list(tmp_path.iterdir()) == []


def test_format_argument_overrides_extension(tmp_path):
    path = tmp_path / "deck.txt"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, format="abaqus", element_type="c3d8r")
    assert "*ELEMENT, TYPE=C3D8R, ELSET=ALL_HEXES" in path.read_text()
    write_hex_mesh(path, SMALL.points, SMALL.hexes, format=".k")
    assert path.read_text().startswith("*KEYWORD")


def test_failed_write_leaves_the_old_file(tmp_path, monkeypatch):
    from core.exchange import abaqus

    path = tmp_path / "m.inp"
    path.write_text("old")

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")
        yield  # pragma: no cover

    monkeypatch.setattr(abaqus, "format_id_lines", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_hex_mesh(path, SMALL.points, SMALL.hexes)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["m.inp"]


# ---------------------------------------------------------------------------------------------
# Abaqus


def _abaqus_surface(text):
    m = re.search(r"^\*SURFACE, TYPE=ELEMENT, NAME=(\w+)\n((?:[^*].*\n)*)", text, re.M)
    return m.group(1), [tuple(s.strip() for s in line.split(",")) for line in m.group(2).splitlines()]


@pytest.mark.parametrize("element_type", ["C3D8", "C3D8R", "C3D8I"])
def test_abaqus_small(tmp_path, element_type):
    meshio = pytest.importorskip("meshio")
    path = tmp_path / "m.inp"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data, element_type=element_type)
    text = path.read_text()
    assert f"*ELEMENT, TYPE={element_type}, ELSET=ALL_HEXES\n" in text
    assert max(len(line.split(",")) for line in text.splitlines()) <= 16
    m = meshio.read(path)
    np.testing.assert_allclose(m.points, SMALL.points, rtol=1e-12, atol=0)
    _check_abaqus(m, text, SMALL)


def _check_abaqus(m, text, mesh):
    cells = meshio_cells(m, "hexahedron")
    np.testing.assert_array_equal(cells, mesh.hexes)
    assert min_corner_jacobian(m.points, cells) > 0
    np.testing.assert_array_equal(np.sort(m.point_sets["BOUNDARY_NODES"]), mesh.nodes)
    assert np.concatenate(m.cell_sets["ALL_HEXES"]).size == len(mesh.hexes)
    np.testing.assert_array_equal(np.concatenate(m.cell_sets["BOUNDARY_HEXES"]), mesh.bhexes)
    name, lines = _abaqus_surface(text)
    assert name == "OUTER"
    faces = []
    for elset, label in lines:
        owners = np.concatenate(m.cell_sets[elset])
        faces.append(cells[owners][:, np.array(ABAQUS_FACES[label]) - 1])
    faces = np.concatenate(faces)
    assert len(faces) == len(mesh.quads)
    assert keys(faces) == mesh.face_keys()


def test_abaqus_real(tmp_path, real):
    meshio = pytest.importorskip("meshio")
    path = tmp_path / "bone.inp"
    write_hex_mesh(path, real.points, real.hexes, real.cell_data)
    m = meshio.read(path)
    np.testing.assert_allclose(m.points, real.points, rtol=1e-12, atol=1e-15)
    _check_abaqus(m, path.read_text(), real)


# ---------------------------------------------------------------------------------------------
# Gmsh


def _gmsh_read(path):
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        tags, coords, _ = gmsh.model.mesh.getNodes()
        order = np.argsort(tags)
        points = coords.reshape(-1, 3)[order]
        index = np.empty(int(tags.max()) + 1, dtype=np.int64)
        index[tags[order]] = np.arange(len(tags))
        out = {"points": points}
        for kind, etype, n in (("hexes", 5, 8), ("quads", 3, 4)):
            etags, enodes = gmsh.model.mesh.getElementsByType(etype)
            out[kind] = index[np.asarray(enodes, dtype=np.int64)].reshape(-1, n)
            out[kind + "_tags"] = np.asarray(etags)
        groups = {}
        for dim, tag in gmsh.model.getPhysicalGroups():
            count = 0
            for ent in gmsh.model.getEntitiesForPhysicalGroup(dim, tag):
                count += sum(len(t) for t in gmsh.model.mesh.getElements(dim, ent)[1])
            groups[gmsh.model.getPhysicalName(dim, tag)] = (dim, tag, count)
        out["groups"] = groups
        views = {}
        for v in gmsh.view.getTags():
            name = gmsh.option.getString(f"View[{gmsh.view.getIndex(v)}].Name")
            _, vtags, data, _, _ = gmsh.view.getModelData(v, 0)
            views[name] = dict(zip(np.asarray(vtags).tolist(), np.ravel(data).tolist()))
        out["views"] = views
        return out
    finally:
        gmsh.finalize()


MSH_VARIANTS = {"4.1": {"version": "4.1"}, "4.1-binary": {"version": "4.1", "binary": True}, "2.2": {"version": "2.2"}}


def _check_gmsh_package(path, mesh, exact=True):
    g = _gmsh_read(path)
    np.testing.assert_allclose(g["points"], mesh.points, rtol=0 if exact else 1e-12, atol=0)
    np.testing.assert_array_equal(g["hexes"], mesh.hexes)
    assert min_corner_jacobian(g["points"], g["hexes"]) > 0
    np.testing.assert_array_equal(g["quads"], mesh.quads)
    assert_outward(g["points"], g["quads"], mesh.owner, mesh.hexes)
    assert g["groups"] == {"volume": (3, 1, len(mesh.hexes)), "boundary": (2, 2, len(mesh.quads))}
    return g


@pytest.mark.parametrize("variant", sorted(MSH_VARIANTS))
def test_msh_small(tmp_path, variant):
    path = tmp_path / "m.msh"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data, **MSH_VARIANTS[variant])
    head = path.read_bytes()[:40]
    assert head.startswith(b"$MeshFormat\n" + (b"2.2 0 8" if variant == "2.2" else b"4.1 1 8" if "binary" in variant else b"4.1 0 8"))
    g = _check_gmsh_package(path, SMALL)
    H = len(SMALL.hexes)
    for name, values in SMALL.cell_data.items():
        got = g["views"][name]
        assert [got[t] for t in range(1, H + 1)] == values.astype(float).tolist()
        assert [got[t] for t in range(H + 1, H + len(SMALL.quads) + 1)] == values[SMALL.owner].astype(float).tolist()
    _check_meshio_msh(path, SMALL, cell_data=variant != "2.2")


def _check_meshio_msh(path, mesh, cell_data):
    meshio = pytest.importorskip("meshio")
    if not cell_data:  # meshio 5.3.5's 2.2 reader fails on $ElementData with two cell blocks (meshio #1257)
        text = path.read_text()
        path.write_text(text[: text.index("$ElementData")] if "$ElementData" in text else text)
    m = meshio.read(path)
    np.testing.assert_array_equal(m.points, mesh.points)
    np.testing.assert_array_equal(meshio_cells(m, "hexahedron"), mesh.hexes)
    np.testing.assert_array_equal(meshio_cells(m, "quad"), mesh.quads)
    assert {k: v.tolist() for k, v in m.field_data.items()} == {"volume": [1, 3], "boundary": [2, 2]}
    phys = dict(zip([c.type for c in m.cells], m.cell_data["gmsh:physical"]))
    assert set(phys["hexahedron"]) == {1} and set(phys["quad"]) == {2}
    if cell_data:
        for name, values in mesh.cell_data.items():
            blocks = dict(zip([c.type for c in m.cells], m.cell_data[name]))
            np.testing.assert_array_equal(blocks["hexahedron"], values.astype(float))


@pytest.mark.parametrize("variant", ["4.1", "4.1-binary"])
def test_msh_real(tmp_path, real, variant):
    path = tmp_path / "bone.msh"
    write_hex_mesh(path, real.points, real.hexes, real.cell_data, **MSH_VARIANTS[variant])
    if variant == "4.1":  # the binary variant is read by Gmsh in test_msh_small already
        g = _check_gmsh_package(path, real)
        sj = real.cell_data["scaled_jacobian"]
        got = g["views"]["scaled_jacobian"]
        np.testing.assert_array_equal([got[t] for t in range(1, len(sj) + 1)], sj)
    _check_meshio_msh(path, real, cell_data=True)


def test_msh_entities_are_consistent(tmp_path):
    path = tmp_path / "m.msh"
    write_hex_mesh(path, SMALL.points, SMALL.hexes)
    text = path.read_text()
    ent = text[text.index("$Entities\n") + 10 : text.index("$EndEntities")].splitlines()
    assert ent[0] == "0 0 1 1"
    surf, vol = ent[1].split(), ent[2].split()
    np.testing.assert_array_equal(np.array(vol[1:7], float), np.r_[SMALL.points.min(0), SMALL.points.max(0)])
    assert surf[0] == "1" and surf[7:] == ["1", "2", "0"]  # physical 2, no bounding curves
    assert vol[0] == "1" and vol[7:] == ["1", "1", "1", "1"]  # physical 1, bounded by surface 1


# ---------------------------------------------------------------------------------------------
# Nastran


def _nastran_sets(text):
    """SET1 entries (small field) -> {sid: ids}, with '+' continuation lines."""
    sets, current = {}, None
    for line in text.splitlines():
        if line.startswith("SET1"):
            fields = [line[i : i + 8] for i in range(8, len(line), 8)]
            current = int(fields[0])
            sets[current] = [int(f) for f in fields[1:] if f.strip()]
        elif line.startswith("+") and current is not None:
            sets[current] += [int(line[i : i + 8]) for i in range(8, len(line), 8) if line[i : i + 8].strip()]
        else:
            current = None
    return {k: np.array(v) for k, v in sets.items()}


@pytest.mark.parametrize("ext", [".bdf", ".nas"])
def test_nastran_small(tmp_path, ext):
    meshio = pytest.importorskip("meshio")
    path = tmp_path / f"m{ext}"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data, property_id=7, material_id=3)
    text = path.read_text()
    assert "PSOLID         7       3\n" in text and text.rstrip().endswith("ENDDATA")
    assert max(len(line) for line in text.splitlines() if not line.startswith("$")) <= 80
    m = meshio.read(path)
    _check_nastran(m, text, SMALL)


def _check_nastran(m, text, mesh):
    np.testing.assert_allclose(m.points, mesh.points, rtol=6e-10, atol=1e-99)
    cells = meshio_cells(m, "hexahedron")
    np.testing.assert_array_equal(m.points_id, np.arange(1, len(mesh.points) + 1))
    np.testing.assert_array_equal(cells, mesh.hexes)
    assert min_corner_jacobian(m.points, cells) > 0
    sets = _nastran_sets(text)
    np.testing.assert_array_equal(sets[1], mesh.nodes + 1)
    np.testing.assert_array_equal(sets[2], mesh.bhexes + 1)
    assert "$ SET1 1: BOUNDARY_NODES" in text and "$ SET1 2: BOUNDARY_HEXES" in text


def test_nastran_real(tmp_path, real):
    meshio = pytest.importorskip("meshio")
    path = tmp_path / "bone.bdf"
    write_hex_mesh(path, real.points, real.hexes, real.cell_data)
    _check_nastran(meshio.read(path), path.read_text(), real)


def test_nastran_number_range(tmp_path):
    p = SMALL.points.copy()
    p[0, 0] = 3e-120  # below what 16 columns hold: written as zero
    p[1, 1] = -9.87654321234e98
    write_hex_mesh(tmp_path / "m.bdf", p, SMALL.hexes)
    grid = [line for line in (tmp_path / "m.bdf").read_text().splitlines() if line.startswith("GRID*")]
    assert float(grid[0][40:56]) == 0.0 and grid[1][56:72] == "-9.876543212E+98"
    p[2, 2] = 1e99
    with pytest.raises(ValueError, match="1e99"):
        write_hex_mesh(tmp_path / "m.bdf", p, SMALL.hexes)


# ---------------------------------------------------------------------------------------------
# LS-DYNA (no meshio reader: a fixed-width parser)


def _parse_keyword(text):
    """{keyword: [data lines]} of a keyword file (comments dropped); fails on repeated keywords."""
    blocks, current = {}, None
    for line in text.splitlines():
        if line.startswith("$"):
            continue
        if line.startswith("*"):
            current = line.strip().upper()
            assert current not in blocks, current
            blocks[current] = []
        else:
            blocks[current].append(line)
    return blocks


def _fields(line, width):
    return [line[i : i + width] for i in range(0, len(line), width)]


def _read_lsdyna(path):
    b = _parse_keyword(path.read_text())
    assert list(b)[0] == "*KEYWORD" and list(b)[-1] == "*END"
    nodes = b["*NODE"]
    ids = np.array([int(line[:8]) for line in nodes])
    xyz = np.array([[float(line[8 + 16 * k : 24 + 16 * k]) for k in range(3)] for line in nodes])
    elem = np.array([[int(f) for f in _fields(line, 8)] for line in b["*ELEMENT_SOLID"]])
    part = [int(f) for f in _fields(b["*PART"][1], 10)]
    sets = {}
    for key in ("*SET_NODE_LIST_TITLE", "*SET_SOLID_TITLE", "*SET_SEGMENT_TITLE"):
        title, card1, *rows = b[key]
        ints = [[int(f) for f in _fields(row, 10) if f.strip()] for row in rows]
        sets[key] = (title.strip(), int(card1[:10]), ints)
    return ids, xyz, elem, part, sets


def _check_lsdyna(path, mesh, part_id=1):
    ids, xyz, elem, part, sets = _read_lsdyna(path)
    np.testing.assert_array_equal(ids, np.arange(1, len(mesh.points) + 1))
    np.testing.assert_allclose(xyz, mesh.points, rtol=5.1e-9, atol=0)
    np.testing.assert_array_equal(elem[:, 0], np.arange(1, len(mesh.hexes) + 1))
    assert set(elem[:, 1]) == {part_id} and part[:3] == [part_id] * 3
    hexes = elem[:, 2:] - 1
    np.testing.assert_array_equal(hexes, mesh.hexes)
    assert min_corner_jacobian(xyz, hexes) > 0
    title, sid, rows = sets["*SET_NODE_LIST_TITLE"]
    assert title == "BOUNDARY_NODES" and sid == 1 and max(map(len, rows)) <= 8
    np.testing.assert_array_equal(np.concatenate(rows) - 1, mesh.nodes)
    title, sid, rows = sets["*SET_SOLID_TITLE"]
    assert title == "BOUNDARY_HEXES" and sid == 1
    np.testing.assert_array_equal(np.concatenate(rows) - 1, mesh.bhexes)
    title, sid, rows = sets["*SET_SEGMENT_TITLE"]
    seg = np.array(rows) - 1
    assert title == "OUTER" and sid == 1 and seg.shape == (len(mesh.quads), 4)
    assert keys(seg) == mesh.face_keys()
    assert_outward(xyz, seg, mesh.owner, mesh.hexes)


def test_lsdyna_small(tmp_path):
    path = tmp_path / "m.k"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data, part_id=4, title="bone   model\u00e9")
    text = path.read_text()
    assert "*TITLE\nbone model\n" in text
    assert max(len(line) for line in text.splitlines()) <= 80
    _check_lsdyna(path, SMALL, part_id=4)


def test_lsdyna_real(tmp_path, real):
    path = tmp_path / "bone.key"
    write_hex_mesh(path, real.points, real.hexes)
    _check_lsdyna(path, real)


# ---------------------------------------------------------------------------------------------
# medit


def _check_medit_meshio(path, mesh, hex_ref=1):
    meshio = pytest.importorskip("meshio")
    m = meshio.read(path)
    np.testing.assert_array_equal(m.points, mesh.points)
    cells = meshio_cells(m, "hexahedron")
    np.testing.assert_array_equal(cells, mesh.hexes)
    assert min_corner_jacobian(m.points, cells) > 0
    np.testing.assert_array_equal(meshio_cells(m, "quad"), mesh.quads)
    refs = dict(zip([c.type for c in m.cells], m.cell_data["medit:ref"]))
    assert set(refs["hexahedron"]) == {hex_ref} and set(refs["quad"]) == {1}


def test_medit_small(tmp_path):
    path = tmp_path / "m.mesh"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data, hex_ref=5)
    assert path.read_text().startswith("MeshVersionFormatted 2\n\nDimension 3\n")
    _check_medit_meshio(path, SMALL, hex_ref=5)
    g = _gmsh_read(path)  # Gmsh reads .mesh hexahedra as its type 5
    np.testing.assert_array_equal(g["points"], SMALL.points)
    np.testing.assert_array_equal(g["hexes"], SMALL.hexes)
    assert min_corner_jacobian(g["points"], g["hexes"]) > 0
    p, h, cd = read_hex_mesh(path)
    np.testing.assert_array_equal(p, SMALL.points)
    np.testing.assert_array_equal(h, SMALL.hexes)
    assert cd["ref"].tolist() == [5] * len(h)


def test_medit_real(tmp_path, real):
    path = tmp_path / "bone.mesh"
    write_hex_mesh(path, real.points, real.hexes, real.cell_data)
    _check_medit_meshio(path, real)
    p, h, _ = read_hex_mesh(path)
    np.testing.assert_array_equal(p, real.points)
    np.testing.assert_array_equal(h, real.hexes)


def test_medit_reader_foreign_files(tmp_path):
    from core.exchange.medit import read_medit_data

    p, h = SMALL.points, SMALL.hexes
    rows = "\n".join(" ".join(map(str, r)) + " 3" for r in (h[:, [0, 3, 2, 1, 4, 7, 6, 5]] + 1).tolist())
    verts = "\n".join(f"{x!r} {y!r} {z!r} 0" for x, y, z in p.tolist())
    text = (
        "# a hand-made file\nMeshVersionFormatted 1\nDimension\n3\nVertices\n"
        f"{len(p)}\n{verts}\n  Corners 1 1\nEdges 1\n1 2 0\nHexahedra {len(h)} # mirrored\n{rows}\nEnd\n"
    )
    path = tmp_path / "mirrored.mesh"
    path.write_text(text)
    d = read_medit_data(path)
    assert d["flipped"]
    assert min_corner_jacobian(d["points"], d["hexes"]) > 0
    assert keys(boundary_quads(d["hexes"])[0]) == SMALL.face_keys()
    assert d["cell_data"]["ref"].tolist() == [3] * len(h)

    bad = {
        "tetra.mesh": ("MeshVersionFormatted 2\nDimension 3\nVertices\n1\n0 0 0 0\nTetrahedra\n1\n1 1 1 1 0\nEnd\n", "line 6: the mesh has 1 tetrahedra"),
        "short.mesh": (f"MeshVersionFormatted 2\nDimension 3\nVertices\n{len(p)}\n{verts}\nHexahedra\n2\n1 2 3\n", "file ends inside the hexahedra"),
        "range.mesh": (f"MeshVersionFormatted 2\nDimension 3\nVertices\n{len(p)}\n{verts}\nHexahedra\n1\n1 2 3 4 5 6 7 99 0\nEnd\n", "outside 1..36"),
        "junk.mesh": ("MeshVersionFormatted 2\nDimension 3\nVertices\n1\n0 0 x 0\nEnd\n", "line 5: cannot parse the vertices"),
        "dim2.mesh": ("MeshVersionFormatted 2\nDimension 2\n", "only 3-D meshes"),
        "what.mesh": ("MeshVersionFormatted 2\nDimension 3\nBlobs\n3\n", "unsupported medit section 'Blobs'"),
        "nohex.mesh": ("MeshVersionFormatted 2\nDimension 3\nVertices\n1\n0 0 0 0\nEnd\n", "no hexahedra"),
        "noversion.mesh": ("Dimension 3\nVertices\n1\n0 0 0 0\n", "not a medit file"),
    }
    for name, (content, message) in bad.items():
        (tmp_path / name).write_text(content)
        with pytest.raises(InputFormatError, match=re.escape(message)):
            read_hex_mesh(tmp_path / name)
    with pytest.raises(InputFormatError, match="file not found"):
        read_hex_mesh(tmp_path / "missing.mesh")


# ---------------------------------------------------------------------------------------------
# Exodus II


def _has(module):
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def _vtk_exodus(path):
    exo = pytest.importorskip("vtkmodules.vtkIOExodus")
    from vtkmodules.util.numpy_support import vtk_to_numpy

    R = exo.vtkExodusIIReader
    r = R()
    r.SetFileName(str(path))
    r.UpdateInformation()
    names = {kind: [r.GetObjectName(kind, i) for i in range(r.GetNumberOfObjects(kind))]
             for kind in (R.ELEM_BLOCK, R.NODE_SET, R.SIDE_SET)}
    for kind in (R.NODE_SET, R.SIDE_SET):
        r.SetObjectStatus(kind, 0, 1)
    r.SetAllArrayStatus(R.ELEM_BLOCK, 1)
    r.SetGenerateGlobalNodeIdArray(1)
    r.Update()
    out = {"names": names}
    mb = r.GetOutput()
    for i, key in ((0, "block"), (4, "side_set"), (7, "node_set")):
        g = mb.GetBlock(i).GetBlock(0)
        gid = vtk_to_numpy(g.GetPointData().GetArray("GlobalNodeId")).astype(np.int64) - 1
        conn = vtk_to_numpy(g.GetCells().GetConnectivityArray()).astype(np.int64)
        types = {g.GetCellType(c) for c in range(g.GetNumberOfCells())}
        cd = {g.GetCellData().GetArrayName(k): vtk_to_numpy(g.GetCellData().GetArray(k))
              for k in range(g.GetCellData().GetNumberOfArrays())}
        out[key] = {"points": vtk_to_numpy(g.GetPoints().GetData()), "gid": gid, "conn": gid[conn], "types": types, "cell_data": cd}
    return out


def _check_exodus(path, mesh):
    meshio = pytest.importorskip("meshio")
    m = meshio.read(path)
    np.testing.assert_array_equal(m.points, mesh.points)
    cells = meshio_cells(m, "hexahedron")
    np.testing.assert_array_equal(cells, mesh.hexes)
    assert min_corner_jacobian(m.points, cells) > 0
    np.testing.assert_array_equal(m.point_sets["BOUNDARY_NODES"], mesh.nodes)
    for name, values in mesh.cell_data.items():
        np.testing.assert_array_equal(m.cell_data[name][0], values.astype(float))
    v = _vtk_exodus(path)
    assert list(v["names"].values()) == [["ALL_HEXES"], ["BOUNDARY_NODES"], ["OUTER"]]
    hexes = v["block"]["conn"].reshape(-1, 8)
    np.testing.assert_array_equal(hexes, mesh.hexes)
    assert v["block"]["types"] == {12}
    sides = v["side_set"]["conn"].reshape(-1, 4)
    assert v["side_set"]["types"] == {9} and len(sides) == len(mesh.quads)
    assert keys(sides) == mesh.face_keys()
    assert_outward(mesh.points, sides, mesh.owner, mesh.hexes)  # side order follows the file's order
    np.testing.assert_array_equal(np.sort(v["node_set"]["gid"]), mesh.nodes)
    # the raw side set against the HEX8 side table of the Exodus manual
    import netCDF4

    with netCDF4.Dataset(path) as nc:
        elem, side = nc["elem_ss1"][:] - 1, nc["side_ss1"][:]
        assert nc["connect1"].elem_type == "HEX8"
    table = np.array([EXODUS_SIDES[s] for s in side]) - 1
    faces = mesh.hexes[elem][np.arange(len(elem))[:, None], table]
    np.testing.assert_array_equal(np.sort(faces, 1), np.sort(mesh.quads, 1))


@pytest.mark.parametrize("ext", [".exo", ".e"])
def test_exodus_small(tmp_path, ext):
    path = tmp_path / f"m{ext}"
    if not _has("netCDF4"):
        with pytest.raises(HexMeshError, match=r"^Exodus II export needs the Python package netCDF4, which is not installed"):
            write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data)
        assert list(tmp_path.iterdir()) == []
        return
    write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data, title="small")
    assert oct(os.stat(path).st_mode & 0o777) != "0o600"  # not the temp file's private mode
    _check_exodus(path, SMALL)


def test_exodus_real(tmp_path, real):
    if not _has("netCDF4"):
        pytest.skip("netCDF4 not installed (the error is checked in test_exodus_small)")
    path = tmp_path / "bone.exo"
    write_hex_mesh(path, real.points, real.hexes, real.cell_data)
    _check_exodus(path, real)


def test_exodus_missing_package_message(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_netcdf(name, *args, **kwargs):
        if name == "netCDF4":
            raise ImportError("No module named 'netCDF4'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_netcdf)
    with pytest.raises(HexMeshError) as info:
        write_hex_mesh(tmp_path / "m.exo", SMALL.points, SMALL.hexes)
    assert str(info.value) == "Exodus II export needs the Python package netCDF4, which is not installed (pip install netCDF4)"
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# VTK legacy and XML through the registry


@pytest.mark.parametrize("ext, binary", [(".vtk", False), (".vtk", True), (".vtu", True), (".vtu", False)])
def test_vtk_formats(tmp_path, mesh, ext, binary):
    vtk_io = pytest.importorskip("vtkmodules.vtkIOLegacy")
    xml_io = pytest.importorskip("vtkmodules.vtkIOXML")
    from vtkmodules.util.numpy_support import vtk_to_numpy

    path = tmp_path / f"m{ext}"
    write_hex_mesh(path, mesh.points, mesh.hexes, mesh.cell_data, binary=binary)
    r = vtk_io.vtkUnstructuredGridReader() if ext == ".vtk" else xml_io.vtkXMLUnstructuredGridReader()
    if ext == ".vtk":
        r.ReadAllScalarsOn()
        r.ReadAllFieldsOn()
    r.SetFileName(str(path))
    r.Update()
    g = r.GetOutput()
    pts = vtk_to_numpy(g.GetPoints().GetData())
    conn = vtk_to_numpy(g.GetCells().GetConnectivityArray()).reshape(-1, 8)
    np.testing.assert_array_equal(pts, mesh.points)
    np.testing.assert_array_equal(conn, mesh.hexes)
    assert min_corner_jacobian(pts, conn) > 0
    for name, values in mesh.cell_data.items():
        np.testing.assert_array_equal(vtk_to_numpy(g.GetCellData().GetArray(name)), values)
    p, h, cd = read_hex_mesh(path)
    np.testing.assert_array_equal(p, mesh.points)
    np.testing.assert_array_equal(h, mesh.hexes)
    meshio = pytest.importorskip("meshio")
    np.testing.assert_array_equal(meshio_cells(meshio.read(path), "hexahedron"), mesh.hexes)


# ---------------------------------------------------------------------------------------------
# the input solid of each hex (cell_data["solid"]) in the solver formats

#: solids 0 and 2 (1 has no hexes: its set / property / part is not written)
SOLIDS = np.array([2, 0, 0, 2, 2, 0, 0, 0, 2, 0, 2, 2], dtype=np.int32)


def test_abaqus_writes_an_element_set_per_solid(tmp_path):
    path = tmp_path / "m.inp"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, {"solid": SOLIDS, "kind": SMALL.cell_data["kind"]})
    text = path.read_text()
    sets = {m.group(1): [int(x) for x in re.findall(r"\d+", m.group(2))]
            for m in re.finditer(r"^\*ELSET, ELSET=(SOLID_\d+)\n((?:[^*].*\n)*)", text, re.M)}
    assert sets == {"SOLID_1": (np.flatnonzero(SOLIDS == 0) + 1).tolist(),
                    "SOLID_3": (np.flatnonzero(SOLIDS == 2) + 1).tolist()}
    if _has("meshio"):
        import meshio

        m = meshio.read(path)
        _check_abaqus(m, text, SMALL)
        np.testing.assert_array_equal(np.concatenate(m.cell_sets["SOLID_3"]), np.flatnonzero(SOLIDS == 2))
    write_hex_mesh(path, SMALL.points, SMALL.hexes, SMALL.cell_data)  # no solids: no such set
    assert "SOLID_" not in path.read_text()


def test_nastran_writes_a_property_per_solid(tmp_path):
    path = tmp_path / "m.bdf"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, {"solid": SOLIDS}, property_id=7, material_id=3)
    lines = path.read_text().splitlines()
    assert [line for line in lines if line.startswith("PSOLID")] == ["PSOLID         7       3",
                                                                   "PSOLID         9       3"]
    chexa = [line for line in lines if line.startswith("CHEXA")]
    assert [int(line[8:16]) for line in chexa] == list(range(1, 13))
    assert [int(line[16:24]) for line in chexa] == (7 + SOLIDS).tolist()
    if _has("meshio"):
        import meshio

        _check_nastran(meshio.read(path), path.read_text(), SMALL)


def test_lsdyna_writes_a_part_per_solid(tmp_path):
    path = tmp_path / "m.k"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, {"solid": SOLIDS}, part_id=4, title="axle")
    text = path.read_text()
    parts = re.findall(r"^\*PART\n\$# heading\n(.*)\n\$#.*\n(.{10})(.{10})(.{10})\n", text, re.M)
    assert [(h, int(a), int(b), int(c)) for h, a, b, c in parts] == [("solid 0: axle", 4, 4, 4),
                                                                     ("solid 2: axle", 6, 6, 6)]
    block = text.split("*ELEMENT_SOLID\n", 1)[1].split("\n*", 1)[0].splitlines()[1:]
    elem = np.array([[int(f) for f in _fields(line, 8)] for line in block])
    np.testing.assert_array_equal(elem[:, 0], np.arange(1, 13))
    np.testing.assert_array_equal(elem[:, 1], 4 + SOLIDS)
    np.testing.assert_array_equal(elem[:, 2:] - 1, SMALL.hexes)
    assert max(len(line) for line in text.splitlines()) <= 80


def test_medit_references_are_the_solids(tmp_path):
    path = tmp_path / "m.mesh"
    write_hex_mesh(path, SMALL.points, SMALL.hexes, {"solid": SOLIDS}, hex_ref=5)
    _, h, cd = read_hex_mesh(path)
    np.testing.assert_array_equal(h, SMALL.hexes)
    assert cd["ref"].tolist() == (5 + SOLIDS).tolist()


@pytest.mark.parametrize("ext", [".inp", ".bdf", ".k", ".mesh"])
@pytest.mark.parametrize("bad, message", [
    (np.full(12, -1), r"must lie in 0\.\."), (np.full(12, 0.5), "whole solid numbers"),
    (np.ones(12, dtype=bool), "whole solid numbers"), (np.full(12, np.nan), "whole solid numbers"),
])
def test_bad_solid_numbers_raise_and_write_nothing(tmp_path, ext, bad, message):
    with pytest.raises(ValueError, match=message):
        write_hex_mesh(tmp_path / f"m{ext}", SMALL.points, SMALL.hexes, {"solid": bad})
    assert list(tmp_path.iterdir()) == []


def test_solid_numbers_beyond_the_format_ids_are_refused(tmp_path):
    with pytest.raises(ValueError, match="solid"):
        write_hex_mesh(tmp_path / "m.bdf", SMALL.points, SMALL.hexes, {"solid": np.full(12, 99_999_999)})
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# the closed surfaces of the boundary (a cavity, several solids)


def _grid(n, origin):
    """``(points, hexes)`` of an n[0] x n[1] x n[2] grid of unit hexes at ``origin``."""
    nx, ny, nz = n
    idx = np.arange((nx + 1) * (ny + 1) * (nz + 1)).reshape(nx + 1, ny + 1, nz + 1)
    g = np.stack(np.meshgrid(np.arange(nx + 1.0), np.arange(ny + 1.0), np.arange(nz + 1.0), indexing="ij"), -1)
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    hexes = np.stack([idx[i, j, k], idx[i + 1, j, k], idx[i + 1, j + 1, k], idx[i, j + 1, k],
                      idx[i, j, k + 1], idx[i + 1, j, k + 1], idx[i + 1, j + 1, k + 1], idx[i, j + 1, k + 1]], 1)
    return g.reshape(-1, 3) + origin, hexes


def hollow_block_and_bar():
    """A 3 x 3 x 3 block without its centre hex (a cavity of 6 faces, 54 outer faces) and,
    apart from it, a 2 x 1 x 1 bar (10 faces), the bar's hexes last."""
    p1, h1 = _grid((3, 3, 3), (0.0, 0.0, 0.0))
    h1 = np.delete(h1, 13, axis=0)  # the centre hex (i = j = k = 1)
    p2, h2 = _grid((2, 1, 1), (5.0, 0.0, 0.0))
    return np.concatenate([p1, p2]), np.concatenate([h1, h2 + len(p1)]).astype(np.int64)


def test_boundary_surfaces_are_named_by_their_volume():
    points, hexes = hollow_block_and_bar()
    bf = hf.boundary_faces(hexes)
    found = {s.name: len(s.faces) for s in hf.boundary_surfaces(points, hexes, bf)}
    assert found == {"SOLID_1_OUTER": 54, "SOLID_1_CAVITY_1": 6, "SOLID_2_OUTER": 10}
    assert sorted(np.concatenate([s.faces for s in hf.boundary_surfaces(points, hexes, bf)]).tolist()) == \
        list(range(len(bf.quads)))
    # with solid numbers the names follow them: the bar is solid 0 here
    solid = np.r_[np.ones(26, dtype=np.int32), np.zeros(2, dtype=np.int32)]
    names = [s.name for s in hf.boundary_surfaces(points, hexes, bf, solid)]
    assert names == ["SOLID_1_OUTER", "SOLID_2_OUTER", "SOLID_2_CAVITY_1"]
    cavity = hf.boundary_surfaces(points, hexes, bf, solid)[2]
    np.testing.assert_array_equal(np.unique(bf.quads[cavity.faces]), np.unique(_grid((3, 3, 3), (0, 0, 0))[1][13]))


def _abaqus_surfaces(text):
    """{surface name: set of sorted node tuples of its faces}, read through its element sets."""
    elsets = {m.group(1): [int(x) for x in re.findall(r"\d+", m.group(2))]
              for m in re.finditer(r"^\*ELSET, ELSET=(\w+)(?:, INTERNAL)?\n((?:[^*].*\n)*)", text, re.M)}
    hexes = np.array([[int(x) for x in line.split(",")[1:]] for line in
                      text.split("ELSET=ALL_HEXES\n", 1)[1].split("*", 1)[0].splitlines()]) - 1
    out = {}
    for m in re.finditer(r"^\*SURFACE, TYPE=ELEMENT, NAME=(\w+)\n((?:[^*].*\n)*)", text, re.M):
        faces = []
        for line in m.group(2).splitlines():
            elset, label = (f.strip() for f in line.split(","))
            owners = np.array(elsets[elset]) - 1
            faces.append(hexes[owners][:, np.array(ABAQUS_FACES[label]) - 1])
        out[m.group(1)] = keys(np.concatenate(faces))
    return out


def test_abaqus_and_lsdyna_write_each_closed_surface(tmp_path):
    points, hexes = hollow_block_and_bar()
    bf = hf.boundary_faces(hexes)
    expected = {s.name: keys(bf.quads[s.faces]) for s in hf.boundary_surfaces(points, hexes, bf)}
    write_hex_mesh(tmp_path / "m.inp", points, hexes)
    found = _abaqus_surfaces((tmp_path / "m.inp").read_text())
    assert found == {"OUTER": keys(bf.quads), **expected}
    write_hex_mesh(tmp_path / "m.k", points, hexes)
    text = (tmp_path / "m.k").read_text()
    sets = re.findall(r"^\*SET_SEGMENT_TITLE\n\$# title\n(\w+)\n\$#.*\n(.{10})\n\$#.*\n((?:[ \d]{40}\n)*)", text, re.M)
    assert [(title, int(sid)) for title, sid, _ in sets] == [
        ("OUTER", 1), ("SOLID_1_OUTER", 2), ("SOLID_1_CAVITY_1", 3), ("SOLID_2_OUTER", 4)]
    for (title, _, rows), surface in zip(sets[1:], hf.boundary_surfaces(points, hexes, bf)):
        seg = np.array([[int(f) for f in _fields(row, 10)] for row in rows.splitlines()]) - 1
        assert title == surface.name and keys(seg) == expected[title]
        assert_outward(points, seg, bf.owner[surface.faces], hexes)  # a cavity's faces point into it
    # one closed surface: OUTER alone, as before
    write_hex_mesh(tmp_path / "one.inp", SMALL.points, SMALL.hexes)
    assert list(_abaqus_surfaces((tmp_path / "one.inp").read_text())) == ["OUTER"]


def test_exodus_writes_a_side_set_per_closed_surface(tmp_path):
    netCDF4 = pytest.importorskip("netCDF4")
    from core.exchange.exodus import SIDE_OF_FACE

    points, hexes = hollow_block_and_bar()
    bf = hf.boundary_faces(hexes)
    surfaces = hf.boundary_surfaces(points, hexes, bf)
    path = tmp_path / "m.exo"
    write_hex_mesh(path, points, hexes)
    face_of_side = np.argsort(SIDE_OF_FACE)  # side 1..6 -> HEX_FACES index
    with netCDF4.Dataset(path) as nc:
        names = [b"".join(row.compressed()).decode() for row in nc["ss_names"][:]]
        assert names == ["OUTER"] + [s.name for s in surfaces]
        assert nc["ss_prop1"][:].tolist() == [1, 2, 3, 4]
        for k, name in enumerate(names, start=1):
            owner = np.asarray(nc[f"elem_ss{k}"][:]) - 1
            side = np.asarray(nc[f"side_ss{k}"][:])
            faces = hexes[owner[:, None], np.array(HEX_FACES)[face_of_side[side - 1]]]
            want = bf.quads if k == 1 else bf.quads[surfaces[k - 2].faces]
            assert keys(faces) == keys(want), name
    if _has("vtkmodules.vtkIOExodus"):
        from vtkmodules.vtkIOExodus import vtkExodusIIReader

        assert _vtk_exodus(path)["names"][vtkExodusIIReader.SIDE_SET] == names  # as ParaView reads it


@pytest.mark.parametrize("variant", ["4.1", "4.1-binary"])
def test_msh_has_a_physical_group_per_volume_and_closed_surface(tmp_path, variant):
    points, hexes = hollow_block_and_bar()
    bf = hf.boundary_faces(hexes)
    kind = (np.arange(len(hexes)) % 3).astype(np.int32)
    path = tmp_path / "m.msh"
    write_hex_mesh(path, points, hexes, {"kind": kind}, **MSH_VARIANTS[variant])
    g = _gmsh_read(path)
    assert g["groups"] == {"volume": (3, 1, 28), "boundary": (2, 2, 70), "SOLID_1": (3, 3, 26), "SOLID_2": (3, 4, 2),
                           "SOLID_1_OUTER": (2, 5, 54), "SOLID_1_CAVITY_1": (2, 6, 6), "SOLID_2_OUTER": (2, 7, 10)}
    np.testing.assert_array_equal(g["points"], points)
    # elements come per entity; their tags are still index + 1 (hexes), H + 1 + face (quads)
    np.testing.assert_array_equal(g["hexes"], hexes[g["hexes_tags"] - 1])
    np.testing.assert_array_equal(g["quads"], bf.quads[g["quads_tags"] - len(hexes) - 1])
    assert sorted(g["hexes_tags"].tolist()) == list(range(1, 29))
    got = g["views"]["kind"]
    assert [got[t] for t in range(1, 29)] == kind.astype(float).tolist()
    meshio = pytest.importorskip("meshio")
    m = meshio.read(path)
    assert len(meshio_cells(m, "hexahedron")) == 28 and len(meshio_cells(m, "quad")) == 70
    # with solid numbers the groups follow them (the bar is solid 0 here)
    solid = np.r_[np.ones(26, dtype=np.int32), np.zeros(2, dtype=np.int32)]
    write_hex_mesh(path, points, hexes, {"solid": solid}, **MSH_VARIANTS[variant])
    g = _gmsh_read(path)
    assert {k: v[2] for k, v in g["groups"].items()} == {
        "volume": 28, "boundary": 70, "SOLID_1": 2, "SOLID_2": 26, "SOLID_1_OUTER": 10, "SOLID_2_OUTER": 54,
        "SOLID_2_CAVITY_1": 6}


def test_medit_boundary_references_are_the_closed_surfaces(tmp_path):
    from core.exchange.medit import read_medit_data

    points, hexes = hollow_block_and_bar()
    bf = hf.boundary_faces(hexes)
    surfaces = hf.boundary_surfaces(points, hexes, bf)
    path = tmp_path / "m.mesh"
    write_hex_mesh(path, points, hexes)
    d = read_medit_data(path)
    assert keys(d["quads"]) == keys(bf.quads)
    for i, surface in enumerate(surfaces, start=1):  # SOLID_1_OUTER 1, SOLID_1_CAVITY_1 2, SOLID_2_OUTER 3
        assert keys(d["quads"][d["quad_ref"] == i]) == keys(bf.quads[surface.faces]), surface.name
    assert set(d["quad_ref"].tolist()) == {1, 2, 3}
    write_hex_mesh(path, SMALL.points, SMALL.hexes)  # one closed surface: ref 1, as before
    assert set(read_medit_data(path)["quad_ref"].tolist()) == {1}
