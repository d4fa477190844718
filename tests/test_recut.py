"""Re-cut of the worst near-surface spot (core/recut.py) and its use in the final stage."""

import numpy as np
import pytest

from conftest import SURFACES
from core.exchange import read_surface
from core.pipeline import generate
from core.recut import face_neighbours_outside, recut_additions, worst_buffer_owners, worst_spot
from core.samples import icosphere
from core.settings import Settings
from core.surface import Surface
from core.topology import boundary_quads


def grid_hexes(nx, ny, nz):
    """Unit-cube hexes of an nx x ny x nz block, VTK order, x fastest; ``(points, hexes)``."""
    idx = np.arange((nx + 1) * (ny + 1) * (nz + 1)).reshape(nz + 1, ny + 1, nx + 1)
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    k, j, i = k.ravel(), j.ravel(), i.ravel()
    hexes = np.stack(
        [idx[k, j, i], idx[k, j, i + 1], idx[k, j + 1, i + 1], idx[k, j + 1, i],
         idx[k + 1, j, i], idx[k + 1, j, i + 1], idx[k + 1, j + 1, i + 1], idx[k + 1, j + 1, i]], axis=1)
    z, y, x = np.meshgrid(np.arange(nz + 1), np.arange(ny + 1), np.arange(nx + 1), indexing="ij")
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1).astype(float), hexes


def test_worst_spot_is_the_low_set_connected_to_the_minimum():
    _, hexes = grid_hexes(7, 1, 1)  # a row: consecutive hexes share a face
    sj = np.array([0.601, 0.602, 0.9, 0.6, 0.603, 0.9, 0.604])
    assert worst_spot(sj, hexes).tolist() == [3, 4]  # 0, 1 and 6 are low but not connected to 3
    assert worst_spot(sj, hexes, band=0.5).tolist() == list(range(7))


def test_owners_are_the_core_hexes_under_the_worst_buffer_hexes():
    # a row of 3 core hexes then 4 buffer hexes on quads owned by core hexes 2, 0, 2, 1
    _, hexes = grid_hexes(7, 1, 1)
    quad_owner = np.array([2, 0, 2, 1])
    sj = np.array([0.9, 0.8, 0.9, 0.61, 0.7, 0.603, 0.6])
    assert worst_buffer_owners(sj, hexes, 3, quad_owner).tolist() == [1, 2]  # buffer hexes 5, 6
    sj[3] = 0.601  # low too, but apart from the spot of hex 6
    assert worst_buffer_owners(sj, hexes, 3, quad_owner).tolist() == [1, 2]


def test_no_owner_when_the_worst_spot_is_inside_the_core():
    _, hexes = grid_hexes(5, 1, 1)
    sj = np.array([0.5, 0.8, 0.9, 0.7, 0.7])
    assert worst_buffer_owners(sj, hexes, 3, np.array([0, 1])).size == 0


def test_face_neighbours_outside_the_core():
    _, hexes = grid_hexes(4, 1, 1)  # a row of 4 hexes: 0 1 2 3
    kept = np.array([True, True, False, False])
    assert face_neighbours_outside(hexes, kept, [1]).tolist() == [2]
    assert face_neighbours_outside(hexes, kept, [0]).tolist() == []  # hex 1 is kept
    assert face_neighbours_outside(hexes, kept, []).tolist() == []
    # an edge or vertex neighbour is not a face neighbour
    _, block = grid_hexes(2, 2, 1)  # hexes 0 1 / 2 3 in x-y; 0 and 3 share only an edge
    assert face_neighbours_outside(block, np.array([True, False, False, False]), [0]).tolist() == [1, 2]
    assert face_neighbours_outside(block, np.array([True, True, True, False]), [0]).tolist() == []


