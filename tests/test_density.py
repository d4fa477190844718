"""core.density: a probe's distances are exact wherever the clearing depends on them, and the
chosen probe's are exact everywhere."""

import numpy as np
import pytest

from core.clearing import CLEARING_RULES, clearing_distances, keep_mask
from core.distance import TriangleSurfaceDistance
from core.dual import build_dual
from core.pipeline import _Runner, _search_density, octree_for
from core.samples import nested_spheres, uv_torus
from core.settings import Settings
from core.surface import Surface


def _surfaces():
    v, t = uv_torus(1.0, 0.35, 48, 24)
    yield "torus", Surface.from_arrays(v, t)
    v, t = nested_spheres()
    yield "sphere in shell", Surface.from_arrays(v, t)


@pytest.fixture(scope="module", params=list(_surfaces()), ids=lambda p: p[0])
def dual_grid(request):
    """A surface, its distance index, and the dual points and hexes of its octree."""
    surface = request.param[1]
    octree = octree_for(surface, Settings(resolution=12))
    dual = build_dual(octree)
    points = octree.frame.to_input(dual.points_grid)
    return surface, TriangleSurfaceDistance(surface.vertices, surface.triangles), points, dual.hexes


@pytest.mark.parametrize("rule", CLEARING_RULES)
def test_bounded_distances_give_the_exact_clearing(dual_grid, rule):
    surface, dist, points, hexes = dual_grid
    exact_d = dist.signed_distance(points)
    d, exact = clearing_distances(dist, points, hexes, surface.bbox, rule)
    outside_box = ((points < surface.bbox[0]) | (points > surface.bbox[1])).any(axis=1)
    assert outside_box.mean() > 0.2 and not exact.all()  # the saving is real on this grid
    np.testing.assert_array_equal(d[exact], exact_d[exact])
    assert exact[~outside_box].all()
    # elsewhere a bound: outside the material and no closer than it really is
    assert np.all(d[~exact] < 0) and np.all(d[~exact] >= exact_d[~exact])
    np.testing.assert_array_equal(keep_mask(rule, d, points, hexes), keep_mask(rule, exact_d, points, hexes))


def test_a_hex_the_bounds_would_keep_gets_its_exact_corners():
    """A hex straddling the bounding box whose outside corner is farther from the surface (0.07)
    than from the box (0.01): with the box distance it would pass the signed-distance rule, with
    the exact one it does not."""
    v, t = uv_torus(1.0, 0.35, 24, 12)
    surface = Surface.from_arrays(v, t)
    dist = TriangleSurfaceDistance(v, t)
    top = surface.bbox[1, 2]
    # corners 0-6 deep inside the tube (about 0.3 from its wall), corner 7 just above the box
    inside = np.array([1.0, 0.0, 0.0]) + 0.05 * np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1]])
    outside = np.array([[0.55, 0.55, top + 0.01]])
    points = np.concatenate([inside, outside])
    hexes = np.arange(8)[None]
    exact_d = dist.signed_distance(points)
    reach = 0.15 * exact_d[:7].max()  # the rule keeps it while its outside corner is above -reach
    assert exact_d[:7].min() > 0 and exact_d[7] < -reach < -0.01  # the box's -0.01 would keep it
    d, exact = clearing_distances(dist, points, hexes, surface.bbox, "sdf")
    assert exact.all() and np.array_equal(d, exact_d)
    assert not keep_mask("sdf", d, points, hexes)[0]
    d, exact = clearing_distances(dist, points, hexes, surface.bbox, "vertex")
    assert not exact[7] and d[7] == pytest.approx(-0.01)


def test_the_chosen_probe_has_every_distance_exact():
    v, t = uv_torus(1.0, 0.35, 48, 24)
    surface = Surface.from_arrays(v, t)
    runner = _Runner(None, None)
    best, settings = _search_density(surface, Settings(stage="final", target_hexes=3000), runner)
    assert len(runner.extra["density_search"]) >= 2 and best.exact is None
    exact_d = runner.extra["_index"].signed_distance(best.points)
    np.testing.assert_array_equal(best.distance, exact_d)


def test_a_refinement_clears_its_new_hexes_as_with_exact_distances():
    """The final stage's refinements copy the old dual points' distances, bounds included,
    compute the new points' and resolve the new hexes (:func:`core.clearing.exact_where_needed`):
    the clearing of the refined dual mesh is the one exact distances give, and every corner of
    a kept hex has its exact distance. Split here: the leaves next to the bounding box. (No new
    hex here would pass the rule only with a bound, a rare case: torus splits at resolutions
    8-20 had none; the straddling hex above covers it. What this catches is a bound taken for
    an exact distance, e.g. the copied flags lost.)"""
    from core.final import _Context, _grid_q, _refined_context

    v, t = uv_torus(1.0, 0.35, 48, 24)
    surface = Surface.from_arrays(v, t)
    settings = Settings(resolution=12)
    octree = octree_for(surface, settings)
    dual = build_dual(octree)
    points = octree.frame.to_input(dual.points_grid)
    dist = TriangleSurfaceDistance(v, t)
    d, exact = clearing_distances(dist, points, dual.hexes, surface.bbox, settings.clearing)
    context = _Context(surface, octree, _grid_q(octree, points), points, dual.hexes, dual.kind, d, dist,
                       None, None, settings, None, exact)
    size = octree.leaf_size() * octree.frame.unit
    centre = octree.frame.to_input(octree.leaf_min_corners()) + 0.5 * size[:, None]
    gap = np.maximum(np.maximum(surface.bbox[0] - centre, centre - surface.bbox[1]), 0).max(axis=1)
    leaves = np.flatnonzero((gap < 1.5 * size) & (np.abs(centre[:, 2]) > 0.2))
    assert leaves.size > 20

    refined, cleared = _refined_context(context, leaves, lambda stage, fn, *a, **k: fn(*a, **k))
    assert refined.octree.n_leaves > octree.n_leaves
    exact_d = dist.signed_distance(refined.points)
    np.testing.assert_array_equal(cleared, keep_mask(settings.clearing, exact_d, refined.points, refined.hexes))
    exact_new = np.ones(len(exact_d), bool) if refined.exact is None else refined.exact
    np.testing.assert_array_equal(refined.d[exact_new], exact_d[exact_new])
    assert exact_new[refined.hexes[cleared]].all()
