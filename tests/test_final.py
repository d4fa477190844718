"""Final stage end to end: valid, fitted meshes with a quality floor.

Quality floors here are what the pipeline reaches reliably; the targets against the authors'
published numbers (min SJ per model, p99 edge ratio <= 4) are measured by ``bench/run.py``.
Runs use a time budget that is never reached, so the optimiser stops on its own rules (target,
no progress, sweep limit) and results do not depend on the machine's speed.
"""

import csv

import numpy as np
import pytest

from conftest import REFERENCE_CSV, SURFACES
from test_recut import assert_best_attempt_kept
from core.errors import CancelledError
from core.exchange import read_surface
from core.hausdorff import hausdorff
from core.pipeline import OPTIMISING_STAGES, generate
from core.samples import icosphere, nested_spheres, two_spheres
from core.settings import Settings
from core.surface import Surface
from core.topology import boundary_quads, conformity, euler_characteristic, hex_components, quad_surface_components


def reference(model):
    with open(REFERENCE_CSV, newline="") as f:
        return {row["model"]: row for row in csv.DictReader(f)}[model]


UNBOUNDED = 3600.0  # seconds: never reached in these tests


def assert_valid_final(result, surface, min_sj, p99_edge_ratio=5.5):
    sj = result.cell_data["scaled_jacobian"]
    assert sj.min() > 0, f"{int((sj <= 0).sum())} hexes with non-positive SJ (min {sj.min():.3f})"
    assert sj.min() >= min_sj, f"min SJ {sj.min():.3f} < {min_sj}"
    rep = result.report
    assert rep["final"]["optimisation"]["stop_reason"] != "time budget"
    assert not any("inverted" in w for w in rep.get("warnings", [])), rep["warnings"]
    assert rep["max_edge_ratio"] <= 10, rep["max_edge_ratio"]
    assert rep["p99_edge_ratio"] <= p99_edge_ratio, rep["p99_edge_ratio"]
    conf = conformity(result.hexes)
    assert conf.ok, conf
    quads, _ = boundary_quads(result.hexes)
    # closed 2-manifold boundary: every boundary edge in exactly two quads (checked by conformity)
    # and no non-manifold vertices: Euler characteristic per component is even and <= 2
    labels = quad_surface_components(quads)
    for c in range(labels.max() + 1):
        assert euler_characteristic(quads[labels == c]) % 2 == 0
    return sj


@pytest.fixture(scope="module")
def bone():
    surface = read_surface(SURFACES / "bone_tri.raw")
    return surface, generate(surface, Settings(time_budget=UNBOUNDED))


def test_bone_final_mesh_is_valid_and_fitted(bone):
    surface, result = bone
    ref = reference("bone")
    # the issue's bounds: min SJ at least the authors' (0.61; we measure 0.623 with the max-min
    # polish, 0.600 without) and 99th-percentile edge ratio at most 4 (we measure 3.999)
    assert_valid_final(result, surface, float(ref["ref_min_sj"]), p99_edge_ratio=4.0)
    # far fewer slivers than the authors' published mesh (max edge ratio 21.2)
    assert result.report["max_edge_ratio"] < float(ref["ref_max_edge_ratio"])
    h = hausdorff(result.points, result.hexes, surface.vertices, surface.triangles)
    # the issue's bound: max(0.5% of the diagonal, the authors' 0.49%); we measure 0.34%
    assert h["max_rel"] <= 0.005, h
    assert h["mean_rel"] <= 0.002, h
    assert hex_components(result.hexes).max() == 0  # one solid, one connected volume


def test_bone_recut_keeps_the_better_mesh(bone):
    _, result = bone
    assert_best_attempt_kept(result)


def test_bone_deviation_measurements_are_timed_as_their_stage(bone):
    # the fit rule measures the deviation of the first mesh between the timed stages; the
    # report's "deviation" seconds must count it (it showed 0.0: the final report's call hit
    # the cached value)
    _, result = bone
    assert result.report["final"]["deviation"]["max_rel"] > 0
    assert result.report["seconds"]["deviation"] > 0


