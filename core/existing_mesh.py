"""Optimise the nodes of an existing hex mesh again: the "fix" step after editing it by hand.

:func:`reoptimize` takes a hex mesh (any conforming all-hex mesh of the surface: one this core
made, then edited in Blender, or another mesher's) and the closed surface it fills, and moves
its nodes, never its connectivity: the boundary nodes go back to their closest surface points
(they stay on the surface from then on), inverted hexes are untangled, and the optimiser of the
final stage (:mod:`.optimize`: Jacobian-controlled sweeps and the max-min polish) raises the min
scaled Jacobian within ``settings.time_budget`` work seconds, stopping at
``settings.quality_target``. ``movable`` limits the moves to part of the mesh (e.g. the hexes a
user selected): every other node stays exactly where it is, and the optimiser works on the
hexes with a movable node alone (their minimum is what it raises and stops at; the rest of the
mesh cannot change), so a local fix of a big mesh costs what its part costs.

Conventions: points in input units, hexes in VTK_HEXAHEDRON order (positive orientation: a
hex whose corners are all inverted is reported, not reordered), the boundary = the quads of
exactly one hex. There is no octree here, so nothing is refined or re-cut: a spot the template
geometry limits stays where it is (a new run of :func:`core.generate` changes that).
"""

from __future__ import annotations

import time

import numpy as np

from .errors import CancelledError, MeshError, SurfaceError
from .final import AIM_SJ_FLOOR, closest_point_and_normal, closest_point_projector
from .fit_refinement import surface_diagonal
from .hausdorff import deviation_summary, two_sided_distances
from .optimize import OptimizeOptions, optimize_mesh
from .pipeline import HexMeshResult, _repaired
from .quality import quality_summary, scaled_jacobian
from .rescue import untangle_off_surface
from .resources import peak_rss_mb
from .settings import Settings
from .topology import boundary_quads, conformity
from .untangle import untangle_rounds

#: the VTK node order of a hex seen in a mirror (its two quads swapped)
MIRRORED_ORDER = (4, 5, 6, 7, 0, 1, 2, 3)

#: the untangling before the optimiser and the rescue after it (neither counts against the time
#: budget) run only while at most this many hexes are inverted: hand edits invert a few; a mesh
#: inverted all over (sphereInShell's 52k hexes shaken by 1% of the diagonal: 51k inverted)
#: took 71 s and 27 s in them for a 5 work-second budget, and came out tangled anyway
MAX_UNTANGLED_HEXES = 10_000

#: a boundary node farther than this share of the bounding-box diagonal from the surface, before
#: it is put back on it, gets a warning: the mesh may not be one of this surface
FAR_FROM_SURFACE_REL = 0.05