def test_recut_additions_fill_next_to_the_worst_buffer_hex():
    points, dual = grid_hexes(3, 3, 1)  # 9 dual hexes, centre is 4
    kept = np.zeros(9, dtype=bool)
    kept[[1, 3, 4]] = True  # an L-shaped core: 4 with neighbours 1 and 3
    core_dual_index = np.flatnonzero(kept)  # core hex k is dual hex [1, 3, 4][k]
    core = dual[core_dual_index]
    _, owner = boundary_quads(core)
    # the finished mesh: core hexes then one (here: disjoint, dummy-node) buffer hex per quad
    buffer = 1000 + np.arange(8 * len(owner)).reshape(-1, 8)
    mesh = np.concatenate([core, buffer])
    sj = np.ones(3 + len(owner))
    under_centre = np.flatnonzero(owner == 2)  # buffer hexes standing on the centre hex
    sj[3 + under_centre[0]] = 0.4
    adds = recut_additions(sj, mesh, 3, owner, core_dual_index, dual, kept)
    assert adds.tolist() == [5, 7]  # the centre's cleared face neighbours (1 and 3 are core)
    sj[:] = 1.0
    sj[0] = 0.4  # worst hex inside the core: nothing to re-cut
    assert recut_additions(sj, mesh, 3, owner, core_dual_index, dual, kept).size == 0


def assert_best_attempt_kept(result):
    """Every kept attempt (re-cut, refinement, resumed optimisation) raised the minimum, and
    the mesh returned is the last kept one (or the first mesh), at least as good as any
    rejected attempt. The attempts of a branch follow the attempt that started it (``branch``
    set) and their ``kept`` is relative to the branch's own best mesh: a kept top-level
    attempt reached the best of its own minimum and its branch's kept ones. Returns the
    attempts."""
    attempts = result.report["final"]["attempts"]
    final_sj = float(result.cell_data["scaled_jacobian"].min())
    top = [i for i, a in enumerate(attempts) if "branch" not in a] + [len(attempts)]
    in_hand = None  # min SJ of the mesh kept so far (None: the first optimisation's)
    for i, end in zip(top[:-1], top[1:]):
        a, branch = attempts[i], attempts[i + 1:end]
        # (a restart's own branches follow it as "restart/<kind>", kept relative to their own best)
        branch_kept = [b["min_sj"] for b in branch if b["kept"] and b["branch"] == a["kind"]]
        assert branch_kept == sorted(branch_kept) and len(set(branch_kept)) == len(branch_kept)
        if not a["kept"]:
            continue
        reached = a.get("best_min_sj", max([a["min_sj"]] + branch_kept))
        if a["kind"] != "fit":  # a fit refinement may cost up to FIT_SJ_ALLOWANCE
            assert in_hand is None or reached > in_hand, (reached, in_hand)
        in_hand = reached
    if in_hand is not None:
        assert np.isclose(final_sj, in_hand)
        assert any(a["n_hexes"] == result.hexes.shape[0] for a in attempts if a["kept"])
    # (an attempt dropped unoptimised for its hex count has no minimum)
    assert all(a["min_sj"] <= final_sj for a in attempts if not a["kept"] and "skipped" not in a)
    assert all(a["min_sj"] is None and a["optimiser_seconds"] == 0 for a in attempts if "skipped" in a)
    assert all(isinstance(a["stop_reason"], str) for a in attempts if "skipped" not in a)
    assert np.isclose(result.report["final"]["optimisation"]["min_sj_after"], final_sj)
    return attempts


@pytest.mark.slow
def test_recut_lifts_the_bunnys_worst_spot(monkeypatch):
    from core import final

    monkeypatch.setattr(final, "MAX_RECUTS", 1)  # one re-cut is what lifts it (keeps the test ~3 min)
    monkeypatch.setattr(final, "MAX_REFINEMENTS", 0)  # the re-cut alone (the refinements come first)
    surface = read_surface(SURFACES / "bunny_tri.raw")
    result = generate(surface, Settings(time_budget=3600.0))
    recuts = [a for a in assert_best_attempt_kept(result) if a["kind"] == "recut"]
    assert recuts and recuts[0]["kept"], recuts  # the worst spot before: buffer hexes on a notch
    # 0.574 with numpy 2.4 / scipy 1.17, 0.560 with the test venv's numpy 1.26 / scipy 1.15 (the
    # optimiser's path is that sensitive); with numpy 2.4 the first optimisation ends at 0.543
    assert result.cell_data["scaled_jacobian"].min() >= 0.55
    assert result.report["max_edge_ratio"] <= 10 and result.report["p99_edge_ratio"] <= 4