def test_bone_optimiser_wall_seconds_add_up_over_its_optimisations(bone):
    _, result = bone
    fin, rep = result.report["final"], result.report
    optimising = sum(rep["seconds"].get(k, 0.0) for k in OPTIMISING_STAGES)
    # every optimisation's own wall time, summed: within the optimising stages' time (which also
    # holds their rebuilds) and at least the last optimisation's
    assert fin["optimisation"]["wall_seconds"] <= fin["optimiser_wall_seconds"] <= optimising + 1e-3
    if fin["attempts"]:
        assert fin["optimiser_wall_seconds"] > fin["optimisation"]["wall_seconds"]
    assert "optimiser_wall_seconds" not in rep  # the final report's field only


def test_bone_output_is_in_input_units(bone):
    surface, result = bone
    lo, hi = surface.bbox
    assert np.all(result.points.min(axis=0) >= lo - 1e-6 * surface.diagonal)
    assert np.all(result.points.max(axis=0) <= hi + 1e-6 * surface.diagonal)


def test_sphere_final_mesh_and_determinism():
    v, t = icosphere(1.0, 4)
    surface = Surface.from_arrays(v, t)
    a = generate(surface, Settings(resolution=14, time_budget=UNBOUNDED))
    assert_valid_final(a, surface, 0.6)
    b = generate(surface, Settings(resolution=14, time_budget=UNBOUNDED))
    assert np.array_equal(a.points, b.points) and np.array_equal(a.hexes, b.hexes)
    # surface nodes lie on the input surface
    quads, _ = boundary_quads(a.hexes)
    r = np.linalg.norm(a.points[np.unique(quads)], axis=1)
    assert np.all(np.abs(r - 1.0) < 0.01)


def test_a_low_quality_target_ends_the_default_run_sooner(monkeypatch):
    """Below ``AIM_SJ_FLOOR`` the quality target only says where to stop: the optimiser aims at
    the floor, so its sweeps are the default run's until the target is passed."""
    import core.final as final

    runs = []
    optimise = final.optimize_mesh

    def recorded(*args, **kwargs):
        points, report = optimise(*args, **kwargs)
        runs.append(report)
        return points, report

    monkeypatch.setattr(final, "optimize_mesh", recorded)
    v, t = icosphere(1.0, 4)
    surface = Surface.from_arrays(v, t)  # at resolution 18 its first sweep is below the floor
    default = generate(surface, Settings(resolution=18, time_budget=UNBOUNDED))
    first = runs[0]
    runs.clear()
    # below the floor, and passed by the default run's first sweep
    target = 0.5 * (first["min_sj_before"] + min(first["history"][0], final.AIM_SJ_FLOOR - 0.05))
    assert first["min_sj_before"] < target < final.AIM_SJ_FLOOR
    low = generate(surface, Settings(resolution=18, time_budget=UNBOUNDED, quality_target=target))
    assert low.cell_data["scaled_jacobian"].min() >= target
    assert runs[0]["target_sj"] == final.AIM_SJ_FLOOR and runs[0]["stop_sj"] == target
    assert runs[0]["stop_reason"] == "target reached" and runs[0]["history"] == first["history"][:1]
    assert not [a for a in low.report["final"]["attempts"] if a["kind"] != "fit"]
    assert low.report["final"]["work_seconds"] < default.report["final"]["work_seconds"]


def test_cavity_stays_empty_and_shell_is_one_volume():
    v, t = nested_spheres(1.0, 0.5, 3)
    surface = Surface.from_arrays(v, t)
    result = generate(surface, Settings(resolution=16, time_budget=UNBOUNDED))
    assert_valid_final(result, surface, 0.3)
    centres = result.points[result.hexes].mean(axis=1)
    assert np.all(np.linalg.norm(centres, axis=1) > 0.5)  # nothing inside the cavity
    assert hex_components(result.hexes).max() == 0
    quads, _ = boundary_quads(result.hexes)
    assert quad_surface_components(quads).max() == 1  # outer and inner boundary
    # the shell and its cavity are one solid; the solver files name its two surfaces
    assert not result.cell_data["solid"].any() and result.report["final"]["hexes_per_solid"] == [len(result.hexes)]
    from core.exchange.hexmesh_formats import boundary_faces, boundary_surfaces

    bf = boundary_faces(result.hexes)
    surfaces = boundary_surfaces(result.points, result.hexes, bf, result.cell_data["solid"])
    assert [s.name for s in surfaces] == ["SOLID_1_OUTER", "SOLID_1_CAVITY_1"]
    radius = [np.linalg.norm(result.points[np.unique(bf.quads[s.faces])], axis=1) for s in surfaces]
    assert np.all(np.abs(radius[0] - 1.0) < 0.02) and np.all(np.abs(radius[1] - 0.5) < 0.02)


