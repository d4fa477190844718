"""The final stage: from the dual mesh to the fitted, optimised all-hex mesh.

1. signed distance at every dual vertex (material convention, positive inside), exact wherever
   the clearing depends on it (:func:`.clearing.clearing_distances`: outside the surface's
   bounding box a bound decides it);
2. clearing (:mod:`.clearing`) -> core mesh;
3. per solid, only the largest connected core component is kept (a detached chunk would get a
   buffer layer of its own that overlaps the main one); a solid without a core is reported;
4. normal restriction (:mod:`.restriction`), then step 3 again;
5. buffer layer (:mod:`.buffer`), surface nodes at their closest surface points;
6. Laplacian relaxation of the outer layers (:mod:`.smoothing`) and global untangling of the
   inverted region (:mod:`.untangle`). A further mean-ratio smoothing pass of the region below
   SJ 0.5 used to follow; it was dropped after measurement: with the same optimiser budget it
   left the final min SJ unchanged (bone 0.596 vs 0.595, kitten 0.535 vs 0.532, bunny 0.545 vs
   0.543 at the authors' counts) while costing 3-44 s (bunny at default density: 44 s);
7. Jacobian-controlled optimisation with a monotone min-SJ guarantee (:mod:`.optimize`);
8. improvement attempts (:func:`_improve`) while the mesh deviates from the surface by more
   than ``settings.max_deviation`` or the quality target is not reached, and at least
   ``RECUT_MIN_SHARE`` of the optimiser's time budget is left, each warm (nodes the previous
   mesh had start at their optimised positions, no relaxation; the sweeps move only the nodes
   within ``SWEEP_RINGS`` hex rings of those it added or moved, the polish every node) with
   the time left; a kind of attempt that does not gain is not tried again:

   * **fit refinement** (:mod:`.fit_refinement`, first, at most ``MAX_FIT_REFINEMENTS``):
     the leaves holding the boundary and surface samples farther than ``FIT_MARGIN`` of the
     bound are split (with the notches they leave, as below) and the mesh rebuilt as for the
     spot refinement below; the attempts below then run on the refined mesh, and that branch
     is kept when it lowers the deviation at a cost of at most ``FIT_SJ_ALLOWANCE`` min SJ.
     Where the first optimisation's start already deviates, the refinement comes before it
     (:func:`_fitted_start`) when that alone brings the start within the bound; the finished
     mesh is still measured by this rule (on eight, refining before the optimisation once
     took the deviation from 0.52% to 0.40%, and the optimisation moved it back to 0.516%).
     Measured after the first optimisation: eight at default density 0.60% -> 0.41% (min SJ
     0.672 -> 0.636, 3,736 -> 8,558 hexes), the bunny at the authors' count 0.71% -> 0.39%
     (0.612 -> 0.609, 22,954 -> 23,515 hexes); now both are refined first;
   * the quality attempts below, the better mesh (min SJ, and within the deviation bound when
     the previous one was) kept:

   * **octree refinement at the low spots** (:mod:`.spot_refinement`, at most
     ``MAX_REFINEMENTS``): where the hexes within 0.005 of the minimum form spots across a
     2:1 level change (transition templates, which no node movement lifts past their floor),
     the spots' coarse leaves are split together with the leaves in the notches they leave
     (:func:`.spot_refinement.fill_concave_notches`), the octree balanced again, and the dual
     mesh, clearing and steps 3-7 rebuilt (signed distances computed only at the new dual
     points). So that this has budget left, the optimiser of the first attempt (and of a refinement
     that may be followed by another) hands its budget over after the first polish cycle that
     leaves such spots (stop reason ``"handed over"``) instead of cycling on. Measured at
     default density: glass2 0.6025 -> 0.6362 (two refinements, 37 and 6 leaves), bunny at
     the authors' count 0.5676 -> 0.6119 (8 and 35 leaves);
   * **re-cut** (:mod:`.recut`, at most ``MAX_RECUTS``): the worst spot has buffer hexes
     standing on a notch of the core: the cleared dual hexes next to the core under them join
     the core and steps 3-7 run again. Default density: bunny 0.543 -> 0.574, fertility
     0.574 -> 0.610. Optimising only the nodes within 4 or 8 hex layers of the change was 2-5x
     faster but gave fertility 0.5786 only: the whole mesh re-optimised from the new start
     lifts its other spots too;
   * **resume**: when the best mesh's optimiser handed over and nothing else applies, its
     optimisation continues from where it stopped with the time left.

9. **restart** (:func:`_restarted`): when no attempt applies any more and at least
   ``RESTART_MIN_SHARE`` of the budget is left below the quality target, the first mesh is
   optimised again with the next seed and improved as in step 8 with the budget left; the
   better of the two best meshes is kept. Measured on both benchmark tables (session 24): 3
   of 28 runs restart, all three gain (eight at default density 0.6409 -> 0.6517, glass2 at
   the authors' count 0.6186 -> 0.6252, pear there 0.6258 -> 0.6312; 20-26 s more each), the
   others are unchanged.

10. **rescue** (:mod:`.rescue`): a best mesh that still has inverted hexes (surface spikes
    sharper than the cells) gets them untangled with their nodes free, surface nodes leaving the
    surface there (``report["final"]["rescue"]``, a warning saying how far); a valid mesh is
    untouched.

**Finish now**: when the run's ``finish()`` turns true (:func:`.pipeline.generate`), the
optimisation running stops as if its budget were spent (once its untangling is over), no
further attempt or restart starts, and the best mesh so far is the result
(``report["final"]["finished_early"]``); the attempts' progress messages name that mesh's
min SJ ("best mesh so far").

All coordinates are in input units. Hex kinds in ``cell_data["kind"]``: the dual kinds of
:data:`.dual.KIND_NAMES` plus ``KIND_BUFFER`` for buffer hexes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from .buffer import add_buffer_layer
from .cellkeys import sorted_contains
from .clearing import clearing_distances, exact_where_needed, keep_mask
from .distance import TriangleSurfaceDistance
from .dual import Q_PER_GRID, build_dual
from .errors import SurfaceError
from .fit_refinement import deviation_samples, far_leaves, surface_diagonal
from .hausdorff import deviation_summary
from .octree import split_leaves
from .optimize import STOP_HANDED_OVER, OptimizeOptions, optimize_mesh
from .quality import scaled_jacobian
from .recut import recut_additions
from .rescue import untangle_off_surface
from .restriction import restrict
from .smoothing import relax_outer_layers
from .solids import component_solids, mesh_volumes, solid_numbers, solid_of_shell, solid_volumes
from .spot_refinement import coarse_leaves_of_spots, fill_concave_notches, match_points
from .thickness import cast_rays
from .topology import grown_by_hex_rings, hex_components
from .unique import unique
from .untangle import untangle_rounds

KIND_BUFFER = 7
#: re-cuts of the worst near-surface spot (:mod:`.recut`) after the first optimisation
MAX_RECUTS = 4
#: octree refinements at the low spots (:mod:`.spot_refinement`) after the first optimisation
MAX_REFINEMENTS = 3
#: a re-cut or refinement runs only while this share of the optimiser's time budget is left
RECUT_MIN_SHARE = 0.1
#: a refinement runs (and the optimiser hands its budget over for one) only while at least
#: this many work seconds per hex of the mesh are left: a converged refinement took 1.9-2.1
#: ms per hex (glass2, bunny); budget-bound ones gained with 0.67-0.88 ms per hex, while the
#: big meshes lost with less (bumpy_torus at the authors' count, 211k hexes, 0.13 ms per hex:
#: 0.5614 -> 0.555; sphereInShell, 108k, 0.38 ms per hex: 0.628 -> 0.613; their re-cut or
#: further cycles had no budget left)
REFINE_WORK_PER_HEX = 5e-4
#: octree refinements where the mesh deviates from the surface by more than
#: ``settings.max_deviation`` (:mod:`.fit_refinement`)
MAX_FIT_REFINEMENTS = 2
#: such a refinement splits the leaves holding the samples farther than this share of the
#: bound (the optimisation of the new mesh moves its surface nodes again)
FIT_MARGIN = 0.8
#: a fit refinement is kept when it lowers the deviation and costs at most this much min SJ
FIT_SJ_ALLOWANCE = 0.05
#: with ``settings.target_hexes``, an attempt is kept only while the mesh has at most this
#: share more hexes than the target (or no more than the mesh it would replace)
TARGET_HEXES_SLACK = 0.15
#: the final stage's optimisations run again with the next seed when this share of the budget
#: is left unspent below the quality target (:func:`_restarted`)
RESTART_MIN_SHARE = 0.4
#: a warm attempt's sweeps move only the nodes within this many hex rings of the nodes it
#: added or moved (its polish and the band sweeps near the minimum move every node). Both
#: tables (session 21): mean min SJ +0.0020 at default density and +0.0021 at the authors'
#: counts with 4 rings (2: +0.0035 / +0.0007; 1: -0.0001; 8: +0.0017 with fertility below
#: the authors'): within the spread of a few hundredths, but fertility, the tightest row,
#: 0.588 -> 0.608 (docs/method-choices.md)
SWEEP_RINGS = 4
#: the optimisers aim at (their objectives' target, :class:`.optimize.OptimizeOptions`
#: ``target_sj``) the quality target or this, whichever is higher; a lower quality target only
#: ends the same run sooner (``stop_sj``). Aiming at a low target itself pushes fewer hexes up
#: and gets there later, if at all: the bunny at default density with ``quality_target`` 0.57
#: ended at 0.5694 after 30.9 s aiming at 0.57 (session 25), where the run aiming at 0.65 is
#: past 0.57 after 13 s (docs/method-choices.md: "A lower quality target ends the run sooner")
AIM_SJ_FLOOR = 0.65


class _OverCount(Exception):
    """An attempt's rebuilt mesh has more hexes than it may keep (``n_hexes``): it is dropped
    before its optimisation, which could not make it count."""

    def __init__(self, n_hexes):
        super().__init__(n_hexes)
        self.n_hexes = int(n_hexes)


class _FinishedEarly(Exception):
    """The run was asked to finish (``runner.finishing()``) while an attempt's mesh was being
    rebuilt: the attempt is dropped unfinished and the best mesh so far stays."""


def _compact(points, hexes):
    used = np.zeros(points.shape[0], dtype=bool)
    used[hexes.ravel()] = True
    remap = np.cumsum(used) - 1
    return points[used], remap[hexes], used


def largest_component_per_solid(hexes, d, dist: TriangleSurfaceDistance, points, shell_solid, tri_shell):
    """(H,) bool keeping, for every solid, its largest face-connected component of hexes.

    Returns ``(keep, solids_with_core (set))``.
    """
    keep = np.zeros(hexes.shape[0], dtype=bool)
    if hexes.shape[0] == 0:
        return keep, set()
    comp = hex_components(hexes)
    n_comp = comp.max() + 1
    size = np.bincount(comp, minlength=n_comp)
    # the deepest vertex of each component decides its solid
    first, comp_solid = component_solids(comp, hexes, d, points, dist, shell_solid, tri_shell)
    best = {}
    for c, s in zip(comp[first].tolist(), comp_solid.tolist()):
        if s not in best or size[c] > size[best[s]]:
            best[s] = c
    keep = np.isin(comp, np.array(sorted(best.values())))
    return keep, set(best)


def finish(surface, octree, points, hexes, cell_data, settings, runner, distance=None, index=None):
    """Run the final stage on the dual mesh (input units) of ``octree``; returns ``(points,
    hexes, cell_data, octree)``, the octree the mesh was made from (a refinement at the low
    spots changes it, see :func:`_improve`).

    ``distance``/``index``: signed distances at ``points`` and the distance index when a
    previous step (the density search) already computed them.
    """
    dist = index or runner.timed("distance_index", TriangleSurfaceDistance, surface.vertices, surface.triangles)
    if distance is not None:
        d, exact = distance, None
    else:
        d, exact = runner.timed("signed_distance", clearing_distances, dist, points, hexes, surface.bbox,
                                settings.clearing)
    kind = cell_data["kind"]
    cleared = runner.timed("clearing", keep_mask, settings.clearing, d, points, hexes, settings.clearance)
    tri_shell, shell_solid = solid_of_shell(surface.vertices, surface.triangles)
    context = _Context(surface, octree, _grid_q(octree, points), points, hexes, kind, d, dist, tri_shell,
                       shell_solid, settings, runner, exact)
    start, fit_first = _fitted_start(context, cleared, runner)
    context, cleared = start.context, start.core_in
    best = _optimised(start, settings.time_budget, runner.timed, "optimise", hand_over=MAX_REFINEMENTS > 0)
    best, attempts, spent = _improve_from(best, best.optimisation["seconds"], top_level=True)
    best, attempts = _restarted(context, cleared, best, attempts, spent)
    best, rescue = _rescued(best)
    final_report = {
        "n_core_hexes": best.n_core,
        "n_buffer_hexes": int(best.hexes.shape[0] - best.n_core),
        "n_solids": context.n_solids,
        "n_surface_nodes_ray_placed": best.n_ray_placed,
        "n_solids_meshed": best.n_solids_meshed,
        "restriction": best.restriction,
        "untangle": best.untangle,
        "optimisation": best.optimisation,
        # the octree refined before the first optimisation where its start deviated (None: it
        # did not, or the bound is off)
        "fit_first": fit_first,
        "attempts": attempts,
        # the optimisers' work seconds in all (of settings.time_budget; a run ends at the
        # first check past it), the restart's included
        "work_seconds": round(spent + sum(a["work_seconds"] for a in attempts if a["kind"] == "restart"), 4),
        # the wall seconds the optimisations of those work seconds took (machine-dependent)
        "optimiser_wall_seconds": round(runner.extra.pop("optimiser_wall_seconds", 0.0), 4),
        # ``finish()`` ended the optimisation early (:func:`.pipeline.generate`)
        "finished_early": bool(runner.finished_early),
        # inverted hexes left by the optimisation, untangled off the surface (:mod:`.rescue`)
        "rescue": rescue,
    }
    if rescue is not None and rescue["accepted"]:
        runner.extra.setdefault("warnings", []).append(_rescue_warning(rescue, surface_diagonal(surface)))
    if settings.max_deviation > 0:  # usually measured already by the fit rule
        runner.step("deviation", 0.0, "deviation...")
        _, _, dists = _deviation(best)
        runner.step("deviation", 1.0, "deviation done")
        final_report["deviation"] = deviation_summary(dists, surface_diagonal(surface), settings.max_deviation)
    solid = _hex_solids(best)
    final_report["hexes_per_solid"] = np.bincount(solid, minlength=context.n_solids).tolist()
    share = (mesh_volumes(best.points, best.hexes, solid, context.n_solids)
             / solid_volumes(surface.vertices, surface.triangles, context.tri_shell, context.shell_solid))
    final_report["volume_share_per_solid"] = [round(float(x), 6) for x in share]
    runner.extra.setdefault("warnings", []).extend(_volume_warnings(share, final_report["hexes_per_solid"],
                                                                    best.context.octree.frame, settings))
    runner.extra["final"] = final_report
    return best.points, best.hexes, {"kind": best.kind.astype(np.int32), "solid": solid}, best.context.octree


#: a solid's mesh filling less than the first share of its volume or more than the second
#: gets a warning (the buffer layer is on the surface: 0.97-1.0 on meshes that keep every part;
#: the tips of a 30:1:1 ellipsoid lost at resolution 10: 0.61; two boxes 0.01 apart bridged
#: into one mesh: 1.96)
VOLUME_SHARE_RANGE = (0.8, 1.2)


def _volume_warnings(share, hexes_per_solid, frame, settings):
    """Warnings for solids whose mesh fills far less of their volume than they enclose (parts
    thinner than the finest cells lost; a solid without hexes is reported where its core is
    missing) or far more (the mesh bridges a gap to another solid)."""
    finest = frame.finest_cell
    advice = (f"thinner than the finest cells ({finest:.4g} input units); raise max_refinement (now "
              f"{settings.max_refinement}) or the density")
    out = []
    for k, (x, n) in enumerate(zip(share, hexes_per_solid)):
        if n and x < VOLUME_SHARE_RANGE[0]:
            out.append(f"the mesh of solid {k} fills only {100 * x:.1f}% of its volume: parts of it are lost, "
                       f"being {advice}")
        elif x > VOLUME_SHARE_RANGE[1]:
            out.append(f"the mesh of solid {k} fills {x:.2f} times its volume: it bridges a gap to another solid "
                       f"{advice}")
    return out


def _rescued(best):
    """``(best, report)``: ``best`` with its inverted hexes untangled off the surface
    (:func:`.rescue.untangle_off_surface`; its deviation measured again), or as it was (report
    None: none inverted)."""
    if best.sj.min() > 0:  # the attempt's SJ is known: no whole-mesh pass for a valid mesh
        return best, None
    n_core_points = best.core_node_dual.shape[0]
    surface_nodes = np.arange(best.points.shape[0]) >= n_core_points
    points, report = untangle_off_surface(best.points, best.hexes, surface_nodes,
                                          closest_point_projector(best.context.dist))
    if report is None or not report["accepted"]:
        return best, report
    return replace(best, points=points, sj=scaled_jacobian(points, best.hexes), deviation=None), report


def _rescue_warning(rescue, diagonal):
    x, y, z = rescue["where"] or (float("nan"),) * 3
    offset = rescue["max_surface_offset"]
    return (f"{rescue['n_inverted_before'] - rescue['n_inverted_after']} inverted hexes were untangled by letting "
            f"{rescue['n_moved_surface_nodes']} surface nodes leave the surface, by up to {offset:.4g} input units "
            f"({100 * offset / diagonal:.2f}% of the bounding-box diagonal) near ({x:.4g}, {y:.4g}, {z:.4g}): "
            "the surface has spikes or folds sharper than the cells there; a higher resolution follows it closer")


def _hex_solids(best):
    """(H,) int32: the 0-based number of the input solid of every hex of ``best``
    (:func:`.solids.solid_numbers`; a solid without a mesh keeps its number). Each connected
    component of the mesh is one solid's volume; its deepest core node (by the signed distance
    of its dual point) decides which, as it decided the core's components."""
    c = best.context
    hexes = best.hexes
    if hexes.shape[0] == 0:
        return np.zeros(0, dtype=np.int32)
    n_core_points = best.core_node_dual.shape[0]
    depth = np.full(best.points.shape[0], -np.inf)
    depth[:n_core_points] = c.d[best.core_node_dual]
    positions = np.zeros_like(best.points)
    positions[:n_core_points] = c.points[best.core_node_dual]
    comp = hex_components(hexes)
    _, comp_solid = component_solids(comp, hexes, depth, positions, c.dist, c.shell_solid, c.tri_shell)
    # a solid's id is its outer shell's, so that shell's number is the solid's; the solids come
    # per component, in label order
    return solid_numbers(c.shell_solid)[comp_solid][comp].astype(np.int32)


