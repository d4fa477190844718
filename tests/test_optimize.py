"""Jacobian-controlled optimisation (core.optimize) on meshes built here.

Meshes: a perturbed regular grid (tangled), a "pillowed sphere" (voxel core + one buffer layer
whose outer nodes lie on the sphere) and the dual mesh of a graded octree (transition
templates at min SJ 0.433). No timed assertions.
"""

import json
import time
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

from core.coloring import conflict_graph, independent_sets
from core.distance import TriangleSurfaceDistance
from core.dual import build_dual
from core.errors import CancelledError
from core.frame import OctreeFrame
from core.octree import build_octree_from_seeds
from core.optimize import (
    STOP_FINISHED,
    STOP_HANDED_OVER,
    STOP_NO_PROGRESS,
    STOP_SWEEPS,
    STOP_TARGET,
    STOP_TIME,
    OptimizeOptions,
    optimize_mesh,
)
from core.quality import edge_ratio, scaled_jacobian
from core.samples import icosphere
from core.topology import boundary_quads, conformity

STOP_REASONS = {STOP_FINISHED, STOP_TARGET, STOP_NO_PROGRESS, STOP_SWEEPS, STOP_TIME, STOP_HANDED_OVER}


# --------------------------------------------------------------------------------------------
# Meshes
# --------------------------------------------------------------------------------------------

def grid(n, h=1.0, origin=(0.0, 0.0, 0.0)):
    """Regular n^3 grid of cubes of side h: ``(points, hexes (VTK order), boundary mask)``."""
    ax = np.arange(n + 1, dtype=np.float64) * h
    X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1) + np.asarray(origin)
    idx = np.arange((n + 1) ** 3).reshape(n + 1, n + 1, n + 1)
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij"))
    hexes = np.stack([idx[i, j, k], idx[i + 1, j, k], idx[i + 1, j + 1, k], idx[i, j + 1, k],
                      idx[i, j, k + 1], idx[i + 1, j, k + 1], idx[i + 1, j + 1, k + 1],
                      idx[i, j + 1, k + 1]], axis=1).astype(np.int64)
    ijk = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1) / h
    boundary = np.any((ijk < 0.5) | (ijk > n - 0.5), axis=1)
    return pts, hexes, boundary


def perturbed_grid(n=6, amplitude=0.45, seed=1):
    pts, hexes, boundary = grid(n)
    rng = np.random.default_rng(seed)
    pts = pts.copy()
    pts[~boundary] += rng.uniform(-amplitude, amplitude, size=(int((~boundary).sum()), 3))
    return pts, hexes, boundary


def sphere_project(radius):
    def project(x):
        x = np.asarray(x, dtype=np.float64)
        return x / np.linalg.norm(x, axis=1, keepdims=True) * radius
    return project


def pillowed_sphere(n=10, radius=1.0, project=None):
    """Voxel core of a sphere plus one buffer layer on the sphere.

    Core: the cells of a uniform grid (n cells across the sphere's diameter, side h) whose 8
    corners lie inside the sphere of radius ``radius - h/2``. Each core-boundary vertex b gets
    a duplicate b' at ``project(b)`` (its closest point on the surface). ``boundary_quads``
    returns the boundary quads (q0, q1, q2, q3) oriented OUT of the core (right-hand normal
    toward the surface); the buffer hex is ``(q0', q3', q2', q1', q0, q3, q2, q1)``: the
    reversed quad's normal points INTO the core, i.e. from the bottom face (surface, nodes
    0-3) toward the top face (core, nodes 4-7), which is the positive VTK orientation.
    Returns ``(points, hexes, surface_nodes, n_core_hexes)``.
    """
    project = project or sphere_project(radius)
    h = 2.0 * radius / n
    pts, hexes, _ = grid(n, h, origin=(-radius, -radius, -radius))
    inside = np.linalg.norm(pts, axis=1) < radius - 0.5 * h
    hexes = hexes[inside[hexes].all(axis=1)]
    used = np.unique(hexes)
    remap = np.full(len(pts), -1)
    remap[used] = np.arange(len(used))
    pts, hexes = pts[used], remap[hexes]
    quads, _ = boundary_quads(hexes)
    b = np.unique(quads)
    dup = np.full(len(pts), -1)
    dup[b] = len(pts) + np.arange(len(b))
    q = quads[:, ::-1]  # inward-facing quads
    buffer = np.hstack([dup[q], q])
    points = np.vstack([pts, project(pts[b])])
    surface = np.zeros(len(points), dtype=bool)
    surface[len(pts):] = True
    return points, np.vstack([hexes, buffer]), surface, len(hexes)


