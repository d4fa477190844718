"""Octree refinement at the low spots (core/spot_refinement.py) and its use in the final stage."""

import numpy as np
import pytest

from conftest import SURFACES
from core.exchange import read_surface
from core.frame import OctreeFrame
from core.octree import build_octree_from_seeds
from core.spot_refinement import coarse_leaves_of_spots, fill_concave_notches, leaves_containing, match_points
from core.pipeline import generate
from core.settings import Settings
from test_recut import assert_best_attempt_kept, grid_hexes


def two_level_tree():
    """max_level 4 (root side 32 G): leaves of level 3 (side 4 G) in the octant [0, 16)^3 and
    of level 2 (side 8 G) everywhere else."""
    frame = OctreeFrame(origin=np.zeros(3), unit=1.0, max_level=4)
    return build_octree_from_seeds(frame, [0, 1, 2], [[0, 0, 0]] * 3)


def test_leaves_containing_finds_the_leaf_at_its_own_level():
    tree = two_level_tree()
    assert sorted(np.unique(tree.leaf_level).tolist()) == [2, 3]
    found = leaves_containing(tree, np.array([[1.0, 1.0, 1.0], [20.0, 2.0, 2.0], [14.0, 14.0, 14.0],
                                              [-1.0, 0.0, 0.0]]))
    assert found[-1] == -1
    assert tree.leaf_level[found[:3]].tolist() == [3, 2, 3]
    assert tree.leaf_ijk[found[:3]].tolist() == [[0, 0, 0], [2, 0, 0], [3, 3, 3]]


def test_only_the_coarse_leaves_of_a_spot_across_a_level_change_are_split():
    tree = two_level_tree()
    # a row of 4 hexes along x at y = z = 2, nodes at x = 5, 9, 13, 17, 21: the first three in
    # level-3 leaves, the last two in the level-2 leaf (2, 0, 0)
    points, hexes = grid_hexes(4, 1, 1)
    node_grid = points * np.array([4.0, 1.0, 1.0]) + np.array([5.0, 2.0, 2.0])
    sj = np.array([0.9, 0.9, 0.6, 0.6])  # the spot: hexes 2 and 3 (x from 13 to 21)
    split = coarse_leaves_of_spots(tree, sj, hexes, node_grid)
    assert tree.leaf_level[split].tolist() == [2] and tree.leaf_ijk[split[0]].tolist() == [2, 0, 0]
    for sj in ([0.6, 0.6, 0.9, 0.9], [0.9, 0.9, 0.9, 0.6]):  # a spot inside one level
        assert coarse_leaves_of_spots(tree, np.array(sj), hexes, node_grid).size == 0
    # two spots, one inside the fine level, one across the change: only the second gives leaves
    split = coarse_leaves_of_spots(tree, np.array([0.6, 0.9, 0.601, 0.601]), hexes, node_grid)
    assert tree.leaf_ijk[split].tolist() == [[2, 0, 0]]
    # a fine spot and a coarse one apart: each lies inside one level, nothing is split
    assert coarse_leaves_of_spots(tree, np.array([0.6, 0.9, 0.9, 0.601]), hexes, node_grid).size == 0


def test_match_points_finds_exact_integer_points_only():
    old = np.array([[0, 0, 0], [5, 1, 2], [7, 7, 7]])
    new = np.array([[7, 7, 7], [5, 1, 3], [0, 0, 0], [5, 1, 2]])
    assert match_points(old, new).tolist() == [2, -1, 0, 1]
    assert match_points(old, np.zeros((0, 3))).size == 0


def test_match_points_packed_keys_agree_with_the_row_comparison():
    """The packed-key search and the np.unique fallback (coordinates beyond 21 bits or
    negative) give the same indices, including the last of repeated old points."""
    from core.spot_refinement import _match_rows

    rng = np.random.default_rng(3)
    old = rng.integers(0, 3000, (5000, 3))
    old = np.concatenate([old, old[:40]])  # repeated points: the last one is found
    new = np.concatenate([old[rng.permutation(len(old))[:4000]], rng.integers(0, 3000, (1500, 3))])
    expected = _match_rows(old, new)
    assert np.array_equal(match_points(old, new), expected)
    assert (expected >= 0).sum() >= 4000 and (expected[:40] >= 0).all()
    assert np.array_equal(match_points(old - 10, new - 10), expected)  # negative: the fallback
    big = np.array([[1 << 22, 0, 0], [1, 2, 3]])
    assert match_points(big, big[::-1]).tolist() == [1, 0]