def _improve(best, spent):
    """Octree refinements where the mesh is too far from the surface, then refinements, re-cuts
    and a resumed optimisation of the low spots; returns ``(best, attempts)``, one report dict
    per attempt in the order they ran (``kind``: "fit", "refine", "recut" or "resume";
    ``min_sj``, ``n_hexes`` (of the attempt's mesh), ``kept``, ``optimiser_seconds``
    (work seconds), ``stop_reason`` (of its optimisation, :mod:`.optimize`);
    ``deviation`` in input units where it was measured: fit refinements and attempts that
    raised the minimum; the attempts made on a branch follow the attempt that started it with
    ``branch: "fit"`` or ``"refine"``, and that entry's ``kept`` says whether the branch's best
    mesh was kept).

    While the deviation from the surface (two-sided, :mod:`.fit_refinement`) exceeds
    ``settings.max_deviation`` of the bounding-box diagonal, the leaves holding the samples
    beyond ``FIT_MARGIN`` of that bound are split (at most ``MAX_FIT_REFINEMENTS``) and the
    refined mesh improved by the attempts below on its own (a refinement along a fillet puts
    2:1 level changes next to the surface, which the spot refinement then lifts: eight at
    default density 0.60% -> 0.41%, min SJ 0.578 before that step); the refined branch is kept
    when it lowers the deviation at a cost of at most ``FIT_SJ_ALLOWANCE`` min SJ.

    While the quality target is not reached and at least ``RECUT_MIN_SHARE`` of the optimiser
    budget is left, each round takes the first applicable of: an octree refinement of the
    spots that span a level change (:mod:`.spot_refinement`; only while
    ``REFINE_WORK_PER_HEX`` work seconds per hex are left); a re-cut of the worst spot's
    buffer hexes (:mod:`.recut`); when the best mesh's optimiser handed its budget over for a
    refinement, that optimisation resumed (warm, same core). An attempt runs warm with the
    budget left; the better mesh (min SJ, not beyond the deviation bound when it was within,
    and with ``target_hexes`` at most ``TARGET_HEXES_SLACK`` above the target count or the
    best mesh's count; an attempt past that count once rebuilt is dropped before its
    optimisation, entry ``skipped``, ``min_sj`` None) is kept,
    and a kind of attempt that does not raise the minimum is not tried again (at most
    ``MAX_REFINEMENTS`` / ``MAX_RECUTS``). A refinement that is not better is explored
    once, as a branch like the fit refinement's: its own spots are refined / re-cut with the
    budget left and the branch's best mesh is kept if it is better (its first optimisation
    is not its end state: glass2 at the authors' count 0.582 -> 0.615 -> 0.630 -> 0.638).
    """
    best, attempts, _ = _improve_from(best, spent, top_level=True)
    return best, attempts


