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
7. Jacobian-controlled optimisation with a monotone min-SJ guarantee (:mod:`.optimize`).

All coordinates are in input units. Hex kinds in ``cell_data["kind"]``: the dual kinds of
:data:`.dual.KIND_NAMES` plus ``KIND_BUFFER`` for buffer hexes.
"""

from __future__ import annotations

import numpy as np

from .buffer import add_buffer_layer
from .clearing import keep_mask
from .distance import TriangleSurfaceDistance
from .errors import SurfaceError
from .optimize import OptimizeOptions, optimize_mesh
from .restriction import restrict
from .smoothing import relax_outer_layers
from .solids import solid_of_shell
from .thickness import cast_rays
from .topology import hex_components
from .untangle import untangle_rounds

KIND_BUFFER = 7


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

    keep = runner.timed("clearing", clear)
    tri_shell, shell_solid = solid_of_shell(surface.vertices, surface.triangles)
    n_solids = int(np.unique(shell_solid).size)

    def components(mask):
        idx = np.flatnonzero(mask)
        k, solids = largest_component_per_solid(hexes[idx], d, dist, points, shell_solid, tri_shell)
        out = np.zeros_like(mask)
        out[idx[k]] = True
        return out, solids

    keep, _ = runner.timed("components", components, keep)

    def restriction():
        idx = np.flatnonzero(keep)
        alive, rep = restrict(points, hexes[idx])
        out = np.zeros_like(keep)
        out[idx[alive]] = True
        return out, rep

    keep, restrict_report = runner.timed("restriction", restriction)
    keep, solids = components(keep)
    if keep.sum() == 0:
        raise SurfaceError(
            "no core mesh is left inside the surface: the model is too thin for this density; "
            "increase the resolution (or lower cell_size)"
        )
    if len(solids) < n_solids:
        runner.extra.setdefault("warnings", []).append(
            f"{n_solids - len(solids)} of {n_solids} solids got no core mesh (thinner than the cells); "
            "raise the resolution to mesh them"
        )
    core_points, core_hexes, _ = _compact(points, hexes[keep])
    core_kind = kind[keep]

    def project(p):
        return dist.closest_points(p)[1]

    def cast(origins, directions, t_max):
        hits = cast_rays(surface.vertices, surface.triangles, origins, directions, 0.0, float(np.max(t_max)))
        return np.where(hits[0] <= t_max, hits[0], np.inf)

    layer = runner.timed("buffer_layer", add_buffer_layer, core_points, core_hexes, project, cast)
    out_kind = np.concatenate([core_kind, np.full(layer.hexes.shape[0] - core_hexes.shape[0], KIND_BUFFER)])
    surface_quads = layer.hexes[layer.buffer_hexes][:, 4:]
    relaxed = runner.timed(
        "relax", relax_outer_layers, layer.points, layer.hexes, layer.surface_nodes, surface_quads, project
    )
    tri_normals = surface.triangle_normals

    def closest_with_normal(p):
        _, c, tri, _ = dist.closest_points(p)
        return c, tri_normals[tri]

    untangled, untangle_report = runner.timed(
        "untangle", untangle_rounds, relaxed, layer.hexes, layer.surface_nodes, closest_with_normal, cancel=runner.cancel
    )

    layer.points = untangled
    options = OptimizeOptions(target_sj=settings.quality_target, time_budget=settings.time_budget, seed=settings.seed)

    def run_opt():
        return optimize_mesh(
            layer.points,
            layer.hexes,
            layer.surface_nodes,
            project,
            options,
            progress=lambda f, m: runner.step("optimise", f, m),
            cancel=runner.cancel,
        )

    new_points, opt_report = runner.timed("optimise", run_opt)
    runner.extra["final"] = {
        "n_core_hexes": int(core_hexes.shape[0]),
        "n_buffer_hexes": int(layer.hexes.shape[0] - core_hexes.shape[0]),
        "n_solids": n_solids,
        "n_surface_nodes_ray_placed": layer.n_ray_placed,
        "n_solids_meshed": len(solids),
        "restriction": restrict_report,
        "untangle": untangle_report,
        "optimisation": opt_report,
    }
    return new_points, layer.hexes, {"kind": out_kind.astype(np.int32)}