def _by_grid_position(q, values):
    return {tuple(k): v for k, v in zip(np.asarray(q).tolist(), np.asarray(values).tolist())}


def test_a_refined_attempt_starts_from_the_previous_mesh_where_the_dual_points_stay():
    from test_recut import _first_attempt

    final, context, _, first = _first_attempt()
    # the sphere's core lies in one level: split the leaves under its worst hex
    worst = first.hexes[np.argmin(first.sj)]
    leaves = np.unique(leaves_containing(context.octree, final._node_grid(context.points_q, first.core_node_dual, first.partner)[worst]))
    second = final._refined_attempt(first, leaves, 1.0)
    assert second.context.octree.n_leaves > context.octree.n_leaves and second.sj.min() > 0
    warm = final._warm_in(first, second.context)
    assert np.all(np.diff(warm.core_node_dual) > 0)  # sorted, as the warm start needs
    # every core point kept: the same dual grid position, at its optimised position
    n_first, n_warm = len(first.core_node_dual), len(warm.core_node_dual)
    was = _by_grid_position(context.points_q[first.core_node_dual], first.points[:n_first])
    now = second.context.points_q[warm.core_node_dual]
    assert all(was[k] == p for k, p in zip(map(tuple, now.tolist()), warm.points[:n_warm].tolist()))
    assert 0 < n_first - n_warm < n_first  # the split leaves' centres are gone, the rest stays
    # every surface node kept sits over the same core point as before, where it was
    was_s = _by_grid_position(context.points_q[first.core_node_dual[first.partner]], first.points[n_first:])
    now_s = second.context.points_q[warm.core_node_dual[warm.partner]]
    assert len(warm.partner) == len(warm.points) - n_warm > 0
    assert all(was_s[k] == p for k, p in zip(map(tuple, now_s.tolist()), warm.points[n_warm:].tolist()))


@pytest.mark.slow
def test_refinement_lifts_glass2_past_its_face_template_spots():
    """glass2 at default density: the first optimisation stalls on three spots of face
    templates at a 7/8 level change (0.600 after its first cycle, 0.6025 after all of them
    before the refinement existed); refining them is kept and lifts the minimum (0.636 with
    numpy 2.4 / scipy 1.17 in the default 120 work seconds)."""
    surface = read_surface(SURFACES / "glass2_tri.raw")
    result = generate(surface, Settings())
    attempts = assert_best_attempt_kept(result)
    assert attempts[0]["kind"] == "refine" and attempts[0]["kept"], attempts
    assert result.cell_data["scaled_jacobian"].min() >= 0.61
    assert result.report["max_edge_ratio"] <= 10 and result.report["p99_edge_ratio"] <= 4
    # the result and its report describe the refined octree, not the first one
    from core.pipeline import octree_for

    assert result.report["n_leaves"] == result.octree.n_leaves > octree_for(surface, Settings()).n_leaves


def test_a_refinement_runs_only_while_the_budget_per_hex_allows(monkeypatch):
    """``_improve`` refines the spots only while ``REFINE_WORK_PER_HEX`` work seconds per hex
    are left; with less it goes on to the other attempts."""
    from dataclasses import replace

    from test_recut import _first_attempt

    final, context, _, first = _first_attempt()
    worst = first.hexes[np.argmin(first.sj)]
    leaves = np.unique(leaves_containing(context.octree, final._node_grid(context.points_q, first.core_node_dual,
                                                                          first.partner)[worst]))
    monkeypatch.setattr(final, "coarse_leaves_of_spots", lambda *args, **kwargs: leaves)
    monkeypatch.setattr(final, "MAX_REFINEMENTS", 1)
    context = replace(context, settings=context.settings.with_(quality_target=0.95, max_deviation=0.0))  # not reached
    first = replace(first, context=context)
    budget = context.settings.time_budget  # the whole budget is left (spent = 0)
    monkeypatch.setattr(final, "REFINE_WORK_PER_HEX", 0.9 * budget / len(first.hexes))
    _, attempts = final._improve(first, 0.0)
    assert attempts and attempts[0]["kind"] == "refine"
    monkeypatch.setattr(final, "REFINE_WORK_PER_HEX", 1.1 * budget / len(first.hexes))
    _, attempts = final._improve(first, 0.0)
    assert all(a["kind"] != "refine" for a in attempts)