def test_no_recut_once_the_quality_target_is_reached():
    v, t = icosphere(1.0, 3)
    r = generate(Surface.from_arrays(v, t), Settings(resolution=12, time_budget=3600.0))
    assert r.report["final"]["optimisation"]["stop_reason"] == "target reached"
    assert r.report["final"]["attempts"] == []
    assert r.report["final"]["work_seconds"] == r.report["final"]["optimisation"]["seconds"] < 3600.0


def test_no_recut_when_the_first_optimisation_used_the_budget():
    surface = read_surface(SURFACES / "bone_tri.raw")
    r = generate(surface, Settings(time_budget=2.0))
    assert r.report["final"]["optimisation"]["stop_reason"] == "time budget"
    assert r.report["final"]["attempts"] == []
    assert 2.0 <= r.report["final"]["work_seconds"] < 3.0


def _first_attempt(resolution=10, time_budget=1.0):
    """The final stage's first attempt on a small sphere, built from its pieces."""
    from core import final
    from core.clearing import keep_mask
    from core.distance import TriangleSurfaceDistance
    from core.pipeline import _Runner
    from core.solids import solid_of_shell

    v, t = icosphere(1.0, 3)
    surface = Surface.from_arrays(v, t)
    settings = Settings(resolution=resolution, time_budget=time_budget)
    dual = generate(surface, settings.with_(stage="dual"))
    dist = TriangleSurfaceDistance(surface.vertices, surface.triangles)
    d = dist.signed_distance(dual.points)
    tri_shell, shell_solid = solid_of_shell(surface.vertices, surface.triangles)
    runner = _Runner(None, None)
    points_q = final._grid_q(dual.octree, dual.points)
    context = final._Context(surface, dual.octree, points_q, dual.points, dual.hexes, dual.cell_data["kind"], d, dist,
                             tri_shell, shell_solid, settings, runner)
    cleared = keep_mask(settings.clearing, d, dual.points, dual.hexes, settings.clearance)
    return final, context, cleared, final._mesh_from_core(context, cleared, time_budget, runner.timed, "optimise")


def _core_of(final, context, core_mask):
    core_points, core_hexes, used = final._compact(context.points, context.hexes[core_mask])
    return core_points, core_hexes, np.flatnonzero(used)


def test_warm_start_without_change_starts_from_the_previous_mesh():
    from core.buffer import add_buffer_layer

    final, context, cleared, first = _first_attempt()
    core_points, core_hexes, node_dual = _core_of(final, context, first.core_mask)
    warm_core, known = final._warm_core_points(first, core_points, core_hexes, node_dual, context.points)
    assert known.all() and np.array_equal(warm_core, first.points[: len(node_dual)])
    layer = add_buffer_layer(warm_core, core_hexes, lambda p: context.dist.closest_points(p)[1])
    assert np.array_equal(layer.hexes, first.hexes)
    warm_all, surface_known = final._warm_surface_points(first, layer, node_dual)
    assert surface_known.all() and np.array_equal(warm_all, first.points)


def test_warm_start_after_a_fill():
    final, context, cleared, first = _first_attempt()
    owner = first.core_dual_index[first.quad_owner[0]]
    adds = face_neighbours_outside(context.hexes, first.core_mask, [owner])
    assert adds.size > 0
    core_in = first.core_in.copy()
    core_in[adds] = True
    second = final._mesh_from_core(context, core_in, 1.0, final._untimed(context.runner, "recut"), "recut", warm=first)
    assert second.n_core > first.n_core and second.sj.min() > 0
    # the start: known core points at their optimised positions, new ones moved with their hexes
    core_points, core_hexes, node_dual = _core_of(final, context, second.core_mask)
    warm_core, known = final._warm_core_points(first, core_points, core_hexes, node_dual, context.points)
    assert 0 < (~known).sum() <= 4 * adds.size
    pos = np.searchsorted(first.core_node_dual, node_dual[known])
    assert np.array_equal(warm_core[known], first.points[pos])
    assert not np.array_equal(warm_core[~known], core_points[~known])  # shifted off the dual positions