def validated_mesh(points, hexes):
    """``(points (V, 3) float64 copy, hexes (H, 8) int64, sj (H,))`` of a hex mesh to optimise
    (``sj``: the scaled Jacobian of each hex as given); raises
    :class:`~.errors.MeshError` saying what is wrong (shape, non-finite coordinates, node
    indices out of range, a hex with a repeated node, a face of more than two hexes or of two
    with the same orientation, a boundary edge not in exactly two boundary quads, most hexes
    inverted where the mirrored node order would not invert them: the other convention)."""
    p = np.array(points, dtype=np.float64, copy=True)
    if p.ndim != 2 or p.shape[1] != 3:
        raise MeshError(f"the hex mesh's points must have shape (V, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise MeshError(f"{int(np.count_nonzero(~np.isfinite(p).all(axis=1)))} nodes of the hex mesh have "
                        "non-finite coordinates")
    h = np.asarray(hexes)
    if h.size == 0:
        raise MeshError("the hex mesh has no hexes")
    if h.ndim != 2 or h.shape[1] != 8 or not np.issubdtype(h.dtype, np.integer):
        raise MeshError(f"the hexes must be an (H, 8) integer array, got {h.shape} {h.dtype}")
    h = h.astype(np.int64)
    if h.min() < 0 or h.max() >= p.shape[0]:
        raise MeshError(f"hex node indices must be in [0, {p.shape[0]}), got {h.min()} .. {h.max()}")
    s = np.sort(h, axis=1)
    repeated = np.flatnonzero(np.any(s[:, 1:] == s[:, :-1], axis=1))
    if repeated.size:
        raise MeshError(f"{repeated.size} hexes repeat a node (hex {int(repeated[0])}: {h[repeated[0]].tolist()}); "
                        "every hex needs 8 distinct nodes")
    c = conformity(h)
    if c.n_faces_shared_by_more_than_two:
        raise MeshError(f"{c.n_faces_shared_by_more_than_two} faces are shared by more than two hexes: "
                        "the hex mesh is not conforming")
    if c.n_shared_faces_same_orientation:
        raise MeshError(f"{c.n_shared_faces_same_orientation} faces are shared by two hexes with the same "
                        "orientation: the hexes are not consistently ordered (VTK_HEXAHEDRON order)")
    if c.n_non_manifold_boundary_edges:
        raise MeshError(f"{c.n_non_manifold_boundary_edges} boundary edges are not in exactly two boundary "
                        "quads: the boundary is not a closed surface")
    sj = scaled_jacobian(p, h)
    inverted = int(np.count_nonzero(sj <= 0))
    if 2 * inverted > h.shape[0]:
        mirrored = int(np.count_nonzero(scaled_jacobian(p, h[:, MIRRORED_ORDER]) <= 0))
        if 4 * mirrored < inverted:  # mirrored, most are fine: not merely a mesh tangled all over
            raise MeshError(
                f"{inverted} of {h.shape[0]} hexes are inverted in the node order given and {mirrored} in the "
                "mirrored one: the hexes use the other node order (VTK_HEXAHEDRON: nodes 0-3 the bottom quad "
                "counter-clockwise seen from the top, 4-7 the top quad above them); swap nodes 0-3 with 4-7")
    return p, h, sj


def boundary_surface(points, hexes):
    """The hex mesh's own boundary as a closed triangle :class:`~.surface.Surface` (input
    units): every boundary quad (outward, :func:`core.topology.boundary_quads`) split along its
    diagonal 0-2, over the boundary nodes only. The surface a mesh without one keeps its
    boundary on: the boundary nodes then slide on the shape they have."""
    from .surface import Surface

    quads, _ = boundary_quads(hexes)
    nodes = np.unique(quads)
    local = np.searchsorted(nodes, quads)
    triangles = np.concatenate([local[:, [0, 1, 2]], local[:, [0, 2, 3]]])
    return Surface.from_arrays(np.asarray(points, dtype=np.float64)[nodes], triangles, name="the hex mesh's boundary")


def _movable_mask(movable, n):
    if movable is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(movable)
    if m.shape != (n,) or m.dtype != bool:
        raise ValueError(f"movable must be a ({n},) bool array, got {m.shape} {m.dtype}")
    if not m.any():
        raise ValueError("movable selects no node: nothing could move")
    return m.copy()


def _movable_part(hexes, movable):
    """``(nodes (n,) int, part (h, 8) int)``: the hexes with a movable node, renumbered over
    their nodes ``nodes`` (sorted). A movable node's hexes are all in it, so the part's cut
    faces have only fixed nodes and optimising it alone is optimising the whole mesh."""
    touched = hexes[movable[hexes].any(axis=1)]
    nodes = np.unique(touched)
    return nodes, np.searchsorted(nodes, touched)