def central_octree_dual(max_level=5, level=3, spread=0.2, n_seeds=4, seed=0):
    """Dual mesh (grid units) of an octree refined at ``level`` around the root's centre.

    The refinement rings stay inside the root, so the dual's boundary hexes are regular cubes
    and fixing the boundary nodes does not freeze any template hex.
    """
    rng = np.random.default_rng(seed)
    frame = OctreeFrame(origin=np.zeros(3), unit=1.0, max_level=max_level)
    levels = np.full(n_seeds, level)
    f = 0.5 - spread / 2 + spread * rng.random((n_seeds, 3))
    ijk = (f * (1 << levels)[:, None]).astype(np.int64)
    dual = build_dual(build_octree_from_seeds(frame, levels, ijk))
    quads, _ = boundary_quads(dual.hexes)
    fixed = np.zeros(len(dual.points_q), dtype=bool)
    fixed[np.unique(quads)] = True
    return dual.points_grid, dual.hexes, fixed


def assert_report_consistent(report, points, hexes, target):
    json.dumps(report)  # JSON-safe
    assert report["stop_reason"] in STOP_REASONS
    sj = scaled_jacobian(points, hexes)
    assert report["min_sj_after"] == float(sj.min())
    assert report["n_inverted_after"] == int(np.count_nonzero(sj <= 0))
    assert report["n_below_target_after"] == int(np.count_nonzero(sj < target))
    h = np.asarray(report["history"])
    assert len(h) == report["sweeps"]
    assert np.all(np.diff(h) >= 0), "min SJ must never decrease between sweeps"
    if len(h):
        assert h[0] >= report["min_sj_before"]
    assert report["min_sj_after"] >= report["min_sj_before"]


# --------------------------------------------------------------------------------------------
# Colouring
# --------------------------------------------------------------------------------------------

def test_independent_sets_form_a_proper_colouring():
    pts, hexes, _ = grid(4)
    rows = hexes.ravel()
    cols = np.repeat(np.arange(len(hexes)), 8)
    adj = conflict_graph(rows, cols, len(pts), len(hexes))
    classes = independent_sets(adj, rng=np.random.default_rng(3))
    allv = np.concatenate(classes)
    assert np.array_equal(np.sort(allv), np.arange(len(pts)))
    for c in classes:  # no two vertices of a class share a hex
        counts = np.bincount(np.repeat(np.arange(len(hexes)), 8), weights=np.isin(rows, c))
        assert counts.max() <= 1
    # maximality: every vertex of a later class conflicts with some vertex of each earlier class
    A = sp.csr_matrix(adj)
    for i, c in enumerate(classes[1:], 1):
        for prev in classes[:i]:
            mask = np.zeros(len(pts))
            mask[prev] = 1
            assert np.all((A[c] @ mask) > 0)
    assert len(classes) <= 27  # max degree of the co-hex graph of a grid is 26
    again = independent_sets(adj, rng=np.random.default_rng(3))
    assert all(np.array_equal(a, b) for a, b in zip(classes, again))


# --------------------------------------------------------------------------------------------
# Perturbed grid: untangling and quality with fixed boundary
# --------------------------------------------------------------------------------------------

