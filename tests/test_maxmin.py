"""Max-min LP polish (core.maxmin): monotone, exact on the constraints it promises, deterministic."""

import numpy as np
import pytest

from core.errors import CancelledError
from core.maxmin import polish_min_sj
from core.optimize import OptimizeOptions, optimize_mesh
from core.quality import edge_ratio, scaled_jacobian
from test_optimize import central_octree_dual, grid, perturbed_grid, pillowed_sphere, sphere_project


def plane_normals(points, verts):
    return np.tile([0.0, 0.0, 1.0], (len(verts), 1))


def no_normals(points, verts):
    raise AssertionError("no surface node, no normal needed")


def valid_perturbed_grid():
    pts, hexes, boundary = perturbed_grid(n=5, amplitude=0.2, seed=3)
    assert scaled_jacobian(pts, hexes).min() > 0
    return pts, hexes, boundary


def test_raises_the_min_and_keeps_fixed_nodes_and_the_edge_ratio_cap():
    pts, hexes, boundary = valid_perturbed_grid()
    sj0, er0 = scaled_jacobian(pts, hexes), edge_ratio(pts, hexes)
    before = pts.copy()
    out, rep = polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals,
                             edge_ratio_cap=2.0)
    assert np.array_equal(pts, before), "input must not be modified"
    sj1, er1 = scaled_jacobian(out, hexes), edge_ratio(out, hexes)
    assert rep["min_sj_before"] == pytest.approx(sj0.min())
    assert rep["min_sj_after"] == pytest.approx(sj1.min())
    assert sj1.min() > sj0.min() + 0.05, (sj0.min(), sj1.min())
    assert np.array_equal(out[boundary], pts[boundary])
    assert np.all(er1 <= np.maximum(er0, 2.0) + 1e-12)
    assert rep["accepted"] >= 1 and rep["stop_reason"] in {"converged", "iteration limit"}


def test_runs_are_deterministic():
    pts, hexes, boundary = valid_perturbed_grid()
    a, ra = polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals)
    b, rb = polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals)
    assert np.array_equal(a, b)
    assert ra["iterations"] == rb["iterations"] and ra["accepted"] == rb["accepted"]


def test_an_lp_at_its_iteration_limit_is_a_failed_step(monkeypatch):
    from core import maxmin

    pts, hexes, boundary = valid_perturbed_grid()
    args = (pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals)
    _, full = polish_min_sj(*args, max_iterations=5)
    monkeypatch.setattr(maxmin, "LP_MAX_ITERATIONS", 1)  # the larger LPs need more (presolve ends some)
    out, limited = polish_min_sj(*args, max_iterations=5)
    assert full["lp_failures"] == 0 and limited["lp_failures"] >= 1
    assert limited["accepted"] < full["accepted"]
    assert scaled_jacobian(out, hexes).min() >= scaled_jacobian(pts, hexes).min()


def test_units_do_not_matter():
    # the LP works in displacement / edge length: the same steps are accepted at any scale
    # (the LP optimum is degenerate, so the points agree to the LP's tolerance, not bit for bit)
    pts, hexes, boundary = valid_perturbed_grid()
    reports = []
    for scale, offset in ((1.0, 0.0), (1e-3, 0.0), (1e3, 0.0), (1.0, 100.0)):
        _, rep = polish_min_sj(pts * scale + offset, hexes, ~boundary, np.zeros(len(pts), bool), None,
                               no_normals, max_iterations=15)
        reports.append(rep)
    assert len({r["accepted"] for r in reports}) == 1
    after = np.array([r["min_sj_after"] for r in reports])
    assert after.min() > reports[0]["min_sj_before"] + 0.3
    assert after.max() - after.min() < 0.01


def test_surface_nodes_slide_on_the_surface():
    # top layer of a perturbed grid must stay on the plane z = 5 (projection = set z)
    pts, hexes, boundary = valid_perturbed_grid()
    top = np.isclose(pts[:, 2], 5.0)
    pts = pts.copy()
    rng = np.random.default_rng(0)
    inner_top = top & (pts[:, 0] > 0.5) & (pts[:, 0] < 4.5) & (pts[:, 1] > 0.5) & (pts[:, 1] < 4.5)
    pts[inner_top, :2] += rng.uniform(-0.25, 0.25, size=(int(inner_top.sum()), 2))
    movable = ~boundary | inner_top

    def project(x):
        x = np.array(x, dtype=np.float64)
        x[:, 2] = 5.0
        return x

    out, rep = polish_min_sj(pts, hexes, movable, top, project, plane_normals)
    assert np.all(out[top, 2] == 5.0)
    assert not np.array_equal(out[inner_top], pts[inner_top]), "surface nodes should help"
    assert rep["min_sj_after"] > rep["min_sj_before"]