def _improve_from(best, spent, top_level):
    """:func:`_improve` from ``best`` with ``spent`` optimiser work seconds used; fit
    refinements and explored branches only when ``top_level`` (a branch is improved with
    ``top_level=False``). Returns ``(best, attempts, spent)``."""
    settings, runner = best.context.settings, best.context.runner
    bound = settings.max_deviation * surface_diagonal(best.context.surface)
    attempts = []

    def count(kind):
        return sum(a["kind"] == kind and "branch" not in a for a in attempts)

    def count_limit(than):
        return _count_limit(than.hexes.shape[0], settings)

    def within_count(attempt, than):
        return _within_count(attempt, than, settings)

    def better(attempt, than):
        return _better(attempt, than, settings)

    tried_out = set()
    while not runner.finishing():
        needs_quality = best.sj.min() < settings.quality_target
        needs_fit = (top_level and bound > 0 and "fit" not in tried_out and count("fit") < MAX_FIT_REFINEMENTS
                     and _deviation(best)[0] > bound)
        if not (needs_quality or needs_fit):
            break
        left = settings.time_budget - spent
        if left < RECUT_MIN_SHARE * settings.time_budget:
            break
        step = None
        limit = count_limit(best)  # an attempt past it is dropped unoptimised
        if needs_fit and _refinement_affordable(left, len(best.hexes), settings):
            worst, samples, dists = _deviation(best)
            leaves = far_leaves(best.context.octree, samples, dists, FIT_MARGIN * bound)
            leaves = fill_concave_notches(best.context.octree, leaves)
            if leaves.size:
                hand_over = count("refine") < MAX_REFINEMENTS
                step = ("fit", {"n_split_leaves": int(leaves.size), "deviation_before": worst},
                        lambda: _refined_attempt(best, leaves, left, hand_over=hand_over, name="fit", max_hexes=limit))
        if (step is None and needs_quality and "refine" not in tried_out and count("refine") < MAX_REFINEMENTS
                and _refinement_affordable(left, len(best.hexes), settings)):
            leaves = coarse_leaves_of_spots(best.context.octree, best.sj, best.hexes,
                                            _node_grid(best.context.points_q, best.core_node_dual, best.partner))
            leaves = fill_concave_notches(best.context.octree, leaves)
            if leaves.size:
                last = count("refine") + 1 == MAX_REFINEMENTS
                step = ("refine", {"n_split_leaves": int(leaves.size)},
                        lambda: _refined_attempt(best, leaves, left, hand_over=not last, max_hexes=limit))
        if step is None and needs_quality and "recut" not in tried_out and count("recut") < MAX_RECUTS:
            adds = recut_additions(best.sj, best.hexes, best.n_core, best.quad_owner, best.core_dual_index,
                                   best.context.hexes, best.core_mask)
            if adds.size:
                step = ("recut", {"n_added": int(adds.size)},
                        lambda: _warm_attempt(best, adds, left, "recut", max_hexes=limit))
        if (step is None and needs_quality and "resume" not in tried_out
                and best.optimisation["stop_reason"] == STOP_HANDED_OVER):
            step = ("resume", {}, lambda: _warm_attempt(best, np.zeros(0, np.int64), left, "resume"))
        if step is None:
            if needs_fit:  # nothing to split (or no budget for it): the fit is what it is
                tried_out.add("fit")
                continue
            break
        name, entry, run = step
        t0 = time.perf_counter()
        try:
            attempt = run()
        except _OverCount as over:
            attempts.append({"kind": name, **entry, "min_sj": None, "n_hexes": over.n_hexes, "kept": False,
                             "optimiser_seconds": 0.0, "skipped": "more hexes than the target allows"})
            tried_out.add(name)
            continue
        except _FinishedEarly:
            break
        finally:
            runner.add_seconds(name, time.perf_counter() - t0)
        spent += attempt.optimisation["seconds"]
        tried = attempt
        branch = []
        if top_level and (name == "fit" and _deviation(attempt)[0] < _deviation(best)[0]
                          or name == "refine" and not better(attempt, best) and within_count(attempt, best)):
            # the refined mesh's own low spots: a refinement puts 2:1 level changes where it
            # splits, which the next refinement lifts (glass2 at the authors' count: a
            # refinement at 0.582, its branch 0.638)
            attempt, branch, spent = _improve_from(attempt, spent, top_level=False)
        if name == "fit":
            improved = (_deviation(attempt)[0] < _deviation(best)[0] and within_count(attempt, best)
                        and attempt.sj.min() >= best.sj.min() - FIT_SJ_ALLOWANCE)
        else:
            improved = better(attempt, best)
        attempt_sj, attempt_seconds = tried.sj.min(), tried.optimisation["seconds"]
        entry = {"kind": name, **entry, "min_sj": float(attempt_sj), "n_hexes": int(tried.hexes.shape[0]),
                 "kept": bool(improved), "optimiser_seconds": attempt_seconds,
                 "stop_reason": tried.optimisation["stop_reason"]}
        if tried.deviation is not None:  # measured only where a decision needed it
            entry["deviation"] = tried.deviation[0]
        attempts.append(entry)
        attempts.extend(dict(a, branch=name) for a in branch)
        if improved:
            best = attempt
            if branch:  # the branch has run the quality attempts on it already
                tried_out |= {"refine", "recut", "resume"}
        else:
            tried_out.add(name)
    return best, attempts, spent


