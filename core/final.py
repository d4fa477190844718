"""The final stage: from the dual mesh to the fitted, optimised all-hex mesh.

1. exact signed distance at every dual vertex (material convention, positive inside);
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
8. re-cut (:mod:`.recut`): while the quality target is not reached, at least
   ``RECUT_MIN_SHARE`` of the optimiser's time budget is left and the worst spot has buffer
   hexes, the cleared dual hexes next to the core under them join the core and steps 3-7 run
   again, warm (nodes the previous mesh had start at their optimised positions, no
   relaxation) with the time left. The better mesh (min SJ) is kept; a re-cut that does not
   raise the minimum ends the loop (at most ``MAX_RECUTS``). Default density: bunny 0.543 ->
   0.574, fertility 0.574 -> 0.610. Optimising only the nodes within 4 or 8 hex layers of the
   change was 2-5x faster but gave fertility 0.5786 only: the whole mesh re-optimised from the
   new start lifts its other spots too (restarting the optimiser without a re-cut: no gain).

All coordinates are in input units. Hex kinds in ``cell_data["kind"]``: the dual kinds of
:data:`.dual.KIND_NAMES` plus ``KIND_BUFFER`` for buffer hexes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .buffer import add_buffer_layer
from .cellkeys import sorted_contains
from .clearing import keep_mask
from .distance import TriangleSurfaceDistance
from .errors import SurfaceError
from .optimize import OptimizeOptions, optimize_mesh
from .quality import scaled_jacobian
from .recut import recut_additions
from .restriction import restrict
from .smoothing import relax_outer_layers
from .solids import solid_of_shell
from .thickness import cast_rays
from .topology import hex_components
from .untangle import untangle_rounds

KIND_BUFFER = 7
#: re-cuts of the worst near-surface spot (:mod:`.recut`) after the first optimisation
MAX_RECUTS = 4
#: a re-cut runs only while this share of the optimiser's time budget is left
RECUT_MIN_SHARE = 0.1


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
    hex_depth = d[hexes].max(axis=1)
    order = np.lexsort((-hex_depth, comp))
    first = order[np.r_[True, comp[order][1:] != comp[order][:-1]]]
    probe_vertex = hexes[first, np.argmax(d[hexes[first]], axis=1)]
    _, _, tri, _ = dist.closest_points(points[probe_vertex])
    comp_solid = shell_solid[tri_shell[tri]]
    best = {}
    for c, s in zip(comp[first].tolist(), comp_solid.tolist()):
        if s not in best or size[c] > size[best[s]]:
            best[s] = c
    keep = np.isin(comp, np.array(sorted(best.values())))
    return keep, set(best)


def finish(surface, octree, points, hexes, cell_data, settings, runner, distance=None, index=None):
    """Run the final stage on the dual mesh (input units); returns ``(points, hexes, cell_data)``.

    ``distance``/``index``: signed distances at ``points`` and the distance index when a
    previous step (the density search) already computed them.
    """
    dist = index or runner.timed("distance_index", TriangleSurfaceDistance, surface.vertices, surface.triangles)
    d = distance if distance is not None else runner.timed("signed_distance", dist.signed_distance, points)
    kind = cell_data["kind"]

    def clear():
        return keep_mask(settings.clearing, d, points, hexes, settings.clearance)

    cleared = runner.timed("clearing", clear)
    tri_shell, shell_solid = solid_of_shell(surface.vertices, surface.triangles)
    context = _Context(surface, points, hexes, kind, d, dist, tri_shell, shell_solid, settings, runner)
    best = _mesh_from_core(context, cleared, settings.time_budget, runner.timed, "optimise")
    spent = best.optimisation["seconds"]
    recuts = []
    while len(recuts) < MAX_RECUTS and best.sj.min() < settings.quality_target:
        left = settings.time_budget - spent
        if left < RECUT_MIN_SHARE * settings.time_budget:
            break
        adds = recut_additions(best.sj, best.hexes, best.n_core, best.quad_owner, best.core_dual_index, hexes,
                               best.core_mask)
        if adds.size == 0:
            break
        core_in = best.core_in.copy()
        core_in[adds] = True
        t0 = time.perf_counter()
        attempt = _mesh_from_core(context, core_in, left, _untimed(runner), "recut", warm=best)
        runner.seconds["recut"] = round(runner.seconds.get("recut", 0.0) + time.perf_counter() - t0, 4)
        spent += attempt.optimisation["seconds"]
        improved = attempt.sj.min() > best.sj.min()
        recuts.append({"n_added": int(adds.size), "min_sj": float(attempt.sj.min()), "kept": bool(improved),
                       "optimiser_seconds": attempt.optimisation["seconds"]})
        if not improved:
            break
        best = attempt
    runner.extra["final"] = {
        "n_core_hexes": best.n_core,
        "n_buffer_hexes": int(best.hexes.shape[0] - best.n_core),
        "n_solids": context.n_solids,
        "n_surface_nodes_ray_placed": best.n_ray_placed,
        "n_solids_meshed": best.n_solids_meshed,
        "restriction": best.restriction,
        "untangle": best.untangle,
        "optimisation": best.optimisation,
        "recuts": recuts,
    }
    return best.points, best.hexes, {"kind": best.kind.astype(np.int32)}


def _untimed(runner):
    """A ``timed`` that runs the step with progress and cancellation but keeps no seconds
    (the re-cuts are timed together as the stage ``recut``)."""

    def timed(stage, fn, *args, **kwargs):
        runner.step("recut", 0.0, f"re-cut: {stage}...")
        return fn(*args, **kwargs)

    return timed


@dataclass
class _Context:
    """Inputs shared by every attempt of the final stage (dual mesh in input units)."""

    surface: object
    points: np.ndarray
    hexes: np.ndarray
    kind: np.ndarray
    d: np.ndarray
    dist: TriangleSurfaceDistance
    tri_shell: np.ndarray
    shell_solid: np.ndarray
    settings: object
    runner: object

    @property
    def n_solids(self) -> int:
        return int(np.unique(self.shell_solid).size)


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


def _mesh_from_core(c: _Context, core_in, time_budget, timed, opt_stage, warm=None):
    """Components, restriction, buffer layer, relaxation, untangling and optimisation of the
    dual hexes ``core_in`` (N,) bool; the optimiser gets ``time_budget`` work seconds.

    ``warm``: a previous :class:`_Attempt` (a re-cut): nodes it had start where it left them
    (see :func:`_warm_core_points`, :func:`_warm_surface_points`) and the relaxation is skipped (it would undo that optimisation).
    """
    hexes, points, d, dist, runner = c.hexes, c.points, c.d, c.dist, c.runner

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
        raise SurfaceError(
            "no core mesh is left inside the surface: the model is too thin for this density; "
            "increase the resolution (or lower cell_size)"
        )
    if len(solids) < c.n_solids and warm is None:  # said once, by the first attempt
        runner.extra.setdefault("warnings", []).append(
            f"{c.n_solids - len(solids)} of {c.n_solids} solids got no core mesh (thinner than the cells); "
            "raise the resolution to mesh them"
        )
    core_points, core_hexes, used = _compact(points, hexes[keep])
    core_node_dual = np.flatnonzero(used)
    core_kind = c.kind[keep]
    if warm is not None:
        core_points, _ = _warm_core_points(warm, core_points, core_hexes, core_node_dual, points)

    def project(p):
        return dist.closest_points(p)[1]

    surface = c.surface

    def cast(origins, directions, t_max):
        hits = cast_rays(surface.vertices, surface.triangles, origins, directions, 0.0, float(np.max(t_max)))
        return np.where(hits[0] <= t_max, hits[0], np.inf)

    layer = timed("buffer_layer", add_buffer_layer, core_points, core_hexes, project, cast)
    out_kind = np.concatenate([core_kind, np.full(layer.hexes.shape[0] - core_hexes.shape[0], KIND_BUFFER)])
    surface_quads = layer.hexes[layer.buffer_hexes][:, 4:]
    if warm is None:
        relaxed = timed("relax", relax_outer_layers, layer.points, layer.hexes, layer.surface_nodes, surface_quads,
                        project)
    else:
        relaxed, _ = _warm_surface_points(warm, layer, core_node_dual)
    tri_normals = surface.triangle_normals

    def closest_with_normal(p):
        _, cp, tri, _ = dist.closest_points(p)
        return cp, tri_normals[tri]

    untangled, untangle_report = timed(
        "untangle", untangle_rounds, relaxed, layer.hexes, layer.surface_nodes, closest_with_normal, cancel=runner.cancel
    )
    options = OptimizeOptions(target_sj=c.settings.quality_target, time_budget=time_budget, seed=c.settings.seed)

    def run_opt():
        return optimize_mesh(
            untangled,
            layer.hexes,
            layer.surface_nodes,
            project,
            options,
            progress=lambda f, m: runner.step(opt_stage, f, m),
            cancel=runner.cancel,
        )

    new_points, opt_report = timed("optimise", run_opt)
    return _Attempt(
        points=new_points,
        hexes=layer.hexes,
        kind=out_kind,
        sj=scaled_jacobian(new_points, layer.hexes),
        n_core=int(core_hexes.shape[0]),
        core_in=np.asarray(core_in, dtype=bool),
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