def _centre_of_shell(v, t, k):
    """Centre of the vertices of the ``k``-th shell (triangle component, in input order)."""
    from core.solids import shell_labels

    labels = shell_labels(t, len(v))
    return v[np.unique(t[labels == k])].mean(axis=0)


def test_two_solids_give_two_volumes():
    v, t = two_spheres(0.5, 1.5, 3)
    surface = Surface.from_arrays(v, t)
    result = generate(surface, Settings(resolution=16, time_budget=UNBOUNDED))
    assert_valid_final(result, surface, 0.5)
    comp = hex_components(result.hexes)
    assert comp.max() == 1
    # each volume is labelled with its input solid, numbered in the order of the input's shells
    solid = result.cell_data["solid"]
    assert solid.dtype == np.int32 and {tuple(np.unique(solid[comp == c])) for c in (0, 1)} == {(0,), (1,)}
    centres = result.points[result.hexes].mean(axis=1)
    in_first = np.linalg.norm(centres - _centre_of_shell(v, t, 0), axis=1) < 0.5
    assert np.array_equal(solid == 0, in_first)
    assert result.report["final"]["hexes_per_solid"] == np.bincount(solid).tolist()


def test_cancel_during_final_stage_returns_nothing():
    v, t = icosphere(1.0, 3)
    surface = Surface.from_arrays(v, t)
    stages = []

    def progress(stage, fraction, message):
        stages.append(stage)

    def cancel():
        return "buffer_layer" in stages

    with pytest.raises(CancelledError):
        generate(surface, Settings(resolution=12), progress=progress, cancel=cancel)
    # stopped at the first poll after the buffer layer started, within one stage step
    assert stages[-1] == "buffer_layer"


def test_finish_keeps_the_best_mesh_so_far():
    """``finish()`` ends the final stage with the best mesh so far: asked while the first
    refinement is being built, the refinement is dropped and the first optimised mesh is the
    result (valid, reported as finished early, with a warning); asked during the first
    optimisation, that optimisation stops "finished on request". A ``finish`` that stays false
    changes nothing."""
    v, t = icosphere(1.0, 4)
    surface = Surface.from_arrays(v, t)
    settings = Settings(resolution=18)
    alone = generate(surface, settings)
    attempts = alone.report["final"]["attempts"]
    assert attempts and attempts[0]["kind"] == "refine", "the default run must refine for this test"
    assert alone.report["final"]["finished_early"] is False
    untouched = generate(surface, settings, finish=lambda: False)
    assert np.array_equal(untouched.points, alone.points) and np.array_equal(untouched.hexes, alone.hexes)
    assert untouched.report["final"]["finished_early"] is False

    stages = []
    early = generate(surface, settings, progress=lambda st, f, m: stages.append(st),
                     finish=lambda: "refine" in stages)
    final = early.report["final"]
    assert final["finished_early"] is True and final["attempts"] == []
    assert final["optimisation"]["stop_reason"] == "handed over"  # the first mesh, as optimised
    assert "refine" in stages and "restart" not in stages
    sj = assert_valid_final(early, surface, 0.3)
    assert sj.min() == final["optimisation"]["min_sj_after"] < alone.report["min_sj"]
    assert [w for w in early.report["warnings"] if w.startswith("finished on request at min scaled Jacobian")]

    sweeps = []
    first = generate(surface, settings, progress=lambda st, f, m: sweeps.append(m) if "sweep" in m else None,
                     finish=lambda: len(sweeps) >= 1)
    opt = first.report["final"]["optimisation"]
    assert opt["stop_reason"] == "finished on request" and opt["sweeps"] <= 2
    assert first.report["final"]["finished_early"] is True and first.report["final"]["attempts"] == []
    assert first.cell_data["scaled_jacobian"].min() > 0