def test_perturbed_grid_is_untangled_and_fixed_nodes_stay():
    pts, hexes, boundary = perturbed_grid()
    sj0 = scaled_jacobian(pts, hexes)
    assert np.count_nonzero(sj0 <= 0) > 5  # really tangled
    opts = OptimizeOptions(target_sj=0.95, max_sweeps=100)
    new, rep = optimize_mesh(pts, hexes, None, None, opts, fixed=boundary)
    sj = scaled_jacobian(new, hexes)
    assert sj.min() > 0.9
    assert rep["n_inverted_before"] == int(np.count_nonzero(sj0 <= 0))
    assert rep["n_inverted_after"] == 0
    assert np.array_equal(new[boundary], pts[boundary])
    assert_report_consistent(rep, new, hexes, opts.target_sj)


def test_vertex_sweeps_alone_untangle_the_grid():
    # the local (colour-class) path on its own, without the global L-BFGS sweeps
    pts, hexes, boundary = perturbed_grid(seed=4)
    opts = OptimizeOptions(target_sj=0.9, global_iterations=0, max_sweeps=150)
    new, rep = optimize_mesh(pts, hexes, None, None, opts, fixed=boundary)
    assert rep["global_sweeps"] == 0 and rep["vertex_sweeps"] == rep["sweeps"]
    assert rep["n_inverted_after"] == 0
    assert rep["min_sj_after"] > 0.8
    assert np.array_equal(new[boundary], pts[boundary])
    assert_report_consistent(rep, new, hexes, opts.target_sj)


@pytest.mark.parametrize("global_iterations", [0, 3])
def test_sweeps_move_only_the_sweep_nodes(global_iterations):
    # one half of the grid strongly distorted (A), the other mildly (B, its hexes above the
    # band of the minimum): restricted to A, neither the global nor the vertex sweeps touch B
    pts, hexes, boundary = grid(8)
    rng = np.random.default_rng(2)
    a = ~boundary & (pts[:, 0] < 3.5)
    b = ~boundary & (pts[:, 0] > 4.5)
    pts = pts.copy()
    pts[a] += rng.uniform(-0.33, 0.33, size=(int(a.sum()), 3))
    pts[b] += rng.uniform(-0.15, 0.15, size=(int(b.sum()), 3))
    opts = OptimizeOptions(target_sj=0.95, max_sweeps=1, global_iterations=global_iterations, polish=False)
    free, _ = optimize_mesh(pts, hexes, None, None, opts, fixed=boundary)
    assert np.count_nonzero(np.any(free[b] != pts[b], axis=1)) > 50  # B moves when allowed to
    held, rep = optimize_mesh(pts, hexes, None, None, opts, fixed=boundary, sweep_nodes=a)
    assert np.array_equal(held[b], pts[b])
    assert np.count_nonzero(np.any(held[a] != pts[a], axis=1)) > 100
    assert rep["min_sj_after"] > rep["min_sj_before"]
    everywhere, _ = optimize_mesh(pts, hexes, None, None, opts, fixed=boundary,
                                  sweep_nodes=np.ones(len(pts), dtype=bool))
    assert np.array_equal(everywhere, free)


def test_input_arrays_are_not_modified_and_unused_nodes_stay():
    pts, hexes, boundary = perturbed_grid()
    pts = np.vstack([pts, [[100.0, 100.0, 100.0]]])  # an unused node
    before = pts.copy()
    hex_before = hexes.copy()
    new, _ = optimize_mesh(pts, hexes, None, None, OptimizeOptions(max_sweeps=3), fixed=np.r_[boundary, False])
    assert np.array_equal(pts, before) and np.array_equal(hexes, hex_before)
    assert np.array_equal(new[-1], pts[-1])


# --------------------------------------------------------------------------------------------
# Pillowed sphere: surface nodes on the surface
# --------------------------------------------------------------------------------------------

