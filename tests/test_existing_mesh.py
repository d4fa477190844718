"""core.reoptimize: optimising the nodes of an existing hex mesh again (the fix step after hand edits)."""

import json

import numpy as np
import pytest

import core
from core import samples
from core.cli import main
from core.distance import TriangleSurfaceDistance
from core.errors import CancelledError, MeshError, SurfaceError
from core.exchange import read_hex_mesh, write_hex_mesh
from core.quality import scaled_jacobian
from core.settings import Settings
from core.surface import Surface


@pytest.fixture(scope="module")
def blob():
    surface = Surface.from_arrays(*samples.blob())
    result = core.generate(surface, Settings(resolution=12, time_budget=6))
    assert result.report["min_sj"] > 0.3
    return surface, result


def _noisy(result, scale=0.01, seed=1):
    p = result.points.copy()
    diagonal = np.linalg.norm(p.max(axis=0) - p.min(axis=0))
    return p + np.random.default_rng(seed).normal(scale=scale * diagonal, size=p.shape)


def _boundary_nodes(hexes):
    from core.topology import boundary_quads

    return np.unique(boundary_quads(hexes)[0])


def test_a_shaken_mesh_becomes_valid_with_its_boundary_on_the_surface(blob):
    surface, result = blob
    shaken = _noisy(result)
    assert np.count_nonzero(scaled_jacobian(shaken, result.hexes) <= 0) > 50
    out = core.reoptimize(shaken, result.hexes, surface, Settings(time_budget=10))
    assert out.stage == "reoptimize"
    assert np.array_equal(out.hexes, result.hexes)
    sj = scaled_jacobian(out.points, out.hexes)
    assert sj.min() > 0.5
    np.testing.assert_array_equal(out.cell_data["scaled_jacobian"], sj)
    dist = TriangleSurfaceDistance(surface.vertices, surface.triangles)
    on = _boundary_nodes(out.hexes)
    assert dist.closest_points(out.points[on])[0].max() < 1e-9
    r = out.report["reoptimize"]
    assert r["n_inverted_before"] > 50 and r["min_sj_before"] < 0
    assert r["n_boundary_nodes"] == on.size and r["n_movable"] == len(shaken)
    assert r["max_surface_projection"] > 0 and r["rescue"] is None
    assert out.report["min_sj"] == pytest.approx(sj.min()) and out.report["n_sj_below_0"] == 0
    json.dumps(out.report)


def test_nodes_that_may_not_move_stay_bit_for_bit(blob):
    surface, result = blob
    shaken = _noisy(result, scale=0.003)
    centre = shaken.mean(axis=0)
    movable = shaken[:, 0] > centre[0]
    out = core.reoptimize(shaken, result.hexes, surface, Settings(time_budget=4), movable=movable)
    np.testing.assert_array_equal(out.points[~movable], shaken[~movable])
    assert np.any(out.points[movable] != shaken[movable])
    assert out.report["reoptimize"]["n_movable"] == int(movable.sum())
    # the hexes with every node movable got better than before
    free = movable[result.hexes].all(axis=1)
    assert scaled_jacobian(out.points, result.hexes)[free].min() > scaled_jacobian(shaken, result.hexes)[free].min()


def test_a_movable_part_is_optimised_on_its_own_minimum(blob):
    # the rest of the mesh stays below the target: the part still reaches it and stops there
    surface, result = blob
    sj0 = result.cell_data["scaled_jacobian"]
    worst = int(np.argmin(sj0))
    far = np.linalg.norm(result.points - result.points[result.hexes[worst]].mean(axis=0), axis=1)
    picked = np.zeros(len(far), bool)
    picked[result.hexes[np.argsort(far[result.hexes].min(axis=1))[-10:]].ravel()] = True  # 10 hexes far away
    from core.topology import grown_by_hex_rings

    movable = grown_by_hex_rings(picked, result.hexes, 1)
    shaken = result.points.copy()
    shaken[picked] = _noisy(result, scale=0.01, seed=2)[picked]
    corner, opposite = result.hexes[worst, 0], result.hexes[worst, 6]  # the worst hex, made worse: fixed
    part = movable[result.hexes].any(axis=1)
    target = min(0.6, sj0[part].min() - 0.01)  # below what the part had, above the rest's minimum
    for pull in (0.3, 0.2, 0.1, 0.05):  # as far towards the opposite corner as keeps it valid
        moved = shaken.copy()
        moved[corner] += pull * (shaken[opposite] - shaken[corner])
        sj_rest = scaled_jacobian(moved, result.hexes)[~part]
        if 0 < sj_rest.min() < target:
            break
    shaken = moved
    assert 0 < sj_rest.min() < target < sj0[part].min() and not movable[corner]
    out = core.reoptimize(shaken, result.hexes, surface, Settings(quality_target=target), movable=movable)
    opt = out.report["reoptimize"]["optimisation"]
    assert opt["stop_reason"] == "target reached" and opt["min_sj_after"] >= target
    assert out.report["reoptimize"]["n_hexes_optimised"] == int(part.sum()) < len(part) // 4
    assert scaled_jacobian(out.points, result.hexes)[part].min() >= target
    assert out.report["min_sj"] == sj_rest.min()
    with pytest.raises(ValueError, match="selects no node"):
        core.reoptimize(shaken, result.hexes, surface, movable=np.zeros(len(shaken), bool))


