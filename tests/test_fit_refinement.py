"""Octree refinement where the mesh deviates from the surface (core/fit_refinement.py) and its
use in the final stage."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import SURFACES
from core.exchange import read_surface
from core.fit_refinement import deviation_samples, far_leaves, surface_diagonal
from core.frame import OctreeFrame
from core.hausdorff import hausdorff
from core.octree import build_octree_from_seeds
from core.pipeline import generate
from core.quality import scaled_jacobian
from core.settings import Settings


def test_deviation_samples_give_the_two_sided_hausdorff_distance():
    from test_recut import _first_attempt

    _, context, _, first = _first_attempt()
    samples, distances = deviation_samples(first.points, first.hexes, context.surface, context.dist)
    assert samples.shape == (distances.size, 3) and distances.min() >= 0
    h = hausdorff(first.points, first.hexes, context.surface.vertices, context.surface.triangles)
    assert np.isclose(distances.max(), h["max"], rtol=0, atol=1e-12)
    assert np.isclose(distances.mean(), h["mean"], rtol=1e-12)
    assert np.isclose(surface_diagonal(context.surface) * h["max_rel"], h["max"])


def test_a_final_meshs_boundary_is_its_buffer_hexes_outer_faces():
    """The final stage measures the deviation on the buffer hexes' outer faces (nodes 4-7)
    instead of searching the boundary: the same quads, so the same distances."""
    from core.topology import boundary_quads
    from test_recut import _first_attempt

    _, context, _, first = _first_attempt()
    found, _ = boundary_quads(first.hexes)
    outer = first.hexes[first.n_core:, 4:]

    def as_set(quads):
        return sorted(map(tuple, np.sort(quads, axis=1).tolist()))

    assert len(outer) == len(found) and as_set(outer) == as_set(found)
    s0, d0 = deviation_samples(first.points, first.hexes, context.surface, context.dist)
    s1, d1 = deviation_samples(first.points, first.hexes, context.surface, context.dist, quads=outer)
    assert d0.size == d1.size and d0.max() == d1.max() and np.isclose(d0.mean(), d1.mean(), rtol=1e-12)


def test_far_leaves_are_the_leaves_holding_the_far_samples():
    # max_level 4 (root side 32 G), seeded at the origin and strongly balanced: level-4 leaves
    # (side 2, the deepest) in [0, 8)^3, level 3 (side 4) in the rest of [0, 16)^3, level 2
    # (side 8) elsewhere
    frame = OctreeFrame(origin=np.zeros(3), unit=1.0, max_level=4)
    tree = build_octree_from_seeds(frame, [0, 1, 2, 3], [[0, 0, 0]] * 4)
    samples = np.array([[1.0, 1.0, 1.0],  # deepest level: cannot split
                        [9.0, 1.0, 1.0],  # level 3, near
                        [9.5, 1.5, 1.0],  # the same level-3 leaf, far
                        [17.0, 1.0, 1.0],  # level 2, far
                        [20.0, 20.0, 20.0],  # level 2, far
                        [6.0, 6.0, 6.0]])  # deepest level, near
    distances = np.array([5.0, 0.1, 1.5, 2.0, 3.0, 0.4])
    leaves = far_leaves(tree, samples, distances, 1.0)
    assert leaves.tolist() == sorted(leaves.tolist())
    got = sorted(zip(tree.leaf_level[leaves].tolist(), map(tuple, tree.leaf_ijk[leaves].tolist())))
    assert got == [(2, (2, 0, 0)), (2, (2, 2, 2)), (3, (2, 0, 0))]
    assert far_leaves(tree, samples, distances, 10.0).size == 0


def _sphere_first_attempt(**settings):
    from test_recut import _first_attempt

    final, context, _, first = _first_attempt()
    context = replace(context, settings=context.settings.with_(**settings))
    return final, replace(first, context=context)


def test_a_fit_refinement_brings_the_mesh_closer_to_the_surface():
    final, first = _sphere_first_attempt(time_budget=30.0)
    surface = first.context.surface
    before = deviation_samples(first.points, first.hexes, surface, first.context.dist)[1].max()
    bound_rel = 0.7 * before / surface_diagonal(surface)
    _, first = _sphere_first_attempt(time_budget=30.0, max_deviation=bound_rel)
    best, attempts = final._improve(first, 0.0)
    assert attempts and attempts[0]["kind"] == "fit" and attempts[0]["n_split_leaves"] > 0
    assert np.isclose(attempts[0]["deviation_before"], before)
    assert attempts[0]["deviation"] < before
    after = deviation_samples(best.points, best.hexes, surface, best.context.dist)[1].max()
    if attempts[0]["kept"]:
        assert after < before and best.sj.min() >= first.sj.min() - final.FIT_SJ_ALLOWANCE
        assert best.context.octree.n_leaves > first.context.octree.n_leaves
        assert best.hexes.shape[0] > first.hexes.shape[0] and best.sj.min() > 0
    else:
        assert best is first
    # within the bound, or with the rule off, nothing is refined for the fit
    for max_deviation in (0.0, 2.0 * before / surface_diagonal(surface)):
        _, first = _sphere_first_attempt(time_budget=30.0, max_deviation=max_deviation, quality_target=0.01)
        best, attempts = final._improve(first, 0.0)
        assert best is first and attempts == []


def test_a_quality_attempt_that_leaves_the_deviation_bound_is_not_kept(monkeypatch):
    """A re-cut that raises the minimum is kept only while the mesh stays within the bound (or
    no farther than before); the attempt here is the first mesh itself with its SJ raised by
    0.01, once in place and once scaled by 1.05 about its centre (off the surface)."""
    final, first = _sphere_first_attempt(time_budget=30.0)
    surface = first.context.surface
    before = deviation_samples(first.points, first.hexes, surface, first.context.dist)[1].max()
    _, first = _sphere_first_attempt(time_budget=30.0, quality_target=0.99,
                                     max_deviation=1.2 * before / surface_diagonal(surface))
    centre = first.points.mean(axis=0)
    monkeypatch.setattr(final, "MAX_REFINEMENTS", 0)
    monkeypatch.setattr(final, "MAX_RECUTS", 1)
    monkeypatch.setattr(final, "recut_additions", lambda *args: np.array([0]))
    for scale, kept in ((1.0, True), (1.05, False)):
        attempt = replace(first, points=centre + scale * (first.points - centre), sj=first.sj + 0.01)
        monkeypatch.setattr(final, "_warm_attempt", lambda *args, attempt=attempt, **kwargs: attempt)
        best, attempts = final._improve(replace(first), 0.0)
        recuts = [a for a in attempts if a["kind"] == "recut"]
        assert len(recuts) == 1 and recuts[0]["kept"] is kept, (scale, attempts)
        assert (best is attempt) is kept


def test_the_report_gives_the_final_meshs_deviation():
    from core.samples import icosphere
    from core.surface import Surface

    v, t = icosphere(1.0, 3)
    surface = Surface.from_arrays(v, t)
    result = generate(surface, Settings(resolution=10, time_budget=2.0))
    h = hausdorff(result.points, result.hexes, surface.vertices, surface.triangles)
    dev = result.report["final"]["deviation"]
    assert np.isclose(dev["max"], h["max"], rtol=0, atol=1e-12) and np.isclose(dev["max_rel"], h["max_rel"])
    assert np.isclose(dev["mean_rel"], h["mean_rel"]) and dev["bound_rel"] == 0.005
    assert not any("max_deviation" in w for w in result.report["warnings"])
    off = generate(surface, Settings(resolution=10, time_budget=2.0, max_deviation=0.0))
    assert "deviation" not in off.report["final"]


def test_a_mesh_left_beyond_the_deviation_bound_is_warned_about():
    """With a bound the fit refinement cannot meet in a 2 s budget, the report says how far
    the mesh is and what to change; within the bound (test above) it says nothing."""
    from core.samples import icosphere
    from core.surface import Surface

    v, t = icosphere(1.0, 3)
    result = generate(Surface.from_arrays(v, t), Settings(resolution=10, time_budget=2.0, max_deviation=1e-5))
    dev = result.report["final"]["deviation"]
    assert dev["max_rel"] > dev["bound_rel"]
    warned = [w for w in result.report["warnings"] if "max_deviation" in w]
    assert len(warned) == 1, result.report["warnings"]
    assert f"{100 * dev['max_rel']:.2f}%" in warned[0] and "time budget (now 2 work seconds)" in warned[0]


def test_max_deviation_is_validated():
    with pytest.raises(ValueError, match="max_deviation"):
        Settings(max_deviation=-0.001).validated()
    with pytest.raises(ValueError, match="max_deviation"):
        Settings(max_deviation=1.0).validated()
    assert Settings(max_deviation=0.0).validated().max_deviation == 0.0


@pytest.mark.slow
def test_eight_at_default_density_fits_within_half_a_percent():
    """eight at default density (3,736 hexes) deviates 0.63% of its diagonal from the surface
    at the rounded rims of its flat faces already where the first optimisation would start; the
    leaves there are split before it (44 leaves, 4,569 hexes) and the spot refinements lift
    the level changes that makes (0.41%, min SJ 0.657 in 14 s, session 28; with the fit
    refinement after the first optimisation it was 0.414%, 0.652 in 73 s; the authors' 0.61
    at 25,264 hexes)."""
    surface = read_surface(SURFACES / "eight_tri.raw")
    result = generate(surface, Settings())
    first = result.report["final"]["fit_first"]
    assert first["taken"] and first["n_hexes"] > first["n_hexes_before"], first
    h = hausdorff(result.points, result.hexes, surface.vertices, surface.triangles)
    assert h["max_rel"] <= 0.005
    assert result.cell_data["scaled_jacobian"].min() >= 0.61
    assert result.report["max_edge_ratio"] <= 10 and result.report["p99_edge_ratio"] <= 4


def _sphere_context(**settings):
    from test_recut import _first_attempt

    final, context, cleared, _ = _first_attempt()
    return final, replace(context, settings=context.settings.with_(**settings)), cleared


def test_a_start_beyond_the_bound_is_refined_before_the_first_optimisation():
    """The first optimisation's start (relaxed, untangled) deviating more than the bound: its
    far leaves are split first and the start rebuilt on the finer octree; within the bound, or
    with the rule off, the start is the cleared dual mesh's own."""
    final, context, cleared = _sphere_context(time_budget=30.0)
    start = final._start_of(context, cleared, context.runner.timed)
    surface = context.surface
    before = deviation_samples(start.untangled, start.layered.layer.hexes, surface, context.dist)[1].max()
    for max_deviation in (0.0, 1.01 * before / surface_diagonal(surface)):
        _, c, _ = _sphere_context(max_deviation=max_deviation)
        same, report = final._fitted_start(c, cleared, c.runner)
        assert report is None and same.context is c
        assert np.array_equal(same.untangled, start.untangled)
    _, c, _ = _sphere_context(max_deviation=0.7 * before / surface_diagonal(surface))
    refined, report = final._fitted_start(c, cleared, c.runner)
    assert report["taken"] and np.isclose(report["deviation_before"], before) and report["n_split_leaves"] > 0
    assert refined.context.octree.n_leaves > c.octree.n_leaves
    assert report["n_hexes"] == refined.layered.layer.hexes.shape[0] > report["n_hexes_before"]
    after = deviation_samples(refined.untangled, refined.layered.layer.hexes, surface, c.dist)[1].max()
    assert np.isclose(report["deviation_after"], after) and after <= 0.7 * before
    assert np.all(scaled_jacobian(refined.untangled, refined.layered.layer.hexes) > 0)
    # a refined start still beyond the bound (as at sharp edges, which refinement only rounds
    # off more finely) is not taken: the fit rule after the optimisation weighs its quality cost
    outcomes = set()
    for share in (0.5, 0.3, 0.1):
        _, c, _ = _sphere_context(max_deviation=share * before / surface_diagonal(surface))
        got, report = final._fitted_start(c, cleared, c.runner)
        bound = share * before
        assert report["taken"] == (report["deviation_after"] <= bound), (share, report)
        assert (got.context is c) == (not report["taken"])
        if not report["taken"]:
            assert report["n_hexes"] == report["n_hexes_before"] < report["n_hexes_refined"]
            assert np.array_equal(got.untangled, start.untangled)
        outcomes.add(report["taken"])
    assert False in outcomes
    # a target count the refined start would exceed keeps the coarse start
    n = report["n_hexes_before"]
    _, c, _ = _sphere_context(max_deviation=0.7 * before / surface_diagonal(surface),
                              target_hexes=int(n / (1 + final.TARGET_HEXES_SLACK)))
    coarse, report = final._fitted_start(c, cleared, c.runner)
    assert not report["taken"] and report["n_hexes"] == n and report["n_hexes_refined"] > n
    assert coarse.context is c and np.array_equal(coarse.untangled, start.untangled)


def test_a_run_whose_start_deviates_reports_the_refinement_first():
    """End to end: the report's ``fit_first`` and a final mesh at least as close as the bound
    asked (the post-optimisation rule measures the finished mesh again)."""
    from core.samples import icosphere
    from core.surface import Surface

    v, t = icosphere(1.0, 3)
    surface = Surface.from_arrays(v, t)
    plain = generate(surface, Settings(resolution=10, time_budget=4.0, max_deviation=0.0))
    h = hausdorff(plain.points, plain.hexes, surface.vertices, surface.triangles)
    seen = []
    result = generate(surface, Settings(resolution=10, time_budget=4.0, max_deviation=0.8 * h["max_rel"]),
                      progress=lambda stage, f, m: seen.append(stage))
    first = result.report["final"]["fit_first"]
    assert first["taken"] and first["n_hexes"] > first["n_hexes_before"], first
    assert result.report["n_leaves"] > plain.report["n_leaves"]
    assert "fit_first" in seen and seen.index("fit_first") < seen.index("optimise")
    assert result.report["final"]["deviation"]["max_rel"] < h["max_rel"]
    assert plain.report["final"]["fit_first"] is None