def test_pillowed_sphere_surface_nodes_stay_on_the_sphere():
    pts, hexes, surface, _ = pillowed_sphere(n=8)
    project = sphere_project(1.0)
    opt, _ = optimize_mesh(pts, hexes, surface, project, OptimizeOptions(polish=False, max_sweeps=6))
    assert scaled_jacobian(opt, hexes).min() > 0

    def normals(points, verts):
        p = points[verts]
        return p / np.linalg.norm(p, axis=1, keepdims=True)

    out, rep = polish_min_sj(opt, hexes, np.ones(len(pts), bool), surface, project, normals)
    assert np.allclose(np.linalg.norm(out[surface], axis=1), 1.0, atol=1e-12)
    assert rep["min_sj_after"] >= rep["min_sj_before"]
    assert scaled_jacobian(out, hexes).min() == pytest.approx(rep["min_sj_after"])


def test_inverted_mesh_is_left_alone():
    pts, hexes, boundary = perturbed_grid(n=5, amplitude=0.45, seed=1)
    assert scaled_jacobian(pts, hexes).min() <= 0
    out, rep = polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals)
    assert np.array_equal(out, pts) and rep["stop_reason"] == "inverted hexes" and rep["iterations"] == 0


def test_cancel_raises_and_deadline_stops():
    pts, hexes, boundary = valid_perturbed_grid()
    with pytest.raises(CancelledError):
        polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals, cancel=lambda: True)
    out, rep = polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals,
                             deadline=lambda: True)
    assert rep["stop_reason"] == "time budget" and np.array_equal(out, pts)


def test_optimiser_polish_lifts_the_octree_dual_above_the_sweeps_alone():
    pts, hexes, fixed = central_octree_dual()
    opts = dict(target_sj=0.99, max_sweeps=4, time_budget=1e6)
    a, ra = optimize_mesh(pts, hexes, fixed=fixed, options=OptimizeOptions(polish=False, **opts))
    b, rb = optimize_mesh(pts, hexes, fixed=fixed, options=OptimizeOptions(polish=True, **opts))
    assert ra["polish"] is None
    assert rb["polish"]["min_sj_before"] == pytest.approx(ra["min_sj_after"])
    assert rb["min_sj_after"] > ra["min_sj_after"] + 0.005
    assert rb["min_sj_after"] == pytest.approx(scaled_jacobian(b, hexes).min())
    assert np.array_equal(b[fixed], pts[fixed])
    cap = OptimizeOptions().polish_edge_ratio
    assert edge_ratio(b, hexes).max() <= max(edge_ratio(a, hexes).max(), cap) + 1e-12


def test_sweeps_hand_over_to_the_polish_when_they_slow_down_and_cycles_repeat_while_they_pay():
    pts, hexes, fixed = central_octree_dual()
    base = dict(target_sj=0.99, max_sweeps=200, time_budget=1e6)
    # any gain below 1 over one sweep ends the sweeps: two quality sweeps, then the polish;
    # a cycle must gain 1.0 to be repeated: exactly one cycle
    once, r1 = optimize_mesh(pts, hexes, fixed=fixed, options=OptimizeOptions(
        polish_window=1, polish_gain=1.0, cycle_gain=1.0, **base))
    assert r1["sweeps"] == 2 and len(r1["cycles"]) == 1 and r1["stop_reason"] == "no progress"
    assert r1["cycles"][0]["sweeps"] == 2
    assert r1["cycles"][0]["min_sj_after_sweeps"] == pytest.approx(r1["history"][-1])
    assert r1["polish"]["runs"] == 1
    assert r1["cycles"][0]["min_sj_after_polish"] == pytest.approx(r1["min_sj_after"])
    # cycles while each gains anything: more polish runs, never worse, history non-decreasing
    many, r2 = optimize_mesh(pts, hexes, fixed=fixed, options=OptimizeOptions(
        polish_window=1, polish_gain=1.0, cycle_gain=0.0, max_sweeps=12, target_sj=0.99, time_budget=1e6))
    assert len(r2["cycles"]) > 1 and r2["polish"]["runs"] == len(r2["cycles"])
    after = [c["min_sj_after_polish"] for c in r2["cycles"]]
    assert np.all(np.diff(after) >= 0) and np.all(np.diff(r2["history"]) >= 0)
    assert r2["min_sj_after"] >= r1["min_sj_after"]
    assert r2["min_sj_after"] == pytest.approx(scaled_jacobian(many, hexes).min())
    assert np.array_equal(many[fixed], pts[fixed])


