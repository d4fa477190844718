"""generate(): stages, progress reporting, cancellation, determinism, settings validation."""

import numpy as np
import pytest

from core.errors import CancelledError, SurfaceError
from core.pipeline import generate
from core.samples import icosphere, uv_torus
from core.settings import Settings
from core.surface import Surface


@pytest.fixture(scope="module")
def torus():
    v, t = uv_torus(1.0, 0.35, 48, 24)
    return Surface.from_arrays(v, t)


def test_progress_reports_every_stage_in_order(torus):
    seen = []
    generate(torus, Settings(stage="dual", resolution=16), progress=lambda s, f, m: seen.append((s, f)))
    stages = [s for s, f in seen if f == 0.0]
    for name in ("check", "sizing", "octree", "dual", "report"):
        assert name in stages
    assert stages.index("sizing") < stages.index("octree") < stages.index("dual")
    assert all(0.0 <= f <= 1.0 for _, f in seen)


@pytest.mark.parametrize("after_calls", [1, 3, 6])
def test_cancel_stops_with_no_result(torus, after_calls):
    calls = {"n": 0}

    def cancel():
        calls["n"] += 1
        return calls["n"] > after_calls

    with pytest.raises(CancelledError):
        generate(torus, Settings(stage="dual", resolution=16), cancel=cancel)
    assert calls["n"] == after_calls + 1  # stopped at the first poll that said yes


def test_dual_is_deterministic(torus):
    a = generate(torus, Settings(stage="dual", resolution=16))
    b = generate(torus, Settings(stage="dual", resolution=16))
    assert np.array_equal(a.points, b.points) and np.array_equal(a.hexes, b.hexes)


def test_density_control_is_monotone(torus):
    counts = [generate(torus, Settings(stage="dual", resolution=r)).report["n_hexes"] for r in (10, 16, 24)]
    assert counts[0] < counts[1] < counts[2]


def test_invalid_settings_name_the_field(torus):
    with pytest.raises(ValueError, match="resolution"):
        generate(torus, Settings(resolution=-3))
    with pytest.raises(ValueError, match="stage"):
        generate(torus, Settings(stage="bogus"))


def test_open_surface_is_refused_before_any_work():
    v, t = icosphere(1.0, 2)
    with pytest.raises(SurfaceError, match="open"):
        generate(Surface.from_arrays(v, t[:-3]), Settings(stage="dual"))


def test_target_hexes_lands_near_the_target(torus):
    from core.density import MAX_EVALUATIONS

    r = generate(torus, Settings(stage="dual", target_hexes=3000))
    history = r.report["density_search"]
    assert 1 <= len(history) <= MAX_EVALUATIONS
    best = min(history, key=lambda e: abs(np.log(e["estimate"] / 3000)))
    assert abs(best["estimate"] / 3000 - 1) < 0.15
    # the pipeline continues from the best evaluation (not necessarily the last)
    assert r.report["surface_cell_size"] == pytest.approx(best["cell_size"])


def test_density_search_finds_a_step_below_a_non_monotone_stretch(monkeypatch):
    """The estimated count is a step function of the cell size and not monotone: glass2's
    estimates (its real search, 11,602 wanted) rise from 12,605 to 12,828 as the cells get
    coarser before dropping to 11,708. The search goes on past that stretch and returns the
    evaluation within the tolerance (with four evaluations it stopped at 12,605, +8.6%)."""
    import core.density as density

    steps = [(0.05, 24193), (0.063, 12605), (0.066, 12779), (0.0695, 12828), (np.inf, 11708)]

    def fake_probe(surface, settings, cell_size, dist, octree_for):
        estimate = next(n for upper, n in steps if cell_size < upper)
        return density.DensityProbe(cell_size, estimate, None, None, None, None)

    monkeypatch.setattr(density, "probe", fake_probe)
    best, history = density.search_cell_size(None, Settings(target_hexes=11602), None, None, 0.0440392)
    assert [e["estimate"] for e in history] == [24193, 12605, 12779, 12828, 11708]
    assert best.estimate == 11708 and density.miss(best.estimate, 11602) <= 1