def test_a_mesh_at_its_quality_target_is_left_as_it_is(blob):
    surface, result = blob
    out = core.reoptimize(result.points, result.hexes, surface, Settings(quality_target=0.3))
    assert out.report["reoptimize"]["optimisation"]["stop_reason"] == "target reached"
    assert np.abs(out.points - result.points).max() < 1e-12
    assert out.report["warnings"] == [] or all("deviation" in w or "from the surface" in w
                                               for w in out.report["warnings"])


def test_runs_are_deterministic(blob):
    surface, result = blob
    shaken = _noisy(result, seed=5)
    a = core.reoptimize(shaken, result.hexes, surface, Settings(time_budget=3))
    b = core.reoptimize(shaken, result.hexes, surface, Settings(time_budget=3))
    np.testing.assert_array_equal(a.points, b.points)


def test_cancel_returns_nothing_and_finish_keeps_the_best_nodes(blob):
    surface, result = blob
    shaken = _noisy(result)
    with pytest.raises(CancelledError, match="cancelled"):
        core.reoptimize(shaken, result.hexes, surface, cancel=lambda: True)
    calls = []

    def finish():
        calls.append(1)
        return len(calls) > 3

    out = core.reoptimize(shaken, result.hexes, surface, Settings(quality_target=0.99), finish=finish)
    assert out.report["reoptimize"]["finished_early"]
    assert out.report["reoptimize"]["optimisation"]["stop_reason"] == "finished on request"
    assert any("finished on request" in w for w in out.report["warnings"])


def test_a_mesh_far_from_the_surface_is_warned_about(blob):
    surface, result = blob
    moved = result.points * 1.3
    out = core.reoptimize(moved, result.hexes, surface, Settings(time_budget=3))
    assert any("is this hex mesh one of this surface" in w for w in out.report["warnings"])


@pytest.mark.parametrize("change, message", [
    (lambda p, h: (p[:, :2], h), r"points must have shape \(V, 3\)"),
    (lambda p, h: (np.where(np.arange(len(p))[:, None] == 3, np.nan, p), h), "1 nodes of the hex mesh have non-finite"),
    (lambda p, h: (p, h[:0]), "has no hexes"),
    (lambda p, h: (p, h[:, :6]), r"\(H, 8\) integer array"),
    (lambda p, h: (p, np.where(h == h.max(), len(p), h)), "node indices must be in"),
    (lambda p, h: (p, np.concatenate([h[:1, [0, 0, 2, 3, 4, 5, 6, 7]], h[1:]])), "repeat a node"),
    (lambda p, h: (p, np.concatenate([h, h[:1]])), "shared by more than two hexes"),
    (lambda p, h: (p, np.concatenate([h[:1, [4, 5, 6, 7, 0, 1, 2, 3]], h[1:]])), "same orientation"),
    (lambda p, h: (p, h[:, [4, 5, 6, 7, 0, 1, 2, 3]]), "the hexes use the other node order"),
])
def test_unusable_meshes_are_refused_with_what_is_wrong(blob, change, message):
    surface, result = blob
    points, hexes = change(result.points, result.hexes)
    with pytest.raises(MeshError, match=message):
        core.reoptimize(points, hexes, surface)


def test_hexes_sharing_only_an_edge_are_refused():
    # the shared edge is in four boundary quads: the boundary is not a closed 2-manifold
    cube = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    points = np.concatenate([cube, cube + [1, 1, 0]])
    second = np.arange(8, 16)
    second[0], second[4] = 2, 6  # its edge (1,1,0)-(1,1,1) is the first cube's
    surface = Surface.from_arrays(*samples.box())
    with pytest.raises(MeshError, match="boundary edges are not in exactly two boundary quads"):
        core.reoptimize(points, np.array([np.arange(8), second]), surface)


def test_bad_settings_movable_and_surface_are_refused(blob):
    surface, result = blob
    with pytest.raises(ValueError, match="movable must be"):
        core.reoptimize(result.points, result.hexes, surface, movable=np.ones(3, bool))
    with pytest.raises(ValueError, match="time_budget"):
        core.reoptimize(result.points, result.hexes, surface, Settings(time_budget=0))
    v, t = samples.blob()
    with pytest.raises(SurfaceError):
        core.reoptimize(result.points, result.hexes, Surface.from_arrays(v, t[1:]))