def test_the_count_above_the_soft_edge_ratio_does_not_grow():
    pts, hexes, boundary = valid_perturbed_grid()
    er0 = edge_ratio(pts, hexes)
    soft = float(np.median(er0))
    out, rep = polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals,
                             edge_ratio_soft=soft, soft_fraction=0.0)
    er1 = edge_ratio(out, hexes)
    assert np.count_nonzero(er1 > soft) <= np.count_nonzero(er0 > soft)
    assert rep["min_sj_after"] > rep["min_sj_before"] + 0.02
    assert rep["accepted"] >= 1


def test_progress_never_goes_back_and_the_polish_comes_last():
    pts, hexes, fixed = central_octree_dual()
    seen = []
    optimize_mesh(pts, hexes, fixed=fixed, options=OptimizeOptions(target_sj=0.99, max_sweeps=3),
                  progress=lambda f, m: seen.append((f, m)))
    fractions = [f for f, _ in seen]
    assert all(0.0 <= f <= 1.0 for f in fractions)
    assert all(b >= a for a, b in zip(fractions, fractions[1:])), fractions
    polish = [i for i, (_, m) in enumerate(seen) if m.startswith("max-min polish")]
    assert polish and all("sweep" in m for _, m in seen[:polish[0]]) and fractions[-1] == 1.0


def two_dented_spots():
    """A grid of 8^3 unit cubes with two nodes dented four cells apart: ``(points, hexes,
    boundary, around)``, ``around`` the hexes of each dented node."""
    pts, hexes, boundary = grid(8)
    pts = pts.copy()
    spots = [np.flatnonzero(np.all(pts == c, axis=1))[0] for c in ((2.0, 2.0, 2.0), (6.0, 6.0, 6.0))]
    pts[spots[0]] += (0.35, 0.3, -0.3)
    pts[spots[1]] += (-0.3, 0.34, 0.3)
    around = [np.flatnonzero(np.any(hexes == s, axis=1)) for s in spots]
    return pts, hexes, boundary, around


def test_separate_bad_spots_are_independent_clusters_and_both_get_fixed():
    # two dented nodes four cells apart share no hex: two clusters, each with its own LP
    # variable block, trust radius and acceptance, so both spots end near the perfect cube
    pts, hexes, boundary, around = two_dented_spots()
    sj0 = scaled_jacobian(pts, hexes)
    assert abs(sj0[around[0]].min() - sj0[around[1]].min()) < 0.03  # both in the LP's band
    # (30 iterations: both spots are at 0.999 after 20; near the perfect grid every hex enters
    # the band and the LPs get slow and degenerate)
    out, rep = polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals, max_iterations=30)
    sj1 = scaled_jacobian(out, hexes)
    assert rep["max_clusters"] == 2
    for a in around:
        assert sj1[a].min() > 0.9, sj1[a].min()
    assert sj1.min() > sj0.min()
    # with room for one cluster's rows per LP, the worst spot goes first and the other waits
    # its turn: both still end near the cube
    out1, rep1 = polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals, max_rows=1,
                               max_iterations=30)
    sj2 = scaled_jacobian(out1, hexes)
    for a in around:
        assert sj2[a].min() > 0.9, sj2[a].min()
    assert rep["max_lp_clusters"] == 2 and rep1["max_lp_clusters"] == 1 and rep1["max_clusters"] == 2


def test_a_rejected_lp_step_is_retried_shorter_in_the_same_iteration(monkeypatch):
    # with a large trust radius the LP's full steps overshoot; trying 1/2 and 1/4 of them
    # (exact SJ checks, no new LP) keeps most iterations instead of spending one LP per rejection
    from core import maxmin

    pts, hexes, boundary = valid_perturbed_grid()
    args = (pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals)
    kw = dict(radius=0.3, max_radius=0.3, max_iterations=10)
    out, short = polish_min_sj(*args, **kw)
    monkeypatch.setattr(maxmin, "STEP_FRACTIONS", (1.0,))
    out_full, full = polish_min_sj(*args, **kw)
    assert full["accepted_shortened"] == 0 and full["rejected_min"] >= 4
    assert short["accepted_shortened"] >= 2 and short["rejected_min"] < full["rejected_min"]
    assert short["accepted"] > full["accepted"]
    assert short["min_sj_after"] > full["min_sj_after"] + 0.05
    for o in (out, out_full):
        assert scaled_jacobian(o, hexes).min() >= scaled_jacobian(pts, hexes).min()
    assert short["min_sj_after"] == pytest.approx(scaled_jacobian(out, hexes).min())