def test_a_refinement_that_is_not_better_is_explored_as_a_branch(monkeypatch):
    """A refinement whose first optimisation ends below the best mesh is refined again on its
    own (its new level changes are spots of their own); the branch's best is kept when it is
    better than the best mesh, and not kept when it takes the count past ``target_hexes``'s
    slack. The attempts here are the first mesh with its SJ shifted (-0.01, then +0.02)."""
    from dataclasses import replace

    from test_recut import _first_attempt

    final, context, _, first = _first_attempt()
    monkeypatch.setattr(final, "coarse_leaves_of_spots", lambda *args, **kwargs: np.array([0]))
    monkeypatch.setattr(final, "recut_additions", lambda *args: np.zeros(0, dtype=np.int64))
    n = first.hexes.shape[0]
    for target_hexes, kept in ((None, True), (int(n / 1.15), False), (int((n + 20) / 1.15) + 1, True)):
        settings = context.settings.with_(quality_target=0.95, max_deviation=0.0, target_hexes=target_hexes,
                                          time_budget=30.0)
        start = replace(first, context=replace(context, settings=settings))
        worse = replace(start, sj=first.sj - 0.01)
        bigger = replace(start, sj=np.concatenate([first.sj, first.sj[:20]]) + 0.02,
                         hexes=np.concatenate([first.hexes, first.hexes[:20]]))
        made = iter([worse, bigger])
        monkeypatch.setattr(final, "_refined_attempt", lambda *args, **kwargs: next(made, worse))  # then: worse
        best, attempts = final._improve(start, 0.0)
        assert [(a["kind"], a.get("branch")) for a in attempts][:2] == [("refine", None), ("refine", "refine")]
        assert attempts[0]["kept"] is kept and np.isclose(attempts[0]["min_sj"], first.sj.min() - 0.01)
        assert (best is bigger) is kept and (best is start) is not kept


def test_the_refinement_splits_the_spots_leaves_with_their_notches_filled(monkeypatch):
    """``_improve`` hands the spot leaves widened by :func:`fill_concave_notches` to the
    refinement (the leaves here: the 2x2x2 block of the worst hex's leaves and the block
    diagonal to it in a plane, which leave two inner edges between them)."""
    from dataclasses import replace

    from core.octree import LEAF
    from test_recut import _first_attempt

    final, context, _, first = _first_attempt()
    worst = first.hexes[np.argmin(first.sj)]
    block = np.unique(leaves_containing(context.octree, final._node_grid(context.points_q, first.core_node_dual,
                                                                         first.partner)[worst]))
    level = context.octree.leaf_level[block[0]]
    corner = context.octree.leaf_ijk[block].min(axis=0)
    offsets = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)])
    state, diagonal = context.octree.classify(np.full(8, level), corner + np.array([2, 2, 0]) + offsets)
    assert block.size == 8 and np.all(state == LEAF)
    leaves = np.unique(np.concatenate([block, diagonal]))
    expected = fill_concave_notches(context.octree, leaves)
    assert expected.size == 32  # the two 2x2x2 blocks in the notches between them
    monkeypatch.setattr(final, "coarse_leaves_of_spots", lambda *args, **kwargs: leaves)
    monkeypatch.setattr(final, "recut_additions", lambda *args: np.zeros(0, dtype=np.int64))
    monkeypatch.setattr(final, "MAX_REFINEMENTS", 1)
    settings = context.settings.with_(quality_target=0.95, max_deviation=0.0)
    start = replace(first, context=replace(context, settings=settings))
    split = []

    def refined(best, leaves, left, **kwargs):
        split.append(np.asarray(leaves))
        return replace(best, sj=best.sj - 0.01)

    monkeypatch.setattr(final, "_refined_attempt", refined)
    final._improve(start, 0.0)
    assert split and split[0].tolist() == expected.tolist()
    assert set(leaves.tolist()) <= set(expected.tolist())


def _grid_tree(split_cells):
    """max_level 5: level-3 leaves (side 4 G) everywhere; ``split_cells`` (level-3 ijk) split
    into level 4."""
    frame = OctreeFrame(origin=np.zeros(3), unit=1.0, max_level=5)
    background = [(i, j, k) for i in range(4) for j in range(4) for k in range(4)]
    cells = np.array(background + list(split_cells)).reshape(-1, 3)
    levels = [2] * len(background) + [3] * len(split_cells)
    return build_octree_from_seeds(frame, levels, cells)