def reoptimize(points, hexes, surface, settings: Settings | None = None, movable=None, progress=None,
               cancel=None, finish=None) -> HexMeshResult:
    """Move the nodes of the hex mesh ``points`` (V, 3) / ``hexes`` (H, 8) (input units, VTK
    order) to raise its min scaled Jacobian, its boundary nodes on ``surface`` (a
    :class:`~.surface.Surface`, repaired and checked as by :func:`core.generate`; None: the
    mesh's own boundary, :func:`boundary_surface`, for a mesh whose surface is not at hand).

    ``settings``: ``quality_target`` (stop there), ``time_budget`` (work seconds), ``seed``,
    ``max_deviation`` (the bound the report compares with) of :class:`~.settings.Settings`;
    the density settings do not apply. ``movable`` (V,) bool: only these nodes move (default
    all). ``progress(stage, fraction, message)``, ``cancel()`` and ``finish()`` as for
    :func:`core.generate` (stages ``check``, ``distance_index``, ``project``, ``untangle``,
    ``optimise``, ``deviation``, ``report``; ``finish`` ends the optimisation with the best
    nodes so far).

    Returns a :class:`~.pipeline.HexMeshResult` (``stage`` ``"reoptimize"``) with the same
    hexes, the new points, ``cell_data["scaled_jacobian"]`` and a report: ``n_vertices``,
    ``n_hexes``, the quality summary (:func:`core.quality.quality_summary`), ``seconds_total``,
    ``peak_rss_mb``, ``settings``, ``warnings`` and ``reoptimize``: ``min_sj_before`` (the mesh
    as given), ``n_inverted_before``, ``n_boundary_nodes``, ``n_movable``,
    ``n_hexes_optimised`` (those with a movable node: the optimiser's mesh), ``n_moved``,
    ``max_move`` (input units), ``max_surface_projection`` (how far a movable boundary node
    was from the surface), ``surface`` (``"given"`` or ``"own boundary"``), ``untangle``,
    ``optimisation`` (:func:`.optimize.optimize_mesh`'s report), ``rescue`` (:mod:`.rescue`,
    None when nothing stayed inverted or too many did), ``untangled_outside_budget`` (false:
    more than ``MAX_UNTANGLED_HEXES`` were inverted, only the optimiser untangled) and
    ``deviation``
    (two-sided, ``max`` input units, ``max_rel`` / ``mean_rel`` of the diagonal, ``bound_rel``).

    Raises :class:`~.errors.MeshError` for an unusable hex mesh,
    :class:`~.errors.SurfaceError` for an unusable surface, ValueError for bad settings or
    ``movable``, :class:`~.errors.CancelledError` when cancelled (nothing is returned).
    """
    from .distance import TriangleSurfaceDistance

    settings = (settings or Settings()).validated()
    t_start = time.perf_counter()

    def step(stage, fraction, message):
        if cancel is not None and cancel():
            raise CancelledError("optimisation of the hex mesh cancelled")
        if progress is not None:
            progress(stage, float(fraction), message)

    step("check", 0.0, "checking the hex mesh and the surface")
    p0, hexes, sj_before = validated_mesh(points, hexes)
    movable = _movable_mask(movable, p0.shape[0])
    own_boundary = surface is None
    if own_boundary:
        surface = boundary_surface(p0, hexes)
    try:
        surface, repair_report = _repaired(surface, settings)
        surface.check()
    except SurfaceError as exc:
        if not own_boundary:
            raise
        raise MeshError(f"the hex mesh's own boundary cannot be its surface ({exc}); give the surface it fills") from None
    step("distance_index", 0.0, "distance index of the surface")
    dist = TriangleSurfaceDistance(surface.vertices, surface.triangles)
    diagonal = surface_diagonal(surface)

    quads, _ = boundary_quads(hexes)
    on_surface = np.zeros(p0.shape[0], dtype=bool)
    on_surface[quads.ravel()] = True

    step("project", 0.0, "putting the boundary nodes on the surface")
    p = p0.copy()
    put = np.flatnonzero(on_surface & movable)
    projection = 0.0
    if put.size:
        far, closest = dist.closest_points(p[put])[:2]
        projection = float(far.max())
        p[put] = closest
    fixed = ~movable
    project = closest_point_projector(dist)

    # the hexes that can change, alone: the optimiser's minimum, progress and target are theirs
    nodes, part = _movable_part(hexes, movable)
    q = p[nodes]
    # the untangling steps outside the optimiser are not budgeted: they run while few hexes are
    # inverted (hand edits), and a mesh tangled all over is left to the optimiser's budget
    few = int(np.count_nonzero(scaled_jacobian(q, part) <= 0)) <= MAX_UNTANGLED_HEXES
    step("untangle", 0.0, "untangling inverted hexes")
    untangle_report = None
    if few:
        q, untangle_report = untangle_rounds(q, part, on_surface[nodes],
                                             closest_point_and_normal(dist, surface.triangle_normals),
                                             fixed=fixed[nodes], cancel=cancel)
    options = OptimizeOptions(target_sj=max(settings.quality_target, AIM_SJ_FLOOR), stop_sj=settings.quality_target,
                              time_budget=settings.time_budget, seed=settings.seed)
    step("optimise", 0.0, "optimising")
    q, opt_report = optimize_mesh(q, part, on_surface[nodes], project, options,
                                  fixed=fixed[nodes], progress=lambda f, m: step("optimise", f, m), cancel=cancel,
                                  finish=finish)
    rescue = None
    if opt_report["n_inverted_after"] <= MAX_UNTANGLED_HEXES:
        q, rescue = untangle_off_surface(q, part, on_surface[nodes], project, fixed=fixed[nodes], cancel=cancel)
    p[nodes] = q

    step("deviation", 0.0, "distance between the boundary and the surface")
    _, both, _ = two_sided_distances(p, hexes, surface.vertices, surface.triangles, dist)
    deviation = deviation_summary(both, diagonal, settings.max_deviation)
    step("report", 0.0, "measuring quality")
    sj = scaled_jacobian(p, hexes)
    moved = np.linalg.norm(p - p0, axis=1)
    report = {
        "stage": "reoptimize",
        "n_vertices": int(p.shape[0]),
        "n_hexes": int(hexes.shape[0]),
        "seconds_total": round(time.perf_counter() - t_start, 4),
        "peak_rss_mb": peak_rss_mb(),
        "settings": settings.as_dict(),
        "repair": repair_report,
    }
    report.update(quality_summary(p, hexes))
    report["reoptimize"] = {
        "min_sj_before": float(sj_before.min()),
        "n_inverted_before": int(np.count_nonzero(sj_before <= 0)),
        "n_boundary_nodes": int(np.count_nonzero(on_surface)),
        "n_movable": int(np.count_nonzero(movable)),
        "n_hexes_optimised": int(part.shape[0]),
        "n_moved": int(np.count_nonzero(moved > 0)),
        "max_move": float(moved.max()),
        "max_surface_projection": projection,
        "surface": "own boundary" if own_boundary else "given",
        "untangle": untangle_report,
        "untangled_outside_budget": bool(few),
        "optimisation": opt_report,
        "rescue": rescue,
        "deviation": deviation,
        "finished_early": opt_report["stop_reason"] == "finished on request",
    }
    report["warnings"] = _warnings(report, settings, diagonal)
    step("report", 1.0, "done")
    return HexMeshResult(p, hexes, "reoptimize", {"scaled_jacobian": sj}, report)


