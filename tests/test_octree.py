"""Octree invariants: balance, pairing, tiling, sparse storage; checked independently."""

import numpy as np
import pytest

from core.frame import OctreeFrame
from core.cellkeys import cell_keys
from core.octree import build_octree, build_octree_from_seeds, split_leaves
from octree_checks import leaves_tile_root, max_neighbour_level_jump, sibling_groups_complete


def random_octree(seed, max_level=6, n_seeds=6):
    rng = np.random.default_rng(seed)
    frame = OctreeFrame(origin=np.zeros(3), unit=1.0, max_level=max_level)
    levels = rng.integers(1, max_level, size=n_seeds)
    ijk = (rng.random((n_seeds, 3)) * (1 << levels)[:, None]).astype(np.int64)
    return build_octree_from_seeds(frame, levels, ijk)


@pytest.mark.parametrize("seed", range(8))
def test_random_octrees_are_balanced_paired_and_tile_the_root(seed):
    tree = random_octree(seed)
    assert max_neighbour_level_jump(tree) <= 1
    assert sibling_groups_complete(tree)
    assert leaves_tile_root(tree)


def test_single_deep_seed_forces_graded_rings():
    frame = OctreeFrame(origin=np.zeros(3), unit=1.0, max_level=6)
    tree = build_octree_from_seeds(frame, [5], [[13, 17, 9]])
    assert tree.leaf_level.max() == 6
    assert max_neighbour_level_jump(tree) == 1
    assert sibling_groups_complete(tree)
    # balance had to add cells: more than one refinement chain
    assert len(np.unique(tree.leaf_level)) >= 4


def _leaf_keys(tree):
    return set(cell_keys(tree.leaf_level, tree.leaf_ijk).tolist())


@pytest.mark.parametrize("seed", range(4))
def test_split_leaves_splits_them_and_keeps_the_tree_balanced_and_paired(seed):
    tree = random_octree(seed)
    assert _leaf_keys(split_leaves(tree, [])) == _leaf_keys(tree)  # nothing to split: same leaves
    rng = np.random.default_rng(seed)
    coarse = np.flatnonzero(tree.leaf_level < tree.frame.max_level)
    chosen = rng.choice(coarse, size=3, replace=False)
    finest = np.flatnonzero(tree.leaf_level == tree.frame.max_level)[:2]  # cannot split: skipped
    new = split_leaves(tree, np.concatenate([chosen, finest]))
    keys = _leaf_keys(new)
    for n in chosen:  # each chosen leaf is gone; its 8 children (or their descendants) tile it
        assert cell_keys(tree.leaf_level[n], tree.leaf_ijk[n]) not in keys
        kids = 2 * tree.leaf_ijk[n] + np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)])
        state, _ = new.classify(tree.leaf_level[n] + 1, kids)
        assert np.isin(state, [1, 2]).all()  # LEAF or INTERNAL
    for n in finest:
        assert cell_keys(tree.leaf_level[n], tree.leaf_ijk[n]) in keys
    assert max_neighbour_level_jump(new) <= 1
    assert sibling_groups_complete(new)
    assert leaves_tile_root(new)
    assert new.n_leaves > tree.n_leaves


def test_unrefined_root_is_one_leaf():
    frame = OctreeFrame(origin=np.zeros(3), unit=1.0, max_level=3)
    tree = build_octree_from_seeds(frame, [], np.zeros((0, 3)))
    assert tree.n_leaves == 1 and tree.leaf_level[0] == 0


def _sphere_triangles(n=24):
    # a coarse closed polyhedral sphere in the unit ball (latitude/longitude), outward
    th = np.linspace(0, np.pi, n // 2 + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = [[0, 0, 1]] + [[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)] for a in th for b in ph] + [[0, 0, -1]]
    pts = np.array(pts)
    tris = []
    for b in range(n):
        tris.append([0, 1 + b, 1 + (b + 1) % n])
    for r in range(len(th) - 1):
        for b in range(n):
            a0, a1 = 1 + r * n + b, 1 + r * n + (b + 1) % n
            b0, b1 = a0 + n, a1 + n
            tris += [[a0, b0, b1], [a0, b1, a1]]
    last = len(pts) - 1
    base = 1 + (len(th) - 1) * n
    for b in range(n):
        tris.append([base + b, last, base + (b + 1) % n])
    return pts, np.array(tris)


def test_surface_refinement_reaches_target_size_only_near_the_surface():
    pts, tris = _sphere_triangles()
    h = 0.1
    frame, ls = OctreeFrame.around(np.array([pts.min(0), pts.max(0)]), h, 3, 1)
    tri_grid = frame.to_grid(pts)[tris]
    target = np.full(len(tris), h / frame.unit)
    target[: len(tris) // 4] /= 2  # ask for one more level near a quarter of the triangles
    tree = build_octree(tri_grid, target, frame, ls)
    assert max_neighbour_level_jump(tree) <= 1
    assert sibling_groups_complete(tree)
    assert leaves_tile_root(tree)
    size_in = tree.leaf_size() * frame.unit
    centre = frame.to_input(tree.leaf_min_corners() + tree.leaf_size()[:, None] / 2)
    r = np.linalg.norm(centre, axis=1)
    near = np.abs(r - 1) < h / 2
    assert np.all(size_in[near] <= h + 1e-12)  # every cell at the surface has the target size
    assert tree.leaf_level.max() == ls + 1  # the extra level was used
    far = r > 1 + 12 * h  # grading (balance + pairing) spans a few cells of each size
    assert np.all(size_in[far] > h)  # cells far from the surface stay coarse (sparse tree)
    # memory proportional to leaves: far fewer leaves than the full finest lattice
    assert tree.n_leaves < 0.15 * (2 ** frame.max_level) ** 3