def _count_limit(n_hexes, settings):
    """With ``target_hexes``: the most hexes a mesh replacing one of ``n_hexes`` may have (the
    count's slack ``TARGET_HEXES_SLACK``, or no more than ``n_hexes``); else None."""
    if settings.target_hexes is None:
        return None
    return max((1 + TARGET_HEXES_SLACK) * settings.target_hexes, n_hexes)


def _within_count(attempt, than, settings):
    """``attempt`` has no more hexes than :func:`_count_limit` allows in place of ``than``."""
    limit = _count_limit(than.hexes.shape[0], settings)
    return limit is None or attempt.hexes.shape[0] <= limit


def _better(attempt, than, settings):
    """``attempt`` replaces ``than``: a higher minimum, within the count (:func:`_within_count`),
    and within the deviation bound when ``than`` was (or no farther than ``than``)."""
    bound = settings.max_deviation * surface_diagonal(attempt.context.surface)
    return (attempt.sj.min() > than.sj.min() and _within_count(attempt, than, settings)
            and (bound <= 0 or _deviation(attempt)[0] <= max(bound, _deviation(than)[0])))


def _restarted(context, cleared, best, attempts, spent):
    """``(best, attempts)`` after a second run of the final stage's optimisations when the
    first left at least ``RESTART_MIN_SHARE`` of the budget unspent below the quality target
    (every kind of attempt tried out): the first mesh optimised again with the next seed
    (another colouring of the vertex sweeps, :mod:`.optimize`) and improved as the first was
    (:func:`_improve`), with the budget left; its best mesh is kept when it is better
    (:func:`_better`), so the minimum never drops. The run's outcome ranges over a few
    hundredths with the last bits of the arithmetic; so does it with the seed (glass2 at the
    authors' count, seeds 0-4: 0.6186, 0.6252, 0.6200, 0.6064, 0.6226), and a run that stops
    early spends its budget on a second sample. Reported as an attempt of kind
    ``"restart"`` (its ``seed``, ``best_min_sj`` and ``work_seconds``; its own attempts
    follow it with ``branch: "restart"``, those of a branch it explored with
    ``"restart/<kind>"``); its wall seconds are the stage ``restart``."""
    settings, runner = context.settings, context.runner
    left = settings.time_budget - spent
    if (best.sj.min() >= settings.quality_target or left < RESTART_MIN_SHARE * settings.time_budget
            or runner.finishing()):
        return best, attempts
    again = replace(settings, seed=settings.seed + 1, time_budget=left)
    seconds_before = dict(runner.seconds)
    t0 = time.perf_counter()
    try:
        first = _mesh_from_core(replace(context, settings=again), cleared, left, _untimed(runner, "restart"),
                                "restart", hand_over=MAX_REFINEMENTS > 0, best_sj=float(best.sj.min()))
        second, branch, used = _improve_from(first, first.optimisation["seconds"], top_level=True)
    except _FinishedEarly:  # asked to finish while the restart's first mesh was being rebuilt
        return best, attempts
    finally:  # the restart's attempts are timed with it
        runner.seconds.clear()
        runner.seconds.update(seconds_before)
        runner.add_seconds("restart", time.perf_counter() - t0)
    kept = _better(second, best, settings)
    attempts = attempts + [{"kind": "restart", "seed": again.seed, "min_sj": float(first.sj.min()),
                            "n_hexes": int(first.hexes.shape[0]), "kept": bool(kept),
                            "optimiser_seconds": first.optimisation["seconds"],
                            "stop_reason": first.optimisation["stop_reason"],
                            "best_min_sj": float(second.sj.min()), "work_seconds": round(used, 4)}]
    # a branch the restart explored keeps its name under the restart's
    attempts += [dict(a, branch="restart" + ("/" + a["branch"] if "branch" in a else "")) for a in branch]
    return (second if kept else best), attempts


