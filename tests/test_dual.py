"""Dual mesh: conforming, positive, template quality, every template emitted once."""

import numpy as np
import pytest

from core.dual import KIND_NAMES, build_dual
from core.frame import OctreeFrame
from core.octree import build_octree_from_seeds
from core.quality import scaled_jacobian
from core.templates import load_templates
from core.topology import boundary_quads, conformity, euler_characteristic, quad_surface_components
from test_octree import random_octree


def assert_valid_dual(tree, min_sj=0.43):
    dual = build_dual(tree)
    pts = dual.points_grid
    sj = scaled_jacobian(pts, dual.hexes)
    assert sj.min() >= min_sj, f"min SJ {sj.min():.4f}"
    rep = conformity(dual.hexes)
    assert rep.ok, rep
    bq, _ = boundary_quads(dual.hexes)
    labels = quad_surface_components(bq)
    assert labels.max() == 0, "the dual mesh boundary must be one closed surface (no inner gaps)"
    assert euler_characteristic(bq) == 2
    # no duplicated hexes (each template emitted once)
    assert np.unique(np.sort(dual.hexes, axis=1), axis=0).shape[0] == dual.hexes.shape[0]
    return dual, sj


@pytest.mark.parametrize("seed", range(12))
def test_random_octree_duals_are_conforming_and_positive(seed):
    assert_valid_dual(random_octree(seed, max_level=6, n_seeds=4 + seed))


def test_every_template_kind_appears_at_its_ideal_quality():
    # a graded refinement around one deep region exercises faces, strips, concave and convex edges
    kinds_seen = {}
    for seed in range(12):
        dual, sj = assert_valid_dual(random_octree(seed, max_level=6, n_seeds=4 + seed))
        for k in np.unique(dual.kind):
            kinds_seen[KIND_NAMES[int(k)]] = min(kinds_seen.get(KIND_NAMES[int(k)], 9), float(sj[dual.kind == k].min()))
    face, edges = load_templates()
    assert set(kinds_seen) >= {"regular", "plain", "face", "strip", "concave", "concave_alt", "convex"}
    assert kinds_seen["regular"] == pytest.approx(1.0)
    assert kinds_seen["face"] == pytest.approx(face.min_sj_ideal, abs=1e-3)
    for kind in ("strip", "concave", "concave_alt", "convex"):
        ideal = min(t.min_sj_ideal for t in edges.values() if t.kind == kind)
        assert kinds_seen[kind] == pytest.approx(ideal, abs=1e-3), kind
    assert kinds_seen["plain"] >= 0.4386 - 1e-3


def test_uniform_grid_dual_is_a_regular_grid():
    frame = OctreeFrame(origin=np.zeros(3), unit=1.0, max_level=3)
    ijk = np.array([[x, y, z] for x in range(4) for y in range(4) for z in range(4)])
    tree = build_octree_from_seeds(frame, np.full(64, 2), ijk)
    dual = build_dual(tree)
    assert dual.hexes.shape[0] == 7**3  # interior vertices of an 8^3 grid of leaves
    assert np.all(dual.kind == 0)
    assert np.allclose(scaled_jacobian(dual.points_grid, dual.hexes), 1.0)


def test_template_points_coincide_with_leaf_centres():
    # t1 points 0..15 are the 4x4 small leaf centres: after dedup, the dual has no more
    # distinct points than leaf centres + genuinely new template points (checked by conformity)
    tree = random_octree(3)
    dual = build_dual(tree)
    centres = tree.leaf_centres() * 125
    used = {tuple(p) for p in dual.points_q.tolist()}
    hits = sum(tuple(c) in used for c in centres.tolist())
    assert hits > 0.5 * tree.n_leaves


@pytest.mark.parametrize("seed", [0, 3])
def test_vertex_incidence_from_additive_keys_is_the_corner_dedup(seed):
    from core.cellkeys import unique_points
    from core.dual import Q_PER_GRID, VTK_CORNER_BITS, vertex_incidence

    tree = random_octree(seed)
    size = tree.leaf_size()
    corners = tree.leaf_min_corners()[:, None, :] + VTK_CORNER_BITS[None, :, :] * size[:, None, None]
    uniq, inverse = unique_points(corners.reshape(-1, 3))
    valence8 = np.bincount(inverse, minlength=len(uniq)) == 8
    vertex_q, leaves = vertex_incidence(tree)
    assert np.array_equal(vertex_q, uniq[valence8] * Q_PER_GRID)
    assert leaves.shape == (int(valence8.sum()), 8) and (leaves >= 0).all()
    # every leaf listed at a vertex has that vertex among its corners
    rows = np.repeat(np.arange(len(leaves)), 8)
    owner_corners = corners[leaves.ravel()]
    assert (owner_corners == (vertex_q // Q_PER_GRID)[rows][:, None, :]).all(axis=2).any(axis=1).all()