def test_trust_radius_follows_the_step_that_was_kept():
    from core.maxmin import GROW, SHRINK, STEP_FRACTIONS, next_radius

    r = np.full(5, 0.1)
    fraction = np.array([1.0, 0.5, 0.0, 1.0, 1.0])
    kept = np.array([True, True, False, False, True])
    over_soft = np.array([False, False, False, True, False])
    out = next_radius(r, fraction, kept, over_soft, max_radius=0.12)
    # full step: grows (capped); 1/2 step: the half that worked; none: below the shortest
    # fraction tried; a good step turned away by the soft edge-ratio limit halves (never grows)
    assert out == pytest.approx([min(0.1 * GROW, 0.12), 0.05, 0.1 * STEP_FRACTIONS[-1] * SHRINK, 0.1 * SHRINK,
                                 min(0.1 * GROW, 0.12)])


def test_lp_groups_deal_the_clusters_into_groups_of_about_equal_rows():
    from core.maxmin import lp_group_count, lp_groups

    rows = np.array([5, 40, 9, 33, 1, 12, 7, 30])
    g = lp_groups(rows, 3)
    assert sorted(set(g.tolist())) == [0, 1, 2]
    sums = np.bincount(g, rows, minlength=3)
    assert sums.max() - sums.min() <= rows.max() // 2, sums
    assert np.array_equal(lp_groups(rows, 3), g)  # the same dealing every time
    assert np.all(lp_groups(rows, 1) == 0)
    assert lp_group_count(100, 5) == 1  # small LPs stay whole
    assert lp_group_count(100_000, 2) == 2  # never more groups than clusters
    assert lp_group_count(100_000, 300) == 4  # at most LP_GROUPS


def test_clusters_in_separate_lps_get_fixed_the_same_on_any_thread_count(monkeypatch):
    from core import maxmin

    pts, hexes, boundary, around = two_dented_spots()
    args = (pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals)
    calls = []
    solve = maxmin.solve_ipm_blocks

    def counted(*a):
        calls.append(a[5])  # n_blocks
        return solve(*a)

    monkeypatch.setattr(maxmin, "solve_ipm_blocks", counted)
    monkeypatch.setattr(maxmin, "LP_GROUP_ROWS", 1)  # these small LPs split too: one per cluster
    outs = []
    for threads in ("1", "2"):
        monkeypatch.setenv("HEXMESH_THREADS", threads)
        out, rep = polish_min_sj(*args, max_iterations=10)
        outs.append(out)
        sj = scaled_jacobian(out, hexes)
        for a in around:
            assert sj[a].min() > 0.9, sj[a].min()
    assert calls[0] == 2  # both spots in the band: two clusters, two LPs
    assert np.array_equal(outs[0], outs[1])


def test_a_group_without_an_lp_solution_leaves_its_cluster_where_it_was(monkeypatch):
    from core import maxmin

    pts, hexes, boundary, around = two_dented_spots()
    args = (pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals)
    solve = maxmin.solve_ipm_blocks
    monkeypatch.setattr(maxmin, "LP_GROUP_ROWS", 1)

    def moved(out):
        return [not np.array_equal(out[np.unique(hexes[a])], pts[np.unique(hexes[a])]) for a in around]

    out, rep = polish_min_sj(*args, max_iterations=1)  # one LP iteration moves both spots
    assert moved(out) == [True, True] and rep["lp_failures"] == 0

    def second_group_fails(c, A, b, bounds, col_block, n_blocks, *rest):
        x, solved, work = solve(c, A, b, bounds, col_block, n_blocks, *rest)
        assert n_blocks == 2
        x[col_block == 1] = 0.0
        solved[1] = False
        return x, solved, work

    monkeypatch.setattr(maxmin, "solve_ipm_blocks", second_group_fails)
    out, rep = polish_min_sj(*args, max_iterations=1)
    assert sorted(moved(out)) == [False, True]  # the failed group's spot untouched
    sj0, sj = scaled_jacobian(pts, hexes), scaled_jacobian(out, hexes)
    fixed, stuck = (around[k] for k in np.argsort(moved(out))[::-1])
    assert sj[fixed].min() > sj0[fixed].min() + 0.1
    assert np.array_equal(sj[stuck], sj0[stuck])
    assert rep["lp_failures"] == 1 and rep["accepted"] == 1 and rep["rejected_min"] == 0