def _fitted_start(c: _Context, cleared, runner):
    """``(start, report)``: the first optimisation's start (:func:`_start_of`) for the cleared
    dual hexes, on an octree refined first where that start deviates from the surface.

    When the start's two-sided deviation (:func:`.fit_refinement.deviation_samples`, relaxed
    and untangled nodes, input units) exceeds ``settings.max_deviation`` of the diagonal, the
    leaves holding the samples beyond ``FIT_MARGIN`` of the bound are split (with their
    notches) and the start rebuilt on that octree, as the fit refinement after the
    optimisation does (:func:`_improve`), but before any optimisation is spent on the coarser
    mesh. The refined start is taken only when it is within the bound itself: a smooth part
    finer than the cells (the bunny's ears, eight's fillets) then fits, while at sharp edges
    and corners a refinement only rounds them off more finely (a rotated cube at resolution
    10 / 20 / 40: 10.7 / 4.7 / 2.4% of the diagonal before, 4.7 / 2.6 / 0.86% after), so
    there the fit rule after the optimisation weighs the quality it costs against the
    unrefined mesh (``FIT_SJ_ALLOWANCE``). Nor is it taken with more hexes than
    ``target_hexes`` allows (``TARGET_HEXES_SLACK``), or when asked to finish while it is
    rebuilt. The finished mesh is measured again by the rule after the optimisation.

    Measured (session 28, both tables' 28 runs): the five runs whose finished first mesh
    needed a fit refinement (eight and fertility at default density; bunny, fertility and
    glass2 at the authors' counts) are exactly the five whose start exceeds the bound, each
    refined start is within it (0.39-0.40%), and at the bunny's count the start's 109 leaves
    hold all 80 of the finished mesh's. Against the fit refinement after the first
    optimisation: eight 0.652 in 73 s -> 0.657 in 14 s, fertility 0.610 -> 0.624, glass2 at
    its count 0.625 in 121 s -> 0.631 in 92 s, the bunny at its count 0.612 in 66 s -> 0.607
    in 44 s (the other 23 runs unchanged). Progress stage ``fit_first``; its seconds count as
    ``fit``, its measurements as ``deviation``.

    ``report``: None when the start is within the bound (or the bound is 0), else
    ``deviation_before`` and ``deviation_after`` (of the refined start; input units),
    ``n_split_leaves``, ``n_hexes_before``, ``n_hexes_refined``, ``n_hexes`` (of the start
    taken) and ``taken``."""
    start = _start_of(c, cleared, runner.timed)
    bound = c.settings.max_deviation * surface_diagonal(c.surface)
    if bound <= 0:
        return start, None
    worst, samples, dists = _measured_deviation(c, start.untangled, start.layered.layer.hexes, start.boundary_quads)
    if worst <= bound:
        return start, None
    leaves = fill_concave_notches(c.octree, far_leaves(c.octree, samples, dists, FIT_MARGIN * bound))
    n_before = int(start.layered.layer.hexes.shape[0])
    report = {"deviation_before": worst, "n_split_leaves": int(leaves.size), "n_hexes_before": n_before,
              "n_hexes": n_before, "taken": False}
    if not leaves.size:
        return start, report
    limit = _count_limit(n_before, c.settings)
    timed = _untimed(runner, "fit_first")
    t0 = time.perf_counter()
    try:
        context, core_in = _refined_context(c, leaves, timed)
        refined = _start_of(context, core_in, timed, max_hexes=limit)
    except _OverCount as over:
        report["n_hexes_refined"] = over.n_hexes
        return start, report
    except _FinishedEarly:
        return start, report
    finally:
        runner.add_seconds("fit", time.perf_counter() - t0)
    after = _measured_deviation(c, refined.untangled, refined.layered.layer.hexes, refined.boundary_quads)[0]
    report.update(deviation_after=after, n_hexes_refined=int(refined.layered.layer.hexes.shape[0]))
    if report["deviation_after"] > bound:
        return start, report
    report.update(n_hexes=report["n_hexes_refined"], taken=True)
    return refined, report