def test_a_wall_too_thin_for_every_cell_is_refused_with_the_settings_to_change():
    """A plate 1% of its width thick at resolution 8: even the finest cells (3 levels below the
    surface cells) are too coarse for a core inside it; the error names them and the settings."""
    from core.errors import SurfaceError
    from core.samples import box

    v, t = box()
    v = v * np.array([1.0, 1.0, 0.01]) / np.ptp(v, axis=0)
    with pytest.raises(SurfaceError, match=r"finest cells are 0\.0156\d* input units.*raise max_refinement \(now 3\)"):
        generate(Surface.from_arrays(v, t), Settings(resolution=8, time_budget=5.0))


def test_solids_whose_mesh_loses_or_bridges_volume_are_warned_about():
    """Every final report has each solid's meshed volume share; a thin torus reduced to a
    fragment (2% of its volume) and two boxes bridged across a gap finer than the cells (twice
    the first box's volume, nothing for the second) get a warning naming the solid and the
    settings; a plain sphere gets neither."""
    from core.samples import box, uv_torus

    v, t = icosphere(1.0, 3)
    plain = generate(Surface.from_arrays(v, t), Settings(resolution=12, time_budget=2.0))
    (share,) = plain.report["final"]["volume_share_per_solid"]
    assert 0.95 < share <= 1.01
    assert not [w for w in plain.report["warnings"] if "of its volume" in w or "times its volume" in w]

    v, t = uv_torus(1.0, 0.02, 96, 12)
    thin = generate(Surface.from_arrays(v, t), Settings(resolution=12, time_budget=2.0))
    (share,) = thin.report["final"]["volume_share_per_solid"]
    assert share < 0.1
    assert [w for w in thin.report["warnings"]
            if w.startswith("the mesh of solid 0 fills only") and "raise max_refinement (now 3)" in w]

    v1, t1 = box(size=(1.0, 1.0, 0.45))
    v, t = np.concatenate([v1, v1 + [0.0, 0.0, 0.5]]), np.concatenate([t1, t1 + len(v1)])
    bridged = generate(Surface.from_arrays(v, t), Settings(resolution=6, time_budget=2.0, max_refinement=1))
    first, second = bridged.report["final"]["volume_share_per_solid"]
    assert 1.9 < first < 2.1 and second == 0.0
    assert [w for w in bridged.report["warnings"]
            if w.startswith("the mesh of solid 0 fills 2.0") and "bridges a gap to another solid" in w]


def test_inverted_hexes_left_by_the_optimiser_are_untangled_off_the_surface(monkeypatch):
    """The last resort (:mod:`core.rescue`): a final mesh with an inverted buffer hex (here
    folded on purpose after the optimisation: one surface node pushed through its core quad)
    comes out valid, its surface nodes there off the surface, with a warning saying how far."""
    import core.final as final
    from core.rescue import untangle_off_surface

    real = final.optimize_mesh

    def folded(points, hexes, surface_nodes, *args, **kwargs):
        new, report = real(points, hexes, surface_nodes, *args, **kwargs)
        buffer_hex = hexes[-1]  # buffer hexes come last: nodes 0-3 on the core, 4-7 on the surface
        new = new.copy()
        new[buffer_hex[4]] = new[buffer_hex[0]] - 0.5 * (new[buffer_hex[4]] - new[buffer_hex[0]])
        return new, report

    monkeypatch.setattr(final, "optimize_mesh", folded)
    monkeypatch.setattr(final, "_improve_from", lambda best, spent, top_level: (best, [], spent))
    v, t = icosphere(1.0, 3)
    surface = Surface.from_arrays(v, t)
    result = generate(surface, Settings(resolution=10, time_budget=2.0))
    rescue = result.report["final"]["rescue"]
    assert rescue["accepted"] and rescue["n_inverted_before"] >= 1 and rescue["n_inverted_after"] == 0
    assert result.cell_data["scaled_jacobian"].min() > 0 and result.report["n_sj_below_0"] == 0
    assert 0 < rescue["max_surface_offset"] < 0.2 and rescue["n_moved_surface_nodes"] >= 1
    assert [w for w in result.report["warnings"] if "inverted hexes were untangled by letting" in w]
    assert not [w for w in result.report["warnings"] if "not valid for a solver" in w]
    # a valid mesh is left as it is
    points, report = untangle_off_surface(result.points, result.hexes, np.zeros(len(result.points), bool), None)
    assert report is None and np.array_equal(points, result.points)