def test_density_search_accepts_a_count_a_little_below_the_target_but_not_above(monkeypatch):
    """The refinements after the first optimisation add hexes, so an estimate 8% below the
    target ends the search (bone at the authors' count: its first estimate, -8.6%, used to
    start six evaluations alternating between -9% and +10%) and one 8% above does not; the
    best of a search that does not converge is the least miss on the lopsided scale (-11% beats
    +6%)."""
    import core.density as density

    def search(estimates):
        made = iter(estimates)

        def fake_probe(surface, settings, cell_size, dist, octree_for):
            return density.DensityProbe(cell_size, next(made), None, None, None, None)

        monkeypatch.setattr(density, "probe", fake_probe)
        return density.search_cell_size(None, Settings(target_hexes=10000), None, None, 0.05)

    best, history = search([9200, 10800])
    assert len(history) == 1 and best.estimate == 9200
    best, history = search([10800, 9200])
    assert len(history) == 2 and best.estimate == 9200
    best, history = search([10600, 8900] * 3)
    assert len(history) == density.MAX_EVALUATIONS and best.estimate == 8900


def test_size_guard_refuses_before_the_expensive_stages(torus):
    from core.errors import ResourceLimitError

    seen = []
    with pytest.raises(ResourceLimitError, match="max_hexes") as err:
        generate(torus, Settings(stage="final", resolution=30, max_hexes=500), progress=lambda s, f, m: seen.append(s))
    assert "resolution" in str(err.value)  # names the setting to change
    assert "dual" not in seen and "signed_distance" not in seen


def test_memory_guard_uses_free_memory(torus):
    from core.errors import ResourceLimitError
    from core.pipeline import check_size, octree_for

    tree = octree_for(torus, Settings(resolution=16))
    check_size(tree, Settings(resolution=16), available=64 * 2**30)  # plenty: no error
    with pytest.raises(ResourceLimitError, match="free memory"):
        check_size(tree, Settings(resolution=16), available=1024)


def test_extreme_scales_and_offsets_give_the_same_mesh():
    v, t = uv_torus(1.0, 0.35, 48, 24)
    base = generate(Surface.from_arrays(v, t), Settings(stage="dual", resolution=12))
    for scale, shift in ((1e-6, 0.0), (1e6, 0.0), (1.0, 1e6), (1e-3, -3e3)):
        r = generate(Surface.from_arrays(v * scale + shift, t), Settings(stage="dual", resolution=12))
        assert np.array_equal(r.hexes, base.hexes)
        np.testing.assert_allclose((r.points - shift) / scale, base.points, atol=1e-6)


def test_final_meshes_at_the_ends_of_the_size_range_are_the_unit_ones():
    """Within MIN_DIAGONAL .. MAX_DIAGONAL the final stage's quality measures neither overflow
    nor underflow: a sphere scaled by 1e29 or 1e-29 (powers of ten: not exact) gives the unit
    sphere's mesh, scaled."""
    v, t = icosphere(1.0, 3)
    settings = Settings(resolution=8, time_budget=2.0)
    base = generate(Surface.from_arrays(v, t), settings)
    for scale in (1e29, 1e-29):
        r = generate(Surface.from_arrays(v * scale, t), settings)
        assert r.hexes.shape == base.hexes.shape and r.report["n_sj_below_0"] == 0
        assert abs(r.report["min_sj"] - base.report["min_sj"]) < 1e-4
        np.testing.assert_allclose(r.points / scale, base.points, atol=1e-4)  # the roundings differ


@pytest.mark.parametrize("exponent", [-140, -80, -31, 31, 55, 103])
def test_models_too_small_or_too_large_are_refused_with_the_range(exponent):
    """Beyond the size range the scaled Jacobians would be wrong (sixth powers overflow or
    underflow) or the run would fail somewhere inside: the surface check refuses it first."""
    v, t = icosphere(1.0, 2)
    with pytest.raises(SurfaceError, match=r"model size out of range: bounding-box diagonal .*1e-30 to 1e\+30.*rescale"):
        generate(Surface.from_arrays(v * 10.0 ** exponent, t), Settings(resolution=8))


def test_thin_walls_are_reported(tmp_path):
    from core.samples import box

    v, t = box(size=(4.0, 4.0, 0.01), subdivisions=(8, 8, 1))
    r = generate(Surface.from_arrays(v, t), Settings(stage="octree", resolution=8))
    assert "warnings" not in r.report  # only the final stage reports them
    from core.pipeline import octree_for, thin_feature_warnings

    surface = Surface.from_arrays(v, t)
    warnings = thin_feature_warnings(surface, octree_for(surface, Settings(resolution=8)))
    assert warnings and "thinner than two finest cells" in warnings[0]