def _deviation(attempt):
    """``(max, samples, distances)``: the two-sided deviation of ``attempt`` from the surface
    (:func:`_measured_deviation`), measured once per attempt (the fit rule and the attempts'
    comparisons measure it between the timed stages: bumpy_torus at the authors' count 1.9 s)."""
    if attempt.deviation is None:
        attempt.deviation = _measured_deviation(attempt.context, attempt.points, attempt.hexes,
                                                attempt.hexes[attempt.n_core:, 4:])
    return attempt.deviation


def _measured_deviation(c: _Context, points, hexes, boundary_quads):
    """``(max, samples, distances)``: the two-sided deviation of a mesh of ``c`` from its
    surface (:func:`.fit_refinement.deviation_samples`; ``boundary_quads``: the outer faces of
    the buffer hexes), input units; its seconds are added to the stage ``deviation``."""
    t0 = time.perf_counter()
    samples, dists = deviation_samples(points, hexes, c.surface, c.dist, quads=boundary_quads)
    c.runner.add_seconds("deviation", time.perf_counter() - t0)
    return (float(dists.max()) if dists.size else 0.0, samples, dists)


def _refinement_affordable(left, n_hexes, settings):
    """Whether ``left`` work seconds pay for a refinement of a mesh of ``n_hexes``: at least
    ``RECUT_MIN_SHARE`` of the budget and ``REFINE_WORK_PER_HEX`` per hex."""
    return left >= max(RECUT_MIN_SHARE * settings.time_budget, REFINE_WORK_PER_HEX * n_hexes)


def _warm_attempt(best, adds, left, name, max_hexes=None):
    """The core of ``best`` plus the dual hexes ``adds`` (none: the optimisation resumed),
    meshed warm with ``left`` work seconds (``max_hexes``: see :func:`_mesh_from_core`)."""
    core_in = best.core_in.copy()
    core_in[adds] = True
    return _mesh_from_core(best.context, core_in, left, _untimed(best.context.runner, name), name, warm=best,
                           max_hexes=max_hexes)


def _refined_attempt(best, leaves, left, hand_over=False, name="refine", max_hexes=None):
    """The octree of ``best`` with ``leaves`` split (:func:`_refined_context`), meshed warm
    with ``left`` work seconds (progress and timing as the stage ``name``; ``max_hexes``: see
    :func:`_mesh_from_core`)."""
    timed = _untimed(best.context.runner, name)
    context, cleared = _refined_context(best.context, leaves, timed)
    return _mesh_from_core(context, cleared, left, timed, name, warm=_warm_in(best, context), hand_over=hand_over,
                           max_hexes=max_hexes)


def _refined_context(c, leaves, timed):
    """``(context, cleared)`` of the octree of ``c`` with ``leaves`` split: new dual mesh,
    signed distances (computed only at the new dual points), clearing."""
    octree = timed("octree", split_leaves, c.octree, leaves)
    dual = timed("dual", build_dual, octree)
    points = octree.frame.to_input(dual.points_grid)
    old = match_points(c.points_q, dual.points_q)
    d = np.empty(len(points))
    d[old >= 0] = c.d[old[old >= 0]]
    exact = np.ones(len(points), dtype=bool)
    if c.exact is not None:
        exact[old >= 0] = c.exact[old[old >= 0]]
    fresh = np.flatnonzero(old < 0)
    if fresh.size:
        d[fresh] = timed("signed_distance", c.dist.signed_distance, points[fresh])
    # the new hexes may keep points whose distance is only a bound (outside the bounding box)
    timed("signed_distance", exact_where_needed, c.dist, points, dual.hexes, d, exact, c.settings.clearing)
    cleared = timed("clearing", keep_mask, c.settings.clearing, d, points, dual.hexes, c.settings.clearance)
    context = replace(c, octree=octree, points_q=dual.points_q, points=points, hexes=dual.hexes,
                      kind=dual.kind, d=d, exact=None if exact.all() else exact)
    return context, cleared


def _warm_in(warm, context):
    """``warm`` (an attempt on another dual mesh) as seen from ``context``: its core points
    re-indexed by the dual points of ``context`` at the same grid position (points that are
    gone, and surface nodes over them, dropped), sorted by dual index as the warm start needs."""
    new_of_old = match_points(context.points_q, warm.context.points_q)
    n_cp = warm.core_node_dual.shape[0]
    new_idx = new_of_old[warm.core_node_dual]
    kept = np.flatnonzero(new_idx >= 0)
    kept = kept[np.argsort(new_idx[kept], kind="stable")]
    position = np.full(n_cp, -1, dtype=np.int64)
    position[kept] = np.arange(kept.size)
    partner = position[warm.partner]
    surface_kept = np.flatnonzero(partner >= 0)
    points = np.concatenate([warm.points[kept], warm.points[n_cp + surface_kept]])
    return replace(warm, points=points, core_node_dual=new_idx[kept], partner=partner[surface_kept], deviation=None)


def _grid_q(octree, points):
    """Dual points (input units) back to exact integer coordinates in 1/125 grid units."""
    return np.rint(octree.frame.to_grid(points) * Q_PER_GRID).astype(np.int64)


def _node_grid(points_q, core_node_dual, partner):
    """(n_nodes, 3) grid position of the dual point (``points_q``, 1/125 grid units) every node
    of a finished mesh came from: core point k from ``core_node_dual[k]``, surface node j (node
    ``n_core_points + j``) from its core partner's."""
    return points_q[np.concatenate([core_node_dual, core_node_dual[partner]])] / Q_PER_GRID


def _untimed(runner, name):
    """A ``timed`` that runs the step with progress and cancellation but keeps no seconds
    (the attempts are timed together as the stage ``name``: ``recut`` or ``refine``); a step
    asked to finish first raises :class:`_FinishedEarly`."""

    def timed(stage, fn, *args, **kwargs):
        runner.step(name, 0.0, f"{name}: {stage}...")
        if runner.finishing():
            raise _FinishedEarly(name)
        return fn(*args, **kwargs)

    return timed


@dataclass
class _Context:
    """Inputs shared by every attempt of the final stage (dual mesh in input units)."""

    surface: object
    octree: object
    points_q: np.ndarray  # (V, 3) int64 dual points in 1/125 grid units
    points: np.ndarray
    hexes: np.ndarray
    kind: np.ndarray
    d: np.ndarray
    dist: TriangleSurfaceDistance
    tri_shell: np.ndarray
    shell_solid: np.ndarray
    settings: object
    runner: object
    #: (V,) bool: ``d`` exact there, elsewhere a bound outside the bounding box that decides the
    #: clearing all the same (:func:`.clearing.clearing_distances`); None: exact everywhere
    exact: np.ndarray | None = None

    @property
    def n_solids(self) -> int:
        return int(unique(self.shell_solid).size)