def test_pillowed_sphere_buffer_hexes_are_positive_and_conforming():
    points, hexes, surface, n_core = pillowed_sphere(10)
    assert conformity(hexes).ok
    sj = scaled_jacobian(points, hexes)
    assert np.all(sj[:n_core] == pytest.approx(1.0))
    assert np.all(sj[n_core:] > 0)  # the documented node order gives positive buffer hexes
    assert np.all(surface[hexes[n_core:, :4]]) and not np.any(surface[hexes[n_core:, 4:]])


@pytest.mark.parametrize("n", [10, 14])
def test_pillowed_sphere_reaches_target_with_nodes_on_the_sphere(n):
    points, hexes, surface, _ = pillowed_sphere(n)
    opts = OptimizeOptions(target_sj=0.65)
    new, rep = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    sj = scaled_jacobian(new, hexes)
    assert sj.min() >= 0.6 and rep["min_sj_after"] >= 0.6
    assert rep["n_inverted_after"] == 0
    assert np.abs(np.linalg.norm(new[surface], axis=1) - 1.0).max() < 1e-9
    assert edge_ratio(new, hexes).max() <= 10.0
    assert_report_consistent(rep, new, hexes, opts.target_sj)


def test_pillowed_sphere_with_the_exact_triangle_distance_projection():
    verts, tris = icosphere(1.0, 3)
    dist = TriangleSurfaceDistance(verts, tris)

    def project(x):
        return dist.closest_points(x)[1]

    points, hexes, surface, _ = pillowed_sphere(10, project=project)
    new, rep = optimize_mesh(points, hexes, surface, project, OptimizeOptions(target_sj=0.6))
    assert rep["min_sj_after"] >= 0.6
    d = dist.closest_points(new[surface])[0]
    assert d.max() < 1e-9  # on the triangle surface
    assert edge_ratio(new, hexes).max() <= 10.0


def test_surface_nodes_stay_put_without_a_projector():
    points, hexes, surface, _ = pillowed_sphere(8)
    new, rep = optimize_mesh(points, hexes, surface, None, OptimizeOptions(max_sweeps=5))
    assert np.array_equal(new[surface], points[surface])
    assert rep["min_sj_after"] >= rep["min_sj_before"]


# --------------------------------------------------------------------------------------------
# Octree dual: transition templates raised from 0.433
# --------------------------------------------------------------------------------------------

def test_octree_dual_templates_rise_above_0_6_with_fixed_boundary():
    points, hexes, fixed = central_octree_dual()
    sj0 = scaled_jacobian(points, hexes)
    assert sj0.min() == pytest.approx(0.433, abs=1e-3)
    opts = OptimizeOptions(target_sj=0.62)
    new, rep = optimize_mesh(points, hexes, None, None, opts, fixed=fixed)
    assert rep["stop_reason"] == STOP_TARGET
    assert scaled_jacobian(new, hexes).min() >= 0.62
    assert np.array_equal(new[fixed], points[fixed])
    assert edge_ratio(new, hexes).max() <= opts.max_edge_ratio
    assert_report_consistent(rep, new, hexes, opts.target_sj)


# --------------------------------------------------------------------------------------------
# Guarantees: monotonicity, determinism, stop reasons, cancellation
# --------------------------------------------------------------------------------------------

def test_runs_are_deterministic():
    points, hexes, surface, _ = pillowed_sphere(10)
    opts = OptimizeOptions(target_sj=0.8, max_sweeps=6, seed=7)
    a, ra = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    b, rb = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    assert np.array_equal(a, b)
    assert ra["history"] == rb["history"] and ra["counts"] == rb["counts"]