def _warnings(report, settings, diagonal):
    r = report["reoptimize"]
    out = []
    if r["max_surface_projection"] > FAR_FROM_SURFACE_REL * diagonal:
        out.append(f"boundary nodes were up to {100 * r['max_surface_projection'] / diagonal:.1f}% of the "
                   "bounding-box diagonal from the surface before they were put back on it: is this hex mesh one "
                   "of this surface?")
    n_inverted, n_degenerate = report["n_sj_below_0"], report["n_degenerate"]
    if n_inverted or n_degenerate:
        tangled = "" if r["untangled_outside_budget"] else (
            f" ({r['n_inverted_before']} were inverted as given, more than the {MAX_UNTANGLED_HEXES} the untangling "
            "takes outside the budget: is this the mesh of this surface, in its units?)")
        out.append(f"{n_inverted} inverted and {n_degenerate} degenerate hexes are left (min scaled Jacobian "
                   f"{report['min_sj']:.3f}){tangled}: the mesh is not valid for a solver; raise the time budget "
                   f"(now {settings.time_budget:g} work seconds), let more nodes move, or mesh the surface again")
    dev = r["deviation"]
    if settings.max_deviation > 0 and dev["max_rel"] > settings.max_deviation:
        out.append(f"the mesh boundary is up to {100 * dev['max_rel']:.2f}% of the bounding-box diagonal "
                   f"({dev['max']:.4g} input units) from the surface, more than max_deviation "
                   f"({100 * settings.max_deviation:.2f}%): optimising cannot add nodes; mesh the surface again at a "
                   "higher resolution")
    if r["finished_early"] and report["min_sj"] is not None and report["min_sj"] < settings.quality_target:
        out.append(f"finished on request at min scaled Jacobian {report['min_sj']:.3f}, below the quality target "
                   f"{settings.quality_target:g}: the best nodes so far")
    return out