def _leaves_at(tree, level, cells):
    found = [np.flatnonzero((tree.leaf_level == level) & np.all(tree.leaf_ijk == c, axis=1)) for c in cells]
    assert all(f.size == 1 for f in found)
    return np.concatenate(found)


def test_fill_concave_notches_fills_the_inner_corner_of_an_l_and_leaves_a_box_alone():
    tree = _grid_tree([])
    box = [(i, j, 3) for i in range(2, 6) for j in range(2, 6)]
    ell = [c for c in box if not (c[0] >= 4 and c[1] >= 4)]  # the box without its (+x, +y) quarter
    box_leaves = _leaves_at(tree, 3, box)
    assert fill_concave_notches(tree, box_leaves).tolist() == np.sort(box_leaves).tolist()
    filled = fill_concave_notches(tree, _leaves_at(tree, 3, ell))
    # the notch's corner leaf (4, 4, 3) has split neighbours at -x and -y: filled, and then the
    # rest of the quarter, one pass after the other
    assert np.sort(filled).tolist() == np.sort(box_leaves).tolist()
    one_pass = fill_concave_notches(tree, _leaves_at(tree, 3, ell), passes=1)
    assert _leaves_at(tree, 3, [(4, 4, 3)])[0] in one_pass and one_pass.size == len(ell) + 1
    assert fill_concave_notches(tree, _leaves_at(tree, 3, ell), passes=0).size == len(ell)


def test_fill_concave_notches_counts_finer_leaves_already_there():
    """A leaf between an existing finer region and a leaf being split lies in an inner edge."""
    tree = _grid_tree([(2, 2, 2)])  # its sibling block [2, 4)^3 is split into level 4 (pairing)
    leaves = _leaves_at(tree, 3, [(4, 4, 2)])
    filled = fill_concave_notches(tree, leaves, passes=1)
    # (4, 3, 2): finer at -x (the existing block) and at +y (the leaf split); (3, 4, 2) alike
    expected = np.r_[leaves, _leaves_at(tree, 3, [(4, 3, 2), (3, 4, 2)])]
    assert np.sort(filled).tolist() == np.sort(expected).tolist()
    assert fill_concave_notches(tree, np.zeros(0, np.int64)).size == 0


def test_a_refinement_past_the_hex_count_is_dropped_before_its_optimisation(monkeypatch):
    """With ``target_hexes``, a refined mesh that already has more hexes than the attempts may
    keep (``TARGET_HEXES_SLACK``, or the best mesh's count) is not optimised: it could not be
    kept, and its budget goes to the next attempt. Without a target the same refinement runs."""
    from dataclasses import replace

    from test_recut import _first_attempt

    final, context, _, first = _first_attempt()
    worst = first.hexes[np.argmin(first.sj)]
    leaves = np.unique(leaves_containing(context.octree, final._node_grid(context.points_q, first.core_node_dual,
                                                                          first.partner)[worst]))
    monkeypatch.setattr(final, "coarse_leaves_of_spots", lambda *args, **kwargs: leaves)
    monkeypatch.setattr(final, "recut_additions", lambda *args: np.zeros(0, dtype=np.int64))
    monkeypatch.setattr(final, "MAX_REFINEMENTS", 1)
    optimised = []
    real_optimize = final.optimize_mesh

    def counting_optimize(points, hexes, *args, **kwargs):
        optimised.append(len(hexes))
        return real_optimize(points, hexes, *args, **kwargs)

    monkeypatch.setattr(final, "optimize_mesh", counting_optimize)
    n = first.hexes.shape[0]
    for target_hexes in (None, 8):  # 8: the limit is the first mesh's own count
        optimised.clear()
        settings = context.settings.with_(quality_target=0.95, max_deviation=0.0, target_hexes=target_hexes,
                                          time_budget=5.0)
        start = replace(first, context=replace(context, settings=settings))
        best, attempts = final._improve(start, 0.0)
        refine = attempts[0]
        assert refine["kind"] == "refine" and refine["n_hexes"] > n, attempts
        if target_hexes is None:
            assert optimised and optimised[0] == refine["n_hexes"] and "skipped" not in refine
        else:
            assert refine["skipped"] and refine["optimiser_seconds"] == 0.0 and not refine["kept"]
            assert refine["min_sj"] is None and n + 1 not in optimised and refine["n_hexes"] not in optimised
            assert best.hexes.shape[0] <= n