def test_the_optimize_command_writes_the_mesh_with_its_cell_data(blob, tmp_path, capsys):
    surface, result = blob
    from core.exchange import write_surface

    surface_path, mesh_path, out_path, report_path = (tmp_path / n for n in ("s.raw", "m.vtu", "o.vtu", "r.json"))
    write_surface(str(surface_path), surface.vertices, surface.triangles)
    write_hex_mesh(str(mesh_path), _noisy(result), result.hexes, cell_data=dict(result.cell_data))
    argv = ["optimize", str(mesh_path), "--surface", str(surface_path), "-o", str(out_path), "--time-budget", "5",
            "--report", str(report_path), "-q"]
    assert main(argv) == 0
    line = capsys.readouterr().out
    assert line.startswith("min SJ -") and "-> " in line
    points, hexes, cell_data = read_hex_mesh(str(out_path))
    np.testing.assert_array_equal(hexes, result.hexes)
    assert scaled_jacobian(points, hexes).min() > 0.5
    np.testing.assert_array_equal(cell_data["kind"], result.cell_data["kind"])
    np.testing.assert_array_equal(cell_data["solid"], result.cell_data["solid"])
    report = json.loads(report_path.read_text())
    assert report["reoptimize"]["n_inverted_before"] > 0 and report["surface"] == str(surface_path)
    assert main(argv) == 1  # exists, no --force
    assert "exists" in capsys.readouterr().err
    assert main(["optimize", str(mesh_path), "--surface", str(tmp_path / "none.raw"), "-o", str(tmp_path / "x.vtu")]) == 1
    assert "not found" in capsys.readouterr().err


def test_another_meshers_hex_mesh_of_a_sphere_gets_better():
    # gmsh 4.15 (a test requirement): tetrahedra split into hexes, the unit sphere at size 0.3
    import gmsh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.occ.addSphere(0, 0, 0, 1.0)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.3)
        gmsh.option.setNumber("Mesh.SubdivisionAlgorithm", 2)  # all hexes
        gmsh.model.mesh.generate(3)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        types, _, element_nodes = gmsh.model.mesh.getElements(3)
    finally:
        gmsh.finalize()
    assert list(types) == [5]  # gmsh's hex node order is VTK's
    order = np.argsort(tags)
    hexes = order[np.searchsorted(tags[order], element_nodes[0])].reshape(-1, 8)
    used = np.unique(hexes)
    points, hexes = coords.reshape(-1, 3)[used], np.searchsorted(used, hexes)
    before = scaled_jacobian(points, hexes)
    surface = Surface.from_arrays(*samples.icosphere(1.0, 5))
    out = core.reoptimize(points, hexes, surface, Settings(time_budget=8))
    after = scaled_jacobian(out.points, out.hexes)
    assert before.min() < 0.25 and after.min() > before.min() + 0.15 and after.mean() > before.mean()
    assert out.report["reoptimize"]["deviation"]["max_rel"] < 0.01


def test_without_a_surface_the_boundary_keeps_its_own_shape(blob):
    surface, result = blob
    from core.existing_mesh import boundary_surface

    boundary = _boundary_nodes(result.hexes)
    inner = ~np.isin(np.arange(len(result.points)), boundary)
    shaken = result.points.copy()
    shaken[inner] = _noisy(result, scale=0.02, seed=7)[inner]
    assert scaled_jacobian(shaken, result.hexes).min() < 0
    own = boundary_surface(result.points, result.hexes)
    assert own.triangles.shape[0] == 2 * len(__import__("core.topology").topology.boundary_quads(result.hexes)[0])
    own.check()  # closed, manifold, oriented
    out = core.reoptimize(shaken, result.hexes, None, Settings(time_budget=5))
    assert out.report["reoptimize"]["surface"] == "own boundary"
    assert scaled_jacobian(out.points, out.hexes).min() > 0.4
    dist = TriangleSurfaceDistance(own.vertices, own.triangles)
    assert dist.closest_points(out.points[boundary])[0].max() < 1e-9


def test_a_mesh_tangled_all_over_is_left_to_the_budget(blob, monkeypatch):
    # the unbudgeted untangling (before) and rescue (after) run only for a few inverted hexes
    import core.existing_mesh as existing_mesh

    surface, result = blob
    shaken = _noisy(result)
    n_inverted = int(np.count_nonzero(scaled_jacobian(shaken, result.hexes) <= 0))
    monkeypatch.setattr(existing_mesh, "MAX_UNTANGLED_HEXES", 10)
    out = core.reoptimize(shaken, result.hexes, surface, Settings(time_budget=0.5))
    r = out.report["reoptimize"]
    assert not r["untangled_outside_budget"] and r["untangle"] is None
    assert r["rescue"] is None or r["rescue"]["n_inverted_before"] <= 10  # few left: rescued
    if out.report["n_sj_below_0"]:
        assert any(f"{n_inverted} were inverted as given, more than the 10" in w for w in out.report["warnings"])
    monkeypatch.setattr(existing_mesh, "MAX_UNTANGLED_HEXES", 10_000)
    out = core.reoptimize(shaken, result.hexes, surface, Settings(time_budget=0.5))
    assert out.report["reoptimize"]["untangled_outside_budget"] and out.report["reoptimize"]["untangle"]["rounds"] >= 1


def test_a_self_intersecting_own_boundary_is_refused(blob):
    surface, result = blob
    shaken = _noisy(result, scale=0.05, seed=3)
    with pytest.raises(MeshError, match="own boundary cannot be its surface .*self-intersects.*give the surface"):
        core.reoptimize(shaken, result.hexes, None)