def test_an_invalid_final_mesh_is_reported_with_what_to_change():
    from core.pipeline import validity_warnings
    from core.quality import quality_summary
    from test_optimize import perturbed_grid

    pts, hexes, _ = perturbed_grid(n=6, amplitude=0.45, seed=1)
    summary = quality_summary(pts, hexes)
    assert summary["n_sj_below_0"] > 5
    (warning,) = validity_warnings(summary, Settings(clearing="vertex", time_budget=30.0))
    assert warning.startswith(f"{summary['n_sj_below_0']} inverted and {summary['n_degenerate']} degenerate hexes")
    assert f"min scaled Jacobian {summary['min_sj']:.3f}" in warning
    assert "clearing 'sdf' (now 'vertex')" in warning and "time budget (now 30 work seconds)" in warning
    # the default rule is not suggested again
    (warning,) = validity_warnings(summary, Settings())
    assert "clearing" not in warning
    # a valid mesh gets no warning
    good, good_hexes, _ = perturbed_grid(n=4, amplitude=0.05, seed=0)
    assert validity_warnings(quality_summary(good, good_hexes), Settings()) == []


def _final_report(attempts, max_rel=0.02):
    return {"deviation": {"max": 2.0 * max_rel, "max_rel": max_rel, "mean_rel": 0.001, "bound_rel": 0.005},
            "attempts": attempts}


def test_deviation_warning_advice_follows_what_the_fit_refinement_did():
    from core.final import MAX_FIT_REFINEMENTS
    from core.pipeline import deviation_warnings

    settings = Settings(time_budget=30.0)
    fit = {"kind": "fit", "min_sj": 0.55, "n_hexes": 100, "kept": True, "deviation": 0.03}
    assert deviation_warnings(_final_report([], max_rel=0.004), settings) == []  # within the bound
    (none,) = deviation_warnings(_final_report([{"kind": "recut", "min_sj": 0.6, "kept": True}]), settings)
    assert none.startswith("the mesh boundary is up to 2.00% of the bounding-box diagonal (0.04 input units)")
    assert "raise the time budget (now 30 work seconds) so the fit refinement can run, or the resolution" in none
    (again,) = deviation_warnings(_final_report([fit]), settings)
    assert "so the fit refinement can run again" in again
    (most,) = deviation_warnings(_final_report([fit] * MAX_FIT_REFINEMENTS), settings)
    assert f"after {MAX_FIT_REFINEMENTS} fit refinements" in most and "time budget" not in most
    rejected = dict(fit, kept=False, deviation=0.05)  # diagonal 2: 2.50%
    branch = dict(fit, kept=False, deviation=0.01, branch="restart")  # not the run's own fit
    (lost,) = deviation_warnings(_final_report([rejected, branch]), settings)
    assert "a fit refinement to 2.50% (min scaled Jacobian 0.550) was not kept" in lost
    assert "raise the resolution (sharp edges and corners" in lost and "time budget" not in lost


def test_a_rotated_cube_says_the_fit_refinement_was_not_kept():
    """The corners of a cube at resolution 10: the fit refinement halves the deviation but costs
    more min SJ than allowed, so the warning asks for resolution, not budget."""
    from core.samples import box

    v, t = box()
    c, s = np.cos(0.5), np.sin(0.5)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    r = generate(Surface.from_arrays(v @ rot.T, t), Settings(resolution=10, time_budget=6.0))
    fits = [a for a in r.report["final"]["attempts"] if a["kind"] == "fit" and "branch" not in a]
    assert fits and not any(a["kept"] for a in fits)
    assert [w for w in r.report["warnings"] if "fit refinement to" in w and "was not kept" in w], r.report["warnings"]


def test_a_final_stage_that_cannot_be_loaded_says_why_and_what_still_works(torus, monkeypatch):
    import sys

    import core
    from core.errors import StageNotAvailableError

    monkeypatch.delattr(core, "final", raising=False)
    monkeypatch.setitem(sys.modules, "core.final", None)  # its import raises ImportError
    with pytest.raises(StageNotAvailableError, match=r"could not be loaded \(.*core\.final.*\).*stage 'dual' or 'octree'"):
        generate(torus, Settings(resolution=8))
    assert generate(torus, Settings(resolution=8, stage="dual")).hexes.shape[0] > 0