@dataclass
class _Attempt:
    """One finished mesh: core hexes first, then the buffer hexes (see :mod:`.recut`)."""

    points: np.ndarray
    hexes: np.ndarray
    kind: np.ndarray
    sj: np.ndarray
    n_core: int
    core_in: np.ndarray  # (N,) bool dual hexes the attempt started from (clearing, + additions)
    core_mask: np.ndarray  # (N,) bool dual hexes of the final core
    core_dual_index: np.ndarray  # (n_core,) dual hex of every core hex
    quad_owner: np.ndarray  # (B,) core hex of every buffer hex
    core_node_dual: np.ndarray  # (n_core_points,) dual point of every core point
    partner: np.ndarray  # (S,) core point of every surface node (surface node k is n_core_points + k)
    n_ray_placed: int
    n_solids_meshed: int
    restriction: dict
    untangle: dict
    optimisation: dict
    context: _Context
    #: (max, samples, distances) from :func:`.fit_refinement.deviation_samples`, input units,
    #: once :func:`_improve` has measured it
    deviation: tuple | None = None


@dataclass
class _Layered:
    """A core (after components and restriction) with its buffer layer, before relaxation."""

    keep: np.ndarray  # (N,) bool dual hexes of the core
    solids: set
    restriction: dict
    core_hexes: np.ndarray
    core_kind: np.ndarray
    core_node_dual: np.ndarray
    layer: object  # :class:`.buffer.BufferLayer`
    core_known: np.ndarray | None = None  # warm: (core points,) bool, placed from the warm attempt


def closest_point_projector(dist):
    """``p (n, 3) -> (n, 3)`` closest points on the surface of ``dist`` (a
    :class:`.distance.TriangleSurfaceDistance`): the optimiser's ``project``."""
    return lambda p: dist.closest_points(p)[1]


def closest_point_and_normal(dist, triangle_normals):
    """``p (n, 3) -> (closest points (n, 3), unit normals (n, 3))`` on the surface of ``dist``,
    the normal of the triangle each closest point lies on: the untangling's ``closest``."""

    def closest(p):
        _, cp, tri, _ = dist.closest_points(p)
        return cp, triangle_normals[tri]

    return closest


def _core_with_layer(c: _Context, core_in, timed, warm=None) -> _Layered:
    """Components, restriction, components again and the buffer layer (surface nodes at their
    closest surface points) of the dual hexes ``core_in`` (N,) bool; ``warm`` as for
    :func:`_mesh_from_core`. Raises :class:`SurfaceError` when no core is left."""
    hexes, points, d, dist = c.hexes, c.points, c.d, c.dist

    def components(mask):
        idx = np.flatnonzero(mask)
        k, solids = largest_component_per_solid(hexes[idx], d, dist, points, c.shell_solid, c.tri_shell)
        out = np.zeros_like(mask)
        out[idx[k]] = True
        return out, solids

    keep, _ = timed("components", components, core_in)

    def restriction():
        idx = np.flatnonzero(keep)
        alive, rep = restrict(points, hexes[idx])
        out = np.zeros_like(keep)
        out[idx[alive]] = True
        return out, rep

    keep, restrict_report = timed("restriction", restriction)
    keep, solids = components(keep)
    if keep.sum() == 0:
        finest, st = c.octree.frame.finest_cell, c.settings
        raise SurfaceError(
            "no core mesh is left inside the surface: the model is too thin for this density (its finest "
            f"cells are {finest:.4g} input units; a wall needs a few across it); raise max_refinement (now "
            f"{st.max_refinement}) or the density (resolution, or a smaller cell_size or larger target_hexes)"
        )
    core_points, core_hexes, used = _compact(points, hexes[keep])
    core_node_dual = np.flatnonzero(used)
    core_known = None
    if warm is not None:
        core_points, core_known = _warm_core_points(warm, core_points, core_hexes, core_node_dual, points)

    project = closest_point_projector(dist)
    surface = c.surface

    def cast(origins, directions, t_max):
        hits = cast_rays(surface.vertices, surface.triangles, origins, directions, 0.0, float(np.max(t_max)))
        return np.where(hits[0] <= t_max, hits[0], np.inf)

    layer = timed("buffer_layer", add_buffer_layer, core_points, core_hexes, project, cast)
    return _Layered(keep, solids, restrict_report, core_hexes, c.kind[keep], core_node_dual, layer, core_known)


def _mesh_from_core(c: _Context, core_in, time_budget, timed, opt_stage, warm=None, hand_over=False,
                    max_hexes=None, best_sj=None):
    """Components, restriction, buffer layer (:func:`_core_with_layer`), relaxation,
    untangling (:func:`_start_of`) and optimisation (:func:`_optimised`) of the dual hexes
    ``core_in`` (N,) bool; the optimiser gets ``time_budget`` work seconds.

    ``max_hexes``: raise :class:`_OverCount` instead of optimising when the mesh with its
    buffer layer has more hexes (the count is fixed once the layer is built). ``warm``,
    ``hand_over``, ``best_sj``: see :func:`_optimised`.
    """
    start = _start_of(c, core_in, timed, warm, max_hexes)
    return _optimised(start, time_budget, timed, opt_stage, hand_over=hand_over, best_sj=best_sj)


@dataclass
class _Start:
    """A mesh ready for the optimiser: core and buffer layer (:class:`_Layered`) of the dual
    hexes ``core_in`` of ``context``, relaxed (or placed warm) and untangled, input units."""

    context: _Context
    core_in: np.ndarray
    layered: _Layered
    points: np.ndarray  # after relaxation (or the warm placement), before untangling
    untangled: np.ndarray
    untangle_report: dict
    boundary_quads: np.ndarray  # (B, 4) the outer faces (nodes 4-7) of the buffer hexes
    warm: object = None  # the :class:`_Attempt` the nodes were placed from, or None
    surface_known: np.ndarray | None = None  # warm: (S,) bool surface nodes placed from it


def _start_of(c: _Context, core_in, timed, warm=None, max_hexes=None) -> _Start:
    """The optimiser's start for the dual hexes ``core_in`` (N,) bool: :func:`_core_with_layer`,
    then the Laplacian relaxation of the outer layers (cold) or the warm placement (``warm``:
    see :func:`_optimised`), then the untangling. Raises :class:`_OverCount` when the mesh has
    more than ``max_hexes`` hexes."""
    layered = _core_with_layer(c, core_in, timed, warm)
    layer = layered.layer
    if max_hexes is not None and layer.hexes.shape[0] > max_hexes:
        raise _OverCount(layer.hexes.shape[0])
    project = closest_point_projector(c.dist)
    surface_known = None
    surface_quads = layer.hexes[layer.buffer_hexes][:, 4:]
    if warm is None:
        relaxed = timed("relax", relax_outer_layers, layer.points, layer.hexes, layer.surface_nodes, surface_quads,
                        project)
    else:
        relaxed, surface_known = _warm_surface_points(warm, layer, layered.core_node_dual)
    closest_with_normal = closest_point_and_normal(c.dist, c.surface.triangle_normals)
    untangled, untangle_report = timed(
        "untangle", untangle_rounds, relaxed, layer.hexes, layer.surface_nodes, closest_with_normal,
        cancel=c.runner.cancel
    )
    return _Start(c, np.asarray(core_in, dtype=bool), layered, relaxed, untangled, untangle_report, surface_quads,
                  warm, surface_known)