def test_a_sweep_regions_energy_and_gradient_are_its_hexes_terms_summed_per_node():
    """The global sweep sums its blocks' gradients over each block's own nodes, then into the
    region: on a grid whose nodes are shared across blocks that must equal scattering every
    hex's node gradient (np.add.at) and summing its energy."""
    from core import optimize as opt_mod
    from core.global_sweep import GlobalSweep
    from core.hex_kernels import BLOCK, component_major, energy_terms

    points, hexes, _ = perturbed_grid(n=17, amplitude=0.3, seed=4)  # 4,913 hexes: two blocks
    opt = opt_mod._Optimizer(points, hexes, np.zeros(len(points), bool), None, np.zeros(len(points), bool),
                             OptimizeOptions(), None, opt_mod._wc.WorkClock())
    region = GlobalSweep(opt, untangling=False)
    assert len(region.E) > BLOCK and len(region.block_nodes) == 2
    X = points[region.nodes] * 1.02
    e, g = region.energy(X)
    o = opt.o
    eh, gh = energy_terms(component_major(X[region.Hl]), region.href, opt.t_obj, o.untangle_jn,
                          opt.log_spread, o.edge_weight, True)
    full = np.zeros((len(region.nodes), 3))
    np.add.at(full, region.Hl.ravel(), gh.reshape(-1, 3))
    assert np.isclose(e, eh.sum(), rtol=1e-12)
    assert np.abs(g).max() > 0
    assert np.allclose(g, full[region.act], rtol=1e-10, atol=1e-12 * np.abs(full).max())


def test_grouped_vertex_trials_give_the_one_at_a_time_result(monkeypatch):
    """The trials of a colour class are projected and evaluated in groups: the mesh, the
    history and the move counts equal those of one trial per kernel call (only the work
    charged differs, so the budget must not bind)."""
    from core import optimize as opt_mod

    points, hexes, surface, _ = pillowed_sphere(10)
    opts = OptimizeOptions(target_sj=0.8, max_sweeps=6, seed=7, time_budget=1e6)
    a, ra = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    monkeypatch.setattr(opt_mod, "_TRIAL_GROUP_HEXES", 1)
    b, rb = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    assert ra["counts"]["vertex_moves"] > 0
    assert np.array_equal(a, b)
    assert ra["history"] == rb["history"] and ra["counts"] == rb["counts"]
    assert ra["work_seconds_by_kind"]["project"] < rb["work_seconds_by_kind"]["project"]


def test_a_run_ended_by_its_budget_is_the_same_on_a_slower_machine():
    """The budget is counted work (core.workclock): a projection made much slower (a busy
    machine) makes the run longer in wall time, not shorter in steps. The sleeps alone exceed
    the budget, so a wall-clock budget would have ended the slow run early."""
    points, hexes, surface, _ = pillowed_sphere(10)
    opts = OptimizeOptions(target_sj=0.99, seed=3, time_budget=1.0, patience=50, max_sweeps=1000)
    fast = sphere_project(1.0)
    delay = 0.02
    calls = []

    def slow(x):
        calls.append(len(x))
        time.sleep(delay)
        return fast(x)

    a, ra = optimize_mesh(points, hexes, surface, fast, opts)
    b, rb = optimize_mesh(points, hexes, surface, slow, opts)
    assert len(calls) * delay > opts.time_budget  # the slow-down is larger than the budget
    assert ra["stop_reason"] == rb["stop_reason"] == STOP_TIME
    assert np.array_equal(a, b) and ra["history"] == rb["history"] and ra["seconds"] == rb["seconds"]
    assert rb["wall_seconds"] >= len(calls) * delay and not ra["wall_guard"] and not rb["wall_guard"]
    assert 1.0 <= ra["seconds"] < 2.0  # work seconds: stops at the first poll past the budget
    assert ra["polish"]["iterations"] >= 2 and ra["polish"] == {**rb["polish"], "seconds": ra["polish"]["seconds"]}