def _optimised(start: _Start, time_budget, timed, opt_stage, hand_over=False, best_sj=None) -> _Attempt:
    """Jacobian-controlled optimisation (:func:`.optimize.optimize_mesh`) of ``start`` with
    ``time_budget`` work seconds; returns the finished :class:`_Attempt`.

    ``hand_over``: the optimiser stops after a polish cycle that leaves low spots across a
    level change of the octree (stop reason ``"handed over"``) while at least
    ``RECUT_MIN_SHARE`` of the whole budget and ``REFINE_WORK_PER_HEX`` per hex are left: an
    octree refinement there (:func:`_improve`) does more with it than further cycles.

    ``start.warm``: a previous :class:`_Attempt` (a re-cut): nodes it had start where it left
    them (see :func:`_warm_core_points`, :func:`_warm_surface_points`) and the relaxation is
    skipped (it would undo that optimisation). The optimiser's sweeps then move only the nodes
    within ``SWEEP_RINGS`` hex rings of the changed ones (new nodes, nodes without a warm
    position, nodes the untangling moved; none changed: every node); its band sweeps and
    polish move every node.

    ``best_sj``: the min SJ of the best mesh so far (an attempt's), named in the progress
    messages; default: ``warm``'s.
    """
    c, warm, layered = start.context, start.warm, start.layered
    if best_sj is None and warm is not None:
        best_sj = float(warm.sj.min())
    runner = c.runner
    keep, solids, restrict_report = layered.keep, layered.solids, layered.restriction
    core_hexes, core_kind, core_node_dual, layer = (layered.core_hexes, layered.core_kind, layered.core_node_dual,
                                                    layered.layer)
    if len(solids) < c.n_solids and warm is None:  # said once, by the first attempt
        runner.extra.setdefault("warnings", []).append(
            f"{c.n_solids - len(solids)} of {c.n_solids} solids got no core mesh (thinner than the cells); "
            "raise the resolution to mesh them"
        )

    project = closest_point_projector(c.dist)
    out_kind = np.concatenate([core_kind, np.full(layer.hexes.shape[0] - core_hexes.shape[0], KIND_BUFFER)])
    relaxed, untangled, untangle_report = start.points, start.untangled, start.untangle_report
    options = OptimizeOptions(target_sj=max(c.settings.quality_target, AIM_SJ_FLOOR), stop_sj=c.settings.quality_target,
                              time_budget=time_budget, seed=c.settings.seed)
    sweep_nodes = None
    if warm is not None:
        changed = np.concatenate([~layered.core_known, ~start.surface_known]) | np.any(untangled != relaxed, axis=1)
        if changed.any():
            sweep_nodes = grown_by_hex_rings(changed, layer.hexes, SWEEP_RINGS)

    node_grid = _node_grid(c.points_q, core_node_dual, layer.partner)

    def spots_across_levels(p, spent):
        if not _refinement_affordable(time_budget - spent, len(layer.hexes), c.settings):
            return False  # too little left for a refinement to pay off: cycle on
        sj = scaled_jacobian(p, layer.hexes)
        return coarse_leaves_of_spots(c.octree, sj, layer.hexes, node_grid).size > 0

    def run_opt():
        return optimize_mesh(
            untangled,
            layer.hexes,
            layer.surface_nodes,
            project,
            options,
            progress=lambda f, m: runner.step(opt_stage, f, m + best_note),
            cancel=runner.cancel,
            after_cycle=spots_across_levels if hand_over else None,
            sweep_nodes=sweep_nodes,
            finish=runner.finishing if runner.finish is not None else None,
        )

    # an attempt's progress names the best mesh it competes with (what "finish now" keeps)
    best_note = "" if best_sj is None else f"; best mesh so far {best_sj:.4f}"
    new_points, opt_report = timed("optimise", run_opt)
    # the optimisers' wall seconds in all (``report["final"]["optimiser_wall_seconds"]``): with
    # their work seconds, how fast this machine did the budgeted work (:mod:`.workclock`)
    runner.extra["optimiser_wall_seconds"] = runner.extra.get("optimiser_wall_seconds", 0.0) + opt_report["wall_seconds"]
    return _Attempt(
        points=new_points,
        hexes=layer.hexes,
        kind=out_kind,
        sj=scaled_jacobian(new_points, layer.hexes),
        n_core=int(core_hexes.shape[0]),
        core_in=start.core_in,
        core_mask=keep,
        core_dual_index=np.flatnonzero(keep),
        quad_owner=layer.quad_owner,
        core_node_dual=core_node_dual,
        partner=layer.partner,
        n_ray_placed=layer.n_ray_placed,
        n_solids_meshed=len(solids),
        restriction=restrict_report,
        untangle=untangle_report,
        optimisation=opt_report,
        context=c,
    )


def _warm_core_points(warm: _Attempt, core_points, core_hexes, core_node_dual, dual_points):
    """Core positions for a re-cut: the previous attempt's optimised position where the dual
    point was in its core; a new point moves with the mean displacement (optimised minus dual
    position) of the known points of its hexes, else it keeps its dual position.
    Returns ``(points, known)``, ``known`` (n_core_points,) bool."""
    known, pos = sorted_contains(warm.core_node_dual, core_node_dual)  # core_node_dual is sorted
    out = core_points.copy()
    out[known] = warm.points[pos[known]]
    if known.all():
        return out, known
    shift = np.zeros_like(out)
    shift[known] = warm.points[pos[known]] - dual_points[core_node_dual[known]]
    node = core_hexes.ravel()
    owner = np.repeat(np.arange(core_hexes.shape[0]), 8)
    hex_shift = np.zeros((core_hexes.shape[0], 3))
    hex_known = np.bincount(owner, weights=known[node], minlength=core_hexes.shape[0])
    for k in range(3):
        hex_shift[:, k] = np.bincount(owner, weights=shift[node, k], minlength=core_hexes.shape[0])
    total = np.zeros_like(out)
    for k in range(3):
        total[:, k] = np.bincount(node, weights=hex_shift[owner, k], minlength=out.shape[0])
    count = np.bincount(node, weights=hex_known[owner], minlength=out.shape[0])
    new = ~known & (count > 0)
    out[new] += total[new] / count[new, None]
    return out, known


def _warm_surface_points(warm: _Attempt, layer, core_node_dual):
    """The buffer layer's points with every surface node whose core partner (as a dual point)
    had a surface node in ``warm`` moved to that node's optimised position; returns
    ``(points, known)``, ``known`` (S,) bool over the surface nodes."""
    out = layer.points.copy()
    n_core_points = layer.points.shape[0] - layer.partner.shape[0]
    prev_dual = warm.core_node_dual[warm.partner]
    order = np.argsort(prev_dual)
    now_dual = core_node_dual[layer.partner]
    hit, pos = sorted_contains(prev_dual[order], now_dual)
    prev_first_surface = warm.points.shape[0] - warm.partner.shape[0]
    out[n_core_points + np.flatnonzero(hit)] = warm.points[prev_first_surface + order[pos[hit]]]
    return out, hit