def test_target_reached_stops_at_once_on_a_good_mesh():
    pts, hexes, _ = grid(3)
    new, rep = optimize_mesh(pts, hexes, None, None, OptimizeOptions(target_sj=0.65))
    assert rep["stop_reason"] == STOP_TARGET and rep["sweeps"] == 0
    assert np.array_equal(new, pts)


def test_stop_sj_ends_the_same_run_sooner():
    """``stop_sj`` below ``target_sj``: the run aims as it would without it and stops at the
    first check (between sweeps, after a polish) where the min SJ has reached ``stop_sj``."""
    points, hexes, surface, _ = pillowed_sphere(10)
    full_opts = OptimizeOptions(target_sj=0.9, max_sweeps=8, patience=50, polish=False, seed=2)
    full, full_rep = optimize_mesh(points, hexes, surface, sphere_project(1.0), full_opts)
    history = full_rep["history"]
    assert history[-1] > history[1], "the run must still be rising after its second sweep"
    stop = 0.5 * (history[0] + history[1]) if history[1] > history[0] else history[1]
    new, rep = optimize_mesh(points, hexes, surface, sphere_project(1.0),
                             replace(full_opts, stop_sj=stop))
    first_past = next(k for k, m in enumerate(history) if m >= stop)
    assert rep["stop_reason"] == STOP_TARGET and rep["sweeps"] == first_past + 1
    assert rep["history"] == history[:first_past + 1]  # the same sweeps, then the stop
    assert rep["target_sj"] == 0.9 and rep["stop_sj"] == stop
    assert rep["min_sj_after"] >= stop
    assert_report_consistent(rep, new, hexes, full_opts.target_sj)
    with pytest.raises(ValueError, match="stop_sj"):
        optimize_mesh(points, hexes, surface, sphere_project(1.0), replace(full_opts, stop_sj=1.5))


def test_sweep_limit():
    points, hexes, surface, _ = pillowed_sphere(10)
    opts = OptimizeOptions(target_sj=0.99, max_sweeps=2, patience=50)
    new, rep = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    assert rep["stop_reason"] == STOP_SWEEPS and rep["sweeps"] == 2
    assert_report_consistent(rep, new, hexes, opts.target_sj)


def test_no_progress_stops_before_the_sweep_limit():
    points, hexes, surface, _ = pillowed_sphere(8)
    opts = OptimizeOptions(target_sj=0.95, patience=2, max_sweeps=400)
    new, rep = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    assert rep["stop_reason"] == STOP_NO_PROGRESS and rep["sweeps"] < 400
    assert_report_consistent(rep, new, hexes, opts.target_sj)


def test_after_cycle_can_end_the_run_after_a_polish_cycle():
    """``after_cycle`` sees the best state after a cycle that would be followed by another;
    true ends the run there ("handed over"), false changes nothing."""
    points, hexes, surface, _ = pillowed_sphere(8)
    opts = OptimizeOptions(target_sj=0.95, time_budget=30, seed=3)
    full, rep = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    assert len(rep["cycles"]) >= 2  # the run sweeps again after its first polish
    seen = []
    same, rep_same = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts,
                                   after_cycle=lambda p, t: seen.append((p.copy(), t)) is None and False)
    assert np.array_equal(same, full) and rep_same["history"] == rep["history"]
    assert len(seen) == len(rep["cycles"]) - 1  # not after the last one (it stopped anyway)
    assert scaled_jacobian(seen[0][0], hexes).min() == pytest.approx(rep["cycles"][0]["min_sj_after_polish"])
    assert seen[0][1] == pytest.approx(rep["cycles"][0]["seconds"], abs=1e-3)
    first, rep_first = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts, after_cycle=lambda p, t: True)
    assert rep_first["stop_reason"] == STOP_HANDED_OVER and len(rep_first["cycles"]) == 1
    assert np.array_equal(first, seen[0][0])
    assert_report_consistent(rep_first, first, hexes, opts.target_sj)


def test_tiny_time_budget_returns_the_best_state_and_says_so():
    pts, hexes, boundary = perturbed_grid()
    opts = OptimizeOptions(time_budget=1e-6)
    new, rep = optimize_mesh(pts, hexes, None, None, opts, fixed=boundary)
    assert rep["stop_reason"] == STOP_TIME
    assert_report_consistent(rep, new, hexes, opts.target_sj)
    assert scaled_jacobian(new, hexes).min() >= scaled_jacobian(pts, hexes).min()


def test_cancel_raises_and_returns_nothing():
    pts, hexes, boundary = perturbed_grid()
    calls = []

    def cancel():
        calls.append(1)
        return len(calls) > 1  # false at the first poll, true afterwards

    with pytest.raises(CancelledError):
        optimize_mesh(pts, hexes, None, None, OptimizeOptions(), fixed=boundary, cancel=cancel)
    assert len(calls) >= 2


def test_finish_ends_the_run_with_the_best_state_so_far():
    """``finish()`` true after the second quality sweep: the run stops at the next poll with
    "finished on request", returning the best state of the sweeps it made (the same sweeps as
    the run left alone, so far)."""
    points, hexes, surface, _ = pillowed_sphere(10)
    opts = OptimizeOptions(target_sj=0.9, max_sweeps=8, patience=50, seed=2)
    full, full_rep = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts)
    sweeps = []
    new, rep = optimize_mesh(points, hexes, surface, sphere_project(1.0), opts,
                             progress=lambda f, m: sweeps.append(m) if m.startswith("sweep") else None,
                             finish=lambda: len(sweeps) >= 2)
    assert full_rep["stop_reason"] != STOP_FINISHED and full_rep["sweeps"] > 2
    assert rep["stop_reason"] == STOP_FINISHED
    assert 2 <= rep["sweeps"] <= 3 and not rep["cycles"]  # no polish started
    assert rep["history"] == full_rep["history"][:rep["sweeps"]]
    assert rep["min_sj_after"] == max(rep["history"]) >= rep["min_sj_before"]
    assert_report_consistent(rep, new, hexes, opts.target_sj)


def test_finish_waits_for_the_untangling():
    """Asked to finish from the start, a tangled mesh is still untangled first (its best state
    would be inverted), then the run stops."""
    pts, hexes, boundary = perturbed_grid()
    assert scaled_jacobian(pts, hexes).min() <= 0
    new, rep = optimize_mesh(pts, hexes, None, None, OptimizeOptions(target_sj=0.95, max_sweeps=100),
                             fixed=boundary, finish=lambda: True)
    assert rep["stop_reason"] == STOP_FINISHED
    assert rep["n_inverted_after"] == 0 and scaled_jacobian(new, hexes).min() > 0
    assert all(phase.startswith("untangle") for phase in rep["history_phase"][:-1])


def test_progress_is_reported_in_unit_interval():
    pts, hexes, boundary = perturbed_grid()
    seen = []
    optimize_mesh(pts, hexes, None, None, OptimizeOptions(max_sweeps=4), fixed=boundary,
                  progress=lambda f, m: seen.append((f, m)))
    assert seen and all(0.0 <= f <= 1.0 and isinstance(m, str) for f, m in seen)
    assert seen[-1][0] == 1.0


def test_bad_arguments_are_rejected():
    pts, hexes, _ = grid(2)
    with pytest.raises(ValueError):
        optimize_mesh(pts[:, :2], hexes)
    with pytest.raises(ValueError):
        optimize_mesh(pts, hexes[:, :6])
    with pytest.raises(ValueError):
        optimize_mesh(pts, hexes, surface_nodes=np.zeros(3, dtype=bool))
    with pytest.raises(ValueError):
        optimize_mesh(pts, hexes, sweep_nodes=np.zeros(3, dtype=bool))
    with pytest.raises(ValueError):
        optimize_mesh(pts, hexes, options=OptimizeOptions(patience=0))
